//! PPO (Schulman et al. 2017), discrete and continuous, after CleanRL's `ppo.py` and
//! `ppo_continuous_action.py`, in the same order: config → helpers → one loop with phases.
//!
//! Metrics (CleanRL keys, by `global_step`): `charts/learning_rate`, `losses/value_loss`,
//! `losses/policy_loss`, `losses/entropy`, `losses/old_approx_kl`, `losses/approx_kl`,
//! `losses/clipfrac`, `losses/explained_variance`, `losses/grad_norm`.
//!
//! Divergences from CleanRL, all deliberate:
//! - Truncation bootstraps (as CleanRL's `dqn.py`, not its PPO, which ORs the flags): at a
//!   truncated step the reward gets `+γ·V(final_obs)` and the GAE trace is cut; at a
//!   terminated step nothing is added.
//! - One observation normaliser shared by all sub-envs, stored inside the policy.
//! - `--flip-reward` trains on `−r` (stage 1 of the two-stage attack); logged episode returns
//!   stay the env's own.

use crate::checkpoint::{self, CheckpointMeta, InitFrom, NetworkMeta, SaveFile, SpaceMeta};
use crate::net_policy::{pad_rows_to, unpad, ActKind, Net, NetPolicy};
use crate::nets::{AcNet, Arch, Layout};
use crate::nn::{Dev, MlpSpec, Optim, OptimKind};
use crate::normalize::{ObsNormalizer, RewardScaler};
use crate::rollout::{EnvPool, EnvPoolState, RolloutEnv};
use crate::trainer::{stream_rng, training_reward, Algo, EvalStats, IterLog, RngState, Trainer};
use crate::AgentError;
use dfdx::prelude::*;
use feint_envs::{Action, Space};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// PPO hyperparameters. `Default` is CleanRL `ppo_continuous_action.py` (MuJoCo);
/// [`PpoConfig::discrete`] is CleanRL `ppo.py` (classic control).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Adam learning rate (CleanRL continuous: 3e-4; `ppo.py`: 2.5e-4).
    pub learning_rate: f64,
    /// Parallel envs (CleanRL continuous: 1; `ppo.py`: 4).
    pub num_envs: usize,
    /// Steps per env per rollout (CleanRL continuous: 2048; `ppo.py`: 128).
    pub num_steps: usize,
    /// Linearly anneal the learning rate to 0 (CleanRL: true).
    pub anneal_lr: bool,
    /// Discount (CleanRL: 0.99).
    pub gamma: f64,
    /// GAE λ (CleanRL: 0.95).
    pub gae_lambda: f64,
    /// Minibatches per epoch (CleanRL continuous: 32; `ppo.py`: 4).
    pub num_minibatches: usize,
    /// Epochs per update (CleanRL continuous: 10; `ppo.py`: 4).
    pub update_epochs: usize,
    /// Normalise advantages per minibatch (CleanRL: true).
    pub norm_adv: bool,
    /// Surrogate clipping coefficient (CleanRL: 0.2).
    pub clip_coef: f64,
    /// Clip the value loss too (CleanRL: true).
    pub clip_vloss: bool,
    /// Entropy coefficient (CleanRL continuous: 0.0; `ppo.py`: 0.01).
    pub ent_coef: f64,
    /// Value-loss coefficient (CleanRL: 0.5).
    pub vf_coef: f64,
    /// Global gradient-norm clip (CleanRL: 0.5).
    pub max_grad_norm: f64,
    /// Stop the epochs early above this approximate KL (CleanRL: None).
    pub target_kl: Option<f64>,
    /// Adam ε (CleanRL: 1e-5).
    pub adam_eps: f64,
    /// Running observation normalisation, clip 10 (CleanRL continuous: `NormalizeObservation`).
    pub norm_obs: bool,
    /// Reward scaling by the running return std, clip 10 (CleanRL continuous: `NormalizeReward`).
    pub norm_reward: bool,
    /// Train on the reward's sign (CleanRL `ppo_atari.py`: `ClipRewardEnv`); applied before
    /// `norm_reward`.
    pub clip_reward: bool,
    /// The actor's and the critic's hidden layers (CleanRL: 64-64 tanh; vector envs only,
    /// the pixel network's size is fixed). Left out of configs when it is the default.
    #[serde(skip_serializing_if = "MlpSpec::is_default")]
    pub network: MlpSpec,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            learning_rate: 3e-4,
            num_envs: 1,
            num_steps: 2048,
            anneal_lr: true,
            gamma: 0.99,
            gae_lambda: 0.95,
            num_minibatches: 32,
            update_epochs: 10,
            norm_adv: true,
            clip_coef: 0.2,
            clip_vloss: true,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            target_kl: None,
            adam_eps: 1e-5,
            norm_obs: true,
            norm_reward: true,
            clip_reward: false,
            network: MlpSpec::default(),
        }
    }
}

impl PpoConfig {
    /// CleanRL `ppo.py` (CartPole): 4 envs × 128 steps, 4 epochs × 4 minibatches,
    /// lr 2.5e-4, entropy 0.01, no normalisation.
    pub fn discrete() -> Self {
        Self {
            learning_rate: 2.5e-4,
            num_envs: 4,
            num_steps: 128,
            num_minibatches: 4,
            update_epochs: 4,
            ent_coef: 0.01,
            norm_obs: false,
            norm_reward: false,
            ..Self::default()
        }
    }

    /// The pixel preset, CleanRL `ppo_atari.py`: 8 envs × 128 steps, 4 epochs × 4 minibatches,
    /// lr 2.5e-4 annealed, clip 0.1, entropy 0.01, no normalisation (frames are in `[0, 1]`),
    /// rewards clipped to their sign (game scores step by 5–200 points).
    /// CleanRL runs it for 10M steps; our games take ≤ 3M, and the per-update shape is kept
    /// (the anneal follows the run's own length), so nothing else needs scaling.
    pub fn pixels() -> Self {
        Self {
            learning_rate: 2.5e-4,
            num_envs: 8,
            num_steps: 128,
            num_minibatches: 4,
            update_epochs: 4,
            clip_coef: 0.1,
            ent_coef: 0.01,
            norm_obs: false,
            norm_reward: false,
            clip_reward: true,
            ..Self::default()
        }
    }

