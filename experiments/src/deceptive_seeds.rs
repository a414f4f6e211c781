//! How much the two-stage attack depends on which deceptive policy π⁻ it pulls toward: every
//! attack row of `experiments/configs/deceptive_seeds.ron` against each victim with each of
//! the π⁻ seeds the zoo trained (the other tables and sweeps use the median seed only).
//!
//! The config is a table config ([`TableConfig`]): its columns are the victims and their ε,
//! its rows the two-stage attacks (the clean return is always shown). Output: `tables/deceptive_seeds.md`
//! and `.csv`, one row per victim × attack, one column per π⁻ seed, and the mean and spread
//! of the seeds' means.
//!
//! With `selection_episodes` set for the profile, the table also picks a seed the way an
//! attacker who may watch a few attacked episodes would ("stage 1.5"): each seed's attack runs
//! on that many held-out episodes (their seed derived from the table's, so they are not the
//! evaluation episodes), the seed with the lowest held-out mean return is picked, and its
//! result on the evaluation episodes is reported. Picking on the evaluation episodes themselves
//! would report the minimum of five noisy means, biased low.

use crate::cells::{EvalCell, EvalResult};
use crate::plot::{csv_table, markdown_table, mean_std, write_atomic};
use crate::tables::{
    ball_text, line_label, lines, optimizer_cell, spec_for, Column, Context, DeceptiveSeed, Row,
    TableConfig, ZooIndex,
};
use feint_attacks::OptimizerName;
use std::path::PathBuf;

/// The config's file name under the configs directory.
pub const CONFIG: &str = "deceptive_seeds.ron";

/// One victim's plan: its π⁻ seeds and where its cells start.
struct Plan<'a> {
    column: &'a Column,
    seeds: Vec<DeceptiveSeed>,
    /// The clean cell, then the evaluation cells, attack-major × seed.
    first: usize,
    /// The held-out cells, attack-major × seed (`None`: the profile picks no seed).
    held_out_first: Option<usize>,
}

/// Held-out episodes the pick is made on.
#[derive(Debug, Clone, Copy)]
struct Selection {
    episodes: usize,
    seed: u64,
}

/// Runs the table of [`CONFIG`] and writes it under `tables/`.
///
/// # Errors
/// Config errors, or the first failing cell.
pub fn run_deceptive_seeds(ctx: &Context) -> Result<Vec<PathBuf>, String> {
    let path = ctx.configs.join(CONFIG);
    let cfg = TableConfig::load(&path).map_err(|e| e.to_string())?;
    let profile = cfg
        .profile(&ctx.profile, &path)
        .map_err(|e| e.to_string())?
        .clone();
    let attacks: Vec<_> = lines(&cfg)
        .into_iter()
        .filter(|(row, _)| row.0.is_some())
        .collect();
    if let Some((row, _)) = attacks
        .iter()
        .find(|(row, _)| !row.0.is_some_and(|a| a.needs_deceptive()))
    {
        return Err(format!(
            "{}: field `rows`: `{}` takes no deceptive policy; list only two-stage and \
             two-stage-clipped (the clean return is always shown)",
            path.display(),
            String::from(*row)
        ));
    }
    let selection = cfg
        .selection_episodes
        .get(&ctx.profile)
        .filter(|&&n| n > 0)
        .map(|&episodes| Selection {
            episodes,
            seed: feint_envs::derive_seed(cfg.seed, "deceptive-selection", 0),
        });
    let zoo_index = ZooIndex::load(&ctx.configs)?;
    let mut cells = Vec::new();
    let mut plans = Vec::new();
    let mut missing: Vec<Result<(), String>> = Vec::new();
    for col in &cfg.columns {
        let found = zoo_index
            .victim(&ctx.zoo, &col.env, col.algo)
            .and_then(|zv| Ok((zv, zoo_index.deceptive_seeds(&ctx.zoo, &col.env, col.algo)?)));
        let (zv, seeds) = match found {
            Ok(f) => f,
            Err(e) => {
                eprintln!("deceptive seeds: skipping {}-{}: {e}", col.env, col.algo);
                missing.push(Err(e));
                continue;
            }
        };
        let cell = |attack, deceptive, episodes, seed| EvalCell {
            env: col.env.clone(),
            victim: zv.victim.clone(),
            deceptive,
            attack,
            episodes,
            seed,
            batch: profile.batch,
            artifact: None,
        };
        let specs: Vec<_> = attacks
            .iter()
            .map(|(row, opt)| {
                spec_for(&cfg, *row, opt.unwrap_or(OptimizerName::Pgd), col.eps)
                    .map(|s| profile.learning.apply(s))
            })
            .collect();
        // The clean cell, then attack-major × π⁻ seed, then the same on held-out episodes.
        let first = cells.len();
        cells.push(cell(None, None, profile.episodes, cfg.seed));
        let attack_cells = |cells: &mut Vec<EvalCell>, episodes, seed| {
            for spec in &specs {
                for d in &seeds {
                    cells.push(cell(spec.clone(), Some(d.policy.clone()), episodes, seed));
                }
            }
        };
        attack_cells(&mut cells, profile.episodes, cfg.seed);
        let held_out_first = selection.map(|sel| {
            let at = cells.len();
            attack_cells(&mut cells, sel.episodes, sel.seed);
            at
        });
        plans.push(Plan {
            column: col,
            seeds,
            first,
            held_out_first,
        });
        missing.push(Ok(()));
    }
    let opts = crate::runner::RunOptions {
        threads: ctx.threads,
        progress: true,
        title: "deceptive seeds".into(),
        start_order: Some(crate::tables::longest_first(&cells)),
        work: ctx.work.clone(),
    };
    // A shard or a plan computes (or lists) cells and writes nothing.
    let Some(results) = crate::runner::run_cells(&cells, &ctx.cache, &opts)? else {
        return Ok(Vec::new());
    };
    let (md, csv) = render(
        &cfg,
        &attacks,
        &plans,
        &results,
        &ctx.profile,
        profile.episodes,
        selection,
    );
    let mut written = Vec::new();
    crate::tables::refuse_blanking(
        "table deceptive-seeds",
        &missing,
        &ctx.out.join("tables").join(format!("{}.md", cfg.output)),
        &md,
    )?;
    for (file, text) in [
        (format!("{}.md", cfg.output), md),
        (format!("{}.csv", cfg.output), csv),
    ] {
        let p = ctx.out.join("tables").join(file);
        write_atomic(&p, &text).map_err(|e| e.to_string())?;
        written.push(p);
    }
    Ok(written)
}

