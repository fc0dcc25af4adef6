"""The ``tiltlens`` console script of the wheel: runs the Rust command line (``src/main.rs``,
compiled into the extension by python/src/cli.rs) in this process, with the program's arguments.
"""

import signal
import sys


def main() -> None:
    from . import _native

    # Python's own SIGINT handler would only run between Python bytecodes, i.e. after a whole
    # render; the binary's default (terminate) is what a command-line user expects.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    # Python ignores SIGPIPE, so `tiltlens ... | head` would make Rust's println! panic on EPIPE;
    # the default (end quietly when the reader goes away) is what a command line does.
    if hasattr(signal, "SIGPIPE"):
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    # The Rust side writes to the same file descriptors; flush Python's buffers first.
    sys.stdout.flush()
    sys.stderr.flush()
    sys.exit(_native.cli_main(["tiltlens", *sys.argv[1:]]))


if __name__ == "__main__":
    main()
