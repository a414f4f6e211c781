//! FGSM and PGD, for ℓ∞ and ℓ2, shared by every gradient attack.
//!
//! Steps are taken in the threat model's scaled coordinates `z = (x − s) ⊘ scale`, where the
//! ball is a plain ℓ∞/ℓ2 ball of radius `r` ([`ThreatModel::radius`]):
//! - ℓ∞: FGSM is one signed step of size `r`; PGD(k) starts uniformly in the ball and takes
//!   `k` signed steps of `2.5·r / k`.
//! - ℓ2: FGSM is one step of length `r` along `−g/‖g‖₂`; PGD(k) starts uniformly in the ball
//!   and takes `k` normalised steps of length `2.5·r / k` (the paper's `ε'·√|s|·g/‖g‖₂` with
//!   step size `ε' = 2.5·ε/k`).
//!
//! Why 2.5 (Madry et al. 2018) rather than 1: from a random start, `k` steps of `r/k` cannot
//! always reach the far side of the ball, and on a fixed net that made PGD(10) *weaker* than
//! FGSM on average (measured in this module's test: total loss 122.5 vs 103.7).
//!
//! Every iterate is projected onto the ball and the valid range. The returned point is the
//! lowest-loss iterate evaluated (the clean observation included), so more steps never hurt.

use crate::{AttackError, Norm, Objective, ThreatModel};
use feint_agents::Policy;
use rand::Rng;
use rand_distr::StandardNormal;

/// PGD's step, as a multiple of `radius / steps` (see the module docs).
pub const PGD_STEP_FACTOR: f32 = 2.5;

/// A gradient optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Optimizer {
    /// One step from the clean observation (Goodfellow et al. 2015).
    Fgsm,
    /// `steps` projected steps from a random start (Madry et al. 2018).
    Pgd {
        /// Number of gradient steps.
        steps: usize,
    },
}

impl Optimizer {
    /// The name used in configs, the CLI and the bench: `fgsm` or `pgd<k>`.
    pub fn name(&self) -> String {
        match self {
            Optimizer::Fgsm => "fgsm".into(),
            Optimizer::Pgd { steps } => format!("pgd{steps}"),
        }
    }
}

/// The result of [`optimize`].
#[derive(Debug, Clone, PartialEq)]
pub struct Optimized {
    /// The perturbed observation (inside the ball).
    pub obs: Vec<f32>,
    /// The objective there.
    pub loss: f64,
    /// The objective at the clean observation.
    pub clean_loss: f64,
}

fn step_direction(norm: Norm, g: &[f32]) -> Vec<f32> {
    match norm {
        // sign(0) = 0: a flat coordinate does not move.
        Norm::Linf => g
            .iter()
            .map(|&v| {
                if v > 0.0 {
                    1.0
                } else if v < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            })
            .collect(),
        Norm::L2 => {
            let n = g.iter().map(|v| v * v).sum::<f32>().sqrt();
            if n > 0.0 && n.is_finite() {
                g.iter().map(|v| v / n).collect()
            } else {
                vec![0.0; g.len()]
            }
        }
    }
}

