//! Locomotion analogues of Gymnasium's MuJoCo v5 Hopper, Walker2d and HalfCheetah (planar, on
//! rapier2d) and Ant (on rapier3d), with v5's observations, rewards, health rules and reset
//! noise; [`make`] wraps each in `TimeLimit(1000)` and `OrderEnforcing`.
//!
//! | id | obs | act (gear) | reward | terminates | physics dt × frame skip |
//! |---|---|---|---|---|---|
//! | `hopper` | 11 | 3 (200) | v + 1·healthy − 1e-3·Σa² | [`hopper_healthy`] fails | 0.002 × 4 |
//! | `walker2d` | 17 | 6 (100) | v + 1·healthy − 1e-3·Σa² | [`walker_healthy`] fails | 0.002 × 4 |
//! | `halfcheetah` | 17 | 6 (120,90,60,120,60,30) | v − 0.1·Σa² | never | 0.01 × 5 |
//! | `ant` | 27 | 8 (150) | v + 1·healthy − 0.5·Σa² | [`ant_healthy`] fails | 0.01 × 5 (rapier 0.025 × 2) |
//!
//! `v` is the torso-origin x displacement over the env step ÷ dt (not the COM velocity);
//! the control cost uses the raw action, while the physics gets `clip(a, −1, 1)`: finite
//! out-of-range actions are clipped, NaN/inf actions are [`crate::EnvError::NonFiniteAction`].
//! The healthy reward is 0 on the step that becomes unhealthy (v5). [`StepInfo`] (from
//! [`PlanarEnv::info`] / [`AntEnv::info`]) carries the terms; the reward is their sum.
//!
//! **Observations** (x, and Ant's y, left out): planar `[z, rooty, joint angles…, vx, vz,
//! rooty rate, joint rates…]` with joints in actuator order; Hopper/Walker2d clip the
//! velocities to ±10 (health uses raw values); HalfCheetah's z is the offset from 0.7. Ant:
//! `[z, quaternion (w,x,y,z), hip_1, ankle_1, …, hip_4, ankle_4, linear velocity (world),
//! angular velocity (body frame), 8 joint rates]`, no contact forces (so no contact cost).
//! **Reset noise** from the seed (ChaCha8): Hopper/Walker2d qpos0 + U(±0.005), qvel U(±0.005);
//! HalfCheetah/Ant qpos0 + U(±0.1), qvel 0.1·N(0,1).
//!
//! **Bodies** (Gymnasium 1.4 compiled models; world (x, z) at qpos0; capsule ends, radius,
//! mass kg, COM, I_yy kg m² about the COM — set explicitly, colliders have density 0):
//! - Hopper: torso (0,1.05)→(0,1.45) r 0.05, 3.6652, (0,1.25), 0.06925; thigh (0,1.05)→(0,0.60)
//!   r 0.05, 4.0579, (0,0.825), 0.09330; leg (0,0.60)→(0,0.10) r 0.04, 2.7814, (0,0.35), 0.07230;
//!   foot (−0.13,0.10)→(0.26,0.10) r 0.06, 5.3156, (0.065,0.10), 0.10352. Joints thigh/leg
//!   [−2.618, 0], foot [−0.785, 0.785], damping 1, armature 1. Friction: body 1.0, foot 2.0.
//! - Walker2d: torso/thigh/leg as Hopper; feet (0,0.10)→(0.20,0.10) r 0.06, 3.1667,
//!   (0.10,0.10), 0.024; left leg a copy. Damping 0.1, armature 0.01; friction 0.9, feet 1.9.
//! - HalfCheetah (total 14 kg, r 0.046): torso body (−0.5,0.7)→(0.5,0.7) + head
//!   (0.485,0.703)→(0.715,0.897), 6.2502, COM (0.1524,0.7254), 0.89712; bthigh 1.5435 /
//!   bshin 1.5874 / bfoot 1.0954 / fthigh 1.4381 / fshin 1.2008 / ffoot 0.8845 kg with the
//!   reference's anchors, ends, COMs and inertias (see `planar.rs`); ranges [−0.52,1.05],
//!   [−0.785,0.785], [−0.4,0.785], [−1,0.7], [−1.2,0.87], [−0.5,0.5]; damping 6/4.5/3/4.5/3/1.5,
//!   stiffness 240/180/120/180/120/60 (rest 0), armature 0.1; friction 0.4.
//! - Ant (density 5, total 0.9109 kg): torso sphere r 0.25 at z 0.75 (0.32725 kg) with the four
//!   upper legs welded on (0.03916 kg each, one rapier body); aux_i (0.03916 kg; hip, hinge z,
//!   ±0.524) and foot (0.06759 kg; ankle, hinges (∓1,1,0)/√2, ranges [0.524,1.222] legs 1/4,
//!   [−1.222,−0.524] legs 2/3), capsules r 0.08; damping 1, armature 1, gear 150, friction 1.0.
//!   Action order hip_4, ankle_4, hip_1, … as MuJoCo.
//!
//! **How it is simulated.** Planar robots: impulse revolute joints with limits; joint damping
//! and HalfCheetah's springs as rapier force-based motors (solved implicitly); actuator torques
//! as equal and opposite torques on child and parent, reset every env step. Ant: one rapier
//! multibody (reduced coordinates, the torso its free root) with revolute multibody joints,
//! joint damping and armature as rapier's per-DoF multibody damping/armature (as MuJoCo), and
//! the actuator torque as an equal and opposite torque pair on child and parent about the
//! current joint axis, set every rapier step — through the multibody Jacobian exactly a
//! generalised force on that DoF. (A force-based velocity motor with a far target was not
//! used: rapier clamps a motor's target velocity so as not to cross the joint limit, so at a
//! limit the "actuator" would brake in both directions instead of pushing one way.) Only
//! robot–floor contacts (Hopper's rare self-contacts are dropped too); pair friction is the
//! max, as MuJoCo. `enhanced-determinism` makes runs bitwise repeatable; each reset rebuilds
//! the world. `state()` / `set_state()` ([`PlanarEnv::state`], [`AntEnv::state`]) read and
//! write the exact rapier body (Ant: multibody) state; a restore rebuilds the world as a reset
//! does, without the contact caches rapier carries between steps, while `clone()` keeps them. A fingerprint of one random rollout per env is pinned in the cross-crate tests,
//! so no build setting, dependency bump or refactor changes the physics unnoticed.
//!
//! **Deviations, and why.**
//! - Planar armature (joint-space rotor inertia in MuJoCo) has no maximal-coordinate
//!   equivalent: it is added about the hinge axis to the inertia of *both* bodies a joint
//!   connects, which keeps internal torques momentum-free. (The Ant's is exact, in joint space.)
//! - Ant time stepping: 2 rapier steps of 0.025 s with 1 solver iteration per env step instead
//!   of MuJoCo's 5 × 0.01 s RK4, for speed (see `spatial.rs` for the measured trade-off; the
//!   multibody's per-iteration mass-matrix factorisation dominates). Ant joint limits are soft
//!   (8.4 Hz, damping ratio 1, from MuJoCo's solref 0.02): rapier's rigid default kicks the
//!   ankles, which start outside their limits as in MuJoCo, in at ~50 rad/s and then the
//!   multibody drifts (COM moved 9 m in 20 s in zero gravity).
//! - **Known defect (Ant):** while a joint is pressed into its limit by a large torque,
//!   rapier's soft multibody limit leaves a residual joint rate (≈0.8 rad/s at 150 N m) that
//!   the position does not follow, and total momentum is not conserved (it grows to ~O(1)
//!   kg m/s over 10 s of zero-gravity bang-bang). Inside the limits momentum is conserved to
//!   < 1e-3 (tested). On the floor the Ant stays finite and sane (see the tests).
//! - MuJoCo's soft contacts (solref/solimp) and RK4 are not reproduced: rapier's defaults are
//!   used (limits too, except the Ant's). The Ant's reset quaternion is normalised immediately (Gymnasium shows
//!   the non-unit noisy one in the first observation). One measured consequence: a Walker2d
//!   given zero actions falls after 77.2 steps on average (seeds 0–9) against Gymnasium's
//!   115.8 ± 16.8; the hip and knee start at their 0 limit, which rapier holds rigidly.
//! - The Ant's 27-dim observation and reward follow the project spec (v4-style, no contact
//!   forces or contact cost), not v5's 105-dim default.