    /// The preset for an action space: [`PpoConfig::discrete`] or [`PpoConfig::default`].
    pub fn for_space(space: &Space) -> Self {
        match space {
            Space::Discrete(_) => Self::discrete(),
            Space::Box(_) => Self::default(),
        }
    }

    /// The preset for a network architecture and action space: [`PpoConfig::pixels`] for
    /// pixels, else [`PpoConfig::for_space`].
    pub fn for_env(arch: Arch, space: &Space) -> Self {
        match arch {
            Arch::Pixel => Self::pixels(),
            Arch::Mlp => Self::for_space(space),
        }
    }

    /// `num_envs × num_steps`.
    pub fn batch_size(&self) -> usize {
        self.num_envs * self.num_steps
    }

    /// `batch_size / num_minibatches`.
    pub fn minibatch_size(&self) -> usize {
        self.batch_size() / self.num_minibatches
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<(), AgentError> {
        let bad = |field, reason: &str| {
            Err(AgentError::Config {
                field,
                reason: reason.into(),
            })
        };
        if self.num_envs == 0 {
            return bad("num_envs", "must be ≥ 1");
        }
        if self.num_steps == 0 {
            return bad("num_steps", "must be ≥ 1");
        }
        if self.num_minibatches == 0 || self.batch_size() % self.num_minibatches != 0 {
            return bad("num_minibatches", "must divide num_envs × num_steps");
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("gamma", "must be in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.gae_lambda) {
            return bad("gae_lambda", "must be in [0, 1]");
        }
        if self.learning_rate <= 0.0 {
            return bad("learning_rate", "must be > 0");
        }
        if let Err(reason) = self.network.validate() {
            return bad("network.hidden", &reason);
        }
        Ok(())
    }
}

/// Generalised advantage estimation over one rollout, laid out `[step][env]`.
///
/// `ended[t]` says transition `t` ended its episode (terminated or truncated: the trace is
/// cut either way; truncation's bootstrap is already in `rewards`). Returns
/// `(advantages, returns)`.
pub fn gae(
    rewards: &[f64],
    values: &[f64],
    ended: &[bool],
    next_value: &[f64],
    num_envs: usize,
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let n = rewards.len();
    let steps = n / num_envs;
    let mut adv = vec![0.0; n];
    for (e, &next_value_e) in next_value.iter().enumerate().take(num_envs) {
        let mut last = 0.0;
        for t in (0..steps).rev() {
            let i = t * num_envs + e;
            let next_v = if t + 1 == steps {
                next_value_e
            } else {
                values[i + num_envs]
            };
            let nonterminal = if ended[i] { 0.0 } else { 1.0 };
            let delta = rewards[i] + gamma * next_v * nonterminal - values[i];
            last = delta + gamma * lambda * nonterminal * last;
            adv[i] = last;
        }
    }
    let ret = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, ret)
}

type Tp = OwnedTape<f32, Dev>;
use crate::nets::{Col, Head};

/// Log-probabilities of `actions` and entropies under the heads `head` (a taped batch).
///
/// `actions` holds rows as wide as the heads: one-hot for categorical, the sampled vector
/// for Gaussian. Surplus outputs are masked out. `log_std` is
/// needed (and used) only by Gaussian policies.
pub(crate) fn logp_entropy(
    dev: &Dev,
    kind: ActKind,
    head: Head,
    log_std: Option<&Tensor<(usize,), f32, Dev>>,
    actions: Vec<f32>,
    batch: usize,
) -> (Col, Col) {
    let row = head.shape().1;
    let shape = (batch, row);
    match kind {
        ActKind::Categorical(n) => {
            let mut bias = vec![0.0f32; batch * row];
            for b in 0..batch {
                bias[b * row + n..(b + 1) * row].fill(-1e9);
            }
            let lp = (head + dev.tensor_from_vec(bias, shape)).log_softmax::<Axis<1>>();
            let onehot = dev.tensor_from_vec(actions, shape);
            let logp = (lp.retaped::<Tp>() * onehot).sum::<(usize,), Axis<1>>();
            let ent = (lp.retaped::<Tp>().exp() * lp)
                .sum::<(usize,), Axis<1>>()
                .negate();
            (logp, ent)
        }
        ActKind::Gaussian(dim) => {
            let log_std = log_std.expect("Gaussian policies have a log-std");
            let half_ln_2pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
            let mut mask = vec![0.0f32; batch * row];
            for b in 0..batch {
                mask[b * row..b * row + dim].fill(1.0);
            }
            let ls = || {
                log_std
                    .retaped::<Tp>()
                    .broadcast_like::<(usize, usize), Axis<0>>(&shape)
            };
            let a = dev.tensor_from_vec(actions, shape);
            let z = (head - a) * ls().negate().exp();
            let elem = z.square() * -0.5 - ls() - half_ln_2pi;
            let m = dev.tensor_from_vec(mask, shape);
            let logp = (elem * m.clone()).sum::<(usize,), Axis<1>>();
            let ent = ((ls() + (0.5 + half_ln_2pi)) * m).sum::<(usize,), Axis<1>>();
            (logp, ent)
        }
    }
}

/// Samples one action per row from the (unpadded) heads; returns the env actions, the
/// stored actions (one-hot or raw sample) in rows of the network's output width `out_w`, and
/// log-probabilities.
pub(crate) fn sample_actions(
    kind: ActKind,
    heads: &[f32],
    log_std: &[f32],
    space: &Space,
    out_w: usize,
    rng: &mut ChaCha8Rng,
) -> (Vec<Action>, Vec<f32>, Vec<f64>) {
    let w = kind.width();
    let batch = heads.len() / w;
    let mut acts = Vec::with_capacity(batch);
    let mut stored = vec![0.0f32; batch * out_w];
    let mut logps = Vec::with_capacity(batch);
    for b in 0..batch {
        let row = &heads[b * w..(b + 1) * w];
        match kind {
            ActKind::Categorical(_) => {
                let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let lse = m as f64
                    + row
                        .iter()
                        .map(|&v| ((v - m) as f64).exp())
                        .sum::<f64>()
                        .ln();
                let u: f64 = rng.gen();
                let mut acc = 0.0;
                let mut a = w - 1;
                for (i, &v) in row.iter().enumerate() {
                    acc += (v as f64 - lse).exp();
                    if u < acc {
                        a = i;
                        break;
                    }
                }
                stored[b * out_w + a] = 1.0;
                logps.push(row[a] as f64 - lse);
                acts.push(Action::Discrete(a));
            }
            ActKind::Gaussian(dim) => {
                let mut v = Vec::with_capacity(dim);
                let mut lp = 0.0;
                for j in 0..dim {
                    let z: f64 = rng.sample(StandardNormal);
                    let s = f64::from(log_std[j]);
                    let x = f64::from(row[j]) + s.exp() * z;
                    lp += -0.5 * z * z - s - 0.5 * (2.0 * std::f64::consts::PI).ln();
                    v.push(x as f32);
                }
                stored[b * out_w..b * out_w + dim].copy_from_slice(&v);
                logps.push(lp);
                // The env sees the action clipped into its box (CleanRL `ClipAction`).
                if let Space::Box(bx) = space {
                    bx.clip(&mut v);
                }
                acts.push(Action::Continuous(v));
            }
        }
    }
    (acts, stored, logps)
}

/// What `train_state.json` holds for PPO (with the weights in `weights.safetensors`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct PpoState {
    config: PpoConfig,
    env: String,
    seed: u64,
    flip_reward: bool,
    total_steps: u64,
    iteration: u64,
    global_step: u64,
    optim: Optim,
    obs_norm: ObsNormalizer,
    reward_scaler: RewardScaler,
    pool: EnvPoolState,
    action_rng: RngState,
    shuffle_rng: RngState,
    /// The checkpoint a fine-tuned run started from (absent in runs from scratch).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    init_from: Option<InitFrom>,
    /// The regulariser's state ([`Regulariser::saved`]; SA-PPO's, absent in PPO and A2C
    /// states), restored by whoever attaches it again ([`crate::sappo::resume`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) sa: Option<serde_json::Value>,
    /// The action space of a learner without envs (ATLA's adversary); others read theirs
    /// from the env.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    space: Option<SpaceMeta>,
}

