//! The content-addressed result cache.
//!
//! A cell's key is the SHA-256 of its config (as canonical JSON: struct fields in declaration
//! order), its kind and the code version ([`CODE_VERSION`]: a hash of the sources that decide
//! the numbers, embedded by `build.rs`). An entry is one JSON file `<dir>/<key>.json` holding
//! the config it was computed for, the code version, the payload and the payload's SHA-256;
//! it is written atomically ([`feint_io::write_atomic`]: a uniquely named temp file, then a
//! rename), so an interrupted run leaves either the whole entry or none, and many processes
//! may write one cache at once (two computing the same key both succeed, with the same bytes). Reading re-checks everything: an entry whose stored config, code
//! version or checksum does not match is reported as corrupt or stale and recomputed, never
//! reused.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// Hash of the result-deciding sources (see `experiments/build.rs`).
pub const CODE_VERSION: &str = env!("FEINT_CODE_HASH");

pub use feint_agents::checkpoint::sha256_hex;

/// What a lookup found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Lookup<T> {
    /// A valid entry.
    Hit(T),
    /// No entry.
    Miss,
    /// An entry that failed its checks (the reason); it will be overwritten.
    Invalid(String),
}

#[derive(Serialize, Deserialize)]
struct Entry {
    kind: String,
    code: String,
    config: serde_json::Value,
    payload: serde_json::Value,
    payload_sha256: String,
}

/// How a run's cells were served: read back from the cache, computed, or (`--verify`)
/// recomputed and checked against the cache. Shared by every clone of a [`Cache`].
#[derive(Debug, Default)]
pub struct CacheStats {
    /// Cells read back from a valid entry.
    pub hits: AtomicUsize,
    /// Cells computed (and stored).
    pub computed: AtomicUsize,
    /// Cached cells recomputed and found identical.
    pub verified: AtomicUsize,
    /// Cells left to other shards (`--shard`).
    pub other_shards: AtomicUsize,
    /// Where the time went, one entry per stage run (its cells' batch), in run order.
    pub stages: std::sync::Mutex<Vec<StageTime>>,
}

/// One stage's share of a run, for the reproduction report.
#[derive(Debug, Clone, PartialEq)]
pub struct StageTime {
    /// The stage's progress title (`table locomotion`, `eps sweep`, …).
    pub title: String,
    /// Its cells, cached and computed.
    pub cells: usize,
    /// The cells computed (not read back).
    pub computed: usize,
    /// The computed cells' own wall time, summed over the workers (cell-seconds).
    pub compute_secs: f64,
    /// The stage's wall time, start to finish.
    pub wall_secs: f64,
}

/// A directory of cached results.
#[derive(Debug, Clone)]
pub struct Cache {
    dir: PathBuf,
    stats: Arc<CacheStats>,
    verify: usize,
}

