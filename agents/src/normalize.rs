//! Running statistics: the observation normaliser that lives inside a policy (frozen at
//! evaluation, saved in checkpoints) and the return-based reward scaler of training.
//!
//! Both follow Gymnasium's `NormalizeObservation` / `NormalizeReward` (which CleanRL's
//! continuous PPO wraps its env in): Chan et al.'s parallel mean/variance update, initial
//! count `1e-4`, `ε = 1e-8`, clipping at ±10.

use serde::{Deserialize, Serialize};

/// Per-element running mean and (population) variance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    /// Running mean per element.
    pub mean: Vec<f64>,
    /// Running variance per element.
    pub var: Vec<f64>,
    /// Number of samples seen (starts at `1e-4`, as Gymnasium).
    pub count: f64,
}

impl RunningMeanStd {
    /// Mean 0, variance 1, count `1e-4`.
    pub fn new(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    /// Folds in `rows` (each of length `dim`).
    #[allow(clippy::needless_range_loop)] // column-wise over row-major rows
    pub fn update(&mut self, rows: &[Vec<f64>]) {
        if rows.is_empty() {
            return;
        }
        let n = rows.len() as f64;
        let dim = self.mean.len();
        for j in 0..dim {
            let bm = rows.iter().map(|r| r[j]).sum::<f64>() / n;
            let bv = rows.iter().map(|r| (r[j] - bm).powi(2)).sum::<f64>() / n;
            let delta = bm - self.mean[j];
            let tot = self.count + n;
            let m2 = self.var[j] * self.count + bv * n + delta * delta * self.count * n / tot;
            self.mean[j] += delta * n / tot;
            self.var[j] = m2 / tot;
        }
        self.count += n;
    }
}

/// The observation normaliser of a policy: `clip((x − μ) / sqrt(σ² + 1e-8), ±clip)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsNormalizer {
    /// The statistics.
    pub rms: RunningMeanStd,
    /// Clip bound of normalised values (10).
    pub clip: f32,
    /// When false, `normalize` is the identity and `scale` is `None`.
    pub enabled: bool,
    /// When true, `observe` does nothing (evaluation).
    pub frozen: bool,
}

impl ObsNormalizer {
    /// A fresh normaliser for `dim`-vectors.
    pub fn new(dim: usize, enabled: bool) -> Self {
        Self {
            rms: RunningMeanStd::new(dim),
            clip: 10.0,
            enabled,
            frozen: false,
        }
    }

    /// Updates the statistics with a batch of raw observations (unless frozen or disabled).
    pub fn observe(&mut self, rows: &[Vec<f32>]) {
        if self.enabled && !self.frozen {
            let r: Vec<Vec<f64>> = rows
                .iter()
                .map(|o| o.iter().map(|&v| f64::from(v)).collect())
                .collect();
            self.rms.update(&r);
        }
    }

    /// `sqrt(σ² + 1e-8)` per element.
    pub fn std(&self) -> Vec<f32> {
        self.rms
            .var
            .iter()
            .map(|v| (v + 1e-8).sqrt() as f32)
            .collect()
    }

    /// The per-element scale attacks see (`None` when disabled).
    pub fn scale(&self) -> Option<Vec<f32>> {
        self.enabled.then(|| self.std())
    }

    /// Normalises one raw observation.
    pub fn normalize(&self, obs: &[f32]) -> Vec<f32> {
        let mut out = obs.to_vec();
        self.normalize_into(&mut out);
        out
    }

    /// Normalises in place.
    pub fn normalize_into(&self, obs: &mut [f32]) {
        if !self.enabled {
            return;
        }
        for (j, v) in obs.iter_mut().enumerate() {
            let z = (f64::from(*v) - self.rms.mean[j]) / (self.rms.var[j] + 1e-8).sqrt();
            *v = (z as f32).clamp(-self.clip, self.clip);
        }
    }

    /// Back-propagates `∂L/∂(normalised obs)` to `∂L/∂(raw obs)` for raw `obs`: `1/σ` inside
    /// the clip range, `0` where the value was clipped.
    pub fn backward(&self, obs: &[f32], grad: &mut [f32]) {
        if !self.enabled {
            return;
        }
        for (j, (g, &x)) in grad.iter_mut().zip(obs).enumerate() {
            let s = (self.rms.var[j] + 1e-8).sqrt();
            let z = (f64::from(x) - self.rms.mean[j]) / s;
            *g = if (z as f32).abs() >= self.clip {
                0.0
            } else {
                (f64::from(*g) / s) as f32
            };
        }
    }
}

/// Scales rewards by the running std of the discounted return (Gymnasium `NormalizeReward`),
/// one return accumulator per sub-env, then clips to ±`clip`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardScaler {
    /// Statistics of the discounted return.
    pub rms: RunningMeanStd,
    /// Discounted return per sub-env.
    pub returns: Vec<f64>,
    /// Discount.
    pub gamma: f64,
    /// Clip bound (10).
    pub clip: f64,
    /// When false, rewards pass unchanged.
    pub enabled: bool,
}

impl RewardScaler {
    /// A fresh scaler for `n` sub-envs.
    pub fn new(n: usize, gamma: f64, enabled: bool) -> Self {
        Self {
            rms: RunningMeanStd::new(1),
            returns: vec![0.0; n],
            gamma,
            clip: 10.0,
            enabled,
        }
    }

    /// Scales one step's rewards; `ended[i]` resets sub-env `i`'s return afterwards.
    pub fn scale(&mut self, rewards: &[f64], ended: &[bool]) -> Vec<f64> {
        if !self.enabled {
            return rewards.to_vec();
        }
        for (g, &r) in self.returns.iter_mut().zip(rewards) {
            *g = *g * self.gamma + r;
        }
        let rows: Vec<Vec<f64>> = self.returns.iter().map(|&g| vec![g]).collect();
        self.rms.update(&rows);
        let s = (self.rms.var[0] + 1e-8).sqrt();
        for (g, &e) in self.returns.iter_mut().zip(ended) {
            if e {
                *g = 0.0;
            }
        }
        rewards
            .iter()
            .map(|r| (r / s).clamp(-self.clip, self.clip))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_stats_match_the_batch_moments() {
        let mut rms = RunningMeanStd::new(1);
        let xs: Vec<f64> = (0..1000)
            .map(|i| (i as f64 * 0.37).sin() * 3.0 + 2.0)
            .collect();
        for chunk in xs.chunks(7) {
            rms.update(&chunk.iter().map(|&x| vec![x]).collect::<Vec<_>>());
        }
        let m = xs.iter().sum::<f64>() / 1000.0;
        let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 1000.0;
        assert!((rms.mean[0] - m).abs() < 1e-4, "{} {m}", rms.mean[0]);
        assert!((rms.var[0] - v).abs() < 1e-3, "{} {v}", rms.var[0]);
    }

    #[test]
    fn normaliser_clips_freezes_and_backprops() {
        let mut n = ObsNormalizer::new(2, true);
        n.observe(&[vec![0.0, 10.0], vec![2.0, 10.0]]);
        n.frozen = true;
        let before = n.clone();
        n.observe(&[vec![100.0, 100.0]]);
        assert_eq!(n, before, "frozen");
        let z = n.normalize(&[1.0, 1e6]);
        assert!(z[0].abs() < 1e-3 && z[1] == 10.0, "{z:?}");
        let mut g = vec![1.0, 1.0];
        n.backward(&[1.0, 1e6], &mut g);
        assert!((g[0] - 1.0).abs() < 1e-3 && g[1] == 0.0, "{g:?}");
    }
}
