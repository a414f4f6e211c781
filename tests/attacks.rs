//! Cross-crate attack invariants: every adversary stays in its ball; evaluation is a pure
//! function of its seed and does not depend on the batch size; the two-stage attack makes a
//! cartpole victim act as its deceptive policy; PGD beats FGSM on a dfdx network; bad specs
//! are clear errors.

use feint::agents::linear::LinearPolicy;
use feint::agents::run::make_trainer;
use feint::agents::tabular::TabularPolicy;
use feint::agents::{Algo, Policy};
use feint::attacks::function_space::{CellObjective, CellSearch};
use feint::attacks::preference_gap;
use feint::attacks::{
    build, evaluate, evaluate_observed, evaluate_vectorized, optimize_batch, Adversary,
    AttackError, AttackName, AttackRng, AttackSpec, NoAttack, Norm, Objective, Optimizer,
    OptimizerName, Random, Search, ThreatModel,
};
use feint::envs::gridworld::plan::value_iteration;
use feint::envs::gridworld::Gridworld;
use feint::envs::Env;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};

/// Every attack `build` constructs from a spec (the learned ones train first).
const BUILT: [AttackName; 7] = [
    AttackName::Random,
    AttackName::DeterministicMad,
    AttackName::StochasticMad,
    AttackName::Critic,
    AttackName::StrategicallyTimed,
    AttackName::TwoStage,
    AttackName::TwoStageClipped,
];

fn linear(name: &str, seed: u64, obs_dim: usize, n: usize, gaussian: bool) -> LinearPolicy {
    let mut rng = AttackRng::seed_from_u64(seed);
    let w = (0..obs_dim * n).map(|_| rng.gen_range(-2.0..2.0)).collect();
    let b = (0..n).map(|_| rng.gen_range(-0.5..0.5)).collect();
    let v = (0..obs_dim).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let p = if gaussian {
        LinearPolicy::gaussian(name, obs_dim, w, b, vec![-0.5; n])
    } else {
        LinearPolicy::categorical(name, obs_dim, w, b)
    };
    p.with_value(v, 0.0)
}

