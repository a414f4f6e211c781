//! The gradient attacks of the paper's comparison, one struct: each builds its [`Objective`]
//! from the clean step and hands it to the shared [`optimize_batch`] (FGSM or PGD).
//!
//! | name | space | objective |
//! |---|---|---|
//! | `deterministic-mad` (Huang et al. 2017) | H1 | maximise `−log π(a*|ŝ)`, `a*` the clean greedy action |
//! | `stochastic-mad` (Zhang et al. 2020) | H1 | maximise `KL(π(·|s) ‖ π(·|ŝ))` (Gaussians: σ-scaled mean distance), with SA-PPO's Langevin noise |
//! | `critic` (Pattanaik et al. 2018) | H3, pessimistic | Q head: pull toward `argmin_a Q(s, a)`; V head: minimise `V(ŝ)` |
//! | `two-stage` (this paper) | H3, optimistic | minimise `KL(π(·|ŝ) ‖ π⁻(·|s)) + H(π(·|ŝ))` |
//! | `two-stage-clipped` | H3, optimistic | the same toward `N(clip(μ⁻), σ⁻)`, π⁻'s executed action (box actions) |
//!
//! A batch of observations from parallel episodes is attacked with one batched forward or
//! gradient call per optimiser step ([`Adversary::perturb_batch`]).

use crate::{
    optimize_batch, Adversary, AttackError, AttackRng, Objective, Optimizer, Perturbation, Search,
    ThreatModel,
};
use feint_agents::{DistBatch, Policy, PolicyOutput};
use feint_envs::{BoxSpace, Space};
use rand::SeedableRng;

/// SA-PPO's Langevin noise scale for stochastic MAD (`c` in [`Search::sgld_noise`]): their
/// evaluation attack sets β = 1, `noise_factor = sqrt(2 * step_eps) / (i + 2)`.
pub const SA_PPO_SGLD_NOISE: f32 = 1.0;

/// Which gradient attack.
pub enum AttackKind {
    /// Untargeted, cross-entropy against the clean greedy action (discrete victims).
    DeterministicMad,
    /// Untargeted, divergence from the clean action distribution, with Langevin noise of
    /// scale `sgld_noise` at every PGD step (`0` turns it off; see [`Search::sgld_noise`]).
    StochasticMad {
        /// The noise scale `c` (default [`SA_PPO_SGLD_NOISE`]).
        sgld_noise: f32,
    },
    /// Targeted under the pessimistic assumption: the victim's own Q or V head.
    Critic,
    /// Targeted under the optimistic assumption: toward the deceptive policy π⁻.
    TwoStage {
        /// π⁻, the policy trained on the flipped reward.
        deceptive: Box<dyn Policy>,
        /// Which of π⁻'s outputs the victim is pulled toward.
        target: DeceptiveTarget,
    },
}

/// What the two-stage attack pulls the victim's action distribution toward.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DeceptiveTarget {
    /// π⁻'s action distribution as the network outputs it (the paper's objective).
    #[default]
    Distribution,
    /// π⁻'s executed action on a box action space: its Gaussian means clipped to the bounds
    /// the env clips actions to, its stds unchanged. A mean past a bound asks for more than
    /// the env will execute; the unclipped KL keeps spending the ε budget on that excess.
    ExecutedAction,
}

impl DeceptiveTarget {
    /// Applies the target to π⁻'s output `dist` on `space` ([`AttackKind::check`] has
    /// rejected [`DeceptiveTarget::ExecutedAction`] on anything but a box space).
    fn apply(self, dist: &mut DistBatch, space: &Space) {
        if let (
            DeceptiveTarget::ExecutedAction,
            DistBatch::Gaussian { mean, dim, .. },
            Space::Box(BoxSpace { low, high, .. }),
        ) = (self, dist, space)
        {
            for (i, m) in mean.iter_mut().enumerate() {
                *m = m.clamp(low[i % *dim], high[i % *dim]);
            }
        }
    }
}

