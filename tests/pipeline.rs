//! The experiment pipeline end to end on a tiny zoo: what `cargo run --release --bin
//! experiment` does, with the committed configs at their `smoke` profile and a zoo of one
//! barely trained hopper victim (so every locomotion row, the learned attacks included, has a
//! number to show), then a rerun that must come entirely from the cache.

use feint::experiments::cli::{self, Args, Command};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A fresh scratch directory for this test (removed first if a previous run left it).
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("feint-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The committed configs, with `zoo.ron` replaced by a one-entry zoo trained for seconds.
fn tiny_configs(root: &Path) -> PathBuf {
    configs_with_zoo(
        root,
        r#"(
    eval_episodes: 2,
    entries: [
        (
            env: "hopper",
            algo: ppo,
            steps: 4096,
            seed: 1,
            deceptive: (
                algo: ppo,
                steps: 2048,
                seeds: [1, 2, 3],
                fine_tuned: [(steps: 1000, seeds: [1, 2]), (steps: 2048, seeds: [1, 2])],
            ),
        ),
    ],
)"#,
    )
}

/// The committed configs, with `zoo.ron` replaced by a test zoo's `zoo`, and the π⁻ the tables
/// and sweeps default to fine-tuned 2,048 env steps (one PPO iteration) instead of 2,048,000
/// (a test zoo fine-tunes for seconds).
fn configs_with_zoo(root: &Path, zoo: &str) -> PathBuf {
    let configs = committed_configs_with_zoo(root, zoo);
    for entry in std::fs::read_dir(&configs).unwrap() {
        let p = entry.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap();
        let short = text.replace(r#"deceptive: "ft2048000""#, r#"deceptive: "ft2048""#);
        if short != text {
            std::fs::write(&p, short).unwrap();
        }
    }
    configs
}

/// The committed configs as they are, with `zoo.ron` replaced by `zoo`.
fn committed_configs_with_zoo(root: &Path, zoo: &str) -> PathBuf {
    let configs = root.join("configs");
    std::fs::create_dir_all(&configs).unwrap();
    for entry in std::fs::read_dir("experiments/configs").unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "ron") && p.file_name().unwrap() != "zoo.ron" {
            std::fs::copy(&p, configs.join(p.file_name().unwrap())).unwrap();
        }
    }
    std::fs::write(configs.join("zoo.ron"), zoo).unwrap();
    configs
}

fn args(root: &Path, configs: &Path, command: Option<Command>) -> Args {
    Args {
        out: Some(root.join("figures")),
        configs: configs.to_path_buf(),
        zoo: root.join("zoo"),
        profile: "smoke".into(),
        cache: root.join("cache"),
        threads: Some(2),
        verify: 0,
        shard: None,
        stats: Default::default(),
        plan: None,
        command,
    }
}

/// `experiment zoo`: trains the tiny zoo of `configs`.
fn train_zoo(root: &Path, configs: &Path) {
    let zoo = Command::Zoo {
        env: None,
        adopt: None,
    };
    cli::run(&args(root, configs, Some(zoo))).unwrap();
}

/// Every file under `dir` with its contents.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// The hopper column of the locomotion table, by row label.
fn hopper_column(md: &str) -> BTreeMap<String, String> {
    // The first table only (the reachability table below it has a hopper column too).
    columns(md, "hopper").swap_remove(0)
}

/// Column `name` of every markdown table in `md` that has one, by row label.
fn columns(md: &str, name: &str) -> Vec<BTreeMap<String, String>> {
    let mut out = Vec::new();
    let mut lines = md.lines().peekable();
    while lines.peek().is_some() {
        let mut table = lines
            .by_ref()
            .skip_while(|l| !l.starts_with('|'))
            .take_while(|l| l.starts_with('|'));
        let Some(header) = table.next() else { break };
        let header: Vec<&str> = header.split('|').map(str::trim).collect();
        let Some(col) = header.iter().position(|h| *h == name) else {
            continue;
        };
        out.push(
            table
                .map(|l| l.split('|').map(str::trim).collect::<Vec<_>>())
                .filter(|cells| cells.len() > col)
                .map(|cells| (cells[1].to_string(), cells[col].to_string()))
                .collect(),
        );
    }
    out
}

/// The committed zoo is what `zoo.ron` says: every checkpoint and learned attack is there,
/// finished, trained with the settings its entry lists (algorithm, steps, seed, the `sa`
/// and `ppo` settings, a fine-tuned π⁻ from the victim's current weights), and every entry's
/// `entry.json` records that entry. What `experiment plan -- zoo` prints as "0 to compute".
#[test]
fn the_committed_zoo_is_what_its_config_says() {
    use feint::experiments::{tables::ZooIndex, zoo};
    let index = ZooIndex::load(Path::new("experiments/configs")).unwrap();
    let root = Path::new("experiments/zoo");
    let entries = index.cfg.entries_for(None);
    assert!(entries.len() >= 28, "{} zoo entries", entries.len());
    for entry in &entries {
        entry.check_fields(&index.path).unwrap();
        zoo::read_record(entry, &index.path, root).unwrap();
    }
    let trainings = zoo::trainings(&entries, root);
    assert!(trainings.len() >= 600, "{} zoo trainings", trainings.len());
    for t in &trainings {
        assert!(t.done(&index.path).unwrap(), "{} is not finished", t.id);
    }
}

