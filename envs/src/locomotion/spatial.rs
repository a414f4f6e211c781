//! The Ant on rapier3d: body building from MuJoCo-style `(qpos, qvel)`, reading the state back,
//! and the env (27-dim observation without contact forces).
//!
//! The Ant is one rapier **multibody** (reduced coordinates, like MuJoCo): the torso is its
//! free-floating root and holds the sphere and the four welded upper legs (MuJoCo welds them
//! with no joint); each `aux_i` (hip, hinge about z) and foot (ankle) is a link joined by a
//! revolute multibody joint with limits. Masses and inertias come from the geoms at density 5
//! (exactly MuJoCo's). Joint damping (1) and armature (1 kg m²) are rapier's per-DoF multibody
//! damping and armature, both in joint space as in MuJoCo, damping solved implicitly.

use super::common::{
    ant_healthy, capsule, clip_unit, clone_world, disc, normal, step_info, uniform, RewardWeights,
    StepInfo, GROUND, LIMB, LIMB_BACK, SKY, TICK, TORSO,
};
use crate::env::{validate_action, validate_state, ValidAction};
use crate::{Action, BoxSpace, Env, EnvError, RgbFrame, Space, Step};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d::math::{Pose3, Rot3 as Quat, Vec3};
use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, Group, InteractionGroups, InteractionTestMode,
    MassProperties, Multibody, MultibodyIndex, PhysicsWorld, RevoluteJointBuilder,
    RigidBodyBuilder, RigidBodyHandle, SpringCoefficients,
};

/// Leg directions `(sx, sy)` of legs 1–4.
const LEGS: [[f32; 2]; 4] = [[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]];
/// Ankle hinge axes (unnormalised) of legs 1–4.
const ANKLE_AXES: [[f32; 2]; 4] = [[-1.0, 1.0], [1.0, 1.0], [-1.0, 1.0], [1.0, 1.0]];
/// Ankle ranges of legs 1–4 (hip ranges are all ±0.524).
const ANKLE_RANGES: [[f32; 2]; 4] = [
    [0.524, 1.222],
    [-1.222, -0.524],
    [-1.222, -0.524],
    [0.524, 1.222],
];
/// Hip range (rad).
const HIP_RANGE: [f32; 2] = [-0.524, 0.524];
/// Torso sphere radius and its height at `qpos0`.
const TORSO_R: f32 = 0.25;
const TORSO_Z: f64 = 0.75;
/// Limb capsule radius.
const LIMB_R: f32 = 0.08;
/// Density of every Ant geom (kg/m³).
const DENSITY: f32 = 5.0;
/// Joint damping (N m s / rad) and armature (kg m²).
const DAMPING: f32 = 1.0;
const ARMATURE: f32 = 1.0;
/// Actuator gear (all eight).
const GEAR: f32 = 150.0;
/// MuJoCo's frame skip (5 steps of 0.01 s: env dt = 0.05 s).
const FRAME_SKIP: usize = 5;
/// rapier steps per env step, and their length: 2 × 0.025 s instead of MuJoCo's 5 × 0.01 s.
/// Measured (thread CPU time, random actions, 10 seeded episodes): 5 × 0.01 s with rapier's
/// default 4 solver iterations runs ~890 steps/s; 5 × 0.01 s with 2 iterations 1.7k steps/s
/// (random return −63 ± 97, length 166 — Gymnasium: −67 ± 110, 163); 5 × 1 iteration 2.7k;
/// 3 × 1 4.6k; **2 × 1 6.4k** (−80 ± 120, length 250); 1 × 1 11k. Each rapier step re-factors
/// the multibody's mass matrix per solver iteration, which dominates the cost.
const RAPIER_STEPS: usize = 2;
const RAPIER_DT: f32 = 0.01 * FRAME_SKIP as f32 / RAPIER_STEPS as f32;
/// Solver iterations per rapier step (rapier's default is 4; see [`RAPIER_STEPS`]).
const SOLVER_ITERATIONS: usize = 1;
/// Action index → qpos joint index (`hip_4, ankle_4, hip_1, ankle_1, …`, §3 of the reference).
const ACTION_TO_JOINT: [usize; 8] = [6, 7, 0, 1, 2, 3, 4, 5];
/// Joint-limit compliance: MuJoCo's `solref (0.02, 1)` is a critically damped spring with
/// time constant 0.02 s, i.e. about 1/(2π · 0.02 · 0.95) ≈ 8.4 Hz (rapier's default, 10⁶ Hz, is
/// rigid: the ankles, which start outside their limits as in MuJoCo, would be kicked in within
/// one step at ~50 rad/s, fast enough for rapier's Coriolis handling to inject momentum).
const LIMIT_SOFTNESS: SpringCoefficients<f32> = SpringCoefficients {
    natural_frequency: 8.4,
    damping_ratio: 1.0,
};

