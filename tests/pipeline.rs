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
    let configs = root.join("configs");
    std::fs::create_dir_all(&configs).unwrap();
    for entry in std::fs::read_dir("experiments/configs").unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "ron") && p.file_name().unwrap() != "zoo.ron" {
            std::fs::copy(&p, configs.join(p.file_name().unwrap())).unwrap();
        }
    }
    std::fs::write(
        configs.join("zoo.ron"),
        r#"(
    eval_episodes: 2,
    entries: [
        (
            env: "hopper",
            algo: ppo,
            steps: 4096,
            seed: 1,
            deceptive: (algo: ppo, steps: 2048, seeds: [1, 2, 3]),
        ),
    ],
)"#,
    )
    .unwrap();
    configs
}

fn args(root: &Path, configs: &Path, command: Option<Command>) -> Args {
    Args {
        out: root.join("figures"),
        configs: configs.to_path_buf(),
        zoo: root.join("zoo"),
        profile: "smoke".into(),
        cache: root.join("cache"),
        threads: Some(2),
        command,
    }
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
    let mut lines = md.lines().filter(|l| l.starts_with('|'));
    let header: Vec<&str> = lines.next().unwrap().split('|').map(str::trim).collect();
    let col = header
        .iter()
        .position(|h| *h == "hopper")
        .expect("hopper column");
    lines
        .map(|l| l.split('|').map(str::trim).collect::<Vec<_>>())
        .filter(|cells| cells.len() > col)
        .map(|cells| (cells[1].to_string(), cells[col].to_string()))
        .collect()
}

#[test]
fn smoke_profile_runs_every_stage_and_reruns_from_the_cache() {
    let root = scratch("pipeline");
    let configs = tiny_configs(&root);

    cli::run(&args(&root, &configs, Some(Command::Zoo { env: None }))).unwrap();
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
    for f in [
        "README.md",
        "tables/locomotion.csv",
        "tables/locomotion_attack_cost.md",
        "tables/arcade_dqn.md",
        "eps_sweep_hopper_ppo.png",
        "eps_sweep_hopper_ppo.svg",
        "lowest_reward_hopper_ppo.png",
        "filmstrip_hopper_ppo.png",
    ] {
        assert!(figures.join(f).is_file(), "{f} was not written");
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
    let _ = std::fs::remove_dir_all(&root);
}