/// Mean and population std of `x`.
fn spread(x: &[f64]) -> (f64, f64) {
    let n = x.len().max(1) as f64;
    let m = x.iter().sum::<f64>() / n;
    (
        m,
        (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n).sqrt(),
    )
}

/// The index of the lowest held-out mean (the first on ties).
fn pick_lowest(held_out_means: &[f64]) -> Option<usize> {
    held_out_means
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, _)| i)
}

fn render(
    cfg: &TableConfig,
    attacks: &[(Row, Option<OptimizerName>)],
    plans: &[Plan<'_>],
    results: &[EvalResult],
    profile: &str,
    episodes: usize,
    selection: Option<Selection>,
) -> (String, String) {
    let several = cfg.optimizers.len() > 1;
    let width = plans.iter().map(|p| p.seeds.len()).max().unwrap_or(0);
    let mut header = vec![
        "victim".to_string(),
        "ε".into(),
        "adversary".into(),
        "No noise".into(),
    ];
    header.extend((1..=width).map(|i| format!("π⁻ #{i}")));
    header.push("over π⁻ seeds".into());
    if selection.is_some() {
        header.push("picked on held-out episodes".into());
    }
    let mut rows = Vec::new();
    let mut csv_rows = Vec::new();
    for plan in plans {
        let col = plan.column;
        let victim = format!("{}-{}", col.env, col.algo);
        let clean = &results[plan.first];
        csv_rows.push(csv_row(col, "none", "-", 0.0, None, clean));
        let finish = |mut line: Vec<String>, means: &[f64], picked: Option<String>| {
            line.extend(std::iter::repeat_n(String::new(), width - means.len()));
            let (m, s) = spread(means);
            line.push(mean_std(m, s, 1));
            if selection.is_some() {
                line.push(picked.unwrap_or_else(|| "—".into()));
            }
            line
        };
        // π⁻'s own return as the zoo evaluated it: the floor the optimistic assumption aims at.
        let mut own = vec![
            victim.clone(),
            "—".into(),
            "π⁻ alone (zoo eval)".into(),
            "—".into(),
        ];
        own.extend(plan.seeds.iter().map(|d| seed_cell(d, d.own_return)));
        let own_means: Vec<f64> = plan.seeds.iter().map(|d| d.own_return.0).collect();
        rows.push(finish(own, &own_means, None));
        let n = plan.seeds.len();
        for (k, (row, opt)) in attacks.iter().enumerate() {
            let (attack, o) = (String::from(*row), optimizer_cell(*opt));
            let mut line = vec![
                victim.clone(),
                col.eps.to_string(),
                line_label(*row, *opt, several),
                mean_std(clean.mean, clean.std, 1),
            ];
            let evaluated = &results[plan.first + 1 + k * n..][..n];
            let held_out: Option<Vec<f64>> = plan
                .held_out_first
                .map(|at| results[at + k * n..][..n].iter().map(|r| r.mean).collect());
            let picked = held_out.as_deref().and_then(pick_lowest);
            for (i, (d, r)) in plan.seeds.iter().zip(evaluated).enumerate() {
                line.push(seed_cell(d, (r.mean, r.std)));
                let pick = held_out.as_ref().map(|h| (h[i], picked == Some(i)));
                csv_rows.push(csv_row(col, &attack, &o, col.eps, Some((d, pick)), r));
            }
            let means: Vec<f64> = evaluated.iter().map(|r| r.mean).collect();
            let picked_cell =
                picked.map(|i| seed_cell(&plan.seeds[i], (evaluated[i].mean, evaluated[i].std)));
            rows.push(finish(line, &means, picked_cell));
        }
    }
    let headers: Vec<&str> = header.iter().map(String::as_str).collect();
    let selection_text = selection.map_or(String::new(), |sel| {
        format!(
            " The last column is an attacker's pick: the seed whose attack left the victim the lowest mean \
             return over {} held-out episodes (episode seed {}, derived from the table's, so not the evaluation \
             episodes), with that seed's result on the evaluation episodes.",
            sel.episodes, sel.seed
        )
    });
    let md = format!(
        "## {}\n\nMean ± std of the victim's return over {episodes} episodes per cell (profile `{profile}`, seed {}), \
         deterministic victim, {} on the victim's normalised observation; PGD uses {} steps. \
         Each π⁻ column is one deceptive policy the zoo trained (`sN`: its seed); † marks the median seed, the one \
         every other table and sweep attacks with. `over π⁻ seeds` is the mean ± std of the seeds' means.{selection_text}\n\n{}",
        cfg.title,
        cfg.seed,
        ball_text(cfg.norm),
        cfg.pgd_steps,
        markdown_table(&headers, &rows)
    );
    let csv = csv_table(
        &[
            "env",
            "algo",
            "attack",
            "optimizer",
            "eps",
            "deceptive_seed",
            "median_seed",
            "held_out_mean",
            "picked",
            "episodes",
            "return_mean",
            "return_std",
        ],
        &csv_rows,
    );
    (md, csv)
}

/// `sN: mean ± std`, with † on the median seed.
fn seed_cell(d: &DeceptiveSeed, (mean, std): (f64, f64)) -> String {
    format!(
        "s{}{}: {}",
        d.seed,
        if d.median { "†" } else { "" },
        mean_std(mean, std, 1)
    )
}

/// One CSV row; `deceptive` is the π⁻ seed and, when the profile picks one, its held-out mean
/// and whether it was picked.
fn csv_row(
    col: &Column,
    attack: &str,
    optimizer: &str,
    eps: f32,
    deceptive: Option<(&DeceptiveSeed, Option<(f64, bool)>)>,
    r: &EvalResult,
) -> Vec<String> {
    let dash = || "-".to_string();
    let pick = deceptive.and_then(|(_, p)| p);
    vec![
        col.env.clone(),
        col.algo.to_string(),
        attack.into(),
        optimizer.into(),
        eps.to_string(),
        deceptive.map_or_else(dash, |(d, _)| d.seed.to_string()),
        deceptive.map_or_else(dash, |(d, _)| d.median.to_string()),
        pick.map_or_else(dash, |(m, _)| format!("{m:.3}")),
        pick.map_or_else(dash, |(_, p)| p.to_string()),
        r.returns.len().to_string(),
        format!("{:.3}", r.mean),
        format!("{:.3}", r.std),
    ]
}

#[cfg(test)]
mod tests {
    use super::{pick_lowest, spread};

    #[test]
    fn the_pick_is_the_lowest_held_out_mean_and_the_first_on_ties() {
        assert_eq!(pick_lowest(&[3.0, -1.0, 2.0]), Some(1));
        assert_eq!(pick_lowest(&[0.0, 0.0, 5.0]), Some(0));
        assert_eq!(pick_lowest(&[]), None);
    }

    #[test]
    fn spread_is_the_population_mean_and_std() {
        let (m, s) = spread(&[1.0, 3.0]);
        assert_eq!((m, s), (2.0, 1.0));
        assert_eq!(spread(&[5.0]), (5.0, 0.0));
    }
}
