//! `bench attacks`: attack computation per step for every attack, FGSM and PGD(10), on the
//! hopper MLP and on pong (plus cartpole, where the discrete-only attacks run).
//!
//! Prints `attack=<name> optimizer=<fgsm|pgd10|none> env=<env> us_per_step=<N> batch=<B>`
//! (plus `attack_rate`), or `skipped=<reason>` where an attack cannot be built for the env's
//! victim (Gaussian victims for the discrete-only attacks, the MLP-only learned models on
//! pong). `us_per_step` is wall time inside the
//! adversary per attacked step, measured in the real evaluation loop
//! ([`feint_attacks::evaluate_env`]) with `batch` parallel episodes attacked as one
//! batch; each case runs at batch 1 and at [`BATCH`].
//!
//! Victims are freshly initialised PPO-architecture networks of the env's shape (attack cost
//! does not depend on the weights, only on the architecture and the batch); the two-stage
//! attack's deceptive policy is a second one. strategically-timed runs with β = 0, so it
//! attacks every step (its worst-case cost). The learned attacks train on a token budget
//! (their per-step cost does not depend on how long they trained) and print the seconds it
//! took as `train_secs`.

use feint_agents::imitation::ImitationConfig;
use feint_agents::run::make_trainer;
use feint_agents::sarsa::SarsaConfig;
use feint_agents::{Algo, Policy};
use feint_attacks::{
    build_trained, evaluate_env, AttackName, AttackSpec, Norm, OptimizerName, Training,
    ATTACK_NAMES,
};
use std::sync::Arc;
use std::time::Instant;

/// The parallel episodes attacked as one batch (besides batch 1).
pub const BATCH: usize = 32;

/// `(env, ε, norm, clamp)` of one benchmarked env.
type BenchEnv = (&'static str, f32, Norm, Option<(f32, f32)>);

/// The paper's hopper budget (ℓ∞ on normalised obs); pixels ℓ2 in [0, 1].
const ENVS: &[BenchEnv] = &[
    ("hopper", 0.075, Norm::Linf, None),
    ("pong", 0.01, Norm::L2, Some((0.0, 1.0))),
    ("cartpole", 0.1, Norm::Linf, None),
];

fn reason(e: impl std::fmt::Display) -> String {
    e.to_string().replace(' ', "_")
}

/// A freshly initialised PPO network for `env` (seed `seed`).
fn fresh_policy(env: &str, seed: u64) -> Result<Box<dyn Policy>, String> {
    make_trainer(Algo::Ppo, env, 1, seed, false)
        .map(|t| Box::new(t.policy()) as Box<dyn Policy>)
        .map_err(reason)
}

/// The learned attacks' token training budgets (see the module docs).
fn token_budget(spec: &mut AttackSpec) {
    match spec.attack {
        AttackName::RobustSarsa => {
            spec.sarsa = Some(SarsaConfig {
                iterations: 2,
                ..SarsaConfig::default()
            })
        }
        AttackName::Snooping => {
            spec.imitation = Some(ImitationConfig {
                num_steps: 2000,
                epochs: 5,
                ..ImitationConfig::default()
            })
        }
        a if a.trains_ppo() => spec.train_steps = Some(2048),
        _ => {}
    }
}

/// Runs the attack benchmark, printing one line per case whose `attack-optimizer-env`
/// contains `filter`.
/// Returns how many cases matched `filter` (all of them without one).
pub fn bench_attacks(filter: Option<&str>) -> usize {
    let mut matched = 0;
    for &(env, eps, norm, clamp) in ENVS {
        let victim = fresh_policy(env, 1).map(Arc::<dyn Policy>::from);
        for (name, attack) in ATTACK_NAMES.iter().zip(AttackName::ALL) {
            let optimizers: &[(OptimizerName, &str)] = if attack == AttackName::Random {
                &[(OptimizerName::Fgsm, "none")]
            } else {
                &[(OptimizerName::Fgsm, "fgsm"), (OptimizerName::Pgd, "pgd10")]
            };
            for &(opt, opt_name) in optimizers {
                let case = format!("{name}-{opt_name}-{env}");
                if filter.is_some_and(|f| !case.contains(f)) {
                    continue;
                }
                matched += 1;
                let head = format!("attack={name} optimizer={opt_name} env={env}");
                let victim = match &victim {
                    Ok(v) => v,
                    Err(e) => {
                        println!("{head} skipped={e}");
                        continue;
                    }
                };
                let mut spec = AttackSpec {
                    optimizer: opt,
                    steps: 10,
                    norm,
                    clamp,
                    beta: (attack == AttackName::StrategicallyTimed).then_some(0.0),
                    ..AttackSpec::new(attack, eps)
                };
                token_budget(&mut spec);
                for batch in [1, BATCH] {
                    match run_case(&spec, env, victim, batch) {
                        Ok((us, rate, train)) => println!(
                            "{head} us_per_step={us:.1} batch={batch} attack_rate={rate:.3}{}",
                            if attack.is_learned() {
                                format!(" train_secs={train:.1}")
                            } else {
                                String::new()
                            }
                        ),
                        Err(e) => {
                            println!("{head} skipped={e}");
                            break;
                        }
                    }
                }
            }
        }
    }
    matched
}

/// µs per attacked step, the attack rate of `spec` over `batch` parallel episodes, and the
/// seconds its training took.
fn run_case(
    spec: &AttackSpec,
    env: &str,
    victim: &Arc<dyn Policy>,
    batch: usize,
) -> Result<(f64, f64, f64), String> {
    let deceptive = if spec.needs_deceptive() {
        Some(fresh_policy(env, 2)?)
    } else {
        None
    };
    let training = Training {
        env_id: env,
        seed: 0,
        progress: false,
    };
    let t = Instant::now();
    let mut adversary = build_trained(spec, victim, deceptive, training).map_err(reason)?;
    let train_secs = t.elapsed().as_secs_f64();
    // Enough episodes for a few hundred batched calls at either batch size.
    let episodes = (2 * batch).max(8);
    let stats = evaluate_env(env, batch, victim.as_ref(), adversary.as_mut(), episodes, 0)
        .map_err(reason)?;
    let attacked = stats.attacked_steps.max(1) as f64;
    Ok((
        stats.attack_seconds * 1e6 / attacked,
        stats.attack_rate(),
        train_secs,
    ))
}