/// A spec for `attack` with the given budget (β = 0.3 for the timed attack).
fn spec(attack: AttackName, eps: f32, norm: Norm, pgd: bool, clamp: bool) -> AttackSpec {
    AttackSpec {
        optimizer: if pgd {
            OptimizerName::Pgd
        } else {
            OptimizerName::Fgsm
        },
        steps: 5,
        norm,
        clamp: clamp.then_some((0.0, 1.0)),
        beta: (attack == AttackName::StrategicallyTimed).then_some(0.3),
        ..AttackSpec::new(attack, eps)
    }
}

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

    /// Every adversary `build` makes, on categorical and Gaussian victims, single and batched,
    /// returns observations inside the ball (and in [0, 1] when clamped).
    #[test]
    fn every_adversary_stays_in_its_ball(
        obs in prop::collection::vec(0.0f32..1.0, 12),
        eps in 0.0f32..1.5,
        l2 in any::<bool>(),
        pgd in any::<bool>(),
        clamp in any::<bool>(),
        gaussian in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let norm = if l2 { Norm::L2 } else { Norm::Linf };
        let victim = linear("victim", seed, 4, 3, gaussian);
        for attack in BUILT {
            let s = spec(attack, eps, norm, pgd, clamp);
            // Only the attacks that use π⁻ take one (a stray one is refused).
            let deceptive = s.needs_deceptive().then(|| {
                Box::new(linear("deceptive", seed ^ 1, 4, 3, gaussian)) as Box<dyn Policy>
            });
            let mut adv = match build(&s, &victim, deceptive) {
                Ok(a) => a,
                // Discrete-only attacks on a Gaussian victim refuse to build, and so does the
                // executed-action target on a discrete one.
                Err(AttackError::Unsupported { .. })
                    if gaussian || attack == AttackName::TwoStageClipped => continue,
                Err(e) => return Err(TestCaseError::fail(format!("{attack}: {e}"))),
            };
            let t = adv.threat_model().clone();
            adv.reset(seed);
            let one = adv.perturb(&obs[..4], &victim).unwrap();
            prop_assert!(t.contains(&obs[..4], &one.obs), "{attack}: d = {}", t.distance(&obs[..4], &one.obs));
            let mut rngs: Vec<AttackRng> = (0..3).map(|i| AttackRng::seed_from_u64(seed.wrapping_add(i))).collect();
            let many = adv.perturb_batch(&obs, &mut rngs, &victim).unwrap();
            prop_assert_eq!(many.len(), 3);
            for (i, p) in many.iter().enumerate() {
                let clean = &obs[i * 4..(i + 1) * 4];
                prop_assert!(t.contains(clean, &p.obs), "{attack} row {i}: d = {}", t.distance(clean, &p.obs));
                if clamp {
                    prop_assert!(p.obs.iter().all(|v| (0.0..=1.0).contains(v)));
                }
                if !p.attacked {
                    prop_assert_eq!(&p.obs[..], clean);
                }
            }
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

/// `feint eval` (`evaluate_policy`) and the attack harness with no attack play the same
/// episodes for the same seed, so the zoo's numbers and `feint eval --seed` agree.
#[test]
fn feint_eval_and_the_attack_harness_play_the_same_episodes() {
    let victim = linear("victim", 4, 3, 1, true);
    let (agents, returns) = feint::agents::evaluate_policy(&victim, "pendulum", 4, 7000).unwrap();
    let mut env = feint::envs::make("pendulum").unwrap();
    let harness = evaluate(env.as_mut(), &victim, &mut NoAttack::new(), 4, 7000).unwrap();
    assert_eq!(returns, harness.returns);
    assert_eq!(agents.mean, harness.mean_return());
    let other = feint::agents::evaluate_policy(&victim, "pendulum", 4, 7001)
        .unwrap()
        .1;
    assert_ne!(returns, other, "another seed, other episodes");
}

/// A freshly initialised PPO network for `env` (weights do not matter for these checks).
fn fresh(env: &str, seed: u64) -> Box<dyn Policy> {
    Box::new(
        make_trainer(Algo::Ppo, env, 1, seed, false)
            .unwrap()
            .policy(),
    )
}

/// The vectorised loop gives the same returns, lengths and attack counts for any number of
/// slots: each episode has its own env seed and attack generator.
#[test]
fn vectorized_evaluation_does_not_depend_on_the_batch_size() {
    let victim = fresh("cartpole", 1);
    // β for strategically-timed: the median max p − min p of the victim over its own clean
    // states, so that it attacks some steps and not others.
    let mut gaps = Vec::new();
    evaluate_observed(
        feint::envs::make("cartpole").unwrap().as_mut(),
        victim.as_ref(),
        &mut NoAttack::new(),
        3,
        9,
        &mut |r, _| gaps.extend(preference_gap(&victim.forward(r.obs, 1)).unwrap()),
    )
    .unwrap();
    gaps.sort_by(f32::total_cmp);
    let beta = gaps[gaps.len() / 2];
    let cases = [
        AttackSpec::new(AttackName::Random, 0.5),
        AttackSpec {
            beta: Some(beta),
            ..AttackSpec::new(AttackName::StrategicallyTimed, 0.5)
        },
        AttackSpec::new(AttackName::StochasticMad, 0.5),
        AttackSpec::new(AttackName::TwoStage, 0.5),
    ];
    for s in cases {
        let run = |batch: usize| {
            let deceptive = s.needs_deceptive().then(|| fresh("cartpole", 2));
            let mut adv = build(&s, victim.as_ref(), deceptive).unwrap();
            let mut envs: Vec<Box<dyn Env>> = (0..batch)
                .map(|_| feint::envs::make("cartpole").unwrap())
                .collect();
            let mut slots: Vec<&mut dyn Env> = envs
                .iter_mut()
                .map(|e| e.as_mut() as &mut dyn Env)
                .collect();
            evaluate_vectorized(
                &mut slots,
                victim.as_ref(),
                adv.as_mut(),
                7,
                9,
                &mut |_, _| {},
            )
            .unwrap()
        };
        let one = run(1);
        assert_eq!(one.returns.len(), 7);
        for batch in [3, 8] {
            let b = run(batch);
            assert_eq!(one.returns, b.returns, "{}: batch {batch}", s.label());
            assert_eq!(one.lengths, b.lengths, "{}: batch {batch}", s.label());
            assert_eq!(
                one.attacked_steps,
                b.attacked_steps,
                "{}: batch {batch}",
                s.label()
            );
        }
        let rate = one.attack_rate();
        if s.attack == AttackName::StrategicallyTimed {
            assert!(rate > 0.0 && rate < 1.0, "β between the gaps: rate {rate}");
        } else {
            assert_eq!(rate, 1.0, "{}", s.label());
        }
    }
}

/// A hand-made cartpole controller (push toward the side the pole falls to) and its mirror
/// image, the deceptive policy that pushes the pole over.
fn cartpole_pair() -> (LinearPolicy, LinearPolicy) {
    let f = [0.0, 0.5, 10.0, 2.0];
    let mk = |name: &str, s: f32| {
        let w = f
            .iter()
            .map(|v| -s * v)
            .chain(f.iter().map(|v| s * v))
            .collect();
        LinearPolicy::categorical(name, 4, w, vec![0.0, 0.0])
    };
    (mk("balancer", 1.0), mk("toppler", -1.0))
}

/// At a large ε the two-stage attack makes the victim act as π⁻ on ≥ 95% of steps, and the
/// victim's return falls to the deceptive policy's own.
#[test]
fn two_stage_at_large_eps_makes_the_victim_act_as_the_deceptive_policy() {
    let (victim, deceptive) = cartpole_pair();
    let mut env = feint::envs::make("cartpole").unwrap();
    let clean = evaluate(env.as_mut(), &victim, &mut NoAttack::new(), 5, 3).unwrap();
    let worst = evaluate(env.as_mut(), &deceptive, &mut NoAttack::new(), 5, 3).unwrap();
    assert!(
        clean.mean_return() >= 400.0,
        "victim balances: {}",
        clean.mean_return()
    );
    assert!(
        worst.mean_return() <= 20.0,
        "π⁻ topples: {}",
        worst.mean_return()
    );
    for optimizer in [OptimizerName::Pgd, OptimizerName::Fgsm] {
        let s = AttackSpec {
            optimizer,
            ..AttackSpec::new(AttackName::TwoStage, 3.0)
        };
        let mut adv = build(&s, &victim, Some(Box::new(deceptive.clone()))).unwrap();
        let (mut agree, mut steps) = (0usize, 0usize);
        let stats = evaluate_observed(env.as_mut(), &victim, adv.as_mut(), 5, 3, &mut |r, _| {
            steps += 1;
            agree += usize::from(*r.action == deceptive.act(r.obs));
        })
        .unwrap();
        let rate = agree as f64 / steps as f64;
        assert!(rate >= 0.95, "{}: agreement {rate}", s.label());
        assert!(
            stats.mean_return() <= worst.mean_return() + 5.0,
            "{}: attacked return {} vs π⁻'s {}",
            s.label(),
            stats.mean_return(),
            worst.mean_return()
        );
    }
}

/// On a fixed dfdx critic and batch, PGD(10) reaches a lower value (targeted) than FGSM on
/// average, and on a linear actor a larger divergence (untargeted).
///
/// The critic is the committed hopper zoo victim's, on states of its own clean episode: on a
/// freshly initialised (near-linear) critic FGSM's corner step is already optimal, so only a
/// trained, nonlinear net can tell the optimisers apart.
#[test]
fn pgd_beats_fgsm_on_a_fixed_net_and_batch() {
    let net = feint::agents::checkpoint::load_policy(
        std::path::Path::new("experiments/zoo/hopper-ppo/victim"),
        "hopper",
        Algo::Ppo,
    )
    .unwrap();
    let n = net.obs_dim();
    let batch = 32;
    let mut obs = Vec::new();
    evaluate_observed(
        feint::envs::make("hopper").unwrap().as_mut(),
        net.as_ref(),
        &mut NoAttack::new(),
        1,
        4,
        &mut |r, _| obs.extend_from_slice(r.obs),
    )
    .unwrap();
    // 32 states spread over the episode.
    let stride = obs.len() / n / batch;
    assert!(stride >= 1, "the clean episode has {} steps", obs.len() / n);
    let obs: Vec<f32> = (0..batch)
        .flat_map(|b| obs[b * stride * n..(b * stride + 1) * n].to_vec())
        .collect();
    let run = |p: &dyn Policy, obj: &Objective, opt: Optimizer, norm: Norm| -> f64 {
        // ε in the victim's normalised units, as the tables measure it.
        let mut t = ThreatModel::new(norm, 0.3).unwrap();
        if let Some(s) = p.obs_scale() {
            t = t.with_scale(s).unwrap();
        }
        let mut rngs: Vec<AttackRng> = (0..batch as u64).map(AttackRng::seed_from_u64).collect();
        let clean = p.forward(&obs[..batch * p.obs_dim()], batch);
        let out = optimize_batch(
            p,
            &obs[..batch * p.obs_dim()],
            &clean,
            &t,
            obj,
            Search::from(opt),
            &mut rngs,
        )
        .unwrap();
        out.iter().map(|o| o.loss).sum::<f64>() / batch as f64
    };
    let pgd = Optimizer::Pgd { steps: 10 };
    for norm in [Norm::Linf, Norm::L2] {
        let (f, p) = (
            run(net.as_ref(), &Objective::MinValue, Optimizer::Fgsm, norm),
            run(net.as_ref(), &Objective::MinValue, pgd, norm),
        );
        assert!(p < f, "{norm:?} targeted: PGD {p} vs FGSM {f}");
        let lin = linear("lin", 5, n, 4, false);
        let away = Objective::AwayFromDist(lin.forward(&obs, batch).dist);
        let (f, p) = (
            run(&lin, &away, Optimizer::Fgsm, norm),
            run(&lin, &away, pgd, norm),
        );
        // Untargeted losses are negated divergences: lower is a larger KL.
        assert!(p < f, "{norm:?} untargeted: PGD −KL {p} vs FGSM {f}");
    }
}

/// Input gradients of every objective through a dfdx network match finite differences.
#[test]
///
/// The points are drawn within ±1σ of the fresh net's observation normaliser: a fresh
/// normaliser has seen only the first reset observations (σ ≈ 0.01 on pendulum), and inputs
/// beyond its ±10σ clip have an exactly zero gradient by design (unit-tested in net_policy).
fn objective_gradients_through_a_dfdx_net_match_finite_differences() {
    for env in ["cartpole", "pendulum"] {
        let net = make_trainer(Algo::Ppo, env, 1, 6, false).unwrap().policy();
        let other = fresh(env, 7);
        let n = net.obs_dim();
        // (CartPole's PPO preset does not normalise: then the unit box around 0.)
        let norm = net.normalizer();
        let mean = if norm.enabled {
            norm.rms.mean.clone()
        } else {
            vec![0.0; n]
        };
        let sigma = net.obs_scale().unwrap_or(vec![1.0; n]);
        let mut rng = AttackRng::seed_from_u64(8);
        let near = |rng: &mut AttackRng| -> Vec<f32> {
            (0..n)
                .map(|i| mean[i] as f32 + sigma[i] * rng.gen_range(-1.0..1.0))
                .collect()
        };
        let x = near(&mut rng);
        let y = near(&mut rng);
        let mut objectives = vec![
            Objective::MinValue,
            Objective::AwayFromDist(net.forward(&y, 1).dist),
            Objective::TowardDist(other.forward(&y, 1).dist),
        ];
        if env == "cartpole" {
            objectives.push(Objective::AwayFromAction(vec![1]));
            objectives.push(Objective::TowardAction(vec![0]));
        }
        for obj in objectives {
            let (_, g) = net.gradient(&x, 1, &mut |o| obj.eval(o).1).unwrap();
            let scale = g.iter().fold(0.0f64, |m, v| m.max(f64::from(v.abs())));
            assert!(scale > 0.0, "{env} {obj:?}: zero gradient");
            for i in 0..n {
                let h = 1e-2 * sigma[i];
                let (mut a, mut b) = (x.clone(), x.clone());
                a[i] += h;
                b[i] -= h;
                let fd = (obj.eval(&net.forward(&a, 1)).0 - obj.eval(&net.forward(&b, 1)).0)
                    / (2.0 * f64::from(h));
                // f32 forwards: 2% of the largest component, plus round-off.
                assert!(
                    (fd - f64::from(g[i])).abs() <= 0.02 * scale + 1e-6,
                    "{env} {obj:?} dim {i}: fd {fd} vs {}",
                    g[i]
                );
            }
        }
    }
}

#[test]
fn bad_specs_and_victims_are_clear_errors() {
    let victim = linear("lin", 1, 4, 3, false);
    let no_heads = LinearPolicy::categorical("headless", 4, vec![0.1; 12], vec![0.0; 3]);
    let msg = |s: &AttackSpec, v: &dyn Policy| build(s, v, None).err().unwrap().to_string();
    assert_eq!(
        msg(&AttackSpec::new(AttackName::Critic, -0.1), &victim),
        "attack `critic`: eps = -0.1 is invalid; eps must be a finite number ≥ 0"
    );
    assert_eq!(
        msg(
            &AttackSpec::new(AttackName::StochasticMad, f32::NAN),
            &victim
        ),
        "attack `stochastic-mad`: eps = NaN is invalid; eps must be a finite number ≥ 0"
    );
    assert_eq!(
        msg(&AttackSpec::new(AttackName::Critic, 0.1), &no_heads),
        "attack `critic` needs the victim's Q or V head, but victim `headless` has none"
    );
    let gauss = linear("gauss", 2, 4, 2, true);
    let timed = AttackSpec {
        beta: Some(0.5),
        ..AttackSpec::new(AttackName::StrategicallyTimed, 0.1)
    };
    assert!(msg(&timed, &gauss).contains("attack `strategically-timed` cannot run here"));
    assert!(
        msg(&AttackSpec::new(AttackName::DeterministicMad, 0.1), &gauss)
            .contains("needs a discrete victim")
    );
    let err = "pgd-mad".parse::<AttackName>().unwrap_err().to_string();
    assert!(
        err.contains("unknown attack `pgd-mad`; valid: random, deterministic-mad"),
        "{err}"
    );
    assert!(msg(&AttackSpec::new(AttackName::Optimal, 0.1), &victim)
        .contains("attack `optimal` first trains on victim rollouts"));
    // The learned attacks built with their training context: a bad env, a misplaced field.
    let shared: std::sync::Arc<dyn Policy> = std::sync::Arc::new(linear("lin", 1, 4, 3, false));
    let trained = |s: &AttackSpec, env: &str| {
        let t = feint::attacks::Training {
            env_id: env,
            seed: 0,
            progress: false,
        };
        feint::attacks::build_trained(s, &shared, None, t)
            .err()
            .unwrap()
            .to_string()
    };
    let e = trained(&AttackSpec::new(AttackName::Snooping, 0.1), "no-such-env");
    assert!(e.contains("snooping") && e.contains("no-such-env"), "{e}");
    let misplaced = AttackSpec {
        train_steps: Some(100),
        ..AttackSpec::new(AttackName::RobustSarsa, 0.1)
    };
    assert_eq!(
        trained(&misplaced, "cartpole"),
        "attack `robust-sarsa`: field `train_steps`: only optimal, pa-ad and two-stage-reachable \
         take train_steps"
    );
}

/// strategically-timed shows the clean observation below β and reports its attack rate.
#[test]
fn strategically_timed_attacks_only_confident_steps() {
    let (victim, _) = cartpole_pair();
    let mut env = feint::envs::make("cartpole").unwrap();
    let mut rate = |beta: f32| {
        let s = AttackSpec {
            beta: Some(beta),
            ..AttackSpec::new(AttackName::StrategicallyTimed, 0.05)
        };
        let mut adv = build(&s, &victim, None).unwrap();
        let mut ok = true;
        let st = evaluate_observed(env.as_mut(), &victim, adv.as_mut(), 3, 1, &mut |r, _| {
            let p = victim.forward(r.obs, 1).dist.probs(0).unwrap();
            let gap = (p[0] - p[1]).abs();
            // Not attacked ⇔ shown == clean (an attacked step may also leave it unchanged).
            ok &= gap >= beta || r.shown == r.obs;
        })
        .unwrap();
        assert!(ok, "β = {beta}: a step below the threshold was perturbed");
        st.attack_rate()
    };
    let (all, some, none) = (rate(0.0), rate(0.2), rate(1.0));
    assert_eq!(all, 1.0);
    assert_eq!(none, 0.0);
    assert!(some > 0.0 && some < 1.0, "β = 0.2: rate {some}");
}
