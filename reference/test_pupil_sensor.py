#!/usr/bin/env python3
"""Self-test of the Mitsuba side of the cross-check. Run as a script (exits non-zero on failure):

    $(bash reference/setup_venv.sh) reference/test_pupil_sensor.py [--variant auto|llvm_ad_rgb|scalar_rgb]

What it checks (expected values from closed forms or an independent renderer, never from the
code under test):
1. the t distribution used by crosscheck.py against closed forms (ν = 1, 2) and a table value;
   the pooled block tests (block sums against explicit sums; a null pair passes; a 0.5 %
   offset that no pixel test can see fails the whole-image tests);
2. the centre film + aperture sample maps onto the optical axis (untilted lens, any sensor tilt);
3. chief rays of a tilted lens (m_p ≠ 1, pivot off the pupils) on a tilted sensor hit the sensor
   where the paper's Eq. 12 (written out in numpy) says;
4. all rays of one sensor point pass through its conjugate from the pupil lens formula (Eq. 13),
   also for a sensor inside the rear focal length ("beyond infinity");
5. irradiance radiometry: a uniform white environment gives the analytic disk form factor
   (a² + û²)/a² · F(x) at every pixel of an untilted camera (1 at the centre);
6. an untilted m_p = 1 pupil sensor in radiance mode matches Mitsuba's own `thinlens` (parameters
   derived in numpy as in src/mitsuba_export.rs) by a per-pixel Welch test, and a thinlens with a
   2 % wider field of view does NOT (the test has power);
7. load_export.py on a hand-written export: image orientation (+x/+y appears top-right) and the
   texture v convention (v = 0 is the top row), for both the built-in camera and the plugin;
8. zero vertex normals (tiltlens: "flat, use the geometric normal"): a quad whose left triangle
   has zero normals and right triangle real ones renders at its albedo on both halves under a
   white environment (not black, as Mitsuba's NaN normal would give), and split_flat round-trips.
"""

import argparse
import json
import math
import os
import struct
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

FAILS = []


def check(cond, msg):
    print(("PASS " if cond else "FAIL ") + msg, flush=True)
    if not cond:
        FAILS.append(msg)


