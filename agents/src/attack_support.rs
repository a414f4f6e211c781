//! What the learned attacks (Robust Sarsa, Snooping, the "optimal" PPO adversary) need from
//! the agents crate besides their own networks: the victim's clean rollouts, a progress bar,
//! and a PPO run on an env built by a factory.
//!
//! Rollouts are the victim acting on clean observations of env `env_id`; episode `k` resets
//! with `SeedStream(seed, "victim-rollouts").get(k)` and exploration draws from the
//! `"victim-rollouts/actions"` stream, so the data is a pure function of `(victim, seed)`.

use crate::ppo::{Ppo, PpoConfig};
use crate::{AgentError, DistBatch, EnvFactory, NetPolicy, Policy, Trainer};
use feint_envs::{Action, SeedStream, Space};
use indicatif::{ProgressBar, ProgressStyle};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Transitions of a victim on clean observations, flat and row-major.
///
/// Row `t` is `(s, a, r, s', a')`: `a'` is the action the victim takes at `s'` (the next
/// action of the same episode, or its action on the final observation of a truncated one), so
/// a Sarsa target `r + γ·Q(s', a')` bootstraps from the true next transition. Rows with
/// `terminated[t]` have no successor value (their `s'`, `a'` are the final observation and
/// zeros).
#[derive(Debug, Clone, PartialEq)]
pub struct VictimRollouts {
    /// Floats per observation.
    pub obs_dim: usize,
    /// Floats per action: the action dim (Gaussian) or the number of actions (one-hot).
    pub act_dim: usize,
    /// Whether actions are one-hot encodings of discrete actions.
    pub discrete: bool,
    /// Observations `s`, `len × obs_dim`.
    pub obs: Vec<f32>,
    /// Actions taken `a` (the raw Gaussian sample or mean, before the env clips it; one-hot
    /// for discrete), `len × act_dim`.
    pub actions: Vec<f32>,
    /// The victim's deterministic output at `s`: Gaussian means or categorical logits,
    /// `len × act_dim` (the imitation target).
    pub dist: Vec<f32>,
    /// The victim's log-std at `s` (Gaussian victims; empty for categorical), `len × act_dim`.
    pub log_std: Vec<f32>,
    /// Env rewards `r`.
    pub rewards: Vec<f64>,
    /// Next observations `s'`, `len × obs_dim`.
    pub next_obs: Vec<f32>,
    /// Next actions `a'`, `len × act_dim`.
    pub next_actions: Vec<f32>,
    /// Whether the transition ended in a terminal state (no bootstrap).
    pub terminated: Vec<bool>,
    /// Undiscounted returns of the episodes that finished during collection.
    pub episode_returns: Vec<f64>,
}

impl VictimRollouts {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether there are no transitions.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
}

/// The floats per action of a victim's space, and whether they are one-hot.
pub(crate) fn action_layout(space: &Space) -> (usize, bool) {
    match space {
        Space::Discrete(n) => (*n, true),
        Space::Box(b) => (b.len(), false),
    }
}

/// Chooses the victim's action at `obs`: the mode, or a draw from its distribution when
/// `explore`. Returns `(env action, stored action row, dist row, log-std row)`.
fn victim_action(
    victim: &dyn Policy,
    obs: &[f32],
    explore: bool,
    rng: &mut ChaCha8Rng,
) -> (Action, Vec<f32>, Vec<f32>, Vec<f32>) {
    let out = victim.forward(obs, 1).dist;
    match out {
        DistBatch::Categorical { logits, n } => {
            let a = if explore {
                let p = out_probs(&logits);
                let u: f32 = rng.gen();
                let mut acc = 0.0;
                let mut pick = n - 1;
                for (i, pi) in p.iter().enumerate() {
                    acc += pi;
                    if u < acc {
                        pick = i;
                        break;
                    }
                }
                pick
            } else {
                crate::policy::argmax(&logits)
            };
            let mut onehot = vec![0.0; n];
            onehot[a] = 1.0;
            (Action::Discrete(a), onehot, logits, Vec::new())
        }
        DistBatch::Gaussian { mean, log_std, .. } => {
            let a: Vec<f32> = if explore {
                mean.iter()
                    .zip(&log_std)
                    .map(|(m, s)| m + s.exp() * rng.sample::<f32, _>(StandardNormal))
                    .collect()
            } else {
                mean.clone()
            };
            let mut env_a = a.clone();
            // The env sees the action clipped into its box, as the trainers do.
            if let Space::Box(b) = victim.action_space() {
                b.clip(&mut env_a);
            }
            (Action::Continuous(env_a), a, mean, log_std)
        }
    }
}

