//! Runs independent cells (one env × victim × attack × ε evaluation, say) in parallel over the
//! machine's cores, each through the [`Cache`]: a finished cell is stored the moment it
//! finishes, so an interrupted run loses at most the cells in flight, and a rerun computes only
//! the cells whose config or code changed. A progress bar with ETA counts cells; every
//! finished cell prints one summary line.
//!
//! Results come back in the cells' order whatever the thread count, and each cell's result is
//! a pure function of its config, so the output does not depend on scheduling.

use crate::cache::Cache;
use indicatif::{ProgressBar, ProgressStyle};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// A unit of work: its cache kind, config, and a short label for progress lines.
pub trait Cell: Serialize + Sync {
    /// The result type stored in the cache.
    type Output: Serialize + DeserializeOwned + Send + Sync;
    /// Cache namespace (e.g. `"eval"`).
    fn kind(&self) -> &'static str;
    /// One-line description, e.g. `hopper ppo two-stage pgd10 ε=0.075`.
    fn label(&self) -> String;
    /// Computes the result.
    ///
    /// # Errors
    /// A description of what failed.
    fn compute(&self) -> Result<Self::Output, String>;
    /// One-line summary of a result, printed when the cell finishes.
    fn summary(&self, out: &Self::Output) -> String;
    /// An estimate of the cell's cost (any unit, consistent across cells), to balance shards.
    fn cost(&self) -> f64 {
        1.0
    }
    /// The part of a result that is a pure function of the cell (wall-clock timings left
    /// out): what `--verify` compares between a recomputation and the cache.
    fn reproducible(&self, out: &Self::Output) -> serde_json::Value {
        serde_json::to_value(out).expect("results serialise to JSON")
    }
}

/// A borrowed cell is the cell (a shard runs a subset of a stage's cells by reference).
impl<C: Cell> Cell for &C {
    type Output = C::Output;
    fn kind(&self) -> &'static str {
        (**self).kind()
    }
    fn label(&self) -> String {
        (**self).label()
    }
    fn compute(&self) -> Result<Self::Output, String> {
        (**self).compute()
    }
    fn summary(&self, out: &Self::Output) -> String {
        (**self).summary(out)
    }
    fn cost(&self) -> f64 {
        (**self).cost()
    }
    fn reproducible(&self, out: &Self::Output) -> serde_json::Value {
        (**self).reproducible(out)
    }
}

/// A cell's error, or a cache write failure.
struct Failure(String);

impl From<std::io::Error> for Failure {
    fn from(e: std::io::Error) -> Self {
        Failure(format!("writing the cache: {e}"))
    }
}

/// How to run cells.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Worker threads (≥ 1).
    pub threads: usize,
    /// Show a progress bar.
    pub progress: bool,
    /// Title of the progress bar.
    pub title: String,
    /// The order cells are started in, a permutation of their indices (`None`: input
    /// order). Starting the longest cells first keeps both cores busy to the end instead of
    /// leaving one idle behind a long last cell.
    pub start_order: Option<Vec<usize>>,
    /// Compute every cell, only a shard's, or none (list them).
    pub work: Work,
}

/// What a run does with its cells.
#[derive(Debug, Clone, Default)]
pub enum Work {
    /// Compute (or read back) every cell and return the results.
    #[default]
    All,
    /// Compute only this shard's cells into the cache ([`crate::shard`]); return no results.
    Shard(crate::shard::Shard),
    /// Compute nothing: append every cell to the plan; return no results.
    Plan(std::sync::Arc<Mutex<Vec<PlannedCell>>>),
}

/// One unit of work of `experiment plan`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PlannedCell {
    /// The stage (progress title) the cell belongs to.
    pub stage: String,
    /// Its stable id: the cache key.
    pub id: String,
    /// What it evaluates.
    pub label: String,
    /// Whether the cache already holds it.
    pub done: bool,
    /// Its estimated cost ([`Cell::cost`]).
    pub cost: f64,
}

