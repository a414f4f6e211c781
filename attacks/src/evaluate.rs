//! The one evaluation loop: env → adversary → victim → env, for every attack and table.

use crate::gradient_attack::checked_forward;
use crate::{target_gap, Adversary, AttackError, AttackRng, TargetGap};
use feint_agents::Policy;
use feint_envs::{Action, Env, SeedStream};
use rand::SeedableRng;
use std::time::Instant;

/// Per-episode results of [`evaluate`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EpisodeStats {
    /// Undiscounted return of each episode.
    pub returns: Vec<f64>,
    /// Length of each episode in agent steps.
    pub lengths: Vec<usize>,
    /// Wall time spent inside the adversary (`Adversary::perturb_batch`), in seconds.
    pub attack_seconds: f64,
    /// Steps the adversary chose to attack.
    pub attacked_steps: usize,
    /// How close the victim came to a targeted attack's target at every step (`None` for
    /// untargeted attacks, [`Adversary::target`]).
    pub target_gap: Option<TargetGap>,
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

    /// Microseconds of attack computation per agent step (a batched call's time is shared
    /// by the rows it perturbed).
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
    evaluate_vectorized(&mut [env], victim, adversary, episodes, seed, on_step)
}

/// Runs `episodes` episodes of `victim` (acting deterministically) on `env` with every
/// observation passed through `adversary`: [`evaluate_vectorized`] with one slot.
///
/// # Errors
/// As [`evaluate_vectorized`].
pub fn evaluate(
    env: &mut dyn Env,
    victim: &dyn Policy,
    adversary: &mut dyn Adversary,
    episodes: usize,
    seed: u64,
) -> Result<EpisodeStats, AttackError> {
    evaluate_vectorized(
        &mut [env],
        victim,
        adversary,
        episodes,
        seed,
        &mut |_, _| {},
    )
}

/// [`evaluate_vectorized`] on `batch` fresh copies of env `env_id` (at most one per episode,
/// at least one), without a step observer: what tables, the CLI and the bench run.
///
/// # Errors
/// An unknown env id, or as [`evaluate_vectorized`].
pub fn evaluate_env(
    env_id: &str,
    batch: usize,
    victim: &dyn Policy,
    adversary: &mut dyn Adversary,
    episodes: usize,
    seed: u64,
) -> Result<EpisodeStats, AttackError> {
    let mut envs = (0..batch.clamp(1, episodes.max(1)))
        .map(|_| feint_envs::make(env_id))
        .collect::<Result<Vec<_>, _>>()?;
    let mut slots: Vec<&mut dyn Env> = envs
        .iter_mut()
        .map(|e| e.as_mut() as &mut dyn Env)
        .collect();
    evaluate_vectorized(
        &mut slots,
        victim,
        adversary,
        episodes,
        seed,
        &mut |_, _| {},
    )
}

/// One episode in progress in a slot.
struct Running {
    episode: usize,
    obs: Vec<f32>,
    ret: f64,
    len: usize,
    rng: AttackRng,
}

/// The one evaluation loop. `envs.len()` slots (instances of the same env) step in
/// lockstep: at every step the adversary perturbs the observations of all running slots in
/// one [`Adversary::perturb_batch`] call and the victim acts on them in one batched forward,
/// which amortises small networks' per-call overhead. A slot whose episode ends starts the
/// next unstarted episode.
///
/// Episode `k` (whichever slot runs it) resets the env with
/// [`SeedStream::eval_episodes`]`(seed).get(k)` and draws every attack random choice from its
/// own generator seeded with `SeedStream(seed, "attack").get(k)`, and rows of a batch are
/// independent, so the result is a pure function of its inputs and the same for every
/// number of slots. Returns and lengths are in episode order. `envs` should carry their time
/// limit (see `feint_envs::make`). `on_step` sees every step with the slot's env.
///
/// # Errors
/// [`AttackError::Episodes`] for 0 or more than [`feint_agents::MAX_EPISODES`] episodes; the
/// adversary's, victim's or env's error, at the step it happened.
///
/// # Panics
/// If `envs` is empty.
pub fn evaluate_vectorized(
    envs: &mut [&mut dyn Env],
    victim: &dyn Policy,
    adversary: &mut dyn Adversary,
    episodes: usize,
    seed: u64,
    on_step: &mut dyn FnMut(&StepRecord<'_>, &dyn Env),
) -> Result<EpisodeStats, AttackError> {
    assert!(
        !envs.is_empty(),
        "evaluate_vectorized needs at least one env"
    );
    feint_agents::check_episodes(episodes)
        .map_err(|detail| AttackError::Episodes { episodes, detail })?;
    let env_seeds = SeedStream::eval_episodes(seed);
    let attack_seeds = SeedStream::new(seed, "attack");
    let mut results: Vec<Option<(f64, usize)>> = vec![None; episodes];
    let mut stats = EpisodeStats::default();
    let mut next = 0usize;
    let start = |env: &mut dyn Env, next: &mut usize| -> Option<Running> {
        (*next < episodes).then(|| {
            let k = *next;
            *next += 1;
            Running {
                episode: k,
                obs: env.reset(env_seeds.get(k as u64)),
                ret: 0.0,
                len: 0,
                rng: AttackRng::seed_from_u64(attack_seeds.get(k as u64)),
            }
        })
    };
    let mut slots: Vec<Option<Running>> = envs
        .iter_mut()
        .map(|env| start(&mut **env, &mut next))
        .collect();
    loop {
        let active: Vec<usize> = (0..slots.len()).filter(|&i| slots[i].is_some()).collect();
        if active.is_empty() {
            break;
        }
        let obs: Vec<f32> = active
            .iter()
            .flat_map(|&i| slots[i].as_ref().expect("active").obs.iter().copied())
            .collect();
        let mut rngs: Vec<AttackRng> = active
            .iter()
            .map(|&i| slots[i].as_ref().expect("active").rng.clone())
            .collect();
        let t = Instant::now();
        let shown = adversary.perturb_batch(&obs, &mut rngs, victim)?;
        stats.attack_seconds += t.elapsed().as_secs_f64();
        let shown_flat: Vec<f32> = shown.iter().flat_map(|p| p.obs.iter().copied()).collect();
        let dist = checked_forward(victim, &shown_flat, active.len())?.dist;
        if let Some(target) = adversary.target(&obs, active.len(), victim) {
            let clean = checked_forward(victim, &obs, active.len())?.dist;
            stats
                .target_gap
                .get_or_insert_with(|| TargetGap::new(target_gap::gap_kind(&dist)))
                .record(&target, &clean, &dist, victim.action_space());
        }
        for (row, (&i, rng)) in active.iter().zip(rngs).enumerate() {
            let run = slots[i].as_mut().expect("active");
            run.rng = rng;
            stats.attacked_steps += usize::from(shown[row].attacked);
            let action = dist.mode(row);
            let env = &mut *envs[i];
            let step = env.step(&action)?;
            on_step(
                &StepRecord {
                    episode: run.episode,
                    t: run.len,
                    obs: &run.obs,
                    shown: &shown[row].obs,
                    action: &action,
                    reward: step.reward,
                },
                &*env,
            );
            run.ret += step.reward;
            run.len += 1;
            if step.done() {
                results[run.episode] = Some((run.ret, run.len));
                slots[i] = start(env, &mut next);
            } else {
                run.obs = step.obs;
            }
        }
    }
    for (ret, len) in results.into_iter().map(|r| r.expect("every episode ran")) {
        stats.returns.push(ret);
        stats.lengths.push(len);
    }
    Ok(stats)
}
