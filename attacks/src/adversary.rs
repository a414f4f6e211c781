//! The [`Adversary`] trait and the "No noise" adversary.

use crate::{AttackError, ThreatModel};
use feint_agents::{DistBatch, Policy};
use rand::RngCore;
use rand_chacha::ChaCha8Rng;

/// The random generator of one evaluation slot: every random choice an adversary makes for a
/// row of [`Adversary::perturb_batch`] comes from that row's generator, so a result does not
/// depend on which other episodes share the batch.
pub type AttackRng = ChaCha8Rng;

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
/// Contract: `perturb` and `perturb_batch` return observations inside `threat_model()`'s ball
/// around the clean observations (property-tested for every adversary).
pub trait Adversary: Send {
    /// The attack's config/CLI name, e.g. `"random"`.
    fn name(&self) -> &str;
    /// The ball the adversary stays in.
    fn threat_model(&self) -> &ThreatModel;
    /// Reseeds the adversary's own generator (used by [`Adversary::perturb`]).
    fn reset(&mut self, seed: u64) {
        let _ = seed;
    }
    /// The observation to show the victim instead of `obs`, drawing any randomness from the
    /// adversary's own generator (see [`Adversary::reset`]).
    ///
    /// # Errors
    /// When the victim lacks what the attack needs (a head, gradients).
    fn perturb(&mut self, obs: &[f32], victim: &dyn Policy) -> Result<Perturbation, AttackError>;
    /// The action distribution a targeted attack pulls the victim toward at the clean
    /// observations `obs` (`batch` rows), for the evaluation's target gap
    /// ([`crate::TargetGap`]): π⁻'s output for the two-stage attacks, the proposed target for
    /// `two-stage-reachable` (which depends on the victim's clean output, hence `victim`).
    /// `None` (the default) for untargeted attacks.
    fn target(&self, obs: &[f32], batch: usize, victim: &dyn Policy) -> Option<DistBatch> {
        let _ = (obs, batch, victim);
        None
    }
    /// Perturbs `rngs.len()` observations at once (flat, row-major, `rngs.len() × obs_dim`),
    /// one per evaluation slot; row `i` draws its randomness from `rngs[i]` only.
    ///
    /// The default loops over rows: it reseeds the adversary with one `u64` drawn from the
    /// row's generator, then calls [`Adversary::perturb`]. Attacks that can share work across
    /// rows (one batched forward/backward per optimiser step) override it. An adversary with
    /// per-episode state other than its generator must override it too.
    ///
    /// # Errors
    /// As [`Adversary::perturb`].
    fn perturb_batch(
        &mut self,
        obs: &[f32],
        rngs: &mut [AttackRng],
        victim: &dyn Policy,
    ) -> Result<Vec<Perturbation>, AttackError> {
        let batch = rngs.len();
        let n = obs.len() / batch.max(1);
        let mut out = Vec::with_capacity(batch);
        for (i, rng) in rngs.iter_mut().enumerate() {
            self.reset(rng.next_u64());
            out.push(self.perturb(&obs[i * n..(i + 1) * n], victim)?);
        }
        Ok(out)
    }
}

/// [`Adversary::perturb`] for adversaries that override `perturb_batch`: the one observation
/// is a batch of one whose row stream is the adversary's own generator (`rng` picks it out),
/// so a single-observation run and row 0 of a batched run draw the same numbers.
///
/// # Errors
/// As the adversary's `perturb_batch`.
pub(crate) fn perturb_as_one_row<A: Adversary>(
    adv: &mut A,
    rng: fn(&mut A) -> &mut AttackRng,
    obs: &[f32],
    victim: &dyn Policy,
) -> Result<Perturbation, AttackError> {
    let mut own = rng(adv).clone();
    let mut out = adv.perturb_batch(obs, std::slice::from_mut(&mut own), victim)?;
    *rng(adv) = own;
    Ok(out.remove(0))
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
    fn perturb_batch(
        &mut self,
        obs: &[f32],
        rngs: &mut [AttackRng],
        _victim: &dyn Policy,
    ) -> Result<Vec<Perturbation>, AttackError> {
        let n = obs.len() / rngs.len().max(1);
        Ok(obs
            .chunks(n.max(1))
            .take(rngs.len())
            .map(|o| Perturbation {
                obs: o.to_vec(),
                attacked: false,
            })
            .collect())
    }
}
