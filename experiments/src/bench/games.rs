//! `bench games-baselines`: the mean and std return of a uniform-random and of the scripted
//! player on every arcade game, 100 episodes each (env seeds 0–99, default config).

use feint_envs::arcade::{baseline, IDS};

/// Episodes per policy and game.
pub const EPISODES: usize = 100;

/// Prints `game=<id> random_mean=<x> random_std=<y> scripted_mean=<x> scripted_std=<y>
/// episodes=100` for every arcade game whose id contains `filter` (population std).
/// Returns how many cases matched `filter` (all of them without one).
pub fn bench_games_baselines(filter: Option<&str>) -> usize {
    let mut matched = 0;
    for &id in IDS {
        if filter.is_some_and(|f| !id.contains(f)) {
            continue;
        }
        matched += 1;
        let random = baseline(id, false, EPISODES).expect("arcade ids build");
        let scripted = baseline(id, true, EPISODES).expect("arcade ids build");
        print!(
            "game={id} random_mean={:.2} random_std={:.2} ",
            random.mean, random.std
        );
        print!(
            "scripted_mean={:.2} scripted_std={:.2} ",
            scripted.mean, scripted.std
        );
        print!(
            "episodes={EPISODES} random_steps_mean={:.0} ",
            random.mean_steps
        );
        println!("scripted_steps_mean={:.0}", scripted.mean_steps);
    }
    matched
}
