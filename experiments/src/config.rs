//! RON configs under `experiments/configs/`, one per table or figure.
//!
//! Every config struct is `#[serde(deny_unknown_fields)]`, so a typo is an error, and
//! [`load_ron`] reports it with the file, `line:column` and serde's list of the valid
//! choices ("unknown field `epsiodes`, expected one of `episodes`, …").

use serde::de::DeserializeOwned;
use serde::{Deserialize, Deserializer};
use std::path::{Path, PathBuf};

/// Deserialises an episode count, refusing 0 (no mean to report) and absurd counts
/// ([`feint_agents::check_episodes`]); the error carries the file's `line:column`.
///
/// # Errors
/// The count is out of range.
pub fn episode_count<'de, D: Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
    let n = usize::deserialize(d)?;
    feint_agents::check_episodes(n).map_err(serde::de::Error::custom)?;
    Ok(n)
}

/// Deserialises a count that must be at least 1 (a vector width, a stride).
///
/// # Errors
/// The count is 0.
pub fn positive<'de, D: Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
    match usize::deserialize(d)? {
        0 => Err(serde::de::Error::custom(
            "0 is not allowed here; use at least 1",
        )),
        n => Ok(n),
    }
}

/// Where the configs live, relative to the workspace root.
pub const CONFIG_DIR: &str = "experiments/configs";

/// A config that could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file is missing or unreadable.
    #[error("{path}: {source} (run the experiment binary from the repository root, or pass --configs DIR)")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file does not parse as the config it should be.
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong, with the valid choices when serde knows them.
        message: String,
    },
    /// The file parses but a value is out of range.
    #[error("{path}: field `{field}`: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The offending field.
        field: String,
        /// What is wrong and how to fix it.
        message: String,
    },
}

/// Parses `text` (the contents of `path`) as a `T`.
///
/// # Errors
/// [`ConfigError::Parse`] with the position and message.
pub fn parse_ron<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T, ConfigError> {
    ron::from_str(text).map_err(|e| ConfigError::Parse {
        path: path.to_path_buf(),
        line: e.position.line,
        column: e.position.col,
        message: e.code.to_string(),
    })
}

/// Reads and parses the RON file `path`.
///
/// # Errors
/// [`ConfigError::Io`] or [`ConfigError::Parse`].
pub fn load_ron<T: DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_ron(path, &text)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Demo {
        episodes: usize,
        eps: Vec<f64>,
    }

    #[test]
    fn parses_and_reports_typos_with_position_and_choices() {
        let p = Path::new("demo.ron");
        let ok: Demo = parse_ron(p, "(episodes: 5, eps: [0.1, 0.2])").unwrap();
        assert_eq!(
            ok,
            Demo {
                episodes: 5,
                eps: vec![0.1, 0.2]
            }
        );
        let err = parse_ron::<Demo>(p, "(\n  epsiodes: 5,\n  eps: [],\n)").unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("demo.ron:2:"), "{msg}");
        assert!(
            msg.contains("epsiodes") && msg.contains("`episodes`"),
            "{msg}"
        );
        let err = load_ron::<Demo>(Path::new("/nonexistent/x.ron")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/x.ron"));
    }
}
