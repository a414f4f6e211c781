//! `check_env`: the invariants every env must keep, after Gymnasium's env checker.

use crate::{Action, Env, Space, Step};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

/// A broken env invariant.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("env `{env}` fails check `{check}`: {detail}")]
pub struct CheckError {
    /// The env id.
    pub env: String,
    /// The invariant's name.
    pub check: &'static str,
    /// What was seen.
    pub detail: String,
}

/// Checks `env`'s invariants with seed `seed`, running up to `steps` random steps:
/// well-formed spaces; reset and step observations finite and inside the observation space;
/// finite rewards; same seed and actions ⇒ bit-identical trajectory; no truncation on step 1;
/// bad actions are errors, not panics; a well-formed `render()` frame.
///
/// # Errors
/// The first [`CheckError`] found.
pub fn check_env(env: &mut dyn Env, seed: u64, steps: usize) -> Result<(), CheckError> {
    let id = env.id().to_string();
    let fail = |check: &'static str, detail: String| CheckError {
        env: id.clone(),
        check,
        detail,
    };

    // Spaces well formed.
    let obs_space = env.observation_space().clone();
    if obs_space.shape.iter().product::<usize>() != obs_space.len() || obs_space.is_empty() {
        return Err(fail(
            "observation-space-shape",
            format!("{:?}", obs_space.shape),
        ));
    }
    if obs_space
        .low
        .iter()
        .zip(&obs_space.high)
        .any(|(l, h)| l > h)
    {
        return Err(fail("observation-space-bounds", "some low > high".into()));
    }
    let act_space = env.action_space().clone();
    match &act_space {
        Space::Discrete(0) => return Err(fail("action-space", "Discrete(0)".into())),
        Space::Box(b) if !b.low.iter().chain(&b.high).all(|x| x.is_finite()) => {
            return Err(fail(
                "action-space",
                "continuous action bounds must be finite".into(),
            ))
        }
        _ => {}
    }

    // Two rollouts with the same seed and actions must match bit for bit.
    let rollout = |env: &mut dyn Env| -> Result<Vec<TraceStep>, CheckError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        let obs = env.reset(seed);
        if !obs_space.contains(&obs) {
            return Err(fail("reset-obs-in-space", format!("{obs:?}")));
        }
        let mut trace = vec![(bits(&obs), 0, false, false)];
        let mut first = true;
        for _ in 0..steps {
            let a = act_space.sample(&mut rng);
            let Step {
                obs,
                reward,
                terminated,
                truncated,
            } = env
                .step(&a)
                .map_err(|e| fail("valid-action-accepted", e.to_string()))?;
            if !obs_space.contains(&obs) {
                return Err(fail("step-obs-in-space", format!("{obs:?}")));
            }
            if !reward.is_finite() {
                return Err(fail("finite-reward", format!("{reward}")));
            }
            if first && truncated {
                return Err(fail("no-truncation-at-step-1", String::new()));
            }
            first = false;
            trace.push((bits(&obs), reward.to_bits(), terminated, truncated));
            if terminated || truncated {
                env.reset(seed.wrapping_add(trace.len() as u64));
            }
        }
        Ok(trace)
    };
    let a = rollout(env)?;
    let b = rollout(env)?;
    if a != b {
        let at = a.iter().zip(&b).position(|(x, y)| x != y).unwrap_or(0);
        return Err(fail(
            "determinism",
            format!("trajectories differ at step {at}"),
        ));
    }

    // Bad actions are errors.
    env.reset(seed);
    let wrong_kind = match &act_space {
        Space::Discrete(_) => Action::Continuous(vec![0.0]),
        Space::Box(_) => Action::Discrete(0),
    };
    if env.step(&wrong_kind).is_ok() {
        return Err(fail(
            "bad-action-rejected",
            format!("{wrong_kind:?} accepted"),
        ));
    }
    if let Space::Box(b) = &act_space {
        env.reset(seed);
        if env
            .step(&Action::Continuous(vec![f32::NAN; b.len()]))
            .is_ok()
        {
            return Err(fail("nan-action-rejected", "NaN action accepted".into()));
        }
    }

    // Render.
    env.reset(seed);
    let frame = env.render();
    if frame.width == 0 || frame.height == 0 || frame.data.len() != frame.width * frame.height * 3 {
        return Err(fail(
            "render-frame",
            format!(
                "{}x{} with {} bytes",
                frame.width,
                frame.height,
                frame.data.len()
            ),
        ));
    }
    Ok(())
}

/// One step of a rollout, bit-exact: observation bits, reward bits, terminated, truncated.
type TraceStep = (Vec<u32>, u64, bool, bool);

fn bits(x: &[f32]) -> Vec<u32> {
    x.iter().map(|v| v.to_bits()).collect()
}
