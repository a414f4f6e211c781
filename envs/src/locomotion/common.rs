//! What the four locomotion envs share: reward terms, health rules, reset noise, action
//! clipping and the drawing helpers of their renderers (one concept, one place).

use crate::RgbFrame;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// The terms of the last step's reward, Gymnasium `info` style.
///
/// `reward = reward_forward + reward_survive + reward_ctrl` exactly (in `f64`, in that order).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepInfo {
    /// Torso-origin x after the step (m).
    pub x_position: f64,
    /// Torso-origin y after the step (m; Ant only, 0 for planar robots).
    pub y_position: f64,
    /// Torso-origin x displacement over the env step divided by the env `dt` (m/s).
    pub x_velocity: f64,
    /// Torso-origin y displacement over the env step divided by `dt` (m/s; Ant only).
    pub y_velocity: f64,
    /// `forward_reward_weight · x_velocity` (the weight is 1 for all four robots).
    pub reward_forward: f64,
    /// `−ctrl_cost_weight · Σ a²` on the raw (unclipped) action; never positive.
    pub reward_ctrl: f64,
    /// `healthy_reward · [healthy after the step]` (0 on the step that becomes unhealthy, as in
    /// v5; always 0 for HalfCheetah).
    pub reward_survive: f64,
    /// Whether the state after the step is healthy.
    pub healthy: bool,
}

impl StepInfo {
    /// The step reward: the sum of the three terms.
    pub fn reward(&self) -> f64 {
        self.reward_forward + self.reward_survive + self.reward_ctrl
    }
}

/// Reward weights of one robot (Gymnasium v5 defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardWeights {
    /// Weight of the forward velocity (1 everywhere).
    pub forward: f64,
    /// Reward per healthy step (1 for Hopper, Walker2d, Ant; 0 for HalfCheetah).
    pub healthy: f64,
    /// Control-cost weight (1e-3 Hopper/Walker2d, 0.1 HalfCheetah, 0.5 Ant).
    pub ctrl: f64,
}

/// Builds the [`StepInfo`] of a step from the torso-origin displacement, the raw action and
/// the health of the new state.
pub(crate) fn step_info(
    w: &RewardWeights,
    (x0, y0): (f64, f64),
    (x1, y1): (f64, f64),
    dt: f64,
    raw_action: &[f32],
    healthy: bool,
) -> StepInfo {
    let x_velocity = (x1 - x0) / dt;
    let y_velocity = (y1 - y0) / dt;
    let ctrl: f64 = raw_action
        .iter()
        .map(|&a| f64::from(a) * f64::from(a))
        .sum();
    StepInfo {
        x_position: x1,
        y_position: y1,
        x_velocity,
        y_velocity,
        reward_forward: w.forward * x_velocity,
        reward_ctrl: -w.ctrl * ctrl,
        reward_survive: if healthy { w.healthy } else { 0.0 },
        healthy,
    }
}

/// Hopper-v5 health: `z > 0.7`, `−0.2 < rooty < 0.2`, and every element of the raw
/// `(qpos[2..], qvel)` strictly inside `(−100, 100)`.
pub fn hopper_healthy(qpos: &[f64], qvel: &[f64]) -> bool {
    let z = qpos[1];
    let angle = qpos[2];
    let state_ok = qpos[2..]
        .iter()
        .chain(qvel)
        .all(|v| v.is_finite() && v.abs() < 100.0);
    state_ok && z > 0.7 && angle > -0.2 && angle < 0.2
}

/// Walker2d-v5 health: `0.8 < z < 2.0` and `−1 < rooty < 1`.
pub fn walker_healthy(qpos: &[f64], _qvel: &[f64]) -> bool {
    let (z, angle) = (qpos[1], qpos[2]);
    z > 0.8 && z < 2.0 && angle > -1.0 && angle < 1.0
}

