//! The threat model: which perturbed observations an adversary may show.
//!
//! The ball is `‖(x − s) ⊘ scale‖ ≤ r` around the clean observation `s`, with
//! `r = ε` for ℓ∞ and `r = ε·√n` for ℓ2 over `n` elements (the paper's ℓ2 budget: ε is a
//! per-element RMS size, so one ε means the same on any frame size). `scale` is the victim's
//! observation-normaliser std (ε measured on the normalised observation, as SA-PPO/ATLA do) or
//! 1. An optional `clamp` keeps every element in a valid range (`[0, 1]` for pixels).

use crate::AttackError;

/// The norm of the ball; configs and the CLI spell it `linf` or `l2`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Norm {
    /// Max-norm: every element moves by at most `ε·scaleᵢ`.
    #[default]
    Linf,
    /// Euclidean norm with radius `ε·√n` (in scaled units).
    L2,
}

impl Norm {
    /// `linf` or `l2`.
    pub fn name(self) -> &'static str {
        match self {
            Norm::Linf => "linf",
            Norm::L2 => "l2",
        }
    }
}

impl std::str::FromStr for Norm {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "linf" => Ok(Norm::Linf),
            "l2" => Ok(Norm::L2),
            other => Err(format!("unknown norm `{other}`; valid: linf, l2")),
        }
    }
}

/// An ε-ball around the clean observation, optionally clamped to a valid range.
#[derive(Debug, Clone, PartialEq)]
pub struct ThreatModel {
    /// The norm.
    pub norm: Norm,
    /// The budget ε (see the module docs for the radius it gives).
    pub eps: f32,
    /// Per-element scale (normaliser std); `None` means 1 everywhere.
    pub scale: Option<Vec<f32>>,
    /// Valid range of every element, e.g. `(0, 1)` for pixels.
    pub clamp: Option<(f32, f32)>,
}

impl ThreatModel {
    /// A ball of budget `eps` under `norm`, unscaled and unclamped.
    ///
    /// # Errors
    /// [`AttackError::InvalidEps`] for NaN, infinite or negative `eps`.
    pub fn new(norm: Norm, eps: f32) -> Result<Self, AttackError> {
        if !eps.is_finite() || eps < 0.0 {
            return Err(AttackError::InvalidEps {
                attack: "threat-model".into(),
                eps,
            });
        }
        Ok(Self {
            norm,
            eps,
            scale: None,
            clamp: None,
        })
    }

    /// The pixel threat model: ℓ2 with radius `ε·√n`, clamped to `[0, 1]`.
    ///
    /// # Errors
    /// As [`ThreatModel::new`].
    pub fn pixels(eps: f32) -> Result<Self, AttackError> {
        Ok(Self::new(Norm::L2, eps)?.with_clamp(0.0, 1.0))
    }

