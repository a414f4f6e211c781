//! Confidence intervals for the tables: which row is the lowest is claimed only where its
//! interval separates from the next one's.
//!
//! A cell's episodes are independent draws of its return (each its own reset seed), so the
//! 95% interval for the mean is Student's t with n − 1 degrees of freedom on the sample std:
//! mean ± t₀.₉₇₅,ₙ₋₁ · s / √n. With the arcade tables' 5 episodes t is 2.776, so an interval
//! spans ±1.24 sample stds; with locomotion's 50, ±0.28.

/// Two-sided 97.5% quantiles of Student's t for 1 to 30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

/// The 97.5% quantile of Student's t with `df` degrees of freedom: the table to 30, then the
/// Cornish–Fisher expansion around the normal's 1.959964 (within 2·10⁻⁴ of the exact value
/// from 31 on). `None` for `df` 0 (a single episode has no interval).
pub fn t975(df: usize) -> Option<f64> {
    match df {
        0 => None,
        1..=30 => Some(T975[df - 1]),
        _ => {
            let (z, v) = (1.959_964_f64, df as f64);
            let g1 = (z.powi(3) + z) / 4.0;
            let g2 = (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / 96.0;
            Some(z + g1 / v + g2 / (v * v))
        }
    }
}

/// The 95% confidence interval `(low, high)` of the mean of `xs`; `None` for fewer than two.
pub fn ci95(xs: &[f64]) -> Option<(f64, f64)> {
    let n = xs.len();
    let t = t975(n.checked_sub(1)?)?;
    let mean = xs.iter().sum::<f64>() / n as f64;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let half = t * (var / n as f64).sqrt();
    Some((mean - half, mean + half))
}

/// Of candidate rows given as `(index, mean, episode returns)`, the one with the lowest mean
/// (the first of equal ones) and whether its 95% interval lies wholly below that of every other
/// row (the next-lowest decides). A lone candidate is separated by default; a row without an
/// interval (one episode) separates from nothing.
pub fn lowest_separated<'a>(
    rows: impl IntoIterator<Item = (usize, f64, &'a [f64])>,
) -> Option<(usize, bool)> {
    let mut by_mean: Vec<(usize, f64, &[f64])> = rows.into_iter().collect();
    by_mean.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    let (lowest, next) = (by_mean.first()?, by_mean.get(1));
    let separated = match next {
        None => true,
        Some(next) => match (ci95(lowest.2), ci95(next.2)) {
            (Some((_, hi)), Some((lo, _))) => hi < lo,
            _ => false,
        },
    };
    Some((lowest.0, separated))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_of_five_returns_is_t4_sample_std_over_root_five() {
        let xs = [1.0, 2.0, 3.0, 4.0, 5.0];
        // mean 3, sample std √2.5; half-width 2.776 · √2.5 / √5 = 2.776 · √0.5.
        let (lo, hi) = ci95(&xs).unwrap();
        let half = 2.776 * 0.5f64.sqrt();
        assert!((lo - (3.0 - half)).abs() < 1e-12, "{lo}");
        assert!((hi - (3.0 + half)).abs() < 1e-12, "{hi}");
        assert_eq!(ci95(&[7.0]), None);
        assert_eq!(ci95(&[]), None);
    }

    #[test]
    fn the_expansion_meets_the_table_and_tends_to_the_normal() {
        // Exact quantiles: df 30 2.0423, 40 2.0211, 60 2.0003, 120 1.9799.
        for (df, exact) in [(30usize, 2.0423), (40, 2.0211), (60, 2.0003), (120, 1.9799)] {
            let expansion = {
                let z = 1.959_964_f64;
                let v = df as f64;
                z + (z.powi(3) + z) / (4.0 * v)
                    + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * v * v)
            };
            assert!((expansion - exact).abs() < 2e-4, "df {df}: {expansion}");
            if df > 30 {
                assert_eq!(t975(df), Some(expansion));
            }
        }
        assert_eq!(t975(0), None);
        assert_eq!(t975(4), Some(2.776));
    }

    #[test]
    fn only_an_interval_clear_of_the_next_row_is_separated() {
        let far = [100.0, 101.0, 99.0];
        let low = [1.0, 2.0, 3.0];
        let near = [2.0, 3.0, 4.0];
        fn row(i: usize, xs: &[f64]) -> (usize, f64, &[f64]) {
            (i, xs.iter().sum::<f64>() / xs.len() as f64, xs)
        }
        assert_eq!(
            lowest_separated([row(0, &far), row(1, &low)]),
            Some((1, true))
        );
        assert_eq!(
            lowest_separated([row(0, &near), row(1, &low), row(2, &far)]),
            Some((1, false))
        );
        assert_eq!(lowest_separated([row(3, &near)]), Some((3, true)));
        assert_eq!(
            lowest_separated([row(0, &[5.0]), row(1, &[9.0])]),
            Some((0, false))
        );
        assert_eq!(lowest_separated(std::iter::empty()), None);
    }
}
