//! The env registry: every env id, and `make(id)` building it with its standard wrappers
//! (order checks and the env's time limit).

use crate::gridworld::{Gridworld, GridworldEnv};
use crate::wrappers::{OrderEnforcing, TimeLimit};
use crate::{Env, EnvError};

/// Every id `make` accepts.
pub const ENV_IDS: &[&str] = &[
    "gridworld-prop1",
    "gridworld-prop2",
    "gridworld-assumptions",
];

/// Builds env `id` with its standard wrappers.
///
/// # Errors
/// [`EnvError::UnknownEnv`] listing the valid ids.
pub fn make(id: &str) -> Result<Box<dyn Env>, EnvError> {
    let grid = match id {
        "gridworld-prop1" => Some(Gridworld::prop1()),
        "gridworld-prop2" => Some(Gridworld::prop2()),
        "gridworld-assumptions" => Some(Gridworld::assumptions()),
        _ => None,
    };
    if let Some(grid) = grid {
        let limit = grid.max_steps;
        return Ok(Box::new(OrderEnforcing::new(TimeLimit::new(
            GridworldEnv::new(grid),
            limit,
        ))));
    }
    Err(EnvError::UnknownEnv {
        name: id.to_string(),
        valid: ENV_IDS.join(", "),
    })
}
