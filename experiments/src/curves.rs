//! Learning curves from a run's `curve.csv` (`global_step,metric,value` rows with CleanRL's
//! keys): episodic returns binned by env step, mean ± std per bin.

use crate::plot::{LinePlot, Series};
use std::path::Path;

/// Bins of a learning curve.
pub const CURVE_BINS: usize = 50;

/// The `(global_step, metric, value)` fields of row `line` (1-based, for the error) of the
/// curve at `path`.
fn split_row<'a>(
    path: &Path,
    line_no: usize,
    line: &'a str,
) -> Result<(&'a str, &'a str, &'a str), String> {
    let mut parts = line.splitn(3, ',');
    match (parts.next(), parts.next(), parts.next()) {
        (Some(step), Some(metric), Some(value)) => Ok((step, metric, value)),
        _ => Err(format!(
            "{}:{line_no}: expected `global_step,metric,value`",
            path.display()
        )),
    }
}

/// `(global_step, episodic_return)` pairs of a `curve.csv`.
///
/// # Errors
/// An unreadable file or a malformed row (naming the file and line).
pub fn read_returns(path: &Path) -> Result<Vec<(f64, f64)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let (step, metric, value) = split_row(path, i + 1, line)?;
        if metric != "charts/episodic_return" {
            continue;
        }
        let parse = |s: &str| {
            s.parse::<f64>()
                .map_err(|e| format!("{}:{}: {e}", path.display(), i + 1))
        };
        out.push((parse(step)?, parse(value)?));
    }
    Ok(out)
}

/// Training wall time recovered from the `charts/SPS` rows (Σ Δsteps / SPS over the
/// iterations), so it survives `--resume`; `None` without SPS rows.
pub fn train_wall_secs(path: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(path).ok()?;
    let (mut clock, mut total, mut any) = (SpsClock::default(), 0.0, false);
    for (i, line) in text.lines().enumerate().skip(1) {
        let Ok((step, "charts/SPS", v)) = split_row(path, i + 1, line) else {
            continue;
        };
        let (Ok(step), Ok(sps)) = (step.parse(), v.parse()) else {
            continue;
        };
        if let Some(secs) = clock.secs(step, sps) {
            total += secs;
            any = true;
        }
    }
    any.then_some(total)
}

/// The wall time the `charts/SPS` rows of a curve stand for, row by row: Δsteps since the
/// previous SPS row over the row's rate (unparsable rows are skipped by the callers).
#[derive(Debug, Default)]
struct SpsClock {
    last_step: f64,
}

impl SpsClock {
    /// The seconds of the SPS row at `step` with rate `sps`; `None` for a rate that is not
    /// positive (the row still marks the step).
    fn secs(&mut self, step: f64, sps: f64) -> Option<f64> {
        let dt = step - self.last_step;
        self.last_step = step;
        (sps > 0.0).then(|| dt / sps)
    }
}

/// Env steps between the kept rows of a per-update metric in a thinned curve.
pub const CURVE_THIN_STEPS: u64 = 1000;

/// Episodes a thinned curve keeps one row each for; a curve with more averages them per `gap`.
pub const CURVE_MAX_EPISODES: usize = 10_000;

