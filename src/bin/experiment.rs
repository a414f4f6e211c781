//! `cargo run --release --bin experiment [-- <command>]`: regenerates feint's tables and
//! figures. Thin main: parses flags, calls `feint_experiments::cli::run`, maps errors to exit
//! codes.

use clap::Parser;

fn main() {
    feint::init_process();
    let args = feint_experiments::cli::Args::parse();
    if let Err(e) = feint_experiments::cli::run(&args) {
        eprintln!("error: {}", feint::error_report(e.as_ref()));
        std::process::exit(1);
    }
}