def rot(tx_deg, ty_deg):
    """R = Rx(−tx) Ry(ty) (shared/CONVENTIONS.md)."""
    a, b = math.radians(-tx_deg), math.radians(ty_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    return rx @ ry


def cam(**kw):
    c = dict(focal_length_mm=50.0, pupil_magnification=1.0, entrance_pupil_mm=0.0, exit_pupil_mm=0.0,
             entrance_pupil_diameter_mm=10.0, lens_rotation=np.eye(3).tolist(), sensor_distance_mm=55.0,
             sensor_rotation=np.eye(3).tolist(), pixel_pitch_mm=0.1, radiometry="radiance",
             world_from_camera=np.eye(4).tolist(), width_px=32, height_px=24)
    c.update(kw)
    return c


def film(w, h):
    return {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"}, "pixel_format": "rgb"}


def make_sensor(mi, ps, c, spp=4):
    return mi.load_dict(ps.sensor_dict(c, film(c["width_px"], c["height_px"]), {"type": "independent", "sample_count": spp}))


def rays(mi, sensor, pos, ap):
    """Call sample_ray for numpy arrays of film / aperture samples; returns numpy (o, d, w)."""
    n = pos.shape[0]
    o, d, w = [], [], []
    if mi.variant().startswith("scalar"):
        for i in range(n):
            r, wt = sensor.sample_ray(0.0, 0.5, mi.Point2f(*pos[i]), mi.Point2f(*ap[i]))
            o.append(np.array(r.o)), d.append(np.array(r.d)), w.append(float(wt[0]))
        return np.array(o, dtype=np.float64), np.array(d, dtype=np.float64), np.array(w)
    r, wt = sensor.sample_ray(mi.Float(0.0), mi.Float(0.5), mi.Point2f(pos[:, 0], pos[:, 1]), mi.Point2f(ap[:, 0], ap[:, 1]))
    return (np.array(r.o, dtype=np.float64).T.reshape(n, 3), np.array(r.d, dtype=np.float64).T.reshape(n, 3),
            np.array(wt, dtype=np.float64).T.reshape(n, 3)[:, 0])


def eq12(c, x):
    """The paper's Eq. 12, verbatim: object point x in {C} → {I} coordinates."""
    R = np.asarray(c["lens_rotation"]); Ri = np.asarray(c["sensor_rotation"])
    r3 = R[:, 2]; ni = Ri[:, 2]
    mp, de, dhe, zo = c["pupil_magnification"], c["entrance_pupil_mm"], c["exit_pupil_mm"], c["sensor_distance_mm"]
    ti = np.array([0.0, 0.0, zo])
    A = R @ np.diag([1.0, 1.0, mp]) @ R.T
    v = A @ (x - de * r3)
    out = Ri.T @ (dhe * r3 - ti) + (ni[2] * zo - dhe * ni @ r3) / (ni @ v) * (Ri.T @ v)
    return out[:2]


def sensor_point(c, pos):
    """{I} coordinates and {C} point of film sample(s) (upright mapping of CONVENTIONS.md)."""
    W, H, p = c["width_px"], c["height_px"], c["pixel_pitch_mm"]
    xi = (0.5 * W - pos[..., 0] * W) * p
    yi = (pos[..., 1] * H - 0.5 * H) * p
    Ri = np.asarray(c["sensor_rotation"])
    xc = np.array([0.0, 0.0, c["sensor_distance_mm"]]) + np.outer(xi, Ri[:, 0]) + np.outer(yi, Ri[:, 1])
    return xi, yi, xc


def conjugate(c, xh):
    """Object conjugate of an image point (pupil lens formula in lens coordinates), homogeneous."""
    R = np.asarray(c["lens_rotation"])
    f, mp = c["focal_length_mm"], c["pupil_magnification"]
    E = c["entrance_pupil_mm"] * R[:, 2]; Eh = c["exit_pupil_mm"] * R[:, 2]
    q = R.T @ (xh - Eh)
    w = mp * f - q[2]
    p_h = np.array([f * q[0], f * q[1], f * q[2] / mp])  # p = p_h / w
    return R @ p_h + w * E, w


def test_tdist():
    t = np.array([0.3, 1.0, 2.5, 7.0])
    check(np.allclose(common.t_two_sided_p(t, 1), 1 - 2 / np.pi * np.arctan(t), atol=1e-10), "t dist ν=1 (Cauchy closed form)")
    check(np.allclose(common.t_two_sided_p(t, 2), 1 - t / np.sqrt(2 + t * t), atol=1e-10), "t dist ν=2 closed form")
    check(abs(common.t_two_sided_p(2.228139, 10) - 0.05) < 1e-5, "t dist: t_0.975(10) = 2.228139 gives p = 0.05")
    check(abs(common.sidak_alpha(0.01, 1) - 0.01) < 1e-15 and abs((1 - common.sidak_alpha(0.01, 1000)) ** 1000 - 0.99) < 1e-12, "Šidák level")


def test_pooled():
    """The pooled block tests of compare_batches: block sums against explicit loops; a null
    comparison passes; a 0.5 % brightness offset, invisible per pixel, fails the pooled levels."""
    x = np.arange(2 * 5 * 7 * 3, dtype=np.float64).reshape(2, 5, 7, 3)
    want = np.zeros((2, 2, 2, 3))
    for bi, (r0, r1) in enumerate(((0, 4), (4, 5))):
        for bj, (c0, c1) in enumerate(((0, 4), (4, 7))):
            want[:, bi, bj] = x[:, r0:r1, c0:c1].sum(axis=(1, 2))
    check(np.array_equal(common.block_sums(x, 4), want) and np.array_equal(common.block_sums(x, 0)[:, 0, 0], x.sum(axis=(1, 2))),
          "block sums (4x4 with partial edge blocks, whole image) equal explicit sums")
    rng = np.random.default_rng(12345)
    a = rng.normal(1.0, 0.05, size=(16, 40, 60, 3))
    b = rng.normal(1.0, 0.05, size=(16, 40, 60, 3))
    r0 = common.compare_batches(a, b)
    check(r0["passed"], f"null: two samples of one distribution pass ({r0['failing_tests']} of {r0['tests']} tests fail; "
                        f"false-alarm rate 1 %, this seed is fixed)")
    # Per pixel the offset is 0.005 / (0.05·√(2/16)) = 0.28 standard errors (invisible); over the
    # whole image (2400 pixels a channel) it is 0.28·√2400 = 14 standard errors.
    r1 = common.compare_batches(a * 1.005, b)
    lv = {l["block_px"]: l for l in r1["levels"]}
    check(not r1["passed"] and lv[1]["failing_tests"] == 0 and lv["image"]["failing_tests"] == 3,
          f"a 0.5 % offset fails the pooled tests only: failing per level "
          f"{[(l['block_px'], l['failing_tests']) for l in r1['levels']]}")


def test_geometry(mi, ps):
    # 2. centre sample → axis (untilted lens; tilted sensor pivots about its on-axis centre).
    c = cam(pupil_magnification=1.7, entrance_pupil_mm=-6.0, exit_pupil_mm=4.0, sensor_rotation=rot(4.0, -3.0).tolist(),
            radiometry="irradiance")
    s = make_sensor(mi, ps, c)
    o, d, _ = rays(mi, s, np.array([[0.5, 0.5]]), np.array([[0.5, 0.5]]))
    check(np.abs(o[0] - [0, 0, -6.0]).max() < 1e-5 and np.abs(d[0] - [0, 0, -1]).max() < 1e-6,
          f"centre sample → axis: o={o[0]}, d={d[0]}")

    # 3. chief rays vs Eq. 12, tilted lens about a pivot off the pupils, m_p ≠ 1, tilted sensor.
    c = cam(pupil_magnification=1.7, entrance_pupil_mm=-6.0, exit_pupil_mm=4.0, lens_rotation=rot(6.0, 3.0).tolist(),
            sensor_rotation=rot(-4.0, 2.0).tolist(), sensor_distance_mm=85.0 + 4.0, radiometry="irradiance",
            world_from_camera=np.eye(4).tolist())
    s = make_sensor(mi, ps, c)
    rng = np.random.default_rng(1)
    pos = rng.uniform(0.02, 0.98, (64, 2))
    o, d, _ = rays(mi, s, pos, np.full((64, 2), 0.5))
    xi, yi, _ = sensor_point(c, pos)
    err = 0.0
    for k in range(64):
        for dist in (150.0, 900.0):
            x = o[k] + dist * d[k]
            err = max(err, np.abs(eq12(c, x) - [xi[k], yi[k]]).max())
    # float32 kernel: positions ~1e3 mm carry ~1e-4 mm rounding; 1e-3 mm = 1/100 of a pixel.
    check(err < 1e-3, f"chief rays meet the sensor where Eq. 12 says (max error {err:.2e} mm)")

    # 4. all rays of a sensor point pass through its conjugate, real and "beyond infinity".
    for zo, label in ((4.0 + 1.7 * 50.0 + 12.0, "real conjugate"), (4.0 + 1.7 * 50.0 - 6.0, "sensor inside the rear focal length")):
        c2 = dict(c, sensor_distance_mm=zo)
        s = make_sensor(mi, ps, c2)
        pos = np.repeat(rng.uniform(0.05, 0.95, (6, 2)), 16, axis=0)
        ap = rng.uniform(0, 1, (pos.shape[0], 2))
        o, d, w = rays(mi, s, pos, ap)
        _, _, xc = sensor_point(c2, pos)
        worst = 0.0
        for k in range(pos.shape[0]):
            X, wx = conjugate(c2, xc[k])
            # Distance from X to the line (o, d), homogeneous: |(X − w o) × d| / |w|.
            worst = max(worst, np.linalg.norm(np.cross(X - wx * o[k], d[k])) / abs(wx))
        conj = [conjugate(c2, xc[k])[1] for k in range(pos.shape[0])]
        ok_w = np.all(w > 0)
        check(worst < 2e-2 and ok_w, f"rays pass through the conjugate ({label}, homogeneous w {min(conj):.1f}..{max(conj):.1f}, "
              f"w < 0 real, w > 0 virtual): "
              f"max miss {worst:.2e} mm")

    # 5. irradiance of a uniform white environment = disk form factor, untilted camera.
    a_ep = 5.0  # exit-pupil radius: h_e = 10, m_p = 1
    c = cam(radiometry="irradiance", entrance_pupil_diameter_mm=10.0, exit_pupil_mm=0.0, sensor_distance_mm=40.0,
            pixel_pitch_mm=0.5, width_px=32, height_px=24)
    scene = mi.load_dict({"type": "scene", "integrator": {"type": "path", "max_depth": 2},
                          "sensor": ps.sensor_dict(c, film(32, 24), {"type": "independent", "sample_count": 64}),
                          "env": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}}})
    K, spp = (4, 64) if mi.variant().startswith("scalar") else (8, 512)
    imgs = np.stack([np.array(mi.render(scene, spp=spp, seed=k))[:, :, 0] for k in range(K)])
    img, se = imgs.mean(0), imgs.std(0, ddof=1) / math.sqrt(K)
    # Pixel average of the form factor, 8 x 8 sub-samples per pixel.
    W, H, p, h = 32, 24, 0.5, 40.0
    sub = (np.arange(8) + 0.5) / 8
    cols = (np.arange(W)[:, None] + sub[None, :]).reshape(-1)
    rows = (np.arange(H)[:, None] + sub[None, :]).reshape(-1)
    X, Y = np.meshgrid((0.5 * W - cols) * p, (rows - 0.5 * H) * p)
    r2 = X * X + Y * Y
    F = 0.5 * (1 - (h * h + r2 - a_ep ** 2) / np.sqrt((h * h + r2 + a_ep ** 2) ** 2 - 4 * a_ep ** 2 * r2))
    expect = (F * (a_ep ** 2 + h * h) / a_ep ** 2).reshape(H, 8, W, 8).mean(axis=(1, 3))
    # One-sample t-test per pixel on the K batch means, Šidák-corrected at 1 % overall.
    pv = common.t_two_sided_p((img - expect) / se, K - 1)
    frac = float(np.mean(pv >= common.sidak_alpha(0.01, pv.size)))
    bias = float(np.mean(img / expect - 1))
    check(frac >= 0.995 and abs(bias) < 1e-3 and expect.min() < 0.9,
          f"irradiance = analytic disk form factor (corner {expect[0, 0]:.4f}, centre {expect[12, 16]:.4f}): "
          f"{100 * frac:.2f}% pixels pass, mean rel diff {100 * bias:+.3f}% (tolerance 0.1%, SE ~{np.mean(se / expect):.1e})")