impl AttackKind {
    /// The config/CLI name.
    pub fn name(&self) -> &'static str {
        match self {
            AttackKind::DeterministicMad => "deterministic-mad",
            AttackKind::StochasticMad { .. } => "stochastic-mad",
            AttackKind::Critic => "critic",
            AttackKind::TwoStage {
                target: DeceptiveTarget::Distribution,
                ..
            } => "two-stage",
            AttackKind::TwoStage {
                target: DeceptiveTarget::ExecutedAction,
                ..
            } => "two-stage-clipped",
        }
    }

    /// Checks that this attack applies to `victim` (its action space, heads, the deceptive
    /// policy's action space), so misuse is reported when the attack is built.
    ///
    /// # Errors
    /// [`AttackError::MissingHead`] for `critic` on a victim with neither a Q nor a V head;
    /// [`AttackError::Unsupported`] for `deterministic-mad` on a Gaussian victim or a
    /// deceptive policy over another action space.
    pub fn check(&self, victim: &dyn Policy) -> Result<(), AttackError> {
        let name = self.name();
        match self {
            AttackKind::DeterministicMad => {
                if !matches!(victim.action_space(), feint_envs::Space::Discrete(_)) {
                    return Err(AttackError::Unsupported {
                        attack: name.into(),
                        detail: format!(
                            "it needs a discrete victim, and `{}` is Gaussian; use stochastic-mad for Gaussian policies",
                            victim.name()
                        ),
                    });
                }
            }
            AttackKind::StochasticMad { .. } => {}
            AttackKind::Critic => {
                let heads = victim.heads();
                if !heads.q && !heads.value {
                    return Err(AttackError::MissingHead {
                        attack: name.into(),
                        head: "Q or V",
                        victim: victim.name().into(),
                    });
                }
            }
            AttackKind::TwoStage { deceptive, target } => {
                if *target == DeceptiveTarget::ExecutedAction
                    && !matches!(victim.action_space(), Space::Box(_))
                {
                    return Err(AttackError::Unsupported {
                        attack: name.into(),
                        detail: format!(
                            "it needs a Gaussian victim, and `{}` is discrete: π⁻'s distribution \
                             already is its executed action; use two-stage",
                            victim.name()
                        ),
                    });
                }
                if deceptive.action_space() != victim.action_space()
                    || deceptive.obs_dim() != victim.obs_dim()
                {
                    return Err(AttackError::Unsupported {
                        attack: name.into(),
                        detail: format!(
                            "deceptive policy `{}` and victim `{}` have different action spaces or observation sizes",
                            deceptive.name(),
                            victim.name()
                        ),
                    });
                }
            }
        }
        Ok(())
    }
}

/// A gradient attack: objective from [`AttackKind`], optimiser, threat model.
pub struct GradientAttack {
    kind: AttackKind,
    threat: ThreatModel,
    optimizer: Optimizer,
    rng: AttackRng,
}

impl GradientAttack {
    /// An attack of `kind` in `threat` with `optimizer`.
    pub fn new(kind: AttackKind, threat: ThreatModel, optimizer: Optimizer) -> Self {
        Self {
            kind,
            threat,
            optimizer,
            rng: AttackRng::seed_from_u64(0),
        }
    }

    /// The optimiser.
    pub fn optimizer(&self) -> Optimizer {
        self.optimizer
    }

    /// The objective for `batch` clean observations whose victim output is `clean`.
    fn objective(
        &self,
        obs: &[f32],
        batch: usize,
        clean: &PolicyOutput,
        victim: &dyn Policy,
    ) -> Result<Objective, AttackError> {
        self.kind.check(victim)?;
        Ok(match &self.kind {
            AttackKind::DeterministicMad => {
                Objective::AwayFromAction((0..batch).map(|i| clean.dist.mode(i).index()).collect())
            }
            AttackKind::StochasticMad { .. } => Objective::AwayFromDist(clean.dist.clone()),
            AttackKind::Critic => {
                if let Some(q) = &clean.q {
                    let n = q.len() / batch;
                    let argmin = q
                        .chunks(n)
                        .map(|row| {
                            row.iter()
                                .enumerate()
                                .min_by(|a, b| a.1.total_cmp(b.1))
                                .map_or(0, |(i, _)| i)
                        })
                        .collect();
                    Objective::TowardAction(argmin)
                } else if clean.value.is_some() {
                    Objective::MinValue
                } else {
                    return Err(AttackError::MissingHead {
                        attack: self.kind.name().into(),
                        head: "Q or V",
                        victim: victim.name().into(),
                    });
                }
            }
            AttackKind::TwoStage { deceptive, target } => {
                let mut dist = deceptive.forward(obs, batch).dist;
                if std::mem::discriminant(&dist) != std::mem::discriminant(&clean.dist) {
                    return Err(AttackError::Unsupported {
                        attack: self.kind.name().into(),
                        detail: format!(
                            "deceptive policy `{}` and victim `{}` have different action spaces",
                            deceptive.name(),
                            victim.name()
                        ),
                    });
                }
                target.apply(&mut dist, deceptive.action_space());
                Objective::TowardDist(dist)
            }
        })
    }