const ROBOT: Group = Group::GROUP_1;
const FLOOR: Group = Group::GROUP_2;

fn dir(i: usize) -> Vec3 {
    Vec3::new(LEGS[i][0], LEGS[i][1], 0.0)
}

fn ankle_axis(i: usize) -> Vec3 {
    Vec3::new(ANKLE_AXES[i][0], ANKLE_AXES[i][1], 0.0).normalize()
}

/// The joint axis (in the parent's frame, world-aligned at `qpos0`) of qpos joint `j`.
fn joint_axis(j: usize) -> Vec3 {
    if j % 2 == 0 {
        Vec3::Z
    } else {
        ankle_axis(j / 2)
    }
}

fn v64(v: Vec3) -> [f64; 3] {
    [f64::from(v.x), f64::from(v.y), f64::from(v.z)]
}

/// Mass properties of capsules from the origin along each `d` (radius 0.08, density 5), plus a
/// sphere of radius 0.25 when `sphere`.
fn body_mass(sphere: bool, ds: &[Vec3]) -> MassProperties {
    let capsules = ds.iter().map(|&d| {
        ColliderBuilder::capsule_from_endpoints(Vec3::ZERO, d, LIMB_R)
            .density(DENSITY)
            .build()
            .mass_properties()
    });
    let ball = sphere.then(|| {
        ColliderBuilder::ball(TORSO_R)
            .density(DENSITY)
            .build()
            .mass_properties()
    });
    ball.into_iter()
        .chain(capsules)
        .reduce(|a, b| a + b)
        .expect("every Ant body has a geom")
}

/// Length of the Ant's exact state (see [`AntSim::raw`]).
pub(crate) const ANT_STATE_LEN: usize = 29;

/// The Ant's rapier world: `handles[0]` the torso, `1 + 2i` aux of leg i, `2 + 2i` its foot;
/// multibody link `k` is body `k`, and qpos joint `j` (hip_1, ankle_1, …) moves link `j + 1`.
pub(crate) struct AntSim {
    /// The rapier world.
    pub world: PhysicsWorld,
    /// Body handles.
    pub handles: Vec<RigidBodyHandle>,
    /// The Ant's multibody.
    multibody: MultibodyIndex,
    /// Generalised-velocity index of each qpos joint's DoF.
    dof: [usize; 8],
}

impl Clone for AntSim {
    fn clone(&self) -> Self {
        Self {
            world: clone_world!(&self.world, rapier3d),
            handles: self.handles.clone(),
            multibody: self.multibody,
            dof: self.dof,
        }
    }
}

impl AntSim {
    /// Builds the world with the Ant at `(qpos, qvel)` (MuJoCo layout: 15 and 14 values; the
    /// quaternion is normalised), gravity `gravity` (z) and a floor at z = 0 when `floor`.
    pub fn new(qpos: &[f64], qvel: &[f64], gravity: f32, floor: bool) -> Self {
        let f = |x: f64| x as f32;
        let q = Quat::from_xyzw(f(qpos[4]), f(qpos[5]), f(qpos[6]), f(qpos[3])).normalize();
        // The root's angular velocity in the world frame, as the multibody keeps it.
        let w = q * Vec3::new(f(qvel[3]), f(qvel[4]), f(qvel[5]));
        let mut raw = [0.0f32; ANT_STATE_LEN];
        raw[..3].copy_from_slice(&[f(qpos[0]), f(qpos[1]), f(qpos[2])]);
        raw[3..7].copy_from_slice(&[q.x, q.y, q.z, q.w]);
        for j in 0..8 {
            raw[7 + j] = f(qpos[7 + j]);
            raw[21 + j] = f(qvel[6 + j]);
        }
        raw[15..18].copy_from_slice(&[f(qvel[0]), f(qvel[1]), f(qvel[2])]);
        raw[18..21].copy_from_slice(&[w.x, w.y, w.z]);
        Self::from_raw(&raw, gravity, floor)
    }

