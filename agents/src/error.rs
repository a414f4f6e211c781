//! The agents crate's error types.

use std::path::PathBuf;
use thiserror::Error;

/// Errors of training and evaluation.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum AgentError {
    /// The env could not be built or rejected an action.
    #[error(transparent)]
    Env(#[from] feint_envs::EnvError),
    /// A checkpoint could not be read or written.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The algorithm cannot train on this env.
    #[error("{algo} cannot train on env `{env}`: {reason}")]
    Unsupported {
        /// The algorithm.
        algo: String,
        /// The env id.
        env: String,
        /// Why (e.g. DQN needs discrete actions).
        reason: String,
    },
    /// A configuration value is out of range.
    #[error("invalid config: field `{field}` {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong and the valid range.
        reason: String,
    },
    /// A loss or gradient became NaN or infinite: the run diverged (its last checkpoint is
    /// the state before).
    #[error(
        "{algo} diverged at iteration {iteration}: {what} is {value}; lower the learning rate \
         (or the regulariser's weight), or resume from the last checkpoint with another seed"
    )]
    Diverged {
        /// The trainer (`ppo`, `sa-ppo`, `atla-ppo/adversary`, …).
        algo: String,
        /// The iteration (1-based).
        iteration: u64,
        /// The quantity (`loss`, `grad_norm`, `sa_regulariser`).
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// `feint train --out DIR` on a directory that already holds a run.
    #[error(
        "{path} already holds a run (a checkpoint or curve.csv); pass --resume to continue it, \
         --force to replace it, or another --out"
    )]
    RunExists {
        /// The run directory.
        path: PathBuf,
    },
    /// `--resume` asked for a run other than the one in the directory.
    #[error(
        "cannot resume {path}: {field} is {asked} but the run was started with {run}; pass \
         {field} as the run has it (extending or changing a run is not supported: the \
         learning-rate schedule and seeds depend on it), or start a new run in another --out"
    )]
    ResumeMismatch {
        /// The run directory.
        path: PathBuf,
        /// The flag that differs.
        field: &'static str,
        /// What was asked.
        asked: String,
        /// What the run has.
        run: String,
    },
    /// A file could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

impl AgentError {
    /// [`AgentError::Unsupported`]: `algo` cannot train on `env`, because of `reason`.
    pub fn unsupported(algo: impl ToString, env: &str, reason: String) -> Self {
        AgentError::Unsupported {
            algo: algo.to_string(),
            env: env.to_string(),
            reason,
        }
    }
}

/// Errors loading or saving a checkpoint; each names the file and the mismatch.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CheckpointError {
    /// A file of the checkpoint is missing or unreadable.
    #[error("checkpoint {path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file of the checkpoint could not be written (a full disk, a read-only directory).
    #[error("checkpoint {path}: cannot write: {detail}")]
    Write {
        /// The file (or the directory, for the final renames).
        path: PathBuf,
        /// The cause.
        detail: String,
    },
    /// A file is truncated or not what it should be.
    #[error("checkpoint {path}: corrupt or truncated: {detail}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        detail: String,
    },
    /// The checkpoint was trained on another env.
    #[error("checkpoint {path} was trained on env `{found}`, but env `{expected}` was asked for")]
    WrongEnv {
        /// The checkpoint directory.
        path: PathBuf,
        /// The env asked for.
        expected: String,
        /// The env in the metadata.
        found: String,
    },
    /// The checkpoint was trained by another algorithm.
    #[error("checkpoint {path} was trained by `{found}`, but `{expected}` was asked for")]
    WrongAlgo {
        /// The checkpoint directory.
        path: PathBuf,
        /// The algorithm asked for.
        expected: String,
        /// The algorithm in the metadata.
        found: String,
    },
    /// The network or spaces in the metadata do not match what this build can load.
    #[error("checkpoint {path}: {detail}")]
    Incompatible {
        /// The checkpoint directory.
        path: PathBuf,
        /// The mismatch.
        detail: String,
    },
}
