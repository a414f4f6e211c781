//! Experiments for feint: the benchmark suite, plotting helpers shared by every figure, the
//! gridworld lab, the result cache, the victim zoo, and (later) RON configs, the runner and
//! the paper's tables.
#![warn(missing_docs)]

pub mod artifacts;
pub mod audit;
pub mod bench;
pub mod cache;
pub mod cells;
pub mod cli;
pub mod config;
pub mod curves;
pub mod deceptive_seeds;
pub mod filmstrips;
pub mod gridworld_lab;
pub mod index;
pub mod plot;
pub mod report;
pub mod robustness;
pub mod runner;
pub mod shard;
pub mod slurm;
pub mod stats;
pub mod sweeps;
pub mod tables;
pub mod zoo;