    /// Builds the world with the Ant in its exact multibody state `raw` (see [`AntSim::raw`]).
    pub fn from_raw(raw: &[f32; ANT_STATE_LEN], gravity: f32, floor: bool) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vec3::new(0.0, 0.0, gravity);
        world.integration_parameters.dt = RAPIER_DT;
        world.integration_parameters.num_solver_iterations = SOLVER_ITERATIONS;
        let robot = InteractionGroups::new(ROBOT, FLOOR, InteractionTestMode::And);
        if floor {
            let ground = world.bodies.insert(RigidBodyBuilder::fixed());
            let col = ColliderBuilder::cuboid(5000.0, 5000.0, 1.0)
                .translation(Vec3::new(0.0, 0.0, -1.0))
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
        let p = Vec3::new(raw[0], raw[1], raw[2]);
        let q = Quat::from_xyzw(raw[3], raw[4], raw[5], raw[6]);
        let v = Vec3::new(raw[15], raw[16], raw[17]);
        let w = Vec3::new(raw[18], raw[19], raw[20]);
        let col = |a: Vec3, b: Vec3| {
            ColliderBuilder::capsule_from_endpoints(a, b, LIMB_R)
                .density(0.0)
                .friction(1.0)
                .friction_combine_rule(CoefficientCombineRule::Max)
                .collision_groups(robot)
                .build()
        };
        let body = |mp: MassProperties| {
            RigidBodyBuilder::dynamic()
                .additional_mass_properties(mp)
                .can_sleep(false)
        };
        // Torso: sphere + four welded upper legs, mass from density 5 (COM at the origin, so
        // the root's linear velocity is the torso-origin velocity).
        let legs: Vec<Vec3> = (0..4).map(|i| dir(i) * 0.2).collect();
        let torso = world.bodies.insert(
            body(body_mass(true, &legs))
                .pose(Pose3::from_parts(p, q))
                .linvel(v)
                .angvel(w),
        );
        let sphere = ColliderBuilder::ball(TORSO_R)
            .density(0.0)
            .friction(1.0)
            .friction_combine_rule(CoefficientCombineRule::Max)
            .collision_groups(robot)
            .build();
        world
            .colliders
            .insert_with_parent(sphere, torso, &mut world.bodies);
        for &d in &legs {
            world
                .colliders
                .insert_with_parent(col(Vec3::ZERO, d), torso, &mut world.bodies);
        }
        let mut handles = vec![torso];
        for (i, &ankle_range) in ANKLE_RANGES.iter().enumerate() {
            // aux_i (frame at the hip) and the foot (frame at the ankle); their poses come from
            // the multibody's forward kinematics below.
            let axis = ankle_axis(i);
            let aux = world.bodies.insert(body(body_mass(false, &[dir(i) * 0.2])));
            world.colliders.insert_with_parent(
                col(Vec3::ZERO, dir(i) * 0.2),
                aux,
                &mut world.bodies,
            );
            let foot = world.bodies.insert(body(body_mass(false, &[dir(i) * 0.4])));
            world.colliders.insert_with_parent(
                col(Vec3::ZERO, dir(i) * 0.4),
                foot,
                &mut world.bodies,
            );
            let joint = |axis: Vec3, range: [f32; 2]| {
                RevoluteJointBuilder::new(axis)
                    .local_anchor1(dir(i) * 0.2)
                    .local_anchor2(Vec3::ZERO)
                    .limits(range)
                    .softness(LIMIT_SOFTNESS)
                    .contacts_enabled(false)
            };
            for (parent, child, j) in [
                (torso, aux, joint(Vec3::Z, HIP_RANGE)),
                (aux, foot, joint(axis, ankle_range)),
            ] {
                world
                    .multibody_joints
                    .insert(parent, child, j, true)
                    .expect("the Ant is a tree: every link joins once");
            }
            handles.push(aux);
            handles.push(foot);
        }
        for h in &handles {
            let colliders = &world.colliders;
            world.bodies[*h].recompute_mass_properties_from_colliders(colliders);
        }
        let multibody = world
            .multibody_joints
            .rigid_body_link(torso)
            .expect("the torso is the multibody root")
            .multibody;
        let mb = world
            .multibody_joints
            .get_multibody_mut(multibody)
            .expect("just built");
        let mut dof = [0; 8];
        for (j, d) in dof.iter_mut().enumerate() {
            *d = mb.link(j + 1).expect("nine links").assembly_id();
        }
        // MuJoCo's free joint has no damping or armature (rapier defaults its angular DoFs to
        // 0.1 damping); every hinge has damping 1 and armature 1.
        mb.damping_mut().fill(0.0);
        mb.armature_mut().fill(0.0);
        let mut disp = vec![0.0f32; mb.ndofs()];
        for j in 0..8 {
            mb.damping_mut()[dof[j]] = DAMPING;
            mb.armature_mut()[dof[j]] = ARMATURE;
            disp[dof[j]] = raw[7 + j];
        }
        // Joint angles as displacements from the zero pose, then the generalised velocities:
        // root linear (world) and angular (world), then the joint rates.
        mb.apply_displacements(&disp);
        {
            let mut vel = mb.generalized_velocity_mut();
            for k in 0..3 {
                vel[k] = v[k];
                vel[3 + k] = w[k];
            }
            for j in 0..8 {
                vel[dof[j]] = raw[21 + j];
            }
        }
        mb.forward_kinematics(&world.bodies, true);
        mb.update_rigid_bodies(&mut world.bodies, true);
        Self {
            world,
            handles,
            multibody,
            dof,
        }
    }

