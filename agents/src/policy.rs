//! The policy interface attacks use: action distributions for a batch of observations,
//! optional `V(s)` and `Q(s, ·)` heads, and gradients with respect to the observation.
//!
//! Observations are *raw* env observations; any observation normalisation is part of the
//! policy (frozen at evaluation). [`Policy::obs_scale`] tells attacks the per-element scale of
//! that normalisation, so that an ε-ball "on the normalised observation" can be measured.

use feint_envs::{Action, Space};
use thiserror::Error;

/// Action distributions for a batch, flat and row-major.
#[derive(Debug, Clone, PartialEq)]
pub enum DistBatch {
    /// Categorical over `n` actions: `batch * n` logits.
    Categorical {
        /// Unnormalised log-probabilities.
        logits: Vec<f32>,
        /// Number of actions.
        n: usize,
    },
    /// Diagonal Gaussian over `dim`-vectors: `batch * dim` means and log-stds.
    Gaussian {
        /// Means.
        mean: Vec<f32>,
        /// Log standard deviations (state-independent policies repeat one row).
        log_std: Vec<f32>,
        /// Action dimension.
        dim: usize,
    },
}

impl DistBatch {
    /// Number of rows.
    pub fn batch(&self) -> usize {
        match self {
            DistBatch::Categorical { logits, n } => logits.len() / n,
            DistBatch::Gaussian { mean, dim, .. } => mean.len() / dim,
        }
    }

    /// A distribution of the same kind and shape, all zeros (a zero gradient).
    pub fn zeros_like(&self) -> DistBatch {
        match self {
            DistBatch::Categorical { logits, n } => DistBatch::Categorical {
                logits: vec![0.0; logits.len()],
                n: *n,
            },
            DistBatch::Gaussian { mean, log_std, dim } => DistBatch::Gaussian {
                mean: vec![0.0; mean.len()],
                log_std: vec![0.0; log_std.len()],
                dim: *dim,
            },
        }
    }

    /// Row `i`'s probabilities (softmax of its logits), for categorical distributions.
    pub fn probs(&self, i: usize) -> Option<Vec<f32>> {
        match self {
            DistBatch::Categorical { logits, n } => Some(softmax(&logits[i * n..(i + 1) * n])),
            DistBatch::Gaussian { .. } => None,
        }
    }

    /// Row `i`'s means and standard deviations (`exp` of its log-stds), for Gaussian
    /// distributions.
    pub fn mean_std(&self, i: usize) -> Option<(Vec<f32>, Vec<f32>)> {
        match self {
            DistBatch::Gaussian { mean, log_std, dim } => {
                let row = i * dim..(i + 1) * dim;
                let std = log_std[row.clone()].iter().map(|l| l.exp()).collect();
                Some((mean[row].to_vec(), std))
            }
            DistBatch::Categorical { .. } => None,
        }
    }

    /// Row `i`'s deterministic action: the argmax (lowest index on ties) or the mean.
    pub fn mode(&self, i: usize) -> Action {
        match self {
            DistBatch::Categorical { logits, n } => {
                Action::Discrete(argmax(&logits[i * n..(i + 1) * n]))
            }
            DistBatch::Gaussian { mean, dim, .. } => {
                Action::Continuous(mean[i * dim..(i + 1) * dim].to_vec())
            }
        }
    }
}

/// Index of the largest element; the lowest index wins ties; NaNs are never chosen.
pub(crate) fn argmax(x: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in x.iter().enumerate() {
        if v > x[best] || x[best].is_nan() {
            best = i;
        }
    }
    best
}

/// A numerically stable softmax.
pub(crate) fn softmax(x: &[f32]) -> Vec<f32> {
    let m = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = x.iter().map(|v| (v - m).exp()).collect();
    let s: f32 = e.iter().sum();
    e.into_iter().map(|v| v / s).collect()
}

/// Everything a policy computes for a batch.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyOutput {
    /// The action distributions.
    pub dist: DistBatch,
    /// `V(s)`, one per row, where the policy has a value head.
    pub value: Option<Vec<f32>>,
    /// `Q(s, ·)`, `batch * n` values, where the policy has a Q head.
    pub q: Option<Vec<f32>>,
}

/// The gradient of a scalar loss with respect to each output (`None`: zero).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OutputGrad {
    /// ∂L/∂(logits) or ∂L/∂(mean, log_std), shaped like [`PolicyOutput::dist`].
    pub dist: Option<DistBatch>,
    /// ∂L/∂V.
    pub value: Option<Vec<f32>>,
    /// ∂L/∂Q.
    pub q: Option<Vec<f32>>,
}

