//! `figures/robustness_<env>`: ε vs the worst-case return over the attacks, one line per
//! victim kind (PPO, SA-PPO, ATLA-PPO) on the same axes (issue 23), from
//! `experiments/configs/robustness.ron`.
//!
//! The figure is the robust table swept over ε: its columns (one per victim), π⁻ variant,
//! optimiser, seed and profiles come from the table's config (`robust.ron`), so a point at the
//! table's own ε is the same cells as the table, computed once (the cache). At every ε the
//! line is the lowest mean return over the figure's `rows`, the attacks that train nothing per
//! ε; the learned attacks ("Optimal", RS, Snooping: trained per victim and ε) stay in the
//! table. The table's full worst case, over every row, is drawn as one marker per victim at the
//! table's ε, so the figure shows how much the trained attacks add there. The numbers behind
//! each figure are written beside it as `robustness_<env>.csv`.

use crate::cells::EvalResult;
use crate::config::{load_ron, ConfigError};
use crate::plot::{csv_table, save, write_atomic, LinePlot, Series, SeriesStyle};
use crate::tables::{
    column_cells, column_victims, lines, natural_line, worst_line, Column, Context, Row,
    TableConfig,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// `robustness.ron`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobustnessConfig {
    /// The table (a config in the same directory, e.g. `robust`) whose columns, π⁻ variant,
    /// optimisers, seed and profiles the figure sweeps.
    pub table: String,
    /// The attack rows whose worst case each line shows at every ε (no `none`: ε = 0 is the
    /// victim's unattacked return, the table's `none` row).
    pub rows: Vec<Row>,
    /// The ε grid of each env (ascending, each > 0); the table's own ε is added.
    pub eps: BTreeMap<String, Vec<f32>>,
}

impl RobustnessConfig {
    /// Reads and checks `path`; the table it names is read from the same directory.
    ///
    /// # Errors
    /// Parse errors with position, or a field that names its problem.
    pub fn load(path: &Path) -> Result<(Self, TableConfig, PathBuf), ConfigError> {
        let cfg: Self = load_ron(path)?;
        let invalid = |field: &str, message: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            field: field.into(),
            message,
        };
        if cfg.rows.is_empty() || cfg.rows.iter().any(|r| r.0.is_none()) {
            return Err(invalid(
                "rows",
                "list at least one attack, and not `none` (ε = 0 is the table's none row)".into(),
            ));
        }
        for (env, grid) in &cfg.eps {
            let ok = grid.iter().all(|e| e.is_finite() && *e > 0.0)
                && grid.windows(2).all(|w| w[0] < w[1]);
            if !ok {
                return Err(invalid(
                    "eps",
                    format!("{env}: the grid must be finite, > 0 and strictly increasing"),
                ));
            }
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let table_path = crate::tables::table_config_path(dir, &cfg.table);
        let table = TableConfig::load(&table_path)?;
        if !table.rows.iter().any(|r| r.0.is_none()) {
            return Err(invalid(
                "table",
                format!(
                    "{} has no `none` row, which gives each line its unattacked return",
                    table_path.display()
                ),
            ));
        }
        for env in cfg.eps.keys() {
            if !table.columns.iter().any(|c| &c.env == env) {
                return Err(invalid(
                    "eps",
                    format!("env `{env}` has no column in {}", table_path.display()),
                ));
            }
        }
        Ok((cfg, table, table_path))
    }
}

/// One victim's cells: the table's rows at the table's ε, then the figure's rows at each
/// grid ε.
struct VictimPlan<'a> {
    column: &'a Column,
    full: Range<usize>,
    sweep: Vec<(f32, Range<usize>)>,
}

/// The worst (lowest-mean) attack line of `rs` (lines of `cfg`, `none` excluded): its row
/// label and result.
fn worst<'r>(cfg: &TableConfig, rs: &'r [EvalResult]) -> Option<(String, &'r EvalResult)> {
    let ls = lines(cfg);
    worst_line(&ls, rs).map(|i| (String::from(ls[i].0), &rs[i]))
}