    fn mb(&self) -> &Multibody {
        self.world
            .multibody_joints
            .get_multibody(self.multibody)
            .expect("the Ant's multibody lives as long as the world")
    }

    /// The exact multibody state, rapier's own `f32` values: torso position (3) and rotation
    /// quaternion `x, y, z, w` (4), the 8 joint angles (qpos order), the root's linear and
    /// angular velocity (world frame, 3 + 3) and the 8 joint rates.
    pub fn raw(&self) -> [f32; ANT_STATE_LEN] {
        let mut raw = [0.0f32; ANT_STATE_LEN];
        let t = &self.world.bodies[self.handles[0]];
        let (p, q) = (t.translation(), *t.rotation());
        raw[..7].copy_from_slice(&[p.x, p.y, p.z, q.x, q.y, q.z, q.w]);
        let mb = self.mb();
        let vel = mb.generalized_velocity();
        for j in 0..8 {
            raw[7 + j] = mb.link(j + 1).expect("nine links").joint().coords()[3];
            raw[21 + j] = vel[self.dof[j]];
        }
        for k in 0..6 {
            raw[15 + k] = vel[k];
        }
        raw
    }

    /// `(qpos, qvel)` in MuJoCo's layout (15 and 14 values; angular velocity in the body frame).
    pub fn state(&self, qpos: &mut Vec<f64>, qvel: &mut Vec<f64>) {
        qpos.clear();
        qvel.clear();
        let t = &self.world.bodies[self.handles[0]];
        let (p, q) = (t.translation(), *t.rotation());
        qpos.extend(v64(p));
        qpos.extend([q.w, q.x, q.y, q.z].map(f64::from));
        let mb = self.mb();
        let vel = mb.generalized_velocity();
        let v = Vec3::new(vel[0], vel[1], vel[2]);
        let w = Vec3::new(vel[3], vel[4], vel[5]);
        qvel.extend(v64(v));
        qvel.extend(v64(q.inverse() * w));
        for j in 0..8 {
            let link = mb.link(j + 1).expect("nine links");
            // A revolute joint's one free coordinate is its angle about the joint's local x.
            qpos.push(f64::from(link.joint().coords()[3]));
            qvel.push(f64::from(vel[self.dof[j]]));
        }
    }

    /// Applies actuator torques `gear · a[k]` about the current joint axes as equal and
    /// opposite torques on child and parent: through the multibody's Jacobian this is exactly a
    /// generalised force on that joint's DoF (the ancestors' angular columns cancel). Call
    /// before every physics step: the axes move, and rapier keeps user torques between steps.
    pub fn set_torques(&mut self, a: &[f32]) {
        for h in &self.handles {
            self.world.bodies[*h].reset_torques(false);
        }
        for (k, &ak) in a.iter().enumerate() {
            let j = ACTION_TO_JOINT[k];
            let (parent, child) = if j % 2 == 0 {
                (self.handles[0], self.handles[1 + j])
            } else {
                (self.handles[j], self.handles[1 + j])
            };
            let tau = (*self.world.bodies[parent].rotation() * joint_axis(j)) * (GEAR * ak);
            self.world.bodies[child].add_torque(tau, false);
            self.world.bodies[parent].add_torque(-tau, false);
        }
    }

