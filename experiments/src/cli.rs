//! The `experiment` binary's commands.
//!
//! Without a command it runs every stage that exists today, in order, and says which stages
//! of the paper's protocol are not built yet (rather than faking them).

use crate::config::{load_ron, CONFIG_DIR};
use crate::zoo::{self, ZooConfig, ZOO_DIR};
use crate::{curves, gridworld_lab};
use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// Regenerates feint's tables and figures.
#[derive(Parser, Debug)]
#[command(name = "experiment", version, about)]
pub struct Args {
    /// Directory figures and tables are written to.
    #[arg(long, default_value = "figures", global = true)]
    pub out: PathBuf,
    /// Directory of the RON configs.
    #[arg(long, default_value = CONFIG_DIR, global = true)]
    pub configs: PathBuf,
    /// Directory of the victim zoo.
    #[arg(long, default_value = ZOO_DIR, global = true)]
    pub zoo: PathBuf,
    /// What to run (default: everything available).
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// One stage of the experiment.
#[derive(Subcommand, Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// The gridworld lab: Props. 1–2, Theorem 3, pessimistic vs optimistic (paper §3).
    Gridworld,
    /// Trains the missing victims and deceptive policies of `configs/zoo.ron` (resuming
    /// interrupted runs), evaluates them and rewrites the zoo's README.
    Zoo {
        /// Only this env's entries.
        #[arg(long)]
        env: Option<String>,
    },
    /// Lists the stages and whether each is available.
    List,
}

/// Every stage of the paper's protocol, and whether this build has it.
pub const STAGES: &[(&str, bool, &str)] = &[
    (
        "gridworld",
        true,
        "Figs. 3–4 analogues: the function-space lab",
    ),
    (
        "table locomotion",
        false,
        "Table 4 analogue (needs the locomotion envs, agents and attacks)",
    ),
    (
        "table arcade",
        false,
        "Tables 1–3 analogues (needs the arcade envs, agents and attacks)",
    ),
    ("figure eps-sweep", false, "Figs. 5–8 analogues"),
    ("figure lowest-reward", false, "Figs. 9–11 analogues"),
];

/// Runs the command in `args`.
///
/// # Errors
/// I/O or plotting failures, naming the file.
pub fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    match &args.command {
        Some(Command::List) => {
            for (name, ready, what) in STAGES {
                println!(
                    "{name:<22} {:<13} {what}",
                    if *ready { "available" } else { "not built yet" }
                );
            }
            Ok(())
        }
        Some(Command::Gridworld) => gridworld(args),
        Some(Command::Zoo { env }) => train_zoo(args, env.as_deref()),
        None => {
            gridworld(args)?;
            for (name, ready, what) in STAGES {
                if !ready {
                    eprintln!("skipped `{name}` ({what}): not built yet");
                }
            }
            Ok(())
        }
    }
}

fn gridworld(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let report = gridworld_lab::analyse();
    print!("{}", gridworld_lab::markdown(&report));
    for f in gridworld_lab::write_figures(&report, &args.out)? {
        eprintln!("wrote {}", f.display());
    }
    Ok(())
}

fn train_zoo(args: &Args, only: Option<&str>) -> Result<(), Box<dyn std::error::Error>> {
    let path = args.configs.join("zoo.ron");
    let cfg: ZooConfig = load_ron(&path)?;
    if let Some(env) = only {
        if !cfg.entries.iter().any(|e| e.env == env) {
            let known: Vec<&str> = cfg.entries.iter().map(|e| e.env.as_str()).collect();
            return Err(format!(
                "{}: no zoo entry for env `{env}`; entries: {}",
                path.display(),
                known.join(", ")
            )
            .into());
        }
    }
    let mut records = Vec::new();
    for entry in &cfg.entries {
        if only.is_some_and(|e| e != entry.env) {
            // Keep the README complete: report entries trained earlier.
            if let Ok(r) = zoo::read_record(entry, &args.zoo) {
                records.push(r);
            }
            continue;
        }
        let r = zoo::ensure_entry(entry, &args.zoo, cfg.eval_episodes, true)?;
        for dir in std::iter::once(entry.victim_dir(&args.zoo)).chain(
            entry
                .deceptive
                .seeds
                .iter()
                .map(|&s| entry.deceptive_dir(&args.zoo, s)),
        ) {
            let title = format!(
                "{} ({})",
                entry.name(),
                dir.file_name()
                    .map_or(String::new(), |f| f.to_string_lossy().into_owned())
            );
            curves::write_run_curve(&dir, &title)?;
        }
        eprintln!(
            "zoo: {} victim {:.1} ± {:.1}, median deceptive s{} ({} episodes)",
            entry.name(),
            r.victim.return_mean,
            r.victim.return_std,
            r.median_deceptive_seed,
            r.victim.episodes
        );
        records.push(r);
    }
    let readme = args.zoo.join("README.md");
    crate::plot::write_atomic(&readme, &zoo::readme(&records))?;
    eprintln!("wrote {}", readme.display());
    Ok(())
}