/// Thins a `curve.csv` in place for committing: keeps every episode row (`charts/episodic_*`)
/// and, of every other metric, its first and last rows and one row per `gap` env steps
/// between. A kept `charts/SPS` row becomes the mean rate over the rows it stands for, so
/// [`train_wall_secs`] is unchanged. A curve of more than [`CURVE_MAX_EPISODES`] episodes (a
/// deceptive hopper falls within ≈ 20 steps: 2M steps are ≈ 100k episodes, 8 MB) thins its
/// episode rows too, each kept row the mean of the episodes it stands for. A 3M-step DQN curve logged every update (4 env steps,
/// before [`feint_agents::run::METRIC_EVERY`]) is 146 MB as trained and 0.7 MB thinned, with
/// the same learning curve; logged every 100 steps it is still ≈ 6 MB. Idempotent; returns
/// whether the file changed (a curve already spaced ≥ `gap` is left byte-identical).
///
/// # Errors
/// An unreadable or unwritable file, or a malformed row (naming the file and line).
pub fn thin_curve(path: &Path, gap: u64) -> Result<bool, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let (step, metric, value) = split_row(path, i + 2, line)?;
        let step: u64 = step
            .parse()
            .map_err(|e| format!("{}:{}: global_step: {e}", path.display(), i + 2))?;
        rows.push((step, metric, value, line));
    }
    let mut last_of = std::collections::HashMap::new();
    for (i, r) in rows.iter().enumerate() {
        last_of.insert(r.1, i);
    }
    let episodes = rows
        .iter()
        .filter(|r| r.1 == "charts/episodic_return")
        .count();
    let every_episode = episodes <= CURVE_MAX_EPISODES;
    // Per episode metric, the sum and count of the dropped rows since its last kept one.
    let mut pending: std::collections::HashMap<&str, (f64, usize)> =
        std::collections::HashMap::new();
    let mut out = String::with_capacity(text.len() / 8);
    out.push_str(header);
    out.push('\n');
    let mut kept_at: std::collections::HashMap<&str, u64> = std::collections::HashMap::new();
    // The SPS rows since the last kept one: their count and the seconds they stand for.
    let (mut clock, mut secs, mut n, mut kept_sps_step) = (SpsClock::default(), 0.0, 0usize, 0u64);
    let mut dropped = false;
    for (i, &(step, metric, value, line)) in rows.iter().enumerate() {
        let is_sps = metric == "charts/SPS";
        if is_sps {
            if let Ok(sps) = value.parse() {
                secs += clock.secs(step as f64, sps).unwrap_or(0.0);
            }
            n += 1;
        }
        let is_episode = metric.starts_with("charts/episodic_");
        let keep = (is_episode && every_episode)
            || last_of[metric] == i
            || kept_at
                .get(metric)
                .is_none_or(|&k| step.saturating_sub(k) >= gap);
        if !keep {
            if is_episode {
                let value: f64 = value
                    .parse()
                    .map_err(|e| format!("{}:{}: value: {e}", path.display(), i + 2))?;
                let p = pending.entry(metric).or_default();
                (p.0, p.1) = (p.0 + value, p.1 + 1);
            }
            dropped = true;
            continue;
        }
        kept_at.insert(metric, step);
        let folded = pending.remove(metric).filter(|p| p.1 > 0);
        if is_sps && n > 1 && secs > 0.0 {
            let mean = (step - kept_sps_step) as f64 / secs;
            out.push_str(&format!("{step},charts/SPS,{mean}\n"));
        } else if let Some((sum, count)) = folded {
            let value: f64 = value
                .parse()
                .map_err(|e| format!("{}:{}: value: {e}", path.display(), i + 2))?;
            let mean = (sum + value) / (count + 1) as f64;
            out.push_str(&format!("{step},{metric},{mean}\n"));
        } else {
            out.push_str(line);
            out.push('\n');
        }
        if is_sps {
            (secs, n, kept_sps_step) = (0.0, 0, step);
        }
    }
    if !dropped {
        return Ok(false);
    }
    feint_io::write_atomic(path, out.as_bytes()).map_err(|e| e.to_string())?;
    Ok(true)
}

/// One series: returns binned into `bins` equal step ranges (empty bins skipped).
pub fn binned(label: &str, returns: &[(f64, f64)], bins: usize) -> Series {
    let max = returns.iter().map(|r| r.0).fold(0.0, f64::max).max(1.0);
    let mut sums = vec![(0.0, 0.0, 0usize); bins];
    for &(s, r) in returns {
        let b = (((s / max) * bins as f64) as usize).min(bins - 1);
        sums[b].0 += r;
        sums[b].1 += r * r;
        sums[b].2 += 1;
    }
    let mut series = Series {
        label: label.into(),
        x: vec![],
        mean: vec![],
        std: vec![],
        style: crate::plot::SeriesStyle::Line,
        point_labels: vec![],
    };
    for (b, &(s, s2, n)) in sums.iter().enumerate() {
        if n == 0 {
            continue;
        }
        let m = s / n as f64;
        series.x.push((b as f64 + 0.5) * max / bins as f64);
        series.mean.push(m);
        series.std.push((s2 / n as f64 - m * m).max(0.0).sqrt());
    }
    series
}

/// The learning-curve figure of the runs `(label, run dir)`.
///
/// # Errors
/// As [`read_returns`].
pub fn learning_curve(title: &str, runs: &[(String, &Path)]) -> Result<LinePlot, String> {
    let mut series = Vec::new();
    for (label, dir) in runs {
        let r = read_returns(&dir.join(feint_agents::run::CURVE_FILE))?;
        series.push(binned(label, &r, CURVE_BINS));
    }
    Ok(LinePlot {
        title: title.into(),
        x_label: "env steps".into(),
        y_label: "episodic return (training, mean ± std per bin)".into(),
        series,
    })
}

