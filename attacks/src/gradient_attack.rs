//! The gradient attacks of the paper's comparison, one struct: each builds its [`Objective`]
//! from the clean step and hands it to the shared [`optimize`] (FGSM or PGD).
//!
//! | name | space | objective |
//! |---|---|---|
//! | `deterministic-mad` (Huang et al. 2017) | H1 | maximise `−log π(a*|ŝ)`, `a*` the clean greedy action |
//! | `stochastic-mad` (Zhang et al. 2020) | H1 | maximise `KL(π(·|s) ‖ π(·|ŝ))` (Gaussians: σ-scaled mean distance) |
//! | `critic` (Pattanaik et al. 2018) | H3, pessimistic | Q head: pull toward `argmin_a Q(s, a)`; V head: minimise `V(ŝ)` |
//! | `two-stage` (this paper) | H3, optimistic | minimise `KL(π(·|ŝ) ‖ π⁻(·|s)) + H(π(·|ŝ))` |
//!
//! Not yet here: the SGLD noise of SA-PPO's stochastic MAD, and the Robust Sarsa, Snooping,
//! strategically-timed and learned ("optimal") attacks.

use crate::{optimize, Adversary, AttackError, Objective, Optimizer, Perturbation, ThreatModel};
use feint_agents::{DistBatch, Policy};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Which gradient attack.
pub enum AttackKind {
    /// Untargeted, cross-entropy against the clean greedy action (discrete victims).
    DeterministicMad,
    /// Untargeted, divergence from the clean action distribution.
    StochasticMad,
    /// Targeted under the pessimistic assumption: the victim's own Q or V head.
    Critic,
    /// Targeted under the optimistic assumption: toward the deceptive policy π⁻.
    TwoStage(Box<dyn Policy>),
}

impl AttackKind {
    /// The config/CLI name.
    pub fn name(&self) -> &'static str {
        match self {
            AttackKind::DeterministicMad => "deterministic-mad",
            AttackKind::StochasticMad => "stochastic-mad",
            AttackKind::Critic => "critic",
            AttackKind::TwoStage(_) => "two-stage",
        }
    }
}

/// A gradient attack: objective from [`AttackKind`], optimiser, threat model.
pub struct GradientAttack {
    kind: AttackKind,
    threat: ThreatModel,
    optimizer: Optimizer,
    rng: ChaCha8Rng,
}

impl GradientAttack {
    /// An attack of `kind` in `threat` with `optimizer`.
    pub fn new(kind: AttackKind, threat: ThreatModel, optimizer: Optimizer) -> Self {
        Self {
            kind,
            threat,
            optimizer,
            rng: ChaCha8Rng::seed_from_u64(0),
        }
    }

    fn objective(&self, obs: &[f32], victim: &dyn Policy) -> Result<Objective, AttackError> {
        let clean = victim.forward(obs, 1);
        let name = self.kind.name();
        Ok(match &self.kind {
            AttackKind::DeterministicMad => {
                match &clean.dist {
                    DistBatch::Categorical { .. } => {
                        Objective::AwayFromAction(vec![clean.dist.mode(0).index()])
                    }
                    DistBatch::Gaussian { .. } => return Err(AttackError::Unsupported {
                        attack: name.into(),
                        detail:
                            "it needs a discrete victim; use stochastic-mad for Gaussian policies"
                                .into(),
                    }),
                }
            }
            AttackKind::StochasticMad => Objective::AwayFromDist(clean.dist),
            AttackKind::Critic => {
                if let Some(q) = &clean.q {
                    let argmin = q
                        .iter()
                        .enumerate()
                        .min_by(|a, b| a.1.total_cmp(b.1))
                        .map(|(i, _)| i)
                        .expect("Q head is non-empty");
                    Objective::TowardAction(vec![argmin])
                } else if clean.value.is_some() {
                    Objective::MinValue
                } else {
                    return Err(AttackError::MissingHead {
                        attack: name.into(),
                        head: "Q or V",
                        victim: victim.name().into(),
                    });
                }
            }
            AttackKind::TwoStage(deceptive) => {
                let target = deceptive.forward(obs, 1).dist;
                if std::mem::discriminant(&target) != std::mem::discriminant(&clean.dist) {
                    return Err(AttackError::Unsupported {
                        attack: name.into(),
                        detail: format!(
                            "deceptive policy `{}` and victim `{}` have different action spaces",
                            deceptive.name(),
                            victim.name()
                        ),
                    });
                }
                Objective::TowardDist(target)
            }
        })
    }
}

