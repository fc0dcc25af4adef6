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
    }
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("tiltlens: error: {e:#}");
        std::process::exit(1);
    }
}
