//! Observation and action spaces: `Box` (vectors and CHW pixel frames) and `Discrete(n)`.
//!
//! Spaces own membership ([`BoxSpace::contains`], [`Space::contains`]) and sampling
//! ([`Space::sample`]), as in Gymnasium.

use crate::Action;
use rand::Rng;

/// A box `[low, high]` of `f32` vectors laid out with `shape` (row-major; CHW for frames).
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSpace {
    /// Lower bound per element (may be `-inf`).
    pub low: Vec<f32>,
    /// Upper bound per element (may be `+inf`).
    pub high: Vec<f32>,
    /// The shape; the product of its dims is `low.len()`.
    pub shape: Vec<usize>,
}

impl BoxSpace {
    /// A box with the same bounds on every element.
    ///
    /// # Panics
    /// If `low > high` or a dim is zero (programmer error).
    pub fn uniform(low: f32, high: f32, shape: &[usize]) -> Self {
        assert!(low <= high, "BoxSpace::uniform: low {low} > high {high}");
        let n: usize = shape.iter().product();
        assert!(n > 0, "BoxSpace::uniform: empty shape {shape:?}");
        Self {
            low: vec![low; n],
            high: vec![high; n],
            shape: shape.to_vec(),
        }
    }

    /// A box with per-element bounds and a flat shape.
    ///
    /// # Panics
    /// If the bounds differ in length, are empty, or some `low > high`.
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Self {
        assert_eq!(low.len(), high.len(), "BoxSpace::new: bound lengths differ");
        assert!(!low.is_empty(), "BoxSpace::new: empty bounds");
        assert!(
            low.iter().zip(&high).all(|(l, h)| l <= h),
            "BoxSpace::new: some low > high"
        );
        let shape = vec![low.len()];
        Self { low, high, shape }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.low.len()
    }

    /// Always false: a box has at least one element.
    pub fn is_empty(&self) -> bool {
        self.low.is_empty()
    }

    /// Whether `x` has the right length, is finite, and lies inside the bounds.
    pub fn contains(&self, x: &[f32]) -> bool {
        x.len() == self.len()
            && x.iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(v, (l, h))| v.is_finite() && l <= v && v <= h)
    }

    /// Clips `x` into the box in place.
    pub fn clip(&self, x: &mut [f32]) {
        for (v, (l, h)) in x.iter_mut().zip(self.low.iter().zip(&self.high)) {
            *v = v.clamp(*l, *h);
        }
    }

    /// A sample: uniform where both bounds are finite, else a standard normal clipped into
    /// the bounds (Gymnasium samples unbounded dims from a normal too).
    pub fn sample(&self, rng: &mut impl Rng) -> Vec<f32> {
        self.low
            .iter()
            .zip(&self.high)
            .map(|(&l, &h)| {
                if l.is_finite() && h.is_finite() {
                    if l == h {
                        l
                    } else {
                        rng.gen_range(l..=h)
                    }
                } else {
                    let z: f32 = rand_distr_normal(rng);
                    z.clamp(l, h)
                }
            })
            .collect()
    }
}

/// A standard normal draw by Box–Muller (keeps `rand_distr` out of the env crate).
fn rand_distr_normal(rng: &mut impl Rng) -> f32 {
    let u1: f64 = rng.gen_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.gen();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

/// An action space.
#[derive(Debug, Clone, PartialEq)]
pub enum Space {
    /// Continuous actions in a box.
    Box(BoxSpace),
    /// `n > 0` discrete actions `0..n`.
    Discrete(usize),
}

impl Space {
    /// Whether `a` is a member of the space (right kind, size, bounds, finite).
    pub fn contains(&self, a: &Action) -> bool {
        match (self, a) {
            (Space::Discrete(n), Action::Discrete(i)) => i < n,
            (Space::Box(b), Action::Continuous(v)) => b.contains(v),
            _ => false,
        }
    }

    /// A uniform sample.
    pub fn sample(&self, rng: &mut impl Rng) -> Action {
        match self {
            Space::Discrete(n) => Action::Discrete(rng.gen_range(0..*n)),
            Space::Box(b) => Action::Continuous(b.sample(rng)),
        }
    }

    /// `n` for a discrete space.
    pub fn n(&self) -> Option<usize> {
        match self {
            Space::Discrete(n) => Some(*n),
            Space::Box(_) => None,
        }
    }

    /// The flat dimension: `1` for discrete, the element count for boxes.
    pub fn flat_dim(&self) -> usize {
        match self {
            Space::Discrete(_) => 1,
            Space::Box(b) => b.len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn box_contains_checks_shape_bounds_and_finiteness() {
        let b = BoxSpace::uniform(-1.0, 1.0, &[3]);
        assert!(b.contains(&[0.0, 1.0, -1.0]));
        assert!(!b.contains(&[0.0, 1.01, 0.0]));
        assert!(!b.contains(&[0.0, 0.0]));
        assert!(!b.contains(&[0.0, f32::NAN, 0.0]));
    }

    #[test]
    fn samples_are_members() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let spaces = [
            Space::Discrete(5),
            Space::Box(BoxSpace::uniform(-2.0, 3.0, &[4])),
            Space::Box(BoxSpace::new(
                vec![f32::NEG_INFINITY, 0.0],
                vec![f32::INFINITY, f32::INFINITY],
            )),
        ];
        for s in &spaces {
            for _ in 0..1000 {
                let a = s.sample(&mut rng);
                assert!(s.contains(&a), "{a:?} not in {s:?}");
            }
        }
    }

    #[test]
    fn discrete_sample_covers_all_actions() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut seen = [0usize; 4];
        for _ in 0..4000 {
            seen[Space::Discrete(4).sample(&mut rng).index()] += 1;
        }
        assert!(seen.iter().all(|&c| (800..1200).contains(&c)), "{seen:?}");
    }
}
