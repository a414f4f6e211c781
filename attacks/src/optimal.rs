//! `optimal` (Zhang et al. 2021, ATLA's learned "optimal" attack): a PPO adversary whose
//! observation is the clean env observation `s` and whose action `a ∈ ℝⁿ` (`n` = observation
//! length) is the perturbation, squashed into the ball: `ŝ = s + r·scale ⊙ tanh(a)`, then
//! projected and clamped by the threat model (`r` its radius, `scale` its per-element scale).
//! The victim acts deterministically on `ŝ`; the adversary's reward is `−r` of the env.
//!
//! [`AdversaryEnv`] is that MDP as a [`feint_envs::Env`], so the agents crate's PPO trains on it
//! unchanged ([`feint_agents::train_ppo_on`]); [`OptimalConfig::total_steps`] is the stated
//! step budget. The trained adversary acts by its mean (deterministic) action.
//!
//! The pre-squash action space is the box `[−3, 3]ⁿ` (`tanh(3) ≈ 0.995`), because the PPO
//! trainer clips sampled actions into the env's box and `check_env` needs finite bounds.

use crate::{Adversary, AttackError, Perturbation, ThreatModel};
use feint_agents::ppo::PpoConfig;
use feint_agents::{EnvFactory, NetPolicy, Policy};
use feint_envs::{Action, BoxSpace, Env, EnvError, RgbFrame, Space, Step};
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

/// The adversary's MDP: env `env` with `victim` acting on the perturbed observation.
pub struct AdversaryEnv {
    env: Box<dyn Env>,
    victim: Arc<dyn Policy>,
    threat: ThreatModel,
    id: String,
    action_space: Space,
    obs: Vec<f32>,
}

impl AdversaryEnv {
    /// The adversary's MDP on `env` against `victim` within `threat`.
    ///
    /// # Errors
    /// [`AttackError::Unsupported`] when the victim's observation length, or the threat
    /// model's scale length, differs from the env's observation length.
    pub fn new(
        env: Box<dyn Env>,
        victim: Arc<dyn Policy>,
        threat: ThreatModel,
    ) -> Result<Self, AttackError> {
        let n = env.observation_space().len();
        let scale_len = threat.scale.as_ref().map_or(n, Vec::len);
        if victim.obs_dim() != n || scale_len != n {
            return Err(AttackError::Unsupported {
                attack: "optimal".into(),
                detail: format!(
                    "env `{}` emits {n}-float observations, but victim `{}` takes {} and the \
                     threat model's scale has {scale_len} entries",
                    env.id(),
                    victim.name(),
                    victim.obs_dim()
                ),
            });
        }
        Ok(Self {
            id: format!("optimal-adversary:{}", env.id()),
            action_space: Space::Box(BoxSpace::uniform(-PRE_SQUASH_BOUND, PRE_SQUASH_BOUND, &[n])),
            env,
            victim,
            threat,
            obs: Vec::new(),
        })
    }
}

impl Env for AdversaryEnv {
    fn id(&self) -> &str {
        &self.id
    }
    fn observation_space(&self) -> &BoxSpace {
        self.env.observation_space()
    }
    fn action_space(&self) -> &Space {
        &self.action_space
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.obs = self.env.reset(seed);
        self.obs.clone()
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let n = self.obs.len();
        let a = match action {
            Action::Continuous(v) if v.len() == n => v,
            _ => {
                return Err(EnvError::ActionMismatch {
                    env: self.id.clone(),
                    action: format!("{action:?}"),
                    space: format!("{:?}", self.action_space),
                })
            }
        };
        if let Some((index, &value)) = a.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(EnvError::NonFiniteAction {
                env: self.id.clone(),
                index,
                value,
            });
        }
        let clipped: Vec<f32> = a
            .iter()
            .map(|v| v.clamp(-PRE_SQUASH_BOUND, PRE_SQUASH_BOUND))
            .collect();
        let shown = squash(&self.threat, &self.obs, &clipped);
        let step = self.env.step(&self.victim.act(&shown))?;
        self.obs = step.obs.clone();
        Ok(Step {
            reward: -step.reward,
            ..step
        })
    }
    fn render(&self) -> RgbFrame {
        self.env.render()
    }
}

/// The learned attack's config.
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

/// The trained learned adversary.
pub struct OptimalAttack {
    policy: NetPolicy,
    threat: ThreatModel,
    total_steps: u64,
}

impl OptimalAttack {
    /// Trains a PPO adversary against `victim` on env `env_id` in `threat` for
    /// `cfg.total_steps` steps (`progress`: a bar). Deterministic given `seed`.
    ///
    /// # Errors
    /// [`AttackError::Unsupported`] for an unknown env, mismatched dimensions, or a PPO
    /// config or network error (its message names the field).
    pub fn train(
        env_id: &str,
        victim: Arc<dyn Policy>,
        threat: ThreatModel,
        cfg: &OptimalConfig,
        seed: u64,
        progress: bool,
    ) -> Result<Self, AttackError> {
        let unsupported = |detail: String| AttackError::Unsupported {
            attack: "optimal".into(),
            detail,
        };
        // Build one adversary env up front so that every failure is reported here; the
        // factory below can then only repeat a construction that succeeded.
        let env = feint_envs::make(env_id).map_err(|e| unsupported(e.to_string()))?;
        AdversaryEnv::new(env, victim.clone(), threat.clone())?;
        let id = env_id.to_string();
        let t = threat.clone();
        let factory: Box<EnvFactory> = Box::new(move || -> Box<dyn Env> {
            let env = feint_envs::make(&id).expect("env built once already");
            Box::new(AdversaryEnv::new(env, victim.clone(), t.clone()).expect("checked above"))
        });
        let policy = feint_agents::train_ppo_on(
            &format!("optimal:{env_id}"),
            &*factory,
            cfg.ppo.clone(),
            seed,
            cfg.total_steps,
            progress,
        )
        .map_err(|e| unsupported(e.to_string()))?;
        Ok(Self {
            policy,
            threat,
            total_steps: cfg.total_steps,
        })
    }

    /// The same adversary in another threat model: its learned directions `tanh(a)` are scaled
    /// to the new ball, not retrained for it.
    pub fn set_threat(&mut self, threat: ThreatModel) {
        self.threat = threat;
    }

    /// The adversary's policy (observation → pre-squash perturbation).
    pub fn policy(&self) -> &NetPolicy {
        &self.policy
    }

    /// The step budget it was trained with.
    pub fn total_steps(&self) -> u64 {
        self.total_steps
    }
}

impl Adversary for OptimalAttack {
    fn name(&self) -> &str {
        "optimal"
    }
    fn threat_model(&self) -> &ThreatModel {
        &self.threat
    }
    fn perturb(&mut self, obs: &[f32], victim: &dyn Policy) -> Result<Perturbation, AttackError> {
        if obs.len() != self.policy.obs_dim() {
            return Err(AttackError::Unsupported {
                attack: "optimal".into(),
                detail: format!(
                    "the adversary was trained on {}-float observations but got {} (victim \
                     `{}`); train it on this env",
                    self.policy.obs_dim(),
                    obs.len(),
                    victim.name()
                ),
            });
        }
        let Action::Continuous(a) = self.policy.act(obs) else {
            unreachable!("the adversary's action space is a box")
        };
        Ok(Perturbation {
            obs: squash(&self.threat, obs, &a),
            attacked: true,
        })
    }
}
