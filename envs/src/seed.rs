//! Seeds: one experiment seed fans out into named, independent streams, purely.
//!
//! `derive_seed(seed, "env", 3)` is a hash (SplitMix64 over the seed, the stream name and the
//! index), so adding a stream never shifts another stream's numbers, and no clock is involved.

/// SplitMix64's finaliser: a bijective 64-bit mix.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of element `index` of stream `stream` under experiment seed `seed`.
pub fn derive_seed(seed: u64, stream: &str, index: u64) -> u64 {
    // FNV-1a over the name, then mixed with the seed and index.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in stream.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    mix(mix(mix(seed) ^ h) ^ index)
}

/// A named stream of seeds: `SeedStream::new(seed, "episodes").get(k)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeedStream {
    seed: u64,
    base: u64,
}

impl SeedStream {
    /// The stream called `name` of experiment seed `seed`.
    pub fn new(seed: u64, name: &str) -> Self {
        Self {
            seed,
            base: derive_seed(seed, name, 0),
        }
    }

    /// The `k`-th seed of the stream.
    pub fn get(&self, k: u64) -> u64 {
        mix(self.base ^ mix(k.wrapping_add(self.seed)))
    }

    /// The episode seeds of every evaluation under experiment seed `seed`: `feint eval`, the
    /// zoo's evaluation and attack evaluations all reset episode `k` with
    /// `SeedStream::eval_episodes(seed).get(k)`, so one seed means the same episodes in each.
    pub fn eval_episodes(seed: u64) -> Self {
        Self::new(seed, "eval-episodes")
    }

    /// A sub-stream, e.g. one per vector-env slot.
    pub fn child(&self, name: &str) -> Self {
        Self::new(self.base, name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_pure_and_distinct() {
        assert_eq!(derive_seed(1, "env", 0), derive_seed(1, "env", 0));
        assert_ne!(derive_seed(1, "env", 0), derive_seed(1, "init", 0));
        assert_ne!(derive_seed(1, "env", 0), derive_seed(2, "env", 0));
        assert_ne!(derive_seed(1, "env", 0), derive_seed(1, "env", 1));
        let s = SeedStream::new(3, "episodes");
        let seeds: std::collections::HashSet<u64> = (0..10_000).map(|k| s.get(k)).collect();
        assert_eq!(seeds.len(), 10_000);
        assert_eq!(s.get(5), SeedStream::new(3, "episodes").get(5));
    }
}
