//! The environment crate's error type.

use crate::CheckError;
use thiserror::Error;

/// Errors an environment reports for bad input (never for its own bugs, which panic).
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum EnvError {
    /// The action is of the wrong kind or shape for this env's action space.
    #[error("env `{env}`: action {action} does not fit the action space {space}")]
    ActionMismatch {
        /// The env id.
        env: String,
        /// The action, debug-printed.
        action: String,
        /// The action space, debug-printed.
        space: String,
    },
    /// A continuous action contains NaN or an infinity.
    #[error("env `{env}`: action element {index} is {value}; actions must be finite")]
    NonFiniteAction {
        /// The env id.
        env: String,
        /// Index of the first bad element.
        index: usize,
        /// The bad value.
        value: f32,
    },
    /// `set_state` was given a state of the wrong length.
    #[error("env `{env}`: a state has {expected} values ({layout}), got {found}")]
    StateLength {
        /// The env id.
        env: String,
        /// The length the env's state has.
        expected: usize,
        /// The length given.
        found: usize,
        /// The state's layout, as the env documents it.
        layout: &'static str,
    },
    /// `set_state` was given a state element the env cannot take (non-finite, or a rotation
    /// that is not of unit length).
    #[error("env `{env}`: state element {index} is {value}; {reason}")]
    InvalidState {
        /// The env id.
        env: String,
        /// Index of the first bad element.
        index: usize,
        /// The bad value.
        value: f64,
        /// What the element must be.
        reason: &'static str,
    },
    /// `register` was given an id it cannot take.
    #[error("cannot register env `{id}`: {reason}")]
    InvalidEnvId {
        /// The id given.
        id: String,
        /// Why it was refused, and what to do.
        reason: String,
    },
    /// `register` was given an id that is built in or already registered.
    #[error(
        "cannot register env `{id}`: the id is taken (built in or registered before); pick another"
    )]
    DuplicateEnv {
        /// The id given.
        id: String,
    },
    /// The env given to `register` breaks an invariant of [`crate::check_env`].
    #[error("cannot register env `{id}`: {source}")]
    CheckFailed {
        /// The id given.
        id: String,
        /// The invariant broken, and what was seen.
        source: CheckError,
    },
    /// A computation inside a step failed: an env that wraps another process (such as a
    /// learned adversary's MDP, whose step runs a gradient attack on the victim) reports it.
    #[error("env `{env}`: the step failed: {reason}")]
    StepFailed {
        /// The env id.
        env: String,
        /// What failed, and what to do.
        reason: String,
    },
    /// `make` was given a name it does not know.
    #[error("unknown env `{name}`; valid ids: {valid}")]
    UnknownEnv {
        /// The name asked for.
        name: String,
        /// The valid ids, comma-separated.
        valid: String,
    },
}
