//! Cross-crate tests for the arcade games: `check_env`, observation shape and range,
//! determinism, time-limit truncation, scripted vs random play, and a million random steps.

use feint_envs::arcade::{self, ArcadeConfig, ArcadeEnv, IDS};
use feint_envs::{check_env, make, Action, Env};

/// A tiny xorshift64* stream for test actions (the root crate has no `rand_chacha`).
struct Xs(u64);

impl Xs {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 33) as usize % n
    }
}

fn n_actions(env: &dyn Env) -> usize {
    env.action_space()
        .n()
        .expect("arcade action spaces are discrete")
}

#[test]
fn every_arcade_game_passes_check_env_with_its_documented_spaces() {
    assert_eq!(IDS, ["pong", "space_invaders", "qbert", "beam_rider"]);
    for &id in IDS {
        let mut env = make(id).unwrap();
        check_env(env.as_mut(), 7, 600).unwrap_or_else(|e| panic!("{e}"));
        let space = env.observation_space();
        assert_eq!(space.shape, vec![4, 48, 48], "{id}");
        assert!(space.low.iter().all(|&l| l == 0.0) && space.high.iter().all(|&h| h == 1.0));
        let want = arcade::action_names(id).unwrap().len();
        assert_eq!(n_actions(env.as_ref()), want, "{id}");
        assert_eq!(want, if id == "beam_rider" { 9 } else { 6 });
        let frame = env.render();
        assert_eq!((frame.width, frame.height), (288, 288), "{id}");
    }
}

#[test]
fn same_seed_same_trajectory_other_seed_other_trajectory() {
    for &id in IDS {
        let run = |seed: u64| {
            let mut env = make(id).unwrap();
            let mut obs = vec![env.reset(seed)];
            let mut rewards = Vec::new();
            let mut xs = Xs(99);
            let n = n_actions(env.as_ref());
            for _ in 0..1500 {
                let s = env.step(&Action::Discrete(xs.below(n))).unwrap();
                let done = s.done();
                obs.push(s.obs);
                rewards.push(s.reward);
                if done {
                    break;
                }
            }
            (obs, rewards)
        };
        let a = run(11);
        assert_eq!(a, run(11), "{id}: same seed must replay bit for bit");
        // Another seed gives another game (scripted play survives long enough to show it).
        let scripted = |seed: u64| {
            let mut env = ArcadeEnv::new(id, ArcadeConfig::default()).unwrap();
            let mut obs = vec![env.reset(seed)];
            for _ in 0..400 {
                obs.push(env.step(&arcade::scripted_action(&env)).unwrap().obs);
            }
            obs
        };
        assert!(scripted(11) == scripted(11), "{id}: scripted play replays");
        assert!(
            scripted(11) != scripted(12),
            "{id}: another seed must give another game"
        );
    }
}

#[test]
fn the_time_limit_truncates_and_game_over_terminates() {
    let cfg = ArcadeConfig {
        max_steps: 50,
        ..ArcadeConfig::default()
    };
    let mut env = arcade::make_with("space_invaders", cfg).unwrap();
    env.reset(0);
    for t in 1..=50 {
        let s = env.step(&Action::Discrete(0)).unwrap();
        assert!(!s.terminated);
        assert_eq!(s.truncated, t == 50, "step {t}");
    }
    // NOOP Pong loses 0–21 and terminates well before the limit.
    let mut env = make("pong").unwrap();
    env.reset(0);
    let (mut total, mut steps) = (0.0, 0);
    loop {
        let s = env.step(&Action::Discrete(0)).unwrap();
        total += s.reward;
        steps += 1;
        if s.done() {
            assert!(s.terminated && !s.truncated);
            break;
        }
    }
    assert!((-21.0..=-17.0).contains(&total), "NOOP return {total}");
    assert!((200..2000).contains(&steps), "{steps} steps");
}

#[test]
fn the_scripted_player_beats_random_play_on_every_game() {
    for &id in IDS {
        let random = arcade::baseline(id, false, 8).unwrap();
        let scripted = arcade::baseline(id, true, 8).unwrap();
        assert!(
            scripted.mean > random.mean + random.std,
            "{id}: scripted {scripted:?} vs random {random:?}"
        );
    }
}

#[test]
fn pixels_show_the_lives() {
    // Losing a life changes the frame (the lives are drawn), so no state hides from the pixels.
    let mut env = ArcadeEnv::new("qbert", ArcadeConfig::default()).unwrap();
    let obs0 = env.reset(0);
    let lives0 = env.lives();
    assert_eq!(lives0, 4);
    let mut last = obs0;
    // UP from the top cube is a fall.
    for _ in 0..40 {
        last = env.step(&Action::Discrete(2)).unwrap().obs;
        if env.lives() < lives0 {
            break;
        }
    }
    assert_eq!(env.lives(), 3);
    let lit = |obs: &[f32]| {
        let newest = &obs[3 * 48 * 48..];
        // The lives pips: rows 6–7, x 0–11.
        (6..8)
            .flat_map(|y| (0..12).map(move |x| (x, y)))
            .filter(|&(x, y)| newest[y * 48 + x] > 0.0)
            .count()
    };
    env.reset(0);
    let start = env.step(&Action::Discrete(0)).unwrap().obs;
    assert_eq!(lit(&start), 16, "4 pips of 2x2");
    assert_eq!(lit(&last), 12, "3 pips of 2x2");
}

#[test]
fn a_million_random_steps_across_the_four_games_do_not_panic() {
    let mut xs = Xs(0x1234_5678);
    let mut total_steps = 0usize;
    for &id in IDS {
        let mut env = make(id).unwrap();
        let n = n_actions(env.as_ref());
        let mut episode = 0u64;
        env.reset(episode);
        let mut episodes_done = 0;
        for t in 0..250_000 {
            let s = env.step(&Action::Discrete(xs.below(n))).unwrap();
            assert!(s.reward.is_finite() && s.reward >= if id == "pong" { -1.0 } else { 0.0 });
            if t % 997 == 0 {
                assert_eq!(s.obs.len(), 4 * 48 * 48);
                assert!(
                    s.obs.iter().all(|v| (0.0..=1.0).contains(v)),
                    "{id} step {t}"
                );
            }
            if s.done() {
                episode += 1;
                episodes_done += 1;
                env.reset(episode);
            }
            total_steps += 1;
        }
        assert!(episodes_done > 20, "{id}: only {episodes_done} games ended");
    }
    assert_eq!(total_steps, 1_000_000);
}
