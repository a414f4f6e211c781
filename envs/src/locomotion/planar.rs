//! The planar robots (Hopper, Walker2d, HalfCheetah) on rapier2d: body tables, building a
//! rapier world from MuJoCo-style `(qpos, qvel)`, reading the state back, and the env itself.
//!
//! MuJoCo's x–z plane maps to rapier2d's (x, y); a hinge about −y is a positive rapier angle,
//! a hinge about +y (`rooty`, every HalfCheetah joint) is its negative. Each rapier body's frame
//! sits at its joint anchor (the torso's at the root), world-aligned at `qpos0`, with its mass,
//! COM and inertia set explicitly (colliders have density 0).

use super::common::{
    capsule, cheetah_healthy, clip_unit, clone_world, hopper_healthy, normal, step_info, uniform,
    walker_healthy, RewardWeights, StepInfo, GROUND, LIMB, LIMB_BACK, SKY, TICK, TORSO,
};
use crate::env::{validate_action, validate_state, ValidAction};
use crate::{Action, BoxSpace, Env, EnvError, RgbFrame, Space, Step};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier2d::math::{Pose2, Rot2, Vec2};
use rapier2d::prelude::{
    CoefficientCombineRule, ColliderBuilder, Group, ImpulseJointSet, InteractionGroups,
    InteractionTestMode, MassProperties, MotorModel, PhysicsWorld, RevoluteJointBuilder,
    RigidBodyBuilder, RigidBodyHandle,
};
use std::f64::consts::{PI, TAU};

/// One rigid body of a planar robot; every coordinate is world `(x, z)` at `qpos0`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct BodySpec {
    /// Index of the parent body (`None` for the torso).
    pub parent: Option<usize>,
    /// The joint anchor (the torso's root) and the body frame's origin.
    pub anchor: [f32; 2],
    /// Capsule segments (end points).
    pub capsules: Vec<([f32; 2], [f32; 2])>,
    /// Capsule radius.
    pub radius: f32,
    /// Mass (kg).
    pub mass: f32,
    /// Centre of mass.
    pub com: [f32; 2],
    /// Rotational inertia about the COM (kg m²), before armature.
    pub inertia: f32,
    /// Effective contact friction with the floor (MuJoCo's max of the pair).
    pub friction: f32,
    /// Drawn in the background colour (Walker2d's left leg).
    pub back: bool,
}

/// The hinge joining a body to its parent, and its actuator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct JointSpec {
    /// Range `[lo, hi]` in MuJoCo's sign convention (rad).
    pub range: [f64; 2],
    /// Viscous damping (N m s / rad).
    pub damping: f64,
    /// Joint spring stiffness towards 0 (N m / rad).
    pub stiffness: f64,
    /// Armature (kg m²), added to the rotational inertia of both bodies it joins.
    pub armature: f64,
    /// Actuator gear: torque = gear · clip(a, −1, 1).
    pub gear: f64,
    /// +1 for a hinge about −y (q = rapier angle), −1 about +y (q = −rapier angle).
    pub sign: f64,
}

/// How the reset noise is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Noise {
    /// qpos and qvel both `+ U(±scale)` (Hopper, Walker2d).
    Uniform(f64),
    /// qpos `+ U(±pos)`, qvel `= vel · N(0, 1)` (HalfCheetah).
    UniformNormal(f64, f64),
}

/// Everything that defines one planar robot and its MDP.
#[derive(Debug, Clone)]
pub(crate) struct PlanarModel {
    /// The registry id.
    pub id: &'static str,
    /// Bodies, parents first; bodies `1..` are in actuator order.
    pub bodies: Vec<BodySpec>,
    /// `joints[i]` joins `bodies[i + 1]` to its parent.
    pub joints: Vec<JointSpec>,
    /// `qpos0[1]` (1.25 when `rootz` is absolute, 0 when it is an offset from the torso origin).
    pub z_ref: f64,
    /// Physics timestep (s).
    pub timestep: f32,
    /// Physics steps per env step.
    pub frame_skip: usize,
    /// Reward weights.
    pub weights: RewardWeights,
    /// The health rule on raw `(qpos, qvel)`.
    pub healthy: fn(&[f64], &[f64]) -> bool,
    /// Whether an unhealthy state terminates the episode.
    pub terminates: bool,
    /// Observation clipping of velocities (±10 for Hopper/Walker2d).
    pub vel_clip: Option<f64>,
    /// Reset noise.
    pub noise: Noise,
    /// Render scale (pixels per metre).
    pub px_per_m: f64,
}

impl PlanarModel {
    /// The env step (s).
    pub fn dt(&self) -> f64 {
        // The f32 timestep rounded back to its decimal value (0.002, 0.01), so dt is 0.008/0.05.
        (f64::from(self.timestep) * 1e6).round() / 1e6 * self.frame_skip as f64
    }

    /// Number of actuated joints.
    pub fn n_joints(&self) -> usize {
        self.joints.len()
    }

    /// `qpos0`: `[x, z, rooty, joints…]`.
    pub fn qpos0(&self) -> Vec<f64> {
        let mut q = vec![0.0; 3 + self.n_joints()];
        q[1] = self.z_ref;
        q
    }
}

fn cap(a: [f32; 2], b: [f32; 2]) -> ([f32; 2], [f32; 2]) {
    (a, b)
}

