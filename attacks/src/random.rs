//! The Random adversary: noise drawn uniformly from the ball (the paper's "Random" baseline).

use crate::{Adversary, AttackError, AttackRng, Norm, Perturbation, ThreatModel};
use feint_agents::Policy;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Uniform noise in the threat model's ball: uniform per element for ℓ∞; for ℓ2 a uniform
/// direction and radius `r·u^{1/n}` (uniform in volume). Then clamped to the valid range.
#[derive(Debug, Clone)]
pub struct Random {
    threat: ThreatModel,
    rng: ChaCha8Rng,
}

impl Random {
    /// A random adversary in `threat`.
    pub fn new(threat: ThreatModel) -> Self {
        Self {
            threat,
            rng: ChaCha8Rng::seed_from_u64(0),
        }
    }
}

impl Adversary for Random {
    fn name(&self) -> &str {
        "random"
    }
    fn threat_model(&self) -> &ThreatModel {
        &self.threat
    }
    fn reset(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }
    fn perturb(&mut self, obs: &[f32], _victim: &dyn Policy) -> Result<Perturbation, AttackError> {
        Ok(sample(&self.threat, obs, &mut self.rng))
    }
    fn perturb_batch(
        &mut self,
        obs: &[f32],
        rngs: &mut [AttackRng],
        _victim: &dyn Policy,
    ) -> Result<Vec<Perturbation>, AttackError> {
        let n = obs.len() / rngs.len().max(1);
        Ok(rngs
            .iter_mut()
            .enumerate()
            .map(|(i, rng)| sample(&self.threat, &obs[i * n..(i + 1) * n], rng))
            .collect())
    }
}

/// A uniform point of `threat`'s ball around `obs` (see [`Random`]).
fn sample(threat: &ThreatModel, obs: &[f32], rng: &mut impl Rng) -> Perturbation {
    let n = obs.len();
    let r = threat.radius(n);
    let scale = |i: usize| threat.scale.as_ref().map_or(1.0, |s| s[i]);
    let z: Vec<f32> = match threat.norm {
        Norm::Linf => (0..n).map(|_| rng.gen_range(-1.0f32..=1.0) * r).collect(),
        Norm::L2 => {
            let g: Vec<f32> = (0..n).map(|_| rng.sample(StandardNormal)).collect();
            let norm = g.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
            let u: f32 = rng.gen();
            let rad = r * u.powf(1.0 / n as f32);
            g.into_iter().map(|v| v / norm * rad).collect()
        }
    };
    let mut x: Vec<f32> = obs
        .iter()
        .zip(&z)
        .enumerate()
        .map(|(i, (o, d))| o + d * scale(i))
        .collect();
    threat.project(obs, &mut x);
    Perturbation {
        obs: x,
        attacked: true,
    }
}
