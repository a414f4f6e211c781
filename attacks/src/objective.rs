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
}

fn log_softmax(z: &[f32]) -> Vec<f64> {
    let m = z.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let lse = m + z.iter().map(|&v| (v as f64 - m).exp()).sum::<f64>().ln();
    z.iter().map(|&v| v as f64 - lse).collect()
}

impl Objective {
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