def thinlens_scene(mi, ps, sensor, spp):
    """Cards at several depths, a back wall, a point light and an environment (mm)."""
    def rect(x, y, z, sx, sy, rgb):
        return {"type": "rectangle",
                "to_world": mi.ScalarTransform4f().translate([x, y, z]).scale([sx, sy, 1.0]),
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": rgb}}}
    return mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 3}, "sensor": sensor,
        "a": rect(-12.0, 6.0, -400.0, 10.0, 8.0, [0.8, 0.2, 0.1]),
        "b": rect(10.0, -6.0, -550.0, 14.0, 10.0, [0.1, 0.7, 0.2]),
        "c": rect(0.0, 15.0, -800.0, 30.0, 6.0, [0.2, 0.3, 0.9]),
        "wall": rect(0.0, 0.0, -1200.0, 400.0, 400.0, [0.6, 0.6, 0.6]),
        "light": {"type": "point", "position": [40.0, 60.0, -100.0], "intensity": {"type": "rgb", "value": 6e4}},
        "env": {"type": "constant", "radiance": {"type": "rgb", "value": 0.15}},
    })


def test_vs_thinlens(mi, ps):
    scalar = mi.variant().startswith("scalar")
    W, H = (32, 24) if scalar else (64, 48)
    K, spp = (8, 32) if scalar else (8, 64)
    f, de, dhe, he, uh = 50.0, -5.0, 3.0, 20.0, 55.0
    pitch = 0.1 * 64 / W
    c = cam(focal_length_mm=f, entrance_pupil_mm=de, exit_pupil_mm=dhe, entrance_pupil_diameter_mm=he,
            sensor_distance_mm=dhe + uh, pixel_pitch_mm=pitch, width_px=W, height_px=H, radiometry="radiance")
    smp = {"type": "independent", "sample_count": spp}
    pupil = ps.sensor_dict(c, film(W, H), smp)
    # thinlens at E, aperture h_e/2, focus f û/(û − f), tan(fov/2) = (W p / 2)/û; Mitsuba local
    # (x left, looking along +z) = {C} rotated by half a turn about y.
    fov = 2 * math.degrees(math.atan(0.5 * W * pitch / uh))

    def thin(fov_deg):
        to_world = mi.ScalarTransform4f().translate([0.0, 0.0, de]) @ mi.ScalarTransform4f().rotate([0, 1, 0], 180.0)
        return {"type": "thinlens", "to_world": to_world, "fov": fov_deg, "fov_axis": "x", "aperture_radius": he / 2,
                "focus_distance": f * uh / (uh - f), "near_clip": 1e-3, "far_clip": 1e9, "film": film(W, H), "sampler": smp}

    def batches(sensor):
        scene = thinlens_scene(mi, ps, sensor, spp)
        return np.stack([np.array(mi.render(scene, spp=spp, seed=1000 * k + 7))[:, :, :3] for k in range(K)])

    bp = batches(pupil)
    bt = batches(thin(fov))
    r = common.compare_batches(bp, bt)
    check(r["passed"],
          f"pupil sensor (radiance, m_p=1, d≠0) vs Mitsuba thinlens: {r['failing_tests']} of {r['tests']} pixel/block "
          f"tests fail (crosscheck's statistic, Šidák α=1%), mean rel diff {100 * r['mean_rel_diff']:+.3f}%")
    bw = batches(thin(fov * 1.03))
    rw = common.compare_batches(bp, bw)
    check(not rw["passed"],
          f"negative control (thinlens fov +3%) fails the crosscheck criterion: {rw['failing_tests']} tests fail, "
          f"mean rel diff {100 * rw['mean_rel_diff']:+.3f}% (must be > 0 failing tests)")


