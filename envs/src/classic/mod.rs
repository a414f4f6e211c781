//! Classic-control sanity envs with Gymnasium dynamics: CartPole-v1, Pendulum-v1 (work in progress).

use crate::Env;

/// Env ids this module provides.
pub const IDS: &[&str] = &[];

/// Builds classic-control env `id` with its wrappers, or `None` if `id` is not one of [`IDS`].
pub fn make(id: &str) -> Option<Box<dyn Env>> {
    let _ = id;
    None
}
