#!/usr/bin/env python3
"""Write the heavy test mesh of the speed-vs-error report: a displaced torus of 1 310 720
triangles (1024 x 640 quads, each split in two), as a plain OBJ (positions and faces only, so
both renderers shade it flat), into target/heavy/torus_1m.obj (not committed: ~60 MB).

    $(bash reference/setup_venv.sh | tail -1) reference/make_heavy_mesh.py [--out PATH] [--nu 1024 --nv 640]

reference/scenes/heavy_torus_box.toml puts it in a closed diffuse box with an area light. The
displacement (a few sine waves along and around the tube) makes the shading vary at every scale
and the surface self-shadow, so indirect light matters. Deterministic (no random numbers); skips
the write when the file exists with the same parameters (a stamp comment on the first line).
"""

import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def torus(nu, nv, major_mm=230.0, minor_mm=85.0):
    u = np.arange(nu) * (2 * np.pi / nu)          # around the ring
    v = np.arange(nv) * (2 * np.pi / nv)          # around the tube
    uu, vv = np.meshgrid(u, v, indexing="ij")
    r = minor_mm * (1.0 + 0.12 * np.sin(11 * uu) * np.sin(7 * vv) + 0.04 * np.sin(37 * uu + 23 * vv))
    x = (major_mm + r * np.cos(vv)) * np.cos(uu)
    y = (major_mm + r * np.cos(vv)) * np.sin(uu)
    z = r * np.sin(vv)
    pos = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    i = np.arange(nu)[:, None]
    j = np.arange(nv)[None, :]
    a = i * nv + j
    b = ((i + 1) % nu) * nv + j
    c = ((i + 1) % nu) * nv + (j + 1) % nv
    d = i * nv + (j + 1) % nv
    # Counter-clockwise seen from outside the tube (front faces out).
    tris = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return pos, tris


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(ROOT, "target", "heavy", "torus_1m.obj"))
    ap.add_argument("--nu", type=int, default=1024)
    ap.add_argument("--nv", type=int, default=640)
    args = ap.parse_args()
    stamp = f"# make_heavy_mesh.py nu={args.nu} nv={args.nv} v2\n"
    if os.path.isfile(args.out):
        with open(args.out) as f:
            if f.readline() == stamp:
                print(args.out)
                return 0
    pos, tris = torus(args.nu, args.nv)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        f.write(stamp)
        f.write(f"# displaced torus, {len(pos)} vertices, {len(tris)} triangles, mm\n")
        np.savetxt(f, pos, fmt="v %.4f %.4f %.4f")
        np.savetxt(f, tris + 1, fmt="f %d %d %d")
    os.replace(tmp, args.out)
    print(f"make_heavy_mesh: {len(tris)} triangles -> {args.out}", file=sys.stderr)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
