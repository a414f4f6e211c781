//! Classic-control sanity envs with Gymnasium's exact dynamics: CartPole-v1 and Pendulum-v1.
//!
//! They are small and fast, so the agents' own tests can train on them in seconds. Both keep
//! their state in `f64` (as Gymnasium's NumPy code does) and emit `f32` observations.

mod cartpole;
mod pendulum;

pub use cartpole::CartPole;
pub use pendulum::Pendulum;

use crate::wrappers::{OrderEnforcing, TimeLimit};
use crate::Env;

/// Env ids this module provides.
pub const IDS: &[&str] = &["cartpole", "pendulum"];

/// Builds classic-control env `id` with its wrappers, or `None` if `id` is not one of [`IDS`].
///
/// `cartpole` is CartPole-v1 (time limit 500), `pendulum` is Pendulum-v1 (time limit 200),
/// both behind [`OrderEnforcing`].
pub fn make(id: &str) -> Option<Box<dyn Env>> {
    match id {
        "cartpole" => Some(Box::new(OrderEnforcing::new(TimeLimit::new(
            CartPole::new(),
            500,
        )))),
        "pendulum" => Some(Box::new(OrderEnforcing::new(TimeLimit::new(
            Pendulum::new(),
            200,
        )))),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::check_env;

    #[test]
    fn classic_envs_pass_check_env() {
        for id in IDS {
            let mut env = make(id).unwrap();
            assert_eq!(env.id(), *id);
            for seed in [0, 1, 42] {
                check_env(&mut env, seed, 600).unwrap_or_else(|e| panic!("{e}"));
            }
        }
    }

    #[test]
    fn time_limits_truncate() {
        use crate::{Action, Step};
        let mut env = make("pendulum").unwrap();
        env.reset(3);
        let mut last = None;
        for t in 0..200 {
            let s: Step = env.step(&Action::Continuous(vec![0.0])).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.truncated, t == 199);
            last = Some(s);
        }
        assert!(last.unwrap().truncated);
    }
}