    /// One rapier step of [`RAPIER_DT`].
    pub fn step(&mut self) {
        self.world.step();
    }

    /// Total linear momentum and angular momentum about the origin.
    #[cfg(test)]
    pub fn momentum(&self) -> (Vec3, Vec3) {
        let (mut p, mut l) = (Vec3::ZERO, Vec3::ZERO);
        for h in &self.handles {
            let b = &self.world.bodies[*h];
            let mv = b.linvel() * b.mass();
            p += mv;
            let inertia = b.mass_properties().effective_world_inv_inertia;
            let i_w = inertia.inverse_unchecked() * b.angvel();
            l += b.center_of_mass().cross(mv) + i_w;
        }
        (p, l)
    }

    /// Total kinetic energy of the bodies (armature rotors excluded).
    #[cfg(test)]
    pub fn kinetic_energy(&self) -> f64 {
        self.handles
            .iter()
            .map(|h| f64::from(self.world.bodies[*h].kinetic_energy()))
            .sum()
    }

    /// Capsules in world coordinates `(a, b, body index)` (limbs only; the torso sphere is at
    /// body 0's translation).
    fn limbs(&self) -> Vec<(Vec3, Vec3, usize)> {
        let mut out = Vec::new();
        let t = self.world.bodies[self.handles[0]].position();
        for i in 0..4 {
            out.push((
                t.transform_point(Vec3::ZERO),
                t.transform_point(dir(i) * 0.2),
                0,
            ));
            for (k, len) in [(1 + 2 * i, 0.2), (2 + 2 * i, 0.4)] {
                let b = self.world.bodies[self.handles[k]].position();
                out.push((
                    b.transform_point(Vec3::ZERO),
                    b.transform_point(dir(i) * len),
                    k,
                ));
            }
        }
        out
    }
}

/// Ant-v5 with a 27-dim observation (no contact forces, so no contact cost — the spec's Ant
/// row): `z, quaternion (w,x,y,z), 8 joint angles (hip_1, ankle_1, …, hip_4, ankle_4), torso
/// linear velocity (world), angular velocity (body frame), 8 joint rates`.
///
/// Reward `v_x + 1·[healthy] − 0.5·Σa²` (raw action); terminates when unhealthy
/// ([`super::ant_healthy`]). Actions outside `[−1, 1]` are clipped for the physics.
///
/// A `clone` continues bit for bit as the original, mid-episode too (see
/// [`super::PlanarEnv`]).
#[derive(Clone)]
pub struct AntEnv {
    sim: AntSim,
    obs_space: BoxSpace,
    act_space: Space,
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    clipped: Vec<f32>,
    info: StepInfo,
}

/// Ant's reward weights (Gymnasium v5 defaults; contact cost left out with the contact forces).
pub const ANT_WEIGHTS: RewardWeights = RewardWeights {
    forward: 1.0,
    healthy: 1.0,
    ctrl: 0.5,
};

impl Default for AntEnv {
    fn default() -> Self {
        Self::new()
    }
}

impl AntEnv {
    /// The Ant at `qpos0` (call `reset` before stepping).
    pub fn new() -> Self {
        let (q, v) = (Self::qpos0(), vec![0.0; 14]);
        Self {
            sim: AntSim::new(&q, &v, -9.81, true),
            obs_space: BoxSpace::uniform(f32::NEG_INFINITY, f32::INFINITY, &[27]),
            act_space: Space::Box(BoxSpace::uniform(-1.0, 1.0, &[8])),
            qpos: q,
            qvel: v,
            clipped: Vec::new(),
            info: StepInfo::default(),
        }
    }

    /// `qpos0 = [0, 0, 0.75, 1, 0, 0, 0, 0×8]` (ankles start outside their limits, as in MuJoCo).
    pub fn qpos0() -> Vec<f64> {
        let mut q = vec![0.0; 15];
        q[2] = TORSO_Z;
        q[3] = 1.0;
        q
    }

