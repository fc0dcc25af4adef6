"""tiltlens from Python: scenes, renders, tilt sweeps, omnifocus fusion and the paper's optics.

Why it exists: researchers work in notebooks (issue 14). Everything numeric comes from the Rust
library through the extension module ``tiltlens._native`` (python/src/lib.rs), so the values are
the ones the ``tiltlens`` command line writes for the same scene, seed and spp. This module only
wraps bytes into numpy arrays and JSON into dicts.

Conventions are the crate's (README, /work/shared/CONVENTIONS.md): millimetres (``_mm``), degrees
(``_deg``), images upright, row 0 at the top, linear Rec.709 RGB, float32 arrays H x W x 3.
"""

from __future__ import annotations

import json
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from . import _native
from ._native import SceneError
from . import optics

__all__ = [
    "Scene",
    "RenderResult",
    "SweepResult",
    "Dataset",
    "SceneError",
    "fuse",
    "sweep_to_dir",
    "read_exr",
    "optics",
    "__version__",
]

__version__ = _native.VERSION


def _f32(b: bytes, shape: tuple[int, ...]) -> np.ndarray:
    # frombuffer views the immutable bytes; copy so that callers get an ordinary writable array.
    return np.frombuffer(b, dtype=np.float32).reshape(shape).copy()


def _dumps(value: Any, what: str, toml: bool = False) -> str:
    """JSON text for the Rust side; numpy scalars and arrays become plain numbers and lists.
    ``toml``: the value becomes TOML, which has no null: a None is an error naming its key."""
    if toml:
        where = _none_path(value)
        if where is not None:
            raise SceneError(f"invalid value for {where or what}: None (TOML has no null; leave the key out)")

    def default(o: Any) -> Any:
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, os.PathLike):
            return os.fspath(o)
        raise TypeError(f"{what}: {type(o).__name__} is not a number, string, list or dict")

    try:
        # allow_nan=False: a NaN/inf in a scene or request is an error, never a silent null.
        return json.dumps(value, default=default, allow_nan=False)
    except ValueError:
        where = _non_finite_path(value)
        raise SceneError(f"invalid value for {where or what}: must be a finite number (JSON and TOML have no NaN/inf here)") from None
    except TypeError as e:
        raise SceneError(f"{what}: {e}") from None


def _first_path(v: Any, bad: Callable[[Any], bool], path: str = "") -> str | None:
    """The key path (`camera.sensor.width_px`, `points_mm[0][2]`; "" for v itself) of the first
    leaf of v for which `bad` is true, or None if there is none."""
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if bad(v):
        return path
    items = v.items() if isinstance(v, Mapping) else enumerate(v) if isinstance(v, (list, tuple)) else ()
    for k, x in items:
        sub = (f"{path}.{k}" if path else str(k)) if isinstance(v, Mapping) else f"{path}[{k}]"
        p = _first_path(x, bad, sub)
        if p is not None:
            return p
    return None


def _none_path(v: Any) -> str | None:
    """The key path of the first None in v."""
    return _first_path(v, lambda x: x is None)


def _non_finite_path(v: Any) -> str | None:
    """The key path of the first NaN/inf in v."""
    return _first_path(v, lambda x: isinstance(x, (float, np.floating)) and not np.isfinite(x))


@dataclass
class RenderResult:
    """A render: ``rgb`` (H x W x 3 float32, linear, exactly the CLI EXR's R, G, B), ``layers``
    (``depth``: H x W mm, +inf on a miss; ``variance``/``position``/``normal``: H x W x 3) and
    ``metadata`` (the JSON sidecar ``tiltlens render`` writes, as a dict)."""

    rgb: np.ndarray
    layers: dict[str, np.ndarray]
    metadata: dict[str, Any]


