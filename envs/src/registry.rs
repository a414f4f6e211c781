//! The env registry: every env id, and `make(id)` building it with its standard wrappers
//! (order checks and the env's time limit). Each family module owns its ids and builder;
//! envs defined outside the crate join with [`register`], after which `make` — and so every
//! trainer, attack and experiment that takes an env id — builds them like the built-in ones.

use crate::gridworld::{Gridworld, GridworldEnv};
use crate::wrappers::{OrderEnforcing, TimeLimit};
use crate::{arcade, check_env, classic, locomotion, Env, EnvError};
use std::sync::{Arc, PoisonError, RwLock};

/// Builds one env registered with [`register`].
type Builder = Arc<dyn Fn() -> Box<dyn Env> + Send + Sync>;

/// The envs registered with [`register`], in registration order. Ids are leaked so that
/// [`env_ids`] can keep returning `&'static str`: a process registers a handful, once.
static REGISTERED: RwLock<Vec<(&'static str, Builder)>> = RwLock::new(Vec::new());

/// Seed and random steps of the [`check_env`] run on registration.
const REGISTER_CHECK_SEED: u64 = 0;
const REGISTER_CHECK_STEPS: usize = 256;

/// Registers env `id`, built by `build`, so that [`make`]`(id)` returns it (behind
/// [`OrderEnforcing`]) and [`env_ids`] lists it.
///
/// `build` returns the env with any wrappers it needs, in particular a
/// [`crate::wrappers::TimeLimit`] if its episodes could otherwise run forever (evaluation
/// plays episodes to their end). The env it builds must report `id` as its [`Env::id`] and
/// pass [`check_env`] (seed 0, 256 random steps). Observations and actions of any width
/// work: the agents' networks are sized from the env's spaces at run time.
///
/// # Errors
/// [`EnvError::InvalidEnvId`] for an id that is empty, has characters other than ASCII
/// letters, digits, `-`, `_` and `.`, or differs from the built env's id;
/// [`EnvError::DuplicateEnv`] for an id that is built in or already registered;
/// [`EnvError::CheckFailed`] naming the [`check_env`] invariant the env breaks.
pub fn register<F>(id: &str, build: F) -> Result<(), EnvError>
where
    F: Fn() -> Box<dyn Env> + Send + Sync + 'static,
{
    let invalid = |reason: String| EnvError::InvalidEnvId {
        id: id.to_string(),
        reason,
    };
    if id.is_empty() {
        return Err(invalid("an env id must not be empty".into()));
    }
    if let Some(c) = id
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')))
    {
        return Err(invalid(format!(
            "`{c}` is not allowed; use ASCII letters, digits, `-`, `_` and `.` (ids name \
             run directories and appear in configs)"
        )));
    }
    let duplicate = || EnvError::DuplicateEnv { id: id.to_string() };
    if env_ids().contains(&id) {
        return Err(duplicate());
    }
    let mut env = build();
    if env.id() != id {
        return Err(invalid(format!(
            "the builder's env reports id `{}`; `Env::id` must return the registered id",
            env.id()
        )));
    }
    check_env(env.as_mut(), REGISTER_CHECK_SEED, REGISTER_CHECK_STEPS).map_err(|source| {
        EnvError::CheckFailed {
            id: id.to_string(),
            source,
        }
    })?;
    let mut registered = REGISTERED.write().unwrap_or_else(PoisonError::into_inner);
    // Checked again under the lock: another thread may have registered `id` meanwhile.
    if registered.iter().any(|(r, _)| *r == id) {
        return Err(duplicate());
    }
    registered.push((Box::leak(id.to_string().into_boxed_str()), Arc::new(build)));
    Ok(())
}

/// The builder of registered env `id`, if any (cloned, so the lock is not held while it runs).
fn registered(id: &str) -> Option<Builder> {
    REGISTERED
        .read()
        .unwrap_or_else(PoisonError::into_inner)
        .iter()
        .find(|(r, _)| *r == id)
        .map(|(_, b)| b.clone())
}

/// Gridworld ids (the lab's MDPs).
const GRIDWORLD_IDS: &[&str] = &[
    "gridworld-prop1",
    "gridworld-prop2",
    "gridworld-assumptions",
];

/// Every id `make` accepts, family by family, then the [`register`]ed ones in registration
/// order.
pub fn env_ids() -> Vec<&'static str> {
    let variants: Vec<&'static str> = locomotion::VARIANTS.iter().map(|v| v.0).collect();
    let registered: Vec<&'static str> = REGISTERED
        .read()
        .unwrap_or_else(PoisonError::into_inner)
        .iter()
        .map(|(id, _)| *id)
        .collect();
    [
        GRIDWORLD_IDS,
        classic::IDS,
        locomotion::IDS,
        &variants,
        arcade::IDS,
        &registered,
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

/// Builds env `id` with its standard wrappers (a [`register`]ed env: what its builder
/// returns, behind [`OrderEnforcing`]).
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
        .or_else(|| {
            registered(id).map(|build| Box::new(OrderEnforcing::new(build())) as Box<dyn Env>)
        })
        .ok_or_else(|| EnvError::UnknownEnv {
            name: id.to_string(),
            valid: env_ids().join(", "),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{validate_action, Action, BoxSpace, RgbFrame, Space, Step, ValidAction};

    /// A 1-D random walk on `[-1, 1]`; `broken` makes its step observations NaN.
    struct Walk {
        id: &'static str,
        x: f32,
        broken: bool,
        obs: BoxSpace,
        act: Space,
    }

    impl Walk {
        fn new(id: &'static str, broken: bool) -> Self {
            Self {
                id,
                x: 0.0,
                broken,
                obs: BoxSpace::uniform(-2.0, 2.0, &[1]),
                act: Space::Discrete(2),
            }
        }
    }

    impl Env for Walk {
        fn id(&self) -> &str {
            self.id
        }
        fn observation_space(&self) -> &BoxSpace {
            &self.obs
        }
        fn action_space(&self) -> &Space {
            &self.act
        }
        fn reset(&mut self, seed: u64) -> Vec<f32> {
            self.x = (seed % 3) as f32 * 0.1;
            vec![self.x]
        }
        fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
            let ValidAction::Index(a) = validate_action(self.id, &self.act, action)? else {
                unreachable!("discrete space yields an index")
            };
            self.x += if a == 1 { 0.25 } else { -0.25 };
            Ok(Step {
                obs: vec![if self.broken { f32::NAN } else { self.x }],
                reward: f64::from(self.x),
                terminated: self.x.abs() > 1.0,
                truncated: false,
            })
        }
        fn render(&self) -> RgbFrame {
            RgbFrame::new(4, 4, [0, 0, 0])
        }
    }

    #[test]
    fn registered_envs_build_through_make_and_bad_registrations_say_why() {
        register("test-walk", || Box::new(Walk::new("test-walk", false))).unwrap();
        assert!(env_ids().contains(&"test-walk"));
        let mut env = make("test-walk").unwrap();
        assert_eq!(env.id(), "test-walk");
        assert_eq!(env.reset(4), vec![0.1]);
        assert_eq!(env.step(&Action::Discrete(1)).unwrap().obs, vec![0.35]);

        let err = |r: Result<(), EnvError>| r.unwrap_err().to_string();
        let walk = |id| move || Box::new(Walk::new(id, false)) as Box<dyn Env>;
        let e = err(register("test-walk", walk("test-walk")));
        assert!(e.contains("the id is taken"), "{e}");
        let e = err(register("cartpole", walk("cartpole")));
        assert!(
            e.contains("`cartpole`") && e.contains("the id is taken"),
            "{e}"
        );
        let e = err(register("", walk("")));
        assert!(e.contains("must not be empty"), "{e}");
        let e = err(register("my task", walk("my task")));
        assert!(e.contains("` ` is not allowed"), "{e}");
        let e = err(register("test-named", walk("test-other")));
        assert!(e.contains("reports id `test-other`"), "{e}");
        let e = err(register("test-broken", || {
            Box::new(Walk::new("test-broken", true))
        }));
        assert_eq!(
            e,
            "cannot register env `test-broken`: env `test-broken` fails check \
             `step-obs-in-space`: [NaN]"
        );
        assert!(make("test-broken").is_err() && make("test-named").is_err());
    }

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
