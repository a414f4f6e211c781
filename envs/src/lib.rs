//! Environments for feint, with Gymnasium's semantics: the [`Env`] trait, its [`spaces`], the
//! [`wrappers`] that add time limits and order checks, vector batching, the [`check_env`]
//! invariant checker, and the environment families ([`gridworld`], [`classic`] control, [`locomotion`] on rapier, [`arcade`]
//! pixel games). [`make`] builds any of them by id; an env defined outside the crate joins
//! through [`register`] and is then built like the others.
//!
//! Envs know nothing of networks: an observation is a flat `Vec<f32>` laid out as the
//! observation space's `shape` (CHW for pixel frames), an action is an [`Action`].
#![warn(missing_docs)]

pub mod arcade;
mod check;
pub mod classic;
mod env;
mod error;
pub mod gridworld;
pub mod locomotion;
mod registry;
mod render;
mod seed;
pub mod spaces;
mod vector;
pub mod wrappers;

pub use check::{check_env, CheckError};
pub use env::{validate_action, Action, Env, Step, ValidAction};
pub use error::EnvError;
pub use registry::{base_env, env_ids, make, register};
pub use render::RgbFrame;
pub use seed::{derive_seed, SeedStream};
pub use spaces::{BoxSpace, Space};
pub use vector::{EpisodeRecord, VecEnv, VecStep};
