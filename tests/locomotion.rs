//! Cross-crate tests for the locomotion envs: `check_env` over all four, reward = sum of its
//! terms, termination rules, truncation at 1000, bitwise determinism, no NaN under extreme
//! actions, reset noise, filmstrips.

use feint_envs::locomotion::{
    self, ant_healthy, filmstrip, hopper_healthy, walker_healthy, AntEnv, PlanarEnv, IDS,
};
use feint_envs::{check_env, make, Action, Env};

/// A tiny xorshift64* stream for test actions (the root crate has no `rand_chacha`).
struct Xs(u64);

impl Xs {
    fn unit(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let u = (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32 / (1u64 << 24) as f32;
        2.0 * u - 1.0
    }
    fn action(&mut self, n: usize, scale: f32) -> Action {
        Action::Continuous((0..n).map(|_| scale * self.unit()).collect())
    }
}

fn act_dim(env: &dyn Env) -> usize {
    env.action_space().flat_dim()
}

#[test]
fn registry_and_check_env_cover_all_four() {
    assert_eq!(IDS, &["hopper", "walker2d", "halfcheetah", "ant"]);
    for (id, nobs, nact) in [
        ("hopper", 11, 3),
        ("walker2d", 17, 6),
        ("halfcheetah", 17, 6),
        ("ant", 27, 8),
    ] {
        let mut env = make(id).unwrap();
        assert_eq!(env.id(), id);
        assert_eq!(env.observation_space().len(), nobs, "{id}");
        assert_eq!(act_dim(env.as_ref()), nact, "{id}");
        check_env(env.as_mut(), 7, 300).unwrap_or_else(|e| panic!("{e}"));
    }
    assert!(locomotion::make("hopper-v5").is_none());
}

#[test]
fn reward_is_the_sum_of_its_documented_terms() {
    let mut rng = Xs(11);
    let mut planar = [
        PlanarEnv::hopper(),
        PlanarEnv::walker2d(),
        PlanarEnv::halfcheetah(),
    ];
    let weights = [(1e-3, 1.0), (1e-3, 1.0), (0.1, 0.0)];
    for (env, (ctrl_w, healthy_w)) in planar.iter_mut().zip(weights) {
        env.reset(3);
        for t in 0..60 {
            let x0 = env.qpos()[0];
            // Some actions out of range: the cost uses the raw action.
            let a = rng.action(act_dim(env), if t % 2 == 0 { 1.0 } else { 3.0 });
            let Action::Continuous(raw) = &a else {
                unreachable!()
            };
            let s = env.step(&a).unwrap();
            let info = *env.info();
            let cost: f64 = raw.iter().map(|&x| f64::from(x) * f64::from(x)).sum();
            let v = (env.qpos()[0] - x0) / env.dt();
            assert!(
                (info.reward_ctrl + ctrl_w * cost).abs() < 1e-12,
                "{}",
                env.id()
            );
            assert!((info.x_velocity - v).abs() < 1e-9, "{}", env.id());
            assert_eq!(info.reward_forward, info.x_velocity);
            let survive = if info.healthy { healthy_w } else { 0.0 };
            assert_eq!(info.reward_survive, survive, "{}", env.id());
            assert_eq!(
                s.reward,
                info.reward_forward + info.reward_survive + info.reward_ctrl
            );
            if s.terminated {
                break;
            }
        }
    }
    let mut ant = AntEnv::new();
    ant.reset(3);
    for _ in 0..60 {
        let x0 = ant.qpos()[0];
        let a = rng.action(8, 2.0);
        let Action::Continuous(raw) = &a else {
            unreachable!()
        };
        let s = ant.step(&a).unwrap();
        let info = *ant.info();
        let cost: f64 = raw.iter().map(|&x| f64::from(x) * f64::from(x)).sum();
        assert!((info.reward_ctrl + 0.5 * cost).abs() < 1e-12);
        assert!((info.x_velocity - (ant.qpos()[0] - x0) / ant.dt()).abs() < 1e-9);
        assert!((ant.dt() - 0.05).abs() < 1e-12);
        assert_eq!(
            s.reward,
            info.reward_forward + info.reward_survive + info.reward_ctrl
        );
        if s.terminated {
            break;
        }
    }
}

#[test]
fn termination_fires_exactly_when_the_health_rule_fails() {
    type Rule = fn(&[f64], &[f64]) -> bool;
    let mut rng = Xs(5);
    let mut planar: [(PlanarEnv, Rule); 2] = [
        (PlanarEnv::hopper(), hopper_healthy),
        (PlanarEnv::walker2d(), walker_healthy),
    ];
    for (env, rule) in planar.iter_mut() {
        let mut ended = 0;
        for ep in 0..10 {
            env.reset(ep);
            for _ in 0..1000 {
                let n = act_dim(env);
                let s = env.step(&rng.action(n, 1.0)).unwrap();
                assert_eq!(s.terminated, !rule(env.qpos(), env.qvel()), "{}", env.id());
                if s.terminated {
                    ended += 1;
                    let (z, a) = (env.qpos()[1], env.qpos()[2]);
                    let outside = if env.id() == "hopper" {
                        z <= 0.7 || a.abs() >= 0.2
                    } else {
                        z <= 0.8 || z >= 2.0 || a.abs() >= 1.0
                    };
                    assert!(outside, "{} ended at z={z} angle={a}", env.id());
                    let rest = s.reward - env.info().reward_forward - env.info().reward_ctrl;
                    assert!(
                        rest.abs() < 1e-12,
                        "no healthy reward on the terminal step: {rest}"
                    );
                    break;
                }
            }
        }
        // Random policies fall within a few dozen steps (Gymnasium: 22 ± 9).
        assert_eq!(ended, 10, "{}", env.id());
    }
    let mut ant = AntEnv::new();
    for ep in 0..3 {
        ant.reset(ep);
        for _ in 0..300 {
            let s = ant.step(&rng.action(8, 1.0)).unwrap();
            assert_eq!(s.terminated, !ant_healthy(ant.qpos(), ant.qvel()));
            if s.terminated {
                let z = ant.qpos()[2];
                assert!(!(0.2..=1.0).contains(&z), "ant ended at z={z}");
                break;
            }
        }
    }
}

#[test]
fn truncation_at_1000_steps() {
    for id in ["halfcheetah", "ant"] {
        let mut env = make(id).unwrap();
        env.reset(0);
        let zero = Action::Continuous(vec![0.0; act_dim(env.as_ref())]);
        for t in 1..=1000 {
            let s = env.step(&zero).unwrap();
            assert!(!s.terminated, "{id} terminated at {t}");
            assert_eq!(s.truncated, t == 1000, "{id} step {t}");
        }
    }
}

/// The bits of every observation and reward of a 200-step random rollout (seed 42, resets
/// at 43).
fn rollout_bits(id: &str) -> Vec<u32> {
    let mut env = make(id).unwrap();
    let mut rng = Xs(99);
    let mut trace = Vec::new();
    let mut obs = env.reset(42);
    trace.extend(obs.iter().map(|x| x.to_bits()));
    for _ in 0..200 {
        let s = env.step(&rng.action(act_dim(env.as_ref()), 1.0)).unwrap();
        let done = s.done();
        trace.push(s.reward.to_bits() as u32);
        trace.push((s.reward.to_bits() >> 32) as u32);
        obs = s.obs;
        trace.extend(obs.iter().map(|x| x.to_bits()));
        if done {
            obs = env.reset(43);
            trace.extend(obs.iter().map(|x| x.to_bits()));
        }
    }
    trace
}

/// FNV-1a over the words.
fn fnv1a(words: &[u32]) -> u64 {
    words
        .iter()
        .flat_map(|w| w.to_le_bytes())
        .fold(0xcbf2_9ce4_8422_2325, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        })
}

