//! feint's integration tests: one binary, one module per concern.

mod agents;
mod arcade;
mod attacks;
mod audit;
mod bad_input;
mod custom_env;
mod envs;
mod learned_attacks;
mod locomotion;
mod pipeline;
