//! The gridworld lab: the paper's function-space argument (Section 3), solved exactly.
//!
//! `cargo run --release --bin experiment -- gridworld` prints the tables below and writes
//! `figures/gridworld_prop1.{png,svg}`, `figures/gridworld_prop2.{png,svg}`,
//! `figures/gridworld_assumptions.{png,svg}` and `figures/tables/gridworld.md`; then Lemma 1
//! and Theorem 4 evaluated exactly (`bounds`: `figures/gridworld_bounds.{png,svg}`,
//! `figures/tables/gridworld_bounds.{md,csv}`) and the interactive page
//! `figures/gridworld_lab.html` (`page`), which embeds all of these numbers.
//!
//! Setting (see `feint_envs::gridworld` for the MDPs and `feint_attacks::function_space` for
//! the perturbation model): the victim is the softmax policy of the optimal `Q*`
//! (value iteration, γ = [`GAMMA`], temperature [`TEMPERATURE`]) acting greedily; the deceptive
//! policy π⁻ is the same construction on the flipped reward `−r`. Values `V(s)` in the tables
//! are undiscounted returns from `s` (+1 red, −1 grey, 0 if the agent loops forever).

mod analysis;
mod bounds;
mod bounds_figures;
mod figures;
mod page;

pub use analysis::{
    analyse, attack_row, lab_attacks, planner_policy, AssumptionRow, LabAttack, LabReport,
    PropReport, SpaceRow, EPS_SWEEP,
};
pub use bounds::{
    analyse_bounds, bounds_at, lab_mdps, lemma1_bound, threshold_derived, threshold_printed,
    BoundsReport, LemmaRow, TheoremRow,
};
pub use bounds_figures::{bounds_csv, bounds_markdown, write_bounds};
pub use figures::{markdown, write_figures};
pub use page::{page_data, page_html, write_page, PageData};

/// Discount of the planners (γ < 1 makes "optimal" mean "the shortest way").
pub const GAMMA: f64 = 0.9;
/// Softmax temperature of the tabular victim and deceptive policies.
pub const TEMPERATURE: f64 = 0.1;
