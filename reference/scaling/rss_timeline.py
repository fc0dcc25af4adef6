"""Resident memory of one `tiltlens render` over time: samples VmRSS (/proc/PID/status) every
10 ms and prints the peak of the load stage (before "building the BVH" on stderr), the overall
sampled peak and when it happened, and the stage messages. Used for README "Speed", memory per
triangle (where in the run the peak sits). Linux only; samples can miss a short spike, so
`/usr/bin/time -v` stays the figure for the peak itself.

    python reference/scaling/rss_timeline.py BIN SCENE.toml [--spp 1]
"""
import subprocess
import sys
import threading
import time


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    binary, scene, extra = sys.argv[1], sys.argv[2], sys.argv[3:] or ["--spp", "1"]
    t0 = time.time()
    p = subprocess.Popen([binary, "render", scene, *extra, "--force", "-o", "/tmp/rss_timeline.exr"],
                         stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    lines = []

    def read():
        for line in p.stderr:
            lines.append((time.time() - t0, line.decode(errors="replace").strip()[:120]))

    threading.Thread(target=read, daemon=True).start()
    samples = []
    while p.poll() is None:
        try:
            with open(f"/proc/{p.pid}/status") as f:
                for line in f:
                    if line.startswith("VmRSS"):
                        samples.append((time.time() - t0, int(line.split()[1]) / 1024))
        except OSError:
            pass
        time.sleep(0.01)
    if not samples:
        sys.exit("no samples (the process ended at once)")
    build = next((t for t, l in lines if "building the BVH" in l), None)
    peak = max(samples, key=lambda s: s[1])
    if build is not None:
        load = max((m for t, m in samples if t < build), default=0.0)
        print(f"load stage (until {build:.2f} s): peak {load:.1f} MiB")
    print(f"sampled peak {peak[1]:.1f} MiB at {peak[0]:.2f} s of {samples[-1][0]:.2f} s")
    for t, l in lines:
        print(f"{t:7.2f} s | {l}")


if __name__ == "__main__":
    main()
