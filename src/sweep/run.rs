//! Running a sweep ([`run_sweep`]): resume what is complete, refuse (or re-render) what changed,
//! render the frames of the run's range, the pinhole reference and the ground truth, then write
//! the manifest and the contact sheet. Layout and resuming rules: the [`crate::sweep`] docs.
//! An image's files are written on a second thread while the next image renders (`Writes`):
//! the same files, in the same order, each atomically.

use super::contact_sheet::{cell_from_image, write_contact_sheet, SheetLayout};
use super::ground_truth::ground_truth;
use super::manifest::{build_manifest, frame_files, pose_entry, sensor_entry};
use super::plan::{plan_sweep, SweepPlan};
use super::resume::{frame_state, gt_state, pinhole_state, remove_if_present, remove_stale_temps, OnDisk};
use crate::accel::Accel;
use crate::camera::desc::{build_camera, CameraDesc};
use crate::dataset;
use crate::error::{Error, Result};
use crate::output::{write_exr_layers, write_json, Layer};
use crate::raster::Image;
use crate::pipeline::{render_scene_into, render_summary};
use crate::scene::description::load_scene_file;
use crate::settings::RenderOverrides;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of [`run_sweep`] (command-line overrides of the scene file).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SweepOptions {
    /// Render only frames A ≤ k < B.
    pub frames: Option<(usize, usize)>,
    /// Replaces `camera.sensor.scale`.
    pub scale: Option<f64>,
    /// Replace the scene's `[render]` values (errors name their flags, `--spp`).
    pub render: RenderOverrides,
    /// No progress output on stderr.
    pub quiet: bool,
    /// Re-render the images of this run's range that were rendered from other inputs or
    /// settings (instead of refusing to mix them; see [`run_sweep`]).
    pub rerender_changed: bool,
    /// A fusion follows this run (counted in the progress ETA only).
    pub fuse_after: bool,
}

/// What [`run_sweep`] did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepReport {
    pub out_dir: PathBuf,
    pub manifest: PathBuf,
    pub frames_total: usize,
    /// Frames this run was asked for (all, or the `--frames` range).
    pub frames_requested: Vec<usize>,
    /// Frames rendered by this run (the others in the request were already complete).
    pub frames_rendered: Vec<usize>,
    pub frames_skipped: Vec<usize>,
    /// Render time (s) of each frame rendered by this run, in order.
    pub frame_render_s: Vec<f64>,
    /// Ground-truth files written by this run (frame indices).
    pub ground_truth_written: Vec<usize>,
    pub pinhole_rendered: bool,
    /// Every frame of the sweep is complete (after this run).
    pub complete: bool,
    pub contact_sheet: Option<PathBuf>,
    pub elapsed_s: f64,
    /// Where this run's time went, by phase (README "Speed", the full-resolution stack).
    pub phases: PhaseTimes,
}

/// Wall-clock and process-CPU seconds spent in one kind of step, and how many steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PhaseTime {
    pub count: usize,
    pub wall_s: f64,
    /// User + system CPU of the whole process (all threads) over the step; `None` where
    /// `/proc/self/stat` cannot be read (not Linux).
    pub cpu_s: Option<f64>,
}

/// [`PhaseTime`] of each phase of a sweep run. CPU time is the firmer figure on a shared
/// machine (wall time counts other processes' turns); both include the phase's own threads.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PhaseTimes {
    /// Scene load (textures decoded), plan, survey of the output directory.
    pub load: PhaseTime,
    /// The BVH build (once per run, on first need).
    pub accel: PhaseTime,
    /// The frames' renders (the sampling loop only; the CPU figure also holds the previous
    /// frame's writing, which runs beside the render on a second thread).
    pub frame_render: PhaseTime,
    /// The frames' PNG preview, JSON sidecar and EXR: the film's conversion to the images, and
    /// the wait for a frame's writing still running when the next frame's is due (or the run
    /// ends). The writing itself overlaps the next ground truth and render.
    pub frame_write: PhaseTime,
    pub pinhole_render: PhaseTime,
    pub pinhole_write: PhaseTime,
    /// Ground truth of the frames and of the reference pose, computed and written.
    pub ground_truth: PhaseTime,
    /// Manifest and contact sheet.
    pub finish: PhaseTime,
}

