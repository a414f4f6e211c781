//! Cross-crate attack invariants: every adversary stays in its ball; evaluation is a pure
//! function of its seed.

use feint::agents::tabular::TabularPolicy;
use feint::attacks::function_space::{CellObjective, CellSearch};
use feint::attacks::{evaluate, Adversary, NoAttack, Norm, Random, ThreatModel};
use feint::envs::gridworld::plan::value_iteration;
use feint::envs::gridworld::Gridworld;
use proptest::prelude::*;

/// A policy that is never asked anything (the random adversary ignores the victim).
fn dummy_victim(dim: usize) -> TabularPolicy {
    TabularPolicy::new("dummy", dim, 2, vec![0.0, 1.0], None, Box::new(|_| 0))
}

fn grid_victim(grid: &Gridworld) -> TabularPolicy {
    let q = value_iteration(grid, 0.9, 1.0);
    let g = grid.clone();
    TabularPolicy::boltzmann(
        "victim",
        2,
        4,
        &q.q,
        0.1,
        Box::new(move |o| g.nearest_cell(o)),
    )
}

proptest! {
    #[test]
    fn random_adversary_stays_in_its_ball(
        obs in prop::collection::vec(0.0f32..1.0, 1..64),
        eps in 0.0f32..2.0,
        l2 in any::<bool>(),
        pixels in any::<bool>(),
        scaled in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let norm = if l2 { Norm::L2 } else { Norm::Linf };
        let mut t = ThreatModel::new(norm, eps).unwrap();
        if pixels { t = t.with_clamp(0.0, 1.0); }
        if scaled { t = t.with_scale(obs.iter().map(|v| 0.5 + v).collect()).unwrap(); }
        let mut adv = Random::new(t.clone());
        adv.reset(seed);
        let victim = dummy_victim(obs.len());
        for _ in 0..4 {
            let p = adv.perturb(&obs, &victim).unwrap();
            prop_assert!(t.contains(&obs, &p.obs), "{:?} left the ball: d = {}", norm, t.distance(&obs, &p.obs));
        }
    }

    #[test]
    fn projection_always_lands_in_the_ball(
        clean in prop::collection::vec(0.0f32..1.0, 1..32),
        noise in prop::collection::vec(-5.0f32..5.0, 32),
        eps in 0.0f32..1.0,
        l2 in any::<bool>(),
    ) {
        let t = ThreatModel::new(if l2 { Norm::L2 } else { Norm::Linf }, eps).unwrap().with_clamp(0.0, 1.0);
        let mut x: Vec<f32> = clean.iter().zip(&noise).map(|(c, n)| c + n).collect();
        t.project(&clean, &mut x);
        prop_assert!(t.contains(&clean, &x));
    }

    #[test]
    fn cell_search_adversaries_stay_in_their_ball(eps in 0u8..4, start_row in 0usize..3, start_col in 0usize..5) {
        let grid = Gridworld::prop1();
        let victim = grid_victim(&grid);
        let cell = start_row * grid.width + start_col;
        prop_assume!(grid.states().contains(&cell));
        for objective in [CellObjective::Untargeted, CellObjective::Pessimistic] {
            let mut adv = CellSearch::new("x", grid.clone(), f32::from(eps), objective).unwrap();
            let obs = grid.obs_of_cell(cell);
            let p = adv.perturb(&obs, &victim).unwrap();
            prop_assert!(adv.threat_model().contains(&obs, &p.obs));
        }
    }
}

#[test]
fn evaluation_is_a_pure_function_of_its_seed() {
    let grid = Gridworld::prop1();
    let victim = grid_victim(&grid);
    let run = |seed: u64| {
        let mut env = feint::envs::make("gridworld-prop1").unwrap();
        let mut adv = Random::new(ThreatModel::new(Norm::Linf, 1.0).unwrap());
        evaluate(env.as_mut(), &victim, &mut adv, 20, seed).unwrap()
    };
    let (a, b, c) = (run(3), run(3), run(4));
    assert_eq!(a.returns, b.returns);
    assert_eq!(a.lengths, b.lengths);
    assert_eq!(a.returns.len(), 20);
    assert_ne!(
        (a.returns.clone(), a.lengths.clone()),
        (c.returns, c.lengths),
        "another seed, other noise"
    );
    let mut env = feint::envs::make("gridworld-prop1").unwrap();
    let clean = evaluate(env.as_mut(), &victim, &mut NoAttack::new(), 3, 0).unwrap();
    assert_eq!(clean.returns, vec![1.0; 3]);
    assert_eq!(clean.lengths, vec![6; 3]);
    assert_eq!(clean.attack_rate(), 0.0);
}