#[test]
fn same_seed_and_actions_give_bitwise_identical_rollouts() {
    for id in IDS {
        assert_eq!(rollout_bits(id), rollout_bits(id), "{id}");
    }
}

/// The physics is pinned: a build setting, a dependency bump or a refactor that changes any
/// bit of these rollouts changes what every committed victim and figure was computed on, so
/// it must be a deliberate change (update the fingerprint, retrain, rerun the figures).
#[test]
fn rollouts_match_their_pinned_fingerprints() {
    let pinned = [
        ("hopper", 0xaadb_f1de_0a62_de42),
        ("walker2d", 0x270b_a026_6384_80e0),
        ("halfcheetah", 0xf45e_a18d_765f_1686),
        ("ant", 0xba25_e14f_e27f_a002),
    ];
    let got: Vec<(&str, u64)> = pinned
        .iter()
        .map(|&(id, _)| (id, fnv1a(&rollout_bits(id))))
        .collect();
    assert_eq!(got, pinned, "fingerprints {got:x?}");
}

#[test]
fn no_nan_over_100k_extreme_random_steps() {
    let mut rng = Xs(2024);
    let mut total = 0;
    // 100k steps in all, 25k per env.
    for (id, steps) in [
        ("hopper", 25_000),
        ("walker2d", 25_000),
        ("halfcheetah", 25_000),
        ("ant", 25_000),
    ] {
        let mut env = make(id).unwrap();
        let n = act_dim(env.as_ref());
        let mut seed = 0;
        env.reset(seed);
        for t in 0..steps {
            // Three regimes: uniform in ±1, bang-bang ±1, and ±10 (clipped to ±1).
            let a = match (t / 500) % 3 {
                0 => rng.action(n, 1.0),
                1 => Action::Continuous((0..n).map(|_| rng.unit().signum()).collect()),
                _ => Action::Continuous((0..n).map(|_| 10.0 * rng.unit().signum()).collect()),
            };
            let s = env.step(&a).unwrap();
            assert!(
                s.obs.iter().all(|x| x.is_finite()),
                "{id} step {t}: {:?}",
                s.obs
            );
            assert!(s.reward.is_finite(), "{id} step {t}");
            total += 1;
            if s.done() {
                seed += 1;
                env.reset(seed);
            }
        }
    }
    assert_eq!(total, 100_000);
}

