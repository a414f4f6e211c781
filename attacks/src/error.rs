//! The attack crate's error type.

use feint_agents::PolicyError;
use feint_envs::EnvError;
use thiserror::Error;

/// Why an attack could not be built or run.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum AttackError {
    /// ε must be finite and ≥ 0.
    #[error("attack `{attack}`: eps = {eps} is invalid; eps must be a finite number ≥ 0")]
    InvalidEps {
        /// The attack's name.
        attack: String,
        /// The bad value.
        eps: f32,
    },
    /// The threat model's scale has the wrong length or a non-positive entry.
    #[error("threat model: {detail}")]
    InvalidScale {
        /// What is wrong.
        detail: String,
    },
    /// The attack needs a head the victim does not have.
    #[error("attack `{attack}` needs the victim's {head} head, but victim `{victim}` has none")]
    MissingHead {
        /// The attack's name.
        attack: String,
        /// `"Q"` or `"V"`.
        head: &'static str,
        /// The victim's name.
        victim: String,
    },
    /// The attack does not apply to this victim.
    #[error("attack `{attack}` cannot run here: {detail}")]
    Unsupported {
        /// The attack's name.
        attack: String,
        /// Why, and what to use instead.
        detail: String,
    },
    /// The victim failed (e.g. it has no input gradient).
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The env rejected an action.
    #[error(transparent)]
    Env(#[from] EnvError),
}
