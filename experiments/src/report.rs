//! The reproduction report printed at the end of a run: how many cells came from the cache,
//! were computed or were verified, and, for every file the run wrote under its output
//! directory, whether it is byte-identical to the file it replaced. On a clean checkout the
//! replaced file is the committed one, so "0 changed" means the run reproduced `figures/`.

use crate::cache::CacheStats;
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, BTreeSet};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

/// One file's identity on disk (inode and mtime: a rename over it changes them) and content.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Seen {
    inode: u64,
    mtime_ns: i128,
    sha256: [u8; 32],
}

/// The files under a directory, before or after a run, and the mark in this process's writes
/// ([`feint_io::write_mark`]) when it was taken.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    files: BTreeMap<PathBuf, Seen>,
    mark: u64,
}

impl Snapshot {
    /// Every file under `dir` (recursively; temp files of writes in flight left out). A
    /// missing directory is empty.
    pub fn take(dir: &Path) -> Self {
        let mark = feint_io::write_mark();
        let mut files = BTreeMap::new();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            let Ok(entries) = std::fs::read_dir(&d) else {
                continue;
            };
            for e in entries.flatten() {
                let p = e.path();
                let Ok(m) = e.metadata() else { continue };
                if m.is_dir() {
                    stack.push(p);
                } else if m.is_file() && !feint_io::is_temp_file(&p) {
                    if let Ok(bytes) = std::fs::read(&p) {
                        files.insert(
                            p,
                            Seen {
                                inode: m.ino(),
                                mtime_ns: i128::from(m.mtime()) * 1_000_000_000
                                    + i128::from(m.mtime_nsec()),
                                sha256: Sha256::digest(&bytes).into(),
                            },
                        );
                    }
                }
            }
        }
        Self { files, mark }
    }
}

/// What the run did to one file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Outcome {
    /// Rewritten with the same bytes.
    Identical,
    /// Rewritten with different bytes.
    Changed,
    /// Written where there was no file.
    New,
}

/// The files this process wrote between `before` and `after`, with what happened to each. A
/// file that another process wrote meanwhile (a concurrent `experiment zoo`, say) is not this
/// run's, even where it changed.
pub fn written(before: &Snapshot, after: &Snapshot) -> Vec<(PathBuf, Outcome)> {
    let mine: BTreeSet<PathBuf> = feint_io::written_since(before.mark);
    after
        .files
        .iter()
        .filter(|(p, _)| mine.contains(&feint_io::canonical(p)))
        .filter_map(|(p, now)| match before.files.get(p) {
            None => Some((p.clone(), Outcome::New)),
            Some(was) if was == now => None, // not touched since
            Some(was) if was.sha256 == now.sha256 => Some((p.clone(), Outcome::Identical)),
            Some(_) => Some((p.clone(), Outcome::Changed)),
        })
        .collect()
}

/// The report's text: a cells line and an outputs line, then every changed or new file.
pub fn render(out: &Path, before: &Snapshot, after: &Snapshot, stats: &CacheStats) -> String {
    let (hits, computed, verified) = (
        stats.hits.load(Ordering::Relaxed),
        stats.computed.load(Ordering::Relaxed),
        stats.verified.load(Ordering::Relaxed),
    );
    let files = written(before, after);
    let other_shards = stats.other_shards.load(Ordering::Relaxed);
    let count = |o: Outcome| files.iter().filter(|(_, x)| *x == o).count();
    let mut text = format!(
        "reproduction report: {} cells, {hits} from the cache, {computed} computed, {verified} \
         cached ones recomputed by --verify and identical{}\n\
         reproduction report: {} files written under {}: {} identical to the file they \
         replaced, {} changed, {} new\n",
        hits + computed,
        if other_shards > 0 {
            format!(", {other_shards} left to other shards")
        } else {
            String::new()
        },
        files.len(),
        out.display(),
        count(Outcome::Identical),
        count(Outcome::Changed),
        count(Outcome::New),
    );
    text.push_str(&stage_times(
        &stats.stages.lock().expect("no poisoned lock"),
    ));
    for (p, o) in &files {
        if *o != Outcome::Identical {
            let what = if *o == Outcome::Changed {
                "changed"
            } else {
                "new"
            };
            text.push_str(&format!("  {what}: {}\n", p.display()));
        }
    }
    text
}