/// Hopper's torso, thigh and leg (shared with Walker2d), masses from the reference tables.
fn hopper_upper(friction: f32) -> Vec<BodySpec> {
    vec![
        BodySpec {
            parent: None,
            anchor: [0.0, 1.25],
            capsules: vec![cap([0.0, 1.05], [0.0, 1.45])],
            radius: 0.05,
            mass: 3.6652,
            com: [0.0, 1.25],
            inertia: 0.06925,
            friction,
            back: false,
        },
        BodySpec {
            parent: Some(0),
            anchor: [0.0, 1.05],
            capsules: vec![cap([0.0, 1.05], [0.0, 0.60])],
            radius: 0.05,
            mass: 4.0579,
            com: [0.0, 0.825],
            inertia: 0.09330,
            friction,
            back: false,
        },
        BodySpec {
            parent: Some(1),
            anchor: [0.0, 0.60],
            capsules: vec![cap([0.0, 0.60], [0.0, 0.10])],
            radius: 0.04,
            mass: 2.7814,
            com: [0.0, 0.35],
            inertia: 0.07230,
            friction,
            back: false,
        },
    ]
}

/// Hopper-v5 (`hopper.xml`).
pub(crate) fn hopper_model() -> PlanarModel {
    let mut bodies = hopper_upper(1.0);
    bodies.push(BodySpec {
        parent: Some(2),
        anchor: [0.0, 0.10],
        capsules: vec![cap([-0.13, 0.10], [0.26, 0.10])],
        radius: 0.06,
        mass: 5.3156,
        com: [0.065, 0.10],
        inertia: 0.10352,
        friction: 2.0,
        back: false,
    });
    let j = |range| JointSpec {
        range,
        damping: 1.0,
        stiffness: 0.0,
        armature: 1.0,
        gear: 200.0,
        sign: 1.0,
    };
    PlanarModel {
        id: "hopper",
        bodies,
        joints: vec![j([-2.618, 0.0]), j([-2.618, 0.0]), j([-0.785, 0.785])],
        z_ref: 1.25,
        timestep: 0.002,
        frame_skip: 4,
        weights: RewardWeights {
            forward: 1.0,
            healthy: 1.0,
            ctrl: 1e-3,
        },
        healthy: hopper_healthy,
        terminates: true,
        vel_clip: Some(10.0),
        noise: Noise::Uniform(5e-3),
        px_per_m: 80.0,
    }
}

/// Walker2d-v5 (`walker2d_v5.xml`): the left leg is a copy of the right one.
pub(crate) fn walker_model() -> PlanarModel {
    let mut bodies = hopper_upper(0.9);
    let foot = |parent| BodySpec {
        parent: Some(parent),
        anchor: [0.0, 0.10],
        capsules: vec![cap([0.0, 0.10], [0.20, 0.10])],
        radius: 0.06,
        mass: 3.1667,
        com: [0.10, 0.10],
        inertia: 0.02400,
        friction: 1.9,
        back: false,
    };
    bodies.push(foot(2));
    let mut left: Vec<BodySpec> = bodies[1..3].to_vec();
    left[0].parent = Some(0);
    left[1].parent = Some(4);
    left.push(foot(5));
    for b in &mut left {
        b.back = true;
    }
    bodies.extend(left);
    let j = |range| JointSpec {
        range,
        damping: 0.1,
        stiffness: 0.0,
        armature: 0.01,
        gear: 100.0,
        sign: 1.0,
    };
    let leg = [j([-2.618, 0.0]), j([-2.618, 0.0]), j([-0.785, 0.785])];
    PlanarModel {
        id: "walker2d",
        bodies,
        joints: [leg, leg].concat(),
        z_ref: 1.25,
        timestep: 0.002,
        frame_skip: 4,
        weights: RewardWeights {
            forward: 1.0,
            healthy: 1.0,
            ctrl: 1e-3,
        },
        healthy: walker_healthy,
        terminates: true,
        vel_clip: Some(10.0),
        noise: Noise::Uniform(5e-3),
        px_per_m: 80.0,
    }
}