fn out_probs(logits: &[f32]) -> Vec<f32> {
    crate::policy::softmax(logits)
}

/// Runs `victim` on clean observations of env `env_id` for exactly `steps` transitions
/// (the last episode may be cut; every row still carries its own `s'`, `a'`), acting by its mode or, with `explore`, by sampling its
/// own distribution (as SA-PPO collects Sarsa data).
///
/// # Errors
/// An unknown env, or an env that rejects the victim's action.
pub fn collect_victim_rollouts(
    env_id: &str,
    victim: &dyn Policy,
    steps: usize,
    explore: bool,
    seed: u64,
) -> Result<VictimRollouts, AgentError> {
    let mut env = feint_envs::make(env_id)?;
    let (act_dim, discrete) = action_layout(victim.action_space());
    let obs_dim = env.observation_space().len();
    if obs_dim != victim.obs_dim() {
        return Err(AgentError::Unsupported {
            algo: victim.name().into(),
            env: env_id.into(),
            reason: format!(
                "the victim takes {}-float observations but the env emits {obs_dim}",
                victim.obs_dim()
            ),
        });
    }
    let episodes = SeedStream::new(seed, "victim-rollouts");
    let mut rng = crate::trainer::stream_rng(seed, "victim-rollouts/actions");
    let mut data = VictimRollouts {
        obs_dim,
        act_dim,
        discrete,
        obs: Vec::with_capacity(steps * obs_dim),
        actions: Vec::with_capacity(steps * act_dim),
        dist: Vec::with_capacity(steps * act_dim),
        log_std: Vec::new(),
        rewards: Vec::with_capacity(steps),
        next_obs: Vec::with_capacity(steps * obs_dim),
        next_actions: Vec::with_capacity(steps * act_dim),
        terminated: Vec::with_capacity(steps),
        episode_returns: Vec::new(),
    };
    let mut k = 0u64;
    'episodes: while data.len() < steps {
        let mut obs = env.reset(episodes.get(k));
        k += 1;
        let mut ret = 0.0;
        let (mut action, mut stored, mut dist, mut ls) =
            victim_action(victim, &obs, explore, &mut rng);
        loop {
            let step = env.step(&action)?;
            ret += step.reward;
            data.obs.extend_from_slice(&obs);
            data.actions.extend_from_slice(&stored);
            data.dist.extend_from_slice(&dist);
            data.log_std.extend_from_slice(&ls);
            data.rewards.push(step.reward);
            data.next_obs.extend_from_slice(&step.obs);
            data.terminated.push(step.terminated);
            if step.terminated {
                data.next_actions.extend(std::iter::repeat_n(0.0, act_dim));
            } else {
                // The next action: taken next if the episode goes on, the bootstrap action of
                // a truncated episode otherwise.
                let next = victim_action(victim, &step.obs, explore, &mut rng);
                data.next_actions.extend_from_slice(&next.1);
                (action, stored, dist, ls) = next;
            }
            if step.done() {
                data.episode_returns.push(ret);
                break;
            }
            if data.len() >= steps {
                break 'episodes;
            }
            obs = step.obs;
        }
    }
    Ok(data)
}

/// A progress bar over `total` units labelled `what`, or a hidden one.
pub(crate) fn progress_bar(total: u64, enabled: bool, what: &str) -> ProgressBar {
    if !enabled {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(total);
    b.set_style(
        ProgressStyle::with_template(&format!(
            "{what} {{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {{per_sec}} {{msg}}"
        ))
        .expect("valid template")
        .progress_chars("=> "),
    );
    b
}

/// Trains PPO for `total_steps` env steps on envs built by `factory` (named `name`) and
/// returns the frozen policy; `progress` shows a bar.
///
/// # Errors
/// A bad config, an observation wider than the networks take, or an env error.
pub fn train_ppo_on(
    name: &str,
    factory: &EnvFactory,
    cfg: PpoConfig,
    seed: u64,
    total_steps: u64,
    progress: bool,
) -> Result<NetPolicy, AgentError> {
    let mut ppo = Ppo::from_factory(name, factory, cfg, seed, total_steps)?;
    let bar = progress_bar(total_steps, progress, name);
    while ppo.global_step() < total_steps {
        let log = ppo.iterate()?;
        bar.set_position(ppo.global_step());
        if let Some((_, ret, _)) = log.episodes.last() {
            bar.set_message(format!("return {ret:.1}"));
        }
    }
    bar.finish_and_clear();
    Ok(ppo.policy())
}
