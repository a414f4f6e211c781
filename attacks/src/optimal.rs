//! `optimal` (Zhang et al. 2021, ATLA's learned "optimal" attack): a PPO adversary whose
//! observation is the clean env observation `s` and whose action `a ∈ ℝⁿ` (`n` = observation
//! length) is the perturbation, squashed into the ball: `ŝ = s + r·scale ⊙ tanh(a)`, then
//! projected and clamped by the threat model (`r` its radius, `scale` its per-element scale).
//! The victim acts deterministically on `ŝ`; the adversary's reward is `−r` of the env.
//!
//! It is the [`Squash`] map of the learned adversaries' one MDP ([`crate::AdversaryEnv`],
//! trained by [`feint_agents::train_ppo_on`]); [`OptimalConfig::total_steps`] is the stated
//! step budget. The trained adversary acts by its mean (deterministic) action.
//!
//! The pre-squash action space is the box `[−3, 3]ⁿ` (`tanh(3) ≈ 0.995`), because the PPO
//! trainer clips sampled actions into the env's box and `check_env` needs finite bounds.

use crate::{ActionMap, AdversaryEnv, AttackError, AttackRng, LearnedAdversary, ThreatModel};
use feint_agents::nets::Arch;
use feint_agents::ppo::PpoConfig;
use feint_agents::Policy;
use feint_envs::{BoxSpace, Env};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Bound of each pre-squash action element.
pub const PRE_SQUASH_BOUND: f32 = 3.0;

/// `s + r·scale ⊙ tanh(a)`, projected into `threat`'s ball around `s` (and its clamp).
pub fn squash(threat: &ThreatModel, clean: &[f32], a: &[f32]) -> Vec<f32> {
    let r = threat.radius(clean.len());
    let mut x: Vec<f32> = clean
        .iter()
        .zip(a)
        .enumerate()
        .map(|(i, (c, v))| {
            let s = threat.scale.as_ref().map_or(1.0, |s| s[i]);
            c + r * s * v.tanh()
        })
        .collect();
    threat.project(clean, &mut x);
    x
}

/// The `optimal` attack's map: the action is a pre-squash perturbation ([`squash`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Squash;

impl ActionMap for Squash {
    fn attack(&self) -> &'static str {
        "optimal"
    }
    fn action_space(&self, obs_dim: usize, _victim: &dyn Policy) -> Result<BoxSpace, AttackError> {
        Ok(BoxSpace::uniform(
            -PRE_SQUASH_BOUND,
            PRE_SQUASH_BOUND,
            &[obs_dim],
        ))
    }
    fn realise(
        &self,
        clean: &[f32],
        actions: &[f32],
        threat: &ThreatModel,
        _victim: &dyn Policy,
        rngs: &mut [AttackRng],
    ) -> Result<Vec<Vec<f32>>, AttackError> {
        let n = clean.len() / rngs.len().max(1);
        Ok(clean
            .chunks(n.max(1))
            .zip(actions.chunks(n.max(1)))
            .map(|(c, a)| squash(threat, c, a))
            .collect())
    }
}

impl AdversaryEnv<Squash> {
    /// The `optimal` adversary's MDP on `env` against `victim` within `threat`.
    ///
    /// # Errors
    /// As [`AdversaryEnv::with_map`].
    pub fn new(
        env: Box<dyn Env>,
        victim: Arc<dyn Policy>,
        threat: ThreatModel,
    ) -> Result<Self, AttackError> {
        Self::with_map(env, victim, threat, Squash)
    }
}

/// A PPO-trained adversary's config (`optimal`, `pa-ad`, `two-stage-reachable`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimalConfig {
    /// The adversary's PPO (CleanRL continuous defaults).
    pub ppo: PpoConfig,
    /// The step budget: adversary env steps of training. Small by default (10 PPO
    /// iterations), for tests; ATLA trains its adversary as long as the victim.
    pub total_steps: u64,
}

impl Default for OptimalConfig {
    fn default() -> Self {
        Self {
            ppo: PpoConfig::default(),
            total_steps: 20_480,
        }
    }
}

impl OptimalConfig {
    /// The default for an adversary whose observations take network family `arch`: CleanRL's
    /// continuous PPO on vectors; on frames the pixel preset ([`PpoConfig::pixels`], CleanRL
    /// `ppo_atari.py`: no normalisation, rewards clipped to their sign, entropy 0.01 as PA-AD's
    /// Atari director), its actor a Gaussian head on the conv torso.
    pub fn for_arch(arch: Arch) -> Self {
        Self {
            ppo: match arch {
                Arch::Mlp => PpoConfig::default(),
                Arch::Pixel => PpoConfig::pixels(),
            },
            ..Self::default()
        }
    }
}

/// The trained `optimal` adversary.
pub type OptimalAttack = LearnedAdversary<Squash>;

impl OptimalAttack {
    /// Trains a PPO adversary against `victim` on env `env_id` in `threat` for
    /// `cfg.total_steps` steps (`progress`: a bar). Deterministic given `seed`.
    ///
    /// # Errors
    /// As [`LearnedAdversary::train_with`].
    pub fn train(
        env_id: &str,
        victim: Arc<dyn Policy>,
        threat: ThreatModel,
        cfg: &OptimalConfig,
        seed: u64,
        progress: bool,
    ) -> Result<Self, AttackError> {
        Self::train_with(Squash, env_id, victim, threat, cfg, seed, progress)
    }
}
