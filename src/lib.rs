//! feint: adversarial attacks on the observations of deep RL agents, in pure Rust.
//!
//! A facade over the workspace's crates: [`envs`] (environments), [`agents`] (policies and
//! trainers), [`attacks`] (threat models, adversaries, evaluation), [`experiments`]
//! (tables, figures, benchmarks) and [`io`] (the one atomic file writer they all use). The binaries `experiment`, `bench` and `feint` live here.
#![warn(missing_docs)]

pub use feint_agents as agents;
pub use feint_attacks as attacks;
pub use feint_envs as envs;
pub use feint_experiments as experiments;
pub use feint_io as io;

/// The message the binaries print for an error: its chain of causes joined by `: `, each cause
/// left out when the message before it already says it (our errors name their cause in their
/// own text, e.g. "checkpoint x/meta.json: cannot read: No such file or directory", which a
/// plain chain would repeat).
pub fn error_report(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !out.contains(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
        cause = c.source();
    }
    out
}

/// What every binary does first, before any other thread exists: [`tune_allocator`] and
/// [`pin_matmul_threads`]. Neither changes a computed number.
pub fn init_process() {
    tune_allocator();
    pin_matmul_threads();
}

/// Runs dfdx's and the attacks' matrix products on the calling thread (rayon's pool of one),
/// unless `RAYON_NUM_THREADS` is set. `gemm` splits a product above 48·48·256 multiply-adds
/// (a pixel conv on a few frames) across rayon's pool, and at our sizes the hand-off costs
/// more than it saves: the arcade table's quick profile on 2 cells in parallel took 1:10.3
/// wall, 9.0 s system time and 3.5M context switches with the default pool, 1:02.6, 0.1 s and
/// 3.5k with this (identical outputs); `bench train pong`, one cell alone, is no slower
/// (DQN 893 against 820 steps/s). Parallelism comes from independent cells
/// (`experiment --threads`) instead. `gemm` splits over output blocks, never over the
/// reduction, so the bits are the same either way.
pub fn pin_matmul_threads() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
}

/// Tunes glibc's allocator for the pixel networks' large, short-lived tensors (see
/// [`init_process`]). By default glibc serves every block above 128 KiB with a fresh
/// `mmap` and returns freed heap to the kernel, so each minibatch pays page faults on
/// memory it just freed (`feint train --algo ppo --env pong`, 16k steps: 9.6 of 24.2 CPU
/// seconds were system time, which perf puts in the kernel's page-fault path; 0.1 s with
/// this). Raising both thresholds keeps that memory in the process.
/// It changes where memory comes from, never a computed number. Elsewhere it does nothing.
pub fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // glibc <malloc.h>: M_TRIM_THRESHOLD = -1, M_MMAP_THRESHOLD = -3. 32 MiB is the
        // largest mmap threshold glibc accepts on 64-bit targets.
        const M_TRIM_THRESHOLD: std::ffi::c_int = -1;
        const M_MMAP_THRESHOLD: std::ffi::c_int = -3;
        extern "C" {
            fn mallopt(param: std::ffi::c_int, value: std::ffi::c_int) -> std::ffi::c_int;
        }
        // SAFETY: mallopt only adjusts allocator parameters; it is called before any other
        // thread exists, and a rejected value (return 0) leaves the default in place.
        unsafe {
            mallopt(M_MMAP_THRESHOLD, 32 << 20);
            mallopt(M_TRIM_THRESHOLD, 1 << 30);
        }
    }
}

/// The names most programs need.
pub mod prelude {
    pub use feint_agents::{Policy, PolicyOutput};
    pub use feint_attacks::{evaluate, Adversary, EpisodeStats, Norm, ThreatModel};
    pub use feint_envs::{make, register, Action, Env, Space, Step};
}
