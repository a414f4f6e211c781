//! The `experiment` binary's commands.
//!
//! Without a command it runs every stage that exists today, in order, and says which stages
//! of the paper's protocol are not built yet (rather than faking them).

use crate::cache::Cache;
use crate::config::CONFIG_DIR;
use crate::deceptive_seeds::run_deceptive_seeds;
use crate::filmstrips::run_filmstrips;
use crate::runner::default_threads;
use crate::sweeps::run_sweep;
use crate::tables::{run_table, Context, ZooIndex};
use crate::zoo::{self, ZOO_DIR};
use crate::{curves, gridworld_lab};
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};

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
    /// Episode counts and ε grids: `quick` (default, minutes), `paper` (the full protocol),
    /// `smoke` (CI).
    #[arg(long, default_value = "quick", global = true)]
    pub profile: String,
    /// Result cache (content-addressed; safe to delete).
    #[arg(long, default_value = ".cache/results", global = true)]
    pub cache: PathBuf,
    /// Worker threads for independent cells (default: the machine's cores).
    #[arg(long, global = true)]
    pub threads: Option<usize>,
    /// What to run (default: everything available).
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// One stage of the experiment.
#[derive(Subcommand, Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// The gridworld lab: Props. 1–2, Theorem 3, pessimistic vs optimistic (paper §3), Lemma 1
    /// and Theorem 4 computed exactly, and the interactive page `gridworld_lab.html`.
    Gridworld,
    /// Trains the missing victims and deceptive policies of `configs/zoo.ron` (resuming
    /// interrupted runs), evaluates them and rewrites the zoo's README.
    Zoo {
        /// Only this env's entries.
        #[arg(long)]
        env: Option<String>,
        /// Make this finished `feint train` run the victim of the entry with its env and algo
        /// (edit that entry's steps and seed in `configs/zoo.ron` first), then re-evaluate
        /// only that entry.
        #[arg(long, value_name = "RUN_DIR", conflicts_with = "env")]
        adopt: Option<PathBuf>,
    },
    /// One table from `configs/<name>.ron`: `locomotion` (Table 4), `arcade` (Tables 1–3) or
    /// `deceptive-seeds` (two-stage against every π⁻ seed, `configs/deceptive_seeds.ron`).
    Table {
        /// The table's config name.
        name: String,
    },
    /// One figure family: `eps-sweep` (Figs. 5–8, which also writes the lowest-reward
    /// Figs. 9–11 from the same cells), `lowest-reward` (the same run) or `filmstrips`.
    Figure {
        /// `eps-sweep`, `lowest-reward` or `filmstrips`.
        name: String,
        /// Only this env.
        #[arg(long)]
        env: Option<String>,
    },
    /// Rewrites `<out>/README.md`, the index of the files in `<out>` followed by
    /// `experiments/FINDINGS.md`, without running anything (after editing FINDINGS, or after
    /// regenerating one stage).
    Index,
    /// Lists the stages and whether each is available.
    List,
}

/// The hand-written comparison with the paper, embedded in `figures/README.md`.
pub const FINDINGS: &str = "experiments/FINDINGS.md";

/// Every stage of the paper's protocol, and whether this build has it.
pub const STAGES: &[(&str, bool, &str)] = &[
    (
        "gridworld",
        true,
        "Figs. 3–4 analogues: the function-space lab",
    ),
    (
        "table locomotion",
        true,
        "Table 4 analogue: PPO victims on the locomotion envs under every attack",
    ),
    (
        "table arcade",
        true,
        "Tables 1–3 analogues: DQN, A2C, PPO victims on the arcade games, FGSM and PGD(10)",
    ),
    (
        "table deceptive-seeds",
        true,
        "Beyond the paper: the two-stage attacks against every π⁻ seed of the zoo",
    ),
    (
        "figure eps-sweep",
        true,
        "Figs. 5–8 analogues: return vs ε per attack, ±std bands; and Figs. 9–11 (lowest reward)",
    ),
];

/// Runs the command in `args`.
///
/// # Errors
/// I/O or plotting failures, naming the file.
pub fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    check_paths(args)?;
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
        Some(Command::Index) => index(args),
        Some(Command::Zoo { env, adopt }) => train_zoo(args, env.as_deref(), adopt.as_deref()),
        Some(Command::Table { name }) => table(args, name),
        Some(Command::Figure { name, env }) => figure(args, name, env.as_deref()),
        None => {
            gridworld(args)?;
            for (name, ready, _) in STAGES {
                if let Some(t) = name.strip_prefix("table ") {
                    if *ready {
                        table(args, t)?;
                    }
                }
            }
            figure(args, "eps-sweep", None)?;
            figure(args, "filmstrips", None)?;
            index(args)?;
            for (name, ready, what) in STAGES {
                if !ready {
                    eprintln!("skipped `{name}` ({what}): not built yet");
                }
            }
            Ok(())
        }
    }
}

