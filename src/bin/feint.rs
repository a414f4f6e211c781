//! `feint train` / `feint eval`: train a victim (or a deceptive policy) and evaluate a
//! checkpoint. The logic lives in `feint_agents::run`; this file only parses arguments.

use anyhow::Context;
use clap::{Parser, Subcommand};
use feint_agents::run::{self, TrainOptions};
use feint_agents::Algo;
use std::path::PathBuf;

/// Train and evaluate feint's agents.
#[derive(Parser, Debug)]
#[command(name = "feint", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Train an agent; writes a checkpoint and `curve.csv` into `--out`.
    Train {
        /// Env id (see `feint_envs::env_ids`).
        #[arg(long)]
        env: String,
        /// Algorithm: ppo, a2c or dqn.
        #[arg(long)]
        algo: Algo,
        /// Env steps to train for.
        #[arg(long)]
        steps: u64,
        /// The run's seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Run directory.
        #[arg(long)]
        out: PathBuf,
        /// Train on the negated reward (stage 1 of the two-stage attack).
        #[arg(long)]
        flip_reward: bool,
        /// Continue the interrupted run in `--out`.
        #[arg(long)]
        resume: bool,
        /// Env steps between checkpoints (default: a tenth of the run).
        #[arg(long)]
        checkpoint_every: Option<u64>,
        /// Deterministic evaluation episodes at the end.
        #[arg(long, default_value_t = 10)]
        eval_episodes: usize,
    },
    /// Evaluate a checkpoint deterministically; the last line is
    /// `return_mean=<x> return_std=<y> episodes=<n>`.
    Eval {
        /// Checkpoint (run) directory.
        #[arg(long)]
        checkpoint: PathBuf,
        /// Episodes.
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        /// Seed of the evaluation episodes.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

fn main() -> anyhow::Result<()> {
    // One thread for dfdx's matmuls: runs are then comparable with the one-thread references.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    match Cli::parse().command {
        Command::Train {
            env,
            algo,
            steps,
            seed,
            out,
            flip_reward,
            resume,
            checkpoint_every,
            eval_episodes,
        } => {
            let opts = TrainOptions {
                flip_reward,
                resume,
                checkpoint_every,
                eval_episodes,
                progress: true,
                ..TrainOptions::new(&env, algo, steps, seed, out)
            };
            let s = run::train(&opts).with_context(|| format!("training {algo} on {env}"))?;
            if let Some(e) = s.eval {
                println!(
                    "steps={} wall_secs={:.1} return_mean={} return_std={} episodes={}",
                    s.global_step, s.wall_secs, e.mean, e.std, e.episodes
                );
            } else {
                println!("steps={} wall_secs={:.1}", s.global_step, s.wall_secs);
            }
        }
        Command::Eval {
            checkpoint,
            episodes,
            seed,
        } => {
            let e = run::eval(&checkpoint, episodes, seed)
                .with_context(|| format!("evaluating {}", checkpoint.display()))?;
            println!(
                "return_mean={} return_std={} episodes={}",
                e.mean, e.std, e.episodes
            );
        }
    }
    Ok(())
}
