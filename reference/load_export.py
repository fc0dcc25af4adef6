"""Build a Mitsuba 3 scene from a tiltlens export directory (`tiltlens export-mitsuba`, schema in
src/mitsuba_export.rs).

Mapping (each choice measured or documented in shared/MITSUBA-NOTES.md):
- one `ply` shape per exported mesh; `face_normals` when the export has no vertex normals (else
  Mitsuba would invent smooth normals); `diffuse` BSDF, inside `twosided` when two_sided;
- flat triangles inside a mesh with normals: tiltlens gives vertices of primitives without
  normals the zero normal, meaning "flat: use the geometric normal" (Scene::shading_normal), and
  the export writes those zeros. Mitsuba would normalise a zero interpolated normal to NaN (the
  triangle renders black), so a mesh whose triangles have all-zero vertex normals is rendered
  with `face_normals`, or split into a smooth and a flat PLY when it mixes both (split_flat);
- textures: the exported linear float32 EXR, times the material factor (done in numpy, float32,
  as tiltlens multiplies), as a `bitmap` with `raw: True`; wrap `repeat`/`mirror`/`clamp`,
  filter `nearest`/`bilinear`. UVs need no flip: Mitsuba's PLY + bitmap lookup puts v = 0 at
  the top row, which is the glTF/tiltlens convention (checked in test_pupil_sensor.py);
- emission: `area` emitter (one-sided, front = counter-clockwise face, as in tiltlens);
- lights: `point`, `spot` (cutoff = outer cone, beam_width = inner cone), `directional`;
  environment: `constant`, or `envmap` for an environment map (same axes; rotation about +y);
- film `hdrfilm` with a box filter and rgb pixels; `independent` sampler; `path` integrator with
  `mitsuba_max_depth` (= tiltlens depth + 1);
- camera: Mitsuba's `thinlens`/`perspective` when the export says it is exact (far_clip raised:
  the scene is in mm), else the `tiltlens_pupil` plugin of pupil_sensor.py.

Known differences that cannot be expressed and are reported as warnings: two-sided emitters
(Mitsuba's area light is one-sided), different wrap modes along s and t (Mitsuba's bitmap has
one), and the spot-light transition between the inner and outer cone (Mitsuba's `spot` falls off
linearly in angle, glTF's smoothly in cos; cross-check scenes should use inner ≈ outer).
"""

import json
import os
import warnings

import mitsuba as mi
import numpy as np

import pupil_sensor

WRAP = {"repeat": "repeat", "mirrored_repeat": "mirror", "clamp_to_edge": "clamp"}
FAR_CLIP_MM = 1e9


def read_export(export_dir):
    with open(os.path.join(export_dir, "scene.json")) as f:
        doc = json.load(f)
    if doc.get("format") != "tiltlens-mitsuba/1":
        raise ValueError(f"{export_dir}/scene.json: format {doc.get('format')!r}, expected 'tiltlens-mitsuba/1'")
    return doc


