//! Gridworlds that teach the paper's function-space argument (its Section 3, Figs. 3–4).
//!
//! # The MDP
//! A grid of cells; the agent occupies one. Actions `Up, Right, Down, Left` move one cell
//! deterministically; moving into a wall or an obstacle leaves the agent in place. In a
//! *one-way* region (the paper's "left part", Fig. 3) only `Right` and `Down` move; `Up` and
//! `Left` leave the agent in place. Entering the red terminal pays `+1`, entering the grey
//! terminal pays `−1`, every other transition pays `0`; both terminals end the episode
//! (`terminated`). The time limit truncates after `max_steps`.
//!
//! The observation is the agent's cell `[row, col]` as two `f32`s (row 0 at the top).
//!
//! # The reconstructions (the paper's figure images are not in its source)
//! Both layouts are read off the text of Props. 1–2; `#` obstacle, `R` red `+1`, `G` grey `−1`,
//! `S` start, `g` the green state `s_g`, `.` free:
//!
//! ```text
//! Prop. 1 (Fig. 3)    Prop. 2 (Fig. 4)
//! S . . # R           . . . . G .
//! . . g . .           . R g R # #
//! . . . # G           . # S . . .
//! ```
//!
//! - **Prop. 1**: columns 0–1 are one-way ("the agent can only move right or down in the left
//!   part"). Both terminals hang off the corridor `s_g → (1,3) → (1,4)`, walled by the two
//!   obstacles, so every optimal policy *and every worst-case policy* reaches `s_g` and moves
//!   right. A full-timed untargeted attack changes the action at every state, so at `s_g` it
//!   never moves right and can never reach grey: its value stays above the worst case `−1`.
//! - **Prop. 2**: two reds flank `s_g`; grey is reached only by going up from `s_g`. The
//!   victim moves right at `s_g`; the one untargeted attack turns that into down, so a
//!   strategically-timed attack picks between `{right, down}` at `s_g` and never reaches grey
//!   (details on [`Gridworld::prop2`]).
//!
//! The layouts were chosen by a search over small random grids for the smallest ones where
//! the propositions' conditions hold under this crate's exact definitions; the lab's tests
//! assert every condition, so a change in a definition that breaks one is caught.
//!
//! Exact solvers live in [`plan`]: value iteration on `r` (the victim) or `−r` (the deceptive
//! policy π⁻), `Q` for any policy, and exact rollouts of deterministic policies.

mod env;
mod mdp;
pub mod plan;

pub use env::GridworldEnv;
pub use mdp::{Cell, CellKind, GridAction, Gridworld};
