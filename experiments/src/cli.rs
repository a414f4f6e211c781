//! The `experiment` binary's commands.
//!
//! Without a command it runs every stage that exists today, in order, and says which stages
//! of the paper's protocol are not built yet (rather than faking them).

use crate::gridworld_lab;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// Regenerates feint's tables and figures.
#[derive(Parser, Debug)]
#[command(name = "experiment", version, about)]
pub struct Args {
    /// Directory figures and tables are written to.
    #[arg(long, default_value = "figures", global = true)]
    pub out: PathBuf,
    /// What to run (default: everything available).
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// One stage of the experiment.
#[derive(Subcommand, Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// The gridworld lab: Props. 1–2, Theorem 3, pessimistic vs optimistic (paper §3).
    Gridworld,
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