    /// Measures the ball in units of `scale` (all entries finite and > 0).
    ///
    /// # Errors
    /// [`AttackError::InvalidScale`] for a non-positive or non-finite entry.
    pub fn with_scale(mut self, scale: Vec<f32>) -> Result<Self, AttackError> {
        if let Some((i, v)) = scale
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && **v > 0.0))
        {
            return Err(AttackError::InvalidScale {
                detail: format!("scale[{i}] = {v}; every scale must be finite and > 0"),
            });
        }
        self.scale = Some(scale);
        Ok(self)
    }

    /// Keeps every element in `[low, high]`.
    #[must_use]
    pub fn with_clamp(mut self, low: f32, high: f32) -> Self {
        self.clamp = Some((low, high));
        self
    }

    /// The radius in scaled units for `n`-element observations.
    pub fn radius(&self, n: usize) -> f32 {
        match self.norm {
            Norm::Linf => self.eps,
            Norm::L2 => self.eps * (n as f32).sqrt(),
        }
    }

    fn scale_of(&self, i: usize) -> f32 {
        self.scale.as_ref().map_or(1.0, |s| s[i])
    }

    fn check_len(&self, n: usize) {
        if let Some(s) = &self.scale {
            assert_eq!(
                s.len(),
                n,
                "threat model scale has {} entries for a {n}-element obs",
                s.len()
            );
        }
    }

    /// The distance of `x` from `clean` in the ball's norm and scaled units.
    ///
    /// # Panics
    /// If the lengths differ (programmer error).
    pub fn distance(&self, clean: &[f32], x: &[f32]) -> f32 {
        assert_eq!(
            clean.len(),
            x.len(),
            "ThreatModel::distance: length mismatch"
        );
        self.check_len(x.len());
        // Unscaled, `(v − c) / 1` is `v − c` exactly: skip the per-element division there
        // (the pixel balls), which the serial ℓ2 sum would otherwise wait on.
        match &self.scale {
            None => Self::norm_of(self.norm, clean.iter().zip(x).map(|(c, v)| v - c)),
            Some(s) => Self::norm_of(
                self.norm,
                clean.iter().zip(x).zip(s).map(|((c, v), s)| (v - c) / s),
            ),
        }
    }

    /// The ℓ∞ or ℓ2 norm of `z`, summed in order (the bits every committed result has).
    fn norm_of(norm: Norm, z: impl Iterator<Item = f32>) -> f32 {
        match norm {
            Norm::Linf => z.fold(0.0, |m, d| m.max(d.abs())),
            Norm::L2 => z.map(|d| d * d).sum::<f32>().sqrt(),
        }
    }

    /// Whether `x` is inside the ball (with relative slack `1e-5` for rounding) and the clamp.
    pub fn contains(&self, clean: &[f32], x: &[f32]) -> bool {
        let r = self.radius(x.len());
        let in_range = self
            .clamp
            .is_none_or(|(lo, hi)| x.iter().all(|v| (lo..=hi).contains(v)));
        in_range
            && x.iter().all(|v| v.is_finite())
            && self.distance(clean, x) <= r * (1.0 + 1e-5) + 1e-6
    }

    /// Projects `x` into the ball around `clean`, then clamps it into the valid range.
    ///
    /// Clamping after projecting keeps the point inside the ball whenever `clean` is in the
    /// range (each element only moves toward `clean`), so the result is always admissible.
    /// NaN elements of `x` are replaced by the clean value.
    pub fn project(&self, clean: &[f32], x: &mut [f32]) {
        assert_eq!(
            clean.len(),
            x.len(),
            "ThreatModel::project: length mismatch"
        );
        self.check_len(x.len());
        let r = self.radius(x.len());
        for (v, c) in x.iter_mut().zip(clean) {
            if !v.is_finite() {
                *v = *c;
            }
        }
        match self.norm {
            Norm::Linf => {
                for (i, (v, c)) in x.iter_mut().zip(clean).enumerate() {
                    let b = r * self.scale_of(i);
                    *v = v.clamp(c - b, c + b);
                }
            }
            Norm::L2 => {
                let d = self.distance(clean, x);
                if d > r {
                    let k = r / d;
                    for (v, c) in x.iter_mut().zip(clean) {
                        *v = c + (*v - c) * k;
                    }
                }
            }
        }
        if let Some((lo, hi)) = self.clamp {
            for v in x.iter_mut() {
                *v = v.clamp(lo, hi);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_eps_and_scale() {
        assert!(matches!(
            ThreatModel::new(Norm::Linf, -0.1),
            Err(AttackError::InvalidEps { .. })
        ));
        assert!(ThreatModel::new(Norm::L2, f32::NAN).is_err());
        let err = ThreatModel::new(Norm::Linf, 0.1)
            .unwrap()
            .with_scale(vec![1.0, 0.0])
            .unwrap_err();
        assert!(err.to_string().contains("scale[1] = 0"), "{err}");
    }

    #[test]
    fn linf_projection_is_elementwise_and_scaled() {
        let t = ThreatModel::new(Norm::Linf, 0.1)
            .unwrap()
            .with_scale(vec![1.0, 2.0])
            .unwrap();
        let clean = [0.0, 0.0];
        let mut x = [0.5, -0.5];
        t.project(&clean, &mut x);
        assert_eq!(x, [0.1, -0.2]);
        assert!(t.contains(&clean, &x));
        assert!((t.distance(&clean, &x) - 0.1).abs() < 1e-7);
    }

    #[test]
    fn l2_radius_grows_with_sqrt_n_and_clamp_keeps_pixels_valid() {
        let t = ThreatModel::pixels(0.5).unwrap();
        assert!((t.radius(16) - 2.0).abs() < 1e-6);
        let clean = vec![0.9; 16];
        let mut x = vec![3.0; 16];
        t.project(&clean, &mut x);
        assert!(x.iter().all(|&v| (0.0..=1.0).contains(&v)));
        assert!(t.contains(&clean, &x));
        // Radial projection without clamping lands exactly on the sphere.
        let t = ThreatModel::new(Norm::L2, 0.5).unwrap();
        let mut y = vec![3.0; 16];
        t.project(&clean, &mut y);
        assert!((t.distance(&clean, &y) - 2.0).abs() < 1e-5);
    }
}
