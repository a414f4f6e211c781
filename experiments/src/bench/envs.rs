//! `bench envs`: env steps per second with uniform-random actions, resets included.

use feint_attacks::median;
use feint_envs::{env_ids, make, Env};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};

/// Steps/s of `env` under random actions in each of `windows` consecutive windows of about
/// `window` wall time (one rollout throughout).
pub fn window_rates(env: &mut dyn Env, seed: u64, window: Duration, windows: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let space = env.action_space().clone();
    let mut episode = 0u64;
    env.reset(seed);
    (0..windows)
        .map(|_| {
            let start = Instant::now();
            let mut steps = 0u64;
            while start.elapsed() < window {
                // Check the clock every 256 steps so timing stays off the hot path.
                for _ in 0..256 {
                    let a = space.sample(&mut rng);
                    let step = env.step(&a).expect("random actions are valid");
                    steps += 1;
                    if step.done() {
                        episode += 1;
                        env.reset(seed.wrapping_add(episode));
                    }
                }
            }
            steps as f64 / start.elapsed().as_secs_f64()
        })
        .collect()
}

/// Windows per env: the host's speed drifts by ±20% from second to second (measured: 15k–22k
/// halfcheetah steps/s over eight 2 s runs on an idle machine), so one window is too noisy.
const WINDOWS: usize = 5;

/// Prints `env=<id> steps_per_sec=<N>` (the median of five one-second windows, `WINDOWS`) for
/// every registered env whose id contains `filter`; the windows' range goes to stderr.
/// Returns how many cases matched `filter` (all of them without one).
pub fn bench_envs(filter: Option<&str>) -> usize {
    let mut matched = 0;
    for id in env_ids() {
        if filter.is_some_and(|f| !id.contains(f)) {
            continue;
        }
        matched += 1;
        let mut env = make(id).expect("registered ids build");
        let rates = window_rates(env.as_mut(), 0, Duration::from_secs(1), WINDOWS);
        let (lo, hi) = rates
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, h), &r| (l.min(r), h.max(r)));
        println!("env={id} steps_per_sec={:.0}", median(&rates));
        eprintln!("env={id} windows={WINDOWS} min={lo:.0} max={hi:.0}");
    }
    matched
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
    }

    #[test]
    fn every_window_counts_steps() {
        let mut env = make("cartpole").unwrap();
        let rates = window_rates(env.as_mut(), 0, Duration::from_millis(5), 3);
        assert_eq!(rates.len(), 3);
        assert!(rates.iter().all(|&r| r > 0.0), "{rates:?}");
    }
}