    fn search(&self) -> Search {
        Search {
            optimizer: self.optimizer,
            sgld_noise: match self.kind {
                AttackKind::StochasticMad { sgld_noise } => Some(sgld_noise),
                _ => None,
            },
            start: crate::Start::Standard,
        }
    }

    /// Attacks `rngs.len()` rows whose clean victim output is `clean` (shared with wrappers
    /// such as the strategically-timed attack, which already ran that forward pass).
    pub(crate) fn attack_rows(
        &self,
        obs: &[f32],
        clean: &PolicyOutput,
        rngs: &mut [AttackRng],
        victim: &dyn Policy,
    ) -> Result<Vec<Perturbation>, AttackError> {
        let objective = self.objective(obs, rngs.len(), clean, victim)?;
        let out = optimize_batch(
            victim,
            obs,
            clean,
            &self.threat,
            &objective,
            self.search(),
            rngs,
        )?;
        Ok(out.into_iter().map(Perturbation::from).collect())
    }
}

/// The victim's output for `batch` rows, as a checked call (a wrong observation size is an
/// error, not a panic).
pub(crate) fn checked_forward(
    victim: &dyn Policy,
    obs: &[f32],
    batch: usize,
) -> Result<PolicyOutput, AttackError> {
    if obs.len() != batch * victim.obs_dim() {
        return Err(AttackError::Policy(feint_agents::PolicyError::BadBatch {
            policy: victim.name().into(),
            batch,
            obs_dim: victim.obs_dim(),
            found: obs.len(),
        }));
    }
    Ok(victim.forward(obs, batch))
}

