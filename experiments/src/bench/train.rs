//! `bench train`: env steps per second of training, updates included, one thread.
//!
//! Prints `algo=<algo> env=<env> env_steps_per_sec=<N>` per case. The reference cases (PPO on
//! hopper and pong, A2C and DQN on pong) print `skipped=<reason>` while their env or network
//! is missing; the classic-control cases always run.

use feint_agents::run::make_trainer;
use feint_agents::Algo;
use std::time::Instant;

/// `(algo, env, env steps to time)`.
const CASES: &[(Algo, &str, u64)] = &[
    (Algo::Ppo, "hopper", 8192),
    (Algo::Ppo, "pong", 4096),
    (Algo::A2c, "pong", 4096),
    (Algo::Dqn, "pong", 4096),
    (Algo::Ppo, "cartpole", 8192),
    (Algo::Ppo, "pendulum", 8192),
    (Algo::A2c, "cartpole", 8000),
    (Algo::Dqn, "cartpole", 8192),
];

/// Runs the training benchmark, printing one line per case whose name contains `filter`.
pub fn bench_train(filter: Option<&str>) {
    // dfdx's matmuls use rayon: pin them to one thread before its pool starts.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let ids = feint_envs::env_ids();
    for &(algo, env, steps) in CASES {
        let name = format!("{algo}-{env}");
        if filter.is_some_and(|f| !name.contains(f)) {
            continue;
        }
        if !ids.contains(&env) {
            println!("algo={algo} env={env} skipped=env-not-registered");
            continue;
        }
        let mut t = match make_trainer(algo, env, steps, 0, false) {
            Ok(t) => t,
            Err(e) => {
                let reason = e.to_string().replace(' ', "_");
                println!("algo={algo} env={env} skipped={reason}");
                continue;
            }
        };
        let start = Instant::now();
        let mut failed = None;
        while t.global_step() < steps {
            if let Err(e) = t.iterate() {
                failed = Some(e.to_string());
                break;
            }
        }
        match failed {
            Some(e) => println!("algo={algo} env={env} skipped={}", e.replace(' ', "_")),
            None => {
                let sps = t.global_step() as f64 / start.elapsed().as_secs_f64();
                println!("algo={algo} env={env} env_steps_per_sec={sps:.0}");
            }
        }
    }
}