/// Worker threads to use by default: the machine's cores.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Runs every cell (cached ones are read back), in parallel; results in input order. With
/// [`Work::Shard`] only the shard's cells run and with [`Work::Plan`] none do; both return
/// `None` (the stage then writes nothing).
///
/// # Errors
/// The first failing cell's error, prefixed with its label (other cells already finished
/// stay cached).
pub fn run_cells<C: Cell>(
    cells: &[C],
    cache: &Cache,
    opts: &RunOptions,
) -> Result<Option<Vec<C::Output>>, String> {
    let ids = || -> Vec<(String, f64)> {
        cells
            .iter()
            .map(|c| (Cache::key(c.kind(), c), c.cost()))
            .collect()
    };
    match &opts.work {
        Work::All => run_all(cells, cache, opts).map(Some),
        Work::Plan(plan) => {
            let planned = ids()
                .into_iter()
                .zip(cells)
                .map(|((id, cost), c)| PlannedCell {
                    stage: opts.title.clone(),
                    done: matches!(
                        cache.get::<_, C::Output>(c.kind(), c),
                        crate::cache::Lookup::Hit(_)
                    ),
                    id,
                    label: c.label(),
                    cost,
                });
            plan.lock().expect("no poisoned lock").extend(planned);
            Ok(None)
        }
        Work::Shard(shard) => {
            let assigned = crate::shard::assign(&ids(), shard.count);
            let mine: Vec<usize> = (0..cells.len())
                .filter(|&i| assigned[i] == shard.index)
                .collect();
            cache
                .stats()
                .other_shards
                .fetch_add(cells.len() - mine.len(), Ordering::Relaxed);
            let subset: Vec<&C> = mine.iter().map(|&i| &cells[i]).collect();
            let opts = RunOptions {
                title: format!("{} (shard {shard})", opts.title),
                start_order: None,
                work: Work::All,
                ..opts.clone()
            };
            run_all(&subset, cache, &opts)?;
            Ok(None)
        }
    }
}

/// Every cell of `cells`, in parallel, through the cache.
fn run_all<C: Cell>(
    cells: &[C],
    cache: &Cache,
    opts: &RunOptions,
) -> Result<Vec<C::Output>, String> {
    let bar = if opts.progress {
        let b = ProgressBar::new(cells.len() as u64);
        b.set_style(
            ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} cells, {elapsed_precise} elapsed, ETA {eta_precise} {msg}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        b.set_prefix(opts.title.clone());
        b
    } else {
        ProgressBar::hidden()
    };
    // A bar that is not drawn (no terminal, or progress off) drops its `println`s, and the
    // per-cell lines are the run's log: print those to stderr instead.
    let say = |line: String| {
        if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
    };
    let order: Vec<usize> = match &opts.start_order {
        Some(o) => {
            let mut sorted = o.clone();
            sorted.sort_unstable();
            if !sorted.iter().copied().eq(0..cells.len()) {
                return Err(format!(
                    "{}: start order is not a permutation of the {} cells",
                    opts.title,
                    cells.len()
                ));
            }
            o.clone()
        }
        None => (0..cells.len()).collect(),
    };
    // Each cell's result and whether it came from the cache.
    type Slot<O> = Option<(O, bool)>;
    let results: Mutex<Vec<Slot<C::Output>>> = Mutex::new((0..cells.len()).map(|_| None).collect());
    let started = std::time::Instant::now();
    // The computed cells' wall time, in nanoseconds (cached ones cost next to nothing).
    let compute_ns = std::sync::atomic::AtomicU64::new(0);
    let outcome = run_parallel(opts.threads, &order, |i| {
        let cell = &cells[i];
        let cell_started = std::time::Instant::now();
        let (out, cached) = cache
            .get_or_compute::<_, _, Failure>(
                cell.kind(),
                cell,
                |why| say(format!("cache: recomputing {} ({why})", cell.label())),
                || cell.compute().map_err(Failure),
            )
            .map_err(|f| format!("{}: {}", cell.label(), f.0))?;
        if !cached {
            let ns = u64::try_from(cell_started.elapsed().as_nanos()).unwrap_or(u64::MAX);
            compute_ns.fetch_add(ns, Ordering::Relaxed);
        }
        let line = format!(
            "{}{}: {}",
            if cached { "[cached] " } else { "" },
            cell.label(),
            cell.summary(&out)
        );
        say(line);
        bar.inc(1);
        results.lock().expect("no poisoned lock")[i] = Some((out, cached));
        Ok(())
    });
    bar.finish_and_clear();
    outcome?;
    let results: Vec<(C::Output, bool)> = results
        .into_inner()
        .expect("no poisoned lock")
        .into_iter()
        .map(|r| r.expect("every cell ran"))
        .collect();
    cache
        .stats()
        .stages
        .lock()
        .expect("no poisoned lock")
        .push(crate::cache::StageTime {
            title: opts.title.clone(),
            cells: cells.len(),
            computed: results.iter().filter(|(_, cached)| !cached).count(),
            compute_secs: compute_ns.into_inner() as f64 / 1e9,
            wall_secs: started.elapsed().as_secs_f64(),
        });
    verify_cached(cells, &results, cache, opts)?;
    Ok(results.into_iter().map(|(out, _)| out).collect())
}

