//! Splitting a run over many processes or machines (SLURM array tasks on a shared
//! filesystem): every task sees the same full list of a stage's cells, assigns them to shards
//! by a deterministic rule, computes only its own into the shared cache, and writes no
//! outputs; a final run without `--shard` then assembles every table and figure from the
//! cache with nothing recomputed.
//!
//! The assignment depends only on the cells (their stable ids, the cache keys, and an
//! estimate of their cost), never on what is already cached, so every task computes the same
//! assignment whenever it starts; the longest cells are spread first (longest processing
//! time first), so a shard does not end up with all the learned attacks.

use std::str::FromStr;

/// This task's share: shard `index` of `count` (0-based), written `I/N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// Which shard, `0..count`.
    pub index: usize,
    /// How many shards in all.
    pub count: usize,
}

impl FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("shard `{s}`: expected I/N with 0 ≤ I < N (e.g. 0/4)");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.trim().parse::<usize>().map_err(|_| bad())?,
            n.trim().parse::<usize>().map_err(|_| bad())?,
        );
        if index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// The shard of each unit, given each unit's stable id and estimated cost: units in
/// decreasing cost (ties by id), each to the shard with the least estimated load so far
/// (ties to the lowest index).
pub fn assign(units: &[(String, f64)], count: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..units.len()).collect();
    order.sort_by(|&a, &b| {
        units[b]
            .1
            .total_cmp(&units[a].1)
            .then_with(|| units[a].0.cmp(&units[b].0))
    });
    let mut load = vec![0.0f64; count.max(1)];
    let mut shard = vec![0; units.len()];
    for i in order {
        let least = (0..load.len())
            .min_by(|&a, &b| load[a].total_cmp(&load[b]).then(a.cmp(&b)))
            .expect("at least one shard");
        shard[i] = least;
        load[least] += units[i].1;
    }
    shard
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_i_of_n_and_refuses_the_rest() {
        assert_eq!(
            "2/4".parse::<Shard>().unwrap(),
            Shard { index: 2, count: 4 }
        );
        for bad in ["4/4", "1", "a/2", "0/0", "-1/3"] {
            let e = bad.parse::<Shard>().unwrap_err();
            assert!(e.contains("expected I/N"), "{bad}: {e}");
        }
    }

    #[test]
    fn assignment_is_deterministic_complete_and_balanced() {
        let units: Vec<(String, f64)> = (0..40)
            .map(|i| {
                (
                    format!("{:04x}", i * 7919 % 4093),
                    1.0 + f64::from(i % 7) * 3.0,
                )
            })
            .collect();
        let a = assign(&units, 4);
        assert_eq!(a, assign(&units, 4), "same input, same assignment");
        let mut reversed = units.clone();
        reversed.reverse();
        let b = assign(&reversed, 4);
        for (i, u) in units.iter().enumerate() {
            let j = reversed.iter().position(|r| r == u).unwrap();
            assert_eq!(a[i], b[j], "the order of the list does not matter");
        }
        let load = |s: usize| -> f64 {
            (0..units.len())
                .filter(|&i| a[i] == s)
                .map(|i| units[i].1)
                .sum()
        };
        let loads: Vec<f64> = (0..4).map(load).collect();
        let (lo, hi) = loads
            .iter()
            .fold((f64::MAX, 0.0f64), |(l, h), &x| (l.min(x), h.max(x)));
        // LPT: no shard exceeds another by more than the largest unit.
        assert!(hi - lo <= 19.0, "{loads:?}");
        assert!((loads.iter().sum::<f64>() - units.iter().map(|u| u.1).sum::<f64>()).abs() < 1e-9);
    }
}
