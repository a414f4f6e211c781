//! `two-stage-reachable` (beyond the paper): the two-stage attack whose deceptive policy is
//! trained *with stage 2 in the loop*. At each clean state a PPO policy proposes a target
//! action distribution; the two-stage perturbation toward it (FGSM or PGD on
//! `KL(π(·|ŝ) ‖ target) + H(π(·|ŝ))`, [`Objective::TowardDist`], the objective of
//! `two-stage`) is applied; the victim acts on the perturbed observation; and the proposer is
//! trained on `−r` of what happens. It is rewarded only for targets the attack realises, so
//! it learns a deceptive policy that asks only for what is reachable (issue 22, item 3).
//!
//! - Gaussian victims: the action is the target's mean, in the victim's action box (the
//!   bounds the env clips actions to; a mean past them would ask for more than the env
//!   executes); the target's std is the victim's own clean std, so the pull is the victim's
//!   σ-scaled distance to the target mean.
//! - Categorical victims over `n` actions: the action is the target's logits, in
//!   `[−3, 3]ⁿ` ([`TARGET_LOGIT_BOUND`]: probabilities from uniform to ≈ 400 : 1).
//!
//! The proposer trains through the learned adversaries' MDP ([`crate::AdversaryEnv`]) with the
//! same PPO and step budget as `optimal` ([`crate::OptimalConfig`]); its stage 2 in the loop
//! is the attack's own optimiser, so each MDP step costs a full FGSM or PGD(k) run.

use crate::learned::realise_by_gradient;
use crate::{
    ActionMap, AttackError, AttackRng, LearnedAdversary, Objective, Optimizer, ThreatModel,
};
use feint_agents::{DistBatch, Policy};
use feint_envs::{BoxSpace, Space};

/// Bound of each target logit (categorical victims).
pub const TARGET_LOGIT_BOUND: f32 = 3.0;

/// The map from a proposed target to the two-stage perturbation toward it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachableTarget {
    /// The two-stage optimiser: FGSM or PGD(k).
    pub optimizer: Optimizer,
}

impl ReachableTarget {
    /// The target distributions for `actions` (clamped into the action box) given the
    /// victim's clean output (its stds for Gaussian targets).
    fn targets(&self, actions: &[f32], clean: &DistBatch, space: &BoxSpace) -> DistBatch {
        let batch = clean.batch();
        let m = space.len();
        let mut a = actions.to_vec();
        for row in a.chunks_mut(m).take(batch) {
            space.clip(row);
        }
        match clean {
            DistBatch::Gaussian { log_std, dim, .. } => DistBatch::Gaussian {
                mean: a,
                log_std: log_std.clone(),
                dim: *dim,
            },
            DistBatch::Categorical { n, .. } => DistBatch::Categorical { logits: a, n: *n },
        }
    }
}

impl ActionMap for ReachableTarget {
    fn attack(&self) -> &'static str {
        "two-stage-reachable"
    }
    fn action_space(&self, _obs_dim: usize, victim: &dyn Policy) -> Result<BoxSpace, AttackError> {
        match victim.action_space() {
            Space::Box(b) if b.low.iter().chain(&b.high).all(|v| v.is_finite()) => Ok(b.clone()),
            Space::Discrete(n) if *n >= 2 => Ok(BoxSpace::uniform(
                -TARGET_LOGIT_BOUND,
                TARGET_LOGIT_BOUND,
                &[*n],
            )),
            other => Err(AttackError::Unsupported {
                attack: self.attack().into(),
                detail: format!(
                    "victim `{}` acts in {other:?}; a target needs a bounded action box or at \
                     least two actions",
                    victim.name()
                ),
            }),
        }
    }
    fn realise(
        &self,
        clean: &[f32],
        actions: &[f32],
        threat: &ThreatModel,
        victim: &dyn Policy,
        rngs: &mut [AttackRng],
    ) -> Result<Vec<Vec<f32>>, AttackError> {
        let space = self.action_space(victim.obs_dim(), victim)?;
        realise_by_gradient(clean, threat, victim, rngs, self.optimizer.into(), |out| {
            Ok(Objective::TowardDist(
                self.targets(actions, &out.dist, &space),
            ))
        })
    }
    fn target(&self, actions: &[f32], clean: &DistBatch, victim: &dyn Policy) -> Option<DistBatch> {
        let space = self.action_space(victim.obs_dim(), victim).ok()?;
        Some(self.targets(actions, clean, &space))
    }
}

/// The trained reachable-target two-stage attack: train it with
/// [`LearnedAdversary::train_with`] and a [`ReachableTarget`].
pub type ReachableAttack = LearnedAdversary<ReachableTarget>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learned::tests::linear_victim;
    use crate::Norm;
    use rand::{Rng, SeedableRng};

    /// The proposed target becomes the two-stage objective: a Gaussian target's mean is the
    /// action clipped into the victim's box with the victim's own std; at a large ε PGD puts
    /// the victim's mean on a target inside the box (within one step's reach), and a
    /// categorical victim's argmax on the target's.
    #[test]
    fn stage_two_pulls_the_victim_onto_the_proposed_target() {
        let map = ReachableTarget {
            optimizer: Optimizer::Pgd { steps: 20 },
        };
        let v = linear_victim(1, true, 3);
        let space = map.action_space(5, &v).unwrap();
        assert_eq!(
            (space.low.clone(), space.high.clone()),
            (vec![-1.0; 3], vec![1.0; 3])
        );
        let clean = v.forward(&[0.1; 5], 1).dist;
        let DistBatch::Gaussian { mean, log_std, .. } =
            map.targets(&[2.0, -0.3, 0.5], &clean, &space)
        else {
            unreachable!()
        };
        assert_eq!(mean, vec![1.0, -0.3, 0.5]);
        assert_eq!(log_std, vec![-0.5; 3]);

        let threat = ThreatModel::new(Norm::Linf, 3.0).unwrap();
        let mut rng = AttackRng::seed_from_u64(0);
        let target = [0.4, -0.3, 0.2];
        let shown = map
            .realise(
                &[0.1; 5],
                &target,
                &threat,
                &v,
                std::slice::from_mut(&mut rng),
            )
            .unwrap();
        let DistBatch::Gaussian { mean, .. } = v.forward(&shown[0], 1).dist else {
            unreachable!()
        };
        let gap = mean
            .iter()
            .zip(target)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(gap < 0.3, "victim mean {mean:?} vs target {target:?}");

        let c = linear_victim(2, false, 3);
        let mut hits = 0;
        for k in 0..50 {
            let obs: Vec<f32> = (0..5).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let want = k % 3;
            let mut logits = vec![-3.0; 3];
            logits[want] = 3.0;
            let shown = map
                .realise(&obs, &logits, &threat, &c, std::slice::from_mut(&mut rng))
                .unwrap();
            hits += usize::from(c.act(&shown[0]).index() == want);
        }
        assert!(hits >= 45, "argmax on the target in {hits}/50");
    }
}
