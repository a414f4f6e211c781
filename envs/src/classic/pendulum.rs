//! Pendulum-v1, after Gymnasium's `classic_control/pendulum.py`.
//!
//! Observation `[cos θ, sin θ, θ̇]`; one torque in `[-2, 2]` (finite actions outside are
//! clipped, as Gymnasium does); reward `−(θ̂² + 0.1 θ̇² + 0.001 u²)` with `θ̂` the angle
//! normalised to `[-π, π)`; never terminates (the registry's time limit is 200 steps);
//! `g = 10`, `m = l = 1`, `dt = 0.05`, `|θ̇| ≤ 8`. Reset draws `θ ∈ [-π, π]`, `θ̇ ∈ [-1, 1]`.
//!
//! Gymnasium 1.4 under NumPy 2 keeps the clipped torque `u` a float32 scalar, so `0.001 u²` and
//! `3/(m l²) · u` are float32 products there (NumPy 2 casts the Python-float factor down to the
//! array's type), widened to float64 only when added to the float64 terms; this file does the
//! same. `envs/tests/gym_parity.rs` replays Gymnasium trajectories bit for bit (doing those
//! products in f64 drifted 1.07e-4 from Gymnasium in θ̇ within 200 steps).

use crate::env::{validate_action, validate_state, ValidAction};
use crate::{Action, BoxSpace, Env, EnvError, RgbFrame, Space, Step};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f64 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;

/// The inverted-pendulum swing-up task (no time limit: wrap it, or use `make("pendulum")`).
#[derive(Debug, Clone)]
pub struct Pendulum {
    th: f64,
    thdot: f64,
    obs_space: BoxSpace,
    act_space: Space,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

/// `((x + π) mod 2π) − π`, with a non-negative modulo as in Python.
fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    /// A pendulum hanging down at rest (call `reset` before stepping).
    pub fn new() -> Self {
        Self {
            th: 0.0,
            thdot: 0.0,
            obs_space: BoxSpace::new(vec![-1.0, -1.0, -8.0], vec![1.0, 1.0, 8.0]),
            act_space: Space::Box(BoxSpace::uniform(
                -MAX_TORQUE as f32,
                MAX_TORQUE as f32,
                &[1],
            )),
        }
    }

    /// The state `[θ, θ̇]` (Gymnasium's `env.unwrapped.state`): what [`Pendulum::set_state`]
    /// takes to replay the episode from here exactly.
    pub fn state(&self) -> Vec<f64> {
        vec![self.th, self.thdot]
    }

    /// Puts the pendulum in state `[θ, θ̇]` (any finite values, as Gymnasium's `state`
    /// assignment; `θ̇` is not clipped until the next step) and returns its observation.
    ///
    /// # Errors
    /// [`EnvError::StateLength`] unless two values, [`EnvError::InvalidState`] for a non-finite one.
    pub fn set_state(&mut self, state: &[f64]) -> Result<Vec<f32>, EnvError> {
        validate_state("pendulum", 2, "[θ, θ̇]", state)?;
        (self.th, self.thdot) = (state[0], state[1]);
        Ok(self.obs())
    }

    fn obs(&self) -> Vec<f32> {
        vec![
            self.th.cos() as f32,
            self.th.sin() as f32,
            self.thdot as f32,
        ]
    }
}

impl Env for Pendulum {
    fn id(&self) -> &str {
        "pendulum"
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }
    fn action_space(&self) -> &Space {
        &self.act_space
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.th = rng.gen_range(-PI..=PI);
        self.thdot = rng.gen_range(-1.0..=1.0);
        self.obs()
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let ValidAction::Vector(v) = validate_action("pendulum", &self.act_space, action)? else {
            unreachable!("box space yields a vector")
        };
        // `u`, `0.001 u²` and `3/(m l²) u` in f32, as Gymnasium's NumPy 2 code (module docs).
        let u = v[0].clamp(-MAX_TORQUE as f32, MAX_TORQUE as f32);
        let ctrl_cost = f64::from(0.001 * (u * u));
        let torque_acc = f64::from((3.0 / (M * L * L)) as f32 * u);
        let (th, thdot) = (self.th, self.thdot);
        let costs = angle_normalize(th).powi(2) + 0.1 * thdot.powi(2) + ctrl_cost;
        let newthdot = (thdot + (3.0 * G / (2.0 * L) * th.sin() + torque_acc) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.th = th + newthdot * DT;
        self.thdot = newthdot;
        Ok(Step {
            obs: self.obs(),
            reward: -costs,
            terminated: false,
            truncated: false,
        })
    }
    fn render(&self) -> RgbFrame {
        let mut f = RgbFrame::new(80, 80, [255, 255, 255]);
        let (cx, cy, r) = (40i64, 40i64, 30.0);
        // θ = 0 is upright.
        let tip = (
            cx + (r * self.th.sin()) as i64,
            cy - (r * self.th.cos()) as i64,
        );
        f.line((cx, cy), tip, 3, [204, 77, 77]);
        f.fill_rect(cx - 1, cy - 1, 3, 3, [0, 0, 0]);
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_step_matches_gymnasium_formula() {
        let mut env = Pendulum::new();
        env.reset(0);
        env.set_state(&[1.0, 0.5]).unwrap();
        let s = env.step(&Action::Continuous(vec![3.0])).unwrap(); // clipped to 2
        let newthdot: f64 = 0.5 + (15.0 * 1.0f64.sin() + 3.0 * 2.0) * 0.05;
        assert_eq!(env.state(), vec![1.0 + newthdot * 0.05, newthdot]);
        // 0.001 · u² is a float32 product (0.001f32 · 4 = 0.004000000189989805).
        assert_eq!(s.reward, -(1.0 + 0.1 * 0.25 + 0.004000000189989805));
        assert_eq!(angle_normalize(3.0 * PI), -PI);
        assert!((angle_normalize(-0.5) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn float32_torque_differs_from_float64_where_gymnasium_says() {
        // 3 · 1.7f32 needs more than f32's 24 bits: rounded in f32 (as Gymnasium) it is
        // 5.100000381469727, in f64 5.1000001430511475, and θ̇ differs after one step.
        let mut env = Pendulum::new();
        env.set_state(&[0.0, 0.0]).unwrap();
        env.step(&Action::Continuous(vec![1.7])).unwrap();
        assert_eq!(env.state()[1], 5.100000381469727 * 0.05);
        assert_ne!(env.state()[1], 3.0 * f64::from(1.7f32) * 0.05);
    }

    #[test]
    fn state_round_trips_and_bad_states_are_errors() {
        let mut env = Pendulum::new();
        env.reset(9);
        let s = env.state();
        let a = Action::Continuous(vec![0.7]);
        let next = env.step(&a).unwrap();
        assert_eq!(env.set_state(&s).unwrap(), env.reset(9));
        assert_eq!(env.state(), s);
        assert_eq!(env.step(&a).unwrap(), next);
        let s = env.state();
        let e = env.set_state(&[1.0]).unwrap_err().to_string();
        assert!(e.contains("2 values") && e.contains("got 1"), "{e}");
        let e = env.set_state(&[1.0, f64::NAN]).unwrap_err().to_string();
        assert!(e.contains("element 1 is NaN"), "{e}");
        assert_eq!(env.state(), s, "a rejected state leaves the env as it was");
    }
}
