//! The learned adversaries' one MDP and one trained form: a PPO policy whose observation is
//! the clean env observation `s` and whose action `a` an [`ActionMap`] turns into the
//! observation shown to the victim; the victim acts deterministically on it and the
//! adversary's reward is `−r` of the env.
//!
//! | attack | action `a` | shown observation |
//! |---|---|---|
//! | `optimal` ([`crate::Squash`]) | a perturbation, `[−3, 3]ⁿ` | `s + r·scale ⊙ tanh(a)` |
//! | `pa-ad` ([`crate::PaAdActor`]) | a direction in the victim's action space | the actor's FGSM/PGD step along it |
//! | `two-stage-reachable` ([`crate::ReachableTarget`]) | a target action distribution | the two-stage FGSM/PGD step toward it |
//!
//! [`AdversaryEnv`] is the MDP as a [`feint_envs::Env`], so the agents crate's PPO trains on it
//! unchanged ([`feint_agents::train_ppo_on`]); [`LearnedAdversary`] is the trained policy as an
//! [`Adversary`], acting by its mean (deterministic) action through the same map.
//!
//! The MDP's randomness (an actor's random start) comes from a generator reseeded by every
//! `reset(seed)`, so an episode is a pure function of its seed (as `check_env` requires).

use crate::adversary::perturb_as_one_row;
use crate::{Adversary, AttackError, AttackRng, Perturbation, ThreatModel};
use feint_agents::{DistBatch, EnvFactory, NetPolicy, Policy};
use feint_envs::{Action, BoxSpace, Env, EnvError, RgbFrame, SeedStream, Space, Step};
use rand::SeedableRng;
use std::sync::Arc;

/// How a learned adversary's action becomes the observation the victim is shown.
pub trait ActionMap: Clone + Send + Sync + 'static {
    /// The attack's config/CLI name (`optimal`, `pa-ad`, `two-stage-reachable`).
    fn attack(&self) -> &'static str;

    /// The adversary's action box against `victim` on `obs_dim`-float observations.
    ///
    /// # Errors
    /// [`AttackError::Unsupported`] when the map cannot attack this victim.
    fn action_space(&self, obs_dim: usize, victim: &dyn Policy) -> Result<BoxSpace, AttackError>;

    /// The observations shown for the `rngs.len()` clean rows `clean` (flat, row-major) given
    /// the adversary's actions (flat, one row of the action box's length each), each inside
    /// `threat`'s ball around its clean row; row `i` draws randomness from `rngs[i]` only.
    ///
    /// # Errors
    /// The victim's errors, or [`AttackError::NonFinite`] for a NaN loss or gradient.
    fn realise(
        &self,
        clean: &[f32],
        actions: &[f32],
        threat: &ThreatModel,
        victim: &dyn Policy,
        rngs: &mut [AttackRng],
    ) -> Result<Vec<Vec<f32>>, AttackError>;
}

/// The adversary's MDP: env `env` with `victim` acting on what `map` makes of each action.
pub struct AdversaryEnv<M: ActionMap> {
    env: Box<dyn Env>,
    victim: Arc<dyn Policy>,
    threat: ThreatModel,
    map: M,
    id: String,
    action_space: Space,
    obs: Vec<f32>,
    rng: AttackRng,
}

/// The check every learned attack makes before it trains: the victim, the env and the threat
/// model's scale agree on the observation length.
fn check_dims(
    attack: &str,
    env: &dyn Env,
    victim: &dyn Policy,
    threat: &ThreatModel,
) -> Result<(), AttackError> {
    let n = env.observation_space().len();
    let scale_len = threat.scale.as_ref().map_or(n, Vec::len);
    if victim.obs_dim() != n || scale_len != n {
        return Err(AttackError::Unsupported {
            attack: attack.into(),
            detail: format!(
                "env `{}` emits {n}-float observations, but victim `{}` takes {} and the \
                 threat model's scale has {scale_len} entries",
                env.id(),
                victim.name(),
                victim.obs_dim()
            ),
        });
    }
    Ok(())
}

impl<M: ActionMap> AdversaryEnv<M> {
    /// The MDP of `map`'s attack on `env` against `victim` within `threat`.
    ///
    /// # Errors
    /// [`AttackError::Unsupported`] when the victim's observation length, or the threat
    /// model's scale length, differs from the env's observation length, or `map` cannot
    /// attack the victim.
    pub fn with_map(
        env: Box<dyn Env>,
        victim: Arc<dyn Policy>,
        threat: ThreatModel,
        map: M,
    ) -> Result<Self, AttackError> {
        check_dims(map.attack(), env.as_ref(), victim.as_ref(), &threat)?;
        let space = map.action_space(env.observation_space().len(), victim.as_ref())?;
        Ok(Self {
            id: format!("{}-adversary:{}", map.attack(), env.id()),
            action_space: Space::Box(space),
            env,
            victim,
            threat,
            map,
            obs: Vec::new(),
            rng: AttackRng::seed_from_u64(0),
        })
    }
}