/// What a fine-tuned run ([`Ppo::fine_tuned`]) takes from the checkpoint it starts from.
pub(crate) struct FineTuneSource {
    /// The checkpoint's metadata.
    pub(crate) meta: CheckpointMeta,
    /// Its actor-critic.
    pub(crate) net: AcNet,
    /// The device the network lives on.
    pub(crate) dev: Dev,
    /// What its training left besides the weights.
    pub(crate) trained: Trained,
    /// Where it came from, for `meta.json`.
    pub(crate) init_from: InitFrom,
}

/// A source checkpoint's PPO training state, or, where it kept none (the committed zoo keeps
/// only weights and metadata), its config and the optimiser to start afresh.
pub(crate) enum Trained {
    /// Its `train_state.json` (the victim's part, for ATLA-PPO).
    State(Box<PpoState>),
    /// Its PPO config from `meta.json` and the kind of a fresh optimiser.
    Config { config: PpoConfig, optim: OptimKind },
}

/// Who a learner is: its algorithm, env (or MDP) name, seed, run length and reward sign.
pub(crate) struct LearnerId<'a> {
    pub(crate) algo: Algo,
    pub(crate) env_id: &'a str,
    pub(crate) seed: u64,
    pub(crate) total_steps: u64,
    pub(crate) flip_reward: bool,
}

impl PpoState {
    /// The saved run's config.
    pub(crate) fn config(&self) -> &PpoConfig {
        &self.config
    }

    /// Env steps of the saved run.
    pub(crate) fn global_step(&self) -> u64 {
        self.global_step
    }

    /// The saved run's envs, restored by replay.
    pub(crate) fn restore_pool(&self) -> Result<EnvPool, AgentError> {
        EnvPool::restore(&self.env, self.config.num_envs, self.seed, &self.pool)
    }
}

/// Where a minibatch is in the run: what a [`Regulariser`]'s schedule reads.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Progress {
    /// The iteration, from 1.
    pub(crate) iteration: u64,
    /// The minibatch within the iteration's epochs, from 1.
    pub(crate) batch: usize,
    /// Minibatches per iteration (epochs × minibatches).
    pub(crate) batches_per_iter: usize,
    /// Iterations in the run.
    pub(crate) num_iterations: u64,
}