/// Process CPU seconds (user + system, all threads) from `/proc/self/stat` (fields 14 and 15,
/// in USER_HZ = 100 ticks per second, the fixed Linux ABI value).
fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) is parenthesised and may hold spaces: count from after it.
    let rest = &stat[stat.rfind(')')? + 1..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (u, s) = (f.get(11)?.parse::<u64>().ok()?, f.get(12)?.parse::<u64>().ok()?);
    Some((u + s) as f64 / 100.0)
}

/// The start of a timed step: [`Mark::add_to`] adds its wall and CPU time to a phase.
struct Mark(Instant, Option<f64>);

impl Mark {
    fn now() -> Self {
        Mark(Instant::now(), process_cpu_s())
    }
    fn add_to(&self, p: &mut PhaseTime) {
        p.count += 1;
        self.add_time_to(p);
    }
    /// [`Mark::add_to`] without counting a step (more time of a step already counted).
    fn add_time_to(&self, p: &mut PhaseTime) {
        p.wall_s += self.0.elapsed().as_secs_f64();
        p.cpu_s = match (self.1, process_cpu_s()) {
            (Some(a), Some(b)) => Some(p.cpu_s.unwrap_or(0.0) + (b - a)),
            _ => None,
        };
    }
}

/// Parse `A..B` (A ≤ k < B), or a single index `A` (= `A..A+1`).
pub fn parse_frames(s: &str) -> Result<(usize, usize)> {
    let parse = |t: &str| -> Result<usize> {
        t.trim().parse::<usize>().map_err(|_| Error::invalid("--frames", s, "expected A..B (frames A ≤ k < B) or a single frame index"))
    };
    let (a, b) = match s.split_once("..") {
        Some((a, b)) => (parse(a)?, parse(b)?),
        None => {
            let a = parse(s)?;
            (a, a + 1)
        }
    };
    if a >= b {
        return Err(Error::invalid("--frames", s, "the range A..B must have A < B"));
    }
    Ok((a, b))
}


fn sidecar(plan: &SweepPlan, what: serde_json::Value, cam: &CameraDesc, render: &crate::settings::RenderConfig, result: &crate::render::RenderResult) -> serde_json::Value {
    json!({
        "software": dataset::Software::this(),
        "scene": plan.scene_path.display().to_string(),
        "image": what,
        "lens_pose": pose_entry(&cam.lens_pose),
        "sensor_pose": sensor_entry(cam),
        "entrance_pupil_diameter_mm": cam.lens.entrance_pupil_diameter_mm,
        // [camera.optics] as rendered (crate::psf::OpticsDesc; all off = the geometric camera),
        // readable here and not only through the fingerprint's hash.
        "optics": cam.optics,
        "render": render_summary(result),
        "fingerprint": plan.fingerprint_with(cam, Some(render)),
        "png_exposure": { "mode": if plan.exposure.is_some() { "manual" } else { "none" }, "scale": plan.png_scale() },
    })
}

/// One image (frame or pinhole) to render with `render` and write (PNG, JSON, EXR).
struct ImageJob<'a> {
    cam: &'a CameraDesc,
    render: &'a crate::settings::RenderConfig,
    exr: PathBuf,
    what: serde_json::Value,
    /// A frame: its index and the contact sheet's layout, to make its cell from the image.
    cell: Option<(usize, SheetLayout)>,
}

/// Which write phase of [`PhaseTimes`] an image's writing counts in.
#[derive(Clone, Copy)]
enum WritePhase {
    Frame,
    Pinhole,
}

impl WritePhase {
    fn of(self, p: &mut PhaseTimes) -> &mut PhaseTime {
        match self {
            WritePhase::Frame => &mut p.frame_write,
            WritePhase::Pinhole => &mut p.pinhole_write,
        }
    }
}