mod common;
mod planar;
mod spatial;

pub use common::{
    ant_healthy, cheetah_healthy, hopper_healthy, walker_healthy, RewardWeights, StepInfo,
};
pub use planar::PlanarEnv;
pub use spatial::{AntEnv, ANT_WEIGHTS};

use crate::wrappers::{OrderEnforcing, TimeLimit};
use crate::{Action, Env, RgbFrame};

/// Env ids this module provides.
pub const IDS: &[&str] = &["hopper", "walker2d", "halfcheetah", "ant"];

/// Variants of the envs in [`IDS`] with the same observations, actions and dynamics, as
/// `(variant, base)`: `-noterm` is Gymnasium's `terminate_when_unhealthy=False`. A policy
/// trained on a variant can act on its base env (used to train deceptive policies that are
/// not rewarded for ending the episode, see `experiments/FINDINGS.md`).
pub const VARIANTS: &[(&str, &str)] =
    &[("hopper-noterm", "hopper"), ("walker2d-noterm", "walker2d")];

/// Episode length cap (Gymnasium's `max_episode_steps`), applied by [`make`].
pub const MAX_EPISODE_STEPS: usize = 1000;

/// Builds locomotion env `id` with its wrappers (`TimeLimit(1000)` inside `OrderEnforcing`),
/// or `None` if `id` is not one of [`IDS`].
pub fn make(id: &str) -> Option<Box<dyn Env>> {
    fn wrap<E: Env + 'static>(e: E) -> Box<dyn Env> {
        Box::new(OrderEnforcing::new(TimeLimit::new(e, MAX_EPISODE_STEPS)))
    }
    match id {
        "hopper" => Some(wrap(PlanarEnv::hopper())),
        "walker2d" => Some(wrap(PlanarEnv::walker2d())),
        "halfcheetah" => Some(wrap(PlanarEnv::halfcheetah())),
        "ant" => Some(wrap(AntEnv::new())),
        "hopper-noterm" => Some(wrap(PlanarEnv::hopper_no_termination())),
        "walker2d-noterm" => Some(wrap(PlanarEnv::walker2d_no_termination())),
        _ => None,
    }
}

