//! Reward-vs-ε figures (paper Figs. 5–8) and the two-stage-vs-lowest-reward figures
//! (Figs. 9–11), from one config, `experiments/configs/eps_sweep.ron`.
//!
//! For every victim: one cell per attack × ε (ε = 0 is the shared "No noise" cell), plus
//! the victim's median deceptive policy evaluated on its own, clean: the lowest reward the
//! optimistic assumption aims at. Figures:
//! - `eps_sweep_<env>_<algo>`: return vs ε, one line per attack, ±std band;
//! - `lowest_reward_<env>_<algo>`: two-stage vs the best (lowest) other attack at each ε vs
//!   the deceptive policy's return.

use crate::cells::{EvalCell, EvalResult};
use crate::config::{load_ron, ConfigError};
use crate::plot::{save, LinePlot, Series};
use crate::tables::{deceptive_text, Context, Profile, ZooIndex, ZooVictim};
use crate::zoo::DeceptiveVariant;
use feint_agents::Algo;
use feint_attacks::{AttackName, AttackSpec, Norm, OptimizerName};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One victim of the sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepVictim {
    /// Env id.
    pub env: String,
    /// Victim algorithm.
    pub algo: Algo,
    /// The ε grid (ascending, starting at 0).
    pub eps: Vec<f32>,
    /// Valid observation range (pixels: `Some((0.0, 1.0))`).
    #[serde(default)]
    pub clamp: Option<(f32, f32)>,
    /// This victim's norm, when it differs from the sweep's (the arcade victims use the
    /// paper's Atari ℓ2).
    #[serde(default)]
    pub norm: Option<Norm>,
    /// Attacks swept for this victim only, after the sweep's (e.g. `two-stage-clipped`,
    /// which applies to Gaussian victims).
    #[serde(default)]
    pub extra_attacks: Vec<AttackName>,
    /// The π⁻ the two-stage lines chase and the lowest-reward figure's floor evaluates: the
    /// zoo's median of this variant (`"scratch"`, the default, or `"ft<steps>"`).
    #[serde(default)]
    pub deceptive: DeceptiveVariant,
}

impl SweepVictim {
    /// This victim's lines: the sweep's attacks, then its own.
    pub fn attacks<'a>(&'a self, cfg: &'a SweepConfig) -> impl Iterator<Item = AttackName> + 'a {
        cfg.attacks.iter().chain(&self.extra_attacks).copied()
    }

    /// The norm of this victim's ball.
    pub fn norm_or(&self, default: Norm) -> Norm {
        self.norm.unwrap_or(default)
    }
}

/// A sweep profile: episodes, vector width, and which ε points to use.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepProfile {
    /// Episodes and batch.
    pub eval: Profile,
    /// Episodes and batch for the arcade victims, when they differ from `eval`: a pixel step
    /// under PGD(10) costs ≈ 40× a locomotion one, so the paper profile runs 10 arcade
    /// episodes per point where locomotion runs 50.
    #[serde(default)]
    pub arcade_eval: Option<Profile>,
    /// Use every `stride`-th ε of each grid (1: all), always keeping the last.
    #[serde(default = "one", deserialize_with = "crate::config::positive")]
    pub stride: usize,
    /// Only these envs (empty: all).
    #[serde(default)]
    pub envs: Vec<String>,
}

fn one() -> usize {
    1
}

/// `eps_sweep.ron`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepConfig {
    /// The victims.
    pub victims: Vec<SweepVictim>,
    /// The attacks, one line each.
    pub attacks: Vec<AttackName>,
    /// Optimiser of the gradient attacks.
    pub optimizer: OptimizerName,
    /// PGD steps.
    pub pgd_steps: usize,
    /// Norm of the ball.
    pub norm: Norm,
    /// Seed of every cell.
    pub seed: u64,
    /// Named profiles.
    pub profiles: BTreeMap<String, SweepProfile>,
}

impl SweepProfile {
    /// Episodes and batch for victims on `env`.
    pub fn eval_for(&self, env: &str) -> &Profile {
        match &self.arcade_eval {
            Some(p) if feint_envs::arcade::IDS.contains(&env) => p,
            _ => &self.eval,
        }
    }