/// HalfCheetah-v5 (`half_cheetah.xml`, `settotalmass=14` already applied).
pub(crate) fn cheetah_model() -> PlanarModel {
    let b = |parent, anchor, a, e, mass, com, inertia| BodySpec {
        parent: Some(parent),
        anchor,
        capsules: vec![cap(a, e)],
        radius: 0.046,
        mass,
        com,
        inertia,
        friction: 0.4,
        back: false,
    };
    let bodies = vec![
        BodySpec {
            parent: None,
            anchor: [0.0, 0.7],
            capsules: vec![
                cap([-0.5, 0.7], [0.5, 0.7]),
                cap([0.485, 0.703], [0.715, 0.897]),
            ],
            radius: 0.046,
            mass: 6.2502,
            com: [0.1524, 0.7254],
            inertia: 0.89712,
            friction: 0.4,
            back: false,
        },
        b(
            0,
            [-0.50, 0.70],
            [-0.489, 0.685],
            [-0.311, 0.455],
            1.5435,
            [-0.40, 0.57],
            0.01684,
        ),
        b(
            1,
            [-0.34, 0.45],
            [-0.346, 0.446],
            [-0.614, 0.314],
            1.5874,
            [-0.48, 0.38],
            0.01827,
        ),
        b(
            2,
            [-0.62, 0.31],
            [-0.615, 0.304],
            [-0.565, 0.122],
            1.0954,
            [-0.59, 0.213],
            0.00635,
        ),
        b(
            0,
            [0.50, 0.70],
            [0.496, 0.695],
            [0.364, 0.465],
            1.4381,
            [0.43, 0.58],
            0.01374,
        ),
        b(
            4,
            [0.36, 0.46],
            [0.365, 0.457],
            [0.485, 0.283],
            1.2008,
            [0.425, 0.37],
            0.00822,
        ),
        b(
            5,
            [0.49, 0.28],
            [0.495, 0.268],
            [0.575, 0.152],
            0.8845,
            [0.535, 0.21],
            0.00353,
        ),
    ];
    let j = |range, damping, stiffness, gear| JointSpec {
        range,
        damping,
        stiffness,
        armature: 0.1,
        gear,
        sign: -1.0,
    };
    PlanarModel {
        id: "halfcheetah",
        bodies,
        joints: vec![
            j([-0.52, 1.05], 6.0, 240.0, 120.0),
            j([-0.785, 0.785], 4.5, 180.0, 90.0),
            j([-0.4, 0.785], 3.0, 120.0, 60.0),
            j([-1.0, 0.7], 4.5, 180.0, 120.0),
            j([-1.2, 0.87], 3.0, 120.0, 60.0),
            j([-0.5, 0.5], 1.5, 60.0, 30.0),
        ],
        z_ref: 0.0,
        timestep: 0.01,
        frame_skip: 5,
        weights: RewardWeights {
            forward: 1.0,
            healthy: 0.0,
            ctrl: 0.1,
        },
        healthy: cheetah_healthy,
        terminates: false,
        vel_clip: None,
        noise: Noise::UniformNormal(0.1, 0.1),
        px_per_m: 80.0,
    }
}

fn v2(p: [f32; 2]) -> Vec2 {
    Vec2::new(p[0], p[1])
}

/// Rotates `r` by angle `th`.
fn rot(th: f32, r: Vec2) -> Vec2 {
    let (s, c) = th.sin_cos();
    Vec2::new(c * r.x - s * r.y, s * r.x + c * r.y)
}

/// `ω × r` in the plane.
fn perp(w: f32, r: Vec2) -> Vec2 {
    Vec2::new(-w * r.y, w * r.x)
}

/// Wraps an angle difference into `[−π, π)`.
fn wrap(d: f64) -> f64 {
    d - TAU * ((d + PI) / TAU).floor()
}

/// One rapier body's exact state, in rapier's own `f32` values: frame origin `x, y`, rotation
/// `cos, sin` (a unit complex number), COM linear velocity `vx, vy`, angular velocity `ω`.
pub(crate) type BodyState = [f32; 7];

/// The body states of the robot at MuJoCo-layout `(qpos, qvel)`: frame angles, origins and
/// velocities down the tree from the torso.
fn forward_kinematics(m: &PlanarModel, qpos: &[f64], qvel: &[f64]) -> Vec<BodyState> {
    let n = m.bodies.len();
    let mut th = vec![0.0f32; n];
    let mut org = vec![Vec2::ZERO; n];
    let mut vorg = vec![Vec2::ZERO; n];
    let mut w = vec![0.0f32; n];
    let mut out = Vec::with_capacity(n);
    for (i, b) in m.bodies.iter().enumerate() {
        match b.parent {
            None => {
                th[i] = -qpos[2] as f32;
                org[i] = Vec2::new(
                    b.anchor[0] + qpos[0] as f32,
                    b.anchor[1] + (qpos[1] - m.z_ref) as f32,
                );
                vorg[i] = Vec2::new(qvel[0] as f32, qvel[1] as f32);
                w[i] = -qvel[2] as f32;
            }
            Some(p) => {
                let j = &m.joints[i - 1];
                let rel = rot(th[p], v2(b.anchor) - v2(m.bodies[p].anchor));
                th[i] = th[p] + (j.sign * qpos[2 + i]) as f32;
                org[i] = org[p] + rel;
                vorg[i] = vorg[p] + perp(w[p], rel);
                w[i] = w[p] + (j.sign * qvel[2 + i]) as f32;
            }
        }
        let com_local = v2(b.com) - v2(b.anchor);
        let v_com = vorg[i] + perp(w[i], rot(th[i], com_local));
        // The rotation exactly as `RigidBodyBuilder::rotation(th)` makes it.
        let r = Rot2::new(th[i]);
        out.push([org[i].x, org[i].y, r.re, r.im, v_com.x, v_com.y, w[i]]);
    }
    out
}

/// A planar robot's rapier world.
pub(crate) struct PlanarSim {
    /// The rapier world (bodies, colliders, joints, pipeline).
    pub world: PhysicsWorld,
    /// Body handles, in model order.
    pub handles: Vec<RigidBodyHandle>,
}

const ROBOT: Group = Group::GROUP_1;
const FLOOR: Group = Group::GROUP_2;

impl Clone for PlanarSim {
    fn clone(&self) -> Self {
        Self {
            world: clone_world!(&self.world, rapier2d),
            handles: self.handles.clone(),
        }
    }
}

impl PlanarSim {
    /// Builds the world with the robot at `(qpos, qvel)` (MuJoCo layout), gravity `gravity`,
    /// and a floor at y = 0 when `floor`.
    pub fn new(m: &PlanarModel, qpos: &[f64], qvel: &[f64], gravity: f32, floor: bool) -> Self {
        Self::from_bodies(m, &forward_kinematics(m, qpos, qvel), gravity, floor)
    }