impl Adversary for GradientAttack {
    fn name(&self) -> &str {
        self.kind.name()
    }
    fn threat_model(&self) -> &ThreatModel {
        &self.threat
    }
    fn reset(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }
    fn perturb(&mut self, obs: &[f32], victim: &dyn Policy) -> Result<Perturbation, AttackError> {
        let objective = self.objective(obs, victim)?;
        let out = optimize(
            victim,
            obs,
            &self.threat,
            &objective,
            self.optimizer,
            &mut self.rng,
        )?;
        Ok(Perturbation {
            obs: out.obs,
            attacked: true,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Norm;
    use feint_agents::linear::LinearPolicy;
    use rand::Rng;

    fn lin(seed: u64, obs_dim: usize, n: usize) -> LinearPolicy {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let w = (0..obs_dim * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let b = (0..n).map(|_| rng.gen_range(-0.5..0.5)).collect();
        LinearPolicy::categorical(&format!("lin{seed}"), obs_dim, w, b)
    }

    /// At a large ε the two-stage attack makes the victim act as the deceptive policy.
    #[test]
    fn two_stage_at_large_eps_imitates_the_deceptive_policy() {
        let victim = lin(1, 4, 3);
        let deceptive = lin(2, 4, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        // PGD(10) must imitate π⁻ at ≥ 95%; one signed FGSM step is measured at 93% here.
        for (optimizer, min_rate) in [
            (Optimizer::Pgd { steps: 10 }, 0.95),
            (Optimizer::Fgsm, 0.90),
        ] {
            let mut attack = GradientAttack::new(
                AttackKind::TwoStage(Box::new(deceptive.clone())),
                ThreatModel::new(Norm::Linf, 5.0).unwrap(),
                optimizer,
            );
            let trials = 200;
            let mut agree = 0;
            for _ in 0..trials {
                let obs: Vec<f32> = (0..4).map(|_| rng.gen_range(-1.0..1.0)).collect();
                let p = attack.perturb(&obs, &victim).unwrap();
                agree += usize::from(victim.act(&p.obs) == deceptive.act(&obs));
            }
            let rate = agree as f64 / trials as f64;
            assert!(rate >= min_rate, "{}: agreement {rate}", optimizer.name());
        }
    }

    #[test]
    fn bad_inputs_are_clear_errors() {
        let victim = lin(1, 4, 3);
        let obs = [0.1, 0.2, 0.3, 0.4];
        let mut critic = GradientAttack::new(
            AttackKind::Critic,
            ThreatModel::new(Norm::Linf, 0.1).unwrap(),
            Optimizer::Fgsm,
        );
        assert_eq!(
            critic.perturb(&obs, &victim).unwrap_err().to_string(),
            "attack `critic` needs the victim's Q or V head, but victim `lin1` has none"
        );
        let gauss = LinearPolicy::gaussian("g", 4, vec![0.1; 8], vec![0.0; 2], vec![0.0; 2]);
        let mut mad = GradientAttack::new(
            AttackKind::DeterministicMad,
            ThreatModel::new(Norm::Linf, 0.1).unwrap(),
            Optimizer::Fgsm,
        );
        assert!(mad
            .perturb(&obs, &gauss)
            .unwrap_err()
            .to_string()
            .contains("needs a discrete victim"));
        let mut two = GradientAttack::new(
            AttackKind::TwoStage(Box::new(gauss)),
            ThreatModel::new(Norm::Linf, 0.1).unwrap(),
            Optimizer::Fgsm,
        );
        assert!(two
            .perturb(&obs, &victim)
            .unwrap_err()
            .to_string()
            .contains("different action spaces"));
    }
}
