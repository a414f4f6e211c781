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
use crate::gradient_attack::checked_forward;
use crate::{
    optimize_batch, Adversary, AttackError, AttackRng, Objective, Perturbation, Search, ThreatModel,
};
use feint_agents::{DistBatch, EnvFactory, NetPolicy, Policy, PolicyOutput};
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

    /// The action distribution the shown observations pull the victim toward, for the
    /// evaluation's target gap ([`crate::TargetGap`]), given the adversary's actions and the
    /// victim's clean output at the same rows. `None` (the default) for maps without a
    /// target distribution (`optimal` perturbs directly; PA-AD's director gives a direction).
    fn target(&self, actions: &[f32], clean: &DistBatch, victim: &dyn Policy) -> Option<DistBatch> {
        let _ = (actions, clean, victim);
        None
    }
}

/// [`ActionMap::realise`] for maps that run the shared FGSM/PGD: the victim's clean output at
/// `clean`, the objective `objective` builds from it, and `search` over the ball, one batched
/// call per step.
///
/// # Errors
/// As [`optimize_batch`], and whatever `objective` reports.
pub(crate) fn realise_by_gradient(
    clean: &[f32],
    threat: &ThreatModel,
    victim: &dyn Policy,
    rngs: &mut [AttackRng],
    search: Search,
    objective: impl FnOnce(&PolicyOutput) -> Result<Objective, AttackError>,
) -> Result<Vec<Vec<f32>>, AttackError> {
    let clean_out = checked_forward(victim, clean, rngs.len())?;
    let objective = objective(&clean_out)?;
    let out = optimize_batch(victim, clean, &clean_out, threat, &objective, search, rngs)?;
    Ok(out.into_iter().map(|o| o.obs).collect())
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
        Ok(Self::from_policy(policy, map, threat, cfg.total_steps))
    }

    /// The adversary with an already trained `policy` (loaded from a saved artifact,
    /// [`crate::TrainedAttack::load`]), trained for `total_steps`.
    pub(crate) fn from_policy(
        policy: NetPolicy,
        map: M,
        threat: ThreatModel,
        total_steps: u64,
    ) -> Self {
        Self {
            policy,
            map,
            threat,
            total_steps,
            rng: AttackRng::seed_from_u64(0),
        }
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

    /// The adversary's deterministic (mean) actions at `batch` clean rows `obs`.
    fn actions(&self, obs: &[f32], batch: usize) -> Vec<f32> {
        let DistBatch::Gaussian { mean, .. } = self.policy.forward(obs, batch).dist else {
            unreachable!("the adversary's action space is a box")
        };
        mean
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
    fn target(&self, obs: &[f32], batch: usize, victim: &dyn Policy) -> Option<DistBatch> {
        // A wrong observation size is reported by `perturb_batch`, which runs first.
        if obs.len() != batch * self.policy.obs_dim() || obs.len() != batch * victim.obs_dim() {
            return None;
        }
        let clean = victim.forward(obs, batch).dist;
        self.map.target(&self.actions(obs, batch), &clean, victim)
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
        let mean = self.actions(obs, batch);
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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::{Norm, Optimizer, PaAdActor, ReachableTarget, Squash};
    use feint_agents::linear::LinearPolicy;
    use proptest::prelude::*;
    use rand::Rng;

    /// A random linear victim on 5-float observations: Gaussian over `out` dims or
    /// categorical over `out` actions.
    pub(crate) fn linear_victim(seed: u64, gaussian: bool, out: usize) -> LinearPolicy {
        let mut rng = AttackRng::seed_from_u64(seed);
        let obs = 5;
        let w = (0..obs * out).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let b = (0..out).map(|_| rng.gen_range(-0.5..0.5)).collect();
        if gaussian {
            LinearPolicy::gaussian("g", obs, w, b, vec![-0.5; out])
        } else {
            LinearPolicy::categorical("c", obs, w, b)
        }
    }

    /// `map`'s observations for `rows` rows of `clean`, row `i` drawing from generator `i`,
    /// with actions of the map's action length taken from `pool`.
    fn realise_rows<M: ActionMap>(
        map: &M,
        clean: &[f32],
        pool: &[f32],
        threat: &ThreatModel,
        v: &LinearPolicy,
        first_seed: u64,
    ) -> Vec<Vec<f32>> {
        let rows = clean.len() / 5;
        let m = map.action_space(5, v).unwrap().len();
        let mut rngs: Vec<AttackRng> = (0..rows as u64)
            .map(|i| AttackRng::seed_from_u64(first_seed + i))
            .collect();
        map.realise(clean, &pool[..rows * m], threat, v, &mut rngs)
            .unwrap()
    }

    /// Every map, on a batch of rows, gives each row exactly what it gets alone with its own
    /// generator (Gaussian and categorical victims, FGSM and PGD, ℓ∞ and ℓ2).
    fn batched_rows_equal_rows_alone<M: ActionMap>(map: M, seed: u64) {
        let mut rng = AttackRng::seed_from_u64(seed);
        for gaussian in [true, false] {
            let v = linear_victim(seed, gaussian, 3);
            let m = map.action_space(5, &v).unwrap().len();
            for norm in [Norm::Linf, Norm::L2] {
                let threat = ThreatModel::new(norm, 0.3).unwrap();
                let rows = 6;
                let clean: Vec<f32> = (0..rows * 5).map(|_| rng.gen_range(-1.0..1.0)).collect();
                let pool: Vec<f32> = (0..rows * m).map(|_| rng.gen_range(-3.0..3.0)).collect();
                let all = realise_rows(&map, &clean, &pool, &threat, &v, 0);
                for (i, shown) in all.iter().enumerate() {
                    let alone = realise_rows(
                        &map,
                        &clean[i * 5..(i + 1) * 5],
                        &pool[i * m..(i + 1) * m],
                        &threat,
                        &v,
                        i as u64,
                    );
                    assert_eq!(
                        &alone[0],
                        shown,
                        "{} gaussian {gaussian} row {i}",
                        map.attack()
                    );
                }
            }
        }
    }

    #[test]
    fn every_map_attacks_batched_rows_as_rows_alone() {
        batched_rows_equal_rows_alone(Squash, 1);
        for optimizer in [Optimizer::Fgsm, Optimizer::Pgd { steps: 5 }] {
            batched_rows_equal_rows_alone(PaAdActor { optimizer }, 2);
            batched_rows_equal_rows_alone(ReachableTarget { optimizer }, 3);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Whatever action the adversary takes, every map's observation is inside the ball
        /// (and the clamp), for two rows at once, ℓ∞ and ℓ2, scaled or not.
        #[test]
        fn every_map_stays_in_its_ball(
            obs in prop::collection::vec(0.0f32..1.0, 10),
            pool in prop::collection::vec(-5.0f32..5.0, 10),
            eps in 0.0f32..1.5,
            l2 in any::<bool>(),
            pgd in any::<bool>(),
            clamp in any::<bool>(),
            scaled in any::<bool>(),
            gaussian in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let v = linear_victim(seed % 7, gaussian, 3);
            let mut t = ThreatModel::new(if l2 { Norm::L2 } else { Norm::Linf }, eps).unwrap();
            if clamp { t = t.with_clamp(0.0, 1.0); }
            if scaled { t = t.with_scale(vec![0.5, 1.0, 2.0, 0.1, 1.5]).unwrap(); }
            let optimizer = if pgd { Optimizer::Pgd { steps: 3 } } else { Optimizer::Fgsm };
            let seed = seed % (u64::MAX / 2);
            let shown = [
                realise_rows(&Squash, &obs, &pool, &t, &v, seed),
                realise_rows(&PaAdActor { optimizer }, &obs, &pool, &t, &v, seed),
                realise_rows(&ReachableTarget { optimizer }, &obs, &pool, &t, &v, seed),
            ];
            for (k, out) in shown.iter().enumerate() {
                prop_assert_eq!(out.len(), 2);
                for (i, x) in out.iter().enumerate() {
                    let c = &obs[i * 5..(i + 1) * 5];
                    prop_assert!(t.contains(c, x), "map {}: {:?}: d = {}", k, t, t.distance(c, x));
                }
            }
        }
    }
}