    /// Builds the world with each body in its exact rapier state (see [`BodyState`]).
    pub fn from_bodies(m: &PlanarModel, bodies: &[BodyState], gravity: f32, floor: bool) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vec2::new(0.0, gravity);
        world.integration_parameters.dt = m.timestep;
        if floor {
            let ground = world.bodies.insert(RigidBodyBuilder::fixed());
            let col = ColliderBuilder::cuboid(5000.0, 1.0)
                .translation(Vec2::new(0.0, -1.0))
                .friction(1.0)
                .collision_groups(InteractionGroups::new(
                    FLOOR,
                    ROBOT,
                    InteractionTestMode::And,
                ))
                .build();
            world
                .colliders
                .insert_with_parent(col, ground, &mut world.bodies);
        }
        let mut handles = Vec::with_capacity(m.bodies.len());
        for (i, (b, &[x, y, re, im, vx, vy, w])) in m.bodies.iter().zip(bodies).enumerate() {
            let com_local = v2(b.com) - v2(b.anchor);
            let armature = armature_of(m, i);
            let pose = Pose2::from_parts(Vec2::new(x, y), Rot2::from_cos_sin_unchecked(re, im));
            let rb = RigidBodyBuilder::dynamic()
                .pose(pose)
                .linvel(Vec2::new(vx, vy))
                .angvel(w)
                .can_sleep(false)
                .additional_mass_properties(MassProperties::new(
                    com_local,
                    b.mass,
                    b.inertia + armature,
                ));
            let h = world.bodies.insert(rb);
            for &(a, e) in &b.capsules {
                let col = ColliderBuilder::capsule_from_endpoints(
                    v2(a) - v2(b.anchor),
                    v2(e) - v2(b.anchor),
                    b.radius,
                )
                .density(0.0)
                .friction(b.friction)
                .friction_combine_rule(CoefficientCombineRule::Max)
                .collision_groups(InteractionGroups::new(
                    ROBOT,
                    FLOOR,
                    InteractionTestMode::And,
                ))
                .build();
                world
                    .colliders
                    .insert_with_parent(col, h, &mut world.bodies);
            }
            if let Some(p) = b.parent {
                let j = &m.joints[i - 1];
                let (lo, hi) = if j.sign > 0.0 {
                    (j.range[0], j.range[1])
                } else {
                    (-j.range[1], -j.range[0])
                };
                let mut joint = RevoluteJointBuilder::new()
                    .local_anchor1(v2(b.anchor) - v2(m.bodies[p].anchor))
                    .local_anchor2(Vec2::ZERO)
                    .limits([lo as f32, hi as f32])
                    .contacts_enabled(false);
                if j.damping > 0.0 || j.stiffness > 0.0 {
                    // Spring and damper solved implicitly by rapier's force-based motor.
                    joint = joint.motor_model(MotorModel::ForceBased).motor_position(
                        0.0,
                        j.stiffness as f32,
                        j.damping as f32,
                    );
                }
                insert_joint(&mut world.impulse_joints, handles[p], h, joint);
            }
            handles.push(h);
        }
        for h in &handles {
            let colliders = &world.colliders;
            world.bodies[*h].recompute_mass_properties_from_colliders(colliders);
        }
        Self { world, handles }
    }

    /// `(qpos, qvel)` in MuJoCo's layout; `rooty` wrapped into `[−π, π)`.
    pub fn state(&self, m: &PlanarModel, qpos: &mut Vec<f64>, qvel: &mut Vec<f64>) {
        qpos.clear();
        qvel.clear();
        let torso = &self.world.bodies[self.handles[0]];
        let o = torso.translation();
        let w = torso.angvel();
        let v = torso.linvel() + perp(w, o - torso.center_of_mass());
        let th0 = f64::from(torso.rotation().angle());
        qpos.extend([
            f64::from(o.x) - f64::from(m.bodies[0].anchor[0]),
            f64::from(o.y) - f64::from(m.bodies[0].anchor[1]) + m.z_ref,
            -th0,
        ]);
        qvel.extend([f64::from(v.x), f64::from(v.y), -f64::from(w)]);
        for (i, b) in m.bodies.iter().enumerate().skip(1) {
            let p = b.parent.expect("only the torso has no parent");
            let (bc, bp) = (
                &self.world.bodies[self.handles[i]],
                &self.world.bodies[self.handles[p]],
            );
            let s = m.joints[i - 1].sign;
            let d = f64::from(bc.rotation().angle()) - f64::from(bp.rotation().angle());
            qpos.push(s * wrap(d));
            qvel.push(s * (f64::from(bc.angvel()) - f64::from(bp.angvel())));
        }
    }

    /// Every body's exact state, in model order (what [`PlanarSim::from_bodies`] rebuilds).
    pub fn body_states(&self) -> Vec<BodyState> {
        self.handles
            .iter()
            .map(|h| {
                let b = &self.world.bodies[*h];
                let (o, r, v) = (b.translation(), b.rotation(), b.linvel());
                [o.x, o.y, r.re, r.im, v.x, v.y, b.angvel()]
            })
            .collect()
    }

    /// Applies actuator torques `gear · a` (a already clipped) as equal and opposite torques
    /// on child and parent; they persist over the physics steps until the next call.
    pub fn set_torques(&mut self, m: &PlanarModel, a: &[f32]) {
        for h in &self.handles {
            self.world.bodies[*h].reset_torques(false);
        }
        for (i, j) in m.joints.iter().enumerate() {
            let tau = (j.sign * j.gear * f64::from(a[i])) as f32;
            let p = m.bodies[i + 1].parent.expect("joint bodies have parents");
            self.world.bodies[self.handles[i + 1]].add_torque(tau, true);
            self.world.bodies[self.handles[p]].add_torque(-tau, true);
        }
    }

    /// One physics step.
    pub fn step(&mut self) {
        self.world.step();
    }

    /// Total linear momentum, angular momentum about the origin, and the sum of the bodies'
    /// angular-momentum magnitudes (the scale to judge the total against).
    #[cfg(test)]
    pub fn momentum(&self) -> (f64, f64, f64, f64) {
        let (mut px, mut py, mut l, mut scale) = (0.0, 0.0, 0.0, 0.0);
        for h in &self.handles {
            let b = &self.world.bodies[*h];
            let m = f64::from(b.mass());
            let (c, v) = (b.center_of_mass(), b.linvel());
            let i = f64::from(b.mass_properties().effective_angular_inertia());
            px += m * f64::from(v.x);
            py += m * f64::from(v.y);
            let li = m * (f64::from(c.x) * f64::from(v.y) - f64::from(c.y) * f64::from(v.x))
                + i * f64::from(b.angvel());
            l += li;
            scale += li.abs();
        }
        (px, py, l, scale)
    }

    /// Total kinetic energy.
    #[cfg(test)]
    pub fn kinetic_energy(&self) -> f64 {
        self.handles
            .iter()
            .map(|h| f64::from(self.world.bodies[*h].kinetic_energy()))
            .sum()
    }

    /// Capsules in world coordinates: `(a, b, radius, body index)`.
    pub fn capsules(&self, m: &PlanarModel) -> Vec<(Vec2, Vec2, f32, usize)> {
        let mut out = Vec::new();
        for (i, b) in m.bodies.iter().enumerate() {
            let rb = &self.world.bodies[self.handles[i]];
            let (o, th) = (rb.translation(), rb.rotation().angle());
            for &(a, e) in &b.capsules {
                out.push((
                    o + rot(th, v2(a) - v2(b.anchor)),
                    o + rot(th, v2(e) - v2(b.anchor)),
                    b.radius,
                    i,
                ));
            }
        }
        out
    }
}