/// What an image's write hands back: its contact-sheet cell (frames).
type Written = Option<(usize, (SheetLayout, Image))>;

/// The image whose files are being written on a second thread while the run goes on (frame k's
/// PNG, JSON and EXR while frame k+1 renders: on 2 cores the render leaves room, and the
/// writing's serial parts — PNG deflate, fsync — no longer hold the render up). At most one at
/// a time; each is joined before the next starts, and all before the manifest is written. The
/// files are written in the same order as before (PNG, JSON, EXR last), each atomically.
#[derive(Default)]
struct Writes {
    pending: Option<(WritePhase, std::thread::JoinHandle<Result<Written>>)>,
    /// Contact-sheet cells of the frames written by this run.
    cells: BTreeMap<usize, (SheetLayout, Image)>,
    /// The last render's film, once its layers are out: the next image renders into it.
    spare_film: Option<crate::film::Film>,
}

impl Writes {
    /// Wait for the image being written (the wait counts in its write phase) and take its result.
    fn wait(&mut self, phases: &mut PhaseTimes) -> Result<()> {
        let Some((phase, handle)) = self.pending.take() else { return Ok(()) };
        let m = Mark::now();
        let written = handle.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        m.add_time_to(phase.of(phases));
        if let Some((k, cell)) = written? {
            self.cells.insert(k, cell);
        }
        Ok(())
    }
}

/// Render one image, then start writing its PNG, JSON and — last — EXR on the second thread of
/// [`Writes`] (after the previous image's writing is done). The render's time is added to the
/// job's render phase; the film's conversion and any wait for the previous writing to its write
/// phase (the writing itself overlaps what the run does next, and its CPU counts there). Returns
/// the render's own elapsed seconds.
fn render_image(
    plan: &SweepPlan,
    scene: &crate::scene::Scene,
    accel: &Accel,
    job: ImageJob,
    progress: bool,
    (phases, render_phase, write_phase): (&mut PhaseTimes, fn(&mut PhaseTimes) -> &mut PhaseTime, WritePhase),
    writes: &mut Writes,
) -> Result<f64> {
    let exr = job.exr;
    let m = Mark::now();
    let camera = build_camera(job.cam)?;
    // An old sidecar must not survive beside a half-replaced image: without it the image counts
    // as missing until the new EXR (written last) is in place.
    remove_if_present(&exr.with_extension("json"))?;
    let result = render_scene_into(writes.spare_film.take(), scene, accel, &camera, job.render, progress)?;
    m.add_to(render_phase(phases));
    writes.wait(phases)?;
    let m = Mark::now();
    let side = sidecar(plan, job.what, job.cam, job.render, &result);
    let layers = crate::output::ExrLayers::from_film(&result.film, &[Layer::Depth, Layer::Variance]);
    let (png_scale, cell) = (plan.png_scale(), job.cell);
    // The film (1.4 GB at full size) is kept for the next image, not freed and made again.
    writes.spare_film = Some(result.film);
    let exr_shown = exr.clone();
    let handle = std::thread::Builder::new()
        .name("sweep-writer".into())
        .spawn(move || -> Result<Written> {
            crate::output::write_png_preview(&exr.with_extension("png"), &layers.rgb, png_scale)?;
            write_json(&exr.with_extension("json"), &side)?;
            write_exr_layers(&exr, &layers)?;
            Ok(cell.map(|(k, l)| (k, (l, cell_from_image(&layers.rgb, &l)))))
        })
        .map_err(|e| Error::io(&exr_shown, e))?;
    writes.pending = Some((write_phase, handle));
    m.add_to(write_phase.of(phases));
    Ok(result.elapsed_s)
}

