//! Prepares the main crate's command line (`../src/main.rs`) for inclusion as a module of the
//! extension (src/cli.rs), so that the wheel's `tiltlens` command is the very same program as
//! the Rust binary. `include!` cannot take a file's inner doc comments (`//!`), so they are
//! dropped; nothing else is changed.

use std::path::PathBuf;

fn main() {
    let src = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap()).join("../src/main.rs");
    println!("cargo:rerun-if-changed={}", src.display());
    let text = std::fs::read_to_string(&src).unwrap_or_else(|e| panic!("reading {}: {e}", src.display()));
    let body: String = text.lines().filter(|l| !l.trim_start().starts_with("//!")).map(|l| format!("{l}\n")).collect();
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap()).join("cli_main.rs");
    std::fs::write(&out, body).unwrap_or_else(|e| panic!("writing {}: {e}", out.display()));
}
