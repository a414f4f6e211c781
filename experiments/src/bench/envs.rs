//! `bench envs`: env steps per second with uniform-random actions, resets included.

use feint_envs::{env_ids, make, Env};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};

/// Steps/s of `env` under random actions for about `budget` of wall time.
pub fn steps_per_sec(env: &mut dyn Env, seed: u64, budget: Duration) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let space = env.action_space().clone();
    let mut episode = 0u64;
    env.reset(seed);
    let start = Instant::now();
    let mut steps = 0u64;
    while start.elapsed() < budget {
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
}

/// Prints `env=<id> steps_per_sec=<N>` for every registered env whose id contains `filter`.
pub fn bench_envs(filter: Option<&str>) {
    for id in env_ids() {
        if filter.is_some_and(|f| !id.contains(f)) {
            continue;
        }
        let mut env = make(id).expect("registered ids build");
        let sps = steps_per_sec(env.as_mut(), 0, Duration::from_secs(2));
        println!("env={id} steps_per_sec={sps:.0}");
    }
}