/// Write a ground-truth EXR and then its sidecar (`.json`, the fingerprint): a ground truth
/// without its sidecar counts as missing, so a run killed between the two redoes it.
fn write_ground_truth(plan: &SweepPlan, cam: &CameraDesc, scene: &crate::scene::Scene, accel: &Accel, path: &Path) -> Result<()> {
    remove_if_present(&path.with_extension("json"))?;
    let gt = ground_truth(cam, scene, accel)?;
    // A traced frame's blur layers carry their own names (crate::sweep::traced_truth).
    match &gt.traced {
        None => dataset::write_exr_channels(path, gt.width, gt.height, &[(dataset::GT_DEPTH_CHANNEL, &gt.depth_mm), (dataset::GT_COC_CHANNEL, &gt.coc_px)])?,
        Some(t) => dataset::write_exr_channels(
            path,
            gt.width,
            gt.height,
            &[(dataset::GT_DEPTH_CHANNEL, &gt.depth_mm), (dataset::GT_COC_TRACED_CHANNEL, &gt.coc_px), (dataset::GT_RMS_TRACED_CHANNEL, &t.rms_px)],
        )?,
    }
    let mut side = json!({ "software": dataset::Software::this(), "fingerprint": plan.fingerprint(cam, false) });
    if let Some(t) = &gt.traced {
        side.as_object_mut().expect("json object").insert("traced_ground_truth".into(), json!(t.info));
    }
    // The real blur over this frame's depth range, when [camera.optics] adds to the geometry.
    if let Some(depths) = super::ground_truth::blur_table_depths_mm(&gt) {
        if let Some(table) = super::ground_truth::psf_blur_table(cam, &depths)? {
            side.as_object_mut().expect("json object").insert("psf_blur".into(), serde_json::to_value(table).map_err(|e| Error::parse(path, e.to_string()))?);
        }
    }
    write_json(&path.with_extension("json"), &side)
}


/// Seconds as a person reads them: `48 s`, `3 min 05 s`.
pub fn human_duration(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    if s < 60 { format!("{s} s") } else { format!("{} min {:02} s", s / 60, s % 60) }
}

/// The remaining steps of a sweep run and the time each kind took so far, for the ETA.
struct Eta {
    frames_left: usize,
    gts_left: usize,
    pinhole_left: bool,
    fuse_left: bool,
    frame_s: Vec<f64>,
    gt_s: Vec<f64>,
    /// Pixels x frames of the fusion that follows (0: none).
    fuse_pixel_frames: f64,
}

impl Eta {
    fn new(plan: &SweepPlan, todo: &Todo, fuse_after: bool) -> Self {
        let (w, h) = (plan.base.grid.width_px, plan.base.grid.height_px);
        Eta {
            frames_left: todo.frames.len(),
            gts_left: todo.gts.len() + usize::from(todo.reference_gt),
            pinhole_left: todo.pinhole,
            fuse_left: fuse_after,
            frame_s: Vec::new(),
            gt_s: Vec::new(),
            fuse_pixel_frames: w as f64 * h as f64 * plan.frames.len() as f64,
        }
    }
    fn mean(v: &[f64]) -> Option<f64> {
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    }
    /// Seconds left, once one frame has been timed: frames and the pinhole reference at the
    /// mean frame time, ground truth at its mean time (before one is timed: 5 % of a frame, what
    /// the card scene measures), fusion at 0.7 µs per pixel and frame (measured on the 2-core
    /// reference machine: 5.3 s for 13 x 845 x 700).
    fn left_s(&self) -> Option<f64> {
        let frame = Self::mean(&self.frame_s)?;
        let gt = Self::mean(&self.gt_s).unwrap_or(0.05 * frame);
        let pin = if self.pinhole_left { frame } else { 0.0 };
        let fuse = if self.fuse_left { 0.7e-6 * self.fuse_pixel_frames } else { 0.0 };
        Some(self.frames_left as f64 * frame + self.gts_left as f64 * gt + pin + fuse)
    }
    fn say(&self) -> String {
        match self.left_s() {
            Some(s) => {
                let mut parts = Vec::new();
                if self.frames_left > 0 {
                    parts.push(format!("{} frame{}", self.frames_left, if self.frames_left == 1 { "" } else { "s" }));
                }
                if self.gts_left > 0 {
                    parts.push(format!("{} ground truth", self.gts_left));
                }
                if self.pinhole_left {
                    parts.push("pinhole reference".into());
                }
                if self.fuse_left {
                    parts.push("fusion".into());
                }
                if parts.is_empty() { "nothing left".into() } else { format!("about {} left ({})", human_duration(s), parts.join(", ")) }
            }
            None => "estimating the time left after the first frame".into(),
        }
    }
}