    /// The reward terms of the last step.
    pub fn info(&self) -> &StepInfo {
        &self.info
    }

    /// Current generalised positions (15).
    pub fn qpos(&self) -> &[f64] {
        &self.qpos
    }

    /// Current generalised velocities (14; angular velocity in the body frame).
    pub fn qvel(&self) -> &[f64] {
        &self.qvel
    }

    /// The env step (s).
    pub fn dt(&self) -> f64 {
        0.01 * FRAME_SKIP as f64
    }

    /// The exact simulator state, what [`AntEnv::set_state`] takes (29 values, rapier's `f32`
    /// values widened exactly): torso position `x, y, z`, torso quaternion `x, y, z, w`, the 8
    /// joint angles (hip_1, ankle_1, …, as [`AntEnv::qpos`]), the torso's linear and angular
    /// velocity in the **world** frame, and the 8 joint rates. The Ant is one multibody in
    /// reduced coordinates, so this is MuJoCo's `(qpos, qvel)` but for the quaternion's order
    /// and the angular velocity's frame ([`AntEnv::qvel`] gives it in the body frame).
    pub fn state(&self) -> Vec<f64> {
        self.sim.raw().iter().map(|&x| f64::from(x)).collect()
    }

    /// Puts the Ant in state `state` (laid out as [`AntEnv::state`]; values are rounded to
    /// `f32`, rapier's precision) and returns its observation.
    ///
    /// The rapier world is rebuilt, as `reset` builds it, so the physics continues bit for bit
    /// as from a `reset` into the same state, and `state()` returns `state` again. Rapier's
    /// contact caches are not part of the state (see [`super::PlanarEnv::set_state`]; for the
    /// Ant the next observation after a mid-episode restore differs by up to 7e-3); `clone()`
    /// the env to continue exactly from mid-episode.
    ///
    /// # Errors
    /// [`EnvError::StateLength`] for a wrong length; [`EnvError::InvalidState`] for a
    /// non-finite value or a quaternion not of unit length.
    pub fn set_state(&mut self, state: &[f64]) -> Result<Vec<f32>, EnvError> {
        validate_state(
            "ant",
            ANT_STATE_LEN,
            "torso xyz, quaternion xyzw, 8 joint angles, world linear and angular velocity, 8 joint rates",
            state,
        )?;
        let raw: [f32; ANT_STATE_LEN] = std::array::from_fn(|k| state[k] as f32);
        if !Quat::from_xyzw(raw[3], raw[4], raw[5], raw[6]).is_normalized() {
            return Err(EnvError::InvalidState {
                env: "ant".into(),
                index: 3,
                value: state[3],
                reason: "the torso quaternion (elements 3..7) must have unit length",
            });
        }
        self.sim = AntSim::from_raw(&raw, -9.81, true);
        self.sim.state(&mut self.qpos, &mut self.qvel);
        self.info = StepInfo {
            x_position: self.qpos[0],
            y_position: self.qpos[1],
            healthy: ant_healthy(&self.qpos, &self.qvel),
            ..StepInfo::default()
        };
        Ok(self.obs())
    }

    fn obs(&self) -> Vec<f32> {
        self.qpos[2..]
            .iter()
            .chain(&self.qvel)
            .map(|&x| x as f32)
            .collect()
    }
}

