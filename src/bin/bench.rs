//! `cargo run --release --bin bench -- <suite> [filter]`: prints one `key=value` line per
//! measurement. Suites: see `feint_experiments::bench::SUITES`.

use clap::Parser;

/// Benchmarks, one thread, printed as `key=value` lines.
#[derive(Parser, Debug)]
#[command(name = "bench", version)]
struct Args {
    /// The suite to run.
    #[arg(value_parser = clap::builder::PossibleValuesParser::new(feint_experiments::bench::SUITES))]
    suite: String,
    /// Only run cases whose name contains this.
    filter: Option<String>,
}

fn main() {
    feint::init_process();
    let args = Args::parse();
    if let Err(e) = feint_experiments::bench::run(&args.suite, args.filter.as_deref()) {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}
