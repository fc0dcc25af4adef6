"""Scenes and renders from Python against the command line: the dict form parses to the same
scene as the TOML file, renders are bit-identical to the CLI's EXR, properties re-pose the
camera exactly as the scene keys do, errors name the key, and the GIL is released."""

import json
import threading
import time
import tomllib

import numpy as np
import pytest

import tiltlens
from conftest import SCENES, run_cli

TINY = SCENES / "tests" / "tiny_sweep.toml"  # 48 x 36 px, 4 spp: fast


def tiny_dict():
    with open(TINY, "rb") as f:
        return tomllib.load(f)


def exr_rgb(path):
    ch = tiltlens.read_exr(path)
    return np.stack([ch["R"], ch["G"], ch["B"]], axis=-1), ch


def test_dict_scene_renders_the_same_bytes_as_the_toml_scene():
    a = tiltlens.Scene.load(TINY).render(spp=4, seed=1)
    b = tiltlens.Scene.from_dict(tiny_dict(), base_dir=TINY.parent).render(spp=4, seed=1)
    assert a.rgb.dtype == np.float32 and a.rgb.shape == (36, 48, 3)
    assert a.rgb.tobytes() == b.rgb.tobytes()
    assert a.layers["depth"].tobytes() == b.layers["depth"].tobytes()
    assert a.layers["variance"].tobytes() == b.layers["variance"].tobytes()
    # The image is not trivially empty (a test that could pass on zeros would prove nothing).
    assert a.rgb.max() > 0.1


def test_render_equals_the_cli_exr(tmp_path):
    out = tmp_path / "r.exr"
    run_cli("render", str(TINY), "-o", str(out), "--spp", "8", "--seed", "5", "--quiet")
    cli_rgb, ch = exr_rgb(out)
    r = tiltlens.Scene.load(TINY).render(spp=8, seed=5, layers=("depth", "variance"))
    # Bit-identical (the same library call; EXR float32 stores the values exactly).
    assert r.rgb.tobytes() == cli_rgb.tobytes()
    # tiny_sweep.toml has no [output] layers, so the CLI EXR holds RGB only; compare the layers
    # against a scene that asks for them.
    side = json.loads(out.with_suffix(".json").read_text())
    for k in ("camera", "render_settings", "triangles", "exposure", "exr_scale", "png_exposure"):
        assert r.metadata[k] == side[k], k
    assert r.metadata["result"]["spp"] == side["result"]["spp"] == 8


def test_layers_equal_the_cli_exr_layers(tmp_path):
    d = tiny_dict()
    d["output"] = {"layers": ["depth", "variance", "normal", "position"], "path": str(tmp_path / "l.exr")}
    toml_path = tmp_path / "layers.toml"
    # The TOML the dict form becomes, written beside absolute texture paths.
    for q in d["quad"]:
        q["texture"] = str((TINY.parent / q["texture"]).resolve())
    toml_path.write_text(tiltlens.Scene.dict_to_toml(d))
    run_cli("render", str(toml_path), "--spp", "4", "--quiet")
    _, ch = exr_rgb(tmp_path / "l.exr")
    r = tiltlens.Scene.from_dict(d).render(spp=4, layers=("depth", "variance", "normal", "position"))
    assert r.layers["depth"].tobytes() == ch["Z"].tobytes()
    for name, chans in (("variance", "variance.R variance.G variance.B"), ("normal", "N.x N.y N.z"), ("position", "P.x P.y P.z")):
        want = np.stack([ch[c] for c in chans.split()], axis=-1)
        assert r.layers[name].tobytes() == want.tobytes(), name
    # Both planes are seen (400 mm and 1000 mm away; measured 410-1017 mm): the layer is depth.
    z = r.layers["depth"]
    assert z.min() < 500 and z.max() > 900


def test_seed_spp_threads():
    s = tiltlens.Scene.load(TINY)
    a = s.render(spp=4, seed=0, threads=1)
    b = s.render(spp=4, seed=0, threads=2)
    assert a.rgb.tobytes() == b.rgb.tobytes()  # never depends on the thread count
    c = s.render(spp=4, seed=1)
    assert a.rgb.tobytes() != c.rgb.tobytes()  # the seed does change the noise
    s.spp, s.seed = 4, 1
    assert s.render().rgb.tobytes() == c.rgb.tobytes()  # properties = arguments
    assert s.render_settings["spp"] == 4 and s.render_settings["seed"] == 1


@pytest.mark.parametrize(
    "prop,table,key,value",
    [
        ("tilt_x_deg", "lens", "tilt_x_deg", 3.0),
        ("tilt_y_deg", "lens", "tilt_y_deg", -2.5),
        ("sensor_tilt_x_deg", "sensor", "tilt_x_deg", 4.0),
        ("sensor_tilt_y_deg", "sensor", "tilt_y_deg", 1.5),
    ],
)
def test_pose_properties_equal_the_scene_keys(prop, table, key, value):
    d = tiny_dict()
    d["camera"][table][key] = value
    want = tiltlens.Scene.from_dict(d, base_dir=TINY.parent).render(spp=4)
    s = tiltlens.Scene.load(TINY)
    untilted = s.render(spp=4)
    setattr(s, prop, value)
    assert getattr(s, prop) == value
    got = s.render(spp=4)
    assert got.rgb.tobytes() == want.rgb.tobytes()
    assert got.rgb.tobytes() != untilted.rgb.tobytes()
    assert got.metadata["camera"] == want.metadata["camera"]


