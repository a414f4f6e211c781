//! Locomotion analogues of Gymnasium's MuJoCo v5 Hopper, Walker2d and HalfCheetah (planar, on
//! rapier2d) and Ant (on rapier3d), with v5's observations, rewards, health rules and reset
//! noise; [`make`] wraps each in `TimeLimit(1000)` and `OrderEnforcing`.
//!
//! | id | obs | act (gear) | reward | terminates | physics dt × frame skip |
//! |---|---|---|---|---|---|
//! | `hopper` | 11 | 3 (200) | v + 1·healthy − 1e-3·Σa² | [`hopper_healthy`] fails | 0.002 × 4 |
//! | `walker2d` | 17 | 6 (100) | v + 1·healthy − 1e-3·Σa² | [`walker_healthy`] fails | 0.002 × 4 |
//! | `halfcheetah` | 17 | 6 (120,90,60,120,60,30) | v − 0.1·Σa² | never | 0.01 × 5 |
//! | `ant` | 27 | 8 (150) | v + 1·healthy − 0.5·Σa² | [`ant_healthy`] fails | 0.01 × 5 (rapier 0.0025 × 20) |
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
//! - Ant (density 5, total 0.9109 kg): torso sphere r 0.25 at z 0.75 with the four upper legs
//!   welded on (one rapier body); aux (hip, hinge z, ±0.524) and foot (ankle, hinges
//!   (∓1,1,0)/√2, ranges [0.524,1.222] legs 1/4, [−1.222,−0.524] legs 2/3), capsules r 0.08;
//!   damping 1, armature 1, friction 1.0. Action order hip_4, ankle_4, hip_1, … as MuJoCo.
//!
//! **How it is simulated.** Impulse revolute joints with limits (measured faster than multibody
//! joints); joint damping and HalfCheetah's springs as rapier force-based motors (solved
//! implicitly); actuator torques as equal and opposite torques on child and parent, reset
//! every env step (every rapier step for the Ant, whose axes move). Only robot–floor contacts
//! (Hopper's rare self-contacts are dropped too); pair friction is the max, as MuJoCo.
//! `enhanced-determinism` makes runs bitwise repeatable; each reset rebuilds the world.
//!
//! **Deviations, and why.**
//! - Armature (joint-space rotor inertia in MuJoCo) has no maximal-coordinate equivalent: it is
//!   added about the hinge axis to the inertia of *both* bodies a joint connects, which keeps
//!   internal torques momentum-free; MuJoCo's torso barely reacts to a hip torque, ours reacts
//!   more. Ant: the torso also gets the ankle rotors (a regularisation: its roll/pitch inertia
//!   is otherwise 100× below the limbs' and the impulse solver stops holding the limits).
//! - The Ant steps rapier at 0.0025 s (4 substeps per MuJoCo step) for the same reason.
//!   **The Ant is not usable yet (known defect):** under random actions the limbs blow up
//!   within 1–2 env steps (speeds of hundreds of m/s; random episodes end after 2.2 steps on
//!   average, Gymnasium's last 163), its joint limits give way under bang-bang torques (an
//!   `#[ignore]`d test documents it), and it runs far below its speed target. It stays finite
//!   and passes `check_env`; zero-action episodes are sane (1000 steps, return ≈ 1001). The
//!   likely fix is rapier's multibody joints, which model armature in joint space.
//! - MuJoCo's soft contacts/limits (solref/solimp) and RK4 are not reproduced: rapier's
//!   defaults are used. The Ant's reset quaternion is normalised immediately (Gymnasium shows
//!   the non-unit noisy one in the first observation).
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
