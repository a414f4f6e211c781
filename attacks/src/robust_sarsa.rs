//! `robust-sarsa` (Zhang et al. 2020, SA-PPO's RS attack; H3, pessimistic): learn the victim's
//! own action value `Q_RS(s, a)` from its clean rollouts with a TD loss plus an IBP robustness
//! penalty ([`feint_agents::sarsa`]), then at each step minimise `Q_RS(s, μ(ŝ))` over `ŝ` in
//! the ball, with the clean `s` held fixed inside `Q_RS` (as SA-PPO's `apply_attack`).
//!
//! The gradient is `∂Q/∂a · ∂μ/∂ŝ`: the critic gives `∂Q/∂a` at `a = μ(ŝ)`, and the victim's
//! [`Policy::gradient`] pushes it back through its Gaussian mean. Discrete victims are relaxed:
//! `a` is the probability row `π(·|ŝ)`, so the attack minimises the expected `Q_RS`, and
//! `∂Q/∂p` reaches the logits through the softmax Jacobian. Both go through the one shared
//! optimiser ([`optimize_batch`]) by presenting `Q_RS(s, μ(·))` to it as a value head; a
//! batch of observations (parallel episodes) is attacked in one call per optimiser step.

use crate::gradient_attack::checked_forward;
use crate::{
    optimize_batch, Adversary, AttackError, AttackRng, Objective, Optimizer, Perturbation, Search,
    ThreatModel,
};
use feint_agents::sarsa::{self, SarsaConfig, SarsaCritic, SarsaLog};
use feint_agents::{DistBatch, Heads, OutputGrad, Policy, PolicyError, PolicyOutput};
use feint_envs::Space;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The Robust Sarsa attack's config: the critic's training and the per-step optimiser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobustSarsaConfig {
    /// Critic training (SA-PPO defaults; see [`SarsaConfig`]).
    pub sarsa: SarsaConfig,
    /// The per-step optimiser (SA-PPO: PGD with `attack_steps` 10).
    pub optimizer: Optimizer,
}

impl Default for RobustSarsaConfig {
    fn default() -> Self {
        Self {
            sarsa: SarsaConfig::default(),
            optimizer: Optimizer::Pgd { steps: 10 },
        }
    }
}

/// The Robust Sarsa adversary: a trained critic and the optimiser that minimises it.
pub struct RobustSarsa {
    critic: SarsaCritic,
    threat: ThreatModel,
    optimizer: Optimizer,
    rng: ChaCha8Rng,
    log: SarsaLog,
}

fn agent_err(e: feint_agents::AgentError) -> AttackError {
    AttackError::Unsupported {
        attack: "robust-sarsa".into(),
        detail: e.to_string(),
    }
}

impl RobustSarsa {
    /// Trains the critic of `victim` on env `env_id` (`progress`: a bar) and returns the
    /// attack in `threat`. Deterministic given `seed`.
    ///
    /// # Errors
    /// [`AttackError::Unsupported`] carrying the training error (bad config field, unknown
    /// env, dimensions the critic cannot take).
    pub fn train(
        env_id: &str,
        victim: &dyn Policy,
        threat: ThreatModel,
        cfg: &RobustSarsaConfig,
        seed: u64,
        progress: bool,
    ) -> Result<Self, AttackError> {
        let (critic, log) =
            sarsa::train(env_id, victim, &cfg.sarsa, seed, progress).map_err(agent_err)?;
        let mut attack = Self::from_critic(critic, threat, cfg.optimizer);
        attack.log = log;
        Ok(attack)
    }

    /// The attack with an already trained critic.
    pub fn from_critic(critic: SarsaCritic, threat: ThreatModel, optimizer: Optimizer) -> Self {
        Self {
            critic,
            threat,
            optimizer,
            rng: ChaCha8Rng::seed_from_u64(0),
            log: SarsaLog::default(),
        }
    }

    /// The same attack in another threat model (the critic does not depend on it), e.g. for a
    /// sweep over ε.
    pub fn set_threat(&mut self, threat: ThreatModel) {
        self.threat = threat;
    }

    /// The trained critic.
    pub fn critic(&self) -> &SarsaCritic {
        &self.critic
    }