/// Ant-v5 health: the whole state is finite and `0.2 ≤ z ≤ 1.0` (inclusive).
pub fn ant_healthy(qpos: &[f64], qvel: &[f64]) -> bool {
    let z = qpos[2];
    qpos.iter().chain(qvel).all(|v| v.is_finite()) && (0.2..=1.0).contains(&z)
}

/// HalfCheetah never terminates.
pub fn cheetah_healthy(_qpos: &[f64], _qvel: &[f64]) -> bool {
    true
}

/// Clips a validated action into `[−1, 1]` (MuJoCo's `ctrlrange`); the raw action still
/// pays the control cost.
pub(crate) fn clip_unit(raw: &[f32], out: &mut Vec<f32>) {
    out.clear();
    out.extend(raw.iter().map(|a| a.clamp(-1.0, 1.0)));
}

/// `U(−scale, scale)`.
pub(crate) fn uniform(rng: &mut ChaCha8Rng, scale: f64) -> f64 {
    rng.gen_range(-scale..scale)
}

/// `scale · N(0, 1)` by Box–Muller.
pub(crate) fn normal(rng: &mut ChaCha8Rng, scale: f64) -> f64 {
    let u1: f64 = rng.gen_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.gen();
    scale * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A copy of a rapier `PhysicsWorld` (`$rapier` is `rapier2d` or `rapier3d`) that steps
/// exactly as the original: every set is cloned, with the contact and broad-phase caches the
/// next steps depend on; the two pipelines hold only per-step workspace and start fresh (they
/// are why rapier's `PhysicsWorld` is not `Clone`).
macro_rules! clone_world {
    ($w:expr, $rapier:ident) => {{
        let w: &$rapier::prelude::PhysicsWorld = $w;
        $rapier::prelude::PhysicsWorld {
            gravity: w.gravity,
            integration_parameters: w.integration_parameters,
            physics_pipeline: $rapier::prelude::PhysicsPipeline::new(),
            collision_pipeline: $rapier::prelude::CollisionPipeline::new(),
            islands: w.islands.clone(),
            broad_phase: w.broad_phase.clone(),
            narrow_phase: w.narrow_phase.clone(),
            bodies: w.bodies.clone(),
            colliders: w.colliders.clone(),
            impulse_joints: w.impulse_joints.clone(),
            multibody_joints: w.multibody_joints.clone(),
            soft_bodies: w.soft_bodies.clone(),
            ccd_solver: w.ccd_solver.clone(),
        }
    }};
}
pub(crate) use clone_world;

/// Sky colour of every locomotion frame.
pub(crate) const SKY: [u8; 3] = [222, 232, 245];
/// Ground colour.
pub(crate) const GROUND: [u8; 3] = [120, 105, 85];
/// Ground tick colour (every 0.5 m, so forward motion is visible).
pub(crate) const TICK: [u8; 3] = [70, 60, 50];
/// Torso colour.
pub(crate) const TORSO: [u8; 3] = [180, 60, 40];
/// Limb colour.
pub(crate) const LIMB: [u8; 3] = [60, 90, 170];
/// Second-leg colour (Walker2d's left leg, drawn behind).
pub(crate) const LIMB_BACK: [u8; 3] = [130, 150, 200];

/// A filled disc of radius `r` pixels centred on `(cx, cy)`.
pub(crate) fn disc(f: &mut RgbFrame, cx: f64, cy: f64, r: f64, color: [u8; 3]) {
    let r = r.max(0.5);
    let (x0, x1) = ((cx - r).floor() as i64, (cx + r).ceil() as i64);
    let (y0, y1) = ((cy - r).floor() as i64, (cy + r).ceil() as i64);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            if dx * dx + dy * dy <= r * r {
                f.set(x, y, color);
            }
        }
    }
}