/// Runs `job(i)` for every index of `order`, in that order, on `threads` workers (at least
/// one), each taking the next index when it is free. After the first error no new job
/// starts, and that error is returned once the running ones finish.
fn run_parallel(
    threads: usize,
    order: &[usize],
    job: impl Fn(usize) -> Result<(), String> + Sync,
) -> Result<(), String> {
    let next = AtomicUsize::new(0);
    let failure: Mutex<Option<String>> = Mutex::new(None);
    let worker = || loop {
        if failure.lock().expect("no poisoned lock").is_some() {
            return;
        }
        let Some(&i) = order.get(next.fetch_add(1, Ordering::SeqCst)) else {
            return;
        };
        if let Err(e) = job(i) {
            failure.lock().expect("no poisoned lock").get_or_insert(e);
        }
    };
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(worker);
        }
    });
    match failure.into_inner().expect("no poisoned lock") {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// `--verify N`: recomputes `N` of the cells that came from the cache (chosen with a seed
/// derived from the stage's title, so a rerun checks the same ones) on the run's workers,
/// and requires their reproducible part ([`Cell::reproducible`]) to equal the cached
/// entry's — catching an entry edited by hand (checksum and all) or a result that is not a
/// pure function of its config.
fn verify_cached<C: Cell>(
    cells: &[C],
    results: &[(C::Output, bool)],
    cache: &Cache,
    opts: &RunOptions,
) -> Result<(), String> {
    use rand::seq::SliceRandom;
    use rand::SeedableRng;
    let n = cache.verify_per_stage();
    let cached: Vec<usize> = (0..cells.len()).filter(|&i| results[i].1).collect();
    if n == 0 || cached.is_empty() {
        return Ok(());
    }
    let seed = feint_envs::derive_seed(0, &format!("verify {}", opts.title), 0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let chosen: Vec<usize> = cached.choose_multiple(&mut rng, n).copied().collect();
    run_parallel(opts.threads, &chosen, |i| {
        let cell = &cells[i];
        let fresh = cell
            .compute()
            .map_err(|e| format!("--verify: {}: {e}", cell.label()))?;
        if cell.reproducible(&fresh) != cell.reproducible(&results[i].0) {
            return Err(format!(
                "--verify: {}: the cached result differs from a recomputation; the entry {} \
                 is wrong (edited, or from a build that computed differently): delete it and \
                 rerun",
                cell.label(),
                cache.path(&Cache::key(cell.kind(), cell)).display()
            ));
        }
        cache
            .stats()
            .verified
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        eprintln!("[verified] {}: identical to the cache", cell.label());
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    static COMPUTED: AtomicUsize = AtomicUsize::new(0);

    #[derive(Serialize)]
    struct Square(u64);

    impl Cell for Square {
        type Output = u64;
        fn kind(&self) -> &'static str {
            "square-test"
        }
        fn label(&self) -> String {
            format!("square {}", self.0)
        }
        fn compute(&self) -> Result<u64, String> {
            COMPUTED.fetch_add(1, Ordering::SeqCst);
            if self.0 == 13 {
                return Err("unlucky".into());
            }
            Ok(self.0 * self.0)
        }
        fn summary(&self, out: &u64) -> String {
            out.to_string()
        }
    }

    #[test]
    fn results_in_order_cached_on_rerun_and_errors_name_the_cell() {
        let dir = std::env::temp_dir().join(format!("feint-runner-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cache = Cache::new(&dir);
        let opts = RunOptions {
            threads: 2,
            progress: false,
            title: "t".into(),
            start_order: None,
            work: Work::All,
        };
        let cells: Vec<Square> = (0..8).map(Square).collect();
        assert_eq!(
            run_cells(&cells, &cache, &opts).unwrap().unwrap(),
            vec![0, 1, 4, 9, 16, 25, 36, 49]
        );
        let before = COMPUTED.load(Ordering::SeqCst);
        let more: Vec<Square> = (0..10).map(Square).collect();
        assert_eq!(run_cells(&more, &cache, &opts).unwrap().unwrap()[9], 81);
        // Only the two new cells were computed.
        assert_eq!(COMPUTED.load(Ordering::SeqCst) - before, 2);
        let err = run_cells(&[Square(13)], &cache, &opts).unwrap_err();
        assert_eq!(err, "square 13: unlucky");
        // Three shards compute disjoint shares of new cells that together are all of them;
        // a plain run afterwards reads every one back.
        let fresh: Vec<Square> = (100..130).map(Square).collect();
        let before = COMPUTED.load(Ordering::SeqCst);
        for index in 0..3 {
            let sharded = RunOptions {
                work: Work::Shard(crate::shard::Shard { index, count: 3 }),
                ..opts.clone()
            };
            assert_eq!(run_cells(&fresh, &cache, &sharded).unwrap(), None);
        }
        assert_eq!(COMPUTED.load(Ordering::SeqCst) - before, 30);
        assert_eq!(
            run_cells(&fresh, &cache, &opts).unwrap().unwrap()[29],
            129 * 129
        );
        assert_eq!(
            COMPUTED.load(Ordering::SeqCst) - before,
            30,
            "assembling computed cells"
        );
        // A plan lists cells and whether they are done, computing nothing.
        let plan = std::sync::Arc::new(Mutex::new(Vec::new()));
        let planning = RunOptions {
            work: Work::Plan(plan.clone()),
            ..opts.clone()
        };
        let mixed = [Square(100), Square(999)];
        assert_eq!(run_cells(&mixed, &cache, &planning).unwrap(), None);
        let plan = plan.lock().unwrap();
        assert_eq!(
            plan.iter().map(|p| p.done).collect::<Vec<_>>(),
            vec![true, false]
        );
        assert_eq!(plan[1].label, "square 999");
        assert_eq!(
            COMPUTED.load(Ordering::SeqCst) - before,
            30,
            "planning computed cells"
        );
        let bad = RunOptions {
            start_order: Some(vec![0, 0]),
            ..opts
        };
        assert!(run_cells(&[Square(1), Square(2)], &cache, &bad)
            .unwrap_err()
            .contains("not a permutation"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    static STARTED: Mutex<Vec<u64>> = Mutex::new(Vec::new());

    #[derive(Serialize)]
    struct Logged(u64);

    impl Cell for Logged {
        type Output = u64;
        fn kind(&self) -> &'static str {
            "logged-test"
        }
        fn label(&self) -> String {
            format!("logged {}", self.0)
        }
        fn compute(&self) -> Result<u64, String> {
            STARTED.lock().unwrap().push(self.0);
            Ok(self.0 + 100)
        }
        fn summary(&self, out: &u64) -> String {
            out.to_string()
        }
    }

    #[test]
    fn start_order_decides_when_cells_run_not_where_results_go() {
        let dir = std::env::temp_dir().join(format!("feint-runner-order-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let opts = RunOptions {
            threads: 1,
            progress: false,
            title: "t".into(),
            start_order: Some(vec![2, 0, 3, 1]),
            work: Work::All,
        };
        let cells: Vec<Logged> = (0..4).map(Logged).collect();
        let out = run_cells(&cells, &Cache::new(&dir), &opts)
            .unwrap()
            .unwrap();
        assert_eq!(out, vec![100, 101, 102, 103]);
        assert_eq!(*STARTED.lock().unwrap(), vec![2, 0, 3, 1]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