    /// The critic's training log (empty for [`RobustSarsa::from_critic`]).
    pub fn log(&self) -> &SarsaLog {
        &self.log
    }
}

/// The victim seen through the critic: its "value head" at row `i` of `ŝ` is
/// `Q_RS(sᵢ, a(ŝᵢ))` for the fixed clean rows `s` (one row, or one per row of the batch), with
/// `a` the Gaussian mean or the categorical probabilities.
struct CriticOfVictim<'a> {
    victim: &'a dyn Policy,
    critic: &'a SarsaCritic,
    clean: &'a [f32],
    name: String,
}

impl CriticOfVictim<'_> {
    /// The critic's action rows for the victim's outputs.
    fn actions(dist: &DistBatch) -> Vec<f32> {
        match dist {
            DistBatch::Gaussian { mean, .. } => mean.clone(),
            DistBatch::Categorical { .. } => (0..dist.batch())
                .flat_map(|i| dist.probs(i).expect("categorical"))
                .collect(),
        }
    }

    fn clean_rows(&self, batch: usize) -> Vec<f32> {
        if self.clean.len() == batch * self.victim.obs_dim() {
            self.clean.to_vec()
        } else {
            self.clean.repeat(batch)
        }
    }
}

impl Policy for CriticOfVictim<'_> {
    fn name(&self) -> &str {
        &self.name
    }
    fn obs_dim(&self) -> usize {
        self.victim.obs_dim()
    }
    fn action_space(&self) -> &Space {
        self.victim.action_space()
    }
    fn heads(&self) -> Heads {
        Heads {
            value: true,
            q: false,
        }
    }
    fn obs_scale(&self) -> Option<Vec<f32>> {
        self.victim.obs_scale()
    }
    fn forward(&self, obs: &[f32], batch: usize) -> PolicyOutput {
        let out = self.victim.forward(obs, batch);
        let a = Self::actions(&out.dist);
        let q = self.critic.q(&self.clean_rows(batch), &a, batch);
        PolicyOutput {
            dist: out.dist,
            value: Some(q),
            q: None,
        }
    }
    fn gradient(
        &self,
        obs: &[f32],
        batch: usize,
        loss_grad: &mut dyn FnMut(&PolicyOutput) -> OutputGrad,
    ) -> Result<(PolicyOutput, Vec<f32>), PolicyError> {
        let clean = self.clean_rows(batch);
        let mut wrapped = None;
        // The loss reads the victim's distribution alone (the value is the critic's Q).
        let (_, g) = self.victim.dist_gradient(obs, batch, &mut |out| {
            let a = Self::actions(&out.dist);
            let (q, dq_da) = self.critic.grad_action(&clean, &a, batch);
            let w = PolicyOutput {
                dist: out.dist.clone(),
                value: Some(q),
                q: None,
            };
            let outer = loss_grad(&w);
            wrapped = Some(w);
            // ∂L/∂a = ∂L/∂Q · ∂Q/∂a, then through the victim's output map.
            let dl_dq = outer.value.unwrap_or_else(|| vec![0.0; batch]);
            let width = a.len() / batch;
            let dl_da: Vec<f32> = dq_da
                .iter()
                .enumerate()
                .map(|(k, g)| g * dl_dq[k / width])
                .collect();
            let dist = match &out.dist {
                DistBatch::Gaussian { log_std, dim, .. } => DistBatch::Gaussian {
                    mean: dl_da,
                    log_std: vec![0.0; log_std.len()],
                    dim: *dim,
                },
                DistBatch::Categorical { n, .. } => {
                    // Softmax Jacobian: ∂L/∂zⱼ = pⱼ (gⱼ − Σₖ pₖ gₖ).
                    let mut gz = vec![0.0f32; a.len()];
                    for i in 0..batch {
                        let p = &a[i * n..(i + 1) * n];
                        let g = &dl_da[i * n..(i + 1) * n];
                        let e: f32 = p.iter().zip(g).map(|(p, g)| p * g).sum();
                        for j in 0..*n {
                            gz[i * n + j] = p[j] * (g[j] - e);
                        }
                    }
                    DistBatch::Categorical { logits: gz, n: *n }
                }
            };
            OutputGrad {
                dist: Some(dist),
                value: None,
                q: None,
            }
        })?;
        Ok((wrapped.expect("the victim calls loss_grad once"), g))
    }
}

