//! The [`Adversary`] trait and the "No noise" adversary.

use crate::{AttackError, ThreatModel};
use feint_agents::Policy;

/// What an adversary shows the victim at one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Perturbation {
    /// The perturbed observation (inside the threat model's ball).
    pub obs: Vec<f32>,
    /// Whether the adversary chose to attack this step (strategically-timed attacks may not).
    pub attacked: bool,
}

/// An attack on observations: data flows env → adversary → victim → env.
///
/// Contract: `perturb` returns an observation inside `threat_model()`'s ball around the clean
/// observation (property-tested for every adversary).
pub trait Adversary: Send {
    /// The attack's config/CLI name, e.g. `"random"`.
    fn name(&self) -> &str;
    /// The ball the adversary stays in.
    fn threat_model(&self) -> &ThreatModel;
    /// Starts an episode; randomised attacks reseed from `seed`.
    fn reset(&mut self, seed: u64) {
        let _ = seed;
    }
    /// The observation to show the victim instead of `obs`.
    ///
    /// # Errors
    /// When the victim lacks what the attack needs (a head, gradients).
    fn perturb(&mut self, obs: &[f32], victim: &dyn Policy) -> Result<Perturbation, AttackError>;
}

/// The "No noise" row: shows the clean observation.
#[derive(Debug, Clone)]
pub struct NoAttack {
    threat: ThreatModel,
}

impl NoAttack {
    /// A no-op adversary (its threat model is the ε = 0 ℓ∞ ball).
    pub fn new() -> Self {
        Self {
            threat: ThreatModel::new(crate::Norm::Linf, 0.0).expect("0 is a valid eps"),
        }
    }
}

impl Default for NoAttack {
    fn default() -> Self {
        Self::new()
    }
}

impl Adversary for NoAttack {
    fn name(&self) -> &str {
        "none"
    }
    fn threat_model(&self) -> &ThreatModel {
        &self.threat
    }
    fn perturb(&mut self, obs: &[f32], _victim: &dyn Policy) -> Result<Perturbation, AttackError> {
        Ok(Perturbation {
            obs: obs.to_vec(),
            attacked: false,
        })
    }
}
