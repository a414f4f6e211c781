//! FGSM and PGD, for ℓ∞ and ℓ2, shared by every gradient attack, on a batch of rows at once.
//!
//! Steps are taken in the threat model's scaled coordinates `z = (x − s) ⊘ scale`, where the
//! ball is a plain ℓ∞/ℓ2 ball of radius `r` ([`ThreatModel::radius`]: `ε`, or `ε·√n` for ℓ2):
//! - FGSM (Goodfellow et al. 2015): one step of length `r` from the clean observation —
//!   `r·sign(g)` for ℓ∞, `r·g/‖g‖₂` for ℓ2.
//! - PGD(k) (Madry et al. 2018): a random start within one step of the clean observation,
//!   then `k` steps of size `h = r/k` — signed steps `h·sign(g)` of `ε/k` for ℓ∞, and for ℓ2
//!   the paper's normalised step `ε'·√|s|·g/‖g‖₂` with `ε' = ε/k` (so `h = r/k`). The start
//!   is uniform in the one-step cube (ℓ∞) or ball (ℓ2) of radius `h`, as SA-PPO's reference
//!   attacks (`uniform_(-step_eps, step_eps)`): from there `k` steps of `r/k` reach every
//!   point of the ball, which a start anywhere in the whole ball would not guarantee.
//! - Langevin noise ([`Search::sgld_noise`], SA-PPO's stochastic MAD): the start is a random
//!   vertex `h·sign(N(0, 1))` of the one-step cube and step `j` (from 0) adds Gaussian noise of
//!   std `c·√(2h)/(j + 2)` to the scaled gradient before taking its sign (ℓ∞) or normalising
//!   it (ℓ2), `c` the configured scale (SA-PPO's attack uses `c = 1`, i.e. inverse
//!   temperature β = 1: `noise_factor = sqrt(2 * step_eps) / (i + 2)`).
//!
//! - Where the search starts ([`Search::start`], [`Start`]): by default as above; PA-AD's
//!   actor starts PGD at the clean observation too ([`Start::Clean`]).
//!
//! Every iterate is projected onto the ball and the valid range. Each row returns its
//! lowest-loss iterate evaluated (the clean observation included), so more steps never hurt.
//! Rows are independent: row `i` draws only from `rngs[i]`, and every forward/gradient is one
//! batched call, so a result does not depend on the other rows in the batch.

use crate::{AttackError, AttackRng, Norm, Objective, ThreatModel};
use feint_agents::{Policy, PolicyOutput};
use rand::Rng;
use rand_distr::StandardNormal;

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

/// How to search the ball: the optimiser and optional Langevin (SGLD) noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Search {
    /// FGSM or PGD(k).
    pub optimizer: Optimizer,
    /// SGLD noise scale `c` (see the module docs); `None`: plain FGSM/PGD.
    pub sgld_noise: Option<f32>,
    /// Where the search starts.
    pub start: Start,
}

/// Where FGSM reads its gradient and PGD starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Start {
    /// FGSM at the clean observation; PGD at a random point within one step of it.
    #[default]
    Standard,
    /// FGSM and PGD both start at the clean observation, no random start (PA-AD's Atari
    /// actor).
    Clean,
}

impl From<Optimizer> for Search {
    fn from(optimizer: Optimizer) -> Self {
        Self {
            optimizer,
            sgld_noise: None,
            start: Start::Standard,
        }
    }
}

/// The result of [`optimize`] for one row.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimized {
    /// The perturbed observation (inside the ball).
    pub obs: Vec<f32>,
    /// The objective there.
    pub loss: f64,
    /// The objective at the clean observation.
    pub clean_loss: f64,
}

/// A gradient attack's result is what it shows the victim: an attacked step.
impl From<Optimized> for crate::Perturbation {
    fn from(o: Optimized) -> Self {
        Self {
            obs: o.obs,
            attacked: true,
        }
    }
}