@dataclass
class SweepResult:
    """A tilt sweep rendered in memory.

    ``stack``: N x H x W x 3 frames (the dataset's ``frames/frame_k.exr`` RGB); ``values``: the
    swept angle (deg) or offset (mm) per frame; ``homographies``: N x 3 x 3, frame pixel ->
    reference pixel (pixel centres at half-integers); ``depth``/``coc``: N x H x W chief-ray
    depth (mm, +inf on a miss) and blur diameter (px, -1 on a miss) ground truth (None without
    ground truth); ``reference_depth``/``reference_coc``: the same for the reference pose;
    ``pinhole``: the all-in-focus reference image (None unless asked for); ``layers``: the
    frames' own ``depth`` (N x H x W) and ``variance`` (N x H x W x 3); ``manifest``: the
    manifest ``tiltlens sweep`` writes for these frames (with ``in_memory`` set: no files)."""

    stack: np.ndarray
    values: np.ndarray
    homographies: np.ndarray
    depth: np.ndarray | None
    coc: np.ndarray | None
    reference_depth: np.ndarray | None
    reference_coc: np.ndarray | None
    pinhole: np.ndarray | None
    layers: dict[str, np.ndarray]
    manifest: dict[str, Any]


class Scene:
    """A loaded scene and its BVH (built once per Scene object).

    Load with :meth:`Scene.load` (a .toml scene file) or :meth:`Scene.from_dict` (the same
    schema as a dict). Pose and settings properties change the camera or the render without
    reloading geometry: ``tilt_x_deg``/``tilt_y_deg`` (lens), ``lens_rotation`` (3 x 3 rows),
    ``sensor_tilt_x_deg``/``sensor_tilt_y_deg``, ``pivot_from_reference_mm``, ``spp``, ``seed``.
    """

    def __init__(self, native: Any):
        if not isinstance(native, _native.Scene):
            raise TypeError("use Scene.load(path) or Scene.from_dict(d)")
        self._s = native

    # -- loading -------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | os.PathLike) -> "Scene":
        """Load a scene file (.toml); errors raise SceneError naming the file and key."""
        return cls(_native.Scene.load(os.fspath(path)))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], base_dir: str | os.PathLike | None = None) -> "Scene":
        """A scene from a dict with the TOML scene schema (``tomllib.load`` of a scene file gives
        one). It is written as TOML and parsed by the same parser, so validation and errors are
        the file's. Relative paths resolve against ``base_dir`` (default: the working directory).
        """
        base = os.fspath(base_dir) if base_dir is not None else os.getcwd()
        return cls(_native.Scene.from_json(_dumps(dict(d), "scene dict", toml=True), base))

    @classmethod
    def from_toml(cls, text: str, base_dir: str | os.PathLike | None = None) -> "Scene":
        """A scene from TOML text; relative paths resolve against ``base_dir`` (default: cwd)."""
        base = os.fspath(base_dir) if base_dir is not None else os.getcwd()
        return cls(_native.Scene.from_toml(text, os.path.join(base, "<toml>")))

    @staticmethod
    def dict_to_toml(d: Mapping[str, Any]) -> str:
        """The TOML text :meth:`from_dict` parses for ``d``."""
        return _native.dict_json_to_toml(_dumps(dict(d), "scene dict", toml=True))

    # -- properties ----------------------------------------------------------------------------
    path = property(lambda self: self._s.path, doc="The scene file (or <dict>/<toml> in base_dir).")
    width = property(lambda self: self._s.width, doc="Image width (px).")
    height = property(lambda self: self._s.height, doc="Image height (px).")
    triangles = property(lambda self: self._s.triangles, doc="Triangles in the BVH.")

    @property
    def camera(self) -> dict[str, Any]:
        """The resolved camera (what sidecars call ``camera``)."""
        return json.loads(self._s.camera_json())

    @property
    def render_settings(self) -> dict[str, Any]:
        """The ``[render]`` settings in effect (spp and seed as last set)."""
        return json.loads(self._s.render_settings_json())

    @property
    def sweep_table(self) -> dict[str, Any] | None:
        """The scene file's ``[sweep]`` table, if any."""
        t = self._s.sweep_table_json()
        return None if t is None else json.loads(t)

    def _prop(name: str, doc: str):  # noqa: N805 (a property factory in the class body)
        return property(lambda self: getattr(self._s, name), lambda self, v: setattr(self._s, name, v), doc=doc)

    tilt_x_deg = _prop("tilt_x_deg", "Lens tilt: the axis turns from +z towards +y (deg).")
    tilt_y_deg = _prop("tilt_y_deg", "Lens tilt: the axis turns from +z towards +x (deg).")
    sensor_tilt_x_deg = _prop("sensor_tilt_x_deg", "Sensor tilt about its pivot, +z towards +y (deg).")
    sensor_tilt_y_deg = _prop("sensor_tilt_y_deg", "Sensor tilt about its pivot, +z towards +x (deg).")
    pivot_from_reference_mm = _prop(
        "pivot_from_reference_mm",
        "Lens pivot along the untilted axis from the lens reference point (mm); setting it "
        "re-expresses the camera about the new pivot (the untilted view does not change).",
    )
    entrance_pupil_from_reference_mm = property(lambda self: self._s.entrance_pupil_from_reference_mm)
    exit_pupil_from_reference_mm = property(lambda self: self._s.exit_pupil_from_reference_mm)
    spp = _prop("spp", "Samples per pixel of the next render (the scene's [render] spp).")
    seed = _prop("seed", "Sampler seed of the next render.")
    del _prop

    @property
    def lens_rotation(self) -> np.ndarray:
        """The lens rotation (3 x 3, rows; columns = the lens axes in {C}); setting it wins over
        the tilts."""
        return np.array(self._s.lens_rotation, dtype=np.float64)

    @lens_rotation.setter
    def lens_rotation(self, rows: Any) -> None:
        self._s.lens_rotation = np.asarray(rows, dtype=np.float64).tolist()

    def __repr__(self) -> str:
        return f"tiltlens.Scene({self.path!r}, {self.width}x{self.height} px, {self.triangles} triangles)"

    # -- rendering -----------------------------------------------------------------------------
    def render(
        self,
        spp: int | None = None,
        seed: int | None = None,
        threads: int | None = None,
        layers: Iterable[str] = ("depth", "variance"),
        progress: Callable[[float], Any] | None = None,
        progress_interval_s: float = 0.25,
    ) -> RenderResult:
        """Render through the scene's camera (``pipeline::render_scene``, as ``tiltlens render``).

        ``spp``/``seed``/``threads`` default to the scene's ``[render]`` values (spp 64, seed 0
        unless the scene says otherwise); the image depends on (scene, seed, spp) only, never
        on ``threads``. The GIL is released while rendering. ``progress(elapsed_s)`` is called
        from this thread every ``progress_interval_s`` and once at the end; it gets elapsed
        seconds, not a fraction (the render driver exposes no per-row hook), and an exception it
        raises, like Ctrl-C, is raised when the render has finished (the driver cannot be
        cancelled midway).
        """
        r = self._s.render(spp, seed, threads, list(layers), progress, progress_interval_s)
        h, w = r["height"], r["width"]
        out_layers = {}
        for name, b in r["layers"].items():
            out_layers[name] = _f32(b, (h, w) if name == "depth" else (h, w, 3))
        return RenderResult(_f32(r["rgb"], (h, w, 3)), out_layers, json.loads(r["metadata"]))

    def sweep(
        self,
        angles_deg: Sequence[float] | np.ndarray | None = None,
        axis: str = "x",
        ground_truth: bool = True,
        kind: str = "lens_tilt",
        pivot: str | float | None = None,
        reference_deg: float = 0.0,
        pinhole_reference: bool = False,
        registration_plane_mm: float | None = None,
        spp: int | None = None,
        seed: int | None = None,
        threads: int | None = None,
        progress: Callable[[int, int], Any] | None = None,
    ) -> SweepResult:
        """Render a tilt sweep in memory, reusing this scene's BVH.

        The arguments are the keys of the scene file's ``[sweep]`` table (src/sweep.rs):
        ``kind`` ``"lens_tilt"`` | ``"sensor_tilt"``, ``axis`` ``"x"`` | ``"y"``, ``pivot``
        ``"entrance_pupil"`` | ``"exit_pupil"`` | ``"reference"`` | an offset in mm from the
        entrance pupil (None: the camera's pivot). ``angles_deg=None`` uses the scene's own
        ``[sweep]`` table unchanged. Frames are identical to the EXRs ``tiltlens sweep`` writes
        for the same scene, seed and spp (the same library calls); nothing is written to disk.
        ``progress(done, total)`` is called after each image.
        """
        table = None
        if angles_deg is not None:
            table = {
                "kind": kind,
                "axis": axis,
                "angles_deg": [float(a) for a in np.asarray(angles_deg, dtype=np.float64).ravel()],
                "reference_deg": float(reference_deg),
                "ground_truth": bool(ground_truth),
                "pinhole_reference": bool(pinhole_reference),
            }
            if pivot is not None:
                table["pivot"] = {"offset_mm": float(pivot)} if isinstance(pivot, (int, float)) else pivot
            if registration_plane_mm is not None:
                table["registration_plane_mm"] = float(registration_plane_mm)
        r = self._s.sweep(None if table is None else _dumps(table, "sweep", toml=True), spp, seed, threads, progress)
        n, h, w = r["count"], r["height"], r["width"]
        manifest = json.loads(r["manifest"])
        has_gt = "gt_depth" in r
        return SweepResult(
            stack=_f32(r["stack"], (n, h, w, 3)),
            values=np.array([f["value"] for f in manifest["frames"]], dtype=np.float64),
            homographies=np.array([f["homography"]["to_reference_px"] for f in manifest["frames"]], dtype=np.float64),
            depth=_f32(r["gt_depth"], (n, h, w)) if has_gt else None,
            coc=_f32(r["gt_coc"], (n, h, w)) if has_gt else None,
            reference_depth=_f32(r["reference_gt_depth"], (h, w)) if has_gt else None,
            reference_coc=_f32(r["reference_gt_coc"], (h, w)) if has_gt else None,
            pinhole=_f32(r["pinhole"], (h, w, 3)) if "pinhole" in r else None,
            layers={"depth": _f32(r["frame_depth"], (n, h, w)), "variance": _f32(r["frame_variance"], (n, h, w, 3))},
            manifest=manifest,
        )


