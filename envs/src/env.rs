//! The [`Env`] trait and the values that cross it.

use crate::{BoxSpace, EnvError, RgbFrame, Space};

/// An action: an index for `Discrete` spaces, a vector for `Box` spaces.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// An index in `0..n`.
    Discrete(usize),
    /// A vector with the action space's shape.
    Continuous(Vec<f32>),
}

impl Action {
    /// The index of a discrete action.
    ///
    /// # Panics
    /// On a continuous action (a programmer error: the caller checked the space).
    pub fn index(&self) -> usize {
        match self {
            Action::Discrete(i) => *i,
            Action::Continuous(_) => panic!("Action::index on a continuous action"),
        }
    }
}

/// What one `step` returns.
///
/// `terminated` means the MDP reached a terminal state (no bootstrap); `truncated` means the
/// episode was cut from outside the MDP, usually by a [`crate::wrappers::TimeLimit`]
/// (bootstrap from `obs`). The two are never merged here.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The next observation, flat, laid out as the observation space's shape.
    pub obs: Vec<f32>,
    /// The reward of this transition.
    pub reward: f64,
    /// The episode ended in a terminal state of the MDP.
    pub terminated: bool,
    /// The episode was cut short (time limit) in a non-terminal state.
    pub truncated: bool,
}

impl Step {
    /// True when the episode is over for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// An environment with Gymnasium semantics.
///
/// Contract:
/// - `reset(seed)` starts an episode whose randomness is entirely determined by `seed`: the same
///   seed and the same actions give a bit-identical trajectory on the same machine.
/// - `step` may only follow a `reset` and not an ended episode (the
///   [`crate::wrappers::OrderEnforcing`] wrapper turns misuse into a panic with a message).
/// - Observations lie in `observation_space()`, are finite, and have its length.
/// - Bad actions (wrong kind, wrong length, NaN) are an [`EnvError`], never a silent clamp;
///   out-of-range finite actions of `Box` spaces are clipped, as each env documents.
pub trait Env: Send {
    /// The env's registry id, e.g. `"gridworld-prop1"`.
    fn id(&self) -> &str;
    /// The space observations live in.
    fn observation_space(&self) -> &BoxSpace;
    /// The space actions are drawn from.
    fn action_space(&self) -> &Space;
    /// Starts a new episode seeded by `seed` and returns its first observation.
    fn reset(&mut self, seed: u64) -> Vec<f32>;
    /// Advances the episode by one agent step.
    ///
    /// # Errors
    /// [`EnvError::ActionMismatch`] or [`EnvError::NonFiniteAction`] for a bad action.
    fn step(&mut self, action: &Action) -> Result<Step, EnvError>;
    /// Draws the current state as an RGB frame (for figures and filmstrips).
    fn render(&self) -> RgbFrame;
}

impl<E: Env + ?Sized> Env for Box<E> {
    fn id(&self) -> &str {
        (**self).id()
    }
    fn observation_space(&self) -> &BoxSpace {
        (**self).observation_space()
    }
    fn action_space(&self) -> &Space {
        (**self).action_space()
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        (**self).reset(seed)
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        (**self).step(action)
    }
    fn render(&self) -> RgbFrame {
        (**self).render()
    }
}

/// Checks `action` against `space` for env `env`; shared by every env's `step`, and public so
/// that envs defined outside the crate reject bad actions the same way ([`crate::check_env`]
/// requires it).
///
/// Returns the action's vector for `Box` spaces (not yet clipped) or its index.
///
/// # Errors
/// As [`Env::step`].
pub fn validate_action<'a>(
    env: &str,
    space: &Space,
    action: &'a Action,
) -> Result<ValidAction<'a>, EnvError> {
    let mismatch = || EnvError::ActionMismatch {
        env: env.to_string(),
        action: format!("{action:?}"),
        space: format!("{space:?}"),
    };
    match (space, action) {
        (Space::Discrete(n), Action::Discrete(i)) if i < n => Ok(ValidAction::Index(*i)),
        (Space::Box(b), Action::Continuous(v)) if v.len() == b.len() => {
            if let Some((index, &value)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return Err(EnvError::NonFiniteAction {
                    env: env.to_string(),
                    index,
                    value,
                });
            }
            Ok(ValidAction::Vector(v))
        }
        _ => Err(mismatch()),
    }
}

/// Checks a state given to an env's `set_state`: `expected` values (laid out as `layout`), all
/// finite; shared by every env with a settable state.
///
/// # Errors
/// [`EnvError::StateLength`] or [`EnvError::InvalidState`].
pub(crate) fn validate_state(
    env: &str,
    expected: usize,
    layout: &'static str,
    state: &[f64],
) -> Result<(), EnvError> {
    if state.len() != expected {
        return Err(EnvError::StateLength {
            env: env.to_string(),
            expected,
            found: state.len(),
            layout,
        });
    }
    match state.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(EnvError::InvalidState {
            env: env.to_string(),
            index,
            value: state[index],
            reason: "states must be finite",
        }),
        None => Ok(()),
    }
}

/// An action that passed [`validate_action`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ValidAction<'a> {
    /// The index of a discrete action, `< n`.
    Index(usize),
    /// A continuous action of the space's length, every element finite (not yet clipped).
    Vector(&'a [f32]),
}
