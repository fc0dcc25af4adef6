//! The `tiltlens` command line: a thin front end over the library (anyhow lives only here).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::io::Read;
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(name = "tiltlens", version, about = "Physically based tilted-lens image simulator")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Eq. 12 image points for object points (JSON request file or - for stdin).
    ImagePoints { request: PathBuf },
    /// Focusing: the in-focus sensor, or every lens tilt that focuses an object plane.
    Focus { request: PathBuf },
    /// Inter-image homography between two lens poses.
    Homography { request: PathBuf },
    /// Paraxial analysis of a lens prescription (TOML or pbrt lens file).
    Lens { prescription: PathBuf },
    /// Render a scene file (.toml) or a model (.gltf/.glb/.obj) with its own camera.
    Render(RenderArgs),
    /// Render a tilt sweep (the scene's [sweep] table) into a dataset directory; resumable.
    Sweep(SweepArgs),
    /// Register and fuse a sweep dataset into omnifocus images.
    Fuse(FuseArgs),
    /// Write the loaded scene as a Mitsuba 3 scene (for reference/crosscheck.py).
    ExportMitsuba {
        scene: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(clap::Args)]
struct SweepArgs {
    scene: PathBuf,
    /// Dataset directory (default: out/<scene name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Render only frames A..B (A included, B excluded), e.g. for a batch-scheduler array job.
    #[arg(long)]
    frames: Option<String>,
    /// Sensor scale factor (replaces camera.sensor.scale; 1 = full resolution).
    #[arg(long)]
    scale: Option<f64>,
    #[arg(long)]
    spp: Option<u32>,
    #[arg(long)]
    threads: Option<usize>,
    #[arg(long)]
    seed: Option<u64>,
    /// Fuse the dataset when every frame is present.
    #[arg(long)]
    fuse: bool,
    #[arg(short, long)]
    quiet: bool,
}

#[derive(clap::Args)]
struct FuseArgs {
    /// A dataset directory written by `tiltlens sweep`.
    dataset: PathBuf,
    /// Output directory (default: DATASET/fused).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Focus measure: log[:SIGMA_PX], lapvar[:WINDOW_PX] or tenengrad[:WINDOW_PX].
    #[arg(long)]
    measure: Option<String>,
    /// Fusion methods (repeatable): argmax, pyramid[:LEVELS].
    #[arg(long)]
    method: Vec<String>,
    /// Resampler for registration: lanczos3, bicubic or bilinear.
    #[arg(long)]
    resampler: Option<String>,
}

#[derive(clap::Args)]
struct RenderArgs {
    /// Scene file (.toml) or model (.gltf, .glb, .obj).
    input: PathBuf,
    /// Output EXR; the PNG and JSON sidecar are written beside it (x.exr → x.png, x.json).
    #[arg(short, long)]
    output: Option<PathBuf>,
    #[arg(long)]
    spp: Option<u32>,
    #[arg(long)]
    threads: Option<usize>,
    #[arg(long)]
    seed: Option<u64>,
    /// Wall-clock budget (s); stops between passes.
    #[arg(long)]
    time_budget: Option<f64>,
    /// Stop when the estimated relative error reaches this.
    #[arg(long)]
    target_error: Option<f64>,
    /// Image width for models rendered without a scene file (default 640).
    #[arg(long)]
    width: Option<u32>,
    /// Image height for models rendered without a scene file (default: keep the camera's aspect).
    #[arg(long)]
    height: Option<u32>,
    /// No progress bar.
    #[arg(short, long)]
    quiet: bool,
}

fn read_request(path: &Path) -> Result<(String, PathBuf)> {
    if path == Path::new("-") {
        let mut s = String::new();
        std::io::stdin().read_to_string(&mut s).context("reading the request from stdin")?;
        Ok((s, PathBuf::from("<stdin>")))
    } else {
        let s = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Ok((s, path.to_path_buf()))
    }
}

fn print_json(v: &serde_json::Value) -> Result<()> {
    println!("{}", serde_json::to_string_pretty(v)?);
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    use tiltlens::cli as c;
    match cli.command {
        Command::ImagePoints { request } => {
            let (text, src) = read_request(&request)?;
            print_json(&c::image_points(&text, &src)?)
        }
        Command::Focus { request } => {
            let (text, src) = read_request(&request)?;
            print_json(&c::focus(&text, &src)?)
        }
        Command::Homography { request } => {
            let (text, src) = read_request(&request)?;
            print_json(&c::homography(&text, &src)?)
        }
        Command::Lens { prescription } => print_json(&c::lens_analysis(&prescription)?),
        Command::Render(args) => render(args),
        Command::Sweep(args) => sweep(args),
        Command::Fuse(args) => {
            let report = fuse(&args.dataset, args.output.as_deref(), args.measure.as_deref(), &args.method, args.resampler.as_deref())?;
            print_json(&report)
        }
        Command::ExportMitsuba { scene, out } => {
            let ls = tiltlens::scene::description::load_scene_file(&scene)?;
            tiltlens::mitsuba_export::export_scene(&ls.scene, &ls.camera, ls.render.max_depth, ls.render.spp, &out)?;
            print_json(&serde_json::json!({ "exported": out.display().to_string(), "triangles": ls.scene.triangles.len() }))
        }
    }
}

