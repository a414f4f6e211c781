//! A linear policy with exact gradients: logits (or Gaussian means) `= W·obs + b`, an optional
//! linear value head. Analytic and tiny: for attack tests, examples and gradient checks.

use crate::{DistBatch, Heads, OutputGrad, Policy, PolicyError, PolicyOutput};
use feint_envs::{BoxSpace, Space};

/// `out = W·obs + b` (`W` is `out_dim × obs_dim`, row-major), read as categorical logits or
/// Gaussian means (with a state-independent log-std); optional `V = v·obs + c`.
#[derive(Debug, Clone)]
pub struct LinearPolicy {
    name: String,
    obs_dim: usize,
    out_dim: usize,
    w: Vec<f32>,
    b: Vec<f32>,
    log_std: Option<Vec<f32>>,
    value: Option<(Vec<f32>, f32)>,
    space: Space,
}

impl LinearPolicy {
    /// A categorical policy over `w.len() / obs_dim` actions.
    ///
    /// # Panics
    /// If the shapes disagree.
    pub fn categorical(name: &str, obs_dim: usize, w: Vec<f32>, b: Vec<f32>) -> Self {
        assert!(
            obs_dim > 0 && w.len() == b.len() * obs_dim,
            "LinearPolicy: W must be out × obs"
        );
        Self {
            name: name.into(),
            obs_dim,
            out_dim: b.len(),
            space: Space::Discrete(b.len()),
            w,
            b,
            log_std: None,
            value: None,
        }
    }

    /// A diagonal-Gaussian policy with means `W·obs + b` and log-std `log_std`.
    ///
    /// # Panics
    /// If the shapes disagree.
    pub fn gaussian(
        name: &str,
        obs_dim: usize,
        w: Vec<f32>,
        b: Vec<f32>,
        log_std: Vec<f32>,
    ) -> Self {
        assert_eq!(
            log_std.len(),
            b.len(),
            "LinearPolicy: one log-std per action dim"
        );
        let mut p = Self::categorical(name, obs_dim, w, b);
        p.space = Space::Box(BoxSpace::uniform(-1.0, 1.0, &[p.out_dim]));
        p.log_std = Some(log_std);
        p
    }

    /// Adds a value head `V = v·obs + c`.
    ///
    /// # Panics
    /// If `v` does not have `obs_dim` entries.
    #[must_use]
    pub fn with_value(mut self, v: Vec<f32>, c: f32) -> Self {
        assert_eq!(
            v.len(),
            self.obs_dim,
            "LinearPolicy: value weights must be obs_dim long"
        );
        self.value = Some((v, c));
        self
    }
}

impl Policy for LinearPolicy {
    fn name(&self) -> &str {
        &self.name
    }
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    fn action_space(&self) -> &Space {
        &self.space
    }
    fn heads(&self) -> Heads {
        Heads {
            value: self.value.is_some(),
            q: false,
        }
    }
    fn forward(&self, obs: &[f32], batch: usize) -> PolicyOutput {
        assert_eq!(
            obs.len(),
            batch * self.obs_dim,
            "LinearPolicy::forward: batch shape"
        );
        let mut out = Vec::with_capacity(batch * self.out_dim);
        let mut value = self.value.as_ref().map(|_| Vec::with_capacity(batch));
        for x in obs.chunks(self.obs_dim) {
            for j in 0..self.out_dim {
                let row = &self.w[j * self.obs_dim..(j + 1) * self.obs_dim];
                out.push(row.iter().zip(x).map(|(a, b)| a * b).sum::<f32>() + self.b[j]);
            }
            if let (Some(v), Some((vw, c))) = (&mut value, &self.value) {
                v.push(vw.iter().zip(x).map(|(a, b)| a * b).sum::<f32>() + c);
            }
        }
        let dist = match &self.log_std {
            None => DistBatch::Categorical {
                logits: out,
                n: self.out_dim,
            },
            Some(ls) => DistBatch::Gaussian {
                mean: out,
                log_std: ls
                    .iter()
                    .copied()
                    .cycle()
                    .take(batch * self.out_dim)
                    .collect(),
                dim: self.out_dim,
            },
        };
        PolicyOutput {
            dist,
            value,
            q: None,
        }
    }
    fn gradient(
        &self,
        obs: &[f32],
        batch: usize,
        loss_grad: &mut dyn FnMut(&PolicyOutput) -> OutputGrad,
    ) -> Result<(PolicyOutput, Vec<f32>), PolicyError> {
        if obs.len() != batch * self.obs_dim {
            return Err(PolicyError::BadBatch {
                policy: self.name.clone(),
                batch,
                obs_dim: self.obs_dim,
                found: obs.len(),
            });
        }
        let out = self.forward(obs, batch);
        let g = loss_grad(&out);
        let mut grad = vec![0.0; obs.len()];
        // The log-std is state-independent, so only ∂L/∂(logits or mean) reaches the input.
        let g_out = match g.dist {
            Some(DistBatch::Categorical { logits, .. }) => Some(logits),
            Some(DistBatch::Gaussian { mean, .. }) => Some(mean),
            None => None,
        };
        for i in 0..batch {
            let gx = &mut grad[i * self.obs_dim..(i + 1) * self.obs_dim];
            if let Some(go) = &g_out {
                for j in 0..self.out_dim {
                    let row = &self.w[j * self.obs_dim..(j + 1) * self.obs_dim];
                    for (gxk, wk) in gx.iter_mut().zip(row) {
                        *gxk += go[i * self.out_dim + j] * wk;
                    }
                }
            }
            if let (Some(gv), Some((vw, _))) = (&g.value, &self.value) {
                for (gxk, wk) in gx.iter_mut().zip(vw) {
                    *gxk += gv[i] * wk;
                }
            }
        }
        Ok((out, grad))
    }
}
