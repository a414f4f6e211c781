//! Agents for feint: the [`Policy`] trait that attacks see victims through, tabular policies
//! for the gridworld lab, and (behind this crate only) dfdx networks and their trainers:
//! [`ppo`], with checkpoints ([`checkpoint`]) and the CLI's training driver ([`run`]).
//!
//! Load a trained victim as a `Box<dyn Policy>` with
//! [`checkpoint::load_policy`]`(dir, "cartpole", Algo::Ppo)`; train one programmatically with
//! [`ppo::Ppo::new`] and [`Trainer::iterate`], or [`run::train`] for the whole CLI run.
#![warn(missing_docs)]

pub mod a2c;
pub mod atla;
mod attack_support;
pub mod checkpoint;
pub mod conv;
mod dist;
pub mod dqn;
mod error;
pub mod imitation;
mod input_grad;
pub mod linear;
mod net_policy;
pub mod nets;
pub mod nn;
mod normalize;
pub mod pa_atla;
mod policy;
pub mod ppo;
mod rollout;
pub mod run;
pub mod sappo;
pub mod sarsa;
pub mod tabular;
mod tanhf;
mod trainer;

pub use attack_support::{collect_victim_rollouts, train_ppo_on, VictimRollouts};
pub use error::{AgentError, CheckpointError};
pub use net_policy::NetPolicy;
pub use normalize::{ObsNormalizer, RewardScaler, RunningMeanStd};
pub use policy::{DistBatch, Heads, OutputGrad, Policy, PolicyError, PolicyOutput};
pub use rollout::EnvFactory;
pub use trainer::{
    check_episodes, evaluate_policy, Algo, EvalStats, IterLog, Trainer, MAX_EPISODES,
};
