//! The `tiltlens` command line: a thin front end over the library (anyhow lives only here).

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(name = "tiltlens", version, about = "Physically based tilted-lens image simulator")]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Memory limit in GB (default: env TILTLENS_MEMORY_LIMIT_GB, else the available memory);
    /// requests estimated to need more are refused before loading.
    // Listed after every subcommand's own options, before --quiet/--force (RenderFlags).
    #[arg(long, global = true, display_order = 900)]
    memory_limit_gb: Option<f64>,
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

/// The render overrides of `render` and `sweep`, declared once (help texts as `render` words
/// them; `sweep` rewords a few for its many images with `mut_arg`).
#[derive(clap::Args)]
struct RenderFlags {
    /// Samples per pixel (replaces render.spp; the cap with --time-budget / --target-error).
    #[arg(long)]
    spp: Option<u32>,
    /// Worker threads (default: all cores); never changes the image.
    #[arg(long)]
    threads: Option<usize>,
    /// Sampler seed (replaces render.seed); the same seed and spp give the same image.
    #[arg(long)]
    seed: Option<u64>,
    /// Wall-clock budget (s); stops between passes.
    #[arg(long)]
    time_budget: Option<f64>,
    /// Stop when the estimated relative error reaches this.
    #[arg(long)]
    target_error: Option<f64>,
    /// No progress bar.
    #[arg(short, long, display_order = 901)]
    quiet: bool,
}

impl RenderFlags {
    fn overrides(&self) -> tiltlens::settings::RenderOverrides {
        tiltlens::settings::RenderOverrides {
            spp: self.spp,
            seed: self.seed,
            threads: self.threads,
            time_budget_s: self.time_budget,
            target_relative_error: self.target_error,
        }
    }
}

#[derive(clap::Args)]
#[command(
    mut_arg("spp", |a| a.help("Samples per pixel per frame (replaces render.spp)")),
    mut_arg("threads", |a| a.help("Worker threads (default: all cores); never changes the images")),
    mut_arg("seed", |a| a.help("Sampler seed (replaces render.seed); the same seed and spp give the same images")),
    mut_arg("time_budget", |a| a.help("Wall-clock budget (s) per image; stops between passes")),
    mut_arg("target_error", |a| a.help("Stop an image when its estimated relative error reaches this")),
    mut_arg("quiet", |a| a.help("No progress output (errors only)")),
)]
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
    #[command(flatten)]
    render: RenderFlags,
    /// Fuse the dataset when every frame is present.
    #[arg(long)]
    fuse: bool,
    /// Re-render the frames of this run's range that were rendered from other inputs or settings
    /// (default: refuse to mix them into one dataset, saying what changed).
    #[arg(long)]
    rerender_changed: bool,
    /// Print the full JSON report on stdout (the default when stdout is not a terminal).
    #[arg(long)]
    json: bool,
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
    /// Print the full JSON report on stdout (the default when stdout is not a terminal).
    #[arg(long)]
    json: bool,
    /// No progress output.
    #[arg(short, long)]
    quiet: bool,
}

#[derive(clap::Args)]
struct RenderArgs {
    /// Scene file (.toml) or model (.gltf, .glb, .obj).
    input: PathBuf,
    /// Output EXR; the PNG and JSON sidecar are written beside it (x.exr → x.png, x.json).
    #[arg(short, long)]
    output: Option<PathBuf>,
    #[command(flatten)]
    render: RenderFlags,
    /// Image width for models rendered without a scene file (default 640).
    #[arg(long)]
    width: Option<u32>,
    /// Image height for models rendered without a scene file (default: keep the camera's aspect).
    #[arg(long)]
    height: Option<u32>,
    /// Overwrite an existing output file even if tiltlens did not write it.
    #[arg(long, display_order = 902)]
    force: bool,
}

fn read_request(path: &Path) -> Result<(String, PathBuf)> {
    if path == Path::new("-") {
        let src = PathBuf::from("<stdin>");
        let s = tiltlens::limits::read_stream_bounded(std::io::stdin().lock(), tiltlens::limits::MAX_TEXT_BYTES, &src)?;
        Ok((s, src))
    } else {
        let s = tiltlens::limits::read_text_bounded(path, tiltlens::limits::MAX_TEXT_BYTES, "the request")?;
        Ok((s, path.to_path_buf()))
    }
}