/// Writes `<dir>/curve.png` and `.svg` for one run directory.
///
/// # Errors
/// A curve or plotting failure, naming the file.
pub fn write_run_curve(dir: &Path, title: &str) -> Result<(), String> {
    let fig = learning_curve(title, &[("training".into(), dir)])?;
    crate::plot::save(&fig, &dir.join("curve")).map_err(|e| e.to_string())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh `curve.csv` path in its own temporary directory.
    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("feint-curve-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join("curve.csv")
    }

    /// A DQN-like curve: metrics every 4 steps, an episode every 500.
    fn dense_curve(steps: u64) -> String {
        let mut s = String::from("global_step,metric,value\n");
        for step in (4..=steps).step_by(4) {
            if step % 500 == 0 {
                s.push_str(&format!("{step},charts/episodic_return,{}\n", step / 10));
                s.push_str(&format!("{step},charts/episodic_length,500\n"));
            }
            s.push_str(&format!("{step},losses/td_loss,{}\n", 1.0 / step as f64));
            let sps = 300.0 + (step % 7) as f64 * 25.0;
            s.push_str(&format!("{step},charts/SPS,{sps}\n"));
        }
        s
    }

    #[test]
    fn thinning_keeps_episodes_and_wall_time_and_is_idempotent() {
        let path = scratch("idempotent");
        std::fs::write(&path, dense_curve(100_000)).unwrap();
        let wall = train_wall_secs(&path).unwrap();
        let returns = read_returns(&path).unwrap();
        assert!(thin_curve(&path, 1000).unwrap());
        let text = std::fs::read_to_string(&path).unwrap();
        // 200 episodes × 2 rows, and per metric rows at 4, 1004, …, 99004 and the last, 100000.
        let count = |m: &str| text.lines().filter(|l| l.contains(m)).count();
        assert_eq!(count("charts/episodic_"), 400);
        assert_eq!(count("losses/td_loss"), 101);
        assert_eq!(count("charts/SPS"), 101);
        assert_eq!(read_returns(&path).unwrap(), returns);
        let thinned = train_wall_secs(&path).unwrap();
        assert!((thinned - wall).abs() < 1e-9 * wall, "{thinned} vs {wall}");
        assert!(!thin_curve(&path, 1000).unwrap());
        assert_eq!(std::fs::read_to_string(&path).unwrap(), text);
    }

    #[test]
    fn a_curve_of_many_short_episodes_averages_them_per_gap() {
        let path = scratch("episodes");
        // 30,000 episodes of 10 steps, returns 0, 1, 2, …
        let mut s = String::from("global_step,metric,value\n");
        for e in 0..30_000u64 {
            s.push_str(&format!("{},charts/episodic_return,{e}\n", 10 * (e + 1)));
        }
        std::fs::write(&path, s).unwrap();
        assert!(thin_curve(&path, 1000).unwrap());
        let returns = read_returns(&path).unwrap();
        // The first row alone, then one per 1,000 steps (the mean of 100 episodes), and the
        // last (the mean of the 99 after 299,010).
        assert_eq!(returns.len(), 301);
        assert_eq!(returns[0], (10.0, 0.0));
        assert_eq!(returns[1], (1010.0, 50.5));
        assert_eq!(returns[300], (300_000.0, 29_950.0));
        assert!(!thin_curve(&path, 1000).unwrap());
    }

    #[test]
    fn a_curve_already_sparser_than_the_gap_is_left_byte_identical() {
        let path = scratch("sparse");
        let text = "global_step,metric,value\n2048,losses/value_loss,0.5\n2048,charts/SPS,900.25\n\
                    4096,losses/value_loss,0.25\n4096,charts/SPS,901\n";
        std::fs::write(&path, text).unwrap();
        assert!(!thin_curve(&path, 1000).unwrap());
        assert_eq!(std::fs::read_to_string(&path).unwrap(), text);
    }

    #[test]
    fn thinning_a_malformed_row_names_the_line() {
        let path = scratch("malformed");
        std::fs::write(
            &path,
            "global_step,metric,value\n4,charts/SPS,1\nx,charts/SPS,1\n",
        )
        .unwrap();
        let err = thin_curve(&path, 1000).unwrap_err();
        assert!(
            err.ends_with(":3: global_step: invalid digit found in string"),
            "{err}"
        );
    }

    #[test]
    fn bins_average_the_returns_in_each_step_range() {
        let r = [(10.0, 1.0), (20.0, 3.0), (90.0, 10.0), (100.0, 20.0)];
        let s = binned("x", &r, 2);
        assert_eq!(s.x, vec![25.0, 75.0]);
        assert_eq!(s.mean, vec![2.0, 15.0]);
        assert_eq!(s.std, vec![1.0, 5.0]);
    }
}
