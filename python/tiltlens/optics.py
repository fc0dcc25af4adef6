"""The paper's optics as functions: the ``tiltlens`` JSON commands (``src/cli/mod.rs``) on
dicts and numpy arrays, returning the very numbers the command line prints.

Each function builds the command's JSON request from its arguments (lens, sensor and plane
dicts take the keys the commands document: ``focal_length_mm``, ``pupil_magnification``,
``entrance_pupil_mm``, ``exit_pupil_mm``, ``entrance_pupil_diameter_mm`` or ``f_number``,
``tilt_x_deg``/``tilt_y_deg`` or ``rotation``, ``prescription`` + ``pivot_mm``; sensor
``distance_mm`` and optional ``pixel_pitch_mm``/``width_px``/``height_px``), runs the library's
command and converts lists of numbers in the answer to float64 arrays. Relative prescription
paths resolve against ``base_dir`` (default: the working directory), like paths beside a
request file. Errors raise ``tiltlens.SceneError`` naming the key.
"""

from __future__ import annotations

import json
import os
from typing import Any, Mapping

import numpy as np

from . import _native

__all__ = ["image_points", "focus", "homography", "lens_analysis", "request"]


def _source(base_dir: str | os.PathLike | None) -> str:
    base = os.fspath(base_dir) if base_dir is not None else os.getcwd()
    return os.path.join(base, "<python request>")


def request(command: str, req: Mapping[str, Any], base_dir: str | os.PathLike | None = None) -> dict[str, Any]:
    """Run a JSON command (``image_points``, ``focus``, ``homography``) on a request dict and
    return its JSON answer as a dict (plain lists, exactly what the CLI prints)."""
    from . import _dumps

    return json.loads(_native.optics_command(command, _dumps(dict(req), command), _source(base_dir)))


def image_points(
    points_mm: Any, lens: Mapping[str, Any], sensor: Mapping[str, Any], base_dir: str | os.PathLike | None = None
) -> dict[str, Any]:
    """Eq. 12 image points of N x 3 object points (mm, camera frame {C}).

    Returns ``image_points_mm`` (N x 2, sensor frame {I}), ``image_points_px`` (N x 2, when the
    sensor has a pixel grid), ``traced_image_points_mm`` (N x 2, real chief rays, NaN where one
    cannot be traced; only with a prescription) and ``lens`` (the resolved lens)."""
    pts = np.asarray(points_mm, dtype=np.float64)
    if pts.ndim == 1:
        pts = pts.reshape(1, -1)
    if pts.ndim != 2 or pts.shape[1] != 3:
        from ._native import SceneError

        raise SceneError(f"points_mm: expected N x 3 object points, got shape {np.asarray(points_mm).shape}")
    out = request("image_points", {"lens": dict(lens), "sensor": dict(sensor), "points_mm": pts.tolist()}, base_dir)
    if "traced_image_points_mm" in out:
        out["traced_image_points_mm"] = np.array(
            [[np.nan, np.nan] if p is None else p for p in out["traced_image_points_mm"]], dtype=np.float64
        ).reshape(-1, 2)
    for k in ("image_points_mm", "image_points_px"):
        if k in out:
            out[k] = np.array(out[k], dtype=np.float64).reshape(-1, 2)
    return out


def focus(
    lens: Mapping[str, Any],
    object_plane: Mapping[str, Any],
    solve: str = "lens_tilt",
    sensor: Mapping[str, Any] | None = None,
    base_dir: str | os.PathLike | None = None,
) -> list[dict[str, Any]]:
    """Focusing (Eq. 19-22): ``solve="sensor"`` gives the in-focus sensor for the lens pose;
    ``solve="lens_tilt"`` gives *every* lens tilt (each root) that focuses ``object_plane`` on
    a sensor of the given tilt. A list of solutions (dicts; rotations as 3 x 3 arrays)."""
    req: dict[str, Any] = {"lens": dict(lens), "object_plane": dict(object_plane), "solve": solve}
    if sensor is not None:
        req["sensor"] = dict(sensor)
    out = request("focus", req, base_dir)
    sols = out["solutions"]
    for s in sols:
        for k in ("lens_rotation", "sensor_rotation"):
            s[k] = np.array(s[k], dtype=np.float64)
    return sols


def homography(
    lens: Mapping[str, Any],
    sensor: Mapping[str, Any],
    from_lens_pose: Mapping[str, Any],
    to_lens_pose: Mapping[str, Any],
    object_plane: Mapping[str, Any] | None = None,
    base_dir: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """The inter-image homography between two lens poses: ``homography_mm`` (3 x 3 on {I}),
    ``homography_px`` (3 x 3, when the sensor has a pixel grid), ``depth_independent``."""
    req: dict[str, Any] = {
        "lens": dict(lens),
        "sensor": dict(sensor),
        "from_lens_pose": dict(from_lens_pose),
        "to_lens_pose": dict(to_lens_pose),
    }
    if object_plane is not None:
        req["object_plane"] = dict(object_plane)
    out = request("homography", req, base_dir)
    for k in ("homography_mm", "homography_px"):
        if k in out:
            out[k] = np.array(out[k], dtype=np.float64)
    return out


def lens_analysis(prescription: str | os.PathLike) -> dict[str, Any]:
    """``tiltlens lens PRESCRIPTION``: the paraxial analysis (positions from the first surface
    vertex, +z towards the image), as a dict."""
    return json.loads(_native.lens_analysis(os.fspath(prescription)))
