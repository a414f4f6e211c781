//! Clean-vs-attacked filmstrips: one seeded episode of a zoo victim without noise (top row)
//! and the same episode seed under an attack (bottom row), a frame every `every` steps.
//! Config: `experiments/configs/filmstrips.ron`; output `figures/filmstrip_<env>_<algo>.png`.

use crate::config::load_ron;
use crate::tables::{Context, ZooIndex};
use feint_agents::{Algo, Policy};
use feint_attacks::{build_trained, evaluate_observed, Adversary, AttackSpec, NoAttack, Training};
use feint_envs::RgbFrame;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// One filmstrip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Strip {
    /// Env id.
    pub env: String,
    /// Victim algorithm.
    pub algo: Algo,
    /// The attack of the bottom row.
    pub attack: AttackSpec,
    /// Frames per row.
    pub frames: usize,
    /// Steps between frames.
    pub every: usize,
}

/// `filmstrips.ron`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilmstripConfig {
    /// Episode seed (both rows use episode 0 of it).
    pub seed: u64,
    /// The strips.
    pub strips: Vec<Strip>,
}

/// Frames `0, every, 2·every, …` (at most `frames`) of episode 0 under `adversary`, plus the
/// episode's return.
fn episode_frames(
    env_id: &str,
    victim: &dyn Policy,
    adversary: &mut dyn Adversary,
    seed: u64,
    frames: usize,
    every: usize,
) -> Result<(Vec<RgbFrame>, f64), String> {
    let mut env = feint_envs::make(env_id).map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    let stats = evaluate_observed(env.as_mut(), victim, adversary, 1, seed, &mut |rec, env| {
        if rec.t % every.max(1) == 0 && out.len() < frames {
            out.push(env.render());
        }
    })
    .map_err(|e| e.to_string())?;
    Ok((out, stats.mean_return()))
}

/// Writes every strip of `configs/filmstrips.ron` (only `env`'s, if given) whose victim is in
/// the zoo.
///
/// # Errors
/// Config, attack or I/O errors; an `env` no strip is for, naming the ones there are.
pub fn run_filmstrips(ctx: &Context, env: Option<&str>) -> Result<Vec<PathBuf>, String> {
    let path = ctx.configs.join("filmstrips.ron");
    let cfg: FilmstripConfig = load_ron(&path).map_err(|e| e.to_string())?;
    if let Some(env) = env {
        if !cfg.strips.iter().any(|s| s.env == env) {
            let envs: Vec<&str> = cfg.strips.iter().map(|s| s.env.as_str()).collect();
            return Err(format!(
                "{}: no filmstrip for env `{env}`; strips: {}",
                path.display(),
                envs.join(", ")
            ));
        }
    }
    let zoo_index = ZooIndex::load(&ctx.configs)?;
    let mut written = Vec::new();
    for s in cfg.strips.iter().filter(|s| env.is_none_or(|e| s.env == e)) {
        let zv = match zoo_index.victim(&ctx.zoo, &s.env, s.algo) {
            Ok(z) => z,
            Err(e) => {
                eprintln!("filmstrips: skipping {}-{}: {e}", s.env, s.algo);
                continue;
            }
        };
        let victim: std::sync::Arc<dyn feint_agents::Policy> = zv.victim.load(&s.env)?.into();
        let deceptive = if s.attack.needs_deceptive() {
            Some(zv.deceptive.load(&s.env)?)
        } else {
            None
        };
        let training = Training {
            env_id: &s.env,
            seed: crate::cells::attack_training_seed(cfg.seed),
            progress: false,
        };
        let mut attack =
            build_trained(&s.attack, &victim, deceptive, training).map_err(|e| e.to_string())?;
        let (clean, r0) = episode_frames(
            &s.env,
            victim.as_ref(),
            &mut NoAttack::new(),
            cfg.seed,
            s.frames,
            s.every,
        )?;
        let (attacked, r1) = episode_frames(
            &s.env,
            victim.as_ref(),
            attack.as_mut(),
            cfg.seed,
            s.frames,
            s.every,
        )?;
        let grey = [128, 128, 128];
        let img = RgbFrame::vstack(
            &[
                RgbFrame::hstack(&clean, 2, grey),
                RgbFrame::hstack(&attacked, 2, grey),
            ],
            6,
            [255, 255, 255],
        );
        let p = ctx.out.join(format!("filmstrip_{}_{}.png", s.env, s.algo));
        img.save_png(&p).map_err(|e| e.to_string())?;
        eprintln!(
            "filmstrip {}-{}: clean return {r0:.1} (top), {} at ε={} return {r1:.1} (bottom)",
            s.env,
            s.algo,
            s.attack.label(),
            s.attack.eps
        );
        written.push(p);
    }
    Ok(written)
}