/// Render a sweep into `out_dir` (see the module docs for the layout), resuming: images already
/// complete *and rendered from the same inputs and settings* (their fingerprints, see
/// [`crate::fingerprint`]) are kept. An image on disk made from anything else is never mixed
/// into the dataset: the run stops with an error saying what changed, before rendering anything,
/// unless `opts.rerender_changed` asks to re-render the changed images of this run's range.
/// Writes `manifest.json` every time.
pub fn run_sweep(scene_path: &Path, out_dir: &Path, opts: &SweepOptions) -> Result<SweepReport> {
    let start = Instant::now();
    let load_mark = Mark::now();
    say(opts, format!("loading {}", scene_path.display()));
    let loaded = load_scene_file(scene_path)?;
    let plan = plan_sweep(&loaded, opts)?;
    let n = plan.frames.len();
    let range = opts.frames.unwrap_or((0, n));
    if range.0 >= range.1 || range.1 > n {
        return Err(Error::invalid("--frames", format!("{}..{}", range.0, range.1), format!("the sweep has frames 0..{n}")));
    }
    let todo = survey(&plan, out_dir, range, opts.rerender_changed)?;
    prepare_out_dir(&plan, out_dir, range)?;
    let mut run = Run {
        plan: &plan,
        scene: &loaded.scene,
        out_dir,
        opts,
        accel: None,
        eta: Eta::new(&plan, &todo, opts.fuse_after),
        report: SweepReport::empty(out_dir, n, range),
        writes: Writes::default(),
    };
    load_mark.add_to(&mut run.report.phases.load);
    run.announce(&todo, range);
    let made = run.frames(&todo, range).and_then(|()| run.reference_images(&todo));
    // The last image's writing is waited for even when a render failed (no thread outlives the
    // run); the first error is the one reported.
    let written = run.writes.wait(&mut run.report.phases);
    made.and(written)?;
    let finish_mark = Mark::now();
    let mut report = finish(&plan, out_dir, run.report, opts, &run.writes.cells)?;
    finish_mark.add_to(&mut report.phases.finish);
    report.elapsed_s = start.elapsed().as_secs_f64();
    say(opts, phase_summary(&report.phases));
    Ok(report)
}

/// A progress line on stderr (unless `--quiet`).
fn say(opts: &SweepOptions, msg: String) {
    if !opts.quiet {
        eprintln!("sweep: {msg}");
    }
}

/// What a run has to make, from [`survey`].
struct Todo {
    frames: Vec<usize>,
    /// Frames whose ground truth is to be written.
    gts: Vec<usize>,
    pinhole: bool,
    reference_gt: bool,
}