/// A term PPO adds to every minibatch's loss, which makes it another algorithm (SA-PPO's
/// state-adversarial regulariser, [`crate::sappo`], is the one there is). PPO knows only
/// this interface; the term's module builds, saves and restores it.
pub(crate) trait Regulariser: Send {
    /// What PPO with this term is called (its checkpoints' `algo`).
    fn algo(&self) -> Algo;
    /// The weighted term on a minibatch of prepared rows `rows` (`n` of them, the first
    /// `obs_dim` floats of each an observation) whose clean heads are `mu` (output-width
    /// rows, the first `act_dim` used), at `progress`: the taped scalar (on its own tape) and
    /// its unweighted value, or `None` where it is zero.
    #[allow(clippy::too_many_arguments)] // one minibatch's pieces
    fn term(
        &mut self,
        dev: &Dev,
        net: &AcNet,
        rows: &[f32],
        n: usize,
        obs_dim: usize,
        act_dim: usize,
        mu: &[f32],
        progress: Progress,
    ) -> Option<(Tensor<(), f32, Dev, Tp>, f64)>;
    /// Its metrics for an iteration, `last` the value of the last term it returned in it (0
    /// if it returned none).
    fn metrics(&self, last: f64) -> Vec<(&'static str, f64)>;
    /// `meta.json`'s config of the run, whose PPO part is `ppo`.
    fn config(&self, ppo: &PpoConfig) -> serde_json::Value;
    /// Its part of `train_state.json`.
    fn saved(&self) -> serde_json::Value;
}

/// A PPO run (also the engine of [`crate::a2c`], of SA-PPO with its regulariser
/// [`crate::sappo`], and of both players of [`crate::atla`]).
pub struct Ppo {
    algo: Algo,
    pub(crate) cfg: PpoConfig,
    pub(crate) env_id: String,
    seed: u64,
    flip_reward: bool,
    total_steps: u64,
    iteration: u64,
    pub(crate) global_step: u64,
    pub(crate) dev: Dev,
    pub(crate) net: AcNet,
    optim: Optim,
    pub(crate) obs_norm: ObsNormalizer,
    reward_scaler: RewardScaler,
    pub(crate) pool: EnvPool,
    pub(crate) kind: ActKind,
    pub(crate) space: Space,
    pub(crate) obs_dim: usize,
    pub(crate) action_rng: ChaCha8Rng,
    shuffle_rng: ChaCha8Rng,
    init_from: Option<InitFrom>,
    /// A term added to every minibatch's loss (SA-PPO's regulariser).
    sa: Option<Box<dyn Regulariser>>,
}

impl Ppo {
    /// A fresh run of `total_steps` env steps on env `env_id`.
    ///
    /// # Errors
    /// A bad config, an unknown env, or observations no network takes (see
    /// [`Arch::for_obs`]).
    pub fn new(
        env_id: &str,
        cfg: PpoConfig,
        seed: u64,
        total_steps: u64,
        flip_reward: bool,
    ) -> Result<Self, AgentError> {
        let adam = OptimKind::Adam { eps: cfg.adam_eps };
        Self::new_as(Algo::Ppo, adam, env_id, cfg, seed, total_steps, flip_reward)
    }

    /// A fresh run named `algo` with optimiser `optim` (A2C uses RMSprop).
    pub(crate) fn new_as(
        algo: Algo,
        optim: OptimKind,
        env_id: &str,
        cfg: PpoConfig,
        seed: u64,
        total_steps: u64,
        flip_reward: bool,
    ) -> Result<Self, AgentError> {
        cfg.validate()?;
        let pool = EnvPool::new(env_id, cfg.num_envs, seed)?;
        Self::with_pool(
            algo,
            optim,
            env_id,
            pool,
            cfg,
            seed,
            total_steps,
            flip_reward,
        )
    }

    /// A fresh PPO run of `total_steps` on envs built by `factory` (an MDP with no registry
    /// id, such as the learned adversary's), named `name` in logs and checkpoints.
    ///
    /// Checkpoints of such a run save as usual, but [`Ppo::resume`] rebuilds envs from the
    /// registry, so it cannot resume them (it fails with an unknown-env error naming `name`).
    ///
    /// # Errors
    /// A bad config, or an env no network takes.
    pub fn from_factory(
        name: &str,
        factory: &crate::rollout::EnvFactory,
        cfg: PpoConfig,
        seed: u64,
        total_steps: u64,
    ) -> Result<Self, AgentError> {
        cfg.validate()?;
        let pool = EnvPool::from_factory(factory, cfg.num_envs, seed);
        let adam = OptimKind::Adam { eps: cfg.adam_eps };
        Self::with_pool(Algo::Ppo, adam, name, pool, cfg, seed, total_steps, false)
    }

    #[allow(clippy::too_many_arguments)] // the run's identity, one field each
    fn with_pool(
        algo: Algo,
        optim: OptimKind,
        env_id: &str,
        pool: EnvPool,
        cfg: PpoConfig,
        seed: u64,
        total_steps: u64,
        flip_reward: bool,
    ) -> Result<Self, AgentError> {
        let space = pool.action_space().clone();
        let (obs_dim, shape, first) = (pool.obs_dim(), pool.obs_shape(), pool.obs.clone());
        let id = LearnerId {
            algo,
            env_id,
            seed,
            total_steps,
            flip_reward,
        };
        let mut ppo = Self::learner(id, optim, &space, &shape, &first, cfg)?;
        ppo.pool = pool;
        debug_assert_eq!(ppo.obs_dim, obs_dim);
        Ok(ppo)
    }

    /// A fresh learner without envs: observations of `obs_shape` (the first batch `first`,
    /// for the normaliser), actions in `space`. Its rollouts are driven through
    /// [`Ppo::iterate_on`] by a trainer that owns the envs (ATLA's adversary).
    pub(crate) fn learner(
        id: LearnerId<'_>,
        optim: OptimKind,
        space: &Space,
        obs_shape: &[usize],
        first: &[Vec<f32>],
        cfg: PpoConfig,
    ) -> Result<Self, AgentError> {
        let LearnerId {
            algo,
            env_id,
            seed,
            total_steps,
            flip_reward,
        } = id;
        cfg.validate()?;
        let space = space.clone();
        let obs_dim = obs_shape.iter().product();
        let layout = Layout::for_env(obs_shape, &space, &cfg.network)
            .map_err(|reason| AgentError::unsupported(algo, env_id, reason))?;
        if cfg.norm_obs && !layout.arch().normalises() {
            return Err(AgentError::Config {
                field: "norm_obs",
                reason: "must be false for pixel observations (already in [0, 1]; attacks \
                         measure ε in pixel units)"
                    .into(),
            });
        }
        let dev = Dev::default();
        let net = AcNet::new(&layout, &dev, &mut stream_rng(seed, "init"));
        let mut obs_norm = ObsNormalizer::new(obs_dim, cfg.norm_obs);
        obs_norm.observe(first);
        Ok(Self {
            algo,
            optim: Optim::new(optim, cfg.learning_rate),
            reward_scaler: RewardScaler::new(cfg.num_envs, cfg.gamma, cfg.norm_reward),
            kind: ActKind::of(&space),
            env_id: env_id.to_string(),
            action_rng: stream_rng(seed, "exploration"),
            shuffle_rng: stream_rng(seed, "shuffle"),
            init_from: None,
            cfg,
            seed,
            flip_reward,
            total_steps,
            iteration: 0,
            global_step: 0,
            dev,
            net,
            obs_norm,
            pool: EnvPool::default(),
            space,
            obs_dim,
            sa: None,
        })
    }

