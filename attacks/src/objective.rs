//! The attacks' objectives, each a loss to *minimise* over the perturbed observation, with its
//! exact gradient with respect to the policy's outputs (the victim back-propagates the rest).
//!
//! Untargeted objectives (MAD) are maximised, so they appear here negated.

use feint_agents::{DistBatch, OutputGrad, PolicyOutput};

/// What an attack optimises at one step (batch rows are independent).
#[derive(Debug, Clone, PartialEq)]
pub enum Objective {
    /// Deterministic MAD (Huang et al. 2017): maximise `−log π(aᵢ|ŝ)` for the clean greedy
    /// actions `aᵢ`; loss `log π(aᵢ|ŝ)`. Categorical policies only.
    AwayFromAction(Vec<usize>),
    /// Stochastic MAD (Zhang et al. 2020): maximise `KL(π(·|s) ‖ π(·|ŝ))` for the clean
    /// distributions; for Gaussians the σ-scaled mean distance `Σ ((μ̂ − μ)/σ̄)²` with
    /// `σ̄ = σ / mean(σ)` the clean std normalised by its mean over action dims, exactly as
    /// SA-PPO's reference attack (`agent.py`, "normalize stdev, avoid numerical issue"); the
    /// normalisation only rescales the loss, which sets the size of its gradient relative to
    /// the Langevin noise of [`crate::Search::sgld_noise`].
    AwayFromDist(DistBatch),
    /// Targeted toward actions (Critic on a Q head: the clean state's argmin-Q action):
    /// minimise `−log π(aᵢ|ŝ)`.
    TowardAction(Vec<usize>),
    /// Two-stage (this paper): minimise `KL(π(·|ŝ) ‖ π⁻(·|s)) + H(π(·|ŝ))`, which is the
    /// cross-entropy `−E_{a∼π(·|ŝ)} log π⁻(a|s)`.
    TowardDist(DistBatch),
    /// Critic on a value head (Pattanaik et al. 2018): minimise `V(ŝ)`.
    MinValue,
    /// PA-AD's actor (Sun et al. 2022): move the victim's policy along the director's
    /// directions. With `Δ = f(ŝ) − f(s)`, `f` the Gaussian mean or, for categorical policies,
    /// the softmax of the logits (action probabilities for actor-critics, `softmax(Q)` for
    /// DQN, whose logits are its Q values), maximise `cos(Δ, dᵢ) + ‖Δ‖₂`: loss
    /// `−(cos(Δ, dᵢ) + ‖Δ‖₂)` per row (see [`direction_loss`]).
    AlongDirection {
        /// The victim's distributions at the clean observations (`f(s)`, held constant).
        clean: DistBatch,
        /// The directions, flat, one row of `f`'s length per clean observation.
        directions: Vec<f32>,
    },
}

/// Below this `‖Δ‖` the PA-AD loss treats `Δ` as zero (see [`direction_loss`]).
pub const DIRECTION_TINY: f64 = 1e-12;

/// PA-AD's actor loss for one row, `L(Δ) = −(cos(Δ, d) + ‖Δ‖₂)`, and `∂L/∂Δ`.
///
/// `∂L/∂Δ = −((d̂ − cos·Δ̂)/‖Δ‖ + Δ̂)`. At `Δ = 0` (`‖Δ‖ <` [`DIRECTION_TINY`]) the cosine
/// is undefined: the loss is taken as 0 and the "gradient" as `−d̂`, the direction the
/// cosine term's gradient takes as `Δ → 0` along `d` (up to a positive factor, which the
/// signed or normalised FGSM/PGD steps ignore). A zero `d` leaves only the norm term. The
/// scale of `d` never matters: the cosine is scale-invariant.
pub fn direction_loss(delta: &[f64], d: &[f64]) -> (f64, Vec<f64>) {
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let n = dot(delta, delta).sqrt();
    let nd = dot(d, d).sqrt();
    if n < DIRECTION_TINY {
        let g = if nd > 0.0 {
            d.iter().map(|v| -v / nd).collect()
        } else {
            vec![0.0; d.len()]
        };
        return (0.0, g);
    }
    let cos = if nd > 0.0 {
        dot(delta, d) / (n * nd)
    } else {
        0.0
    };
    let g = delta
        .iter()
        .zip(d)
        .map(|(&u, &v)| {
            let dhat = if nd > 0.0 { v / nd } else { 0.0 };
            let uhat = u / n;
            -((dhat - cos * uhat) / n + uhat)
        })
        .collect();
    (-(cos + n), g)
}

