//! `pa-ad` (Sun et al., ICLR 2022, "Who is the strongest enemy?"): a *director* learns, by
//! PPO on `−r`, a direction `d` in the victim's policy space at each clean state, and an
//! *actor* realises it with a gradient step in the ε-ball.
//!
//! - Director action `a`: for a Gaussian victim over `m`-vectors, `d = a ∈ [−3, 3]ᵐ` (a
//!   direction for the mean); for a categorical victim over `n` actions, `a ∈ [−3, 3]ⁿ⁻¹` and
//!   `d = [a, −Σa]`, a vector on the probability simplex's tangent space (sums to zero), as
//!   the reference's `p = [a, −sum(a)]`. `d` is normalised to unit length per row; the
//!   objective's cosine is scale-invariant, so this changes nothing but makes `d` a
//!   direction (the reference normalises A2C directions by the whole batch's norm, which is
//!   the same up to a positive factor, and DQN directions not at all).
//! - Actor: maximise `cos(Δ, d) + ‖Δ‖₂` with `Δ = f(s + δ) − sg[f(s)]`, `f` the victim's
//!   Gaussian mean, action probabilities (A2C/PPO) or `softmax(Q)` (DQN), over the ball
//!   ([`Objective::AlongDirection`]), by the shared FGSM/PGD optimiser started at the clean
//!   observation ([`Start::Clean`]), as the reference Atari actor: there the step is along
//!   `J^T d` ([`crate::direction_loss`] at `Δ = 0`), the first-order best move toward `d`.
//!   The reference MuJoCo actor instead reads FGSM's gradient at a random start within
//!   `ε/10`. That was measured weaker (it was this module's first version): on hopper's zoo
//!   victim (ε = 0.075, 300k director steps, FGSM, 10 episodes, seed 0) 59.7 ± 2.0 against
//!   44.1 ± 1.4 from the clean start; on the linear test victims a lower objective (FGSM
//!   1.21 vs 1.41) and `Δ` against `d` in 3% of rows; and on a two-action victim (CartPole)
//!   it fails outright: `Δ` can only be `±d`, the cosine's gradient vanishes on the wrong
//!   side and the norm term pushes further the wrong way (8k director steps: 500, no effect,
//!   vs 129 from the clean start).
//!   This is the paper's intent: the actor *ascends* the alignment. The reference MuJoCo code
//!   applies `+sign(∇loss)` to `loss = −(cos + ‖Δ‖)`, which descends it (see
//!   `shared/reference/robust.md` §3); the Atari actor ascends, as here.
//!
//! The director trains through the learned adversaries' MDP ([`crate::AdversaryEnv`]) with the
//! same PPO and step budget as `optimal` ([`crate::OptimalConfig`]; the tables give both the
//! profile's `optimal_steps`). Each MDP step costs one actor run (FGSM: one victim gradient
//! call and two forwards; PGD(k): k gradient calls).

use crate::learned::realise_by_gradient;
use crate::{
    ActionMap, AttackError, AttackRng, LearnedAdversary, Objective, Optimizer, Search, Start,
    ThreatModel,
};
use feint_agents::Policy;
use feint_envs::{BoxSpace, Space};

/// Bound of each element of the director's action box.
pub const DIRECTION_BOUND: f32 = 3.0;

/// PA-AD's actor: the map from a director action to the observation shown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaAdActor {
    /// FGSM or PGD(k), both from the clean observation.
    pub optimizer: Optimizer,
}