impl<M: ActionMap> Env for AdversaryEnv<M> {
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
        self.rng = AttackRng::seed_from_u64(SeedStream::new(seed, "adversary-env/attack").get(0));
        self.obs = self.env.reset(seed);
        self.obs.clone()
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let Space::Box(space) = &self.action_space else {
            unreachable!("the adversary's action space is a box")
        };
        let a = match action {
            Action::Continuous(v) if v.len() == space.len() => v,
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
        let mut clipped = a.clone();
        space.clip(&mut clipped);
        let shown = self
            .map
            .realise(
                &self.obs,
                &clipped,
                &self.threat,
                self.victim.as_ref(),
                std::slice::from_mut(&mut self.rng),
            )
            .map_err(|e| EnvError::StepFailed {
                env: self.id.clone(),
                reason: e.to_string(),
            })?;
        let step = self.env.step(&self.victim.act(&shown[0]))?;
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

/// A trained learned adversary: its PPO policy (clean observation → action) and the map that
/// turns actions into shown observations.
pub struct LearnedAdversary<M: ActionMap> {
    policy: NetPolicy,
    map: M,
    threat: ThreatModel,
    total_steps: u64,
    rng: AttackRng,
}

impl<M: ActionMap> LearnedAdversary<M> {
    /// Trains a PPO adversary of `map`'s kind against `victim` on env `env_id` in `threat`
    /// for `cfg.total_steps` steps (`progress`: a bar). Deterministic given `seed`.
    ///
    /// # Errors
    /// [`AttackError::Unsupported`] for an unknown env, mismatched dimensions, a victim the
    /// map cannot attack, or a PPO config, network or env error (its message names it).
    pub fn train_with(
        map: M,
        env_id: &str,
        victim: Arc<dyn Policy>,
        threat: ThreatModel,
        cfg: &crate::OptimalConfig,
        seed: u64,
        progress: bool,
    ) -> Result<Self, AttackError> {
        let unsupported = |detail: String| AttackError::Unsupported {
            attack: map.attack().into(),
            detail,
        };
        // Build one adversary env up front so that every failure is reported here; the
        // factory below can then only repeat a construction that succeeded.
        let env = feint_envs::make(env_id).map_err(|e| unsupported(e.to_string()))?;
        AdversaryEnv::with_map(env, victim.clone(), threat.clone(), map.clone())?;
        let id = env_id.to_string();
        let (t, m) = (threat.clone(), map.clone());
        let factory: Box<EnvFactory> = Box::new(move || -> Box<dyn Env> {
            let env = feint_envs::make(&id).expect("env built once already");
            Box::new(
                AdversaryEnv::with_map(env, victim.clone(), t.clone(), m.clone())
                    .expect("checked above"),
            )
        });
        let policy = feint_agents::train_ppo_on(
            &format!("{}:{env_id}", map.attack()),
            &*factory,
            cfg.ppo.clone(),
            seed,
            cfg.total_steps,
            progress,
        )
        .map_err(|e| unsupported(e.to_string()))?;
        Ok(Self {
            policy,
            map,
            threat,
            total_steps: cfg.total_steps,
            rng: AttackRng::seed_from_u64(0),
        })
    }

    /// The same adversary in another threat model: its learned actions are realised in the
    /// new ball, not retrained for it.
    pub fn set_threat(&mut self, threat: ThreatModel) {
        self.threat = threat;
    }

    /// The adversary's policy (clean observation → action).
    pub fn policy(&self) -> &NetPolicy {
        &self.policy
    }

    /// The map from actions to shown observations.
    pub fn map(&self) -> &M {
        &self.map
    }

    /// The step budget it was trained with.
    pub fn total_steps(&self) -> u64 {
        self.total_steps
    }
}

impl<M: ActionMap> Adversary for LearnedAdversary<M> {
    fn name(&self) -> &str {
        self.map.attack()
    }
    fn threat_model(&self) -> &ThreatModel {
        &self.threat
    }
    fn reset(&mut self, seed: u64) {
        self.rng = AttackRng::seed_from_u64(seed);
    }
    fn perturb(&mut self, obs: &[f32], victim: &dyn Policy) -> Result<Perturbation, AttackError> {
        perturb_as_one_row(self, |a| &mut a.rng, obs, victim)
    }
    fn perturb_batch(
        &mut self,
        obs: &[f32],
        rngs: &mut [AttackRng],
        victim: &dyn Policy,
    ) -> Result<Vec<Perturbation>, AttackError> {
        let batch = rngs.len();
        if batch == 0 {
            return Ok(Vec::new());
        }
        if obs.len() != batch * self.policy.obs_dim() {
            return Err(AttackError::Unsupported {
                attack: self.map.attack().into(),
                detail: format!(
                    "the adversary was trained on {}-float observations but got {} floats for \
                     {batch} rows (victim `{}`); train it on this env",
                    self.policy.obs_dim(),
                    obs.len(),
                    victim.name()
                ),
            });
        }
        let DistBatch::Gaussian { mean, .. } = self.policy.forward(obs, batch).dist else {
            unreachable!("the adversary's action space is a box")
        };
        let shown = self.map.realise(obs, &mean, &self.threat, victim, rngs)?;
        Ok(shown
            .into_iter()
            .map(|obs| Perturbation {
                obs,
                attacked: true,
            })
            .collect())
    }
}
