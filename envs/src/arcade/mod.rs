//! Pixel arcade games: Pong, SpaceInvaders, Qbert and BeamRider analogues (work in progress).

use crate::Env;

/// Env ids this module provides.
pub const IDS: &[&str] = &[];

/// Builds arcade env `id` with its wrappers, or `None` if `id` is not one of [`IDS`].
pub fn make(id: &str) -> Option<Box<dyn Env>> {
    let _ = id;
    None
}