def read_ply(path):
    """(vertex properties as a dict of float32 arrays, faces (F, 3) int32) of a binary
    little-endian PLY as the exporter writes it (float vertex properties, uchar/int triangle list)."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    props, nv, nf = [], 0, 0
    for line in data[:end].decode("ascii").splitlines():
        w = line.split()
        if w[:2] == ["element", "vertex"]:
            nv = int(w[2])
        elif w[:2] == ["element", "face"]:
            nf = int(w[2])
        elif w[:2] == ["property", "float"]:
            props.append(w[2])
        elif w[:1] == ["format"] and w[1] != "binary_little_endian":
            raise ValueError(f"{path}: only binary_little_endian PLY is read here")
        elif w[:2] == ["property", "list"] and w[2:4] != ["uchar", "int"]:
            raise ValueError(f"{path}: face list must be `uchar int`")
    verts = np.frombuffer(data, dtype="<f4", count=nv * len(props), offset=end).reshape(nv, len(props))
    rec = np.frombuffer(data, dtype=np.dtype([("n", "u1"), ("i", "<i4", 3)]), count=nf, offset=end + verts.nbytes)
    if nf and not np.all(rec["n"] == 3):
        raise ValueError(f"{path}: only triangles are supported")
    return {p: verts[:, k].copy() for k, p in enumerate(props)}, rec["i"].astype(np.int32)


def write_ply(path, verts, faces):
    """Write a binary little-endian PLY (inverse of read_ply), compacting unused vertices."""
    used, inv = np.unique(faces.reshape(-1), return_inverse=True)
    faces = inv.reshape(-1, 3).astype("<i4")
    names = list(verts)
    header = "ply\nformat binary_little_endian 1.0\n" + f"element vertex {used.size}\n"
    header += "".join(f"property float {n}\n" for n in names)
    header += f"element face {faces.shape[0]}\nproperty list uchar int vertex_indices\nend_header\n"
    vdata = np.stack([verts[n][used] for n in names], axis=1).astype("<f4")
    rec = np.zeros(faces.shape[0], dtype=np.dtype([("n", "u1"), ("i", "<i4", 3)]))
    rec["n"], rec["i"] = 3, faces
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(vdata.tobytes())
        f.write(rec.tobytes())


def split_flat(export_dir, ply_rel):
    """[(ply path, face_normals)] reproducing tiltlens's shading of one exported mesh with vertex
    normals: triangles whose three vertex normals are all zero are flat (see the module docs)."""
    path = os.path.join(export_dir, ply_rel)
    verts, faces = read_ply(path)
    if not all(k in verts for k in ("nx", "ny", "nz")):
        return [(path, True)]
    zero = (verts["nx"] == 0) & (verts["ny"] == 0) & (verts["nz"] == 0)
    flat = zero[faces].all(axis=1)
    if not flat.any():
        return [(path, False)]
    if flat.all():
        return [(path, True)]
    stem = os.path.splitext(path)[0]
    smooth_p, flat_p = stem + ".smooth.ply", stem + ".flat.ply"
    write_ply(smooth_p, verts, faces[~flat])
    write_ply(flat_p, {k: v for k, v in verts.items() if k not in ("nx", "ny", "nz")}, faces[flat])
    return [(smooth_p, False), (flat_p, True)]


def _rgb(v):
    return {"type": "rgb", "value": [float(x) for x in v]}


def _texture(export_dir, ref, factor, cache):
    path = os.path.join(export_dir, ref["file"])
    if path not in cache:
        cache[path] = np.array(mi.Bitmap(path), dtype=np.float32)[:, :, :3]
    data = cache[path] * np.asarray(factor, dtype=np.float32)[None, None, :]
    if ref["wrap_s"] != ref["wrap_t"]:
        warnings.warn(f"{ref['file']}: wrap_s={ref['wrap_s']} != wrap_t={ref['wrap_t']}; Mitsuba's bitmap has one wrap mode, using wrap_s")
    return {
        "type": "bitmap",
        "bitmap": mi.Bitmap(np.ascontiguousarray(data)),
        "raw": True,
        "filter_type": "nearest" if ref["filter"] == "nearest" else "bilinear",
        "wrap_mode": WRAP[ref["wrap_s"]],
    }


def camera_dict(doc, film, sampler, camera="auto", override=None):
    """The sensor: 'auto' = the built-in camera when exact, else the pupil plugin; 'pupil' forces
    the plugin; 'builtin' requires the built-in. `override` changes pupil-camera keys
    (used by crosscheck --wrong-camera)."""
    cam = doc["camera"]
    kind = cam["kind"]
    if camera == "builtin" and kind == "pupil":
        raise ValueError("this camera has no exact Mitsuba built-in equivalent (kind = pupil)")
    if camera in ("auto", "builtin") and kind in ("thinlens", "perspective") and not override:
        d = {
            "type": kind,
            "to_world": mi.ScalarTransform4f(np.asarray(cam["to_world"], dtype=np.float64).tolist()),
            "fov": float(cam["fov_deg"]),
            "fov_axis": cam["fov_axis"],
            "near_clip": 1e-3,
            "far_clip": FAR_CLIP_MM,
            "film": film,
            "sampler": sampler,
        }
        if kind == "thinlens":
            d["aperture_radius"] = float(cam["aperture_radius"])
            d["focus_distance"] = float(cam["focus_distance"])
        return d
    pupil_sensor.register()
    return pupil_sensor.sensor_dict(cam, film, sampler, override)


def scene_dict(export_dir, spp=None, seed=0, camera="auto", override=None, max_depth=None, integrator=None):
    """A dict for mi.load_dict. `spp`/`max_depth` default to the export's values."""
    doc = read_export(export_dir)
    spp = int(spp if spp is not None else doc["integrator"]["spp"])
    depth = int(max_depth if max_depth is not None else doc["integrator"]["mitsuba_max_depth"])
    film = {
        "type": "hdrfilm",
        "width": int(doc["film"]["width"]),
        "height": int(doc["film"]["height"]),
        "rfilter": {"type": "box"},
        "pixel_format": "rgb",
        "component_format": "float32",
    }
    sampler = {"type": "independent", "sample_count": spp, "seed": int(seed)}
    out = {
        "type": "scene",
        "integrator": integrator or {"type": "path", "max_depth": depth, "hide_emitters": False},
        "sensor": camera_dict(doc, film, sampler, camera, override),
    }
    cache = {}
    for i, s in enumerate(doc["shapes"]):
        refl = _texture(export_dir, s["reflectance_texture"], s["reflectance"], cache) if "reflectance_texture" in s else _rgb(s["reflectance"])
        bsdf = {"type": "diffuse", "reflectance": refl}
        if s.get("two_sided", False):
            bsdf = {"type": "twosided", "material": bsdf}
        parts = split_flat(export_dir, s["ply"]) if s.get("has_normals", False) else [(os.path.join(export_dir, s["ply"]), True)]
        emissive = "emission_texture" in s or any(float(x) > 0 for x in s.get("emission", [0, 0, 0]))
        if emissive and s.get("two_sided", False):
            warnings.warn(f"{s['ply']}: two-sided emission; Mitsuba's area emitter emits from the front face only")
        for j, (ply, face_normals) in enumerate(parts):
            shape = {"type": "ply", "filename": ply, "face_normals": face_normals, "bsdf": bsdf}
            if emissive:
                rad = _texture(export_dir, s["emission_texture"], s["emission"], cache) if "emission_texture" in s else _rgb(s["emission"])
                shape["emitter"] = {"type": "area", "radiance": rad}
            out[f"shape_{i:03}_{j}"] = shape
    for i, l in enumerate(doc["lights"]):
        t = l["type"]
        if t == "point":
            out[f"light_{i:03}"] = {"type": "point", "position": [float(x) for x in l["position"]], "intensity": _rgb(l["intensity"])}
        elif t == "spot":
            p = np.asarray(l["position"], dtype=np.float64)
            d = np.asarray(l["direction"], dtype=np.float64)
            d = d / np.linalg.norm(d)
            up = [0.0, 1.0, 0.0] if abs(d[1]) < 0.9 else [1.0, 0.0, 0.0]
            inner, outer = float(l["inner_cone_deg"]), float(l["outer_cone_deg"])
            if outer - inner > 1e-3:
                warnings.warn(f"spot light {i}: inner {inner:.3f}° < outer {outer:.3f}°; Mitsuba's fall-off profile in between differs from tiltlens's")
            out[f"light_{i:03}"] = {
                "type": "spot",
                "to_world": mi.ScalarTransform4f().look_at(origin=p.tolist(), target=(p + d).tolist(), up=up),
                "intensity": _rgb(l["intensity"]),
                "cutoff_angle": outer,
                "beam_width": min(inner, outer),
            }
        elif t == "directional":
            out[f"light_{i:03}"] = {"type": "directional", "direction": [float(x) for x in l["direction"]], "irradiance": _rgb(l["irradiance"])}
        else:
            raise ValueError(f"{export_dir}/scene.json: unknown light type {t!r}")
    env = [float(x) for x in doc.get("environment", [0, 0, 0])]
    emap = doc.get("environment_map")
    if emap:
        # tiltlens's map frame is Mitsuba's envmap frame (test_envmap_orientation.py); its
        # rotation about +y is Mitsuba's right-handed rotate. Mitsuba filters bilinearly,
        # tiltlens takes the nearest texel (equal for maps smooth at texel scale).
        data = np.array(mi.Bitmap(os.path.join(export_dir, emap["file"])), dtype=np.float32)[:, :, :3]
        out["environment"] = {
            "type": "envmap",
            "bitmap": mi.Bitmap(np.ascontiguousarray(data)),
            "to_world": mi.ScalarTransform4f().rotate([0, 1, 0], float(emap["rotation_deg"])),
        }
    elif any(x > 0 for x in env):
        out["environment"] = {"type": "constant", "radiance": _rgb(env)}
    return out


def load(export_dir, **kw):
    return mi.load_dict(scene_dict(export_dir, **kw))


def render(scene, spp=None, seed=0):
    """Linear (H, W, 3) float32 image."""
    img = mi.render(scene, spp=spp, seed=seed) if spp is not None else mi.render(scene, seed=seed)
    return np.array(img, dtype=np.float32)[:, :, :3]