def sweep_to_dir(
    scene: str | os.PathLike,
    out_dir: str | os.PathLike,
    frames: tuple[int, int] | None = None,
    spp: int | None = None,
    seed: int | None = None,
    scale: float | None = None,
    threads: int | None = None,
    rerender_changed: bool = False,
) -> dict[str, Any]:
    """Render (frames ``a <= k < b`` of) a scene file's ``[sweep]`` into a dataset directory, as
    ``tiltlens sweep SCENE --out OUT_DIR [--frames a..b]`` does, and return its report (a dict).

    This is the unit of work for many machines or workers: one call per frame range, in any
    order, on any worker that sees ``out_dir``; a last call without ``frames`` (it renders
    nothing that is already there) writes the complete manifest and contact sheet. The library's
    fingerprints make the merge safe: a shard rendered with other settings raises
    :class:`SceneError` instead of being mixed in. The GIL is released while rendering, so a
    thread pool (e.g. Dask's threaded scheduler) runs shards in parallel.
    """
    return json.loads(
        _native.sweep_to_dir(str(scene), str(out_dir), frames, spp, seed, scale, threads, rerender_changed)
    )


def fuse(
    stack: np.ndarray,
    homographies: np.ndarray | None = None,
    measure: str = "log",
    method: str = "pyramid",
    resampler: str = "lanczos3",
) -> dict[str, np.ndarray]:
    """Omnifocus fusion of an N x H x W x 3 stack (``src/fusion``), as ``tiltlens fuse`` does it.

    With ``homographies`` (N x 3 x 3, frame px -> reference px, e.g. ``SweepResult.homographies``)
    the frames are first registered onto the reference grid (``resampler``: lanczos3, bicubic,
    bilinear) and clamped at 0; ``measure``: ``log[:SIGMA_PX]``, ``lapvar[:WINDOW_PX]``,
    ``tenengrad[:WINDOW_PX]``; ``method``: ``argmax`` or ``pyramid[:LEVELS]``. Returns ``image``
    (H x W x 3), ``index_map`` (H x W, the chosen frame), ``focus`` and ``coverage`` (H x W).
    """
    s = np.ascontiguousarray(stack, dtype=np.float32)
    if s.ndim != 4 or s.shape[3] != 3:
        raise SceneError(f"fuse.stack: expected N x H x W x 3, got shape {s.shape}")
    n, h, w, _ = s.shape
    hs = None
    if homographies is not None:
        a = np.asarray(homographies, dtype=np.float64)
        if a.shape != (n, 3, 3):
            raise SceneError(f"fuse.homographies: expected {n} x 3 x 3, got shape {a.shape}")
        hs = a.tolist()
    r = _native.fuse(s.tobytes(), n, w, h, hs, measure, method, resampler)
    return {
        "image": _f32(r["image"], (h, w, 3)),
        "index_map": np.array(r["index_map"], dtype=np.uint16).reshape(h, w),
        "focus": _f32(r["focus"], (h, w)),
        "coverage": _f32(r["coverage"], (h, w)),
    }