/// Rolls `env` out from `reset(seed)` under `policy` (observation → action) for at most
/// `max_steps` steps or until the episode ends, and returns every `every_k`-th frame (the
/// first frame always included) side by side, 2 px apart: a filmstrip (save it with
/// [`RgbFrame::save_png`]).
///
/// # Panics
/// If `every_k == 0`, or if the policy returns an action the env rejects (programmer error).
pub fn filmstrip(
    env: &mut dyn Env,
    seed: u64,
    mut policy: impl FnMut(&[f32]) -> Action,
    max_steps: usize,
    every_k: usize,
) -> RgbFrame {
    assert!(every_k > 0, "filmstrip: every_k must be > 0");
    let mut obs = env.reset(seed);
    let mut frames = vec![env.render()];
    for t in 1..=max_steps {
        let step = env
            .step(&policy(&obs))
            .unwrap_or_else(|e| panic!("filmstrip: {e}"));
        let done = step.done();
        obs = step.obs;
        if t % every_k == 0 {
            frames.push(env.render());
        }
        if done {
            break;
        }
    }
    RgbFrame::hstack(&frames, 2, [255, 255, 255])
}

#[cfg(test)]
mod state_tests {
    use super::*;
    use crate::{EnvError, Step};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// `state` / `set_state` of one env type, for the shared checks below.
    struct StateApi<E> {
        state: fn(&E) -> Vec<f64>,
        set: fn(&mut E, &[f64]) -> Result<Vec<f32>, EnvError>,
        /// An element of the torso's rotation near 1 (planar cos, Ant's quaternion w).
        rotation_index: usize,
        /// Whether the state ends with the unwrapped `rooty` (planar robots).
        ends_with_rooty: bool,
    }

