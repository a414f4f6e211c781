//! Reachability of a targeted attack's target: how close the attacked victim gets to the
//! action the attack asks for (the two-stage attack's π⁻), measured at every step of the
//! evaluation loop. It tells a user *why* a targeted attack fails: a target no ε-ball
//! perturbation can make the victim produce leaves a large gap however well PGD optimises.
//!
//! - Gaussian victims: the RMS over action dimensions of `clip(μ_victim) − clip(μ_target)`,
//!   both means clipped into the action box: the distance between the actions the env
//!   executes (a mean past a bound asks for nothing more than the bound, for either policy),
//!   per step; the summary is the median over steps, at the clean and at the attacked
//!   observation.
//! - Categorical victims: whether the victim's argmax equals the target's (a hit); the
//!   summary is the hit rate, the share of steps that hit.

use feint_agents::DistBatch;
use feint_envs::Space;
use serde::{Deserialize, Serialize};

/// Which gap a summary measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GapKind {
    /// Median RMS distance between the victim's and the target's mean actions, both clipped
    /// into the action box.
    ActionRms,
    /// Share of steps where the victim's argmax equals the target's.
    HitRate,
}

/// Per-step gaps of one evaluation, clean and attacked, in step order.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetGap {
    /// The measure.
    pub kind: GapKind,
    /// At the clean observation (how far the unattacked victim is from the target).
    pub clean: Vec<f64>,
    /// At the observation the attack showed.
    pub attacked: Vec<f64>,
}

/// One evaluation's gap, summarised: the median RMS distance, or the hit rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GapSummary {
    /// The measure.
    pub kind: GapKind,
    /// At the clean observation.
    pub clean: f64,
    /// At the attacked observation.
    pub attacked: f64,
}

impl TargetGap {
    /// An empty record of `kind`.
    pub fn new(kind: GapKind) -> Self {
        Self {
            kind,
            clean: Vec::new(),
            attacked: Vec::new(),
        }
    }

    /// Records one batch of steps: `target` (the attack's target distribution at the clean
    /// observations), the victim's output at the clean and at the shown observations.
    pub fn record(
        &mut self,
        target: &DistBatch,
        clean: &DistBatch,
        attacked: &DistBatch,
        space: &Space,
    ) {
        for row in 0..target.batch() {
            self.clean.push(step_gap(target, clean, row, space));
            self.attacked.push(step_gap(target, attacked, row, space));
        }
    }

    /// The summary (median for [`GapKind::ActionRms`], mean for [`GapKind::HitRate`]);
    /// `None` before any step.
    pub fn summary(&self) -> Option<GapSummary> {
        if self.clean.is_empty() {
            return None;
        }
        let stat = |v: &[f64]| match self.kind {
            GapKind::ActionRms => median(v),
            GapKind::HitRate => v.iter().sum::<f64>() / v.len() as f64,
        };
        Some(GapSummary {
            kind: self.kind,
            clean: stat(&self.clean),
            attacked: stat(&self.attacked),
        })
    }
}

/// The kind of gap for a victim whose outputs look like `dist`.
pub fn gap_kind(dist: &DistBatch) -> GapKind {
    match dist {
        DistBatch::Gaussian { .. } => GapKind::ActionRms,
        DistBatch::Categorical { .. } => GapKind::HitRate,
    }
}

/// Row `row`'s gap between `target` and `victim`: the RMS distance between their clipped
/// mean actions, or 1 for a hit and 0 for a miss.
fn step_gap(target: &DistBatch, victim: &DistBatch, row: usize, space: &Space) -> f64 {
    match (target, victim) {
        (DistBatch::Gaussian { mean: t, dim, .. }, DistBatch::Gaussian { mean: v, .. }) => {
            let (t, v) = (
                &t[row * dim..(row + 1) * dim],
                &v[row * dim..(row + 1) * dim],
            );
            let sq: f64 = t
                .iter()
                .zip(v)
                .enumerate()
                .map(|(j, (&tj, &vj))| {
                    let clip = |x: f32| match space {
                        Space::Box(b) => x.clamp(b.low[j], b.high[j]),
                        Space::Discrete(_) => x,
                    };
                    f64::from(clip(vj) - clip(tj)).powi(2)
                })
                .sum();
            (sq / *dim as f64).sqrt()
        }
        _ => f64::from(u8::from(target.mode(row) == victim.mode(row))),
    }
}

/// The median of `v` (the mean of the two middle values for an even count; NaN when empty).
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use feint_envs::BoxSpace;

    #[test]
    fn gaussian_gap_is_the_rms_distance_between_clipped_actions() {
        let space = Space::Box(BoxSpace::uniform(-1.0, 1.0, &[2]));
        let g = |mean: Vec<f32>| DistBatch::Gaussian {
            log_std: vec![0.0; mean.len()],
            mean,
            dim: 2,
        };
        // Target (3, 0) clips to (1, 0); victim clean (0, 0), attacked (0.5, 0).
        let mut gap = TargetGap::new(GapKind::ActionRms);
        gap.record(
            &g(vec![3.0, 0.0]),
            &g(vec![0.0, 0.0]),
            &g(vec![0.5, 0.0]),
            &space,
        );
        assert_eq!(gap.clean, vec![(0.5f64).sqrt()]);
        assert_eq!(gap.attacked, vec![(0.125f64).sqrt()]);
        // Median over steps.
        gap.record(
            &g(vec![0.0, 0.0]),
            &g(vec![0.0, 0.0]),
            &g(vec![0.0, 0.0]),
            &space,
        );
        gap.record(
            &g(vec![0.0, 0.0]),
            &g(vec![2.0, 2.0]),
            &g(vec![1.0, 1.0]),
            &space,
        );
        let s = gap.summary().unwrap();
        assert_eq!(s.clean, (0.5f64).sqrt());
        assert_eq!(s.attacked, (0.125f64).sqrt());
    }

    #[test]
    fn categorical_gap_is_the_hit_rate() {
        let c = |logits: Vec<f32>| DistBatch::Categorical { logits, n: 3 };
        let space = Space::Discrete(3);
        let mut gap = TargetGap::new(GapKind::HitRate);
        // Two rows: the target picks 2 and 0; clean victim 1 and 0; attacked 2 and 1.
        gap.record(
            &c(vec![0.0, 0.0, 1.0, 1.0, 0.0, 0.0]),
            &c(vec![0.0, 1.0, 0.0, 1.0, 0.0, 0.0]),
            &c(vec![0.0, 0.0, 1.0, 0.0, 1.0, 0.0]),
            &space,
        );
        let s = gap.summary().unwrap();
        assert_eq!((s.clean, s.attacked), (0.5, 0.5));
        assert_eq!(gap.clean, vec![0.0, 1.0]);
        assert_eq!(gap.attacked, vec![1.0, 0.0]);
        assert!(TargetGap::new(GapKind::HitRate).summary().is_none());
    }
}