/// Compare every image of the dataset on disk with the plan — not only this run's range, so
/// shards rendered with other settings are found before anything is written. Images of this
/// run's range (the pinhole reference and the reference ground truth belong to the run that owns
/// frame 0) that are missing, or changed with `rerender_changed`, are to be made; any other
/// changed image stops the run with [`Error::DatasetMismatch`] naming what changed.
fn survey(plan: &SweepPlan, out_dir: &Path, (a, b): (usize, usize), rerender_changed: bool) -> Result<Todo> {
    let n = plan.frames.len();
    let gt_on = plan.spec.ground_truth;
    let owns_reference = a == 0;
    let mut changed: Vec<String> = Vec::new();
    let mut todo = Todo { frames: Vec::new(), gts: Vec::new(), pinhole: false, reference_gt: false };
    // Whether an image is to be made; a changed image outside what this run may redo is noted.
    let mut make = |what: String, state: OnDisk, mine: bool| match state {
        OnDisk::Current => false,
        OnDisk::Missing => mine,
        OnDisk::Changed(_) if mine && rerender_changed => true,
        OnDisk::Changed(d) => {
            changed.push(format!("{what}: {}", d.join("; ")));
            false
        }
    };
    for k in 0..n {
        let mine = a <= k && k < b;
        if make(format!("frame {k}"), frame_state(plan, out_dir, k), mine) {
            todo.frames.push(k);
        }
        if let Some(g) = &frame_files(k, n, gt_on).ground_truth {
            if make(format!("ground truth of frame {k}"), gt_state(plan, &out_dir.join(g), &plan.frames[k]), mine) {
                todo.gts.push(k);
            }
        }
    }
    if plan.spec.pinhole_reference {
        todo.pinhole = make("the pinhole reference".into(), pinhole_state(plan, out_dir), owns_reference);
    }
    if gt_on {
        let p = out_dir.join("ground_truth/reference.exr");
        todo.reference_gt = make("the reference ground truth".into(), gt_state(plan, &p, &plan.reference), owns_reference);
    }
    if changed.is_empty() {
        return Ok(todo);
    }
    let shown: Vec<&String> = changed.iter().take(6).collect();
    let more = if changed.len() > shown.len() { format!("\n  … and {} more", changed.len() - shown.len()) } else { String::new() };
    Err(Error::DatasetMismatch {
        dir: out_dir.to_path_buf(),
        message: format!(
            "holds images rendered from other inputs or settings than this run, and a dataset must not mix them:\n  {}{more}\n\
             Write to another --out, delete those files, or pass --rerender-changed to re-render the changed images of this run's \
             frame range (shards rendered with --frames need the same settings in every run).",
            shown.iter().map(|s| s.as_str()).collect::<Vec<_>>().join("\n  ")
        ),
    })
}

/// Create the dataset's folders and remove leftover temporaries of the files this run owns.
fn prepare_out_dir(plan: &SweepPlan, out_dir: &Path, (a, b): (usize, usize)) -> Result<()> {
    let n = plan.frames.len();
    let gt_on = plan.spec.ground_truth;
    let owns_reference = a == 0;
    for sub in ["frames", "ground_truth"] {
        if sub == "frames" || gt_on {
            let d = out_dir.join(sub);
            std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
        }
    }
    let mut frame_names = Vec::new();
    let mut gt_names = Vec::new();
    let file_name = |p: &str| Path::new(p).file_name().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    for k in a..b {
        let f = frame_files(k, n, gt_on);
        for p in [&f.exr, &f.png, &f.json] {
            frame_names.push(file_name(p));
        }
        if let Some(g) = &f.ground_truth {
            gt_names.push(file_name(g));
            gt_names.push(file_name(&g.replace(".exr", ".json")));
        }
    }
    if owns_reference {
        gt_names.push("reference.exr".into());
        gt_names.push("reference.json".into());
    }
    remove_stale_temps(&out_dir.join("frames"), &frame_names);
    remove_stale_temps(&out_dir.join("ground_truth"), &gt_names);
    if owns_reference {
        remove_stale_temps(out_dir, &["reference_pinhole.exr".into(), "reference_pinhole.png".into(), "reference_pinhole.json".into()]);
    }
    Ok(())
}

impl SweepReport {
    /// Nothing done yet, for frames `a..b` of `n`.
    fn empty(out_dir: &Path, n: usize, (a, b): (usize, usize)) -> Self {
        SweepReport {
            out_dir: out_dir.to_path_buf(),
            manifest: out_dir.join(dataset::MANIFEST_FILE),
            frames_total: n,
            frames_requested: (a..b).collect(),
            frames_rendered: Vec::new(),
            frames_skipped: Vec::new(),
            frame_render_s: Vec::new(),
            ground_truth_written: Vec::new(),
            pinhole_rendered: false,
            complete: false,
            contact_sheet: None,
            elapsed_s: 0.0,
            phases: PhaseTimes::default(),
        }
    }
}