    /// `steps` steps of seeded random actions (some outside [−1, 1]).
    fn run(env: &mut dyn Env, seed: u64, steps: usize) -> Vec<Step> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let space = env.action_space().clone();
        (0..steps)
            .map(|_| {
                let Action::Continuous(a) = space.sample(&mut rng) else {
                    unreachable!("locomotion actions are boxes")
                };
                let a = Action::Continuous(a.iter().map(|x| 1.5 * x).collect());
                env.step(&a).unwrap()
            })
            .collect()
    }

    /// Largest observation difference between two step sequences, after 1 step and after all.
    fn max_obs_gap(a: &[Step], b: &[Step]) -> (f32, f32) {
        let gap = |x: &Step, y: &Step| {
            x.obs
                .iter()
                .zip(&y.obs)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0, f32::max)
        };
        let all = a.iter().zip(b).map(|(x, y)| gap(x, y)).fold(0.0, f32::max);
        (gap(&a[0], &b[0]), all)
    }

    /// Returns the largest observation gaps (after 1 and 20 steps) of a continuation from a
    /// state restored after `warmup` steps, having checked everything that is exact.
    fn check<E: Env + Clone>(mut a: E, mut b: E, api: StateApi<E>, warmup: usize) -> (f32, f32) {
        let id = a.id().to_string();
        // From a fresh reset: the restored copy continues bit for bit.
        let obs = a.reset(5);
        let s0 = (api.state)(&a);
        b.reset(99);
        assert_eq!((api.set)(&mut b, &s0).unwrap(), obs, "{id}");
        assert_eq!((api.state)(&b), s0, "{id}: set_state(state()) round-trips");
        assert_eq!(run(&mut a, 1, 60), run(&mut b, 1, 60), "{id}");
        // Mid-episode: the state round-trips bit for bit and a clone continues bit for bit; a
        // restored copy loses rapier's contact caches, so it continues only close by.
        a.reset(6);
        run(&mut a, 2, warmup);
        let s = (api.state)(&a);
        (api.set)(&mut b, &s).unwrap();
        assert_eq!((api.state)(&b), s, "{id}");
        let mut fork = a.clone();
        let original = run(&mut a, 3, 20);
        assert_eq!(
            run(&mut fork, 3, 20),
            original,
            "{id}: a clone continues bit for bit"
        );
        let gap = max_obs_gap(&original, &run(&mut b, 3, 20));
        // Bad states are errors naming the problem, and leave the env as it was.
        let before = (api.state)(&b);
        let e = (api.set)(&mut b, &s[1..]).unwrap_err().to_string();
        assert!(e.contains(&format!("got {}", s.len() - 1)), "{e}");
        let mut bad = s.clone();
        bad[4] = f64::NAN;
        let e = (api.set)(&mut b, &bad).unwrap_err().to_string();
        assert!(e.contains("element 4 is NaN"), "{e}");
        let mut bad = s.clone();
        bad[api.rotation_index] *= 2.0;
        let e = (api.set)(&mut b, &bad).unwrap_err().to_string();
        assert!(e.contains("unit length"), "{e}");
        if api.ends_with_rooty {
            let k = s.len() - 1;
            let mut bad = s.clone();
            bad[k] += 0.5;
            let e = (api.set)(&mut b, &bad).unwrap_err().to_string();
            assert!(e.contains("up to whole turns"), "{e}");
            // Whole turns are fine: the unwrapped angle is the env's to keep.
            bad[k] = s[k] + std::f64::consts::TAU;
            (api.set)(&mut b, &bad).unwrap();
            assert_eq!((api.state)(&b)[k], s[k] + std::f64::consts::TAU);
            (api.set)(&mut b, &before).unwrap();
        }
        assert_eq!((api.state)(&b), before, "{id}");
        gap
    }

    #[test]
    fn planar_state_round_trips_and_replays() {
        let api = || StateApi {
            state: PlanarEnv::state,
            set: PlanarEnv::set_state,
            rotation_index: 2,
            ends_with_rooty: true,
        };
        for (a, b) in [
            (PlanarEnv::hopper(), PlanarEnv::hopper()),
            (PlanarEnv::walker2d(), PlanarEnv::walker2d()),
            (PlanarEnv::halfcheetah(), PlanarEnv::halfcheetah()),
        ] {
            let id = a.id().to_string();
            let n = 7 * (1 + a.action_space().flat_dim()) + 1;
            assert_eq!(a.state().len(), n, "{id}");
            let (first, all) = check(a, b, api(), 150);
            eprintln!(
                "{id}: mid-episode restore, max obs gap {first:e} after 1 step, {all:e} after 20"
            );
            // Measured: Hopper 9.6e-4, Walker2d 0, HalfCheetah 1.7e-3 (see `set_state`).
            assert!(first < 1e-2, "{id}: {first}");
        }
    }

    #[test]
    fn ant_state_round_trips_and_replays() {
        let api = StateApi {
            state: AntEnv::state,
            set: AntEnv::set_state,
            rotation_index: 6,
            ends_with_rooty: false,
        };
        assert_eq!(AntEnv::new().state().len(), 29);
        let (first, all) = check(AntEnv::new(), AntEnv::new(), api, 150);
        eprintln!("ant: mid-episode restore, max obs gap {first:e} after 1 step, {all:e} after 20");
        // Measured: 6.9e-3 (see `AntEnv::set_state`).
        assert!(first < 1e-2, "ant: {first}");
    }
}

/// Diagnostics for tuning and for the issue report (run with
/// `cargo test --release -p feint-envs locomotion::diagnostics -- --ignored --nocapture`).
#[cfg(test)]
mod diagnostics {
    use super::*;
    use crate::Space;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use std::time::Instant;

