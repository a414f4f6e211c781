//! CartPole-v1, after Gymnasium's `classic_control/cartpole.py` (Barto, Sutton & Anderson 1983).
//!
//! Observation `[x, ẋ, θ, θ̇]`; actions `0` (push left) and `1` (push right) with force 10 N;
//! reward `+1` on every step, including the one that terminates; terminated when `|x| > 2.4`
//! or `|θ| > 12°`; Euler integration with `τ = 0.02 s`. Reset draws each state element
//! uniformly from `[-0.05, 0.05]`. The 500-step limit is the registry's [`crate::wrappers::TimeLimit`].
//! From the same state and actions, states, observations, rewards and flags equal Gymnasium
//! 1.4's bit for bit (`envs/tests/gym_parity.rs`).

use crate::env::{validate_action, validate_state, ValidAction};
use crate::{Action, BoxSpace, Env, EnvError, RgbFrame, Space, Step};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const GRAVITY: f64 = 9.8;
const MASS_CART: f64 = 1.0;
const MASS_POLE: f64 = 0.1;
const TOTAL_MASS: f64 = MASS_CART + MASS_POLE;
/// Half the pole's length.
const LENGTH: f64 = 0.5;
const POLE_MASS_LENGTH: f64 = MASS_POLE * LENGTH;
const FORCE_MAG: f64 = 10.0;
const TAU: f64 = 0.02;
const THETA_THRESHOLD: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
const X_THRESHOLD: f64 = 2.4;

/// The cart-pole balancing task (no time limit: wrap it, or use `make("cartpole")`).
#[derive(Debug, Clone)]
pub struct CartPole {
    state: [f64; 4],
    obs_space: BoxSpace,
    act_space: Space,
}

impl Default for CartPole {
    fn default() -> Self {
        Self::new()
    }
}

impl CartPole {
    /// A cart-pole at rest (call `reset` before stepping).
    pub fn new() -> Self {
        // Gymnasium: high = [2·x_thr, f32::MAX, 2·θ_thr, f32::MAX].
        let high = vec![
            (X_THRESHOLD * 2.0) as f32,
            f32::MAX,
            (THETA_THRESHOLD * 2.0) as f32,
            f32::MAX,
        ];
        let low = high.iter().map(|h| -h).collect();
        Self {
            state: [0.0; 4],
            obs_space: BoxSpace::new(low, high),
            act_space: Space::Discrete(2),
        }
    }

    /// The state `[x, ẋ, θ, θ̇]` in `f64` (Gymnasium's `env.unwrapped.state`): what
    /// [`CartPole::set_state`] takes to replay the episode from here exactly.
    pub fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    /// Puts the cart-pole in state `[x, ẋ, θ, θ̇]` (any finite values, as Gymnasium's `state`
    /// assignment: a state past the thresholds terminates on the next step) and returns its
    /// observation.
    ///
    /// # Errors
    /// [`EnvError::StateLength`] unless four values, [`EnvError::InvalidState`] for a
    /// non-finite one.
    pub fn set_state(&mut self, state: &[f64]) -> Result<Vec<f32>, EnvError> {
        validate_state("cartpole", 4, "[x, ẋ, θ, θ̇]", state)?;
        self.state.copy_from_slice(state);
        Ok(self.obs())
    }

    fn obs(&self) -> Vec<f32> {
        self.state.iter().map(|&v| v as f32).collect()
    }
}