fn is_scene_file(p: &Path) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("toml"))
}

fn render(a: RenderArgs) -> Result<()> {
    use tiltlens::scene::description as d;
    let ls = if is_scene_file(&a.input) {
        d::load_scene_file(&a.input)?
    } else {
        d::load_model_as_scene(&a.input, a.width.unwrap_or(0), a.height.unwrap_or(0))?
    };
    let mut settings = ls.render.clone();
    if let Some(v) = a.spp {
        settings.spp = v;
    }
    if let Some(v) = a.seed {
        settings.seed = v;
    }
    if a.threads.is_some() {
        settings.threads = a.threads;
    }
    if a.time_budget.is_some() {
        settings.time_budget_s = a.time_budget;
    }
    if a.target_error.is_some() {
        settings.target_relative_error = a.target_error;
    }
    let exr = match a.output {
        Some(o) => o.with_extension("exr"),
        None if is_scene_file(&a.input) => ls.output.path.clone(),
        None => PathBuf::from("out").join(a.input.file_stem().unwrap_or_default()).with_extension("exr"),
    };
    let accel = tiltlens::accel::Accel::build(&ls.scene)?;
    let result = tiltlens::pipeline::render_scene(&ls.scene, &accel, &ls.camera, &settings, !a.quiet)?;
    let layers: Vec<tiltlens::output::Layer> = ls.output.layers.clone();
    let sidecar = serde_json::json!({
        "software": { "name": "tiltlens", "version": env!("CARGO_PKG_VERSION") },
        "input": a.input.display().to_string(),
        "camera": ls.camera_desc,
        "render_settings": settings,
        "result": tiltlens::pipeline::render_summary(&result),
        "exr_channels": "R,G,B (+ Z: depth mm, P.x/P.y/P.z, N.x/N.y/N.z, variance.R/G/B when requested)",
    });
    tiltlens::pipeline::write_render_exposed(&exr, &result, &layers, &sidecar, ls.exposure.as_ref())?;
    if !a.quiet {
        eprintln!(
            "tiltlens: wrote {} ({} spp, {:.2} s, estimated relative error {:.4})",
            exr.display(),
            result.spp_taken,
            result.elapsed_s,
            result.estimated_relative_error
        );
    }
    Ok(())
}

fn sweep(a: SweepArgs) -> Result<()> {
    use tiltlens::sweep as sw;
    let frames = a.frames.as_deref().map(sw::parse_frames).transpose()?;
    let out = a.out.unwrap_or_else(|| PathBuf::from("out").join(a.scene.file_stem().unwrap_or_default()));
    let opts = sw::SweepOptions { frames, scale: a.scale, spp: a.spp, threads: a.threads, seed: a.seed, quiet: a.quiet };
    let report = sw::run_sweep(&a.scene, &out, &opts)?;
    let mut summary = serde_json::json!({ "sweep": report });
    if a.fuse {
        if report.complete {
            summary["fuse"] = serde_json::to_value(fuse(&out, None, None, &[], None)?)?;
        } else {
            eprintln!("tiltlens: not fusing: the dataset is incomplete (render the remaining frames first)");
        }
    }
    print_json(&summary)
}

fn fuse(dataset: &Path, out: Option<&Path>, measure: Option<&str>, methods: &[String], resampler: Option<&str>) -> Result<serde_json::Value> {
    use tiltlens::sweep::fuse as f;
    let mut opts = f::FuseOptions::default();
    if let Some(m) = measure {
        opts.measure = f::parse_measure(m)?;
    }
    if !methods.is_empty() {
        opts.methods = methods.iter().map(|m| f::parse_method(m)).collect::<tiltlens::Result<_>>()?;
    }
    if let Some(r) = resampler {
        opts.resampler = f::parse_resampler(r)?;
    }
    Ok(serde_json::to_value(f::fuse_dataset(dataset, out, &opts)?)?)
}

/// The error and its causes, each cause once: library errors such as `Error::Io` already print
/// their source in their own message, so a cause whose text is already there is not repeated.
fn error_report(e: &anyhow::Error) -> String {
    let mut msg = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !msg.contains(&c) {
            msg.push_str(": ");
            msg.push_str(&c);
        }
    }
    msg
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("tiltlens: error: {}", error_report(&e));
        std::process::exit(1);
    }
}