fn print_json(v: &serde_json::Value) -> Result<()> {
    println!("{}", serde_json::to_string_pretty(v)?);
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    use tiltlens::optics_json as c;
    if let Some(gb) = cli.memory_limit_gb {
        tiltlens::limits::set_memory_limit_gb(gb)?;
    }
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
            let report = fuse(&args.dataset, args.output.as_deref(), args.measure.as_deref(), &args.method, args.resampler.as_deref(), !args.quiet)?;
            if args.json || !std::io::stdout().is_terminal() {
                print_json(&report)?;
            }
            if !args.quiet {
                eprintln!("tiltlens: fused {} in {:.1} s: {}", args.dataset.display(), report["elapsed_s"].as_f64().unwrap_or(0.0), report["out_dir"].as_str().unwrap_or(""));
            }
            Ok(())
        }
        Command::ExportMitsuba { scene, out } => {
            let t0 = std::time::Instant::now();
            eprintln!("export-mitsuba: loading {}", scene.display());
            let ls = tiltlens::scene::description::load_scene_file(&scene)?;
            eprintln!("export-mitsuba: writing {} triangles, {} textures to {}", ls.scene.triangles.len(), ls.scene.textures.len(), out.display());
            let report = tiltlens::mitsuba_export::export_scene(&ls.scene, &ls.camera, ls.render.integrator.max_depth, ls.render.driver.spp, &out)?;
            for what in &report.not_exported {
                eprintln!("export-mitsuba: warning: not exported (Mitsuba gets the geometric pupil camera): {what}");
            }
            eprintln!("export-mitsuba: wrote {} in {:.1} s", out.join("scene.json").display(), t0.elapsed().as_secs_f64());
            print_json(&serde_json::json!({ "exported": out.display().to_string(), "triangles": ls.scene.triangles.len(), "not_exported": report.not_exported }))
        }
    }
}

fn render(a: RenderArgs) -> Result<()> {
    let quiet = a.render.quiet;
    let req = tiltlens::pipeline::RenderRequest {
        input: a.input,
        output: a.output,
        overrides: a.render.overrides(),
        model_width_px: a.width,
        model_height_px: a.height,
        force: a.force,
        progress: !quiet,
    };
    let r = tiltlens::pipeline::render_file(&req)?;
    if !quiet {
        eprintln!(
            "tiltlens: wrote {} ({} spp, {:.2} s, estimated relative error {:.4})",
            r.exr.display(),
            r.result.spp_taken,
            r.result.elapsed_s,
            r.result.estimated_relative_error
        );
    }
    Ok(())
}

fn sweep(a: SweepArgs) -> Result<()> {
    use tiltlens::sweep as sw;
    let frames = a.frames.as_deref().map(sw::parse_frames).transpose()?;
    let out = a.out.unwrap_or_else(|| PathBuf::from("out").join(a.scene.file_stem().unwrap_or_default()));
    let quiet = a.render.quiet;
    let opts = sw::SweepOptions {
        frames,
        scale: a.scale,
        render: a.render.overrides(),
        quiet,
        rerender_changed: a.rerender_changed,
        fuse_after: a.fuse,
    };
    let report = sw::run_sweep(&a.scene, &out, &opts)?;
    let mut summary = serde_json::json!({ "sweep": report });
    let mut fused_png = None;
    if a.fuse {
        if report.complete {
            let f = fuse(&out, None, None, &[], None, !quiet)?;
            fused_png = f["outputs"][0]["png"].as_str().map(str::to_string);
            summary["fuse"] = f;
        } else {
            eprintln!("tiltlens: not fusing: the dataset is incomplete (render the remaining frames first)");
        }
    }
    if a.json || !std::io::stdout().is_terminal() {
        print_json(&summary)?;
    }
    if !quiet {
        let d = out.display();
        let state = if report.complete {
            format!("complete ({} frames)", report.frames_total)
        } else {
            let (a, b) = (report.frames_requested[0], report.frames_requested[report.frames_requested.len() - 1] + 1);
            format!("incomplete (this run did frames {a}..{b} of {}; when every range is done, run once without --frames)", report.frames_total)
        };
        eprintln!(
            "tiltlens: dataset {d} {state} in {}: manifest {}{}{}",
            sw::human_duration(report.elapsed_s),
            report.manifest.display(),
            report.contact_sheet.as_ref().map(|c| format!(", contact sheet {}", c.display())).unwrap_or_default(),
            fused_png.map(|p| format!(", omnifocus {p}")).unwrap_or_default(),
        );
    }
    Ok(())
}

fn fuse(dataset: &Path, out: Option<&Path>, measure: Option<&str>, methods: &[String], resampler: Option<&str>, progress: bool) -> Result<serde_json::Value> {
    use tiltlens::sweep::fuse as f;
    let mut opts = f::FuseOptions { progress, ..Default::default() };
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
