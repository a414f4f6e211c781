//! Attacks for feint: the [`ThreatModel`] (an ε-ball around the clean observation), the
//! [`Adversary`] trait every attack implements, the shared FGSM/PGD optimiser
//! ([`optimize_batch`]), the gradient attacks ([`GradientAttack`]), the strategically-timed
//! attack, the learned adversaries' one MDP ([`AdversaryEnv`]: `optimal`, `pa-ad`,
//! `two-stage-reachable`), attack specs from configs and the CLI ([`AttackSpec`], [`build`]), the one
//! evaluation loop ([`evaluate_vectorized`], with [`evaluate`] its one-slot form), and the
//! exact function-space analysis of the gridworld lab ([`function_space`]).
//!
//! Attacks see the victim only through [`feint_agents::Policy`].
#![warn(missing_docs)]

mod adversary;
mod error;
mod evaluate;
pub mod function_space;
mod gradient_attack;
mod learned;
mod objective;
mod optimal;
mod optimizer;
mod pa_ad;
mod random;
mod reachable;
mod robust_sarsa;
mod snooping;
mod spec;
mod strategically_timed;
mod target_gap;
mod threat_model;
mod trained;

pub use adversary::{Adversary, AttackRng, NoAttack, Perturbation};
pub use error::AttackError;
pub use evaluate::{
    evaluate, evaluate_env, evaluate_observed, evaluate_vectorized, EpisodeStats, StepRecord,
};
pub use gradient_attack::{AttackKind, DeceptiveTarget, GradientAttack, SA_PPO_SGLD_NOISE};
pub use learned::{ActionMap, AdversaryEnv, LearnedAdversary};
pub use objective::{direction_loss, Objective, DIRECTION_TINY};
pub use optimal::{squash, OptimalAttack, OptimalConfig, Squash, PRE_SQUASH_BOUND};
pub use optimizer::{
    optimize, optimize_batch, Optimized, Optimizer, Search, Start, PGD_STEP_FACTOR,
};
pub use pa_ad::{directions, PaAdActor, PaAdAttack, DIRECTION_BOUND};
pub use random::Random;
pub use reachable::{ReachableAttack, ReachableTarget, TARGET_LOGIT_BOUND};
pub use robust_sarsa::{RobustSarsa, RobustSarsaConfig};
pub use snooping::{Snooping, SnoopingConfig};
pub use spec::{
    build, build_trained, AttackName, AttackSpec, LearnedTraining, OptimizerName, Training,
    ATTACK_NAMES,
};
pub use strategically_timed::{preference_gap, StrategicallyTimed};
pub use target_gap::{median, GapKind, GapSummary, TargetGap};
pub use threat_model::{Norm, ThreatModel};
pub use trained::TrainedAttack;