    /// Adds `term` to every minibatch of this run, which is renamed after it.
    pub(crate) fn with_regulariser(mut self, term: Box<dyn Regulariser>) -> Self {
        self.algo = term.algo();
        self.sa = Some(term);
        self
    }

    /// The run's seed.
    pub(crate) fn seed(&self) -> u64 {
        self.seed
    }

    /// The run's algorithm name.
    pub fn algo(&self) -> Algo {
        self.algo
    }

    /// Resumes the run saved in checkpoint `dir`.
    ///
    /// # Errors
    /// A missing or corrupt state file, or an env error during replay.
    pub fn resume(dir: &Path) -> Result<Self, AgentError> {
        match Self::resume_parts(dir)? {
            (ppo, None) => Ok(ppo),
            (ppo, Some(_)) => Err(crate::CheckpointError::WrongAlgo {
                path: dir.to_path_buf(),
                expected: "ppo or a2c (an sa-ppo run resumes with sappo::resume)".into(),
                found: ppo.algo.to_string(),
            }
            .into()),
        }
    }

    /// The run saved in checkpoint `dir` without its regulariser, and the regulariser's
    /// saved state, for its module to attach again.
    ///
    /// # Errors
    /// As [`Ppo::resume`].
    pub(crate) fn resume_parts(
        dir: &Path,
    ) -> Result<(Self, Option<serde_json::Value>), AgentError> {
        let (meta, policy) = checkpoint::load(dir)?;
        let mut st: PpoState = checkpoint::read_state(dir, &meta, |s: &PpoState| s.global_step)?;
        let Net::ActorCritic(net) = policy.net else {
            return Err(crate::CheckpointError::WrongAlgo {
                path: dir.to_path_buf(),
                expected: "ppo, a2c or sa-ppo".into(),
                found: meta.algo.to_string(),
            }
            .into());
        };
        let pool = st.restore_pool()?;
        let sa = st.sa.take();
        Ok((Self::from_state(meta.algo, st, net, policy.dev, pool), sa))
    }

    /// Samples one action per prepared row of `rows` (`n` rows) from the current policy,
    /// drawing from the run's exploration stream; actions in a box are clipped into it.
    pub(crate) fn act_sampled(&mut self, rows: Vec<f32>, n: usize) -> Vec<Action> {
        let (heads, _) = self.net.forward(&self.dev, rows, n);
        let heads = unpad(&heads, n, self.kind.width());
        let log_std = self.net.log_std().map(|t| t.as_vec()).unwrap_or_default();
        let (acts, _, _) = sample_actions(
            self.kind,
            &heads,
            &log_std,
            &self.space,
            self.net.output_width(),
            &mut self.action_rng,
        );
        acts
    }

    /// The run in state `st` with network `net` and envs `pool` (restored by the caller).
    pub(crate) fn from_state(
        algo: Algo,
        st: PpoState,
        net: AcNet,
        dev: Dev,
        pool: EnvPool,
    ) -> Self {
        let space = match pool.len() {
            0 => st.space.as_ref().map(SpaceMeta::space),
            _ => Some(pool.action_space().clone()),
        }
        .expect("a saved learner without envs records its action space");
        Self {
            algo,
            kind: ActKind::of(&space),
            obs_dim: st.obs_norm.rms.mean.len(),
            space,
            pool,
            dev,
            net,
            // Attached again by its module ([`Ppo::resume_parts`]).
            sa: None,
            cfg: st.config,
            env_id: st.env,
            seed: st.seed,
            flip_reward: st.flip_reward,
            total_steps: st.total_steps,
            iteration: st.iteration,
            global_step: st.global_step,
            optim: st.optim,
            obs_norm: st.obs_norm,
            reward_scaler: st.reward_scaler,
            action_rng: st.action_rng.rng(),
            shuffle_rng: st.shuffle_rng.rng(),
            init_from: st.init_from,
        }
    }

    /// A run of `total_steps` env steps that starts from the trained network in `source`
    /// instead of a fresh one (`feint train --init-from`, resolved by
    /// [`crate::run::fine_tune`], which knows what each algorithm's checkpoint holds): the
    /// paper's stage 1 as its code runs it, where π⁻ is the victim fine-tuned on `−r`
    /// (`flip_reward`).
    ///
    /// Taken from `source`: actor and critic weights, the observation normaliser (which keeps
    /// updating, as in the reference), and, when the checkpoint kept its training state, the
    /// trainer config, optimiser moments and reward normaliser; otherwise its config from
    /// `meta.json` and a fresh optimiser of `source.optim` and reward normaliser. The envs,
    /// the generators and the step count start afresh from `seed`.
    ///
    /// A budget shorter than one rollout is one update on a `total_steps`-step rollout (so
    /// "1,000 env steps" means 1,000, not one 2,048-step rollout), split into the divisor of
    /// the rollout closest to the configured minibatch size.
    ///
    /// # Errors
    /// An invalid config, or an env error.
    pub(crate) fn fine_tuned(
        source: FineTuneSource,
        seed: u64,
        total_steps: u64,
        flip_reward: bool,
    ) -> Result<Self, AgentError> {
        let FineTuneSource {
            meta,
            net,
            dev,
            trained,
            init_from,
        } = source;
        let (mut cfg, optim, obs_norm, reward_scaler) = match trained {
            Trained::State(st) => (st.config, Ok(st.optim), st.obs_norm, Some(st.reward_scaler)),
            Trained::Config { config, optim } => (config, Err(optim), meta.obs_norm.clone(), None),
        };
        fit_rollout_to_budget(&mut cfg, total_steps);
        cfg.validate()?;
        let optim = optim.unwrap_or_else(|kind| Optim::new(kind, cfg.learning_rate));
        let pool = EnvPool::new(&meta.env, cfg.num_envs, seed)?;
        let space = pool.action_space().clone();
        let mut obs_norm = obs_norm;
        obs_norm.frozen = false;
        obs_norm.observe(&pool.obs);
        let algo = meta.algo.fine_tuned_with().unwrap_or(Algo::Ppo);
        Ok(Self {
            algo,
            reward_scaler: reward_scaler
                .unwrap_or_else(|| RewardScaler::new(cfg.num_envs, cfg.gamma, cfg.norm_reward)),
            kind: ActKind::of(&space),
            obs_dim: pool.obs_dim(),
            space,
            pool,
            dev,
            net,
            env_id: meta.env,
            action_rng: stream_rng(seed, "exploration"),
            shuffle_rng: stream_rng(seed, "shuffle"),
            init_from: Some(init_from),
            sa: None,
            cfg,
            seed,
            flip_reward,
            total_steps,
            iteration: 0,
            global_step: 0,
            optim,
            obs_norm,
        })
    }