/// Per-row unit directions in the victim's policy space from director actions (see the
/// module docs): `a` itself (Gaussian victims) or `[a, −Σa]` (categorical victims, `n`
/// actions); a zero direction stays zero.
pub fn directions(actions: &[f32], victim_space: &Space) -> Vec<f32> {
    let (m, categorical) = match victim_space {
        Space::Discrete(n) => (n.saturating_sub(1).max(1), true),
        Space::Box(b) => (b.len().max(1), false),
    };
    let mut out = Vec::with_capacity(actions.len() / m * (m + usize::from(categorical)));
    for a in actions.chunks(m) {
        let mut d = a.to_vec();
        if categorical {
            d.push(-a.iter().sum::<f32>());
        }
        let norm = d.iter().map(|v| v * v).sum::<f32>().sqrt();
        if norm > 0.0 && norm.is_finite() {
            d.iter_mut().for_each(|v| *v /= norm);
        }
        out.extend(d);
    }
    out
}

impl ActionMap for PaAdActor {
    fn attack(&self) -> &'static str {
        "pa-ad"
    }
    fn action_space(&self, _obs_dim: usize, victim: &dyn Policy) -> Result<BoxSpace, AttackError> {
        let m = match victim.action_space() {
            Space::Discrete(n) if *n >= 2 => n - 1,
            Space::Box(b) if !b.is_empty() => b.len(),
            other => {
                return Err(AttackError::Unsupported {
                    attack: self.attack().into(),
                    detail: format!(
                        "victim `{}` acts in {other:?}; a direction needs at least two actions \
                         or one action dimension",
                        victim.name()
                    ),
                })
            }
        };
        Ok(BoxSpace::uniform(-DIRECTION_BOUND, DIRECTION_BOUND, &[m]))
    }
    fn realise(
        &self,
        clean: &[f32],
        actions: &[f32],
        threat: &ThreatModel,
        victim: &dyn Policy,
        rngs: &mut [AttackRng],
    ) -> Result<Vec<Vec<f32>>, AttackError> {
        let search = Search {
            optimizer: self.optimizer,
            sgld_noise: None,
            start: Start::Clean,
        };
        realise_by_gradient(clean, threat, victim, rngs, search, |out| {
            Ok(Objective::AlongDirection {
                clean: out.dist.clone(),
                directions: directions(actions, victim.action_space()),
            })
        })
    }
}

