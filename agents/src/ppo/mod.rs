//! PPO (Schulman et al. 2017), discrete and continuous, after CleanRL's `ppo.py` and
//! `ppo_continuous_action.py`, in the same order: the config, GAE, the run, then one iteration
//! in phases (anneal, rollout, advantages, update, log). The same loop trains A2C
//! ([`crate::a2c`]), SA-PPO (with the regulariser of [`crate::sappo`]) and both players of
//! ATLA-PPO ([`crate::atla`]). How a run starts, saves and resumes is in `ppo::lifecycle`; the
//! action distributions' sampling and log-probabilities are in `crate::dist`.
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

mod lifecycle;

pub(crate) use lifecycle::{FineTuneSource, LearnerId, PpoState, Trained};

use crate::checkpoint::InitFrom;
use crate::dist::{logp_entropy, sample_actions};
use crate::net_policy::{pad_rows_to, unpad, ActKind};
use crate::nets::{AcNet, Arch};
use crate::nn::{Dev, MlpSpec, Optim, Tp};
use crate::normalize::{ObsNormalizer, RewardScaler};
use crate::rollout::{EnvPool, RolloutEnv};
use crate::trainer::{training_reward, Algo, IterLog};
use crate::AgentError;
use dfdx::prelude::*;
use feint_envs::{Action, Space};
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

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
        if self.max_grad_norm.is_nan() || self.max_grad_norm <= 0.0 {
            return bad(
                "max_grad_norm",
                "must be > 0 (a large value such as 1e9 turns clipping off)",
            );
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

/// One rollout of `num_steps × num_envs` transitions, laid out `[step][env]`.
struct Rollout {
    /// The network's input rows: normalised, padded, and perturbed where the env perturbs
    /// what the learner sees (ATLA's victim).
    obs: Vec<f32>,
    /// The actions taken, in rows of the network's output width: one-hot for categorical, the
    /// unclipped sample for Gaussian.
    actions: Vec<f32>,
    /// Their log-probabilities under the policy that sampled them.
    logps: Vec<f64>,
    /// The critic's values of `obs`.
    values: Vec<f64>,
    /// Training rewards: sign-flipped, clipped and scaled as configured, plus `γ·V(final_obs)`
    /// at truncations.
    rewards: Vec<f64>,
    /// Whether each transition ended its episode (terminated or truncated).
    ended: Vec<bool>,
}

/// What an update leaves for the log: the last minibatch's losses, the last epoch's KL
/// estimates, and every minibatch's clip fraction.
#[derive(Default)]
struct UpdateStats {
    policy_loss: f64,
    value_loss: f64,
    entropy: f64,
    old_approx_kl: f64,
    approx_kl: f64,
    clipfracs: Vec<f64>,
    grad_norm: f64,
    /// The regulariser's last unweighted value (0 without one).
    regulariser: f64,
}

impl Ppo {
    /// One iteration (anneal, rollout on `env`, GAE, update), as [`Trainer::iterate`] runs it
    /// on the run's own envs.
    ///
    /// [`Trainer::iterate`]: crate::trainer::Trainer::iterate
    ///
    /// # Errors
    /// An env error, or a NaN or infinite loss or gradient ([`AgentError::Diverged`]).
    pub(crate) fn iterate_on(&mut self, env: &mut dyn RolloutEnv) -> Result<IterLog, AgentError> {
        let mut log = IterLog::default();
        self.iteration += 1;

        // ---- Anneal the learning rate -------------------------------------------------------
        if self.cfg.anneal_lr {
            let frac = 1.0 - (self.iteration - 1) as f64 / self.num_iterations() as f64;
            self.optim.lr = frac.max(0.0) * self.cfg.learning_rate;
        }

        let rollout = self.collect_rollout(env, &mut log)?;

        // ---- Advantages (GAE, backwards) ----------------------------------------------------
        let next_value = self.values_of(self.padded_obs(env), self.cfg.num_envs);
        let (adv, ret) = gae(
            &rollout.rewards,
            &rollout.values,
            &rollout.ended,
            &next_value,
            self.cfg.num_envs,
            self.cfg.gamma,
            self.cfg.gae_lambda,
        );

        let stats = self.update(&rollout, &adv, &ret)?;

        // ---- Log ----------------------------------------------------------------------------
        let var = |x: &[f64]| {
            let m = x.iter().sum::<f64>() / x.len() as f64;
            x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len() as f64
        };
        let resid: Vec<f64> = ret
            .iter()
            .zip(&rollout.values)
            .map(|(r, v)| r - v)
            .collect();
        let var_y = var(&ret);
        let ev = if var_y == 0.0 {
            f64::NAN
        } else {
            1.0 - var(&resid) / var_y
        };
        let clipfrac = stats.clipfracs.iter().sum::<f64>() / stats.clipfracs.len().max(1) as f64;
        log.global_step = self.global_step;
        log.metrics = vec![
            ("charts/learning_rate", self.optim.lr),
            ("losses/value_loss", stats.value_loss),
            ("losses/policy_loss", stats.policy_loss),
            ("losses/entropy", stats.entropy),
            ("losses/old_approx_kl", stats.old_approx_kl),
            ("losses/approx_kl", stats.approx_kl),
            ("losses/clipfrac", clipfrac),
            ("losses/explained_variance", ev),
            ("losses/grad_norm", stats.grad_norm),
        ];
        if let Some(sa) = &self.sa {
            log.metrics.extend(sa.metrics(stats.regulariser));
        }
        Ok(log)
    }

    /// Rollout (no tape): `num_steps` steps of every env in `env`, sampling from the current
    /// policy; episodes that end go into `log`.
    fn collect_rollout(
        &mut self,
        env: &mut dyn RolloutEnv,
        log: &mut IterLog,
    ) -> Result<Rollout, AgentError> {
        let cfg = &self.cfg;
        let (n_env, batch, w) = (cfg.num_envs, cfg.batch_size(), self.kind.width());
        let (in_w, out_w) = (self.net.input_width(), self.net.output_width());
        let mut r = Rollout {
            obs: Vec::with_capacity(batch * in_w),
            actions: Vec::with_capacity(batch * out_w),
            logps: Vec::with_capacity(batch),
            values: Vec::with_capacity(batch),
            rewards: Vec::with_capacity(batch),
            ended: Vec::with_capacity(batch),
        };
        let log_std = self.net.log_std().map(|t| t.as_vec()).unwrap_or_default();
        for _ in 0..cfg.num_steps {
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

            r.obs.extend(padded);
            r.actions.extend(stored);
            r.logps.extend(logps);
            r.values.extend(values.iter().map(|&v| f64::from(v)));
            r.rewards.extend(rewards);
            r.ended.extend(ended);
        }
        Ok(r)
    }

    /// Update: `update_epochs` passes over the rollout in shuffled minibatches, each one step
    /// of the clipped surrogate + value loss − entropy bonus (+ the regulariser's term).
    fn update(
        &mut self,
        rollout: &Rollout,
        adv: &[f64],
        ret: &[f64],
    ) -> Result<UpdateStats, AgentError> {
        let cfg = self.cfg.clone();
        let batch = cfg.batch_size();
        let w = self.kind.width();
        let (in_w, out_w) = (self.net.input_width(), self.net.output_width());
        let mb = cfg.minibatch_size();
        let mut idx: Vec<usize> = (0..batch).collect();
        let mut stats = UpdateStats::default();
        let c = cfg.clip_coef as f32;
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
                    xo.extend_from_slice(&rollout.obs[i * in_w..(i + 1) * in_w]);
                    xa.extend_from_slice(&rollout.actions[i * out_w..(i + 1) * out_w]);
                }
                let old_lp: Vec<f32> = chunk.iter().map(|&i| rollout.logps[i] as f32).collect();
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
                let oldv: Vec<f32> = chunk.iter().map(|&i| rollout.values[i] as f32).collect();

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
                    stats.regulariser = *r;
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
                    stats.old_approx_kl = k_old / n as f64;
                    stats.approx_kl = k / n as f64;
                    stats.clipfracs.push(cf / n as f64);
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
                stats.policy_loss = f64::from(pg_loss.array());
                stats.value_loss = f64::from(v_loss.array());
                stats.entropy = f64::from(entropy.array());
                let mut loss =
                    pg_loss - entropy * cfg.ent_coef as f32 + v_loss * cfg.vf_coef as f32;
                if let Some((r, _)) = sa_term {
                    loss = loss + r;
                }
                self.check_finite("loss", f64::from(loss.array()))?;
                let mut g = loss.backward();
                stats.grad_norm =
                    self.net
                        .clip_and_step(&mut self.optim, &mut g, cfg.max_grad_norm);
                self.check_finite("grad_norm", stats.grad_norm)?;
            }
            if let Some(t) = cfg.target_kl {
                if stats.approx_kl > t {
                    break 'epochs;
                }
            }
        }
        Ok(stats)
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
    use crate::trainer::{evaluate_policy, Trainer};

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