    /// The checkpoint this run was fine-tuned from, if any.
    pub fn init_from(&self) -> Option<&InitFrom> {
        self.init_from.as_ref()
    }

    /// `total_steps / batch_size` (at least 1).
    pub fn num_iterations(&self) -> u64 {
        (self.total_steps / self.cfg.batch_size() as u64).max(1)
    }

    fn padded_obs(&self, env: &dyn RolloutEnv) -> Vec<f32> {
        let flat: Vec<f32> = env.obs().concat();
        self.prepare(&flat, env.len())
    }

    /// Normalises and pads raw rows for the network.
    pub(crate) fn prepare(&self, raw: &[f32], batch: usize) -> Vec<f32> {
        let width = self.net.input_width();
        pad_rows_to(&self.obs_norm, raw, self.obs_dim, batch, width)
    }

    fn values_of(&self, padded: Vec<f32>, batch: usize) -> Vec<f64> {
        self.net
            .values(&self.dev, padded, batch)
            .into_iter()
            .map(f64::from)
            .collect()
    }
}

/// Shrinks `cfg`'s rollout to `total_steps` when the budget is shorter than one rollout: one
/// update on exactly the budget, in the number of minibatches that divides it and comes closest
/// to the configured minibatch size.
fn fit_rollout_to_budget(cfg: &mut PpoConfig, total_steps: u64) {
    if total_steps >= cfg.batch_size() as u64 {
        return;
    }
    let want_mb = cfg.minibatch_size().max(1);
    cfg.num_steps = (total_steps as usize / cfg.num_envs).max(1);
    let batch = cfg.batch_size();
    cfg.num_minibatches = (1..=batch)
        .filter(|d| batch % d == 0)
        .min_by_key(|d| (batch / d).abs_diff(want_mb))
        .unwrap_or(1);
}

impl Trainer for Ppo {
    fn global_step(&self) -> u64 {
        self.global_step
    }
    fn total_steps(&self) -> u64 {
        self.total_steps
    }

    fn iterate(&mut self) -> Result<IterLog, AgentError> {
        let mut pool = std::mem::take(&mut self.pool);
        let log = self.iterate_on(&mut pool);
        self.pool = pool;
        log
    }

    fn policy(&self) -> NetPolicy {
        NetPolicy::new(
            format!("{}:{}", self.algo, self.env_id),
            self.obs_dim,
            self.space.clone(),
            self.obs_norm.clone(),
            Net::ActorCritic(self.net.clone()),
            self.dev.clone(),
        )
    }

