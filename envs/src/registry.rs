//! The env registry: every env id, and `make(id)` building it with its standard wrappers
//! (order checks and the env's time limit). Each family module owns its ids and builder.

use crate::gridworld::{Gridworld, GridworldEnv};
use crate::wrappers::{OrderEnforcing, TimeLimit};
use crate::{arcade, classic, locomotion, Env, EnvError};

/// Gridworld ids (the lab's MDPs).
const GRIDWORLD_IDS: &[&str] = &[
    "gridworld-prop1",
    "gridworld-prop2",
    "gridworld-assumptions",
];

/// Every id `make` accepts, family by family.
pub fn env_ids() -> Vec<&'static str> {
    let variants: Vec<&'static str> = locomotion::VARIANTS.iter().map(|v| v.0).collect();
    [
        GRIDWORLD_IDS,
        classic::IDS,
        locomotion::IDS,
        &variants,
        arcade::IDS,
    ]
    .concat()
}

/// The env a variant id shares observations, actions and dynamics with (`hopper-noterm` →
/// `hopper`, see [`locomotion::VARIANTS`]); any other id is its own base.
pub fn base_env(id: &str) -> &str {
    locomotion::VARIANTS
        .iter()
        .find(|v| v.0 == id)
        .map_or(id, |v| v.1)
}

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
    classic::make(id)
        .or_else(|| locomotion::make(id))
        .or_else(|| arcade::make(id))
        .ok_or_else(|| EnvError::UnknownEnv {
            name: id.to_string(),
            valid: env_ids().join(", "),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_id_builds_and_unknown_ids_name_the_valid_ones() {
        for id in env_ids() {
            let env = make(id).unwrap_or_else(|e| panic!("{id}: {e}"));
            assert_eq!(env.id(), id);
        }
        let err = make("hoper").err().unwrap().to_string();
        assert!(
            err.contains("unknown env `hoper`") && err.contains("gridworld-prop1"),
            "{err}"
        );
    }
}
