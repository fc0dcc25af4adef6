"""Many workers, one dataset: a sweep spread over Dask tasks (one per frame, Dask's local
threaded scheduler standing in for a cluster) merges into exactly the dataset one
`tiltlens sweep` writes, and a shard with other settings is refused rather than mixed in."""

import json
import shutil
import tomllib
from pathlib import Path

import dask  # the [test] extra installs it; missing dask is a failure, not a skip
import numpy as np
import pytest

import tiltlens
from conftest import SCENES, run_cli


TINY = SCENES / "tests" / "tiny_sweep.toml"


def scene_copy(tmp: Path) -> Path:
    # The tiny scene refers to ../examples/checker.png: keep that layout.
    (tmp / "tests").mkdir()
    (tmp / "examples").mkdir()
    shutil.copy(SCENES / "examples" / "checker.png", tmp / "examples" / "checker.png")
    p = tmp / "tests" / "tiny_sweep.toml"
    shutil.copy(TINY, p)
    return p


def test_dask_shards_merge_into_the_cli_dataset(tmp_path):
    scene = scene_copy(tmp_path)
    n = len(tomllib.loads(scene.read_text())["sweep"]["angles_deg"])
    out = tmp_path / "dask"
    tasks = [dask.delayed(tiltlens.sweep_to_dir)(scene, out, frames=(k, k + 1), threads=1) for k in range(n)]
    reports = dask.compute(*tasks, scheduler="threads", num_workers=2)
    assert sorted(k for r in reports for k in r["frames_rendered"]) == list(range(n))
    final = tiltlens.sweep_to_dir(scene, out)
    assert final["frames_rendered"] == [] and final["complete"]

    ref = tmp_path / "cli"
    run_cli("sweep", str(scene), "--out", str(ref), "--quiet")
    m_dask = json.loads((out / "manifest.json").read_text())
    m_cli = json.loads((ref / "manifest.json").read_text())
    for a, b in zip(m_dask["frames"], m_cli["frames"]):
        assert a["fingerprint"] == b["fingerprint"] and a["complete"] and b["complete"]
        # Same bytes as the single-process run: the image depends on (scene, seed, spp) only.
        assert (out / a["files"]["exr"]).read_bytes() == (ref / b["files"]["exr"]).read_bytes()
    ds = tiltlens.Dataset(out)
    assert len(ds) == n and np.isfinite(ds[0]["rgb"]).all()


def test_a_shard_with_other_settings_is_refused(tmp_path):
    scene = scene_copy(tmp_path)
    out = tmp_path / "ds"
    tiltlens.sweep_to_dir(scene, out, frames=(0, 1))
    before = (out / "frames" / "frame_000.exr").read_bytes()
    task = dask.delayed(tiltlens.sweep_to_dir)(scene, out, frames=(1, 3), spp=8)
    with pytest.raises(tiltlens.SceneError, match=r"frame 0: render\.spp 4 → 8"):
        dask.compute(task, scheduler="threads")
    assert (out / "frames" / "frame_000.exr").read_bytes() == before
