//! How much the two-stage attack depends on which deceptive policy π⁻ it pulls toward: every
//! attack row of `experiments/configs/deceptive_seeds.ron` against each victim with each of
//! the π⁻ seeds the zoo trained (the other tables and sweeps use the median seed only).
//!
//! The config is a table config ([`TableConfig`]): its columns are the victims and their ε,
//! its rows the two-stage attacks (the clean return is always shown). Output: `tables/deceptive_seeds.md`
//! and `.csv`, one row per victim × attack, one column per π⁻ seed, and the mean and spread
//! of the seeds' means.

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
    first: usize,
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
    let zoo_index = ZooIndex::load(&ctx.configs)?;
    let mut cells = Vec::new();
    let mut plans = Vec::new();
    for col in &cfg.columns {
        let found = zoo_index
            .victim(&ctx.zoo, &col.env, col.algo)
            .and_then(|zv| Ok((zv, zoo_index.deceptive_seeds(&ctx.zoo, &col.env, col.algo)?)));
        let (zv, seeds) = match found {
            Ok(f) => f,
            Err(e) => {
                eprintln!("deceptive seeds: skipping {}-{}: {e}", col.env, col.algo);
                continue;
            }
        };
        let cell = |attack, deceptive| EvalCell {
            env: col.env.clone(),
            victim: zv.victim.clone(),
            deceptive,
            attack,
            episodes: profile.episodes,
            seed: cfg.seed,
            batch: profile.batch,
        };
        // The clean cell, then attack-major × π⁻ seed.
        let first = cells.len();
        cells.push(cell(None, None));
        for (row, opt) in &attacks {
            let spec = spec_for(&cfg, *row, opt.unwrap_or(OptimizerName::Pgd), col.eps)
                .map(|s| profile.learning.apply(s));
            for d in &seeds {
                cells.push(cell(spec.clone(), Some(d.policy.clone())));
            }
        }
        plans.push(Plan {
            column: col,
            seeds,
            first,
        });
    }
    let opts = crate::runner::RunOptions {
        threads: ctx.threads,
        progress: true,
        title: "deceptive seeds".into(),
        start_order: None,
    };
    let results = crate::runner::run_cells(&cells, &ctx.cache, &opts)?;
    let (md, csv) = render(
        &cfg,
        &attacks,
        &plans,
        &results,
        &ctx.profile,
        profile.episodes,
    );
    let mut written = Vec::new();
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

fn render(
    cfg: &TableConfig,
    attacks: &[(Row, Option<OptimizerName>)],
    plans: &[Plan<'_>],
    results: &[EvalResult],
    profile: &str,
    episodes: usize,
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
    let mut rows = Vec::new();
    let mut csv_rows = Vec::new();
    for plan in plans {
        let col = plan.column;
        let victim = format!("{}-{}", col.env, col.algo);
        let clean = &results[plan.first];
        csv_rows.push(csv_row(col, "none", "-", 0.0, None, clean));
        let finish = |mut line: Vec<String>, means: &[f64]| {
            line.extend(std::iter::repeat_n(String::new(), width - means.len()));
            let (m, s) = spread(means);
            line.push(mean_std(m, s, 1));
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
        rows.push(finish(own, &own_means));
        let mut at = plan.first + 1;
        for (row, opt) in attacks {
            let (attack, o) = (String::from(*row), optimizer_cell(*opt));
            let mut line = vec![
                victim.clone(),
                col.eps.to_string(),
                line_label(*row, *opt, several),
                mean_std(clean.mean, clean.std, 1),
            ];
            let mut means = Vec::new();
            for d in &plan.seeds {
                let r = &results[at];
                at += 1;
                line.push(seed_cell(d, (r.mean, r.std)));
                means.push(r.mean);
                csv_rows.push(csv_row(col, &attack, &o, col.eps, Some(d), r));
            }
            rows.push(finish(line, &means));
        }
    }
    let headers: Vec<&str> = header.iter().map(String::as_str).collect();
    let md = format!(
        "## {}\n\nMean ± std of the victim's return over {episodes} episodes per cell (profile `{profile}`, seed {}), \
         deterministic victim, {} on the victim's normalised observation; PGD uses {} steps. \
         Each π⁻ column is one deceptive policy the zoo trained (`sN`: its seed); † marks the median seed, the one \
         every other table and sweep attacks with. The last column is the mean ± std of the seeds' means.\n\n{}",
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
            "episodes",
            "return_mean",
            "return_std",
            "attack_us_per_step",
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

fn csv_row(
    col: &Column,
    attack: &str,
    optimizer: &str,
    eps: f32,
    deceptive: Option<&DeceptiveSeed>,
    r: &EvalResult,
) -> Vec<String> {
    vec![
        col.env.clone(),
        col.algo.to_string(),
        attack.into(),
        optimizer.into(),
        eps.to_string(),
        deceptive.map_or("-".into(), |d| d.seed.to_string()),
        deceptive.map_or("-".into(), |d| d.median.to_string()),
        r.returns.len().to_string(),
        format!("{:.3}", r.mean),
        format!("{:.3}", r.std),
        format!("{:.1}", r.attack_us_per_step),
    ]
}

#[cfg(test)]
mod tests {
    use super::spread;

    #[test]
    fn spread_is_the_population_mean_and_std() {
        let (m, s) = spread(&[1.0, 3.0]);
        assert_eq!((m, s), (2.0, 1.0));
        assert_eq!(spread(&[5.0]), (5.0, 0.0));
    }
}