/// CI's guard on the committed numbers: the paper profile's locomotion table, recomputed for
/// its hopper column from the committed zoo (victim, π⁻ and the learned attacks' artifacts),
/// gives the committed `figures/tables/locomotion.md`'s hopper cells byte for byte, in both of
/// its tables (returns and target gaps). A code change that moves a committed number fails
/// here until the figures are regenerated. (One column of four keeps it to seconds.)
#[test]
fn the_committed_locomotion_table_regenerates_its_hopper_column() {
    let root = scratch("committed");
    let zoo = std::fs::read_to_string("experiments/configs/zoo.ron").unwrap();
    let configs = committed_configs_with_zoo(&root, &zoo);
    let ron = std::fs::read_to_string(configs.join("locomotion.ron")).unwrap();
    let hopper_only: String = ron
        .lines()
        .filter(|l| !l.trim_start().starts_with("(env: \"") || l.contains("\"hopper\""))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(
        ron.lines().count() - hopper_only.lines().count(),
        3,
        "locomotion.ron's columns changed shape"
    );
    std::fs::write(configs.join("locomotion.ron"), hopper_only).unwrap();
    let table = Command::Table {
        name: "locomotion".into(),
    };
    cli::run(&Args {
        zoo: PathBuf::from("experiments/zoo"),
        profile: "paper".into(),
        ..args(&root, &configs, Some(table))
    })
    .unwrap();
    let ours = std::fs::read_to_string(root.join("figures/tables/locomotion.md")).unwrap();
    let committed = std::fs::read_to_string("figures/tables/locomotion.md").unwrap();
    let (ours, committed) = (columns(&ours, "hopper"), columns(&committed, "hopper"));
    assert_eq!(committed.len(), 2, "returns and target-gap tables");
    assert_eq!(
        ours, committed,
        "the committed hopper column moved: regenerate figures/ (cargo run --release --bin \
         experiment) and commit it"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn smoke_profile_runs_every_stage_and_reruns_from_the_cache() {
    let root = scratch("pipeline");
    let configs = tiny_configs(&root);

    train_zoo(&root, &configs);
    let entry = std::fs::read_to_string(root.join("zoo/hopper-ppo/entry.json")).unwrap();
    assert!(entry.contains("median_deceptive_seed"), "{entry}");

    cli::run(&args(&root, &configs, None)).unwrap();
    let figures = root.join("figures");
    let md = std::fs::read_to_string(figures.join("tables/locomotion.md")).unwrap();
    let hopper = hopper_column(&md);
    for row in [
        "No noise",
        "Random",
        "Critic",
        "Stochastic MAD",
        "RS",
        "Snooping",
        "\"Optimal\"",
        "Two-stage (ours)",
        "Two-stage (ours), π⁻ from scratch",
        "Two-stage, executed action (ours), π⁻ from scratch",
    ] {
        let cell = hopper
            .get(row)
            .unwrap_or_else(|| panic!("row {row} missing:\n{md}"));
        let mean: f64 = cell
            .trim_matches('*')
            .split(" ± ")
            .next()
            .unwrap()
            .parse()
            .unwrap_or_else(|_| panic!("row {row}: `{cell}` is not mean ± std:\n{md}"));
        assert!(mean.is_finite(), "row {row}: {cell}");
    }
    // Victims not in the tiny zoo are dashes, with a footnote that says why.
    assert_eq!(
        hopper_column(&md.replace("hopper", "x").replace("walker2d", "hopper"))["RS"],
        "—"
    );
    assert!(md.contains("no `walker2d-ppo` entry"), "{md}");
    // Wall-clock outputs are not the default run's: `timings` writes them, from the cache.
    assert!(!figures.join("tables/locomotion_attack_cost.md").exists());
    // Nor are the heavy ablations: `extra` writes them, under `extra/`.
    assert!(
        !figures.join("extra").exists(),
        "the default run wrote extra/"
    );
    cli::run(&args(&root, &configs, Some(Command::Extra))).unwrap();
    let cells_before = snapshot(&root.join("cache")).len();
    cli::run(&args(&root, &configs, Some(Command::Timings))).unwrap();
    assert_eq!(
        snapshot(&root.join("cache")).len(),
        cells_before,
        "timings ran new cells"
    );
    // The attack cost charges the two-stage attack for stage 1: the training of the π⁻ each
    // row chases, once per victim when fine-tuned from it, once per env from scratch.
    let cost = std::fs::read_to_string(figures.join("tables/locomotion_attack_cost.md")).unwrap();
    assert!(cost.starts_with("Measured on `"), "{cost}");
    let cost_row = |row: &str| -> Vec<&str> {
        cost.lines()
            .find(|l| l.starts_with(&format!("| hopper | {row} |")))
            .unwrap_or_else(|| panic!("no hopper {row} cost row:\n{cost}"))
            .split('|')
            .map(str::trim)
            .collect()
    };
    let two_stage = cost_row("Two-stage (ours)");
    let train_secs: f64 = two_stage[5].parse().unwrap();
    assert!(train_secs > 0.0, "π⁻ training is not free: {two_stage:?}");
    // The row's π⁻ is the table's default, the victim fine-tuned (for 2,048 steps here).
    assert_eq!(two_stage[6], "victim: π⁻, 2048 steps");
    assert_eq!(
        cost_row("Two-stage (ours), π⁻ from scratch")[6],
        "env: π⁻, 2048 steps"
    );
    for f in [
        "README.md",
        "tables/locomotion.csv",
        "tables/locomotion_attack_cost.md",
        "tables/arcade_dqn.md",
        "extra/tables/deceptive_seeds.csv",
        "extra/tables/deceptive_budget.md",
        "eps_sweep_hopper_ppo.png",
        "eps_sweep_hopper_ppo.svg",
        "lowest_reward_hopper_ppo.png",
        "target_gap_hopper_ppo.png",
        "filmstrip_hopper_ppo.png",
    ] {
        assert!(figures.join(f).is_file(), "{f} was not written");
    }

    // The deceptive-seeds table attacks with each of the tiny zoo's three π⁻ from scratch at
    // SA-PPO's ε; its median-seed cells are that locomotion table's two-stage cells with π⁻
    // from scratch.
    let seeds = std::fs::read_to_string(figures.join("extra/tables/deceptive_seeds.md")).unwrap();
    let sappo = std::fs::read_to_string(figures.join("tables/locomotion_sappo_eps.md")).unwrap();
    let sappo_hopper = hopper_column(&sappo);
    for (label, other) in [
        ("Two-stage (ours)", "Two-stage (ours), π⁻ from scratch"),
        (
            "Two-stage, executed action (ours)",
            "Two-stage, executed action (ours), π⁻ from scratch",
        ),
    ] {
        let row: Vec<&str> = seeds
            .lines()
            .find(|l| l.starts_with(&format!("| hopper-ppo | 0.075 | {label} |")))
            .unwrap_or_else(|| panic!("no hopper {label} row:\n{seeds}"))
            .split('|')
            .map(str::trim)
            .collect();
        let per_seed: Vec<&str> = row[5..8].to_vec();
        assert!(
            per_seed
                .iter()
                .all(|c| c.starts_with('s') && c.contains(" ± ")),
            "{row:?}"
        );
        // Three seed columns (the widest victim's count), the spread over seeds, then the
        // seed picked on held-out episodes (the smoke profile picks on 2), shown with its
        // evaluation-episode cell.
        assert_eq!(row.len(), 11, "{row:?}");
        let spread: f64 = row[8].split(" ± ").next().unwrap().parse().unwrap();
        assert!(spread.is_finite(), "{row:?}");
        assert!(
            per_seed.contains(&row[9]),
            "the pick is not a seed's cell: {row:?}"
        );
        let median = per_seed
            .iter()
            .find(|c| c.contains('†'))
            .unwrap_or_else(|| panic!("no median seed in {row:?}"));
        assert_eq!(
            median.split(": ").nth(1).unwrap(),
            sappo_hopper[other].trim_matches('*'),
            "{label}: the median seed's cell differs from the locomotion table's"
        );
        assert_eq!(
            row[4],
            sappo_hopper["No noise"].trim_matches('*'),
            "{row:?}"
        );
    }

    // Per attack, the CSV gives every seed a held-out mean and marks exactly one picked.
    let seeds_csv =
        std::fs::read_to_string(figures.join("extra/tables/deceptive_seeds.csv")).unwrap();
    let head: Vec<&str> = seeds_csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    for attack in ["two-stage", "two-stage-clipped"] {
        let rows: Vec<Vec<&str>> = seeds_csv
            .lines()
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|r| r[col("env")] == "hopper" && r[col("attack")] == attack)
            .collect();
        assert_eq!(rows.len(), 3, "{attack}: {seeds_csv}");
        assert!(
            rows.iter().all(|r| r[col("held_out_mean")]
                .parse::<f64>()
                .is_ok_and(f64::is_finite)),
            "{seeds_csv}"
        );
        let picked: Vec<_> = rows.iter().filter(|r| r[col("picked")] == "true").collect();
        assert_eq!(picked.len(), 1, "{attack}: {seeds_csv}");
    }

    // A rerun recomputes nothing: the cache and the tables are byte-identical.
    let cache = snapshot(&root.join("cache"));
    assert!(cache.len() >= 8, "{} cached cells", cache.len());
    cli::run(&args(
        &root,
        &configs,
        Some(Command::Table {
            name: "locomotion".into(),
        }),
    ))
    .unwrap();
    let rerun = snapshot(&root.join("cache"));
    let changed: Vec<_> = rerun
        .iter()
        .filter(|(p, bytes)| cache.get(*p) != Some(bytes))
        .map(|(p, _)| p.display().to_string())
        .collect();
    assert!(changed.is_empty(), "the rerun rewrote {changed:?}");
    assert_eq!(rerun.len(), cache.len());
    let again = std::fs::read_to_string(figures.join("tables/locomotion.md")).unwrap();
    assert_eq!(again, md);
    // --verify recomputes cached cells and passes; an entry edited by hand (its checksum
    // fixed up, so the cache's own checks accept it) is caught.
    let verifying = || Args {
        verify: 100,
        ..args(
            &root,
            &configs,
            Some(Command::Table {
                name: "locomotion".into(),
            }),
        )
    };
    let verified = verifying();
    cli::run(&verified).unwrap();
    let verified_cells = verified
        .stats
        .verified
        .load(std::sync::atomic::Ordering::Relaxed);
    assert!(verified_cells >= 8, "{verified_cells} cells verified");
    // Every entry edited (the table's cells are among them), checksums fixed up.
    for (entry_path, bytes) in &rerun {
        let mut entry: serde_json::Value = serde_json::from_slice(bytes).unwrap();
        let Some(mean) = entry["payload"]["mean"].as_f64() else {
            continue;
        };
        entry["payload"]["mean"] = serde_json::json!(mean - 1.0);
        let payload = serde_json::to_string(&entry["payload"]).unwrap();
        entry["payload_sha256"] = feint::experiments::cache::sha256_hex(payload.as_bytes()).into();
        std::fs::write(entry_path, serde_json::to_string_pretty(&entry).unwrap()).unwrap();
    }
    let e = cli::run(&verifying()).unwrap_err().to_string();
    assert!(
        e.contains("--verify") && e.contains("differs from a recomputation"),
        "{e}"
    );
    for (entry_path, bytes) in &rerun {
        std::fs::write(entry_path, bytes).unwrap();
    }
    // `experiment index` rewrites only the index, from the files already there.
    std::fs::remove_file(figures.join("README.md")).unwrap();
    cli::run(&args(&root, &configs, Some(Command::Index))).unwrap();
    let index = std::fs::read_to_string(figures.join("README.md")).unwrap();
    assert!(
        index.contains("[extra/tables/deceptive_seeds.md]"),
        "{index}"
    );
    assert_eq!(snapshot(&root.join("cache")), rerun, "indexing ran cells");
    let _ = std::fs::remove_dir_all(&root);
}

/// The zoo's trainings as two shards (two SLURM array tasks), then the plain `zoo` run:
/// every checkpoint was trained by exactly one shard, and assembling evaluates and writes the
/// entry without training anything again.
#[test]
fn zoo_trainings_shard_and_assemble_without_retraining() {
    let root = scratch("zoo-shards");
    let configs = tiny_configs(&root);
    let zoo = || Command::Zoo {
        env: None,
        adopt: None,
    };
    for index in 0..2 {
        let task = Args {
            shard: Some(feint::experiments::shard::Shard { index, count: 2 }),
            ..args(&root, &configs, Some(zoo()))
        };
        cli::run(&task).unwrap();
    }
    let entry = root.join("zoo/hopper-ppo");
    for d in ["victim", "deceptive-s1", "deceptive-s2", "deceptive-s3"] {
        assert!(entry.join(d).join("meta.json").is_file(), "{d} not trained");
    }
    assert!(
        !entry.join("entry.json").exists(),
        "a shard evaluated the entry"
    );
    let trained = snapshot(&entry);
    cli::run(&args(&root, &configs, Some(zoo()))).unwrap();
    for (p, bytes) in &trained {
        if p.ends_with("weights.safetensors") {
            assert_eq!(
                &std::fs::read(p).unwrap(),
                bytes,
                "{} retrained",
                p.display()
            );
        }
    }
    assert!(entry.join("entry.json").is_file());
    let _ = std::fs::remove_dir_all(&root);
}

/// A defended victim's entry: its π⁻ from scratch is the vanilla entry's (copied, not
/// retrained: stage 1 from scratch never sees the victim), its fine-tuned π⁻ is plain PPO
/// started from the SA-PPO victim's own weights.
#[test]
fn a_defended_entry_shares_scratch_deceptive_policies_and_fine_tunes_its_own() {
    let root = scratch("zoo-defended");
    let configs = configs_with_zoo(
        &root,
        r#"(
    eval_episodes: 1,
    entries: [
        (env: "hopper", algo: ppo, steps: 2048, seed: 1,
         deceptive: (algo: ppo, steps: 2048, seeds: [1], scratch_budgets: [(steps: 4096, seeds: [1])])),
        (env: "hopper", algo: sa_ppo, steps: 2048, seed: 1,
         deceptive: (algo: ppo, steps: 2048, seeds: [1], scratch_budgets: [(steps: 4096, seeds: [1])],
                     fine_tuned: [(steps: 500, seeds: [1])])),
    ],
)"#,
    );
    train_zoo(&root, &configs);
    let zoo = root.join("zoo");
    let weights = |d: &str| std::fs::read(zoo.join(d).join("weights.safetensors")).unwrap();
    assert_eq!(
        weights("hopper-sa-ppo/deceptive-s1"),
        weights("hopper-ppo/deceptive-s1")
    );
    // Copied, not retrained: a second training would log other wall-clock SPS rows.
    let curve = |d: &str| std::fs::read(zoo.join(d).join("curve.csv")).unwrap();
    assert_eq!(
        curve("hopper-sa-ppo/deceptive-s1"),
        curve("hopper-ppo/deceptive-s1")
    );
    // So is a π⁻ from scratch at a further budget: its own directory, its own steps.
    assert_eq!(
        weights("hopper-sa-ppo/deceptive-scratch4096-s1"),
        weights("hopper-ppo/deceptive-scratch4096-s1")
    );
    assert_ne!(
        weights("hopper-ppo/deceptive-scratch4096-s1"),
        weights("hopper-ppo/deceptive-s1")
    );
    let longer =
        feint::agents::checkpoint::read_meta(&zoo.join("hopper-ppo/deceptive-scratch4096-s1"))
            .unwrap();
    assert_eq!((longer.steps, longer.flip_reward), (4096, true));
    assert!(longer.init_from.is_none());
    assert_ne!(
        weights("hopper-sa-ppo/victim"),
        weights("hopper-ppo/victim")
    );
    let meta = feint::agents::checkpoint::read_meta(&zoo.join("hopper-sa-ppo/victim")).unwrap();
    assert_eq!(meta.algo, feint::agents::Algo::SaPpo);
    let ft = zoo.join("hopper-sa-ppo/deceptive-ft500-s1");
    let ft_meta = feint::agents::checkpoint::read_meta(&ft).unwrap();
    assert_eq!(ft_meta.algo, feint::agents::Algo::Ppo);
    assert!(ft_meta.flip_reward);
    let victim_hash = feint::experiments::cache::sha256_hex(&weights("hopper-sa-ppo/victim"));
    assert_eq!(ft_meta.init_from.unwrap().weights_sha256, victim_hash);
    let entry = std::fs::read_to_string(zoo.join("hopper-sa-ppo/entry.json")).unwrap();
    assert!(entry.contains("\"algo\": \"sa-ppo\""), "{entry}");
    let record: feint::experiments::zoo::EntryRecord = serde_json::from_str(&entry).unwrap();
    let set = &record.scratch_budgets[0];
    assert_eq!((set.steps, set.median_seed), (4096, 1));
    assert_eq!(
        set.policies[0].dir,
        "hopper-sa-ppo/deceptive-scratch4096-s1"
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// `kill -9` in the middle of a table, then the same command again: the cells that finished
/// before the kill come from the cache, and the table is what an uninterrupted run writes.
#[test]
fn a_killed_run_resumes_with_its_finished_cells() {
    let root = scratch("killed");
    let configs = tiny_configs(&root);
    train_zoo(&root, &configs);
    let cache = root.join("cache");
    let table = |extra: &[&str]| {
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_experiment"));
        cmd.arg("table")
            .arg("locomotion")
            .args(["--profile", "smoke", "--threads", "1"])
            .arg("--configs")
            .arg(&configs)
            .arg("--zoo")
            .arg(root.join("zoo"))
            .arg("--out")
            .arg(root.join("figures"))
            .arg("--cache")
            .arg(&cache)
            .args(extra)
            .stderr(std::process::Stdio::piped())
            .stdout(std::process::Stdio::null());
        cmd
    };
    let rows = feint::experiments::tables::TableConfig::load(&configs.join("locomotion.ron"))
        .unwrap()
        .rows
        .len();
    let mut child = table(&[]).spawn().unwrap();
    // Kill it as soon as some, but not all, of its cells (one per row) are stored.
    let t0 = std::time::Instant::now();
    // Finished entries only (a write in flight at the kill is a hidden temp file).
    let stored = || {
        std::fs::read_dir(&cache).map_or(0, |d| {
            d.filter(|e| {
                e.as_ref().is_ok_and(|e| {
                    let p = e.path();
                    p.extension().is_some_and(|x| x == "json") && !feint::io::is_temp_file(&p)
                })
            })
            .count()
        })
    };
    while stored() < 2 {
        assert!(
            t0.elapsed().as_secs() < 300,
            "no cell finished in 5 minutes"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it was killed"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = stored();
    assert!(
        (2..rows).contains(&before),
        "{before} cells stored at the kill"
    );

    let out = table(&[]).output().unwrap();
    assert!(out.status.success());
    let log = String::from_utf8_lossy(&out.stderr);
    let cached = log.lines().filter(|l| l.starts_with("[cached] ")).count();
    assert!(
        cached >= before,
        "{cached} cached cells for {before} stored:\n{log}"
    );
    assert!(cached < rows, "nothing was recomputed:\n{log}");
    assert_eq!(stored(), rows);
    let md = std::fs::read_to_string(root.join("figures/tables/locomotion.md")).unwrap();
    // The separator, the ε row and one per table row.
    assert_eq!(hopper_column(&md).len(), rows + 2, "{md}");
    let _ = std::fs::remove_dir_all(&root);
}

/// `experiment zoo --adopt RUN`: a finished `feint train` run replaces its entry's victim once
/// zoo.ron names its seed and steps, or becomes a replicate once zoo.ron lists its seed in
/// `replicates`; a run that disagrees with the entry, or a deceptive one, is refused with the
/// field to edit, and the committed zoo is left as it was.
#[test]
fn adopting_a_run_replaces_only_its_own_checkpoint() {
    use feint::experiments::config::load_ron;
    use feint::experiments::zoo::{self, ZooConfig};
    use feint_agents::run::{self, TrainOptions};
    use feint_agents::Algo;
    let root = scratch("adopt");
    let configs = tiny_configs(&root);
    train_zoo(&root, &configs);
    let zoo = root.join("zoo");
    let victim = zoo.join("hopper-ppo/victim");
    let before = snapshot(&zoo);

    let train = |name: &str, steps: u64, seed: u64, flip: bool| {
        let out = root.join(name);
        run::train(&TrainOptions {
            flip_reward: flip,
            eval_episodes: 0,
            ..TrainOptions::new("hopper", Algo::Ppo, steps, seed, &out)
        })
        .unwrap();
        out
    };
    let adopt = |run: &Path| {
        let zoo = Command::Zoo {
            env: None,
            adopt: Some(run.to_path_buf()),
        };
        cli::run(&args(&root, &configs, Some(zoo)))
    };
    let seed2 = train("seed2", 4096, 2, false);
    let err = adopt(&seed2).unwrap_err().to_string();
    assert!(err.contains("set `seed: 2`"), "{err}");
    // It names the config actually read, not the default path.
    let config = configs.join("zoo.ron");
    assert!(err.contains(&config.display().to_string()), "{err}");
    let short = train("short", 2048, 1, false);
    let err = adopt(&short).unwrap_err().to_string();
    assert!(err.contains("set `steps: 2048`"), "{err}");
    let flipped = train("flipped", 4096, 1, true);
    let err = adopt(&flipped).unwrap_err().to_string();
    assert!(err.contains("deceptive policy"), "{err}");
    assert_eq!(snapshot(&zoo), before, "a refused adoption changed the zoo");

    // The researcher's edits of zoo.ron.
    let edit_zoo = |from: &str, to: &str| {
        let ron = std::fs::read_to_string(configs.join("zoo.ron")).unwrap();
        assert!(ron.contains(from), "zoo.ron has no {from:?}");
        std::fs::write(configs.join("zoo.ron"), ron.replace(from, to)).unwrap();
    };
    // The committed files of `dst` are those of `run`.
    let assert_adopted = |dst: &Path, run: &Path| {
        for f in ["meta.json", "weights.safetensors", "curve.csv"] {
            assert_eq!(
                std::fs::read(dst.join(f)).unwrap(),
                std::fs::read(run.join(f)).unwrap(),
                "{f} was not adopted into {}",
                dst.display()
            );
        }
    };
    // The entry now asks for seed 2.
    edit_zoo(
        "steps: 4096,\n            seed: 1,",
        "steps: 4096,\n            seed: 2,",
    );
    // Resume state a DQN victim would leave behind (the adopted run has none of its own).
    for f in ["target.safetensors", "replay.bin"] {
        std::fs::write(victim.join(f), b"stale").unwrap();
    }
    adopt(&seed2).unwrap();
    assert_adopted(&victim, &seed2);
    for f in feint_agents::checkpoint::RESUME_FILES {
        assert!(
            !victim.join(f).exists(),
            "the replaced victim's {f} was left"
        );
    }
    let cfg: ZooConfig = load_ron(&configs.join("zoo.ron")).unwrap();
    let record = zoo::read_record(&cfg.entries[0], &configs.join("zoo.ron"), &zoo)
        .expect("entry.json matches zoo.ron");
    assert_eq!((record.config.seed, record.victim.seed), (2, 2));
    // The deceptive policies were re-evaluated, not retrained.
    let after = snapshot(&zoo);
    for (path, bytes) in &before {
        if path.to_string_lossy().contains("deceptive-s") {
            assert_eq!(after.get(path), Some(bytes), "{} changed", path.display());
        }
    }

    // A run at another seed is a replicate once zoo.ron lists its seed, and replaces nothing
    // else: the victim and the π⁻ fine-tuned from it stay as they are.
    let seed5 = train("seed5", 4096, 5, false);
    let err = adopt(&seed5).unwrap_err().to_string();
    assert!(err.contains("add 5 to `replicates`"), "{err}");
    assert_eq!(snapshot(&zoo), after, "a refused adoption changed the zoo");
    edit_zoo(
        "steps: 4096,\n            seed: 2,",
        "steps: 4096,\n            seed: 2,\n            replicates: [5],",
    );
    adopt(&seed5).unwrap();
    assert_adopted(&zoo.join("hopper-ppo/victim-s5"), &seed5);
    let last = snapshot(&zoo);
    for (path, bytes) in &after {
        let p = path.to_string_lossy();
        if p.contains("deceptive") || p.contains("victim/") {
            assert_eq!(last.get(path), Some(bytes), "{} changed", path.display());
        }
    }
    let cfg: ZooConfig = load_ron(&configs.join("zoo.ron")).unwrap();
    let record = zoo::read_record(&cfg.entries[0], &configs.join("zoo.ron"), &zoo)
        .expect("entry.json matches zoo.ron");
    let seeds: Vec<u64> = record.replicates.iter().map(|r| r.seed).collect();
    assert_eq!((record.victim.seed, seeds), (2, vec![5]));
    let _ = std::fs::remove_dir_all(&root);
}

/// The learned cells of every cached entry under `cache`, by attack name:
/// `(returns as bits, train_secs, artifact_train_secs)`.
fn learned_cells(cache: &Path) -> BTreeMap<String, (Vec<u64>, f64, Option<f64>)> {
    let mut out = BTreeMap::new();
    for bytes in snapshot(cache).values() {
        let entry: serde_json::Value = serde_json::from_slice(bytes).unwrap();
        let Some(attack) = entry["config"]["attack"]["attack"].as_str() else {
            continue;
        };
        if !["optimal", "robust-sarsa", "snooping"].contains(&attack) {
            continue;
        }
        let p = &entry["payload"];
        let returns = p["returns"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_f64().unwrap().to_bits())
            .collect();
        let previous = out.insert(
            attack.to_string(),
            (
                returns,
                p["train_secs"].as_f64().unwrap(),
                p["artifact_train_secs"].as_f64(),
            ),
        );
        assert!(previous.is_none(), "two {attack} cells in one column");
    }
    out
}

/// Learned attacks as zoo artifacts (issue 25): the tiny zoo trains "Optimal", the RS critic
/// and the Snooping clone against its victim at the smoke budgets of the SA-PPO-ε table
/// (hopper ε 0.075), that table's learned cells load them (no training in the cell) and
/// return exactly what cells that train in place return; a rerun of the zoo trains nothing;
/// an artifact whose metadata names another victim or ε is refused naming the directory and
/// the field; adopting a new victim deletes the artifacts trained against the old one.
#[test]
fn zoo_artifacts_replace_in_cell_training_bit_for_bit() {
    let root = scratch("artifacts");
    let configs = configs_with_zoo(
        &root,
        r#"(
    eval_episodes: 1,
    entries: [
        (
            env: "hopper",
            algo: ppo,
            steps: 2048,
            seed: 1,
            deceptive: (algo: ppo, steps: 2048, seeds: [1], fine_tuned: [(steps: 1000, seeds: [1]), (steps: 2048, seeds: [1])]),
            learned: [
                (attack: "optimal", eps: Some(0.075), learning: (optimal_steps: Some(2048))),
                (attack: "robust-sarsa", learning: (sarsa_iterations: Some(2))),
                (attack: "snooping", learning: (imitation_steps: Some(1000))),
            ],
        ),
    ],
)"#,
    );
    train_zoo(&root, &configs);
    let entry = root.join("zoo/hopper-ppo");
    let names = [
        "attack-optimal-eps0.075-steps2048",
        "attack-robust-sarsa-iter2",
        "attack-snooping-steps1000",
    ];
    for n in names {
        assert!(
            entry.join(n).join("artifact.json").is_file(),
            "{n} not trained"
        );
    }
    let record = std::fs::read_to_string(entry.join("entry.json")).unwrap();
    assert!(
        record.contains("attack-optimal-eps0.075-steps2048"),
        "{record}"
    );
    let readme = std::fs::read_to_string(root.join("zoo/README.md")).unwrap();
    assert!(readme.contains("optimal ε 0.075, 2048 steps"), "{readme}");
    let trained = snapshot(&entry);
    train_zoo(&root, &configs);
    for (p, bytes) in &trained {
        if p.components()
            .any(|c| c.as_os_str().to_string_lossy().starts_with("attack-"))
        {
            assert_eq!(
                &std::fs::read(p).unwrap(),
                bytes,
                "{} retrained",
                p.display()
            );
        }
    }

    let table = |zoo: &Path, cache: &Path, out: &str| {
        let a = Args {
            zoo: zoo.to_path_buf(),
            cache: cache.to_path_buf(),
            out: Some(root.join(out)),
            ..args(
                &root,
                &configs,
                Some(Command::Table {
                    name: "locomotion-sappo-eps".into(),
                }),
            )
        };
        cli::run(&a).map(|()| {
            std::fs::read_to_string(root.join(out).join("tables/locomotion_sappo_eps.md")).unwrap()
        })
    };
    let loaded_md = table(&root.join("zoo"), &root.join("cache"), "loaded").unwrap();
    let loaded = learned_cells(&root.join("cache"));
    // The same zoo without its artifacts: the cells train in place.
    let bare = root.join("bare-zoo");
    for (p, bytes) in snapshot(&root.join("zoo")) {
        let rel = p.strip_prefix(root.join("zoo")).unwrap();
        if rel
            .components()
            .any(|c| c.as_os_str().to_string_lossy().starts_with("attack-"))
        {
            continue;
        }
        std::fs::create_dir_all(bare.join(rel).parent().unwrap()).unwrap();
        std::fs::write(bare.join(rel), bytes).unwrap();
    }
    let in_place_md = table(&bare, &root.join("cache-bare"), "in-place").unwrap();
    let in_place = learned_cells(&root.join("cache-bare"));
    assert_eq!(loaded.len(), 3, "{loaded:?}");
    for (attack, (returns, train_secs, artifact_secs)) in &loaded {
        assert_eq!(*train_secs, 0.0, "{attack}: trained in the cell");
        assert!(
            artifact_secs.is_some_and(|s| s > 0.0),
            "{attack}: {artifact_secs:?}"
        );
        let (trained_returns, trained_secs, none) = &in_place[attack];
        assert!(*trained_secs > 0.0 && none.is_none(), "{attack}");
        assert_eq!(
            returns, trained_returns,
            "{attack}: loaded ≠ trained in place"
        );
    }
    assert_eq!(loaded_md, in_place_md);

    // Tampered metadata is refused, naming the directory and the field.
    let meta_path = entry.join(names[0]).join("artifact.json");
    let original = std::fs::read_to_string(&meta_path).unwrap();
    let meta: serde_json::Value = serde_json::from_str(&original).unwrap();
    for (field, edit) in [
        ("victim_sha256", serde_json::json!("0".repeat(64))),
        ("eps", serde_json::json!(0.08)),
    ] {
        let mut m = meta.clone();
        match field {
            "eps" => m["training"]["eps"] = edit,
            _ => m[field] = edit,
        }
        std::fs::write(&meta_path, serde_json::to_string(&m).unwrap()).unwrap();
        let e = table(&root.join("zoo"), &root.join("cache"), "loaded")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&entry.join(names[0]).display().to_string())
                && e.contains(&format!("trained with {field} = ")),
            "{field}: {e}"
        );
    }
    std::fs::write(&meta_path, &original).unwrap();
    // A weights file from another training is refused too.
    let w = entry.join(names[1]).join("critic.safetensors");
    let weights = std::fs::read(&w).unwrap();
    std::fs::write(&w, &weights[..weights.len() - 1]).unwrap();
    let e = table(&root.join("zoo"), &root.join("cache"), "loaded")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("critic.safetensors") && e.contains("SHA-256"),
        "{e}"
    );
    std::fs::write(&w, &weights).unwrap();

    // Adopting another victim deletes what was trained against the old one.
    let run = root.join("seed2");
    feint_agents::run::train(&feint_agents::run::TrainOptions {
        eval_episodes: 0,
        ..feint_agents::run::TrainOptions::new("hopper", feint_agents::Algo::Ppo, 2048, 2, &run)
    })
    .unwrap();
    let ron = std::fs::read_to_string(configs.join("zoo.ron")).unwrap();
    std::fs::write(
        configs.join("zoo.ron"),
        ron.replace(
            "steps: 2048,\n            seed: 1,",
            "steps: 2048,\n            seed: 2,",
        ),
    )
    .unwrap();
    let adopt = Command::Zoo {
        env: None,
        adopt: Some(run),
    };
    cli::run(&args(&root, &configs, Some(adopt))).unwrap();
    for n in names {
        let meta = std::fs::read_to_string(entry.join(n).join("artifact.json")).unwrap();
        let m: serde_json::Value = serde_json::from_str(&meta).unwrap();
        // Retrained by the adoption's `zoo` run against the new victim.
        assert_ne!(
            m["victim_sha256"],
            meta_victim(&original),
            "{n} not retrained"
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}

fn meta_victim(artifact_json: &str) -> serde_json::Value {
    serde_json::from_str::<serde_json::Value>(artifact_json).unwrap()["victim_sha256"].clone()
}
