//! Attacks for feint: the [`ThreatModel`] (an ε-ball around the clean observation), the
//! [`Adversary`] trait every attack implements, the trivial adversaries, the one evaluation
//! loop [`evaluate`], and the exact function-space analysis of the gridworld lab
//! ([`function_space`]).
//!
//! Attacks see the victim only through [`feint_agents::Policy`].
#![warn(missing_docs)]

mod adversary;
mod error;
mod evaluate;
pub mod function_space;
mod gradient_attack;
mod objective;
mod optimal;
mod optimizer;
mod random;
mod robust_sarsa;
mod snooping;
mod threat_model;

pub use adversary::{Adversary, NoAttack, Perturbation};
pub use error::AttackError;
pub use evaluate::{evaluate, evaluate_observed, EpisodeStats, StepRecord};
pub use gradient_attack::{AttackKind, GradientAttack};
pub use objective::Objective;
pub use optimal::{squash, AdversaryEnv, OptimalAttack, OptimalConfig, PRE_SQUASH_BOUND};
pub use optimizer::{optimize, Optimized, Optimizer};
pub use random::Random;
pub use robust_sarsa::{RobustSarsa, RobustSarsaConfig};
pub use snooping::{Snooping, SnoopingConfig};
pub use threat_model::{Norm, ThreatModel};
