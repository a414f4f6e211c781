//! Tabular policies: a table of logits (and optionally Q-values) per discrete state, looked
//! up through a function from observations to state indices. Used by the gridworld lab,
//! where planners produce the tables exactly.

use crate::{DistBatch, Heads, OutputGrad, Policy, PolicyError, PolicyOutput};
use feint_envs::Space;

/// Maps an observation to a table row.
pub type StateIndex = Box<dyn Fn(&[f32]) -> usize + Send + Sync>;

/// A softmax policy over a table of logits; `Q`, when given, is exposed as the Q head.
pub struct TabularPolicy {
    name: String,
    obs_dim: usize,
    n_actions: usize,
    space: Space,
    logits: Vec<f32>,
    q: Option<Vec<f32>>,
    index: StateIndex,
}

impl TabularPolicy {
    /// A policy with `logits` (`n_states * n_actions`), an optional Q table of the same shape,
    /// and `index` mapping an `obs_dim`-float observation to its row.
    ///
    /// # Panics
    /// If the tables' lengths are not multiples of `n_actions` or differ.
    pub fn new(
        name: impl Into<String>,
        obs_dim: usize,
        n_actions: usize,
        logits: Vec<f32>,
        q: Option<Vec<f32>>,
        index: StateIndex,
    ) -> Self {
        assert!(
            n_actions > 0 && logits.len() % n_actions == 0,
            "TabularPolicy: bad logits"
        );
        if let Some(q) = &q {
            assert_eq!(
                q.len(),
                logits.len(),
                "TabularPolicy: Q and logits differ in size"
            );
        }
        Self {
            name: name.into(),
            obs_dim,
            n_actions,
            space: Space::Discrete(n_actions),
            logits,
            q,
            index,
        }
    }

    /// The softmax policy `π(a|s) ∝ exp(Q(s,a) / temperature)` of a Q table, with that table
    /// as its Q head.
    pub fn boltzmann(
        name: impl Into<String>,
        obs_dim: usize,
        n_actions: usize,
        q: &[f64],
        temperature: f64,
        index: StateIndex,
    ) -> Self {
        assert!(
            temperature > 0.0,
            "TabularPolicy::boltzmann: temperature must be > 0"
        );
        let logits = q.iter().map(|v| (v / temperature) as f32).collect();
        let q = q.iter().map(|&v| v as f32).collect();
        Self::new(name, obs_dim, n_actions, logits, Some(q), index)
    }

    /// The row an observation maps to.
    pub fn state_of(&self, obs: &[f32]) -> usize {
        (self.index)(obs)
    }

    /// `π(·|row)` as probabilities.
    pub fn probs_of_state(&self, row: usize) -> Vec<f32> {
        crate::policy::softmax(&self.logits[row * self.n_actions..(row + 1) * self.n_actions])
    }

    /// The greedy action of a row.
    pub fn greedy_of_state(&self, row: usize) -> usize {
        crate::policy::argmax(&self.logits[row * self.n_actions..(row + 1) * self.n_actions])
    }
}

impl Policy for TabularPolicy {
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
            value: false,
            q: self.q.is_some(),
        }
    }
    fn forward(&self, obs: &[f32], batch: usize) -> PolicyOutput {
        assert_eq!(
            obs.len(),
            batch * self.obs_dim,
            "TabularPolicy::forward: batch shape"
        );
        let n = self.n_actions;
        let mut logits = Vec::with_capacity(batch * n);
        let mut q = self.q.as_ref().map(|_| Vec::with_capacity(batch * n));
        for row in obs.chunks(self.obs_dim) {
            let s = (self.index)(row);
            logits.extend_from_slice(&self.logits[s * n..(s + 1) * n]);
            if let (Some(out), Some(table)) = (&mut q, &self.q) {
                out.extend_from_slice(&table[s * n..(s + 1) * n]);
            }
        }
        PolicyOutput {
            dist: DistBatch::Categorical { logits, n },
            value: None,
            q,
        }
    }
    fn gradient(
        &self,
        _obs: &[f32],
        _batch: usize,
        _loss_grad: &mut dyn FnMut(&PolicyOutput) -> OutputGrad,
    ) -> Result<(PolicyOutput, Vec<f32>), PolicyError> {
        Err(PolicyError::NotDifferentiable {
            policy: self.name.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use feint_envs::Action;

    #[test]
    fn boltzmann_table_lookup() {
        // Two states; the observation's first float is the state.
        let q = [0.0, 1.0, 0.5, 0.2];
        let p = TabularPolicy::boltzmann("t", 1, 2, &q, 0.5, Box::new(|o: &[f32]| o[0] as usize));
        assert_eq!(p.act(&[0.0]), Action::Discrete(1));
        assert_eq!(p.act(&[1.0]), Action::Discrete(0));
        let out = p.forward(&[1.0, 0.0], 2);
        assert_eq!(out.q.as_deref(), Some(&[0.5, 0.2, 0.0, 1.0][..]));
        let probs = p.probs_of_state(0);
        assert!((probs[1] - 1.0 / (1.0 + (-2.0f32).exp())).abs() < 1e-6);
        assert!(matches!(
            p.gradient(&[0.0], 1, &mut |_| OutputGrad::default()),
            Err(PolicyError::NotDifferentiable { .. })
        ));
    }
}