impl Env for AntEnv {
    fn id(&self) -> &str {
        "ant"
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }
    fn action_space(&self) -> &Space {
        &self.act_space
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut q = Self::qpos0();
        q.iter_mut().for_each(|x| *x += uniform(&mut rng, 0.1));
        let v: Vec<f64> = (0..14).map(|_| normal(&mut rng, 0.1)).collect();
        self.sim = AntSim::new(&q, &v, -9.81, true);
        self.sim.state(&mut self.qpos, &mut self.qvel);
        self.info = StepInfo {
            x_position: self.qpos[0],
            y_position: self.qpos[1],
            healthy: true,
            ..StepInfo::default()
        };
        self.obs()
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let ValidAction::Vector(raw) = validate_action("ant", &self.act_space, action)? else {
            unreachable!("box space yields a vector")
        };
        clip_unit(raw, &mut self.clipped);
        let (x0, y0) = (self.qpos[0], self.qpos[1]);
        for _ in 0..RAPIER_STEPS {
            self.sim.set_torques(&self.clipped);
            self.sim.step();
        }
        self.sim.state(&mut self.qpos, &mut self.qvel);
        let healthy = ant_healthy(&self.qpos, &self.qvel);
        self.info = step_info(
            &ANT_WEIGHTS,
            (x0, y0),
            (self.qpos[0], self.qpos[1]),
            self.dt(),
            raw,
            healthy,
        );
        Ok(Step {
            obs: self.obs(),
            reward: self.info.reward(),
            terminated: !healthy,
            truncated: false,
        })
    }
    /// An oblique view: x to the right, z up, y receding up-right at half scale.
    fn render(&self) -> RgbFrame {
        const W: usize = 200;
        const H: usize = 150;
        let (ground_px, s) = (115.0, 70.0);
        let (cx, cy) = (self.qpos[0], self.qpos[1]);
        let proj = |p: Vec3| {
            let (x, y, z) = (f64::from(p.x) - cx, f64::from(p.y) - cy, f64::from(p.z));
            (
                W as f64 / 2.0 + (x + 0.35 * y) * s,
                ground_px - (z + 0.35 * y) * s,
            )
        };
        let mut f = RgbFrame::new(W, H, SKY);
        f.fill_rect(0, 70, W as i64, H as i64, GROUND);
        // Floor grid lines every 0.5 m along x, so motion shows.
        let first = ((cx - 2.0) / 0.5).floor() as i64;
        for k in first..first + 10 {
            let x = k as f32 * 0.5;
            let a = proj(Vec3::new(x, cy as f32 - 1.5, 0.0));
            let b = proj(Vec3::new(x, cy as f32 + 1.5, 0.0));
            f.line((a.0 as i64, a.1 as i64), (b.0 as i64, b.1 as i64), 1, TICK);
        }
        let mut limbs = self.sim.limbs();
        // Far (large y) first.
        limbs.sort_by(|a, b| (b.0.y + b.1.y).total_cmp(&(a.0.y + a.1.y)));
        let torso = self.world_torso();
        let r = f64::from(LIMB_R) * s;
        let mut torso_drawn = false;
        for (a, b, k) in limbs {
            if !torso_drawn && (a.y + b.y) / 2.0 < torso.y {
                let c = proj(torso);
                disc(&mut f, c.0, c.1, f64::from(TORSO_R) * s, TORSO);
                torso_drawn = true;
            }
            let color = if (a.y + b.y) / 2.0 > torso.y {
                LIMB_BACK
            } else {
                LIMB
            };
            let _ = k;
            capsule(&mut f, proj(a), proj(b), r, color);
        }
        if !torso_drawn {
            let c = proj(torso);
            disc(&mut f, c.0, c.1, f64::from(TORSO_R) * s, TORSO);
        }
        f
    }
}