#[test]
fn reset_noise_comes_from_the_seed() {
    let mut env = PlanarEnv::hopper();
    let a = env.reset(1);
    let b = env.reset(2);
    assert_ne!(a, b);
    assert_eq!(a, env.reset(1));
    // Hopper: qpos0 + U(±0.005), qvel U(±0.005).
    assert!(
        (a[0] - 1.25).abs() < 0.005 && a.iter().skip(1).all(|x| x.abs() < 0.0051),
        "{a:?}"
    );
    let mut cheetah = PlanarEnv::halfcheetah();
    let c = cheetah.reset(1);
    assert!(c[..8].iter().all(|x| x.abs() <= 0.1), "{c:?}");
    assert!(c[8..].iter().any(|x| x.abs() > 0.01), "{c:?}");
    let mut ant = AntEnv::new();
    let o = ant.reset(1);
    assert!((o[0] - 0.75).abs() <= 0.1, "{o:?}");
    let norm: f32 = o[1..5].iter().map(|x| x * x).sum();
    assert!((norm - 1.0).abs() < 1e-5, "quaternion normalised: {norm}");
}

#[test]
fn filmstrips_have_one_frame_per_k_steps() {
    let mut env = make("halfcheetah").unwrap();
    let strip = filmstrip(
        env.as_mut(),
        0,
        |_| Action::Continuous(vec![0.5; 6]),
        40,
        10,
    );
    let frame = env.render();
    assert_eq!(strip.height, frame.height);
    assert_eq!(strip.width, 5 * frame.width + 4 * 2);
    // The robot is drawn: some torso-coloured pixels in the first frame.
    let red = (0..frame.height)
        .flat_map(|y| (0..frame.width).map(move |x| (x, y)))
        .filter(|&(x, y)| strip.get(x, y) == [180, 60, 40])
        .count();
    assert!(red > 50, "{red} torso pixels");
    let mut ant = make("ant").unwrap();
    let s = filmstrip(
        ant.as_mut(),
        0,
        |_| Action::Continuous(vec![0.0; 8]),
        20,
        10,
    );
    assert_eq!(s.width, 3 * 200 + 2 * 2);
}