def write_mini_export(mi, d, kind):
    """A hand-written export: a 200 x 200 mm quad at z = −1000 facing +z, 2 x 2 texture
    TL red, TR green, BL blue, BR white (glTF uvs: v = 0 at the top edge y = +100)."""
    os.makedirs(os.path.join(d, "meshes"), exist_ok=True)
    os.makedirs(os.path.join(d, "textures"), exist_ok=True)
    P = [(-100, 100, -1000), (100, 100, -1000), (100, -100, -1000), (-100, -100, -1000)]
    UV = [(0, 0), (1, 0), (1, 1), (0, 1)]
    hdr = ("ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
           "property float u\nproperty float v\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n").encode()
    b = bytearray(hdr)
    for p, t in zip(P, UV):
        b += struct.pack("<5f", *p, *t)
    for f in [(0, 3, 2), (0, 2, 1)]:
        b += struct.pack("<B3i", 3, *f)
    open(os.path.join(d, "meshes/mesh_000.ply"), "wb").write(bytes(b))
    tex = np.array([[[1, 0, 0], [0, 1, 0]], [[0, 0, 1], [1, 1, 1]]], dtype=np.float32)
    common.write_exr(os.path.join(d, "textures/tex_000.exr"), tex)
    W, H, pitch, uh = 32, 32, 0.1, 52.0
    wfc = np.eye(4)
    camd = {"kind": kind, "radiometry": "radiance", "focal_length_mm": 50.0, "pupil_magnification": 1.0,
            "entrance_pupil_mm": 0.0, "exit_pupil_mm": 0.0, "entrance_pupil_diameter_mm": 0.0,
            "lens_rotation": np.eye(3).tolist(), "sensor_distance_mm": uh, "sensor_rotation": np.eye(3).tolist(),
            "pixel_pitch_mm": pitch, "width_px": W, "height_px": H, "world_from_camera": wfc.tolist()}
    if kind == "perspective":
        camd.update({"to_world": [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]],
                     "fov_deg": 2 * math.degrees(math.atan(0.5 * W * pitch / uh)), "fov_axis": "x",
                     "aperture_radius": 0.0, "focus_distance": None})
    doc = {"format": "tiltlens-mitsuba/1", "units": "mm", "film": {"width": W, "height": H},
           "integrator": {"max_depth_tiltlens": 1, "mitsuba_max_depth": 2, "spp": 16}, "environment": [1.0, 1.0, 1.0],
           "textures": [], "lights": [], "camera": camd,
           "shapes": [{"ply": "meshes/mesh_000.ply", "material": "quad", "has_normals": False, "has_uvs": True,
                       "two_sided": False, "reflectance": [1.0, 1.0, 1.0], "emission": [0, 0, 0],
                       "reflectance_texture": {"file": "textures/tex_000.exr", "wrap_s": "clamp_to_edge",
                                               "wrap_t": "clamp_to_edge", "filter": "nearest"}}]}
    json.dump(doc, open(os.path.join(d, "scene.json"), "w"))


