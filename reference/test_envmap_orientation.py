"""tiltlens's environment-map orientation (src/envmap.rs) is Mitsuba 3's `envmap` convention.

For texels (i, j) of a 32 x 16 map, the direction tiltlens assigns to the texel centre,
d = (sin θ sin φ, cos θ, −sin θ cos φ) with φ = 2π (i + ½)/W, θ = π (j + ½)/H, is looked up in
Mitsuba's envmap (eval with si.wi = −d): it must return the bright texel (100 against a 0.01
background; Mitsuba's bilinear filter at the texel centre returns ≥ 60 of it, measured 65–97),
and the direction mirrored in x or z (a flipped convention) must not. Also a rotation of 30°
about +y in both conventions (`to_world` = rotate([0, 1, 0], 30)).

    /work/venvs/mitsuba/bin/python reference/test_envmap_orientation.py
"""
import sys

import mitsuba as mi
import numpy as np

mi.set_variant("llvm_ad_rgb")
W, H = 32, 16


def ours(i, j, rot_deg=0.0):
    u, v = (i + 0.5) / W, (j + 0.5) / H
    th, ph = v * np.pi, u * 2 * np.pi
    m = np.array([np.sin(th) * np.sin(ph), np.cos(th), -np.sin(th) * np.cos(ph)])
    s, c = np.sin(np.radians(rot_deg)), np.cos(np.radians(rot_deg))
    return np.array([c * m[0] + s * m[2], m[1], -s * m[0] + c * m[2]])


def lookup(em, d):
    si = mi.SurfaceInteraction3f()
    si.wi = mi.Vector3f(float(-d[0]), float(-d[1]), float(-d[2]))
    return float(np.array(em.eval(si))[0, 0])


fails = 0
for rot in [0.0, 30.0]:
    for (i, j) in [(5, 4), (24, 10), (13, 2), (0, 8), (30, 12)]:
        a = np.full((H, W, 3), 0.01, dtype=np.float32)
        a[j, i] = 100.0
        em = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(a), "to_world": mi.ScalarTransform4f().rotate([0, 1, 0], rot)})
        d = ours(i, j, rot)
        hit = lookup(em, d)
        mx = lookup(em, d * np.array([-1, 1, 1]))
        mz = lookup(em, d * np.array([1, 1, -1]))
        ok = hit >= 60 and mx < 10 and mz < 10
        fails += not ok
        print(f"rot {rot:4.0f} texel ({i:2}, {j:2}) d = {np.round(d, 3)}: ours {hit:7.2f}, x-mirrored {mx:6.2f}, z-mirrored {mz:6.2f} {'ok' if ok else 'FAIL'}")
sys.exit(1 if fails else 0)