    /// This thread's CPU time (s) from `/proc/thread-self/stat` (utime + stime, in clock ticks
    /// of 10 ms): on a loaded machine, wall-clock steps/s understate the env's own speed.
    fn thread_cpu_secs() -> f64 {
        let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap_or_default();
        let after = stat.rsplit(')').next().unwrap_or("");
        let f: Vec<&str> = after.split_whitespace().collect();
        let tick = |i: usize| f.get(i).and_then(|s| s.parse::<f64>().ok()).unwrap_or(0.0);
        (tick(11) + tick(12)) / 100.0
    }

    /// `(mean, std)` of the return and the mean length of `episodes` seeded episodes.
    fn episodes(id: &str, episodes: u64, zero: bool) -> (f64, f64, f64) {
        let mut env = make(id).unwrap();
        let space = env.action_space().clone();
        let n = space.flat_dim();
        let (mut rets, mut lens) = (Vec::new(), Vec::new());
        for s in 0..episodes {
            let mut rng = ChaCha8Rng::seed_from_u64(s);
            env.reset(s);
            let (mut ret, mut len) = (0.0, 0);
            loop {
                let a = if zero {
                    Action::Continuous(vec![0.0; n])
                } else {
                    space.sample(&mut rng)
                };
                let st = env.step(&a).unwrap();
                ret += st.reward;
                len += 1;
                if st.done() {
                    break;
                }
            }
            rets.push(ret);
            lens.push(len as f64);
        }
        let m = rets.iter().sum::<f64>() / rets.len() as f64;
        let sd = (rets.iter().map(|r| (r - m).powi(2)).sum::<f64>() / rets.len() as f64).sqrt();
        (m, sd, lens.iter().sum::<f64>() / lens.len() as f64)
    }

    #[test]
    fn noterm_variants_match_their_base_until_it_terminates_then_run_to_the_limit() {
        for &(variant, base) in VARIANTS {
            assert_eq!(crate::base_env(variant), base);
            let (mut v, mut b) = (make(variant).unwrap(), make(base).unwrap());
            assert_eq!(v.id(), variant);
            assert_eq!(v.observation_space(), b.observation_space());
            assert_eq!(v.action_space(), b.action_space());
            assert_eq!(v.reset(3), b.reset(3));
            // Full torque one way topples both quickly.
            let dim = match v.action_space() {
                Space::Box(b) => b.len(),
                other => panic!("{variant}: {other:?}"),
            };
            let a = Action::Continuous(vec![1.0; dim]);
            let mut steps = 0;
            loop {
                let (sv, sb) = (v.step(&a).unwrap(), b.step(&a).unwrap());
                steps += 1;
                assert_eq!(sv.obs, sb.obs, "{variant} step {steps}");
                assert_eq!(sv.reward, sb.reward, "{variant} step {steps}");
                assert!(!sv.terminated, "{variant} terminated at step {steps}");
                if sb.terminated {
                    break;
                }
                assert!(steps < 1000, "{base} never fell under full torque");
            }
            assert!(steps < 200, "{base} took {steps} steps to fall");
            let mut len = steps;
            loop {
                let sv = v.step(&a).unwrap();
                len += 1;
                assert!(sv.obs.iter().all(|x| x.is_finite()));
                assert!(!sv.terminated);
                if sv.truncated {
                    break;
                }
            }
            assert_eq!(len, MAX_EPISODE_STEPS, "{variant}");
        }
    }

    #[test]
    #[ignore = "diagnostics, not a test"]
    fn report() {
        let only = std::env::var("LOCO").ok();
        for id in IDS {
            if only.as_deref().is_some_and(|o| o != *id) {
                continue;
            }
            let mut env = make(id).unwrap();
            let space: Space = env.action_space().clone();
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            env.reset(0);
            let (t0, c0) = (Instant::now(), thread_cpu_secs());
            let mut steps = 0u64;
            let mut ep = 0;
            while t0.elapsed().as_secs_f64() < 3.0 {
                let st = env.step(&space.sample(&mut rng)).unwrap();
                steps += 1;
                if st.done() {
                    ep += 1;
                    env.reset(ep);
                }
            }
            let (wall, cpu) = (t0.elapsed().as_secs_f64(), thread_cpu_secs() - c0);
            let (rm, rs, rl) = episodes(id, 10, false);
            let (zm, zs, zl) = episodes(id, 10, true);
            println!(
                "{id}: wall {:.0} steps/s, cpu {:.0} steps/s | random return {rm:.1} ± {rs:.1} \
                 len {rl:.1} | zero return {zm:.1} ± {zs:.1} len {zl:.1}",
                steps as f64 / wall,
                steps as f64 / cpu.max(1e-9),
            );
        }
    }
}
