//! Experiments for feint: the benchmark suite, plotting helpers shared by every figure, the
//! gridworld lab, and (later) RON configs, the cached runner and the paper's tables.
#![warn(missing_docs)]

pub mod bench;
pub mod cli;
pub mod gridworld_lab;
pub mod plot;