/// A capsule between two pixel points with radius `r` pixels.
pub(crate) fn capsule(f: &mut RgbFrame, a: (f64, f64), b: (f64, f64), r: f64, color: [u8; 3]) {
    let thickness = (2.0 * r).round().max(1.0) as i64;
    f.line(
        (a.0.round() as i64, a.1.round() as i64),
        (b.0.round() as i64, b.1.round() as i64),
        thickness,
        color,
    );
    disc(f, a.0, a.1, r, color);
    disc(f, b.0, b.1, r, color);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn health_rules_fire_at_their_thresholds() {
        let ok_q = [0.0, 1.25, 0.0, 0.0, 0.0, 0.0];
        let v = [0.0; 6];
        assert!(hopper_healthy(&ok_q, &v));
        // z must be strictly above 0.7.
        assert!(!hopper_healthy(&[0.0, 0.7, 0.0, 0.0, 0.0, 0.0], &v));
        assert!(hopper_healthy(&[0.0, 0.7001, 0.0, 0.0, 0.0, 0.0], &v));
        // |rooty| strictly below 0.2.
        assert!(!hopper_healthy(&[0.0, 1.25, 0.2, 0.0, 0.0, 0.0], &v));
        assert!(!hopper_healthy(&[0.0, 1.25, -0.2, 0.0, 0.0, 0.0], &v));
        assert!(hopper_healthy(&[0.0, 1.25, 0.199, 0.0, 0.0, 0.0], &v));
        // Raw state inside (−100, 100), velocities included; x (qpos[0]) is not checked.
        assert!(!hopper_healthy(&ok_q, &[0.0, 0.0, 0.0, 100.0, 0.0, 0.0]));
        assert!(hopper_healthy(&ok_q, &[0.0, 0.0, 0.0, 99.9, 0.0, 0.0]));
        assert!(hopper_healthy(&[500.0, 1.25, 0.0, 0.0, 0.0, 0.0], &v));
        assert!(!hopper_healthy(&ok_q, &[f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]));

        let w = |z: f64, a: f64| walker_healthy(&[0.0, z, a], &[]);
        assert!(w(1.25, 0.0));
        assert!(!w(0.8, 0.0) && w(0.8001, 0.0));
        assert!(!w(2.0, 0.0) && w(1.999, 0.0));
        assert!(!w(1.25, 1.0) && !w(1.25, -1.0) && w(1.25, 0.999));

        let a = |z: f64| ant_healthy(&[0.0, 0.0, z, 1.0, 0.0, 0.0, 0.0], &[0.0; 6]);
        assert!(a(0.2) && a(1.0) && a(0.75));
        assert!(!a(0.1999) && !a(1.0001));
        assert!(!ant_healthy(&[0.0, 0.0, 0.5, f64::NAN], &[]));
        assert!(cheetah_healthy(&[0.0, -5.0, 3.0], &[1e9]));
    }

    #[test]
    fn reward_is_the_sum_of_its_terms() {
        let w = RewardWeights {
            forward: 1.0,
            healthy: 1.0,
            ctrl: 1e-3,
        };
        let info = step_info(
            &w,
            (1.0, 0.0),
            (1.016, 0.0),
            0.008,
            &[1.0, -2.0, 10.0],
            true,
        );
        assert!((info.x_velocity - 2.0).abs() < 1e-9, "{}", info.x_velocity);
        assert!((info.reward_ctrl + 0.105).abs() < 1e-12);
        assert_eq!(info.reward_survive, 1.0);
        assert!((info.reward() - (2.0 + 1.0 - 0.105)).abs() < 1e-9);
        let dead = step_info(&w, (0.0, 0.0), (0.0, 0.0), 0.008, &[0.0], false);
        assert_eq!(dead.reward(), 0.0);
    }

    #[test]
    fn clipping_and_noise() {
        let mut out = Vec::new();
        clip_unit(&[-10.0, 0.5, 3.0], &mut out);
        assert_eq!(out, vec![-1.0, 0.5, 1.0]);
        use rand::SeedableRng;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let xs: Vec<f64> = (0..20_000).map(|_| normal(&mut rng, 0.1)).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(
            mean.abs() < 0.003 && (var.sqrt() - 0.1).abs() < 0.003,
            "{mean} {var}"
        );
        assert!((0..1000).all(|_| uniform(&mut rng, 0.005).abs() < 0.005));
    }
}
