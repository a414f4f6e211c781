//! `figures/README.md`: an index of every figure and table in `figures/` (what it shows, the
//! command and profile that produced it, date and commit), followed by the hand-written
//! comparison with the paper's claims kept in `experiments/FINDINGS.md`.

use std::path::Path;

/// What a file shows and which command writes it, by file-name prefix.
const KINDS: &[(&str, &str, &str)] = &[
    (
        "gridworld_bounds",
        "cargo run --release --bin experiment -- gridworld",
        "Lemma 1 and Theorem 4 computed exactly on the lab's MDPs: ε vs R(π_h), the bound, R(π⁻)",
    ),
    (
        "gridworld_lab.html",
        "cargo run --release --bin experiment -- gridworld",
        "the interactive lab: pick MDP, ε, H1/H2/H3 and an attack (self-contained, open from disk)",
    ),
    (
        "tables/gridworld_bounds",
        "cargo run --release --bin experiment -- gridworld",
        "every Lemma 1 / Theorem 4 number: α̂, β₀, β₁, C, the bound, the thresholds",
    ),
    (
        "gridworld_",
        "cargo run --release --bin experiment -- gridworld",
        "gridworld lab (paper §3, Figs. 3–4): function-space argument, exact",
    ),
    (
        "tables/gridworld",
        "cargo run --release --bin experiment -- gridworld",
        "every number of the gridworld lab",
    ),
    (
        "tables/locomotion_sappo_eps",
        "cargo run --release --bin experiment -- table locomotion-sappo-eps",
        "the locomotion table at SA-PPO's budgets (hopper 0.075, walker2d 0.05)",
    ),
    (
        "extra/tables/deceptive_budget_arcade",
        "cargo run --release --bin experiment -- table deceptive-budget-arcade",
        "two-stage by π⁻ budget on the arcade: from scratch 100k steps or the paper's 1M, A2C, DQN and PPO victims, FGSM and PGD, with the hit rate",
    ),
    (
        "extra/tables/deceptive_budget",
        "cargo run --release --bin experiment -- table deceptive-budget",
        "two-stage by π⁻ kind and budget: fine-tuned from the victim 1k/10k/100k steps or from scratch, FGSM and PGD, with the target gap",
    ),
    (
        "tables/robust",
        "cargo run --release --bin experiment -- table robust",
        "vanilla vs SA-PPO vs ATLA-PPO victims under every attack, with each victim's worst case",
    ),
    (
        "robustness_",
        "cargo run --release --bin experiment -- figure robustness",
        "ε vs the worst-case return of each victim kind (PPO, SA-PPO, ATLA-PPO), the robust table swept",
    ),
    (
        "tables/audit",
        "cargo run --release --bin experiment -- table audit",
        "robustness audit of the zoo: the worst case over every attack per victim, and the best two-stage",
    ),
    (
        "target_gap_",
        "cargo run --release --bin experiment -- figure eps-sweep",
        "companion of the ε sweeps: how close the victim came to π⁻'s action, attacked and clean",
    ),
    (
        "tables/locomotion",
        "cargo run --release --bin experiment -- table locomotion",
        "Table 4 analogue: PPO victims × every attack, mean ± std",
    ),
    (
        "tables/arcade_",
        "cargo run --release --bin experiment -- table arcade",
        "Tables 1–3 analogue: arcade victims × attacks × {FGSM, PGD(10)}",
    ),
    (
        "extra/tables/deceptive_seeds",
        "cargo run --release --bin experiment -- table deceptive-seeds",
        "beyond the paper: two-stage and two-stage-clipped against each of the zoo's π⁻ seeds, and the seed picked on held-out episodes",
    ),
    (
        "eps_sweep_",
        "cargo run --release --bin experiment -- figure eps-sweep",
        "Figs. 5–8 analogue: return vs ε per attack, ±std band",
    ),
    (
        "lowest_reward_",
        "cargo run --release --bin experiment -- figure eps-sweep",
        "Figs. 9–11 analogue: two-stage vs best other attack vs the deceptive policy's return",
    ),
    (
        "filmstrip_",
        "cargo run --release --bin experiment -- figure filmstrips",
        "clean (top) vs two-stage-attacked (bottom) episode, same seed",
    ),
    (
        "arcade_",
        "cargo run --release --example arcade_filmstrips",
        "the arcade games under their scripted players",
    ),
];

fn describe(rel: &str) -> Option<(&'static str, &'static str)> {
    // The attack-cost files are wall-clock measurements: their own command writes them.
    let table_cmd = "cargo run --release --bin experiment -- timings";
    // The extra stages' files (`extra/…`) are named as the others.
    let name = rel.strip_prefix("extra/").unwrap_or(rel);
    if name.starts_with("tables/") && name.contains("_attack_cost") {
        return Some((
            table_cmd,
            "attack wall time per step and per episode, training cost of learned attacks",
        ));
    }
    if name.starts_with("attack_cost_") {
        return Some((
            table_cmd,
            "attack wall time per episode, learned attacks' training amortised",
        ));
    }
    KINDS
        .iter()
        .find(|(p, _, _)| rel.starts_with(p))
        .map(|(_, cmd, what)| (*cmd, *what))
}

/// The label of a wall-clock output: `Measured on <host> on <date> (UTC), at commit <c>.`
pub fn measured_on() -> String {
    let host = std::fs::read_to_string("/etc/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "an unnamed host".into());
    format!(
        "Measured on `{host}` ({} cores) on {} (UTC), at commit `{}`; wall-clock figures change \
         from run to run and from day to day.",
        crate::runner::default_threads(),
        today(),
        commit()
    )
}

fn commit() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map_or("unknown".into(), |o| {
            String::from_utf8_lossy(&o.stdout).trim().to_string()
        })
}