impl Adversary for GradientAttack {
    fn name(&self) -> &str {
        self.kind.name()
    }
    fn target(&self, obs: &[f32], batch: usize, _victim: &dyn Policy) -> Option<DistBatch> {
        match &self.kind {
            AttackKind::TwoStage { deceptive, target } => {
                let mut dist = deceptive.forward(obs, batch).dist;
                target.apply(&mut dist, deceptive.action_space());
                Some(dist)
            }
            _ => None,
        }
    }
    fn threat_model(&self) -> &ThreatModel {
        &self.threat
    }
    fn reset(&mut self, seed: u64) {
        self.rng = AttackRng::seed_from_u64(seed);
    }
    fn perturb(&mut self, obs: &[f32], victim: &dyn Policy) -> Result<Perturbation, AttackError> {
        let clean = checked_forward(victim, obs, 1)?;
        let mut rng = self.rng.clone();
        let mut out = self.attack_rows(obs, &clean, std::slice::from_mut(&mut rng), victim)?;
        self.rng = rng;
        Ok(out.remove(0))
    }
    fn perturb_batch(
        &mut self,
        obs: &[f32],
        rngs: &mut [AttackRng],
        victim: &dyn Policy,
    ) -> Result<Vec<Perturbation>, AttackError> {
        if rngs.is_empty() {
            return Ok(Vec::new());
        }
        let clean = checked_forward(victim, obs, rngs.len())?;
        self.attack_rows(obs, &clean, rngs, victim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Norm;
    use feint_agents::linear::LinearPolicy;
    use rand::Rng;

    fn lin(seed: u64, obs_dim: usize, n: usize) -> LinearPolicy {
        let mut rng = AttackRng::seed_from_u64(seed);
        let w = (0..obs_dim * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let b = (0..n).map(|_| rng.gen_range(-0.5..0.5)).collect();
        LinearPolicy::categorical(&format!("lin{seed}"), obs_dim, w, b)
    }

    /// At a large ε the two-stage attack makes the victim act as the deceptive policy.
    #[test]
    fn two_stage_at_large_eps_imitates_the_deceptive_policy() {
        let victim = lin(1, 4, 3);
        let deceptive = lin(2, 4, 3);
        let mut rng = AttackRng::seed_from_u64(5);
        // PGD(10) must imitate π⁻ at ≥ 95%; one signed FGSM step is measured at 93% here.
        for (optimizer, min_rate) in [
            (Optimizer::Pgd { steps: 10 }, 0.95),
            (Optimizer::Fgsm, 0.90),
        ] {
            let mut attack = GradientAttack::new(
                AttackKind::TwoStage {
                    deceptive: Box::new(deceptive.clone()),
                    target: DeceptiveTarget::Distribution,
                },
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
            .perturb(&[0.1, 0.2, 0.3, 0.4], &gauss)
            .unwrap_err()
            .to_string()
            .contains("needs a discrete victim"));
        let mut two = GradientAttack::new(
            AttackKind::TwoStage {
                deceptive: Box::new(gauss),
                target: DeceptiveTarget::Distribution,
            },
            ThreatModel::new(Norm::Linf, 0.1).unwrap(),
            Optimizer::Fgsm,
        );
        assert!(two
            .perturb(&obs, &victim)
            .unwrap_err()
            .to_string()
            .contains("different action spaces"));
        let mut clipped = GradientAttack::new(
            AttackKind::TwoStage {
                deceptive: Box::new(lin(2, 4, 3)),
                target: DeceptiveTarget::ExecutedAction,
            },
            ThreatModel::new(Norm::Linf, 0.1).unwrap(),
            Optimizer::Fgsm,
        );
        assert_eq!(
            clipped.perturb(&obs, &victim).unwrap_err().to_string(),
            "attack `two-stage-clipped` cannot run here: it needs a Gaussian victim, and `lin1` \
             is discrete: π⁻'s distribution already is its executed action; use two-stage"
        );
    }

    /// π⁻'s mean 5 lies past the action bound 1. Toward the distribution, PGD spends the
    /// whole ball pushing the victim's mean (0 clean, at most 2·ε = 3 inside the ball) toward
    /// 5; toward the executed action it stops around 1, within one PGD step (2·2.5·ε/10).
    #[test]
    fn the_executed_action_target_pulls_toward_the_clipped_mean() {
        let victim = LinearPolicy::gaussian("v", 2, vec![1.0, 1.0], vec![0.0], vec![0.0]);
        let deceptive = LinearPolicy::gaussian("d", 2, vec![0.0, 0.0], vec![5.0], vec![0.0]);
        let mean = |obs: &[f32]| match victim.forward(obs, 1).dist {
            DistBatch::Gaussian { mean, .. } => mean[0],
            DistBatch::Categorical { .. } => unreachable!(),
        };
        let eps = 1.5;
        let mut shown = Vec::new();
        for target in [
            DeceptiveTarget::Distribution,
            DeceptiveTarget::ExecutedAction,
        ] {
            let mut attack = GradientAttack::new(
                AttackKind::TwoStage {
                    deceptive: Box::new(deceptive.clone()),
                    target,
                },
                ThreatModel::new(Norm::Linf, eps).unwrap(),
                Optimizer::Pgd { steps: 10 },
            );
            shown.push(mean(&attack.perturb(&[0.0, 0.0], &victim).unwrap().obs));
        }
        assert!(
            (shown[0] - 3.0).abs() < 1e-5,
            "toward the distribution: {}",
            shown[0]
        );
        let step = 2.0 * crate::PGD_STEP_FACTOR * eps / 10.0;
        assert!(
            (shown[1] - 1.0).abs() <= step,
            "toward the executed action: {}",
            shown[1]
        );
    }
}
