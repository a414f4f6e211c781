//! The benchmark suite behind `cargo run --release --bin bench -- <suite>`: one line per
//! measurement, `key=value` pairs, so results can be grepped and compared with the reference
//! figures in `SPEC.md`. Timings are wall-clock on one thread.

mod attacks;
mod envs;
mod games;
mod train;

pub use envs::bench_envs;

/// The suites `bench` knows, for `--help` and errors.
pub const SUITES: &[&str] = &["envs", "games-baselines", "train", "attacks"];

/// Runs suite `name`, printing its lines to stdout.
///
/// # Errors
/// An unknown suite name, listing the valid ones.
pub fn run(name: &str, filter: Option<&str>) -> Result<(), String> {
    match name {
        "envs" => {
            bench_envs(filter);
            Ok(())
        }
        "train" => {
            train::bench_train(filter);
            Ok(())
        }
        "attacks" => {
            attacks::bench_attacks(filter);
            Ok(())
        }
        "games-baselines" => {
            games::bench_games_baselines(filter);
            Ok(())
        }
        other => Err(format!(
            "unknown bench suite `{other}`; valid: {}",
            SUITES.join(", ")
        )),
    }
}
