//! `bench train`: env steps per second of training, updates included, one thread.
//!
//! Prints `algo=<algo> env=<env> env_steps_per_sec=<N>` per case (or `skipped=<reason>` when
//! the env is not registered or the trainer refuses it). Each case runs untimed until its
//! learner is in steady state (DQN: past `learning_starts`, so gradient steps are timed), then
//! times a fixed number of env steps. The trainers use their presets (`make_trainer`), except
//! DQN, whose learning starts after 1,000 steps here instead of the preset's (pixels: 10k) so
//! the warm-up stays short; the timed part is the preset's steady state.

use feint_agents::dqn::{Dqn, DqnConfig};
use feint_agents::nets::Arch;
use feint_agents::run::make_trainer;
use feint_agents::{AgentError, Algo, Trainer};
use std::time::Instant;

/// `(algo, env, env steps to time)`.
const CASES: &[(Algo, &str, u64)] = &[
    (Algo::Ppo, "hopper", 8192),
    // 4 iterations: ε_t ramps over 3 of them, so all but the first minibatch run the inner max.
    (Algo::SaPpo, "hopper", 8192),
    // Victim steps; each iteration also runs the adversary's rollout and update.
    (Algo::AtlaPpo, "hopper", 8192),
    // ATLA with the director and its FGSM actor, plus SA-PPO's regulariser (2 SGLD steps).
    (Algo::PaAtlaPpo, "hopper", 8192),
    (Algo::Ppo, "pong", 4096),
    (Algo::A2c, "pong", 4000),
    (Algo::Dqn, "pong", 4096),
    (Algo::Ppo, "cartpole", 8192),
    (Algo::Ppo, "pendulum", 8192),
    (Algo::A2c, "cartpole", 8000),
    (Algo::Dqn, "cartpole", 8192),
];

/// DQN's learning start in the benchmark (see the module docs).
const DQN_WARMUP: u64 = 1000;

/// The trainer of one case, sized for `warmup + steps`; returns it and its warm-up length.
fn trainer(algo: Algo, env: &str, steps: u64) -> Result<(Box<dyn Trainer>, u64), AgentError> {
    if algo != Algo::Dqn {
        return Ok((make_trainer(algo, env, steps, 0, false)?, 0));
    }
    let e = feint_envs::make(env)?;
    let arch = Arch::for_obs(&e.observation_space().shape).unwrap_or(Arch::Mlp);
    let cfg = DqnConfig {
        learning_starts: DQN_WARMUP,
        ..DqnConfig::for_env(env, arch)
    };
    let total = DQN_WARMUP + steps;
    Ok((Box::new(Dqn::new(env, cfg, 0, total, false)?), DQN_WARMUP))
}

/// Runs the training benchmark, printing one line per case whose name contains `filter`.
/// Returns how many cases matched `filter` (all of them without one).
pub fn bench_train(filter: Option<&str>) -> usize {
    let mut matched = 0;
    let ids = feint_envs::env_ids();
    for &(algo, env, steps) in CASES {
        let name = format!("{algo}-{env}");
        if filter.is_some_and(|f| !name.contains(f)) {
            continue;
        }
        matched += 1;
        if !ids.contains(&env) {
            println!("algo={algo} env={env} skipped=env-not-registered");
            continue;
        }
        let skip = |e: &dyn std::fmt::Display| {
            println!(
                "algo={algo} env={env} skipped={}",
                e.to_string().replace(' ', "_")
            );
        };
        let (mut t, warmup) = match trainer(algo, env, steps) {
            Ok(t) => t,
            Err(e) => {
                skip(&e);
                continue;
            }
        };
        let run_to = |t: &mut Box<dyn Trainer>, until: u64| -> Result<(), AgentError> {
            while t.global_step() < until {
                t.iterate()?;
            }
            Ok(())
        };
        if let Err(e) = run_to(&mut t, warmup) {
            skip(&e);
            continue;
        }
        let (start, from) = (Instant::now(), t.global_step());
        let total = t.total_steps();
        match run_to(&mut t, total) {
            Err(e) => skip(&e),
            Ok(()) => {
                let sps = (t.global_step() - from) as f64 / start.elapsed().as_secs_f64();
                println!("algo={algo} env={env} env_steps_per_sec={sps:.0}");
            }
        }
    }
    matched
}
