"""``python -m tiltlens ...`` runs the command line (see tiltlens._cli)."""

from ._cli import main

main()
