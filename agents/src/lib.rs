//! Agents for feint: the [`Policy`] trait that attacks see victims through, tabular policies
//! for the gridworld lab, and (behind this crate only) dfdx networks and their trainers.
#![warn(missing_docs)]

pub mod linear;
mod policy;
pub mod tabular;

pub use policy::{DistBatch, Heads, OutputGrad, Policy, PolicyError, PolicyOutput};