impl AntEnv {
    fn world_torso(&self) -> Vec3 {
        self.sim.world.bodies[self.sim.handles[0]].translation()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masses_match_the_reference() {
        let sim = AntSim::new(&AntEnv::qpos0(), &[0.0; 14], -9.81, true);
        let total: f32 = sim
            .handles
            .iter()
            .map(|h| sim.world.bodies[*h].mass())
            .sum();
        assert!((total - 0.9109).abs() < 1e-3, "total mass {total}");
        let foot = sim.world.bodies[sim.handles[2]].mass();
        assert!((foot - 0.06759).abs() < 1e-4, "foot mass {foot}");
    }

    #[test]
    fn state_round_trips_through_the_rapier_world() {
        let mut q = AntEnv::qpos0();
        let axis = Vec3::new(0.3, -0.2, 0.9).normalize();
        let rot = Quat::from_axis_angle(axis, 0.4);
        q[3..7].copy_from_slice(&[rot.w, rot.x, rot.y, rot.z].map(f64::from));
        for i in 0..4 {
            q[7 + 2 * i] = 0.1 * (i as f64) - 0.2;
            q[8 + 2 * i] = f64::from(ANKLE_RANGES[i][0] + ANKLE_RANGES[i][1]) / 2.0;
        }
        let v: Vec<f64> = (0..14).map(|i| 0.2 * i as f64 - 1.0).collect();
        let sim = AntSim::new(&q, &v, -9.81, true);
        let (mut q2, mut v2) = (Vec::new(), Vec::new());
        sim.state(&mut q2, &mut v2);
        for i in 0..15 {
            assert!(
                (q[i] - q2[i]).abs() < 1e-5,
                "qpos[{i}] {} vs {}",
                q[i],
                q2[i]
            );
        }
        for i in 0..14 {
            assert!(
                (v[i] - v2[i]).abs() < 1e-4,
                "qvel[{i}] {} vs {}",
                v[i],
                v2[i]
            );
        }
    }

    fn mid_range() -> Vec<f64> {
        let mut q = AntEnv::qpos0();
        for i in 0..4 {
            q[8 + 2 * i] = f64::from(ANKLE_RANGES[i][0] + ANKLE_RANGES[i][1]) / 2.0;
        }
        q
    }

    /// Bang-bang ±150 N m in zero gravity for 10 s: the limits hold (unlimited, the joints
    /// would turn tens of radians).
    #[test]
    fn limits_hold_under_bang_bang_torques() {
        let mut sim = AntSim::new(&mid_range(), &[0.0; 14], 0.0, false);
        let (mut qp, mut qv) = (Vec::new(), Vec::new());
        for k in 0..200 {
            let a: Vec<f32> = (0..8)
                .map(|i| if (k / 25 + i) % 2 == 0 { 1.0 } else { -1.0 })
                .collect();
            sim.set_torques(&a);
            sim.step();
            sim.state(&mut qp, &mut qv);
            // Soft limits (MuJoCo-like compliance) overshoot by up to ~0.2 rad when 150 N m
            // slams a joint into its stop.
            for i in 0..4 {
                let (hip, ankle) = (qp[7 + 2 * i] as f32, qp[8 + 2 * i] as f32);
                assert!(hip.abs() < 0.524 + 0.25, "step {k}: hip_{} = {hip}", i + 1);
                let [lo, hi] = ANKLE_RANGES[i];
                assert!(
                    ankle > lo - 0.25 && ankle < hi + 0.25,
                    "step {k}: ankle_{} = {ankle}",
                    i + 1
                );
            }
        }
        assert!(qp.iter().chain(&qv).all(|x| x.is_finite()));
    }

    /// Internal torques that keep the joints inside their limits leave the total momentum at
    /// zero (see the module docs for the limit case).
    #[test]
    fn internal_torques_conserve_momentum() {
        let mut sim = AntSim::new(&mid_range(), &[0.0; 14], 0.0, false);
        let mut max = (0.0f32, 0.0f32);
        for k in 0..40 {
            let a: Vec<f32> = (0..8)
                .map(|i| if (k / 10 + i) % 2 == 0 { 0.02 } else { -0.02 })
                .collect();
            sim.set_torques(&a);
            sim.step();
            let (p, l) = sim.momentum();
            max = (max.0.max(p.length()), max.1.max(l.length()));
        }
        assert!(max.0 < 1e-3 && max.1 < 1e-3, "momentum {max:?}");
        // 3 N m on 1 kg m² of armature, reversed every 0.25 s: the joints swing at ~0.2 rad/s.
        let (mut qp, mut qv) = (Vec::new(), Vec::new());
        sim.state(&mut qp, &mut qv);
        let fastest = qv[6..].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(fastest > 0.1, "the torques did nothing: {fastest}");
        assert!(sim.kinetic_energy() > 0.0);
    }

    #[test]
    fn dropped_ant_comes_to_rest_on_the_floor() {
        let mut sim = AntSim::new(&mid_range(), &[0.0; 14], -9.81, true);
        for _ in 0..120 {
            sim.world.step();
        }
        let ke = sim.kinetic_energy();
        let z = sim.world.bodies[sim.handles[0]].translation().z;
        assert!(ke < 2e-3, "kinetic energy after 3 s: {ke}");
        let (mut qp, mut qv) = (Vec::new(), Vec::new());
        sim.state(&mut qp, &mut qv);
        // Nearly at rest: the legs keep sagging slowly, as in MuJoCo (reference §5).
        assert!(qv.iter().all(|v| v.abs() < 5e-2), "still moving: {qv:?}");
        assert!(z > 0.2 && z < 0.75, "torso z {z}");
    }
}