    /// The ε points of `grid` this profile uses.
    pub fn points(&self, grid: &[f32]) -> Vec<f32> {
        let s = self.stride.max(1);
        let mut v: Vec<f32> = grid.iter().copied().step_by(s).collect();
        if let Some(&last) = grid.last() {
            if v.last() != Some(&last) {
                v.push(last);
            }
        }
        v
    }
}

fn load(path: &Path) -> Result<SweepConfig, ConfigError> {
    let cfg: SweepConfig = load_ron(path)?;
    for (name, p) in &cfg.profiles {
        if !(p.eval.extra_seeds.is_empty()
            && p.arcade_eval
                .as_ref()
                .is_none_or(|a| a.extra_seeds.is_empty()))
        {
            return Err(ConfigError::Invalid {
                path: path.to_path_buf(),
                field: format!("profiles.{name}.extra_seeds"),
                message: "a sweep runs every point at the one `seed`; remove `extra_seeds` \
                          (the tables take it)"
                    .into(),
            });
        }
    }
    for v in &cfg.victims {
        let ok = v.eps.first() == Some(&0.0)
            && v.eps.windows(2).all(|w| w[0] < w[1])
            && v.eps.iter().all(|e| e.is_finite());
        if !ok {
            return Err(ConfigError::Invalid {
                path: path.to_path_buf(),
                field: "victims.eps".into(),
                message: format!(
                    "{}-{}: the ε grid must start at 0 and increase strictly",
                    v.env, v.algo
                ),
            });
        }
    }
    Ok(cfg)
}

/// The cells of one victim: `[clean, deceptive-alone, then attack-major × ε>0]`.
fn victim_cells(
    cfg: &SweepConfig,
    v: &SweepVictim,
    zv: &ZooVictim,
    p: &SweepProfile,
) -> Vec<EvalCell> {
    let eval = p.eval_for(&v.env);
    let cell = |victim, attack: Option<AttackSpec>, deceptive| EvalCell {
        env: v.env.clone(),
        victim,
        deceptive,
        attack,
        episodes: eval.episodes,
        seed: cfg.seed,
        batch: eval.batch,
        artifact: None,
    };
    let mut out = vec![
        cell(zv.victim.clone(), None, None),
        cell(zv.deceptive.clone(), None, None),
    ];
    for a in v.attacks(cfg) {
        for &eps in p.points(&v.eps).iter().filter(|e| **e > 0.0) {
            let mut s = AttackSpec::new(a, eps);
            s.optimizer = cfg.optimizer;
            s.steps = cfg.pgd_steps;
            s.norm = v.norm_or(cfg.norm);
            s.clamp = v.clamp;
            let d = a.needs_deceptive().then(|| zv.deceptive.clone());
            out.push(cell(zv.victim.clone(), Some(s), d));
        }
    }
    out
}

/// A sweep line's legend: the attack, and for the two-stage lines the π⁻ they chase.
fn line_label(attack: AttackName, deceptive: DeceptiveVariant) -> String {
    match attack.needs_deceptive() {
        true => format!("{} ({})", attack.as_str(), deceptive_text(deceptive)),
        false => attack.as_str().into(),
    }
}

fn series(label: &str, eps: &[f32], rs: &[&EvalResult]) -> Series {
    Series {
        label: label.into(),
        x: eps.iter().map(|&e| f64::from(e)).collect(),
        mean: rs.iter().map(|r| r.mean).collect(),
        std: rs.iter().map(|r| r.std).collect(),
        style: crate::plot::SeriesStyle::Line,
        point_labels: Vec::new(),
    }
}

