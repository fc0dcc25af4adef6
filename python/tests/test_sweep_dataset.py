"""Sweeps, fusion and the dataset reader against the command line: `Scene.sweep` gives the
frames, ground truth, homographies and manifest that `tiltlens sweep` writes, `tiltlens.fuse`
the omnifocus images of `tiltlens fuse`, and `Dataset` reads them back."""

import json

import numpy as np
import pytest

import tiltlens
from conftest import SCENES, run_cli

TINY = SCENES / "tests" / "tiny_sweep.toml"  # 3 frames of 48 x 36 px, pinhole + ground truth


@pytest.fixture(scope="module")
def cli_dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("ds") / "tiny"
    run_cli("sweep", str(TINY), "--out", str(d), "--spp", "4", "--seed", "2", "--quiet")
    run_cli("fuse", str(d), "--quiet")
    return d


@pytest.fixture(scope="module")
def py_sweep():
    return tiltlens.Scene.load(TINY).sweep(spp=4, seed=2)  # the scene's own [sweep] table


def test_sweep_equals_tiltlens_sweep(cli_dataset, py_sweep):
    ds = tiltlens.Dataset(cli_dataset)
    r = py_sweep
    assert len(ds) == 3 and r.stack.shape == (3, 36, 48, 3)
    for k in range(len(ds)):
        f = ds[k]
        assert f["rgb"].tobytes() == r.stack[k].tobytes(), k
        assert f["depth"].tobytes() == r.layers["depth"][k].tobytes(), k
        assert f["variance"].tobytes() == r.layers["variance"][k].tobytes(), k
        assert f["gt_depth"].tobytes() == r.depth[k].tobytes(), k
        assert f["gt_coc"].tobytes() == r.coc[k].tobytes(), k
        assert np.array_equal(f["homography"], r.homographies[k])
        assert f["value"] == r.values[k]
    assert np.array_equal(ds.homographies, r.homographies)
    assert ds.pinhole().tobytes() == r.pinhole.tobytes()
    ref = tiltlens.read_exr(cli_dataset / "ground_truth" / "reference.exr")
    assert ref["Z"].tobytes() == r.reference_depth.tobytes()
    assert ref["coc_px"].tobytes() == r.reference_coc.tobytes()
    # The frames differ (a sweep that rendered one pose three times would pass the above).
    assert r.stack[0].tobytes() != r.stack[2].tobytes()


def test_manifest_equals_the_written_one(cli_dataset, py_sweep):
    disk = json.loads((cli_dataset / "manifest.json").read_text())
    mem = dict(py_sweep.manifest)
    assert "in_memory" in mem
    mem.pop("in_memory")
    # Timings and the contact sheet (not made in memory) differ by nature.
    for m in (disk, mem):
        m.pop("contact_sheet", None)
        for f in m["frames"]:
            f.pop("render_time_s")
    assert mem == disk


def test_sweep_arguments_equal_the_table(py_sweep):
    s = tiltlens.Scene.load(TINY)
    r = s.sweep(angles_deg=[-4.0, 0.0, 4.0], axis="x", ground_truth=True, pinhole_reference=True, spp=4, seed=2)
    assert r.stack.tobytes() == py_sweep.stack.tobytes()
    assert np.array_equal(r.homographies, py_sweep.homographies)
    y = s.sweep(angles_deg=np.array([-4.0, 4.0]), axis="y", ground_truth=False, spp=4, seed=2)
    assert y.stack.shape == (2, 36, 48, 3) and y.depth is None and y.pinhole is None
    assert y.manifest["sweep"]["tilt_direction"] == [1.0, 0.0]
    calls = []
    s.sweep(angles_deg=[0.0, 2.0], spp=2, progress=lambda d, n: calls.append((d, n)))
    assert calls == [(1, 2), (2, 2)]


def test_sweep_errors_name_the_key():
    s = tiltlens.Scene.load(TINY)
    with pytest.raises(tiltlens.SceneError, match="sweep"):
        s.sweep(angles_deg=[0.0], axis="z")
    with pytest.raises(tiltlens.SceneError, match=r"sweep\.angles_deg\[1\]"):
        s.sweep(angles_deg=[0.0, 95.0])
    with pytest.raises(tiltlens.SceneError, match=r"sweep\.pivot"):
        s.sweep(angles_deg=[0.0], pivot="nowhere")


@pytest.mark.parametrize("method", ["pyramid", "argmax"])
def test_fuse_equals_tiltlens_fuse(cli_dataset, method):
    ds = tiltlens.Dataset(cli_dataset)
    f = tiltlens.fuse(ds.stack(), ds.homographies, method=method)
    want = tiltlens.read_exr(cli_dataset / "fused" / f"omnifocus_{method}.exr")
    assert f["image"].tobytes() == np.stack([want["R"], want["G"], want["B"]], -1).tobytes()
    assert f["index_map"].shape == (36, 48) and set(np.unique(f["index_map"])) <= {0, 1, 2}
    assert f["coverage"].max() == 1.0


def test_fuse_errors():
    with pytest.raises(tiltlens.SceneError, match="stack"):
        tiltlens.fuse(np.zeros((2, 4, 4)))
    with pytest.raises(tiltlens.SceneError, match="homographies"):
        tiltlens.fuse(np.zeros((2, 4, 4, 3)), np.zeros((3, 3, 3)))
    with pytest.raises(tiltlens.SceneError, match="measure|log"):
        tiltlens.fuse(np.zeros((2, 8, 8, 3)), measure="sharpness")


def test_dataset_reader(cli_dataset, tmp_path):
    ds = tiltlens.Dataset(cli_dataset)
    f = ds[-1]
    assert f["index"] == 2 and f["rgb"].shape == (36, 48, 3) and f["gt_coc"].shape == (36, 48)
    assert [x["index"] for x in ds] == [0, 1, 2]
    with pytest.raises(IndexError):
        ds[3]
    with pytest.raises(tiltlens.SceneError, match="manifest"):
        tiltlens.Dataset(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(tiltlens.SceneError, match="manifest"):
        tiltlens.Dataset(tmp_path)
    # A frame missing from disk: the error names the file.
    m = json.loads((cli_dataset / "manifest.json").read_text())
    (tmp_path / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(tiltlens.SceneError, match="frame_000.exr"):
        tiltlens.Dataset(tmp_path)[0]
    with pytest.raises(tiltlens.SceneError, match="nope.exr"):
        tiltlens.read_exr(tmp_path / "nope.exr")