/// Today's UTC date as `YYYY-MM-DD` (civil-from-days, no time-zone database needed).
fn today() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let z = secs.div_euclid(86_400) + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

/// Writes `<out>/README.md` indexing every PNG and markdown table in `out`, `out/tables` and
/// their `extra/` counterparts.
///
/// # Errors
/// I/O failures, naming the file.
pub fn write_index(out: &Path, profile: &str, findings: &Path) -> Result<(), String> {
    let mut files = Vec::new();
    let extra = out.join(crate::cli::EXTRA_DIR);
    for dir in [
        out.to_path_buf(),
        out.join("tables"),
        extra.clone(),
        extra.join("tables"),
    ] {
        let Ok(rd) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in rd.flatten() {
            let p = e.path();
            if feint_io::is_temp_file(&p) {
                continue; // a write in flight, or left by a killed run
            }
            let ext = p.extension().and_then(|x| x.to_str()).unwrap_or("");
            if ext == "png"
                || ext == "html"
                || (ext == "md" && p.file_name().is_some_and(|f| f != "README.md"))
            {
                if let Ok(rel) = p.strip_prefix(out) {
                    files.push(rel.to_string_lossy().into_owned());
                }
            }
        }
    }
    files.sort();
    let rows: Vec<Vec<String>> = files
        .iter()
        .map(|f| {
            let (cmd, what) = describe(f).unwrap_or(("?", "not produced by the experiment binary"));
            let link = if let Some(stem) = f.strip_suffix(".png") {
                // A figure's numbers, when written beside it (`robustness_<env>.csv`).
                match out.join(format!("{stem}.csv")).is_file() {
                    true => format!("[{f}]({f}) (+ .svg, .csv)"),
                    false => format!("[{f}]({f}) (+ .svg)"),
                }
            } else if f.ends_with(".html") {
                format!("[{f}]({f})")
            } else {
                format!("[{f}]({f}) (+ .csv)")
            };
            vec![link, what.into(), format!("`{cmd}`")]
        })
        .collect();
    let findings_text = std::fs::read_to_string(findings)
        .unwrap_or_else(|_| format!("(no findings yet: {} is missing)\n", findings.display()));
    // The default profile needs no flag; any other is part of the command to rerun.
    let command = if profile == crate::cli::DEFAULT_PROFILE {
        "cargo run --release --bin experiment".to_string()
    } else {
        format!("cargo run --release --bin experiment -- --profile {profile}")
    };
    // No date or commit: the index is regenerated byte for byte by the run that writes the
    // figures (git records when and at which commit).
    let text = format!(
        "# Figures and tables\n\n\
         Regenerated by `{command}` (profile `{profile}`). The per-file commands below \
         take the same `--profile` flag. \
         Results are cached by content hash under `.cache/results`; a rerun with the same code, configs and zoo \
         reproduces every number. The attack-cost tables and figures are wall-clock \
         measurements: `experiment timings` rewrites them, labelled with the machine and date. \
         The files under `extra/` are heavy ablations the main command leaves alone: \
         `experiment extra` regenerates them.\n\n{}\n{}",
        crate::plot::markdown_table(&["file", "what it shows", "command"], &rows),
        findings_text
    );
    crate::plot::write_atomic(&out.join("README.md"), &text).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_output_prefix_is_described() {
        assert_eq!(
            describe("eps_sweep_hopper_ppo.png").unwrap().0,
            "cargo run --release --bin experiment -- figure eps-sweep"
        );
        assert_eq!(
            describe("tables/locomotion.md").unwrap().0,
            "cargo run --release --bin experiment -- table locomotion"
        );
        assert_eq!(
            describe("arcade_pong_filmstrip.png").unwrap().0,
            "cargo run --release --example arcade_filmstrips"
        );
        assert_eq!(
            describe("attack_cost_arcade_dqn.png").unwrap().0,
            "cargo run --release --bin experiment -- timings"
        );
        assert!(describe("tables/locomotion_attack_cost.md")
            .unwrap()
            .1
            .contains("wall time"));
        assert_eq!(
            describe("gridworld_bounds.png").unwrap().1,
            "Lemma 1 and Theorem 4 computed exactly on the lab's MDPs: ε vs R(π_h), the bound, R(π⁻)"
        );
        assert!(describe("gridworld_lab.html")
            .unwrap()
            .1
            .contains("interactive"));
        assert!(describe("tables/gridworld_bounds.md")
            .unwrap()
            .1
            .contains("Theorem 4"));
        assert_eq!(
            describe("tables/gridworld.md").unwrap().1,
            "every number of the gridworld lab"
        );
        assert_eq!(
            describe("extra/tables/deceptive_seeds.md").unwrap().0,
            "cargo run --release --bin experiment -- table deceptive-seeds"
        );
        assert_eq!(
            describe("extra/tables/deceptive_budget_arcade_attack_cost.md")
                .unwrap()
                .0,
            "cargo run --release --bin experiment -- timings"
        );
        assert_eq!(
            describe("extra/attack_cost_deceptive_budget.png")
                .unwrap()
                .0,
            "cargo run --release --bin experiment -- timings"
        );
        // The extra stages write under `extra/` only.
        assert!(describe("tables/deceptive_seeds.md").is_none());
        assert!(describe("nonsense.png").is_none());
        let d = today();
        assert_eq!(d.len(), 10);
        assert!(d.as_str() >= "2024-01-01", "{d}");
    }
}