/// One run in progress: the plan, the scene (its BVH built on first need), the ETA, the report.
struct Run<'a> {
    plan: &'a SweepPlan,
    scene: &'a crate::scene::Scene,
    out_dir: &'a Path,
    opts: &'a SweepOptions,
    accel: Option<Accel>,
    eta: Eta,
    report: SweepReport,
    writes: Writes,
}

/// The scene's BVH, built the first time an image needs it (a run with nothing to render never
/// builds it); the build's time goes to `phase`.
fn accel<'a>(slot: &'a mut Option<Accel>, scene: &crate::scene::Scene, phase: &mut PhaseTime) -> Result<&'a Accel> {
    if slot.is_none() {
        let m = Mark::now();
        *slot = Some(Accel::build(scene)?);
        m.add_to(phase);
    }
    Ok(slot.as_ref().unwrap_or_else(|| unreachable!()))
}

impl Run<'_> {
    /// The first progress line: how much is to be done.
    fn announce(&self, todo: &Todo, (a, b): (usize, usize)) {
        let (w, h) = (self.plan.base.grid.width_px, self.plan.base.grid.height_px);
        let total = todo.frames.len();
        if total + self.eta.gts_left + usize::from(todo.pinhole) > 0 {
            say(self.opts, format!("{total} of frames {a}..{b} to render ({} already complete), {w}x{h} px, {} spp; {}", (b - a) - total, self.plan.render.driver.spp, self.eta.say()));
        } else {
            say(self.opts, format!("frames {a}..{b} are complete and current; nothing to render"));
        }
    }

    /// Frames a..b: each frame's ground truth (if due), then the frame (if due).
    fn frames(&mut self, todo: &Todo, (a, b): (usize, usize)) -> Result<()> {
        let (plan, out_dir, opts) = (self.plan, self.out_dir, self.opts);
        let n = plan.frames.len();
        let total = todo.frames.len();
        let unit = plan.spec.kind.unit();
        let mut done_now = 0usize;
        for k in a..b {
            let f = frame_files(k, n, plan.spec.ground_truth);
            let cam = &plan.frames[k];
            let value = plan.spec.values[k];
            if let (Some(g), true) = (&f.ground_truth, todo.gts.contains(&k)) {
                let acc = accel(&mut self.accel, self.scene, &mut self.report.phases.accel)?;
                let t0 = Instant::now();
                let m = Mark::now();
                write_ground_truth(plan, cam, self.scene, acc, &out_dir.join(g))?;
                m.add_to(&mut self.report.phases.ground_truth);
                self.eta.gt_s.push(t0.elapsed().as_secs_f64());
                self.eta.gts_left -= 1;
                self.report.ground_truth_written.push(k);
            }
            if !todo.frames.contains(&k) {
                self.report.frames_skipped.push(k);
                continue;
            }
            let acc = accel(&mut self.accel, self.scene, &mut self.report.phases.accel)?;
            say(opts, format!("frame {k} ({}/{total} this run), {} = {value:+.4} {unit}", done_now + 1, plan.spec.kind.name()));
            let t0 = Instant::now();
            let cell = Some((k, SheetLayout::new(n, plan.base.grid.width_px, plan.base.grid.height_px)));
            let job = ImageJob { cam, render: &plan.render, exr: out_dir.join(&f.exr), what: json!({ "frame": k, "value": value, "unit": unit }), cell };
            let phases = (&mut self.report.phases, (|p| &mut p.frame_render) as fn(&mut PhaseTimes) -> &mut PhaseTime, WritePhase::Frame);
            let t = render_image(plan, self.scene, acc, job, !opts.quiet, phases, &mut self.writes)?;
            self.eta.frame_s.push(t0.elapsed().as_secs_f64());
            self.eta.frames_left -= 1;
            done_now += 1;
            self.report.frames_rendered.push(k);
            self.report.frame_render_s.push(t);
            say(opts, format!("frame {k} done in {t:.1} s; {done_now}/{total} this run; {}", self.eta.say()));
        }
        Ok(())
    }

    /// The pinhole reference and the reference pose's ground truth (if due).
    fn reference_images(&mut self, todo: &Todo) -> Result<()> {
        let (plan, out_dir, opts) = (self.plan, self.out_dir, self.opts);
        if todo.pinhole {
            let acc = accel(&mut self.accel, self.scene, &mut self.report.phases.accel)?;
            let render = plan.pinhole_render();
            say(opts, format!("rendering the pinhole reference (all-in-focus view of the reference pose), {} spp", render.driver.spp));
            let t0 = Instant::now();
            let what = json!({ "reference_pinhole": true, "value": plan.spec.reference_value, "unit": plan.spec.kind.unit() });
            let cam = plan.pinhole_camera();
            let job = ImageJob { cam: &cam, render: &render, exr: out_dir.join("reference_pinhole.exr"), what, cell: None };
            let phases = (&mut self.report.phases, (|p| &mut p.pinhole_render) as fn(&mut PhaseTimes) -> &mut PhaseTime, WritePhase::Pinhole);
            render_image(plan, self.scene, acc, job, !opts.quiet, phases, &mut self.writes)?;
            // The last render of the run: its film goes now.
            self.writes.spare_film = None;
            self.eta.pinhole_left = false;
            self.report.pinhole_rendered = true;
            say(opts, format!("pinhole reference done in {:.1} s; {}", t0.elapsed().as_secs_f64(), self.eta.say()));
        }
        if todo.reference_gt {
            let acc = accel(&mut self.accel, self.scene, &mut self.report.phases.accel)?;
            let t0 = Instant::now();
            let m = Mark::now();
            write_ground_truth(plan, &plan.reference, self.scene, acc, &out_dir.join("ground_truth/reference.exr"))?;
            m.add_to(&mut self.report.phases.ground_truth);
            self.eta.gts_left -= 1;
            say(opts, format!("reference ground truth done in {:.1} s", t0.elapsed().as_secs_f64()));
        }
        Ok(())
    }
}

