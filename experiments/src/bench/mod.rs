//! The benchmark suite behind `cargo run --release --bin bench -- <suite>`: one line per
//! measurement, `key=value` pairs, so results can be grepped and compared with the reference
//! figures in `SPEC.md`. Timings are wall-clock on one thread (the `bench` binary's
//! `feint::init_process` keeps the matrix products on the calling thread).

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
/// An unknown suite name, listing the valid ones; a filter that matches no case of the suite
/// (a typo would otherwise print nothing and exit 0).
pub fn run(name: &str, filter: Option<&str>) -> Result<(), String> {
    let matched = match name {
        "envs" => bench_envs(filter),
        "train" => train::bench_train(filter),
        "attacks" => attacks::bench_attacks(filter),
        "games-baselines" => games::bench_games_baselines(filter),
        other => {
            return Err(format!(
                "unknown bench suite `{other}`; valid: {}",
                SUITES.join(", ")
            ))
        }
    };
    match (matched, filter) {
        (0, Some(f)) => Err(format!(
            "filter `{f}` matches no case of suite `{name}` (cases are matched by substring of \
             their name, e.g. `ppo-hopper` for train, `two-stage-pgd10-hopper` for attacks)"
        )),
        _ => Ok(()),
    }
}