/// Where the computing time went: per stage (entries of one title merged, in run order) its
/// computed cells, their cell-seconds and the stage's wall time; nothing when every cell came
/// from the cache.
fn stage_times(stages: &[crate::cache::StageTime]) -> String {
    let mut merged: Vec<crate::cache::StageTime> = Vec::new();
    for s in stages {
        match merged.iter_mut().find(|m| m.title == s.title) {
            Some(m) => {
                m.cells += s.cells;
                m.computed += s.computed;
                m.compute_secs += s.compute_secs;
                m.wall_secs += s.wall_secs;
            }
            None => merged.push(s.clone()),
        }
    }
    merged.retain(|m| m.computed > 0);
    if merged.is_empty() {
        return String::new();
    }
    let total: f64 = merged.iter().map(|m| m.compute_secs).sum();
    let mut text = format!(
        "reproduction report: {total:.0} cell-seconds computed; per stage: computed cells of \
         all, cell-seconds (share), wall\n"
    );
    for m in &merged {
        text.push_str(&format!(
            "  {}: {} of {} cells, {:.0} s ({:.0}%), {:.0} s wall\n",
            m.title,
            m.computed,
            m.cells,
            m.compute_secs,
            100.0 * m.compute_secs / total.max(f64::MIN_POSITIVE),
            m.wall_secs
        ));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rewrites_are_told_apart_from_untouched_changed_new_and_foreign_files() {
        let d = std::env::temp_dir().join(format!("feint-report-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("tables")).unwrap();
        for f in ["same.md", "tables/changed.csv", "theirs.png"] {
            feint_io::write_atomic(&d.join(f), b"v1").unwrap();
        }
        let before = Snapshot::take(&d);
        feint_io::write_atomic(&d.join("same.md"), b"v1").unwrap();
        feint_io::write_atomic(&d.join("tables/changed.csv"), b"v2").unwrap();
        feint_io::write_atomic(&d.join("new.svg"), b"v1").unwrap();
        // Another process's writes, new and over an old file, are not this run's.
        std::fs::write(d.join("theirs.md"), b"v1").unwrap();
        std::fs::write(d.join("theirs.png"), b"v2").unwrap();
        let after = Snapshot::take(&d);
        let mut w = written(&before, &after);
        w.sort();
        let names: Vec<(String, Outcome)> = w
            .into_iter()
            .map(|(p, o)| (p.strip_prefix(&d).unwrap().display().to_string(), o))
            .collect();
        assert_eq!(
            names,
            vec![
                ("new.svg".into(), Outcome::New),
                ("same.md".into(), Outcome::Identical),
                ("tables/changed.csv".into(), Outcome::Changed),
            ]
        );
        let stats = CacheStats::default();
        stats.hits.store(3, Ordering::Relaxed);
        let text = render(&d, &before, &after, &stats);
        assert!(
            text.contains("3 cells, 3 from the cache, 0 computed"),
            "{text}"
        );
        assert!(
            text.contains("3 files written") && text.contains("1 identical"),
            "{text}"
        );
        // Every cell from the cache: no time block.
        assert!(!text.contains("cell-seconds"), "{text}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn stage_times_merge_a_title_and_skip_cached_stages() {
        let st = |title: &str, cells, computed, compute_secs, wall_secs| crate::cache::StageTime {
            title: title.into(),
            cells,
            computed,
            compute_secs,
            wall_secs,
        };
        let text = stage_times(&[
            st("table arcade", 10, 4, 30.0, 16.0),
            st("table locomotion", 5, 0, 0.0, 0.1),
            st("eps sweep", 6, 6, 10.0, 5.0),
            st("table arcade", 10, 2, 20.0, 11.0),
        ]);
        assert_eq!(
            text,
            "reproduction report: 60 cell-seconds computed; per stage: computed cells of all, \
             cell-seconds (share), wall\n  \
             table arcade: 6 of 20 cells, 50 s (83%), 27 s wall\n  \
             eps sweep: 6 of 6 cells, 10 s (17%), 5 s wall\n"
        );
        assert_eq!(stage_times(&[st("table robust", 3, 0, 0.0, 0.2)]), "");
    }
}