/// Which heads a policy has besides its action distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heads {
    /// A state-value head `V(s)` (actor-critic critics).
    pub value: bool,
    /// An action-value head `Q(s, ·)` (DQN, tabular planners).
    pub q: bool,
}

/// What a policy cannot do for an attack.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum PolicyError {
    /// The policy has no gradient with respect to its observation (e.g. a table).
    #[error("policy `{policy}` is not differentiable with respect to its observation")]
    NotDifferentiable {
        /// The policy's name.
        policy: String,
    },
    /// The observation batch has the wrong length.
    #[error(
        "policy `{policy}`: observation batch has {found} floats, expected {batch} × {obs_dim}"
    )]
    BadBatch {
        /// The policy's name.
        policy: String,
        /// Rows asked for.
        batch: usize,
        /// Floats per observation.
        obs_dim: usize,
        /// Floats given.
        found: usize,
    },
}

/// A victim (or deceptive) policy, as attacks see it.
///
/// Batches are flat: `obs.len() == batch * obs_dim()`, row-major.
pub trait Policy: Send + Sync {
    /// A short name for errors and logs (e.g. `"ppo:hopper"`).
    fn name(&self) -> &str;
    /// Floats per observation.
    fn obs_dim(&self) -> usize;
    /// The action space the distribution is over.
    fn action_space(&self) -> &Space;
    /// Which extra heads [`Policy::forward`] fills.
    fn heads(&self) -> Heads;
    /// The per-element scale of the policy's observation normalisation (the std of a frozen
    /// running normaliser), if it has one: an ε-ball "in normalised units" is `|δᵢ| ≤ ε·scaleᵢ`.
    fn obs_scale(&self) -> Option<Vec<f32>> {
        None
    }
    /// Distributions (and heads) for `batch` observations.
    fn forward(&self, obs: &[f32], batch: usize) -> PolicyOutput;
    /// One forward pass and the gradient of a loss with respect to the observations:
    /// `loss_grad` receives the outputs and returns ∂L/∂outputs; the result is
    /// `(outputs, ∂L/∂obs)` with `∂L/∂obs` shaped like `obs`.
    ///
    /// # Errors
    /// [`PolicyError::NotDifferentiable`] for policies without gradients.
    fn gradient(
        &self,
        obs: &[f32],
        batch: usize,
        loss_grad: &mut dyn FnMut(&PolicyOutput) -> OutputGrad,
    ) -> Result<(PolicyOutput, Vec<f32>), PolicyError>;
    /// [`Policy::gradient`] for a loss of the action distribution alone: the outputs
    /// `loss_grad` receives may leave `value` empty (and its gradient is ignored), so a policy
    /// can skip its value head; the gradient is the same. Defaults to [`Policy::gradient`].
    ///
    /// # Errors
    /// As [`Policy::gradient`].
    fn dist_gradient(
        &self,
        obs: &[f32],
        batch: usize,
        loss_grad: &mut dyn FnMut(&PolicyOutput) -> OutputGrad,
    ) -> Result<(PolicyOutput, Vec<f32>), PolicyError> {
        self.gradient(obs, batch, loss_grad)
    }
    /// The deterministic action for one observation (argmax or mean), as evaluation uses.
    fn act(&self, obs: &[f32]) -> Action {
        self.forward(obs, 1).dist.mode(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_and_mode() {
        let d = DistBatch::Categorical {
            logits: vec![0.0, 1.0, 1.0, 3.0, 0.0, 0.0],
            n: 3,
        };
        assert_eq!(d.batch(), 2);
        assert_eq!(
            d.mode(0),
            Action::Discrete(1),
            "ties go to the lowest index"
        );
        assert_eq!(d.mode(1), Action::Discrete(0));
        let p = d.probs(1).unwrap();
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!((p[0] - 0.9094).abs() < 1e-3, "{p:?}");
        assert_eq!(d.mean_std(0), None);
    }

    #[test]
    fn mean_std_reads_one_row() {
        let d = DistBatch::Gaussian {
            mean: vec![0.5, -1.0, 2.0, 3.0],
            log_std: vec![0.0, 1.0, -1.0, 2.0f32.ln()],
            dim: 2,
        };
        assert_eq!(
            d.mean_std(0),
            Some((vec![0.5, -1.0], vec![1.0, 1.0f32.exp()]))
        );
        let (mu, sigma) = d.mean_std(1).unwrap();
        assert_eq!(mu, vec![2.0, 3.0]);
        assert!((sigma[0] - 0.3679).abs() < 1e-4 && (sigma[1] - 2.0).abs() < 1e-6);
    }
}
