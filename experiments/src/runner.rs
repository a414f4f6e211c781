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
    type Output: Serialize + DeserializeOwned + Send;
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
}

/// Worker threads to use by default: the machine's cores.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Runs every cell (cached ones are read back), in parallel; results in input order.
///
/// # Errors
/// The first failing cell's error, prefixed with its label (other cells already finished
/// stay cached).
pub fn run_cells<C: Cell>(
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
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<C::Output>>> =
        Mutex::new((0..cells.len()).map(|_| None).collect());
    let failure: Mutex<Option<String>> = Mutex::new(None);
    let worker = || loop {
        if failure.lock().expect("no poisoned lock").is_some() {
            return;
        }
        let Some(&i) = order.get(next.fetch_add(1, Ordering::SeqCst)) else {
            return;
        };
        let cell = &cells[i];
        let r = cache
            .get_or_compute::<_, _, Failure>(
                cell.kind(),
                cell,
                |why| say(format!("cache: recomputing {} ({why})", cell.label())),
                || cell.compute().map_err(Failure),
            )
            .map_err(|f| f.0);
        match r {
            Ok((out, cached)) => {
                let line = format!(
                    "{}{}: {}",
                    if cached { "[cached] " } else { "" },
                    cell.label(),
                    cell.summary(&out)
                );
                say(line);
                bar.inc(1);
                results.lock().expect("no poisoned lock")[i] = Some(out);
            }
            Err(e) => {
                let mut f = failure.lock().expect("no poisoned lock");
                f.get_or_insert(format!("{}: {e}", cell.label()));
            }
        }
    };
    std::thread::scope(|s| {
        for _ in 0..opts.threads.max(1) {
            s.spawn(worker);
        }
    });
    bar.finish_and_clear();
    if let Some(e) = failure.into_inner().expect("no poisoned lock") {
        return Err(e);
    }
    Ok(results
        .into_inner()
        .expect("no poisoned lock")
        .into_iter()
        .map(|r| r.expect("every cell ran"))
        .collect())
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
        };
        let cells: Vec<Square> = (0..8).map(Square).collect();
        assert_eq!(
            run_cells(&cells, &cache, &opts).unwrap(),
            vec![0, 1, 4, 9, 16, 25, 36, 49]
        );
        let before = COMPUTED.load(Ordering::SeqCst);
        let more: Vec<Square> = (0..10).map(Square).collect();
        assert_eq!(run_cells(&more, &cache, &opts).unwrap()[9], 81);
        // Only the two new cells were computed.
        assert_eq!(COMPUTED.load(Ordering::SeqCst) - before, 2);
        let err = run_cells(&[Square(13)], &cache, &opts).unwrap_err();
        assert_eq!(err, "square 13: unlucky");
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
        };
        let cells: Vec<Logged> = (0..4).map(Logged).collect();
        let out = run_cells(&cells, &Cache::new(&dir), &opts).unwrap();
        assert_eq!(out, vec![100, 101, 102, 103]);
        assert_eq!(*STARTED.lock().unwrap(), vec![2, 0, 3, 1]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