def test_pivot_property_equals_the_pivot_key():
    d = tiny_dict()
    # Pivot at the entrance pupil (10 mm behind the lens reference point), then tilted: the
    # same camera as the scene keys pivot = "entrance_pupil" + tilt_x_deg.
    d["camera"]["lens"]["pivot"] = "entrance_pupil"
    d["camera"]["lens"]["tilt_x_deg"] = 5.0
    want = tiltlens.Scene.from_dict(d, base_dir=TINY.parent).render(spp=4)
    s = tiltlens.Scene.load(TINY)
    s.pivot_from_reference_mm = s.entrance_pupil_from_reference_mm
    s.tilt_x_deg = 5.0
    got = s.render(spp=4)
    np.testing.assert_allclose(got.rgb, want.rgb, rtol=0, atol=0)


def test_errors_name_the_key(tmp_path):
    d = tiny_dict()
    d["render"]["spp"] = 0
    with pytest.raises(tiltlens.SceneError, match=r"render\.spp"):
        tiltlens.Scene.from_dict(d, base_dir=TINY.parent)
    d = tiny_dict()
    d["camera"]["lens"]["focal_lenght_mm"] = 24.0
    with pytest.raises(tiltlens.SceneError, match="focal_lenght_mm"):
        tiltlens.Scene.from_dict(d, base_dir=TINY.parent)
    d = tiny_dict()
    d["quad"][0]["texture"] = "no_such_texture.png"
    with pytest.raises(tiltlens.SceneError, match="no_such_texture.png"):
        tiltlens.Scene.from_dict(d, base_dir=TINY.parent)
    d = tiny_dict()
    d["camera"]["sensor"]["width_px"] = float("nan")
    with pytest.raises(tiltlens.SceneError, match="width_px"):
        tiltlens.Scene.from_dict(d, base_dir=TINY.parent)
    d = tiny_dict()
    d["camera"]["lens"]["exit_pupil_mm"] = None
    with pytest.raises(tiltlens.SceneError, match=r"camera\.lens\.exit_pupil_mm"):
        tiltlens.Scene.from_dict(d, base_dir=TINY.parent)
    with pytest.raises(tiltlens.SceneError, match="missing.toml"):
        tiltlens.Scene.load(tmp_path / "missing.toml")
    s = tiltlens.Scene.load(TINY)
    with pytest.raises(tiltlens.SceneError, match=r"render\.spp"):
        s.spp = 0
    with pytest.raises(tiltlens.SceneError, match=r"camera\.lens\.tilt_x_deg"):
        s.tilt_x_deg = 95.0
    with pytest.raises(tiltlens.SceneError, match=r"camera\.sensor\.tilt_y_deg"):
        s.sensor_tilt_y_deg = float("inf")
    with pytest.raises(tiltlens.SceneError, match="pivot_from_reference_mm"):
        s.pivot_from_reference_mm = float("nan")
    with pytest.raises(tiltlens.SceneError, match="layers"):
        s.render(layers=("depht",))
    # A failed setter leaves the scene as it was.
    assert s.tilt_x_deg == 0.0 and s.spp == 4
    assert issubclass(tiltlens.SceneError, Exception)


def test_relative_paths_resolve_against_base_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the default base_dir: the textures are not here
    with pytest.raises(tiltlens.SceneError, match="checker.png"):
        tiltlens.Scene.from_dict(tiny_dict())
    monkeypatch.chdir(TINY.parent)
    assert tiltlens.Scene.from_dict(tiny_dict()).width == 48


def test_gil_is_released_during_render():
    # cards_small: 211 x 175 px; at 64 spp a render takes well over 0.2 s on one core.
    s = tiltlens.Scene.load(SCENES / "tests" / "cards_small.toml")
    ticks = []
    stop = threading.Event()

    def counter():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.002)

    t = threading.Thread(target=counter)
    t.start()
    time.sleep(0.05)
    t0 = time.perf_counter()
    s.render(spp=64, threads=1, layers=())
    t1 = time.perf_counter()
    stop.set()
    t.join()
    inside = [x for x in ticks if t0 + 0.02 < x < t1 - 0.02]
    # With the GIL held the counter cannot run between t0 and t1 at all: 0 ticks (checked with a
    # GIL-holding C call, sum(range(6e7)): 0 ticks in 2.5 s). Released, it ticks every ~2 ms
    # (> 80 in 0.2 s); 10 ticks leaves room for a loaded machine's scheduling.
    assert t1 - t0 > 0.2, f"render too short ({t1 - t0:.3f} s) to test the GIL"
    assert len(inside) >= 10, (len(inside), t1 - t0)


def test_progress_callback_runs_on_the_calling_thread():
    s = tiltlens.Scene.load(SCENES / "tests" / "cards_small.toml")
    calls = []
    me = threading.get_ident()
    r = s.render(spp=16, threads=1, layers=(), progress=lambda e: calls.append((e, threading.get_ident())), progress_interval_s=0.02)
    assert len(calls) >= 1
    assert all(tid == me for _, tid in calls)
    el = [e for e, _ in calls]
    assert el == sorted(el)
    plain = s.render(spp=16, layers=())
    assert r.rgb.tobytes() == plain.rgb.tobytes()  # progress changes nothing in the image

    def boom(_):
        raise ValueError("from the callback")

    with pytest.raises(ValueError, match="from the callback"):
        s.render(spp=4, progress=boom, progress_interval_s=0.01)