impl Adversary for RobustSarsa {
    fn name(&self) -> &str {
        "robust-sarsa"
    }
    fn threat_model(&self) -> &ThreatModel {
        &self.threat
    }
    fn reset(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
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
        let (act_dim, discrete) = match victim.action_space() {
            Space::Discrete(n) => (*n, true),
            Space::Box(b) => (b.len(), false),
        };
        if victim.obs_dim() != self.critic.obs_dim()
            || act_dim != self.critic.act_dim()
            || discrete != self.critic.discrete()
        {
            return Err(AttackError::Unsupported {
                attack: "robust-sarsa".into(),
                detail: format!(
                    "the critic was trained for {}-float observations and {} action floats, \
                     but victim `{}` has {} and {act_dim}; train it on this victim",
                    self.critic.obs_dim(),
                    self.critic.act_dim(),
                    victim.name(),
                    victim.obs_dim()
                ),
            });
        }
        if rngs.is_empty() {
            return Ok(Vec::new());
        }
        checked_forward(victim, obs, rngs.len())?;
        let wrapped = CriticOfVictim {
            victim,
            critic: &self.critic,
            clean: obs,
            name: format!("robust-sarsa({})", victim.name()),
        };
        let clean_out = wrapped.forward(obs, rngs.len());
        let out = optimize_batch(
            &wrapped,
            obs,
            &clean_out,
            &self.threat,
            &Objective::MinValue,
            Search::from(self.optimizer),
            rngs,
        )?;
        Ok(out.into_iter().map(Perturbation::from).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Norm;
    use feint_agents::linear::LinearPolicy;

    /// The chained gradient `∂Q/∂a · ∂a/∂ŝ` matches finite differences of `Q_RS(s, a(ŝ))`,
    /// for a Gaussian and a categorical victim.
    #[test]
    fn chained_gradient_matches_finite_differences() {
        let s = [0.2f32, -0.5, 0.7];
        let victims = [
            LinearPolicy::gaussian(
                "g",
                3,
                vec![0.5, -1.0, 0.3, 0.8, 0.2, -0.6],
                vec![0.1, 0.0],
                vec![0.0, 0.0],
            ),
            LinearPolicy::categorical("c", 3, vec![1.0, -0.5, 0.2, -0.3, 0.9, 0.4], vec![0.0, 0.1]),
        ];
        for (v, discrete) in victims.iter().zip([false, true]) {
            let critic = SarsaCritic::new(3, 2, discrete, 9).unwrap();
            let w = CriticOfVictim {
                victim: v,
                critic: &critic,
                clean: &s,
                name: "w".into(),
            };
            let x = [0.1f32, 0.3, -0.2];
            let (_, g) = w
                .gradient(&x, 1, &mut |out| Objective::MinValue.eval(out).1)
                .unwrap();
            for i in 0..3 {
                let h = 1e-2;
                let (mut up, mut dn) = (x, x);
                up[i] += h;
                dn[i] -= h;
                let f = |o: &[f32]| w.forward(o, 1).value.unwrap()[0];
                let fd = (f(&up) - f(&dn)) / (2.0 * h);
                assert!(
                    (fd - g[i]).abs() < 1e-3 + 0.02 * fd.abs(),
                    "discrete={discrete} dim {i}: fd {fd} vs {}",
                    g[i]
                );
            }
        }
    }

    #[test]
    fn mismatched_victim_is_a_clear_error() {
        let critic = SarsaCritic::new(3, 2, false, 1).unwrap();
        let mut rs = RobustSarsa::from_critic(
            critic,
            ThreatModel::new(Norm::Linf, 0.1).unwrap(),
            Optimizer::Fgsm,
        );
        let v = LinearPolicy::categorical("c", 3, vec![0.0; 6], vec![0.0; 2]);
        let e = rs.perturb(&[0.0; 3], &v).unwrap_err().to_string();
        assert!(
            e.contains("robust-sarsa") && e.contains("train it on this victim"),
            "{e}"
        );
    }
}
