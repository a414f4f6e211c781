//! Pendulum-v1, after Gymnasium's `classic_control/pendulum.py`.
//!
//! Observation `[cos θ, sin θ, θ̇]`; one torque in `[-2, 2]` (finite actions outside are
//! clipped, as Gymnasium does); reward `−(θ̂² + 0.1 θ̇² + 0.001 u²)` with `θ̂` the angle
//! normalised to `[-π, π)`; never terminates (the registry's time limit is 200 steps);
//! `g = 10`, `m = l = 1`, `dt = 0.05`, `|θ̇| ≤ 8`. Reset draws `θ ∈ [-π, π]`, `θ̇ ∈ [-1, 1]`.

use crate::env::{validate_action, ValidAction};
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
        let u = f64::from(v[0]).clamp(-MAX_TORQUE, MAX_TORQUE);
        let (th, thdot) = (self.th, self.thdot);
        let costs = angle_normalize(th).powi(2) + 0.1 * thdot * thdot + 0.001 * u * u;
        let newthdot = (thdot + (3.0 * G / (2.0 * L) * th.sin() + 3.0 / (M * L * L) * u) * DT)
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
        env.th = 1.0;
        env.thdot = 0.5;
        let s = env.step(&Action::Continuous(vec![3.0])).unwrap(); // clipped to 2
        let newthdot: f64 = 0.5 + (15.0 * 1.0f64.sin() + 3.0 * 2.0) * 0.05;
        assert_eq!(env.thdot, newthdot);
        assert_eq!(env.th, 1.0 + newthdot * 0.05);
        assert_eq!(s.reward, -(1.0 + 0.1 * 0.25 + 0.001 * 4.0));
        assert_eq!(angle_normalize(3.0 * PI), -PI);
        assert!((angle_normalize(-0.5) + 0.5).abs() < 1e-12);
    }
}