/// Rotational inertia added to body `i` for the armature: the armature of its own joint and
/// of each child joint (a rotor on both sides keeps internal torques momentum-free; see the
/// module docs).
fn armature_of(m: &PlanarModel, i: usize) -> f32 {
    let own = if i == 0 {
        0.0
    } else {
        m.joints[i - 1].armature
    };
    let children: f64 = (1..m.bodies.len())
        .filter(|&c| m.bodies[c].parent == Some(i))
        .map(|c| m.joints[c - 1].armature)
        .sum();
    (own + children) as f32
}

fn insert_joint(
    set: &mut ImpulseJointSet,
    parent: RigidBodyHandle,
    child: RigidBodyHandle,
    joint: RevoluteJointBuilder,
) {
    set.insert(parent, child, joint, true);
}

/// Hopper, Walker2d or HalfCheetah: a planar robot on rapier2d with Gymnasium v5's MDP.
///
/// Build with [`PlanarEnv::hopper`], [`PlanarEnv::walker2d`] or [`PlanarEnv::halfcheetah`]
/// (unwrapped: no time limit; [`super::make`] adds `TimeLimit(1000)` and `OrderEnforcing`).
/// Actions outside `[−1, 1]` are clipped for the physics; the control cost uses the raw action.
///
/// A `clone` continues bit for bit as the original, mid-episode too: it copies the rapier
/// world with its contact caches (which [`PlanarEnv::set_state`] does not restore).
#[derive(Clone)]
pub struct PlanarEnv {
    model: PlanarModel,
    sim: PlanarSim,
    obs_space: BoxSpace,
    act_space: Space,
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    rooty: f64,
    clipped: Vec<f32>,
    info: StepInfo,
}

impl PlanarEnv {
    fn new(model: PlanarModel) -> Self {
        let (q, v) = (model.qpos0(), vec![0.0; 3 + model.n_joints()]);
        let sim = PlanarSim::new(&model, &q, &v, -9.81, true);
        let nobs = 5 + 2 * model.n_joints();
        let nact = model.n_joints();
        Self {
            obs_space: BoxSpace::uniform(f32::NEG_INFINITY, f32::INFINITY, &[nobs]),
            act_space: Space::Box(BoxSpace::uniform(-1.0, 1.0, &[nact])),
            sim,
            model,
            qpos: q,
            qvel: v,
            rooty: 0.0,
            clipped: Vec::new(),
            info: StepInfo::default(),
        }
    }

    /// Hopper-v5: 11-dim observation, 3 actuators (gear 200).
    pub fn hopper() -> Self {
        Self::new(hopper_model())
    }

    /// Walker2d-v5: 17-dim observation, 6 actuators (gear 100).
    pub fn walker2d() -> Self {
        Self::new(walker_model())
    }

    /// `hopper-noterm`: Hopper with Gymnasium's `terminate_when_unhealthy=False`. The healthy
    /// reward is still paid only while healthy (v5), so a fallen hopper earns 0 a step until
    /// the 1000-step limit; observations, actions and dynamics are Hopper's.
    pub fn hopper_no_termination() -> Self {
        Self::new(PlanarModel {
            id: "hopper-noterm",
            terminates: false,
            ..hopper_model()
        })
    }