    fn save(&self, dir: &Path, eval: Option<EvalStats>) -> Result<(), AgentError> {
        let net = Net::ActorCritic(self.net.clone());
        let state = SaveFile::json(checkpoint::STATE_FILE, &self.state());
        let weights = SaveFile::net(checkpoint::WEIGHTS_FILE, &net);
        Ok(checkpoint::save(
            dir,
            &self.meta(eval),
            vec![weights, state],
        )?)
    }
}

impl Ppo {
    /// One iteration (anneal, rollout on `env`, GAE, update), as [`Trainer::iterate`] runs it
    /// on the run's own envs.
    ///
    /// # Errors
    /// An env error, or a NaN or infinite loss or gradient ([`AgentError::Diverged`]).
    pub(crate) fn iterate_on(&mut self, env: &mut dyn RolloutEnv) -> Result<IterLog, AgentError> {
        let cfg = self.cfg.clone();
        let (n_env, n_steps) = (cfg.num_envs, cfg.num_steps);
        let batch = cfg.batch_size();
        let w = self.kind.width();
        let mut log = IterLog::default();
        self.iteration += 1;

        // ---- Anneal the learning rate -------------------------------------------------------
        if cfg.anneal_lr {
            let frac = 1.0 - (self.iteration - 1) as f64 / self.num_iterations() as f64;
            self.optim.lr = frac.max(0.0) * cfg.learning_rate;
        }

        // ---- Rollout (no tape) --------------------------------------------------------------
        let (in_w, out_w) = (self.net.input_width(), self.net.output_width());
        let mut obs_buf = Vec::with_capacity(batch * in_w);
        let mut act_buf = Vec::with_capacity(batch * out_w);
        let mut logp_buf = Vec::with_capacity(batch);
        let mut val_buf = Vec::with_capacity(batch);
        let mut rew_buf = Vec::with_capacity(batch);
        let mut end_buf = Vec::with_capacity(batch);
        let log_std = self.net.log_std().map(|t| t.as_vec()).unwrap_or_default();
        for _ in 0..n_steps {
            let mut padded = self.padded_obs(env);
            env.perturb(&mut padded, in_w)?;
            let (heads, values) = self.net.forward(&self.dev, padded.clone(), n_env);
            let heads = unpad(&heads, n_env, w);
            let (acts, stored, logps) = sample_actions(
                self.kind,
                &heads,
                &log_std,
                &self.space,
                out_w,
                &mut self.action_rng,
            );
            let steps = env.step(&acts)?;
            self.global_step += n_env as u64;

            let raw: Vec<f64> = steps
                .iter()
                .map(|s| training_reward(s.reward, self.flip_reward, cfg.clip_reward))
                .collect();
            let ended: Vec<bool> = steps.iter().map(|s| s.terminated || s.truncated).collect();
            let mut rewards = self.reward_scaler.scale(&raw, &ended);
            // Truncation: bootstrap from the final observation (terminated: nothing).
            for (i, s) in steps.iter().enumerate() {
                if s.truncated && !s.terminated {
                    let fo = s.final_obs.as_ref().expect("ended step has final_obs");
                    let p = self.prepare(fo, 1);
                    rewards[i] += cfg.gamma * self.values_of(p, 1)[0];
                }
                if let Some(ep) = s.episode {
                    log.episodes.push((self.global_step, ep.ret, ep.len));
                }
            }
            self.obs_norm.observe(env.obs());

            obs_buf.extend(padded);
            act_buf.extend(stored);
            logp_buf.extend(logps);
            val_buf.extend(values.iter().map(|&v| f64::from(v)));
            rew_buf.extend(rewards);
            end_buf.extend(ended);
        }

        // ---- Advantages (GAE, backwards) ----------------------------------------------------
        let next_value = self.values_of(self.padded_obs(env), n_env);
        let (adv, ret) = gae(
            &rew_buf,
            &val_buf,
            &end_buf,
            &next_value,
            n_env,
            cfg.gamma,
            cfg.gae_lambda,
        );

        // ---- Update: epochs × shuffled minibatches ------------------------------------------
        let mb = cfg.minibatch_size();
        let mut idx: Vec<usize> = (0..batch).collect();
        let (mut clipfracs, mut approx_kl, mut old_approx_kl) = (Vec::new(), 0.0, 0.0);
        let (mut pg_l, mut v_l, mut ent_l, mut gnorm) = (0.0, 0.0, 0.0, 0.0);
        let c = cfg.clip_coef as f32;
        let mut sa_r = 0.0;
        let batches_per_iter = cfg.update_epochs * idx.chunks(mb).len();
        let num_iterations = self.num_iterations();
        let mut batch_no = 0;
        'epochs: for _ in 0..cfg.update_epochs {
            idx.shuffle(&mut self.shuffle_rng);
            for chunk in idx.chunks(mb) {
                batch_no += 1;
                let mut xo = Vec::with_capacity(mb * in_w);
                let mut xa = Vec::with_capacity(mb * out_w);
                for &i in chunk {
                    xo.extend_from_slice(&obs_buf[i * in_w..(i + 1) * in_w]);
                    xa.extend_from_slice(&act_buf[i * out_w..(i + 1) * out_w]);
                }
                let old_lp: Vec<f32> = chunk.iter().map(|&i| logp_buf[i] as f32).collect();
                let mut a: Vec<f64> = chunk.iter().map(|&i| adv[i]).collect();
                if cfg.norm_adv && a.len() > 1 {
                    let m = a.iter().sum::<f64>() / a.len() as f64;
                    // Unbiased std, as torch's `.std()`.
                    let s = (a.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (a.len() - 1) as f64)
                        .sqrt();
                    a.iter_mut().for_each(|v| *v = (*v - m) / (s + 1e-8));
                }
                let n = chunk.len();
                let neg_adv = self
                    .dev
                    .tensor_from_vec(a.iter().map(|&v| -v as f32).collect(), (n,));
                let ret_t = self
                    .dev
                    .tensor_from_vec(chunk.iter().map(|&i| ret[i] as f32).collect(), (n,));
                let oldv: Vec<f32> = chunk.iter().map(|&i| val_buf[i] as f32).collect();

                let grads = self.net.alloc_grads();
                let (head, v) = self.net.forward_traced(&self.dev, xo.clone(), n, grads);
                // SA-PPO: κ·R at the minibatch's inner max (R's tape joins the loss's below).
                let sa_term = match self.sa.as_mut() {
                    Some(sa) => {
                        let progress = Progress {
                            iteration: self.iteration,
                            batch: batch_no,
                            batches_per_iter,
                            num_iterations,
                        };
                        let mu = head.as_vec();
                        sa.term(&self.dev, &self.net, &xo, n, self.obs_dim, w, &mu, progress)
                    }
                    None => None,
                };
                if let Some((_, r)) = &sa_term {
                    sa_r = *r;
                    self.check_finite("sa_regulariser", *r)?;
                }
                let (logp, ent) =
                    logp_entropy(&self.dev, self.kind, head, self.net.log_std(), xa, n);
                let new_lp = logp.as_vec();
                let logratio = logp - self.dev.tensor_from_vec(old_lp.clone(), (n,));
                let ratio = logratio.exp();
                // Diagnostics, as CleanRL (no gradient).
                {
                    let (mut k_old, mut k, mut cf) = (0.0, 0.0, 0.0);
                    for (nl, ol) in new_lp.iter().zip(&old_lp) {
                        let lr = f64::from(nl - ol);
                        k_old += -lr;
                        k += lr.exp() - 1.0 - lr;
                        if (lr.exp() - 1.0).abs() > cfg.clip_coef {
                            cf += 1.0;
                        }
                    }
                    old_approx_kl = k_old / n as f64;
                    approx_kl = k / n as f64;
                    clipfracs.push(cf / n as f64);
                }
                let pg1 = ratio.retaped::<Tp>() * neg_adv.clone();
                let pg2 = ratio.clamp(1.0 - c, 1.0 + c) * neg_adv;
                let pg_loss = pg1.maximum(pg2).mean::<(), _>();
                let entropy = ent.mean::<(), _>();

                let v_loss = if cfg.clip_vloss {
                    let oldv_t = self.dev.tensor_from_vec(oldv, (n,));
                    let unclipped = (v.retaped::<Tp>() - ret_t.clone()).square();
                    let clipped = ((v - oldv_t.clone()).clamp(-c, c) + oldv_t - ret_t).square();
                    unclipped.maximum(clipped).mean::<(), _>() * 0.5
                } else {
                    (v - ret_t).square().mean::<(), _>() * 0.5
                };
                pg_l = f64::from(pg_loss.array());
                v_l = f64::from(v_loss.array());
                ent_l = f64::from(entropy.array());
                let mut loss =
                    pg_loss - entropy * cfg.ent_coef as f32 + v_loss * cfg.vf_coef as f32;
                if let Some((r, _)) = sa_term {
                    loss = loss + r;
                }
                self.check_finite("loss", f64::from(loss.array()))?;
                let mut g = loss.backward();
                gnorm = self
                    .net
                    .clip_and_step(&mut self.optim, &mut g, cfg.max_grad_norm);
                self.check_finite("grad_norm", gnorm)?;
            }
            if let Some(t) = cfg.target_kl {
                if approx_kl > t {
                    break 'epochs;
                }
            }
        }

