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
    /// An attack name no module defines.
    #[error("unknown attack `{name}`; valid: {valid}")]
    UnknownAttack {
        /// The name given.
        name: String,
        /// Every valid name, comma-separated.
        valid: String,
    },
    /// A field of an attack spec is missing, misplaced or out of range.
    #[error("attack `{attack}`: field `{field}`: {detail}")]
    InvalidSpec {
        /// The attack's name.
        attack: String,
        /// The spec field (or CLI flag without its dashes).
        field: &'static str,
        /// What is wrong and the fix.
        detail: String,
    },
    /// A learned attack, which trains on victim rollouts before it can attack.
    #[error(
        "attack `{attack}` first trains on victim rollouts, so it needs the env and a seed: \
         build it with `feint_attacks::build_trained`"
    )]
    NeedsTraining {
        /// The attack's name.
        attack: String,
    },
    /// A loss or gradient that is NaN or infinite: descending it would silently return the
    /// clean observation and report the clean return as "attacked".
    #[error(
        "the attack objective's {what} is NaN or infinite at PGD/FGSM step {step} (row {row}): \
         the victim's or the deceptive policy's network gives non-finite outputs here; check \
         their checkpoints (and the observation, if the env produced NaN)"
    )]
    NonFinite {
        /// `loss` or `gradient`.
        what: &'static str,
        /// The optimiser step (0 = the clean observation's loss).
        step: usize,
        /// The batch row.
        row: usize,
    },
    /// A saved learned attack that cannot be written or read, or does not fit.
    #[error("learned attack {dir}: {detail}")]
    Artifact {
        /// Its directory.
        dir: String,
        /// What failed, and the fix.
        detail: String,
    },
    /// An episode count out of range.
    #[error("episodes = {episodes}: {detail}")]
    Episodes {
        /// The count given.
        episodes: usize,
        /// The valid range.
        detail: String,
    },
    /// The victim failed (e.g. it has no input gradient).
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The env rejected an action.
    #[error(transparent)]
    Env(#[from] EnvError),
}
