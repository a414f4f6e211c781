//! `bench attacks`: attack computation per step for every attack, FGSM and PGD(10), on the
//! hopper MLP and on pong (plus cartpole, where the discrete-only attacks run).
//!
//! Prints `attack=<name> optimizer=<fgsm|pgd10|none> env=<env> us_per_step=<N> batch=<B>`
//! (plus `attack_rate`), or `skipped=<reason>` where an attack cannot be built for the env's
//! victim (Gaussian victims for the discrete-only attacks, the learned attacks until their
//! module is wired, pong until pixel networks exist). `us_per_step` is wall time inside the
//! adversary per attacked step, measured in the real evaluation loop
//! ([`feint_attacks::evaluate_env`]) with `batch` parallel episodes attacked as one
//! batch; each case runs at batch 1 and at [`BATCH`].
//!
//! Victims are freshly initialised PPO-architecture networks of the env's shape (attack cost
//! does not depend on the weights, only on the architecture and the batch); the two-stage
//! attack's deceptive policy is a second one. strategically-timed runs with β = 0, so it
//! attacks every step (its worst-case cost).

use feint_agents::run::make_trainer;
use feint_agents::{Algo, Policy};
use feint_attacks::{
    build, evaluate_env, AttackName, AttackSpec, Norm, OptimizerName, ATTACK_NAMES,
};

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
fn fresh_victim(env: &str, seed: u64) -> Result<Box<dyn Policy>, String> {
    make_trainer(Algo::Ppo, env, 1, seed, false)
        .map(|t| Box::new(t.policy()) as Box<dyn Policy>)
        .map_err(reason)
}

/// Runs the attack benchmark, printing one line per case whose `attack-optimizer-env`
/// contains `filter`.
pub fn bench_attacks(filter: Option<&str>) {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    for &(env, eps, norm, clamp) in ENVS {
        let victim = fresh_victim(env, 1);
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
                let head = format!("attack={name} optimizer={opt_name} env={env}");
                let victim = match &victim {
                    Ok(v) => v,
                    Err(e) => {
                        println!("{head} skipped={e}");
                        continue;
                    }
                };
                let spec = AttackSpec {
                    optimizer: opt,
                    steps: 10,
                    norm,
                    clamp,
                    beta: (attack == AttackName::StrategicallyTimed).then_some(0.0),
                    ..AttackSpec::new(attack, eps)
                };
                for batch in [1, BATCH] {
                    match run_case(&spec, env, victim.as_ref(), batch) {
                        Ok((us, rate)) => println!(
                            "{head} us_per_step={us:.1} batch={batch} attack_rate={rate:.3}"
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
}

/// µs per attacked step and the attack rate of `spec` over `batch` parallel episodes.
fn run_case(
    spec: &AttackSpec,
    env: &str,
    victim: &dyn Policy,
    batch: usize,
) -> Result<(f64, f64), String> {
    let deceptive = match spec.attack {
        AttackName::TwoStage => Some(fresh_victim(env, 2)?),
        _ => None,
    };
    let mut adversary = build(spec, victim, deceptive).map_err(reason)?;
    // Enough episodes for a few hundred batched calls at either batch size.
    let episodes = (2 * batch).max(8);
    let stats =
        evaluate_env(env, batch, victim, adversary.as_mut(), episodes, 0).map_err(reason)?;
    let attacked = stats.attacked_steps.max(1) as f64;
    Ok((stats.attack_seconds * 1e6 / attacked, stats.attack_rate()))
}