/// Runs the figure of `configs/robustness.ron` and writes `robustness_<env>.{png,svg,csv}`.
///
/// # Errors
/// Config errors or the first failing cell.
pub fn run_robustness(ctx: &Context) -> Result<Vec<PathBuf>, String> {
    let path = ctx.configs.join("robustness.ron");
    let (cfg, table, table_path) = RobustnessConfig::load(&path).map_err(|e| e.to_string())?;
    let profile = table
        .profile(&ctx.profile, &table_path)
        .map_err(|e| e.to_string())?
        .clone();
    let zoo_index = crate::tables::ZooIndex::load(&ctx.configs)?;
    let swept = TableConfig {
        rows: cfg.rows.clone(),
        ..table.clone()
    };
    let mut cells = Vec::new();
    let mut plans: Vec<VictimPlan> = Vec::new();
    for col in table
        .columns
        .iter()
        .filter(|c| cfg.eps.contains_key(&c.env))
    {
        let zv = match column_victims(&table, col, &zoo_index, &ctx.zoo) {
            Ok(zv) => zv,
            Err(e) => {
                eprintln!("robustness: skipping {}-{}: {e}", col.env, col.algo);
                continue;
            }
        };
        let start = cells.len();
        cells.extend(column_cells(&table, col, &zv, &profile)?);
        let full = start..cells.len();
        let mut sweep = Vec::new();
        for &eps in cfg.eps[&col.env].iter().filter(|e| **e != col.eps) {
            let at = Column { eps, ..col.clone() };
            let start = cells.len();
            cells.extend(column_cells(&swept, &at, &zv, &profile)?);
            sweep.push((eps, start..cells.len()));
        }
        plans.push(VictimPlan {
            column: col,
            full,
            sweep,
        });
    }
    let opts = crate::runner::RunOptions {
        threads: ctx.threads,
        progress: true,
        title: "robustness".into(),
        start_order: Some(crate::tables::longest_first(&cells)),
        work: ctx.work.clone(),
    };
    let Some(results) = crate::runner::run_cells(&cells, &ctx.cache, &opts)? else {
        return Ok(Vec::new());
    };
    let mut written = Vec::new();
    for env in cfg.eps.keys() {
        let mine: Vec<&VictimPlan> = plans.iter().filter(|p| &p.column.env == env).collect();
        if mine.is_empty() {
            continue;
        }
        let mut series = Vec::new();
        let mut markers = Vec::new();
        let mut csv = Vec::new();
        for p in &mine {
            let algo = p.column.algo;
            let full = &results[p.full.clone()];
            let natural = natural_line(&lines(&table))
                .map(|i| &full[i])
                .expect("the config check keeps a none row");
            // The table's lines restricted to the figure's rows, at the table's ε.
            let at_table: Vec<EvalResult> = lines(&table)
                .into_iter()
                .zip(full)
                .filter(|((row, _), _)| cfg.rows.contains(row))
                .map(|(_, r)| r.clone())
                .collect();
            let mut points: Vec<(f32, Option<(String, EvalResult)>)> = p
                .sweep
                .iter()
                .map(|(eps, span)| {
                    let w = worst(&swept, &results[span.clone()]);
                    (*eps, w.map(|(l, r)| (l, r.clone())))
                })
                .collect();
            points.push((
                p.column.eps,
                worst(&swept, &at_table).map(|(l, r)| (l, r.clone())),
            ));
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut s = Series {
                label: format!("{algo}: worst over the sweep's attacks"),
                x: vec![0.0],
                mean: vec![natural.mean],
                std: vec![natural.std],
                style: SeriesStyle::Line,
                point_labels: vec![String::new()],
            };
            csv.push(csv_line(env, algo, 0.0, "none", natural, "none"));
            for (eps, w) in &points {
                let Some((label, r)) = w else { continue };
                s.x.push(f64::from(*eps));
                s.mean.push(r.mean);
                s.std.push(r.std);
                s.point_labels.push(label.clone());
                csv.push(csv_line(env, algo, *eps, label, r, "sweep"));
            }
            series.push(s);
            if let Some((label, r)) = worst(&table, full) {
                markers.push(Series {
                    label: format!("{algo}: worst over every attack of the table (ε of the table)"),
                    x: vec![f64::from(p.column.eps)],
                    mean: vec![r.mean],
                    std: Vec::new(),
                    style: SeriesStyle::Markers {
                        like: series.len() - 1,
                    },
                    point_labels: vec![label.clone()],
                });
                csv.push(csv_line(env, algo, p.column.eps, &label, r, "table"));
            }
        }
        series.extend(markers);
        let episodes = profile.episodes;
        let fig = LinePlot {
            title: format!("{env}: worst-case return vs ε per victim ({episodes} episodes)"),
            x_label: format!(
                "ε ({} on the normalised observation)",
                crate::tables::ball_text(table.norm)
            ),
            y_label: "return (lowest mean over the attacks)".into(),
            series,
        };
        let stem = ctx.out.join(format!("robustness_{env}"));
        written.extend(save(&fig, &stem).map_err(|e| e.to_string())?);
        let csv_path = ctx.out.join(format!("robustness_{env}.csv"));
        let text = csv_table(
            &[
                "env",
                "algo",
                "eps",
                "worst_attack",
                "return_mean",
                "return_std",
                "episodes",
                "over",
            ],
            &csv,
        );
        write_atomic(&csv_path, &text).map_err(|e| format!("{}: {e}", csv_path.display()))?;
        written.push(csv_path);
    }
    Ok(written)
}

