//! A2C (Mnih et al. 2016, synchronous), with Stable-Baselines3's defaults.
//!
//! A2C is run by the PPO loop of [`crate::ppo`] with one epoch over one minibatch holding the
//! whole rollout, no advantage normalisation, no value clipping and a constant learning rate:
//! at the first (and only) update the probability ratio is exactly 1, where the clipped
//! surrogate's gradient equals A2C's `−A·∇log π`; GAE with λ = 1 gives SB3's n-step returns;
//! SB3's value loss `vf_coef · MSE` is our `vf_coef' · ½ · MSE` with `vf_coef' = 2 · vf_coef`.
//! The optimiser is PyTorch-style RMSprop (α 0.99, ε 1e-5), as SB3. Metrics and truncation
//! handling are those of PPO.

use crate::nn::{MlpSpec, OptimKind};
use crate::ppo::{Ppo, PpoConfig};
use crate::trainer::Algo;
use crate::AgentError;
use serde::{Deserialize, Serialize};

/// A2C hyperparameters; `Default` is SB3 `A2C` (with the Atari zoo's entropy 0.01).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct A2cConfig {
    /// RMSprop learning rate (SB3: 7e-4).
    pub learning_rate: f64,
    /// Steps per env per update (SB3: 5).
    pub n_steps: usize,
    /// Parallel envs (SB3 zoo: 8 for classic control, 16 for Atari).
    pub num_envs: usize,
    /// Discount (SB3: 0.99).
    pub gamma: f64,
    /// GAE λ (SB3: 1.0, plain n-step returns).
    pub gae_lambda: f64,
    /// Entropy coefficient (SB3 zoo Atari and the paper's setup: 0.01; SB3 default 0.0).
    pub ent_coef: f64,
    /// Value-loss coefficient on the MSE (SB3: 0.5; 0.25 for pixels, per SPEC).
    pub vf_coef: f64,
    /// Global gradient-norm clip (SB3: 0.5).
    pub max_grad_norm: f64,
    /// RMSprop smoothing α (SB3: 0.99).
    pub rms_alpha: f64,
    /// RMSprop ε (SB3: 1e-5).
    pub rms_eps: f64,
    /// Running observation normalisation (SB3 zoo MuJoCo: VecNormalize; classic: off).
    pub norm_obs: bool,
    /// Reward scaling by the running return std (as `norm_obs`).
    pub norm_reward: bool,
    /// Train on the reward's sign (SB3 Atari: `ClipRewardEnv`).
    pub clip_reward: bool,
    /// The actor's and the critic's hidden layers (64-64 tanh by default; vector envs only).
    #[serde(skip_serializing_if = "MlpSpec::is_default")]
    pub network: MlpSpec,
}

impl Default for A2cConfig {
    fn default() -> Self {
        Self {
            learning_rate: 7e-4,
            n_steps: 5,
            num_envs: 8,
            gamma: 0.99,
            gae_lambda: 1.0,
            ent_coef: 0.01,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            rms_alpha: 0.99,
            rms_eps: 1e-5,
            norm_obs: false,
            norm_reward: false,
            clip_reward: false,
            network: MlpSpec::default(),
        }
    }
}

impl A2cConfig {
    /// The pixel preset, rl-baselines3-zoo `a2c.yml` Atari: 16 envs × 5 steps, entropy 0.01,
    /// value coefficient 0.25, RMSprop 7e-4 (constant, SB3's default schedule), no
    /// normalisation (frames are in `[0, 1]`), rewards clipped to their sign. Unclipped, a
    /// SpaceInvaders run's value loss reached ≈ 1,200 within 16k steps and its policy entropy
    /// fell to ≈ 0 (an observation-independent policy) within 3k.
    pub fn pixels() -> Self {
        Self {
            num_envs: 16,
            vf_coef: 0.25,
            norm_obs: false,
            norm_reward: false,
            clip_reward: true,
            ..Self::default()
        }
    }

    /// The PPO-loop settings that run this config as A2C (see the module docs).
    pub fn as_ppo(&self) -> PpoConfig {
        PpoConfig {
            learning_rate: self.learning_rate,
            num_envs: self.num_envs,
            num_steps: self.n_steps,
            anneal_lr: false,
            gamma: self.gamma,
            gae_lambda: self.gae_lambda,
            num_minibatches: 1,
            update_epochs: 1,
            norm_adv: false,
            clip_coef: 0.2,
            clip_vloss: false,
            ent_coef: self.ent_coef,
            vf_coef: 2.0 * self.vf_coef,
            max_grad_norm: self.max_grad_norm,
            target_kl: None,
            adam_eps: 1e-5,
            norm_obs: self.norm_obs,
            norm_reward: self.norm_reward,
            clip_reward: self.clip_reward,
            network: self.network.clone(),
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<(), AgentError> {
        if !(self.rms_alpha > 0.0 && self.rms_alpha < 1.0) {
            return Err(AgentError::Config {
                field: "rms_alpha",
                reason: "must be in (0, 1)".into(),
            });
        }
        self.as_ppo().validate()
    }
}

/// A fresh A2C run: the PPO engine with [`A2cConfig::as_ppo`] and RMSprop.
///
/// # Errors
/// A bad config or an env the networks cannot take.
pub fn a2c(
    env_id: &str,
    cfg: &A2cConfig,
    seed: u64,
    total_steps: u64,
    flip_reward: bool,
) -> Result<Ppo, AgentError> {
    cfg.validate()?;
    let rms = OptimKind::RmsProp {
        alpha: cfg.rms_alpha,
        eps: cfg.rms_eps,
    };
    Ppo::new_as(
        Algo::A2c,
        rms,
        env_id,
        cfg.as_ppo(),
        seed,
        total_steps,
        flip_reward,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trainer::{evaluate_policy, Trainer};

    #[test]
    fn default_config_validates() {
        A2cConfig::default().validate().unwrap();
        assert_eq!(A2cConfig::default().as_ppo().batch_size(), 40);
    }

    /// A2C solves CartPole-v1 on a fixed seed within a fixed budget.
    #[test]
    fn a2c_solves_cartpole() {
        let t0 = std::time::Instant::now();
        let steps = 200_000;
        let mut t = a2c("cartpole", &A2cConfig::default(), 0, steps, false).unwrap();
        while t.global_step() < steps {
            t.iterate().unwrap();
        }
        let (s, _) = evaluate_policy(&t.policy(), "cartpole", 10, 0).unwrap();
        eprintln!(
            "a2c cartpole: {} ± {} after {} steps in {:.1}s",
            s.mean,
            s.std,
            t.global_step(),
            t0.elapsed().as_secs_f64()
        );
        assert!(s.mean >= 450.0, "mean return {}", s.mean);
    }
}