/// The closing progress line: wall (CPU) seconds of each phase that ran.
fn phase_summary(p: &PhaseTimes) -> String {
    let parts: Vec<String> = [
        ("load", &p.load),
        ("BVH", &p.accel),
        ("frame renders", &p.frame_render),
        ("frame writes", &p.frame_write),
        ("pinhole render", &p.pinhole_render),
        ("pinhole write", &p.pinhole_write),
        ("ground truth", &p.ground_truth),
        ("manifest + contact sheet", &p.finish),
    ]
    .iter()
    .filter(|(_, t)| t.count > 0)
    .map(|(name, t)| match t.cpu_s {
        Some(c) => format!("{name} {:.1} s ({c:.1} s CPU)", t.wall_s),
        None => format!("{name} {:.1} s", t.wall_s),
    })
    .collect();
    format!("time by phase, wall (CPU): {}", parts.join(", "))
}

/// The manifest (always) and the contact sheet (once every frame is there).
fn finish(plan: &SweepPlan, out_dir: &Path, mut report: SweepReport, opts: &SweepOptions, cells: &BTreeMap<usize, (SheetLayout, Image)>) -> Result<SweepReport> {
    let mut manifest = build_manifest(plan, out_dir)?;
    if manifest.frames.iter().all(|f| f.complete) {
        let sheet = out_dir.join("contact_sheet.png");
        if !report.frames_rendered.is_empty() || !sheet.is_file() {
            say(opts, "writing the contact sheet".into());
            write_contact_sheet(&manifest, out_dir, &sheet, cells)?;
        }
        manifest.contact_sheet = Some("contact_sheet.png".into());
        report.contact_sheet = Some(sheet);
    }
    write_json(&report.manifest, &serde_json::to_value(&manifest).map_err(|e| Error::parse(&report.manifest, e.to_string()))?)?;
    report.complete = manifest.complete;
    Ok(report)
}