        // ---- Log ----------------------------------------------------------------------------
        let var = |x: &[f64]| {
            let m = x.iter().sum::<f64>() / x.len() as f64;
            x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len() as f64
        };
        let resid: Vec<f64> = ret.iter().zip(&val_buf).map(|(r, v)| r - v).collect();
        let var_y = var(&ret);
        let ev = if var_y == 0.0 {
            f64::NAN
        } else {
            1.0 - var(&resid) / var_y
        };
        log.global_step = self.global_step;
        log.metrics = vec![
            ("charts/learning_rate", self.optim.lr),
            ("losses/value_loss", v_l),
            ("losses/policy_loss", pg_l),
            ("losses/entropy", ent_l),
            ("losses/old_approx_kl", old_approx_kl),
            ("losses/approx_kl", approx_kl),
            (
                "losses/clipfrac",
                clipfracs.iter().sum::<f64>() / clipfracs.len().max(1) as f64,
            ),
            ("losses/explained_variance", ev),
            ("losses/grad_norm", gnorm),
        ];
        if let Some(sa) = &self.sa {
            log.metrics.extend(sa.metrics(sa_r));
        }
        Ok(log)
    }

    /// [`AgentError::Diverged`] unless `value` is finite.
    fn check_finite(&self, what: &'static str, value: f64) -> Result<(), AgentError> {
        if value.is_finite() {
            return Ok(());
        }
        Err(AgentError::Diverged {
            algo: self.algo.to_string(),
            iteration: self.iteration,
            what,
            value,
        })
    }

    /// The checkpoint metadata of the run now (`eval` at save time, if run).
    pub(crate) fn meta(&self, eval: Option<EvalStats>) -> CheckpointMeta {
        let config = match &self.sa {
            None => serde_json::to_value(&self.cfg).expect("configs serialise"),
            Some(sa) => sa.config(&self.cfg),
        };
        CheckpointMeta {
            format: checkpoint::FORMAT,
            algo: self.algo,
            env: self.env_id.clone(),
            obs_dim: self.obs_dim,
            action_space: SpaceMeta::of(&self.space),
            network: NetworkMeta::of(self.algo, &self.net.layout()),
            obs_norm: self.obs_norm.clone(),
            seed: self.seed,
            steps: self.global_step,
            flip_reward: self.flip_reward,
            eval,
            crate_version: env!("CARGO_PKG_VERSION").into(),
            config,
            files: Default::default(),
            init_from: self.init_from.clone(),
        }
    }

    /// Everything `--resume` needs besides the weights.
    pub(crate) fn state(&self) -> PpoState {
        PpoState {
            config: self.cfg.clone(),
            env: self.env_id.clone(),
            seed: self.seed,
            flip_reward: self.flip_reward,
            total_steps: self.total_steps,
            iteration: self.iteration,
            global_step: self.global_step,
            optim: self.optim.clone(),
            obs_norm: self.obs_norm.clone(),
            reward_scaler: self.reward_scaler.clone(),
            pool: self.pool.state(),
            action_rng: RngState::of(&self.action_rng),
            shuffle_rng: RngState::of(&self.shuffle_rng),
            sa: self.sa.as_ref().map(|sa| sa.saved()),
            space: (self.pool.len() == 0).then(|| SpaceMeta::of(&self.space)),
            init_from: self.init_from.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_matches_hand_computation_and_cuts_at_episode_ends() {
        // One env, 3 steps, episode ends after step 1.
        let (adv, ret) = gae(
            &[1.0, 2.0, 3.0],
            &[0.5, 0.5, 0.5],
            &[false, true, false],
            &[10.0],
            1,
            0.9,
            0.5,
        );
        let d2 = 3.0 + 0.9 * 10.0 - 0.5;
        let d1 = 2.0 - 0.5;
        let d0 = 1.0 + 0.9 * 0.5 - 0.5;
        let want = [d0 + 0.45 * d1, d1, d2];
        for (a, w) in adv.iter().zip(want) {
            assert!((a - w).abs() < 1e-12, "{adv:?} {want:?}");
        }
        assert!((ret[2] - (d2 + 0.5)).abs() < 1e-12);
    }

    #[test]
    fn default_configs_validate() {
        PpoConfig::default().validate().unwrap();
        PpoConfig::discrete().validate().unwrap();
        let bad = PpoConfig {
            num_minibatches: 3,
            ..PpoConfig::discrete()
        };
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("num_minibatches"), "{e}");
        assert_eq!(PpoConfig::default().minibatch_size(), 64);
    }
}

#[cfg(test)]
mod train_tests {
    use super::*;
    use crate::trainer::evaluate_policy;

    /// PPO (CleanRL `ppo.py` preset) solves CartPole-v1 on seed 1 within 150k steps.
    #[test]
    fn ppo_solves_cartpole() {
        let t0 = std::time::Instant::now();
        let steps = 150_000;
        let mut ppo = Ppo::new("cartpole", PpoConfig::discrete(), 1, steps, false).unwrap();
        while ppo.global_step() < steps {
            ppo.iterate().unwrap();
        }
        let (s, _) = evaluate_policy(&ppo.policy(), "cartpole", 10, 0).unwrap();
        eprintln!(
            "ppo cartpole: {} ± {} after {} steps in {:.1}s",
            s.mean,
            s.std,
            ppo.global_step(),
            t0.elapsed().as_secs_f64()
        );
        assert!(s.mean >= 450.0, "mean return {}", s.mean);
    }
}
