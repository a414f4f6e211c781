//! The strategically-timed attack (Lin et al. 2017, "Tactics of Adversarial Attack on Deep
//! Reinforcement Learning Agents", §3.1): attack only at the steps where the victim strongly
//! prefers one action, `c(s) = max_a π(a|s) − min_a π(a|s) ≥ β`, and show the clean
//! observation otherwise ([`Perturbation::attacked`] is then `false`; `evaluate` reports the
//! attack rate). The perturbation itself comes from an inner gradient attack (default
//! deterministic MAD, as Lin et al. craft theirs with an untargeted gradient attack).
//!
//! Discrete victims only: `π` is the softmax of the victim's logits (for DQN victims these
//! are the Q-values, which is Lin et al.'s softmax-of-Q rule for DQN). A Gaussian policy has
//! no max p − min p, so building this attack for one is an [`AttackError::Unsupported`] error.

use crate::gradient_attack::checked_forward;
use crate::{Adversary, AttackError, AttackRng, GradientAttack, Perturbation, ThreatModel};
use feint_agents::{DistBatch, Policy, PolicyOutput};

/// Attacks only where `max p − min p ≥ beta` (see the module docs).
pub struct StrategicallyTimed {
    inner: GradientAttack,
    beta: f32,
    rng: AttackRng,
}

impl StrategicallyTimed {
    /// Wraps `inner` with threshold `beta ∈ [0, 1]`, for `victim`.
    ///
    /// # Errors
    /// [`AttackError::InvalidSpec`] for `beta` outside `[0, 1]` or NaN;
    /// [`AttackError::Unsupported`] for a Gaussian victim.
    pub fn new(inner: GradientAttack, beta: f32, victim: &dyn Policy) -> Result<Self, AttackError> {
        if !(0.0..=1.0).contains(&beta) {
            return Err(AttackError::InvalidSpec {
                attack: "strategically-timed".into(),
                field: "beta",
                detail: format!("beta = {beta}; the threshold on max p − min p must be in [0, 1]"),
            });
        }
        Self::check(victim)?;
        Ok(Self {
            inner,
            beta,
            rng: rand::SeedableRng::seed_from_u64(0),
        })
    }

    /// Checks that `victim` has action probabilities (a discrete action space).
    ///
    /// # Errors
    /// [`AttackError::Unsupported`] for a Gaussian victim.
    pub fn check(victim: &dyn Policy) -> Result<(), AttackError> {
        if matches!(victim.action_space(), feint_envs::Space::Discrete(_)) {
            return Ok(());
        }
        Err(AttackError::Unsupported {
            attack: "strategically-timed".into(),
            detail: format!(
                "it thresholds the victim's action probabilities, and `{}` is a Gaussian \
                 policy; use an always-on attack (e.g. stochastic-mad) for continuous actions",
                victim.name()
            ),
        })
    }

    /// The threshold β.
    pub fn beta(&self) -> f32 {
        self.beta
    }
}

/// `max p − min p` of each row's action probabilities (`None` for Gaussian rows).
pub fn preference_gap(out: &PolicyOutput) -> Option<Vec<f32>> {
    (0..out.dist.batch())
        .map(|i| {
            out.dist.probs(i).map(|p| {
                let hi = p.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let lo = p.iter().copied().fold(f32::INFINITY, f32::min);
                hi - lo
            })
        })
        .collect()
}

/// The rows `idx` of a batch output (so the inner attack reuses the clean forward pass).
fn select_rows(out: &PolicyOutput, idx: &[usize]) -> PolicyOutput {
    let pick = |v: &[f32], w: usize| -> Vec<f32> {
        idx.iter()
            .flat_map(|&i| v[i * w..(i + 1) * w].iter().copied())
            .collect()
    };
    PolicyOutput {
        dist: match &out.dist {
            DistBatch::Categorical { logits, n } => DistBatch::Categorical {
                logits: pick(logits, *n),
                n: *n,
            },
            DistBatch::Gaussian { mean, log_std, dim } => DistBatch::Gaussian {
                mean: pick(mean, *dim),
                log_std: pick(log_std, *dim),
                dim: *dim,
            },
        },
        value: out.value.as_ref().map(|v| pick(v, 1)),
        q: out
            .q
            .as_ref()
            .map(|q| pick(q, q.len() / out.dist.batch().max(1))),
    }
}

impl Adversary for StrategicallyTimed {
    fn name(&self) -> &str {
        "strategically-timed"
    }
    fn threat_model(&self) -> &ThreatModel {
        self.inner.threat_model()
    }
    fn target(
        &self,
        obs: &[f32],
        batch: usize,
        victim: &dyn Policy,
    ) -> Option<feint_agents::DistBatch> {
        self.inner.target(obs, batch, victim)
    }
    fn reset(&mut self, seed: u64) {
        self.rng = rand::SeedableRng::seed_from_u64(seed);
    }
    fn perturb(&mut self, obs: &[f32], victim: &dyn Policy) -> Result<Perturbation, AttackError> {
        crate::adversary::perturb_as_one_row(self, |a| &mut a.rng, obs, victim)
    }
    fn perturb_batch(
        &mut self,
        obs: &[f32],
        rngs: &mut [AttackRng],
        victim: &dyn Policy,
    ) -> Result<Vec<Perturbation>, AttackError> {
        let batch = rngs.len();
        if batch == 0 {
            return Ok(Vec::new());
        }
        let n = obs.len() / batch;
        let clean = checked_forward(victim, obs, batch)?;
        let gap = preference_gap(&clean).ok_or_else(|| AttackError::Unsupported {
            attack: "strategically-timed".into(),
            detail: format!("victim `{}` has no action probabilities", victim.name()),
        })?;
        let mut out: Vec<Perturbation> = obs
            .chunks(n)
            .map(|o| Perturbation {
                obs: o.to_vec(),
                attacked: false,
            })
            .collect();
        // Attack the selected rows as one sub-batch; each keeps its own generator.
        let picked: Vec<usize> = (0..batch).filter(|&i| gap[i] >= self.beta).collect();
        if picked.is_empty() {
            return Ok(out);
        }
        let sub_obs: Vec<f32> = picked
            .iter()
            .flat_map(|&i| obs[i * n..(i + 1) * n].iter().copied())
            .collect();
        let mut sub_rngs: Vec<AttackRng> = picked.iter().map(|&i| rngs[i].clone()).collect();
        let sub_clean = select_rows(&clean, &picked);
        let attacked = self
            .inner
            .attack_rows(&sub_obs, &sub_clean, &mut sub_rngs, victim)?;
        for ((&i, p), rng) in picked.iter().zip(attacked).zip(sub_rngs) {
            out[i] = p;
            rngs[i] = rng;
        }
        Ok(out)
    }
}
