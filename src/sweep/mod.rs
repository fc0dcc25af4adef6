//! Tilt sweeps: render the stack of frames a camera takes while its lens (or sensor) swivels,
//! with the analytic registration of every frame onto a reference frame, exact ground truth, and
//! omnifocus fusion of the result (paper §4; [`fuse_dataset`]).
//!
//! A scene file's `[sweep]` table says what varies ([`SweepSpec`]):
//! ```toml
//! [sweep]
//! kind = "lens_tilt"            # | "sensor_tilt" | "sensor_distance" (fronto-parallel focal stack)
//! axis = "x"                    # tilts: "x" (axis turns +z → +y, the tilt_x convention) | "y"
//! # tilt_direction = [dx, dy]   # or any in-plane direction the axis turns towards
//! angles_deg = { from = -8.0, to = 8.0, count = 13 }   # or a list: [-8, 0, 8]
//! # offsets_mm = [-0.1, 0, 0.1] # sensor_distance: ẑ_o offsets (list or range), +z = away from lens
//! pivot = "entrance_pupil"      # default: the camera's pivot; or "exit_pupil" | "reference" |
//!                               # { offset_mm = 5.0 } (from the entrance pupil along the axis) |
//!                               # 5.0 (from the reference point): crate::camera::desc::Pivot
//! reference_deg = 0.0           # the pose frames are registered onto (reference_mm for offsets)
//! registration_plane_mm = 1000  # only when the warp is depth-dependent (pivot off the entrance
//!                               # pupil): the plane it is exact for, mm in front of the lens
//!                               # reference point; default: the plane the untilted camera focuses
//! pinhole_reference = true      # also render an all-in-focus pinhole image of the reference view
//! # pinhole_spp = 16            # its samples per pixel (default: the frames' render.spp; a
//!                               # pinhole has no pupil noise, README "Speed" measures the trade)
//! ground_truth = true           # per-frame chief-ray depth and circle of confusion
//! ```
//! Frame k's lens rotation is `R_sweep(angle_k) · R_base` (the base pose is the scene's
//! `camera.lens` tilt), where `R_sweep` turns +z towards `tilt_direction` about the axis
//! `ẑ × d` through the pivot. A sensor-tilt sweep does the same to the sensor about its pivot.
//! Moving the pivot re-expresses the camera ([`repivot`]): the lens's pupil positions and the
//! sensor distance change so that the untilted world geometry does not move (a tilted base lens
//! is then turned about the new pivot).
//!
//! # Dataset layout
//! ```text
//! DIR/manifest.json                 everything below, described (crate::dataset::Manifest)
//! DIR/frames/frame_000.exr          linear RGB + Z (mean first-hit depth, mm; +inf on a miss)
//!                                   + variance.R/G/B (variance of each pixel's mean)
//! DIR/frames/frame_000.png          sRGB preview;  frame_000.json: the frame's render sidecar
//! DIR/ground_truth/frame_000.exr    Z: depth (mm) along the pixel centre's chief ray (through the
//!                                   entrance-pupil centre) to the first surface; coc_px: the
//!                                   geometric blur of that point on this frame's sensor — major-
//!                                   axis diameter, in pixels, of the ellipse where the cone from
//!                                   the exit-pupil rim through the conjugate point meets the
//!                                   sensor. Z = +∞ (as in the frames) and coc_px = −1 where the
//!                                   chief ray hits nothing. frame_000.json: its fingerprint.
//!                                   With `[camera.optics] model = "traced"` (crate::sweep::
//!                                   traced_truth): Z along the *real* chief ray (through the stop
//!                                   centre, from its entrance-pupil-plane crossing), NaN where no
//!                                   real chief ray exists; coc_traced_px (the traced spot's whole
//!                                   extent, pixels) and rms_traced_px (its RMS radius) in place
//!                                   of coc_px, −1 on a miss, NaN where no ray passes the lens;
//!                                   the .json adds `traced_ground_truth` (counts of such pixels).
//! DIR/ground_truth/reference.exr    the same for the reference pose
//! DIR/reference_pinhole.exr/.png    all-in-focus pinhole image of the reference view
//! DIR/contact_sheet.png             all frames, downscaled, row-major in frame order, labelled
//! DIR/fused/…                       written by `tiltlens fuse` (see fuse_dataset)
//! ```
//! Frame k of `manifest["frames"]` maps onto the reference with
//! `homography.to_reference_px` (3 x 3, row-major, frame pixel → reference pixel, pixel centres
//! at half-integers) or `to_reference_mm` (on {I}); `exact` says whether it holds at every depth.
//! For traced frames it is a least-squares fit to the real chief rays' image points of the
//! registration plane and `homography.traced_fit` (absent for the pupil model) holds the fit's
//! residual (`rms_residual_px`, `max_residual_px`: the distortion change no homography models),
//! its largest difference from the pupil model's map and that map (`pupil_model_to_reference_mm`).
//! Images are upright: column grows with −x_I, row with +y_I (`pixel_mapping`).
//!
//! Loading it in Python (`pip install OpenEXR numpy`; channel names as above):
//! ```python
//! import json, numpy as np, OpenEXR, Imath
//! d = "target/cards"; m = json.load(open(f"{d}/manifest.json"))
//! def exr(path, names):
//!     f = OpenEXR.InputFile(f"{d}/{path}"); w = f.header()["dataWindow"]
//!     W, H = w.max.x - w.min.x + 1, w.max.y - w.min.y + 1
//!     pt = Imath.PixelType(Imath.PixelType.FLOAT)
//!     return np.stack([np.frombuffer(f.channel(n, pt), np.float32).reshape(H, W) for n in names], -1)
//! rgb = [exr(fr["files"]["exr"], "RGB") for fr in m["frames"]]           # linear
//! gt = [exr(fr["files"]["ground_truth"], ["Z", "coc_px"]) for fr in m["frames"]]
//! H = [np.array(fr["homography"]["to_reference_px"]) for fr in m["frames"]]
//! # OpenCV puts pixel centres at integers: cv2.warpPerspective(img, T @ H @ np.linalg.inv(T),
//! #   (W, H), flags=cv2.INTER_LANCZOS4) with T = [[1,0,-.5],[0,1,-.5],[0,0,1]].
//! ```
//!
//! # Resuming and batch schedulers
//! Each frame writes its ground truth, PNG and JSON sidecar first and its EXR last, each through a
//! temporary file and an atomic rename (an image being replaced loses its old sidecar first): a
//! frame whose EXR exists and reads back, with its sidecar, is complete and is skipped on re-run,
//! so an interrupted sweep resumes where it stopped — but only if its sidecar's fingerprint
//! (`crate::fingerprint`: scene content, camera, pixel-affecting render settings, software
//! version) equals what this run would render. An image made from anything else stops the run
//! before it writes anything, with a message naming each changed image and what changed
//! (`render.spp 8 → 16`, `scene content`, …); `--rerender-changed` re-renders those of the run's
//! range instead. So `--frames` shards rendered with different settings cannot end up in one
//! manifest, and the manifest always describes the frames on disk.
//! `--frames A..B` renders frames A ≤ k < B only, so a stack can be spread over machines:
//! ```sh
//! # Slurm job array, one frame per task (the pinhole reference goes with the task that owns frame 0):
//! #SBATCH --array=0-12
//! tiltlens sweep scenes/cards/cards.toml --out /scratch/cards --frames $SLURM_ARRAY_TASK_ID..$((SLURM_ARRAY_TASK_ID+1)) --quiet
//! # GNU parallel, 4 jobs:
//! seq 0 12 | parallel -j4 tiltlens sweep scenes/cards/cards.toml --out /scratch/cards --frames {}..'$(({}+1))' --quiet
//! # afterwards (renders nothing, rewrites the manifest and the contact sheet):
//! tiltlens sweep scenes/cards/cards.toml --out /scratch/cards
//! ```
//! Stale temporary files of the frames a run owns are removed when it starts; disjoint
//! `--frames` ranges never touch each other's files.

pub mod contact_sheet;
pub mod fuse;
pub mod ground_truth;
pub mod manifest;
pub mod plan;
mod resume;
pub mod run;
pub mod spec;
pub mod traced_truth;

pub use fuse::{fuse_dataset, parse_measure, parse_method, parse_resampler, FuseOptions, FuseReport};
pub use ground_truth::{ground_truth, GroundTruth};
pub use manifest::{build_manifest, pixel_mapping};
pub use plan::{plan_sweep, registration_plane, repivot, sensor_change_homography, SweepPlan};
pub use run::{human_duration, parse_frames, run_sweep, SweepOptions, SweepReport};
pub use spec::{parse_sweep, SweepKind, SweepSpec};
