"""Environment-map cross-check against Mitsuba 3's `envmap` (orientation, rotation, MIS).

Builds, under target/envmap_check/: a smooth 128 x 64 map (broad bright lobe + gradient:
Mitsuba's bilinear and tiltlens's nearest lookup agree on it), the Blender panel scene
tests/data/pbr_panels.glb with its backdrop and sun removed and no texture transform, loaded as
diffuse; renders it with tiltlens (map rotated 40 deg) and with Mitsuba from `export-mitsuba`,
and compares region means. With `--wrong-rotation` tiltlens uses -40 deg: the check must fail.

    TILTLENS_BIN=target/release/tiltlens /work/venvs/mitsuba/bin/python reference/crosscheck_envmap.py

Measured (64 spp, 640 x 480): region means agree within 0.05 % (sky) and 0.1 % (panels);
with the wrong rotation they differ by up to 14 %. Pass: every region within 1 % (> 10 x the
measured agreement, < 1/10 of the wrong-rotation error).
"""
import json
import os
import struct
import subprocess
import sys

import mitsuba as mi
import numpy as np

mi.set_variant("llvm_ad_rgb")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import load_export as le  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "target", "envmap_check")
BIN = os.environ.get("TILTLENS_BIN", os.path.join(ROOT, "target", "release", "tiltlens"))
rot = -40.0 if "--wrong-rotation" in sys.argv else 40.0
os.makedirs(OUT, exist_ok=True)

H, W = 64, 128
V, U = np.meshgrid((np.arange(H) + 0.5) / H, (np.arange(W) + 0.5) / W, indexing="ij")
th, ph = V * np.pi, U * 2 * np.pi
d = np.stack([np.sin(th) * np.sin(ph), np.cos(th), -np.sin(th) * np.cos(ph)], -1)
lobe = np.exp(8 * (d @ np.array([0.6, 0.5, 0.62]) - 1))
mi.Bitmap(np.stack([0.2 + 2 * lobe, 0.3 + 1.5 * lobe + 0.2 * V, 0.5 + 0.5 * lobe], -1).astype(np.float32)).write(os.path.join(OUT, "sky.exr"))

b = open(os.path.join(ROOT, "tests", "data", "pbr_panels.glb"), "rb").read()
n = struct.unpack("<I", b[12:16])[0]
j, rest = json.loads(b[20:20 + n]), b[20 + n:]
j["scenes"][0]["nodes"] = [i for i in j["scenes"][0]["nodes"] if j["nodes"][i].get("name") not in ("Backdrop", "Sun")]
for m in j["materials"]:
    m.get("pbrMetallicRoughness", {}).get("baseColorTexture", {}).pop("extensions", None)
j.pop("extensionsRequired", None)
t = json.dumps(j).encode()
t += b" " * ((4 - len(t) % 4) % 4)
with open(os.path.join(OUT, "panels.glb"), "wb") as f:
    f.write(b[:8] + struct.pack("<I", 20 + len(t) + len(rest)) + struct.pack("<I", len(t)) + b"JSON" + t + rest)

def scene(r):
    p = os.path.join(OUT, f"scene_{r:+.0f}.toml")
    with open(p, "w") as f:
        f.write(f'[[geometry]]\nfile = "panels.glb"\nmaterials = "diffuse"\n[render]\nspp = 64\nmax_depth = 2\n'
                f'[environment]\nmap = "sky.exr"\nrotation_deg = {r}\n')
    return p

subprocess.run([BIN, "render", scene(rot), "-q", "-o", os.path.join(OUT, "tiltlens.exr")], check=True)
subprocess.run([BIN, "export-mitsuba", scene(40.0), "--out", os.path.join(OUT, "export")], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
ref = np.array(le.render(le.load(os.path.join(OUT, "export"), spp=64), spp=64))[:, :, :3]
ours = np.array(mi.Bitmap(os.path.join(OUT, "tiltlens.exr")))[:, :, :3]
worst = 0.0
for name, sl in [("all", np.s_[:, :]), ("top", np.s_[:100, :]), ("left", np.s_[:, :200]), ("right", np.s_[:, -200:]),
                 ("panel 0", np.s_[225:255, 140:190]), ("panel 3", np.s_[225:255, 450:500])]:
    a, c = ref[sl].reshape(-1, 3).mean(0), ours[sl].reshape(-1, 3).mean(0)
    rel = np.abs(c - a) / a
    worst = max(worst, rel.max())
    print(f"{name:8s} mitsuba {a.round(4)} tiltlens {c.round(4)} rel {rel.round(4)}")
print(f"worst relative difference {worst:.4f} (pass < 0.01)")
sys.exit(0 if worst < 0.01 else 1)