/// The trained PA-AD attack (director + actor): train it with
/// [`LearnedAdversary::train_with`] and a [`PaAdActor`].
pub type PaAdAttack = LearnedAdversary<PaAdActor>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learned::tests::linear_victim;
    use crate::Norm;
    use feint_agents::linear::LinearPolicy;
    use feint_agents::DistBatch;
    use rand::{Rng, SeedableRng};

    /// `cos(Δ, d) + ‖Δ‖` at the shown observations (0 at the clean ones).
    fn alignment(v: &LinearPolicy, clean: &[f32], shown: &[f32], d: &[f32], rows: usize) -> f64 {
        let obj = Objective::AlongDirection {
            clean: v.forward(clean, rows).dist,
            directions: d.to_vec(),
        };
        -obj.eval(&v.forward(shown, rows)).0
    }

    #[test]
    fn directions_are_unit_and_categorical_ones_sum_to_zero() {
        let d = directions(&[0.3, -1.2, 0.0, 0.0], &Space::Discrete(3));
        assert_eq!(d.len(), 6);
        let row = &d[..3];
        assert!(row.iter().sum::<f32>().abs() < 1e-6, "{row:?}");
        assert!((row.iter().map(|v| v * v).sum::<f32>() - 1.0).abs() < 1e-6);
        assert!((row[2] - 0.9 / (0.09f32 + 1.44 + 0.81).sqrt()).abs() < 1e-6);
        assert_eq!(&d[3..], &[0.0, 0.0, 0.0], "a zero direction stays zero");
        let g = directions(&[3.0, 4.0], &Space::Box(BoxSpace::uniform(-1.0, 1.0, &[2])));
        assert_eq!(g, vec![0.6, 0.8]);
    }

    /// The actor *ascends* `cos(Δ, d) + ‖Δ‖` (the paper's intent, not the MuJoCo reference's
    /// inverted sign): on 200 random rows per case it beats the clean observation (0) and a
    /// random point of the ball on average, and `Δ` points along `d` (mean cosine > 0.5, and
    /// a positive cosine in ≥ 99% of the rows), for FGSM and PGD, Gaussian and categorical (three and two actions) victims, ℓ∞ and ℓ2.
    #[test]
    fn the_actor_increases_alignment_with_the_direction() {
        let mut rng = AttackRng::seed_from_u64(9);
        for (gaussian, n) in [(true, 3), (false, 3), (false, 2)] {
            let v = linear_victim(3, gaussian, n);
            let m = if gaussian { n } else { n - 1 };
            for norm in [Norm::Linf, Norm::L2] {
                let threat = ThreatModel::new(norm, 0.2).unwrap();
                for optimizer in [Optimizer::Fgsm, Optimizer::Pgd { steps: 10 }] {
                    let actor = PaAdActor { optimizer };
                    let rows = 200;
                    let clean: Vec<f32> = (0..rows * 5).map(|_| rng.gen_range(-1.0..1.0)).collect();
                    let a: Vec<f32> = (0..rows * m).map(|_| rng.gen_range(-3.0..3.0)).collect();
                    let d = directions(&a, v.action_space());
                    let mut rngs: Vec<AttackRng> =
                        (0..rows as u64).map(AttackRng::seed_from_u64).collect();
                    let shown: Vec<f32> = actor
                        .realise(&clean, &a, &threat, &v, &mut rngs)
                        .unwrap()
                        .concat();
                    let mut random = clean.clone();
                    for row in random.chunks_mut(5) {
                        let c = row.to_vec();
                        row.iter_mut().for_each(|x| *x += rng.gen_range(-0.2..0.2));
                        threat.project(&c, row);
                    }
                    let attacked = alignment(&v, &clean, &shown, &d, rows) / rows as f64;
                    let noise = alignment(&v, &clean, &random, &d, rows) / rows as f64;
                    let case = format!("gaussian {gaussian} n {n} {norm:?} {}", optimizer.name());
                    assert!(attacked > 0.5, "{case}: {attacked}");
                    assert!(
                        attacked > noise + 0.3,
                        "{case}: {attacked} vs random {noise}"
                    );
                    // The cosine alone: Δ is along d, not against it.
                    let (pc, ps) = (v.forward(&clean, rows).dist, v.forward(&shown, rows).dist);
                    let (mut cos, mut along) = (0.0, 0);
                    for i in 0..rows {
                        let (c, s) = match (&pc, &ps) {
                            (
                                DistBatch::Gaussian { mean: c, .. },
                                DistBatch::Gaussian { mean: s, .. },
                            ) => (
                                c[i * n..(i + 1) * n].to_vec(),
                                s[i * n..(i + 1) * n].to_vec(),
                            ),
                            _ => (pc.probs(i).unwrap(), ps.probs(i).unwrap()),
                        };
                        let delta: Vec<f32> = s.iter().zip(&c).map(|(a, b)| a - b).collect();
                        let dd = &d[i * n..(i + 1) * n];
                        let dot: f32 = delta.iter().zip(dd).map(|(a, b)| a * b).sum();
                        let nn = delta.iter().map(|x| x * x).sum::<f32>().sqrt();
                        cos += f64::from(dot / nn.max(1e-12));
                        along += usize::from(dot > 0.0);
                    }
                    let cos = cos / rows as f64;
                    eprintln!(
                        "{case}: objective {attacked:.3} (random {noise:.3}), cos {cos:.3}, \
                         along d in {along}/{rows}"
                    );
                    assert!(cos > 0.5, "{case}: mean cos {cos}");
                    // Measured 200/200 in every case. From the MuJoCo reference's random start
                    // the Gaussian victim had 194/200 and the two-action victim's mean cosine
                    // fell to 0.48.
                    assert!(along >= 198, "{case}: Δ along d in {along}/{rows} rows");
                }
            }
        }
    }
}