fn log_softmax(z: &[f32]) -> Vec<f64> {
    let m = z.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let lse = m + z.iter().map(|&v| (v as f64 - m).exp()).sum::<f64>().ln();
    z.iter().map(|&v| v as f64 - lse).collect()
}

impl Objective {
    /// Whether the loss reads the value head; the others are losses of the action
    /// distribution alone, which [`Policy::dist_gradient`] computes without the critic.
    ///
    /// [`Policy::dist_gradient`]: feint_agents::Policy::dist_gradient
    pub fn reads_value(&self) -> bool {
        matches!(self, Objective::MinValue)
    }

    /// The loss (summed over rows) at `out` and its gradient with respect to `out`.
    ///
    /// # Panics
    /// As [`Objective::eval_rows`].
    pub fn eval(&self, out: &PolicyOutput) -> (f64, OutputGrad) {
        let (rows, grad) = self.eval_rows(out);
        (rows.iter().sum(), grad)
    }

    /// The loss of every row at `out` and the gradient of their sum with respect to `out`.
    ///
    /// # Panics
    /// On a categorical objective for a Gaussian policy or vice versa, or a missing value head
    /// (the adversaries check these before they optimise).
    pub fn eval_rows(&self, out: &PolicyOutput) -> (Vec<f64>, OutputGrad) {
        let mut loss = vec![0.0f64; out.dist.batch()];
        let mut grad = OutputGrad::default();
        match (self, &out.dist) {
            (
                Objective::AwayFromAction(a) | Objective::TowardAction(a),
                DistBatch::Categorical { logits, n },
            ) => {
                // L = ±log p_a; ∂(log p_a)/∂z = onehot(a) − p.
                let sign = if matches!(self, Objective::AwayFromAction(_)) {
                    1.0
                } else {
                    -1.0
                };
                let mut g = vec![0.0f32; logits.len()];
                for (i, &ai) in a.iter().enumerate() {
                    let lp = log_softmax(&logits[i * n..(i + 1) * n]);
                    loss[i] += sign * lp[ai];
                    for j in 0..*n {
                        let d = f64::from(u8::from(j == ai)) - lp[j].exp();
                        g[i * n + j] = (sign * d) as f32;
                    }
                }
                grad.dist = Some(DistBatch::Categorical { logits: g, n: *n });
            }
            (
                Objective::AwayFromDist(DistBatch::Categorical { logits: clean, .. }),
                DistBatch::Categorical { logits, n },
            ) => {
                // L = −KL(pc ‖ p) = Σ pc log p + const; ∂/∂z = pc − p.
                let mut g = vec![0.0f32; logits.len()];
                for i in 0..logits.len() / n {
                    let lc = log_softmax(&clean[i * n..(i + 1) * n]);
                    let lp = log_softmax(&logits[i * n..(i + 1) * n]);
                    for j in 0..*n {
                        let pc = lc[j].exp();
                        loss[i] -= pc * (lc[j] - lp[j]);
                        g[i * n + j] = (pc - lp[j].exp()) as f32;
                    }
                }
                grad.dist = Some(DistBatch::Categorical { logits: g, n: *n });
            }
            (
                Objective::AwayFromDist(DistBatch::Gaussian {
                    mean: clean,
                    log_std: cls,
                    ..
                }),
                DistBatch::Gaussian { mean, log_std, dim },
            ) => {
                // L = −Σ ((μ̂ − μ)/σ̄)² with σ̄ = σ/mean(σ) of the clean row;
                // ∂L/∂μ̂ = −2(μ̂ − μ)/σ̄².
                let mut g = vec![0.0f32; mean.len()];
                for (i, row) in cls.chunks(*dim).enumerate() {
                    let m = row.iter().map(|&l| f64::from(l).exp()).sum::<f64>() / *dim as f64;
                    for k in i * dim..(i + 1) * dim {
                        let sd = f64::from(cls[k]).exp() / m;
                        let var = sd * sd;
                        let d = f64::from(mean[k] - clean[k]);
                        loss[i] -= d * d / var;
                        g[k] = (-2.0 * d / var) as f32;
                    }
                }
                grad.dist = Some(DistBatch::Gaussian {
                    mean: g,
                    log_std: vec![0.0; log_std.len()],
                    dim: *dim,
                });
            }
            (
                Objective::TowardDist(DistBatch::Categorical { logits: target, .. }),
                DistBatch::Categorical { logits, n },
            ) => {
                // L = −Σ p log q; ∂L/∂z_j = −p_j (log q_j − Σ_i p_i log q_i).
                let mut g = vec![0.0f32; logits.len()];
                for i in 0..logits.len() / n {
                    let lq = log_softmax(&target[i * n..(i + 1) * n]);
                    let lp = log_softmax(&logits[i * n..(i + 1) * n]);
                    let e: f64 = (0..*n).map(|j| lp[j].exp() * lq[j]).sum();
                    loss[i] -= e;
                    for j in 0..*n {
                        g[i * n + j] = (-lp[j].exp() * (lq[j] - e)) as f32;
                    }
                }
                grad.dist = Some(DistBatch::Categorical { logits: g, n: *n });
            }
            (
                Objective::TowardDist(DistBatch::Gaussian {
                    mean: tm,
                    log_std: tls,
                    ..
                }),
                DistBatch::Gaussian { mean, log_std, dim },
            ) => {
                // L = −E_p log q = Σ [log σ_q + ½ log 2π + (σ² + (μ − μ_q)²) / (2σ_q²)].
                let mut gm = vec![0.0f32; mean.len()];
                let mut gs = vec![0.0f32; log_std.len()];
                for k in 0..mean.len() {
                    let vq = (2.0 * f64::from(tls[k])).exp();
                    let v = (2.0 * f64::from(log_std[k])).exp();
                    let d = f64::from(mean[k] - tm[k]);
                    loss[k / dim] += f64::from(tls[k])
                        + 0.5 * (std::f64::consts::TAU).ln()
                        + (v + d * d) / (2.0 * vq);
                    gm[k] = (d / vq) as f32;
                    gs[k] = (v / vq) as f32;
                }
                grad.dist = Some(DistBatch::Gaussian {
                    mean: gm,
                    log_std: gs,
                    dim: *dim,
                });
            }
            (Objective::MinValue, _) => {
                let v = out
                    .value
                    .as_ref()
                    .expect("MinValue needs a value head (checked by the adversary)");
                loss = v.iter().map(|&x| f64::from(x)).collect();
                grad.value = Some(vec![1.0; v.len()]);
            }
            (
                Objective::AlongDirection {
                    clean: DistBatch::Gaussian { mean: clean, .. },
                    directions,
                },
                DistBatch::Gaussian { mean, log_std, dim },
            ) => {
                let mut g = vec![0.0f32; mean.len()];
                for (i, row_loss) in loss.iter_mut().enumerate() {
                    let r = i * dim..(i + 1) * dim;
                    let delta: Vec<f64> = mean[r.clone()]
                        .iter()
                        .zip(&clean[r.clone()])
                        .map(|(&a, &b)| f64::from(a) - f64::from(b))
                        .collect();
                    let d: Vec<f64> = directions[r.clone()].iter().map(|&v| v.into()).collect();
                    let (l, gd) = direction_loss(&delta, &d);
                    *row_loss = l;
                    for (k, v) in r.zip(gd) {
                        g[k] = v as f32;
                    }
                }
                grad.dist = Some(DistBatch::Gaussian {
                    mean: g,
                    log_std: vec![0.0; log_std.len()],
                    dim: *dim,
                });
            }
            (
                Objective::AlongDirection {
                    clean: DistBatch::Categorical { logits: clean, .. },
                    directions,
                },
                DistBatch::Categorical { logits, n },
            ) => {
                // Δ = p − p_clean; ∂L/∂z_j = p_j (g_j − Σ_k p_k g_k) with g = ∂L/∂Δ.
                let mut g = vec![0.0f32; logits.len()];
                for (i, row_loss) in loss.iter_mut().enumerate() {
                    let r = i * n..(i + 1) * n;
                    let p: Vec<f64> = log_softmax(&logits[r.clone()])
                        .iter()
                        .map(|v| v.exp())
                        .collect();
                    let pc = log_softmax(&clean[r.clone()]);
                    let delta: Vec<f64> = p.iter().zip(&pc).map(|(a, b)| a - b.exp()).collect();
                    let d: Vec<f64> = directions[r.clone()].iter().map(|&v| v.into()).collect();
                    let (l, gd) = direction_loss(&delta, &d);
                    *row_loss = l;
                    let mean_g: f64 = p.iter().zip(&gd).map(|(a, b)| a * b).sum();
                    for (j, k) in r.enumerate() {
                        g[k] = (p[j] * (gd[j] - mean_g)) as f32;
                    }
                }
                grad.dist = Some(DistBatch::Categorical { logits: g, n: *n });
            }
            (objective, dist) => panic!(
                "objective {objective:?} does not apply to a {} policy",
                if matches!(dist, DistBatch::Categorical { .. }) {
                    "categorical"
                } else {
                    "Gaussian"
                }
            ),
        }
        (loss, grad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// PA-AD's loss `−(cos(Δ, d) + ‖Δ‖)`: its analytic gradient matches central differences
    /// in f64 at random points, and it takes the values it must at hand-picked ones.
    #[test]
    fn direction_loss_gradient_matches_finite_differences_in_f64() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for dim in [1, 2, 3, 6] {
            for _ in 0..20 {
                let delta: Vec<f64> = (0..dim).map(|_| rng.gen_range(-1.0..1.0)).collect();
                let d: Vec<f64> = (0..dim).map(|_| rng.gen_range(-2.0..2.0)).collect();
                let (_, g) = direction_loss(&delta, &d);
                for k in 0..dim {
                    let h = 1e-6;
                    let (mut a, mut b) = (delta.clone(), delta.clone());
                    a[k] += h;
                    b[k] -= h;
                    let fd = (direction_loss(&a, &d).0 - direction_loss(&b, &d).0) / (2.0 * h);
                    assert!(
                        (fd - g[k]).abs() < 1e-6 * (1.0 + fd.abs()),
                        "dim {dim} k {k}: fd {fd} vs {}",
                        g[k]
                    );
                }
            }
        }
        // Δ along d: cos = 1; against it: cos = −1; the norm adds ‖Δ‖ = 5 either way.
        assert!((direction_loss(&[3.0, 4.0], &[0.6, 0.8]).0 + 6.0).abs() < 1e-12);
        assert!((direction_loss(&[-3.0, -4.0], &[6.0, 8.0]).0 + 4.0).abs() < 1e-12);
        // At Δ = 0 the loss is 0 and the step direction is −d̂ (descent moves along d).
        let (l, g) = direction_loss(&[0.0, 0.0], &[0.0, 2.0]);
        assert_eq!((l, g), (0.0, vec![0.0, -1.0]));
    }

    /// The categorical objective is the same loss on the probabilities: a row's loss equals
    /// `direction_loss` of `softmax(z) − softmax(z_clean)`.
    #[test]
    fn along_direction_on_probabilities_is_the_direction_loss() {
        let clean = DistBatch::Categorical {
            logits: vec![0.0, 1.0, -1.0],
            n: 3,
        };
        let out = PolicyOutput {
            dist: DistBatch::Categorical {
                logits: vec![0.5, 0.2, -1.0],
                n: 3,
            },
            value: None,
            q: None,
        };
        let d = vec![1.0f32, -0.5, -0.5];
        let obj = Objective::AlongDirection {
            clean: clean.clone(),
            directions: d.clone(),
        };
        let (loss, _) = obj.eval(&out);
        let p = out.dist.probs(0).unwrap();
        let pc = clean.probs(0).unwrap();
        let delta: Vec<f64> = p.iter().zip(&pc).map(|(a, b)| f64::from(a - b)).collect();
        let dd: Vec<f64> = d.iter().map(|&v| v.into()).collect();
        let want = direction_loss(&delta, &dd).0;
        assert!((loss - want).abs() < 1e-6, "{loss} vs {want}");
        assert!(
            loss < 0.0,
            "moving probability onto action 0 aligns with d: {loss}"
        );
    }
}