def test_load_export(mi):
    import load_export

    # Under a white environment a diffuse surface shows its albedo (times 1).
    want = {"TL": [1, 0, 0], "TR": [0, 1, 0], "BL": [0, 0, 1], "BR": [1, 1, 1]}
    for kind in ("perspective", "pupil"):
        with tempfile.TemporaryDirectory() as d:
            write_mini_export(mi, d, kind)
            img = load_export.render(load_export.load(d, spp=64 if mi.variant().startswith("scalar") else 256))
        q = {"TL": img[8, 8], "TR": img[8, 23], "BL": img[23, 8], "BR": img[23, 23]}
        ok = all(np.abs(q[k] - want[k]).max() < 0.1 for k in want)
        check(ok, f"load_export {kind}: quadrants (texture v=0 top, +x right, +y up) "
              + ", ".join(f"{k}={np.round(q[k], 2).tolist()}" for k in want))


def test_zero_normals(mi):
    import load_export

    with tempfile.TemporaryDirectory() as d:
        write_mini_export(mi, d, "perspective")
        # Same quad, now with normals: triangle (0, 3, 2) (left/bottom half) all zero, the other
        # triangle's vertices 0 and 2 are shared, so give the right half its own vertices.
        P = [(-100, 100, -1000), (100, 100, -1000), (100, -100, -1000), (-100, -100, -1000)]
        N = [(0, 0, 0)] * 4 + [(0, 0, 1)] * 3
        P = P + [P[0], P[2], P[1]]
        verts = {k: np.array([p[i] for p in P], dtype=np.float32) for i, k in enumerate("xyz")}
        verts.update({k: np.array([n[i] for n in N], dtype=np.float32) for i, k in enumerate(("nx", "ny", "nz"))})
        faces = np.array([[0, 3, 2], [4, 5, 6]], dtype=np.int32)
        load_export.write_ply(os.path.join(d, "meshes/mesh_000.ply"), verts, faces)
        v2, f2 = load_export.read_ply(os.path.join(d, "meshes/mesh_000.ply"))
        # (write_ply drops the unused vertex 1, so compare the triangles' corners.)
        check(f2.shape == faces.shape and all(np.array_equal(v2[k][f2], verts[k][faces]) for k in verts),
              "read_ply(write_ply(mesh)) returns the same triangles")
        doc = json.load(open(os.path.join(d, "scene.json")))
        sh = doc["shapes"][0]
        sh.update({"has_normals": True, "has_uvs": False, "two_sided": True, "reflectance": [0.5, 0.5, 0.5]})
        del sh["reflectance_texture"]
        json.dump(doc, open(os.path.join(d, "scene.json"), "w"))
        parts = load_export.split_flat(d, sh["ply"])
        check([fn for _, fn in parts] == [False, True], f"split_flat: one smooth and one flat part ({parts})")
        img = load_export.render(load_export.load(d, spp=64))
    # Left-bottom triangle (flat) around pixel (row 24, col 6), right-top (smooth) around (6, 24).
    lo, hi = img[24, 6], img[6, 24]
    check(np.abs(lo - 0.5).max() < 0.05 and np.abs(hi - 0.5).max() < 0.05,
          f"zero-normal (flat) and smooth triangles both show albedo 0.5: {np.round(lo, 3).tolist()}, {np.round(hi, 3).tolist()}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variant", default="auto")
    args = ap.parse_args()
    variant = common.pick_variant(args.variant)
    import mitsuba as mi
    import pupil_sensor as ps

    ps.register()
    print(f"variant: {variant}")
    test_tdist()
    test_pooled()
    test_geometry(mi, ps)
    test_vs_thinlens(mi, ps)
    test_load_export(mi)
    test_zero_normals(mi)
    if FAILS:
        print(f"{len(FAILS)} check(s) failed")
        return 1
    print("all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