/// One CSV line: the worst attack `label` at `eps` for victim `algo`, found over the sweep's
/// attacks (`over = sweep`), the table's (`table`) or none (the unattacked return).
fn csv_line(
    env: &str,
    algo: feint_agents::Algo,
    eps: f32,
    label: &str,
    r: &EvalResult,
    over: &str,
) -> Vec<String> {
    vec![
        env.into(),
        algo.to_string(),
        eps.to_string(),
        label.into(),
        format!("{:.3}", r.mean),
        format!("{:.3}", r.std),
        r.returns.len().to_string(),
        over.into(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A copy of the committed configs with `robustness.ron` replaced by `text`.
    fn configs_with(name: &str, text: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("feint-robustness-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let committed = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/robust.ron");
        std::fs::copy(committed, dir.join("robust.ron")).unwrap();
        std::fs::write(dir.join("robustness.ron"), text).unwrap();
        dir
    }

    #[test]
    fn the_committed_config_sweeps_the_robust_table() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/robustness.ron");
        let (cfg, table, _) = RobustnessConfig::load(&path).unwrap();
        assert_eq!(table.output, "robust");
        // Every swept row is a row of the table, so the table-ε points are its cells.
        assert!(cfg.rows.iter().all(|r| table.rows.contains(r)));
        for (env, grid) in &cfg.eps {
            let col = table.columns.iter().find(|c| &c.env == env).unwrap();
            assert!(grid.contains(&col.eps), "{env}: the table's ε is a point");
        }
    }

    #[test]
    fn bad_configs_name_their_field() {
        let cases = [
            (
                "none",
                r#"(table: "robust", rows: ["none", "random"], eps: {"hopper": [0.1]})"#,
                "rows",
            ),
            (
                "grid",
                r#"(table: "robust", rows: ["random"], eps: {"hopper": [0.1, 0.05]})"#,
                "strictly increasing",
            ),
            (
                "env",
                r#"(table: "robust", rows: ["random"], eps: {"pong": [0.1]})"#,
                "env `pong` has no column",
            ),
            (
                "table",
                r#"(table: "nope", rows: ["random"], eps: {"hopper": [0.1]})"#,
                "nope.ron",
            ),
        ];
        for (name, text, words) in cases {
            let dir = configs_with(name, text);
            let err = RobustnessConfig::load(&dir.join("robustness.ron"))
                .err()
                .unwrap_or_else(|| panic!("{name}: accepted"))
                .to_string();
            let _ = std::fs::remove_dir_all(&dir);
            assert!(err.contains(words), "{name}: {err}");
        }
    }
}