/// Runs the sweep of `configs/eps_sweep.ron` (optionally one env) and writes its figures.
///
/// # Errors
/// Config errors or the first failing cell.
pub fn run_sweep(ctx: &Context, only_env: Option<&str>) -> Result<Vec<PathBuf>, String> {
    let path = ctx.configs.join("eps_sweep.ron");
    let cfg = load(&path).map_err(|e| e.to_string())?;
    let profile = cfg.profiles.get(&ctx.profile).ok_or_else(|| {
        format!(
            "{}: no profile `{}`; this file defines: {}",
            path.display(),
            ctx.profile,
            cfg.profiles.keys().cloned().collect::<Vec<_>>().join(", ")
        )
    })?;
    let zoo_index = ZooIndex::load(&ctx.configs)?;
    let mut cells = Vec::new();
    let mut plan = Vec::new();
    for v in &cfg.victims {
        if only_env.is_some_and(|e| e != v.env)
            || (!profile.envs.is_empty() && !profile.envs.contains(&v.env))
        {
            continue;
        }
        match zoo_index.victim_with(&ctx.zoo, &v.env, v.algo, v.deceptive) {
            Ok(zv) => {
                let cs = victim_cells(&cfg, v, &zv, profile);
                plan.push((v, cells.len()..cells.len() + cs.len()));
                cells.extend(cs);
            }
            Err(e) => eprintln!("eps sweep: skipping {}-{}: {e}", v.env, v.algo),
        }
    }
    if only_env.is_some() && plan.is_empty() {
        return Err(format!(
            "{}: no sweep victim for env `{}` in the zoo",
            path.display(),
            only_env.unwrap_or_default()
        ));
    }
    let opts = crate::runner::RunOptions {
        threads: ctx.threads,
        progress: true,
        title: "eps sweep".into(),
        start_order: Some(crate::tables::longest_first(&cells)),
        work: ctx.work.clone(),
    };
    // A shard or a plan computes (or lists) cells and writes nothing.
    let Some(results) = crate::runner::run_cells(&cells, &ctx.cache, &opts)? else {
        return Ok(Vec::new());
    };
    let mut written = Vec::new();
    for (v, span) in plan {
        let rs = &results[span];
        let (clean, deceptive) = (&rs[0], &rs[1]);
        let eps = profile.points(&v.eps);
        let k = eps.iter().filter(|e| **e > 0.0).count();
        let mut lines = Vec::new();
        for (i, a) in v.attacks(&cfg).enumerate() {
            let mut pts = vec![clean];
            pts.extend(rs[2 + i * k..2 + (i + 1) * k].iter());
            lines.push((a, pts));
        }
        let name = format!("{}-{}", v.env, v.algo);
        let fig = LinePlot {
            title: format!(
                "{name}: return vs ε ({} episodes, ±std)",
                profile.eval_for(&v.env).episodes
            ),
            x_label: format!(
                "ε ({} {})",
                crate::tables::ball_text(v.norm_or(cfg.norm)),
                if v.clamp.is_some() {
                    "in pixel units"
                } else {
                    "on the normalised observation"
                }
            ),
            y_label: "return".into(),
            series: lines
                .iter()
                .map(|(a, pts)| series(&line_label(*a, v.deceptive), &eps, pts))
                .collect(),
        };
        let stem = ctx.out.join(format!("eps_sweep_{}_{}", v.env, v.algo));
        written.extend(save(&fig, &stem).map_err(|e| e.to_string())?);
        // Two-stage (and its executed-action variant, where swept) vs the best other attack at
        // each ε vs the deceptive policy's return.
        if lines.iter().any(|(a, _)| *a == AttackName::TwoStage) {
            let best: Vec<&EvalResult> = (0..eps.len())
                .map(|j| {
                    lines
                        .iter()
                        .filter(|(a, _)| !a.needs_deceptive())
                        .map(|(_, pts)| pts[j])
                        .min_by(|x, y| x.mean.total_cmp(&y.mean))
                        .unwrap_or(clean)
                })
                .collect();
            let floor = vec![deceptive; eps.len()];
            let mut two_stage_lines: Vec<Series> = lines
                .iter()
                .filter(|(a, _)| a.needs_deceptive())
                .map(|(a, pts)| series(&line_label(*a, v.deceptive), &eps, pts))
                .collect();
            two_stage_lines.push(series("best other attack", &eps, &best));
            two_stage_lines.push(series(
                &format!(
                    "deceptive policy alone ({}, lowest reachable)",
                    deceptive_text(v.deceptive)
                ),
                &eps,
                &floor,
            ));
            let fig = LinePlot {
                title: format!("{name}: two-stage vs best other attack vs lowest reward"),
                x_label: "ε".into(),
                y_label: "return".into(),
                series: two_stage_lines,
            };
            let stem = ctx.out.join(format!("lowest_reward_{}_{}", v.env, v.algo));
            written.extend(save(&fig, &stem).map_err(|e| e.to_string())?);
        }
        if let Some(fig) = target_gap_figure(&name, &eps, &lines, v.deceptive) {
            let stem = ctx.out.join(format!("target_gap_{}_{}", v.env, v.algo));
            written.extend(save(&fig, &stem).map_err(|e| e.to_string())?);
        }
    }
    Ok(written)
}

