"""`tiltlens.optics` against the JSON commands of the binary (identical numbers), and the
wheel's `tiltlens` console script against the binary."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

import tiltlens
from tiltlens import optics
from conftest import REPO, run_cli

MP2 = str(REPO / "scenes" / "lenses" / "paper_f24_mp2.toml")
MP1 = str(REPO / "scenes" / "lenses" / "paper_f24_mp1.toml")
IDEAL = {"focal_length_mm": 24, "entrance_pupil_mm": 0, "exit_pupil_mm": -8, "entrance_pupil_diameter_mm": 10}
GRID = {"pixel_pitch_mm": 0.00178, "width_px": 3380, "height_px": 2800}


def cli_json(tmp_path, command, req):
    p = tmp_path / "req.json"
    p.write_text(json.dumps(req))
    return json.loads(run_cli(command, str(p)).stdout)


def test_image_points_equal_the_cli(tmp_path):
    lens = {"prescription": MP2, "tilt_x_deg": 8}
    sensor = {"distance_mm": 40, "tilt_x_deg": 5, **GRID}
    pts = np.array([[0, 0, -1000], [-70, 20, -800], [35.5, -12.25, -1234.5]], dtype=np.float64)
    want = cli_json(tmp_path, "image-points", {"lens": lens, "sensor": sensor, "points_mm": pts.tolist()})
    got = optics.image_points(pts, lens, sensor)
    assert got["image_points_mm"].shape == (3, 2)
    assert np.array_equal(got["image_points_mm"], np.array(want["image_points_mm"]))
    assert np.array_equal(got["image_points_px"], np.array(want["image_points_px"]))
    assert np.array_equal(got["traced_image_points_mm"], np.array(want["traced_image_points_mm"], dtype=float))
    assert got["lens"] == want["lens"]
    # The README's figure, so that equal-but-wrong answers on both sides would still fail.
    assert abs(got["image_points_mm"][0, 1] - 1.37494241782488) < 1e-12


def test_focus_returns_every_root_as_the_cli(tmp_path):
    lens = {"prescription": MP2}
    plane = {"distance_mm": -504, "tilt_x_deg": 30}
    want = cli_json(tmp_path, "focus", {"lens": lens, "object_plane": plane, "solve": "lens_tilt", "sensor": {"tilt_x_deg": 0}})
    got = optics.focus(lens, plane, solve="lens_tilt", sensor={"tilt_x_deg": 0})
    assert len(got) == len(want["solutions"]) >= 1
    for g, w in zip(got, want["solutions"]):
        for k, v in w.items():
            assert np.array_equal(np.asarray(g[k]), np.asarray(v)), k
    # A small-m_p lens whose object tilt is reached by two lens tilts (README: "all are returned").
    small = {"focal_length_mm": 24, "pupil_magnification": 0.5, "entrance_pupil_mm": 0, "exit_pupil_mm": -8, "entrance_pupil_diameter_mm": 10}
    plane2 = {"distance_mm": -504, "tilt_x_deg": 60}
    want2 = cli_json(tmp_path, "focus", {"lens": small, "object_plane": plane2, "solve": "lens_tilt"})
    got2 = optics.request("focus", {"lens": small, "object_plane": plane2, "solve": "lens_tilt"})
    assert got2 == want2
    s = optics.focus(IDEAL, {"distance_mm": -1000, "tilt_x_deg": 10}, solve="sensor")
    w = cli_json(tmp_path, "focus", {"lens": IDEAL, "object_plane": {"distance_mm": -1000, "tilt_x_deg": 10}, "solve": "sensor"})
    assert len(s) == 1 and s[0]["sensor_distance_mm"] == w["solutions"][0]["sensor_distance_mm"]


def test_homography_equals_the_cli(tmp_path):
    sensor = {"distance_mm": 16.776, **GRID}
    req = {"lens": IDEAL, "sensor": sensor, "from_lens_pose": {"tilt_x_deg": 8}, "to_lens_pose": {"tilt_x_deg": 0}}
    want = cli_json(tmp_path, "homography", req)
    got = optics.homography(IDEAL, sensor, {"tilt_x_deg": 8}, {"tilt_x_deg": 0})
    assert got["depth_independent"] is True is want["depth_independent"]
    assert np.array_equal(got["homography_mm"], np.array(want["homography_mm"]))
    assert np.array_equal(got["homography_px"], np.array(want["homography_px"]))
    assert abs(got["homography_mm"][0][0] - 1.00315) < 1e-5  # the README's figure


def test_lens_analysis_equals_the_cli():
    want = json.loads(run_cli("lens", MP1).stdout)
    assert optics.lens_analysis(MP1) == want


def test_optics_errors_name_the_key(tmp_path):
    with pytest.raises(tiltlens.SceneError, match="pupil_magnification"):
        optics.image_points([[0, 0, -1000]], {**IDEAL, "pupil_magnification": -2}, {"distance_mm": 30})
    with pytest.raises(tiltlens.SceneError, match="points_mm"):
        optics.image_points(np.zeros((2, 2)), IDEAL, {"distance_mm": 30})
    with pytest.raises(tiltlens.SceneError, match="solve"):
        optics.focus(IDEAL, {"distance_mm": -500}, solve="everything")
    with pytest.raises(tiltlens.SceneError, match="nope.toml"):
        optics.lens_analysis(tmp_path / "nope.toml")
    with pytest.raises(tiltlens.SceneError, match="points_mm"):
        optics.image_points([[0, 0, float("nan")]], IDEAL, {"distance_mm": 30})


def console_script():
    exe = shutil.which("tiltlens", path=os.path.dirname(sys.executable))
    if exe is None:
        pytest.fail("the wheel's `tiltlens` console script is not installed beside this Python")
    return exe


def test_console_script_is_the_cli(tmp_path):
    exe = console_script()
    v = subprocess.run([exe, "--version"], capture_output=True, text=True)
    assert v.returncode == 0 and v.stdout.strip() == run_cli("--version").stdout.strip()
    req = tmp_path / "r.json"
    req.write_text(json.dumps({"lens": IDEAL, "sensor": {"distance_mm": 30}, "points_mm": [[1, 2, -900]]}))
    a = subprocess.run([exe, "image-points", str(req)], capture_output=True, text=True)
    assert a.returncode == 0 and a.stdout == run_cli("image-points", str(req)).stdout
    bad = tmp_path / "bad.toml"
    bad.write_text("[render]\nspp = 0\n")
    e = subprocess.run([exe, "render", str(bad), "--quiet"], capture_output=True, text=True)
    assert e.returncode == 1 and "render.spp" in e.stderr
    u = subprocess.run([exe, "no-such-command"], capture_output=True, text=True)
    assert u.returncode == 2  # clap's usage error status, as the binary


def test_console_script_ends_quietly_on_a_closed_pipe():
    # `tiltlens lens X | head -1`: the reader goes away. Python ignores SIGPIPE, which would make
    # Rust's println! panic; the console script restores the default, so it ends without a word.
    p = subprocess.Popen([console_script(), "lens", MP1], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # closed before the program writes anything
    err = p.stderr.read().decode()
    rc = p.wait()
    assert "panicked" not in err and "Traceback" not in err, err
    assert rc in (0, -13), rc  # -13: ended by SIGPIPE (0 if it wrote before the close took effect)
