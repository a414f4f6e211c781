//! The environment crate's error type.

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
    /// `make` was given a name it does not know.
    #[error("unknown env `{name}`; valid ids: {valid}")]
    UnknownEnv {
        /// The name asked for.
        name: String,
        /// The valid ids, comma-separated.
        valid: String,
    },
}