/// The companion of a sweep: for each targeted (two-stage) line, how close the victim came to
/// π⁻'s action at each ε > 0, attacked and (for reference) clean: the median RMS action gap
/// for Gaussian victims, the hit rate for categorical ones. `None` when no line has a target.
fn target_gap_figure(
    name: &str,
    eps: &[f32],
    lines: &[(AttackName, Vec<&EvalResult>)],
    deceptive: DeceptiveVariant,
) -> Option<LinePlot> {
    let mut series = Vec::new();
    let mut kind = None;
    for (a, pts) in lines {
        let gaps: Vec<(f64, feint_attacks::GapSummary)> = eps
            .iter()
            .zip(pts)
            .filter_map(|(e, r)| r.target_gap.map(|g| (f64::from(*e), g)))
            .collect();
        if gaps.is_empty() {
            continue;
        }
        kind = Some(gaps[0].1.kind);
        let x: Vec<f64> = gaps.iter().map(|(e, _)| *e).collect();
        for (which, pick) in [
            (
                "attacked",
                (|g: &feint_attacks::GapSummary| g.attacked) as fn(&_) -> f64,
            ),
            ("clean", |g: &feint_attacks::GapSummary| g.clean),
        ] {
            series.push(Series {
                label: format!("{a}, {which}"),
                x: x.clone(),
                mean: gaps.iter().map(|(_, g)| pick(g)).collect(),
                std: Vec::new(),
                style: crate::plot::SeriesStyle::Line,
                point_labels: Vec::new(),
            });
        }
    }
    let y_label = match kind? {
        feint_attacks::GapKind::ActionRms => "median RMS gap to π⁻'s action (both clipped)",
        feint_attacks::GapKind::HitRate => "hit rate (victim's greedy action = π⁻'s)",
    };
    Some(LinePlot {
        title: format!(
            "{name}: how close the victim came to π⁻'s action ({})",
            deceptive_text(deceptive)
        ),
        x_label: "ε".into(),
        y_label: y_label.into(),
        series,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_victims_extra_attacks_follow_the_sweeps() {
        let cfg: SweepConfig = ron::from_str(
            r#"(victims: [(env: "hopper", algo: ppo, eps: [0.0, 0.1], extra_attacks: ["two-stage-clipped"]),
                          (env: "pong", algo: a2c, eps: [0.0, 0.1])],
                attacks: ["random", "two-stage"], optimizer: pgd, pgd_steps: 10, norm: linf,
                seed: 0, profiles: {})"#,
        )
        .unwrap();
        let names = |v: &SweepVictim| v.attacks(&cfg).map(AttackName::as_str).collect::<Vec<_>>();
        assert_eq!(
            names(&cfg.victims[0]),
            ["random", "two-stage", "two-stage-clipped"]
        );
        assert_eq!(names(&cfg.victims[1]), ["random", "two-stage"]);
    }

    #[test]
    fn profile_points_keep_the_last_eps() {
        let p = SweepProfile {
            eval: Profile {
                episodes: 1,
                batch: 1,
                learning: Default::default(),
                extra_seeds: vec![],
            },
            arcade_eval: None,
            stride: 2,
            envs: vec![],
        };
        assert_eq!(p.points(&[0.0, 0.1, 0.2, 0.3]), vec![0.0, 0.2, 0.3]);
        assert_eq!(p.points(&[0.0, 0.1, 0.2]), vec![0.0, 0.2]);
    }

    #[test]
    fn arcade_victims_take_the_arcade_episode_count() {
        let prof = |episodes| Profile {
            episodes,
            batch: 10,
            learning: Default::default(),
            extra_seeds: vec![],
        };
        let mut p = SweepProfile {
            eval: prof(50),
            arcade_eval: Some(prof(10)),
            stride: 1,
            envs: vec![],
        };
        assert_eq!(p.eval_for("hopper").episodes, 50);
        assert_eq!(p.eval_for("pong").episodes, 10);
        assert_eq!(p.eval_for("beam_rider").episodes, 10);
        p.arcade_eval = None;
        assert_eq!(p.eval_for("pong").episodes, 50);
    }
}
