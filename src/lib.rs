//! feint: adversarial attacks on the observations of deep RL agents, in pure Rust.
//!
//! A facade over the workspace's crates: [`envs`] (environments), [`agents`] (policies and
//! trainers), [`attacks`] (threat models, adversaries, evaluation) and [`experiments`]
//! (tables, figures, benchmarks). The binaries `experiment`, `bench` and `feint` live here.
#![warn(missing_docs)]

pub use feint_agents as agents;
pub use feint_attacks as attacks;
pub use feint_envs as envs;
pub use feint_experiments as experiments;

/// The names most programs need.
pub mod prelude {
    pub use feint_agents::{Policy, PolicyOutput};
    pub use feint_attacks::{evaluate, Adversary, EpisodeStats, Norm, ThreatModel};
    pub use feint_envs::{make, Action, Env, Space, Step};
}
