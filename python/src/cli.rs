//! The `tiltlens` command line inside the extension: the main crate's `src/main.rs`, compiled
//! here unchanged (build.rs only drops its `//!` lines), and an entry point that takes argv
//! explicitly (a console script's process arguments belong to the Python interpreter).

#![allow(dead_code)] // main.rs's own `main` is not used here

include!(concat!(env!("OUT_DIR"), "/cli_main.rs"));

/// Run the command line on `argv` (argv[0] is the program name); returns the exit status
/// exactly as the binary's `main` would exit (clap's status for usage errors, --help, --version).
pub fn entry(argv: Vec<String>) -> i32 {
    let cli = match Cli::try_parse_from(argv) {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return e.exit_code();
        }
    };
    match run(cli) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("tiltlens: error: {}", error_report(&e));
            1
        }
    }
}