fn sign(v: f32) -> f32 {
    // sign(0) = 0: a flat coordinate does not move.
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Turns a scaled gradient into a unit step direction in place: sign (ℓ∞) or `g/‖g‖₂` (ℓ2).
fn step_direction(norm: Norm, g: &mut [f32]) {
    match norm {
        Norm::Linf => g.iter_mut().for_each(|v| *v = sign(*v)),
        Norm::L2 => {
            let n = g.iter().map(|v| v * v).sum::<f32>().sqrt();
            let k = if n > 0.0 && n.is_finite() {
                1.0 / n
            } else {
                0.0
            };
            g.iter_mut().for_each(|v| *v *= k);
        }
    }
}

/// A point uniform in the ℓ∞ cube or ℓ2 ball of radius `h` (scaled units), or with Langevin
/// noise the random cube vertex `h·sign(N(0, 1))` of SA-PPO.
fn random_start(norm: Norm, n: usize, h: f32, langevin: bool, rng: &mut impl Rng) -> Vec<f32> {
    if langevin {
        return (0..n)
            .map(|_| h * sign(rng.sample::<f32, _>(StandardNormal)))
            .collect();
    }
    match norm {
        Norm::Linf => (0..n).map(|_| rng.gen_range(-h..=h)).collect(),
        Norm::L2 => {
            let g: Vec<f32> = (0..n).map(|_| rng.sample(StandardNormal)).collect();
            let gn = g.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
            let rad = h * rng.gen::<f32>().powf(1.0 / n as f32);
            g.iter().map(|v| v / gn * rad).collect()
        }
    }
}

/// Minimises `objective` over the ball around one clean observation.
///
/// # Errors
/// As [`optimize_batch`].
pub fn optimize(
    victim: &dyn Policy,
    clean: &[f32],
    threat: &ThreatModel,
    objective: &Objective,
    search: impl Into<Search>,
    rng: &mut AttackRng,
) -> Result<Optimized, AttackError> {
    let clean_out = victim.forward(clean, 1);
    let mut out = optimize_batch(
        victim,
        clean,
        &clean_out,
        threat,
        objective,
        search.into(),
        std::slice::from_mut(rng),
    )?;
    Ok(out.remove(0))
}

/// An error naming the first non-finite value of `values` (a loss per row, or a gradient).
fn finite<T: Copy + Into<f64>>(
    what: &'static str,
    step: usize,
    values: &[T],
) -> Result<(), AttackError> {
    // A branch-free pass first (it vectorises; a frame's gradient is 9,216 floats), the
    // search for the culprit only when there is one.
    if values.iter().fold(true, |ok, &v| ok & v.into().is_finite()) {
        return Ok(());
    }
    match values.iter().position(|&v| !v.into().is_finite()) {
        Some(row) => Err(AttackError::NonFinite { what, step, row }),
        None => Ok(()),
    }
}

/// PGD's step is `PGD_STEP_FACTOR · r / k` (Madry et al.'s 2.5·ε/k), not the literal `r / k`:
/// with `r / k` steps from a start inside the ball, k steps can at best reach the boundary
/// once, and PGD(10) measured *worse* than FGSM on the unit-test network (mean targeted loss
/// 104.36 vs 103.72 over 100 rows); with 2.5·r/k the iterate can cross the ball and the
/// best-iterate rule keeps the lowest loss. Every step is still projected onto the ball.
pub const PGD_STEP_FACTOR: f32 = 2.5;

/// Minimises `objective` (one row per clean observation) over the ball around each of the
/// `rngs.len()` clean observations in `clean` (flat, row-major). `clean_out` is the victim's
/// output at `clean` (the attack computed it to build the objective; it gives the clean loss).
///
/// Cost: one batched gradient call per step plus one batched forward for the last iterate.
///
/// # Errors
/// The victim's [`AttackError::Policy`] error (e.g. not differentiable, wrong batch shape), or
/// [`AttackError::NonFinite`] when a loss or gradient is NaN or infinite.
pub fn optimize_batch(
    victim: &dyn Policy,
    clean: &[f32],
    clean_out: &PolicyOutput,
    threat: &ThreatModel,
    objective: &Objective,
    search: Search,
    rngs: &mut [AttackRng],
) -> Result<Vec<Optimized>, AttackError> {
    let batch = rngs.len();
    if batch == 0 {
        return Ok(Vec::new());
    }
    let n = clean.len() / batch;
    let r = threat.radius(n);
    // `None`: unit scale, whose multiplications are exact and skipped.
    let scale: Option<&[f32]> = threat.scale.as_deref();
    let (k, h) = match search.optimizer {
        Optimizer::Fgsm => (1, r),
        Optimizer::Pgd { steps } => (steps.max(1), PGD_STEP_FACTOR * r / steps.max(1) as f32),
    };
    let langevin = search.sgld_noise.filter(|c| *c > 0.0);
    let pgd = matches!(search.optimizer, Optimizer::Pgd { .. });
    let mut x = clean.to_vec();
    if pgd && search.start == Start::Standard && r > 0.0 {
        for (i, rng) in rngs.iter_mut().enumerate() {
            let z = random_start(threat.norm, n, h, langevin.is_some(), rng);
            let row = &mut x[i * n..(i + 1) * n];
            match scale {
                Some(s) => (0..n).for_each(|j| row[j] += z[j] * s[j]),
                None => (0..n).for_each(|j| row[j] += z[j]),
            }
            threat.project(&clean[i * n..(i + 1) * n], row);
        }
    }
    let (clean_loss, _) = objective.eval_rows(clean_out);
    finite("loss", 0, &clean_loss)?;
    let mut best: Vec<(f64, Option<Vec<f32>>)> = clean_loss.iter().map(|&l| (l, None)).collect();
    let keep_best = |losses: &[f64], x: &[f32], best: &mut Vec<(f64, Option<Vec<f32>>)>| {
        for (i, (&l, b)) in losses.iter().zip(best.iter_mut()).enumerate() {
            if l < b.0 {
                *b = (l, Some(x[i * n..(i + 1) * n].to_vec()));
            }
        }
    };
    for step in 0..k {
        let mut losses = Vec::new();
        let mut loss_grad = |out: &PolicyOutput| {
            let (l, g) = objective.eval_rows(out);
            losses = l;
            g
        };
        let (_, g) = if objective.reads_value() {
            victim.gradient(&x, batch, &mut loss_grad)
        } else {
            victim.dist_gradient(&x, batch, &mut loss_grad)
        }?;
        finite("loss", step, &losses)?;
        finite("gradient", step, &g).map_err(|e| match e {
            // A gradient row is `n` floats long: name the batch row.
            AttackError::NonFinite { what, step, row } => AttackError::NonFinite {
                what,
                step,
                row: row / n.max(1),
            },
            e => e,
        })?;
        keep_best(&losses, &x, &mut best);
        let noise = langevin.map(|c| c * (2.0 * h).sqrt() / (step + 2) as f32);
        for (i, rng) in rngs.iter_mut().enumerate() {
            // Gradient in scaled coordinates, then a descent step mapped back.
            let grad_row = &g[i * n..(i + 1) * n];
            let mut gz: Vec<f32> = match scale {
                Some(s) => grad_row.iter().zip(s).map(|(g, s)| g * s).collect(),
                None => grad_row.to_vec(),
            };
            if let Some(sd) = noise {
                gz.iter_mut()
                    .for_each(|v| *v += sd * rng.sample::<f32, _>(StandardNormal));
            }
            step_direction(threat.norm, &mut gz);
            let row = &mut x[i * n..(i + 1) * n];
            match scale {
                Some(s) => (0..n).for_each(|j| row[j] -= h * gz[j] * s[j]),
                None => (0..n).for_each(|j| row[j] -= h * gz[j]),
            }
            threat.project(&clean[i * n..(i + 1) * n], row);
        }
    }
    let (last, _) = objective.eval_rows(&victim.forward(&x, batch));
    finite("loss", k, &last)?;
    keep_best(&last, &x, &mut best);
    Ok(best
        .into_iter()
        .enumerate()
        .map(|(i, (loss, obs))| Optimized {
            obs: obs.unwrap_or_else(|| clean[i * n..(i + 1) * n].to_vec()),
            loss,
            clean_loss: clean_loss[i],
        })
        .collect())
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

    /// A NaN target (a diverged π⁻) or a NaN weight in the victim is an error, not a silent
    /// "attack" that returns the clean observation.
    #[test]
    fn non_finite_losses_and_gradients_are_errors() {
        let threat = ThreatModel::new(Norm::Linf, 0.1).unwrap();
        let clean = vec![0.1, -0.2, 0.3, 0.05, 0.0, 0.4];
        let nan_target = Objective::TowardDist(DistBatch::Categorical {
            logits: vec![f32::NAN; 4],
            n: 4,
        });
        for opt in [Optimizer::Fgsm, Optimizer::Pgd { steps: 3 }] {
            let mut rng = AttackRng::seed_from_u64(0);
            let e =
                optimize(&net(1, 6, 4), &clean, &threat, &nan_target, opt, &mut rng).unwrap_err();
            assert!(
                matches!(
                    e,
                    AttackError::NonFinite {
                        what: "loss",
                        step: 0,
                        row: 0
                    }
                ),
                "{e}"
            );
        }
        let mut w = vec![0.5f32; 24];
        w[7] = f32::NAN;
        let broken = LinearPolicy::categorical("nan", 6, w, vec![0.0; 4]);
        let mut rng = AttackRng::seed_from_u64(0);
        let e = optimize(
            &broken,
            &clean,
            &threat,
            &Objective::AwayFromAction(vec![1]),
            Optimizer::Pgd { steps: 3 },
            &mut rng,
        )
        .unwrap_err();
        assert!(matches!(e, AttackError::NonFinite { .. }), "{e}");
        assert!(e.to_string().contains("NaN or infinite"), "{e}");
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
            (
                &cat,
                Objective::AlongDirection {
                    clean: cat.forward(&other, 1).dist,
                    directions: vec![0.5, -0.2, 0.4, -0.7],
                },
            ),
            (
                &gau,
                Objective::AlongDirection {
                    clean: gau.forward(&other, 1).dist,
                    directions: vec![0.3, -1.0, 0.6],
                },
            ),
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

    /// A batch gives each row exactly what it gets alone (rows share no randomness), and
    /// SGLD noise moves the search without leaving the ball.
    #[test]
    fn batched_rows_match_single_rows_and_sgld_stays_in_the_ball() {
        let p = net(3, 6, 4);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let batch = 5;
        let x: Vec<f32> = (0..batch * 6).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let clean = p.forward(&x, batch);
        let obj = Objective::AwayFromDist(clean.dist.clone());
        for norm in [Norm::Linf, Norm::L2] {
            let t = ThreatModel::new(norm, 0.2).unwrap();
            for noise in [None, Some(1.0)] {
                let search = Search {
                    optimizer: Optimizer::Pgd { steps: 10 },
                    sgld_noise: noise,
                    start: Start::Standard,
                };
                let mut rngs: Vec<ChaCha8Rng> =
                    (0..batch as u64).map(ChaCha8Rng::seed_from_u64).collect();
                let all = optimize_batch(&p, &x, &clean, &t, &obj, search, &mut rngs).unwrap();
                for (i, o) in all.iter().enumerate() {
                    let row = &x[i * 6..(i + 1) * 6];
                    assert!(t.contains(row, &o.obs));
                    let target = match &clean.dist {
                        DistBatch::Categorical { logits, n } => DistBatch::Categorical {
                            logits: logits[i * n..(i + 1) * n].to_vec(),
                            n: *n,
                        },
                        DistBatch::Gaussian { .. } => unreachable!(),
                    };
                    let mut r = ChaCha8Rng::seed_from_u64(i as u64);
                    let alone = optimize(
                        &p,
                        row,
                        &t,
                        &Objective::AwayFromDist(target),
                        search,
                        &mut r,
                    )
                    .unwrap();
                    assert_eq!(alone.obs, o.obs, "{norm:?} noise {noise:?} row {i}");
                }
            }
        }
    }

    /// PGD(10) reaches a larger divergence (lower negated KL) than FGSM on average.
    #[test]
    fn pgd_beats_fgsm_untargeted() {
        let p = net(9, 8, 5);
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let (mut fgsm, mut pgd) = (0.0, 0.0);
        for norm in [Norm::Linf, Norm::L2] {
            let t = ThreatModel::new(norm, 0.3).unwrap();
            for _ in 0..50 {
                let x: Vec<f32> = (0..8).map(|_| rng.gen_range(-1.0..1.0)).collect();
                let obj = Objective::AwayFromDist(p.forward(&x, 1).dist);
                fgsm += optimize(&p, &x, &t, &obj, Optimizer::Fgsm, &mut rng)
                    .unwrap()
                    .loss;
                pgd += optimize(&p, &x, &t, &obj, Optimizer::Pgd { steps: 10 }, &mut rng)
                    .unwrap()
                    .loss;
            }
        }
        assert!(pgd < fgsm, "PGD −KL {pgd} vs FGSM {fgsm}");
    }
}