def read_exr(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every channel of an EXR (the crate's reader) as H x W float32 arrays, by channel name."""
    r = _native.read_exr(os.fspath(path))
    h, w = r["height"], r["width"]
    return {name: _f32(b, (h, w)) for name, b in r["channels"].items()}


def _stack3(ch: Mapping[str, np.ndarray], names: Sequence[str]) -> np.ndarray | None:
    if all(n in ch for n in names):
        return np.stack([ch[n] for n in names], axis=-1)
    return None


class Dataset:
    """A ``tiltlens sweep`` dataset directory, read lazily (one frame's EXRs per ``__getitem__``).

    ``len(ds)`` frames; ``ds[k]`` is a dict of arrays: ``rgb`` (H x W x 3), ``depth`` (the frame's
    mean first-hit depth, H x W), ``variance`` (H x W x 3), ``homography`` (3 x 3, frame px ->
    reference px), ``value`` (the swept angle/offset), and with ground truth ``gt_depth`` and
    ``gt_coc`` (H x W). ``ds.manifest`` is ``manifest.json``; ``ds.stack()`` reads every frame.
    A missing or incomplete frame raises SceneError naming its file.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        mpath = self.path / "manifest.json"
        try:
            self.manifest = json.loads(mpath.read_text())
        except OSError as e:
            raise SceneError(f"{mpath}: cannot read the manifest: {e.strerror}") from None
        except json.JSONDecodeError as e:
            raise SceneError(f"{mpath}: not a JSON manifest: {e}") from None
        try:
            self.frames = self.manifest["frames"]
            self.width = int(self.manifest["pixel_mapping"]["width_px"])
            self.height = int(self.manifest["pixel_mapping"]["height_px"])
        except (KeyError, TypeError, ValueError) as e:
            raise SceneError(f"{mpath}: not a tiltlens sweep manifest (missing {e})") from None

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, k: int) -> dict[str, Any]:
        if not isinstance(k, (int, np.integer)):
            raise TypeError(f"Dataset indices are integers, not {type(k).__name__}")
        n = len(self.frames)
        if not -n <= k < n:
            raise IndexError(f"frame {k} out of range: the dataset has {n} frames")
        f = self.frames[int(k) % n]
        exr = self.path / f["files"]["exr"]
        if not exr.is_file():
            raise SceneError(f"{exr}: frame {f['index']} is missing (finish the sweep first)")
        ch = read_exr(exr)
        out: dict[str, Any] = {
            "index": f["index"],
            "value": f["value"],
            "rgb": _stack3(ch, ("R", "G", "B")),
            "homography": np.array(f["homography"]["to_reference_px"], dtype=np.float64),
        }
        if "Z" in ch:
            out["depth"] = ch["Z"]
        v = _stack3(ch, ("variance.R", "variance.G", "variance.B"))
        if v is not None:
            out["variance"] = v
        g = f["files"].get("ground_truth")
        if g:
            gc = read_exr(self.path / g)
            out["gt_depth"] = gc["Z"]
            if "coc_px" in gc:
                out["gt_coc"] = gc["coc_px"]
            else:  # a traced sweep (model = "traced"): the traced spot's extent and RMS radius
                out["gt_coc_traced"] = gc["coc_traced_px"]
                out["gt_rms_traced"] = gc["rms_traced_px"]
        return out

    def __iter__(self):
        return (self[k] for k in range(len(self)))

    def stack(self) -> np.ndarray:
        """All frames' RGB, N x H x W x 3."""
        return np.stack([self[k]["rgb"] for k in range(len(self))])

    @property
    def homographies(self) -> np.ndarray:
        return np.array([f["homography"]["to_reference_px"] for f in self.frames], dtype=np.float64)

    def pinhole(self) -> np.ndarray | None:
        """The pinhole reference image, if the dataset has one."""
        p = self.manifest.get("reference_pinhole")
        if not p or not (self.path / p["exr"]).is_file():
            return None
        return _stack3(read_exr(self.path / p["exr"]), ("R", "G", "B"))