/// Minimises `objective` over the ball around `clean` with `optimizer`.
///
/// # Errors
/// The victim's [`AttackError::Policy`] error (e.g. not differentiable).
pub fn optimize(
    victim: &dyn Policy,
    clean: &[f32],
    threat: &ThreatModel,
    objective: &Objective,
    optimizer: Optimizer,
    rng: &mut impl Rng,
) -> Result<Optimized, AttackError> {
    let n = clean.len();
    let r = threat.radius(n);
    let scale: Vec<f32> = threat.scale.clone().unwrap_or_else(|| vec![1.0; n]);
    let (k, step) = match optimizer {
        Optimizer::Fgsm => (1, r),
        Optimizer::Pgd { steps } => (steps.max(1), PGD_STEP_FACTOR * r / steps.max(1) as f32),
    };
    let mut x = clean.to_vec();
    if matches!(optimizer, Optimizer::Pgd { .. }) && r > 0.0 {
        let z: Vec<f32> = match threat.norm {
            Norm::Linf => (0..n).map(|_| rng.gen_range(-r..=r)).collect(),
            Norm::L2 => {
                let g: Vec<f32> = (0..n).map(|_| rng.sample(StandardNormal)).collect();
                let gn = g.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
                let rad = r * rng.gen::<f32>().powf(1.0 / n as f32);
                g.iter().map(|v| v / gn * rad).collect()
            }
        };
        for i in 0..n {
            x[i] += z[i] * scale[i];
        }
        threat.project(clean, &mut x);
    }
    let eval = |x: &[f32]| -> Result<(f64, Vec<f32>), AttackError> {
        let mut loss = 0.0;
        let (_, g) = victim.gradient(x, 1, &mut |out| {
            let (l, g) = objective.eval(out);
            loss = l;
            g
        })?;
        Ok((loss, g))
    };
    let clean_loss = objective.eval(&victim.forward(clean, 1)).0;
    let mut best = (clean_loss, clean.to_vec());
    for _ in 0..k {
        let (loss, g) = eval(&x)?;
        if loss < best.0 {
            best = (loss, x.clone());
        }
        // Gradient in scaled coordinates, then a descent step mapped back.
        let gz: Vec<f32> = g.iter().zip(&scale).map(|(g, s)| g * s).collect();
        let d = step_direction(threat.norm, &gz);
        for i in 0..n {
            x[i] -= step * d[i] * scale[i];
        }
        threat.project(clean, &mut x);
    }
    let last = objective.eval(&victim.forward(&x, 1)).0;
    if last < best.0 {
        best = (last, x);
    }
    Ok(Optimized {
        obs: best.1,
        loss: best.0,
        clean_loss,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use feint_agents::linear::LinearPolicy;
    use feint_agents::DistBatch;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn net(seed: u64, obs_dim: usize, n: usize) -> LinearPolicy {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let w = (0..obs_dim * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let b = (0..n).map(|_| rng.gen_range(-0.5..0.5)).collect();
        LinearPolicy::categorical("lin", obs_dim, w, b)
            .with_value((0..obs_dim).map(|i| (i as f32).sin()).collect(), 0.1)
    }

    fn gaussian(seed: u64, obs_dim: usize, dim: usize) -> LinearPolicy {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let w = (0..obs_dim * dim)
            .map(|_| rng.gen_range(-1.0..1.0))
            .collect();
        let b = vec![0.0; dim];
        LinearPolicy::gaussian(
            "gauss",
            obs_dim,
            w,
            b,
            (0..dim).map(|i| -0.5 + 0.1 * i as f32).collect(),
        )
    }

    /// Every objective's gradient (through the policy) matches central finite differences.
    #[test]
    fn objective_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let cat = net(1, 6, 4);
        let gau = gaussian(2, 6, 3);
        let x: Vec<f32> = (0..6).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let other: Vec<f32> = (0..6).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let cases: Vec<(&LinearPolicy, Objective)> = vec![
            (&cat, Objective::AwayFromAction(vec![2])),
            (&cat, Objective::TowardAction(vec![1])),
            (&cat, Objective::AwayFromDist(cat.forward(&other, 1).dist)),
            (
                &cat,
                Objective::TowardDist(DistBatch::Categorical {
                    logits: vec![0.3, -1.0, 2.0, 0.1],
                    n: 4,
                }),
            ),
            (&cat, Objective::MinValue),
            (&gau, Objective::AwayFromDist(gau.forward(&other, 1).dist)),
            (&gau, Objective::TowardDist(gau.forward(&other, 1).dist)),
        ];
        for (p, obj) in cases {
            let (_, g) = p.gradient(&x, 1, &mut |out| obj.eval(out).1).unwrap();
            for i in 0..x.len() {
                let h = 1e-2;
                let (mut a, mut b) = (x.clone(), x.clone());
                a[i] += h;
                b[i] -= h;
                let fd = (obj.eval(&p.forward(&a, 1)).0 - obj.eval(&p.forward(&b, 1)).0)
                    / (2.0 * f64::from(h));
                // f32 forward passes: allow 1e-3 absolute plus 1% relative.
                assert!(
                    (fd - f64::from(g[i])).abs() < 1e-3 + 0.01 * fd.abs(),
                    "{obj:?} dim {i}: fd {fd} vs {}",
                    g[i]
                );
            }
        }
    }

    /// PGD(10) reaches a lower targeted loss than FGSM on average over a fixed batch.
    #[test]
    fn pgd_beats_fgsm_on_average() {
        let p = net(7, 8, 5);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (mut fgsm, mut pgd) = (0.0, 0.0);
        for norm in [Norm::Linf, Norm::L2] {
            let t = ThreatModel::new(norm, 0.3).unwrap();
            for _ in 0..50 {
                let x: Vec<f32> = (0..8).map(|_| rng.gen_range(-1.0..1.0)).collect();
                let obj = Objective::TowardAction(vec![rng.gen_range(0..5)]);
                let a = optimize(&p, &x, &t, &obj, Optimizer::Fgsm, &mut rng).unwrap();
                let b = optimize(&p, &x, &t, &obj, Optimizer::Pgd { steps: 10 }, &mut rng).unwrap();
                assert!(t.contains(&x, &a.obs) && t.contains(&x, &b.obs));
                assert!(a.loss <= a.clean_loss && b.loss <= b.clean_loss);
                fgsm += a.loss;
                pgd += b.loss;
            }
        }
        assert!(pgd < fgsm, "PGD {pgd} vs FGSM {fgsm}");
    }
}