impl Cache {
    /// A cache in `dir` (created on first write).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self {
            dir: dir.into(),
            stats: Arc::default(),
            verify: 0,
        }
    }

    /// The same cache, asking every stage to recompute `n` of its cached cells (chosen with a
    /// fixed seed) and check them against their entries ([`crate::runner::run_cells`]).
    pub fn verifying(self, n: usize) -> Self {
        Self { verify: n, ..self }
    }

    /// The same cache, counting into `stats` (shared by the stages of one run).
    pub fn counting_into(self, stats: Arc<CacheStats>) -> Self {
        Self { stats, ..self }
    }

    /// Cached cells each stage recomputes to check the cache (`--verify N`).
    pub fn verify_per_stage(&self) -> usize {
        self.verify
    }

    /// How this run's cells were served so far.
    pub fn stats(&self) -> &CacheStats {
        &self.stats
    }

    /// The cache directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The key of a `kind` cell with `config` under the current code version.
    pub fn key<C: Serialize>(kind: &str, config: &C) -> String {
        let json = serde_json::to_string(config).expect("configs serialise to JSON");
        sha256_hex(format!("{kind}\n{CODE_VERSION}\n{json}").as_bytes())
    }

    /// Where the entry for `key` lives.
    pub fn path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.json"))
    }

    /// Looks up the result of a `kind` cell with `config`.
    pub fn get<C: Serialize, T: DeserializeOwned>(&self, kind: &str, config: &C) -> Lookup<T> {
        let path = self.path(&Self::key(kind, config));
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Lookup::Miss,
            Err(e) => return Lookup::Invalid(format!("{}: {e}", path.display())),
        };
        let entry: Entry = match serde_json::from_str(&text) {
            Ok(e) => e,
            Err(e) => {
                return Lookup::Invalid(format!("{}: not a cache entry ({e})", path.display()))
            }
        };
        let config = serde_json::to_value(config).expect("configs serialise to JSON");
        if entry.kind != kind || entry.code != CODE_VERSION || entry.config != config {
            return Lookup::Invalid(format!(
                "{}: entry is for another config or code version",
                path.display()
            ));
        }
        let payload = serde_json::to_string(&entry.payload).expect("JSON values serialise");
        if sha256_hex(payload.as_bytes()) != entry.payload_sha256 {
            return Lookup::Invalid(format!("{}: payload checksum mismatch", path.display()));
        }
        match serde_json::from_value(entry.payload) {
            Ok(v) => Lookup::Hit(v),
            Err(e) => Lookup::Invalid(format!("{}: payload does not parse ({e})", path.display())),
        }
    }

    /// Stores `result` for a `kind` cell with `config`, atomically.
    ///
    /// # Errors
    /// I/O failures, naming the file.
    pub fn put<C: Serialize, T: Serialize>(
        &self,
        kind: &str,
        config: &C,
        result: &T,
    ) -> std::io::Result<()> {
        let payload = serde_json::to_value(result).expect("results serialise to JSON");
        let payload_text = serde_json::to_string(&payload).expect("JSON values serialise");
        let entry = Entry {
            kind: kind.into(),
            code: CODE_VERSION.into(),
            config: serde_json::to_value(config).expect("configs serialise to JSON"),
            payload_sha256: sha256_hex(payload_text.as_bytes()),
            payload,
        };
        let text = serde_json::to_string_pretty(&entry).expect("entries serialise");
        let path = self.path(&Self::key(kind, config));
        crate::plot::write_atomic(&path, &text)
    }

    /// The cached result, or `compute()`'s (then stored). `on_invalid` hears about entries
    /// that failed their checks.
    ///
    /// # Errors
    /// `compute`'s error, or a storage failure (as `E` via `From<std::io::Error>`).
    pub fn get_or_compute<C, T, E>(
        &self,
        kind: &str,
        config: &C,
        on_invalid: impl FnOnce(&str),
        compute: impl FnOnce() -> Result<T, E>,
    ) -> Result<(T, bool), E>
    where
        C: Serialize,
        T: Serialize + DeserializeOwned,
        E: From<std::io::Error>,
    {
        match self.get(kind, config) {
            Lookup::Hit(v) => {
                self.stats.hits.fetch_add(1, Ordering::Relaxed);
                return Ok((v, true));
            }
            Lookup::Invalid(why) => on_invalid(&why),
            Lookup::Miss => {}
        }
        let v = compute()?;
        self.put(kind, config, &v)?;
        self.stats.computed.fetch_add(1, Ordering::Relaxed);
        Ok((v, false))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Cfg {
        env: &'static str,
        eps: f64,
    }

    fn temp_cache(name: &str) -> Cache {
        let dir =
            std::env::temp_dir().join(format!("feint-cache-test-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        Cache::new(dir)
    }

    #[test]
    fn hit_after_put_miss_for_other_config() {
        let c = temp_cache("hit");
        let a = Cfg {
            env: "hopper",
            eps: 0.075,
        };
        let b = Cfg {
            env: "hopper",
            eps: 0.1,
        };
        assert_eq!(c.get::<_, Vec<f64>>("cell", &a), Lookup::Miss);
        c.put("cell", &a, &vec![1.0, 2.5]).unwrap();
        assert_eq!(
            c.get::<_, Vec<f64>>("cell", &a),
            Lookup::Hit(vec![1.0, 2.5])
        );
        assert_eq!(c.get::<_, Vec<f64>>("cell", &b), Lookup::Miss);
        assert_eq!(c.get::<_, Vec<f64>>("other-kind", &a), Lookup::Miss);
        let _ = std::fs::remove_dir_all(c.dir());
    }

    /// Many writers of one key (SLURM tasks on a shared cache) all succeed, and the entry is
    /// whole: each writes its own uniquely named temp file, then renames it.
    #[test]
    fn concurrent_writers_of_one_key_all_succeed() {
        let c = temp_cache("concurrent");
        let a = Cfg {
            env: "hopper",
            eps: 0.075,
        };
        let xs: Vec<f64> = (0..2000).map(f64::from).collect();
        std::thread::scope(|s| {
            for _ in 0..6 {
                s.spawn(|| {
                    for _ in 0..10 {
                        c.put("cell", &a, &xs).unwrap();
                    }
                });
            }
        });
        assert_eq!(c.get::<_, Vec<f64>>("cell", &a), Lookup::Hit(xs));
        let left: Vec<_> = std::fs::read_dir(c.dir())
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| feint_io::is_temp_file(p))
            .collect();
        assert!(left.is_empty(), "{left:?}");
        let _ = std::fs::remove_dir_all(c.dir());
    }

    #[test]
    fn float_payloads_read_back_exactly() {
        // Without serde_json's `float_roundtrip`, parsing is off by an ulp for some values
        // (the first two were a measured std and timing), which failed the checksum of a
        // valid entry.
        let c = temp_cache("floats");
        let a = Cfg {
            env: "hopper",
            eps: 0.075,
        };
        let xs: Vec<f64> = vec![0.9157614374122289, 959.9398099999999, 4.377e-6, 1.0 / 3.0];
        c.put("cell", &a, &xs).unwrap();
        assert_eq!(c.get::<_, Vec<f64>>("cell", &a), Lookup::Hit(xs));
        let _ = std::fs::remove_dir_all(c.dir());
    }

    #[test]
    fn corrupted_and_truncated_entries_are_recomputed() {
        let c = temp_cache("corrupt");
        let a = Cfg {
            env: "pong",
            eps: 0.01,
        };
        c.put("cell", &a, &vec![3.0]).unwrap();
        let path = c.path(&Cache::key("cell", &a));
        // Tamper with the payload but not its checksum.
        let text = std::fs::read_to_string(&path)
            .unwrap()
            .replace("3.0", "4.0");
        std::fs::write(&path, &text).unwrap();
        assert!(
            matches!(c.get::<_, Vec<f64>>("cell", &a), Lookup::Invalid(w) if w.contains("checksum"))
        );
        // Truncate it.
        std::fs::write(&path, &text[..text.len() / 2]).unwrap();
        assert!(matches!(
            c.get::<_, Vec<f64>>("cell", &a),
            Lookup::Invalid(_)
        ));
        let mut told = String::new();
        let (v, cached) = c
            .get_or_compute::<_, _, std::io::Error>(
                "cell",
                &a,
                |w| told = w.into(),
                || Ok(vec![5.0]),
            )
            .unwrap();
        assert_eq!((v, cached), (vec![5.0], false));
        assert!(told.contains("not a cache entry"), "{told}");
        let (v, cached) = c
            .get_or_compute::<_, Vec<f64>, std::io::Error>("cell", &a, |_| {}, || unreachable!())
            .unwrap();
        assert_eq!((v, cached), (vec![5.0], true));
        let _ = std::fs::remove_dir_all(c.dir());
    }
}