impl Env for CartPole {
    fn id(&self) -> &str {
        "cartpole"
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }
    fn action_space(&self) -> &Space {
        &self.act_space
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for s in &mut self.state {
            *s = rng.gen_range(-0.05..0.05);
        }
        self.obs()
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let ValidAction::Index(a) = validate_action("cartpole", &self.act_space, action)? else {
            unreachable!("discrete space yields an index")
        };
        let [x, x_dot, theta, theta_dot] = self.state;
        let force = if a == 1 { FORCE_MAG } else { -FORCE_MAG };
        let (sin, cos) = theta.sin_cos();
        // Squares first, as Gymnasium's `np.square`: `m l · (θ̇²)` rounds differently from
        // `(m l · θ̇) · θ̇`, and the f64 state would drift from Gymnasium's by ~1e-10.
        let temp = (force + POLE_MASS_LENGTH * theta_dot.powi(2) * sin) / TOTAL_MASS;
        let theta_acc = (GRAVITY * sin - cos * temp)
            / (LENGTH * (4.0 / 3.0 - MASS_POLE * cos.powi(2) / TOTAL_MASS));
        let x_acc = temp - POLE_MASS_LENGTH * theta_acc * cos / TOTAL_MASS;
        // Gymnasium's default "euler" integrator.
        self.state = [
            x + TAU * x_dot,
            x_dot + TAU * x_acc,
            theta + TAU * theta_dot,
            theta_dot + TAU * theta_acc,
        ];
        let [x, _, theta, _] = self.state;
        let terminated = !(-X_THRESHOLD..=X_THRESHOLD).contains(&x)
            || !(-THETA_THRESHOLD..=THETA_THRESHOLD).contains(&theta);
        Ok(Step {
            obs: self.obs(),
            reward: 1.0,
            terminated,
            truncated: false,
        })
    }
    fn render(&self) -> RgbFrame {
        let (w, h) = (120usize, 80usize);
        let mut f = RgbFrame::new(w, h, [255, 255, 255]);
        let scale = w as f64 / (2.0 * X_THRESHOLD * 1.2);
        let cx = (self.state[0] * scale + w as f64 / 2.0) as i64;
        let cy = 55i64;
        f.fill_rect(0, cy + 5, w as i64, 1, [0, 0, 0]);
        f.fill_rect(cx - 8, cy - 4, 16, 8, [0, 0, 0]);
        let pole = 2.0 * LENGTH * scale;
        let tip = (
            cx + (pole * self.state[2].sin()) as i64,
            cy - (pole * self.state[2].cos()) as i64,
        );
        f.line((cx, cy), tip, 3, [202, 152, 101]);
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_step_matches_hand_computed_dynamics() {
        let mut env = CartPole::new();
        env.reset(0);
        env.set_state(&[0.0; 4]).unwrap();
        let s = env.step(&Action::Discrete(1)).unwrap();
        // temp = 10/1.1; θ̈ = -temp / (0.5·(4/3 − 0.1/1.1)); ẍ = temp − 0.05·θ̈/1.1.
        let temp = 10.0 / 1.1;
        let theta_acc = -temp / (0.5 * (4.0 / 3.0 - 0.1 / 1.1));
        let x_acc = temp - 0.05 * theta_acc / 1.1;
        assert_eq!(env.state(), vec![0.0, 0.02 * x_acc, 0.0, 0.02 * theta_acc]);
        assert_eq!(s.reward, 1.0);
        assert!(!s.terminated);
    }

    #[test]
    fn always_pushing_right_falls_within_a_few_dozen_steps() {
        let mut env = CartPole::new();
        env.reset(1);
        let mut t = 0;
        loop {
            t += 1;
            if env.step(&Action::Discrete(1)).unwrap().terminated {
                break;
            }
        }
        assert!((5..40).contains(&t), "fell after {t} steps");
    }

    #[test]
    fn state_round_trips_and_bad_states_are_errors() {
        let mut env = CartPole::new();
        env.reset(4);
        for _ in 0..5 {
            env.step(&Action::Discrete(0)).unwrap();
        }
        let s = env.state();
        let next: Vec<_> = (0..5)
            .map(|t| env.step(&Action::Discrete(t % 2)).unwrap())
            .collect();
        let obs = env.set_state(&s).unwrap();
        assert_eq!(env.state(), s);
        assert_eq!(obs, s.iter().map(|&v| v as f32).collect::<Vec<_>>());
        let again: Vec<_> = (0..5)
            .map(|t| env.step(&Action::Discrete(t % 2)).unwrap())
            .collect();
        assert_eq!(again, next);
        let e = env.set_state(&[0.0; 5]).unwrap_err().to_string();
        assert!(e.contains("4 values") && e.contains("got 5"), "{e}");
        let e = env.set_state(&[0.0, f64::INFINITY, 0.0, 0.0]).unwrap_err();
        assert!(e.to_string().contains("element 1 is inf"), "{e}");
        // Past the angle threshold, the next step terminates.
        env.set_state(&[0.0, 0.0, 0.3, 0.0]).unwrap();
        assert!(env.step(&Action::Discrete(0)).unwrap().terminated);
    }
}
