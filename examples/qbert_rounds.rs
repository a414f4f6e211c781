//! How far into Qbert a player gets: rounds cleared per episode, for the scripted player and
//! for each checkpoint given, on the zoo's evaluation episodes (deterministic policy,
//! `SeedStream::eval_episodes(7000)`, the episodes `feint eval --seed 7000` plays).
//!
//! A round is cleared on the step that pays the 3,100 round bonus, so the count needs only the
//! rewards. Level 1 is rounds 1–4 (one hop per cube: 21 × 25 + 3,100 = 3,625 a round, 14,500
//! for the level); from level 2 each cube takes two hops and the first pays nothing.
//!
//! `cargo run --release --example qbert_rounds -- [--episodes N] CHECKPOINT_DIR...`

use feint::agents::checkpoint::{load_policy, read_meta};
use feint::envs::arcade::{scripted_action, ArcadeConfig, ArcadeEnv};
use feint::envs::{make, Action, Env, SeedStream};
use feint::experiments::zoo::ZOO_EVAL_SEED;
use std::path::PathBuf;

/// Round bonus, as scored by the game (and ALE).
const ROUND_BONUS: f64 = 3100.0;

/// One episode's return, rounds cleared, length, and whether the time limit ended it.
struct Episode {
    ret: f64,
    rounds: usize,
    len: usize,
    truncated: bool,
}

/// Plays one episode from `seed`, at most `limit` steps, asking `act` for each action.
fn play<E: Env + ?Sized>(
    env: &mut E,
    seed: u64,
    limit: usize,
    mut act: impl FnMut(&E, &[f32]) -> Action,
) -> Episode {
    let mut obs = env.reset(seed);
    let mut e = Episode {
        ret: 0.0,
        rounds: 0,
        len: 0,
        truncated: false,
    };
    loop {
        let s = env.step(&act(env, &obs)).expect("a valid action");
        e.ret += s.reward;
        e.len += 1;
        if s.reward >= ROUND_BONUS {
            e.rounds += 1;
        }
        if s.done() || e.len == limit {
            e.truncated = !s.terminated;
            return e;
        }
        obs = s.obs;
    }
}

fn report(name: &str, eps: &[Episode]) {
    let n = eps.len() as f64;
    let mean = |f: &dyn Fn(&Episode) -> f64| eps.iter().map(f).sum::<f64>() / n;
    let ret = mean(&|e| e.ret);
    let std = (mean(&|e| (e.ret - ret).powi(2))).sqrt();
    let rounds: Vec<String> = eps.iter().map(|e| e.rounds.to_string()).collect();
    println!(
        "{name}: return {ret:.1} ± {std:.1}, rounds cleared [{}] (mean {:.1}), length {:.0}, \
         {} of {} cut by the time limit",
        rounds.join(" "),
        mean(&|e| e.rounds as f64),
        mean(&|e| e.len as f64),
        eps.iter().filter(|e| e.truncated).count(),
        eps.len()
    );
}

fn main() -> Result<(), String> {
    feint::init_process();
    let mut args = std::env::args().skip(1);
    let mut episodes = 10;
    let mut dirs = Vec::new();
    while let Some(a) = args.next() {
        if a == "--episodes" {
            episodes = args
                .next()
                .and_then(|v| v.parse().ok())
                .ok_or("--episodes takes a positive integer")?;
        } else {
            dirs.push(PathBuf::from(a));
        }
    }
    let seeds = SeedStream::eval_episodes(ZOO_EVAL_SEED);
    let seed = |k: usize| seeds.get(k as u64);

    // The scripted player reads the game's state, so it plays the unwrapped game, cut at the
    // step limit the registry's wrapper applies to the checkpoints' episodes.
    let config = ArcadeConfig::default();
    let limit = config.max_steps;
    let mut game = ArcadeEnv::new("qbert", config).expect("qbert is an arcade game");
    let scripted: Vec<Episode> = (0..episodes)
        .map(|k| play(&mut game, seed(k), limit, |g, _| scripted_action(g)))
        .collect();
    report("scripted", &scripted);

    for dir in &dirs {
        let meta = read_meta(dir).map_err(|e| e.to_string())?;
        let policy = load_policy(dir, "qbert", meta.algo).map_err(|e| e.to_string())?;
        let mut env = make("qbert").map_err(|e| e.to_string())?;
        let eps: Vec<Episode> = (0..episodes)
            .map(|k| play(env.as_mut(), seed(k), limit, |_, obs| policy.act(obs)))
            .collect();
        report(
            &format!("{} ({} {} steps)", dir.display(), meta.algo, meta.steps),
            &eps,
        );
    }
    Ok(())
}
