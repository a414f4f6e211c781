//! The one evaluation loop: env → adversary → victim → env, for every attack and table.

use crate::{Adversary, AttackError};
use feint_agents::Policy;
use feint_envs::{Action, Env, SeedStream};
use std::time::Instant;

/// Per-episode results of [`evaluate`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EpisodeStats {
    /// Undiscounted return of each episode.
    pub returns: Vec<f64>,
    /// Length of each episode in agent steps.
    pub lengths: Vec<usize>,
    /// Wall time spent inside `Adversary::perturb`, in seconds.
    pub attack_seconds: f64,
    /// Steps the adversary chose to attack.
    pub attacked_steps: usize,
}

impl EpisodeStats {
    /// Mean return.
    pub fn mean_return(&self) -> f64 {
        mean(&self.returns)
    }

    /// Population standard deviation of the returns (as Gymnasium baselines report).
    pub fn std_return(&self) -> f64 {
        let m = self.mean_return();
        (self.returns.iter().map(|r| (r - m) * (r - m)).sum::<f64>()
            / self.returns.len().max(1) as f64)
            .sqrt()
    }

    /// Total agent steps.
    pub fn steps(&self) -> usize {
        self.lengths.iter().sum()
    }

    /// Microseconds of attack computation per agent step.
    pub fn attack_us_per_step(&self) -> f64 {
        self.attack_seconds * 1e6 / self.steps().max(1) as f64
    }

    /// Fraction of steps attacked.
    pub fn attack_rate(&self) -> f64 {
        self.attacked_steps as f64 / self.steps().max(1) as f64
    }
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len().max(1) as f64
}

/// One step as [`evaluate_observed`] reports it.
#[derive(Debug, Clone, Copy)]
pub struct StepRecord<'a> {
    /// Episode index.
    pub episode: usize,
    /// Step index within the episode.
    pub t: usize,
    /// The clean observation.
    pub obs: &'a [f32],
    /// What the victim was shown.
    pub shown: &'a [f32],
    /// The victim's action on it.
    pub action: &'a Action,
    /// The reward received.
    pub reward: f64,
}

/// [`evaluate`] that also hands every step to `on_step` (for trajectories and filmstrips).
///
/// # Errors
/// As [`evaluate`].
pub fn evaluate_observed(
    env: &mut dyn Env,
    victim: &dyn Policy,
    adversary: &mut dyn Adversary,
    episodes: usize,
    seed: u64,
    on_step: &mut dyn FnMut(&StepRecord<'_>, &dyn Env),
) -> Result<EpisodeStats, AttackError> {
    let env_seeds = SeedStream::new(seed, "eval-episodes");
    let attack_seeds = SeedStream::new(seed, "attack");
    let mut stats = EpisodeStats::default();
    for k in 0..episodes {
        let mut obs = env.reset(env_seeds.get(k as u64));
        adversary.reset(attack_seeds.get(k as u64));
        let (mut ret, mut len) = (0.0, 0);
        loop {
            let t = Instant::now();
            let p = adversary.perturb(&obs, victim)?;
            stats.attack_seconds += t.elapsed().as_secs_f64();
            stats.attacked_steps += usize::from(p.attacked);
            let action = victim.act(&p.obs);
            let step = env.step(&action)?;
            on_step(
                &StepRecord {
                    episode: k,
                    t: len,
                    obs: &obs,
                    shown: &p.obs,
                    action: &action,
                    reward: step.reward,
                },
                env,
            );
            ret += step.reward;
            len += 1;
            if step.done() {
                break;
            }
            obs = step.obs;
        }
        stats.returns.push(ret);
        stats.lengths.push(len);
    }
    Ok(stats)
}

/// Runs `episodes` episodes of `victim` (acting deterministically) on `env` with every
/// observation passed through `adversary`. Episode `k` resets the env with
/// `SeedStream(seed, "eval-episodes").get(k)` and the adversary with the `"attack"` stream, so
/// a result is a pure function of its inputs. `env` should carry its time limit (see
/// `feint_envs::make`).
///
/// # Errors
/// The adversary's or env's error, at the step it happened.
pub fn evaluate(
    env: &mut dyn Env,
    victim: &dyn Policy,
    adversary: &mut dyn Adversary,
    episodes: usize,
    seed: u64,
) -> Result<EpisodeStats, AttackError> {
    evaluate_observed(env, victim, adversary, episodes, seed, &mut |_, _| {})
}