    /// `walker2d-noterm`: Walker2d with `terminate_when_unhealthy=False` (as
    /// [`PlanarEnv::hopper_no_termination`]).
    pub fn walker2d_no_termination() -> Self {
        Self::new(PlanarModel {
            id: "walker2d-noterm",
            terminates: false,
            ..walker_model()
        })
    }

    /// HalfCheetah-v5: 17-dim observation, 6 actuators (gear 120, 90, 60, 120, 60, 30).
    pub fn halfcheetah() -> Self {
        Self::new(cheetah_model())
    }

    /// The reward terms of the last step.
    pub fn info(&self) -> &StepInfo {
        &self.info
    }

    /// The current MuJoCo-style generalised positions `[x, z, rooty, joints…]` (rooty
    /// unwrapped across steps, as MuJoCo's hinge).
    pub fn qpos(&self) -> &[f64] {
        &self.qpos
    }

    /// The current generalised velocities `[vx, vz, rooty rate, joint rates…]`.
    pub fn qvel(&self) -> &[f64] {
        &self.qvel
    }

    /// The env step `frame_skip · timestep` (s).
    pub fn dt(&self) -> f64 {
        self.model.dt()
    }

    /// The exact simulator state, what [`PlanarEnv::set_state`] takes: for each body in model
    /// order (torso first, then the bodies of the actuated joints) its rapier state `x, y, cos,
    /// sin, vx, vy, ω` (frame origin, rotation, COM velocity, angular velocity; rapier's `f32`
    /// values, widened exactly), then the unwrapped `rooty` (`qpos()[2]`). Length `7 · bodies +
    /// 1`: 29 for Hopper, 50 for Walker2d and HalfCheetah.
    ///
    /// The bodies are in maximal coordinates (rapier's impulse joints), so unlike MuJoCo's
    /// `(qpos, qvel)` the exact state is every body's pose and velocity; [`PlanarEnv::qpos`] and
    /// [`PlanarEnv::qvel`] are read from it.
    pub fn state(&self) -> Vec<f64> {
        let mut out: Vec<f64> = self
            .sim
            .body_states()
            .iter()
            .flatten()
            .map(|&x| f64::from(x))
            .collect();
        out.push(self.rooty);
        out
    }

    /// Puts the robot in state `state` (laid out as [`PlanarEnv::state`]; body values are
    /// rounded to `f32`, rapier's precision) and returns its observation.
    ///
    /// The rapier world is rebuilt from the body states, as `reset` builds it, so the physics
    /// continues bit for bit as from a `reset` into the same state, and `state()` returns
    /// `state` again. Not part of the state, and not restored: the contact caches a rapier world
    /// carries from step to step (the warm-start impulses of its contact points, the broad
    /// phase's pairs). While the robot touches the floor they matter: restored after 150
    /// random steps, the next observation differs from the original's by up to 1e-3 (Hopper
    /// 9.6e-4, HalfCheetah 1.7e-3; Ant 6.9e-3), and the difference grows to O(1) within 20
    /// steps, as rapier's few solver iterations lean on the warm start. (Joint warm-starting
    /// is off in rapier's defaults, so joints carry nothing.) To continue an episode exactly
    /// from mid-episode, `clone()` the env instead: a clone copies the caches.
    ///
    /// # Errors
    /// [`EnvError::StateLength`] for a wrong length; [`EnvError::InvalidState`] for a
    /// non-finite value, a body rotation `(cos, sin)` not of unit length, or a `rooty` that is
    /// not the torso's angle up to whole turns. A rejected state leaves the env as it was.
    pub fn set_state(&mut self, state: &[f64]) -> Result<Vec<f32>, EnvError> {
        let n = self.model.bodies.len();
        validate_state(
            self.model.id,
            7 * n + 1,
            "7 per body (x, y, cos, sin, vx, vy, ω), then rooty",
            state,
        )?;
        let bodies: Vec<BodyState> = state[..7 * n]
            .chunks(7)
            .map(|c| std::array::from_fn(|k| c[k] as f32))
            .collect();
        if let Some(i) = bodies
            .iter()
            .position(|b| !Rot2::from_cos_sin_unchecked(b[2], b[3]).is_normalized())
        {
            return Err(EnvError::InvalidState {
                env: self.model.id.to_string(),
                index: 7 * i + 2,
                value: state[7 * i + 2],
                reason: "a body rotation (cos, sin) must have unit length",
            });
        }
        let sim = PlanarSim::from_bodies(&self.model, &bodies, -9.81, true);
        let (mut qpos, mut qvel) = (Vec::new(), Vec::new());
        sim.state(&self.model, &mut qpos, &mut qvel);
        // `rooty` is the torso's angle, unwrapped: it may differ from it by whole turns only
        // (the health rules read it).
        let rooty = state[7 * n];
        if wrap(qpos[2] - rooty).abs() > 1e-3 {
            return Err(EnvError::InvalidState {
                env: self.model.id.to_string(),
                index: 7 * n,
                value: rooty,
                reason: "rooty must be the torso's angle −atan2(sin, cos) up to whole turns",
            });
        }
        // `rooty` as saved, not re-unwrapped: re-unwrapping against itself need not return
        // the same bits.
        qpos[2] = rooty;
        (self.sim, self.qpos, self.qvel, self.rooty) = (sim, qpos, qvel, rooty);
        self.info = StepInfo {
            x_position: self.qpos[0],
            healthy: (self.model.healthy)(&self.qpos, &self.qvel),
            ..StepInfo::default()
        };
        Ok(self.obs())
    }

