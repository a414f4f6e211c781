//! Learning curves from a run's `curve.csv` (`global_step,metric,value` rows with CleanRL's
//! keys): episodic returns binned by env step, mean ± std per bin.

use crate::plot::{LinePlot, Series};
use std::path::Path;

/// Bins of a learning curve.
pub const CURVE_BINS: usize = 50;

/// `(global_step, episodic_return)` pairs of a `curve.csv`.
///
/// # Errors
/// An unreadable file or a malformed row (naming the file and line).
pub fn read_returns(path: &Path) -> Result<Vec<(f64, f64)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let mut parts = line.split(',');
        let (Some(step), Some(metric), Some(value)) = (parts.next(), parts.next(), parts.next())
        else {
            return Err(format!(
                "{}:{}: expected `global_step,metric,value`",
                path.display(),
                i + 1
            ));
        };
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
    let (mut last, mut total, mut any) = (0.0, 0.0, false);
    for line in text.lines().skip(1) {
        let mut p = line.split(',');
        let (Some(step), Some("charts/SPS"), Some(v)) = (p.next(), p.next(), p.next()) else {
            continue;
        };
        let (Ok(step), Ok(sps)) = (step.parse::<f64>(), v.parse::<f64>()) else {
            continue;
        };
        if sps > 0.0 {
            total += (step - last) / sps;
            any = true;
        }
        last = step;
    }
    any.then_some(total)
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

    #[test]
    fn bins_average_the_returns_in_each_step_range() {
        let r = [(10.0, 1.0), (20.0, 3.0), (90.0, 10.0), (100.0, 20.0)];
        let s = binned("x", &r, 2);
        assert_eq!(s.x, vec![25.0, 75.0]);
        assert_eq!(s.mean, vec![2.0, 15.0]);
        assert_eq!(s.std, vec![1.0, 5.0]);
    }
}