/// Refuses paths that cannot work before anything runs: a zoo that is not there (every table
/// would be "—" and replace a good one), and an output or cache path under a file.
fn check_paths(args: &Args) -> Result<(), String> {
    let reads_zoo = matches!(
        args.command,
        None | Some(Command::Table { .. } | Command::Figure { .. })
    );
    if reads_zoo && !args.zoo.is_dir() {
        return Err(format!(
            "zoo directory {} does not exist; pass --zoo DIR, or run from the repository root \
             (the default is {ZOO_DIR})",
            args.zoo.display()
        ));
    }
    for (flag, dir) in [("--out", &args.out), ("--cache", &args.cache)] {
        if let Some(file) = dir.ancestors().find(|a| a.is_file()) {
            return Err(format!(
                "{flag} {}: {} is a file, not a directory; pass a directory",
                dir.display(),
                file.display()
            ));
        }
    }
    Ok(())
}

/// The run context of `args`.
pub fn context(args: &Args) -> Context {
    Context {
        out: args.out.clone(),
        configs: args.configs.clone(),
        zoo: args.zoo.clone(),
        profile: args.profile.clone(),
        cache: Cache::new(&args.cache),
        threads: args.threads.unwrap_or_else(default_threads),
    }
}

fn index(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    // Run from elsewhere, the index would lose its findings and its commit: refuse instead.
    if !Path::new(FINDINGS).is_file() {
        return Err(format!(
            "{FINDINGS} not found in the current directory: run `experiment index` from the \
             repository root"
        )
        .into());
    }
    crate::index::write_index(&args.out, &args.profile, Path::new(FINDINGS))?;
    eprintln!("wrote {}", args.out.join("README.md").display());
    Ok(())
}

fn table(args: &Args, name: &str) -> Result<(), Box<dyn std::error::Error>> {
    let tables: Vec<&str> = STAGES
        .iter()
        .filter_map(|(stage, _, _)| stage.strip_prefix("table "))
        .collect();
    if !tables.contains(&name) {
        return Err(format!("unknown table `{name}`; valid: {}", tables.join(", ")).into());
    }
    let ctx = context(args);
    let written = if name == "deceptive-seeds" {
        run_deceptive_seeds(&ctx)?
    } else {
        run_table(&ctx, name)?
    };
    for p in written {
        eprintln!("wrote {}", p.display());
        if p.extension().is_some_and(|e| e == "md") {
            print!("{}", std::fs::read_to_string(&p)?);
        }
    }
    Ok(())
}

fn figure(args: &Args, name: &str, env: Option<&str>) -> Result<(), Box<dyn std::error::Error>> {
    match name {
        "eps-sweep" | "lowest-reward" => {
            for p in run_sweep(&context(args), env)? {
                eprintln!("wrote {}", p.display());
            }
            Ok(())
        }
        "filmstrips" => {
            for p in run_filmstrips(&context(args), env)? {
                eprintln!("wrote {}", p.display());
            }
            Ok(())
        }
        other => Err(format!(
            "unknown figure `{other}`; valid: eps-sweep, lowest-reward, filmstrips"
        )
        .into()),
    }
}

fn gridworld(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let report = gridworld_lab::analyse();
    print!("{}", gridworld_lab::markdown(&report));
    for f in gridworld_lab::write_figures(&report, &args.out)? {
        eprintln!("wrote {}", f.display());
    }
    let bounds = gridworld_lab::analyse_bounds();
    print!("\n{}", gridworld_lab::bounds_markdown(&bounds));
    for f in gridworld_lab::write_bounds(&bounds, &args.out)? {
        eprintln!("wrote {}", f.display());
    }
    let page = gridworld_lab::write_page(&bounds, &args.out)?;
    eprintln!("wrote {}", page.display());
    Ok(())
}

fn train_zoo(
    args: &Args,
    only: Option<&str>,
    adopt: Option<&Path>,
) -> Result<(), Box<dyn std::error::Error>> {
    let ZooIndex { path, cfg } = ZooIndex::load(&args.configs)?;
    let adopted = match adopt {
        Some(run) => {
            let entry = zoo::adopt_victim(&cfg, &path, &args.zoo, run)?;
            eprintln!(
                "zoo: adopted {} as the {} victim",
                run.display(),
                entry.name()
            );
            Some(entry.name())
        }
        None => None,
    };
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
        let skip = match &adopted {
            Some(name) => *name != entry.name(),
            None => only.is_some_and(|e| e != entry.env),
        };
        if skip {
            // Keep the README complete: report entries trained earlier.
            if let Ok(r) = zoo::read_record(entry, &path, &args.zoo) {
                records.push(r);
            }
            continue;
        }
        let r = zoo::ensure_entry(entry, &path, &args.zoo, cfg.eval_episodes, true)?;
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