    /// Reads the state, unwrapping `rooty` against its previous value.
    fn read_state(&mut self) {
        self.sim.state(&self.model, &mut self.qpos, &mut self.qvel);
        self.rooty += wrap(self.qpos[2] - self.rooty);
        self.qpos[2] = self.rooty;
    }

    fn obs(&self) -> Vec<f32> {
        let clip = |v: f64| match self.model.vel_clip {
            Some(c) => v.clamp(-c, c),
            None => v,
        };
        self.qpos[1..]
            .iter()
            .map(|&q| q as f32)
            .chain(self.qvel.iter().map(|&v| clip(v) as f32))
            .collect()
    }
}

impl Env for PlanarEnv {
    fn id(&self) -> &str {
        self.model.id
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }
    fn action_space(&self) -> &Space {
        &self.act_space
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut q = self.model.qpos0();
        let mut v = vec![0.0; q.len()];
        match self.model.noise {
            Noise::Uniform(s) => {
                q.iter_mut().for_each(|x| *x += uniform(&mut rng, s));
                v.iter_mut().for_each(|x| *x = uniform(&mut rng, s));
            }
            Noise::UniformNormal(p, s) => {
                q.iter_mut().for_each(|x| *x += uniform(&mut rng, p));
                v.iter_mut().for_each(|x| *x = normal(&mut rng, s));
            }
        }
        self.sim = PlanarSim::new(&self.model, &q, &v, -9.81, true);
        self.rooty = q[2];
        self.read_state();
        self.info = StepInfo {
            x_position: self.qpos[0],
            healthy: true,
            ..StepInfo::default()
        };
        self.obs()
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let ValidAction::Vector(raw) = validate_action(self.model.id, &self.act_space, action)?
        else {
            unreachable!("box space yields a vector")
        };
        clip_unit(raw, &mut self.clipped);
        let x0 = self.qpos[0];
        self.sim.set_torques(&self.model, &self.clipped);
        for _ in 0..self.model.frame_skip {
            self.sim.step();
        }
        self.read_state();
        let healthy = (self.model.healthy)(&self.qpos, &self.qvel);
        self.info = step_info(
            &self.model.weights,
            (x0, 0.0),
            (self.qpos[0], 0.0),
            self.model.dt(),
            raw,
            healthy,
        );
        Ok(Step {
            obs: self.obs(),
            reward: self.info.reward(),
            terminated: self.model.terminates && !healthy,
            truncated: false,
        })
    }
    fn render(&self) -> RgbFrame {
        const W: usize = 200;
        const H: usize = 150;
        let ground_px = 130.0;
        let s = self.model.px_per_m;
        let cx = self.qpos[0];
        let mut f = RgbFrame::new(W, H, SKY);
        f.fill_rect(0, ground_px as i64, W as i64, H as i64, GROUND);
        let to_px = |p: Vec2| {
            (
                W as f64 / 2.0 + (f64::from(p.x) - cx) * s,
                ground_px - f64::from(p.y) * s,
            )
        };
        // Ticks every 0.5 m so forward motion shows in a filmstrip.
        let first = ((cx - W as f64 / 2.0 / s) / 0.5).floor() as i64;
        for k in first..first + (W as f64 / s / 0.5) as i64 + 2 {
            let x = W as f64 / 2.0 + (k as f64 * 0.5 - cx) * s;
            f.fill_rect(x.round() as i64, ground_px as i64, 2, 6, TICK);
        }
        let mut caps = self.sim.capsules(&self.model);
        // Background limbs first.
        caps.sort_by_key(|c| !self.model.bodies[c.3].back);
        for (a, b, r, i) in caps {
            let color = if i == 0 {
                TORSO
            } else if self.model.bodies[i].back {
                LIMB_BACK
            } else {
                LIMB
            };
            capsule(&mut f, to_px(a), to_px(b), f64::from(r) * s, color);
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn total_mass(m: &PlanarModel) -> f32 {
        m.bodies.iter().map(|b| b.mass).sum()
    }

    #[test]
    fn models_match_the_reference_masses_and_dims() {
        assert!((total_mass(&hopper_model()) - 15.820).abs() < 1e-3);
        assert!((total_mass(&walker_model()) - 23.677).abs() < 2e-3);
        assert!((total_mass(&cheetah_model()) - 14.000).abs() < 1e-3);
        for (env, nobs, nact) in [
            (PlanarEnv::hopper(), 11, 3),
            (PlanarEnv::walker2d(), 17, 6),
            (PlanarEnv::halfcheetah(), 17, 6),
        ] {
            assert_eq!(env.observation_space().len(), nobs);
            assert_eq!(env.action_space().flat_dim(), nact);
        }
    }

    #[test]
    fn state_round_trips_through_the_rapier_world() {
        for m in [hopper_model(), walker_model(), cheetah_model()] {
            let n = 3 + m.n_joints();
            let q: Vec<f64> = (0..n)
                .map(|i| m.qpos0()[i] + 0.05 * (i as f64 - 2.0))
                .collect();
            let v: Vec<f64> = (0..n).map(|i| 0.3 * (i as f64) - 1.0).collect();
            let sim = PlanarSim::new(&m, &q, &v, -9.81, true);
            let (mut q2, mut v2) = (Vec::new(), Vec::new());
            sim.state(&m, &mut q2, &mut v2);
            for i in 0..n {
                assert!(
                    (q[i] - q2[i]).abs() < 1e-5,
                    "{} qpos[{i}] {} vs {}",
                    m.id,
                    q[i],
                    q2[i]
                );
                assert!(
                    (v[i] - v2[i]).abs() < 1e-4,
                    "{} qvel[{i}] {} vs {}",
                    m.id,
                    v[i],
                    v2[i]
                );
            }
        }
    }

    #[test]
    fn internal_torques_conserve_momentum_without_gravity() {
        for m in [hopper_model(), walker_model(), cheetah_model()] {
            let q = m.qpos0();
            let mut q = q.clone();
            // Mid-range joint angles, away from the limits at first.
            for (i, j) in m.joints.iter().enumerate() {
                q[3 + i] = 0.5 * (j.range[0] + j.range[1]);
            }
            let v = vec![0.0; q.len()];
            let mut sim = PlanarSim::new(&m, &q, &v, 0.0, false);
            let (mut max_p, mut max_l, mut max_scale) = (0.0f64, 0.0f64, 0.0f64);
            for k in 0..200 {
                let a: Vec<f32> = (0..m.n_joints())
                    .map(|i| if (k / 20 + i) % 2 == 0 { 1.0 } else { -1.0 })
                    .collect();
                sim.set_torques(&m, &a);
                sim.step();
                let (px, py, l, scale) = sim.momentum();
                max_p = max_p.max(px.hypot(py));
                max_l = max_l.max(l.abs());
                max_scale = max_scale.max(scale);
            }
            // Bang-bang torques of 30–200 N m for 0.4–2 s: the bodies' own momenta reach tens
            // of units while the totals stay at solver noise (< 1 % of that scale).
            assert!(max_p < 1e-2, "{}: linear momentum {max_p}", m.id);
            assert!(
                max_l < 1e-2 * max_scale,
                "{}: angular momentum {max_l} of {max_scale}",
                m.id
            );
            assert!(max_scale > 1.0, "{}: scale {max_scale}", m.id);
            assert!(
                sim.kinetic_energy() > 1.0,
                "{}: the torques did nothing",
                m.id
            );
        }
    }

    #[test]
    fn unforced_motion_does_not_gain_energy() {
        for m in [hopper_model(), cheetah_model()] {
            let q = m.qpos0();
            let v: Vec<f64> = (0..q.len())
                .map(|i| if i >= 3 { 2.0 } else { 0.0 })
                .collect();
            let mut sim = PlanarSim::new(&m, &q, &v, 0.0, false);
            let e0 = sim.kinetic_energy();
            let mut prev = e0;
            for _ in 0..300 {
                sim.step();
                let e = sim.kinetic_energy();
                // Damping, limits and (HalfCheetah) springs only take energy out of the motion
                // or store it; kinetic energy never grows beyond the start plus float noise.
                assert!(e <= e0 * 1.02 + 1e-6, "{}: {e} > {e0}", m.id);
                prev = e;
            }
            assert!(
                prev < e0,
                "{}: damping dissipated nothing ({prev} vs {e0})",
                m.id
            );
        }
    }

    #[test]
    fn a_passive_body_dropped_on_the_ground_comes_to_rest() {
        // Hopper's foot alone, dropped from 0.5 m above the floor, tilted.
        let mut m = hopper_model();
        m.bodies.truncate(1);
        m.bodies[0] = BodySpec {
            parent: None,
            ..hopper_model().bodies[3].clone()
        };
        m.joints.clear();
        m.z_ref = 0.0;
        let q = vec![0.0, 0.5, 0.3];
        let mut sim = PlanarSim::new(&m, &q, &[0.0, 0.0, 0.0], -9.81, true);
        for _ in 0..1500 {
            sim.step();
        }
        let b = &sim.world.bodies[sim.handles[0]];
        let (v, w) = (b.linvel(), b.angvel());
        assert!(
            v.length() < 1e-2 && w.abs() < 1e-2,
            "still moving: {v:?} {w}"
        );
        // Resting flat: the capsule axis (through the frame origin) at height r = 0.06.
        let y = b.translation().y;
        assert!((y - 0.06).abs() < 5e-3, "rest height {y}");
        let (mut q2, mut v2) = (Vec::new(), Vec::new());
        sim.state(&m, &mut q2, &mut v2);
        assert!(wrap(2.0 * q2[2]).abs() < 2e-2, "rest angle {}", q2[2]);
    }

    #[test]
    fn hopper_termination_matches_the_health_rule() {
        let mut env = PlanarEnv::hopper();
        env.reset(0);
        let mut steps = 0;
        loop {
            let s = env.step(&Action::Continuous(vec![1.0, -1.0, 1.0])).unwrap();
            steps += 1;
            let (z, a) = (env.qpos()[1], env.qpos()[2]);
            let healthy = z > 0.7 && a.abs() < 0.2;
            assert_eq!(s.terminated, !healthy || !env.info().healthy);
            assert_eq!(
                env.info().reward_survive,
                if s.terminated { 0.0 } else { 1.0 }
            );
            if s.terminated {
                break;
            }
            assert!(steps < 1000, "never terminated");
        }
        assert!(steps > 1 && steps < 200, "{steps}");
    }
}
