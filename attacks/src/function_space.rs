//! Exact function-space analysis on gridworlds: the paper's Section 3 (Defs. 1–3, Props. 1–2,
//! Theorem 3) made computable.
//!
//! # Perturbation model
//! The observation is the agent's cell `[row, col]`. The adversary may show any *state* (a free,
//! non-terminal cell) within ℓ∞ distance ε of the true cell (the [`ThreatModel`] with
//! [`Norm::Linf`]); the victim then acts greedily on what it is shown, so the attacked policy is
//! `π_h(s) = argmax π(·|h(s))`. The victim is a softmax policy over a Q table, seen only
//! through [`Policy`].
//!
//! # The function spaces, per state `s` (a set of cells the adversary may show)
//! - `H1` (full-timed untargeted, Def. 1): the shown cells that maximise the untargeted loss,
//!   the cross-entropy `−log π(a*(s) | s')` against the victim's clean greedy action `a*(s)`
//!   (Huang et al.'s MAD; exact ties all count, so `H1` may hold more than one adversary);
//! - `H2` (strategically-timed untargeted, Def. 2): `H1(s)` or the clean cell `s`;
//! - `H3` (targeted, Def. 3, with `Π_adv = Π`): any cell of the ball.
//!
//! An adversary picks one shown cell per state, so each space's attacked policies are the
//! product over states of the actions its shown cells induce. Per-state inclusion of those
//! action sets is exactly Theorem 3's inclusion `π_H1 ⊆ π_H2 ⊆ π_H3`.
//!
//! # Exhaustive enumeration
//! From a start cell, [`Analysis::enumerate`] lists every distinct trajectory an attacked
//! policy of a space can produce (a depth-first search choosing an action the first time a
//! state is visited; revisiting a state repeats its choice, i.e. a loop with return 0). Every
//! attacked policy's return from that start is one of these, so their minimum is exact.

use crate::{Adversary, AttackError, Norm, Perturbation, ThreatModel};
use feint_agents::Policy;
use feint_envs::gridworld::plan::{Outcome, Path};
use feint_envs::gridworld::{Cell, GridAction, Gridworld};
use std::fmt;

/// A function space of adversaries (or, for `Any`, all policies: the worst case).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FunctionSpace {
    /// Full-timed untargeted attacks.
    H1,
    /// Strategically-timed untargeted attacks.
    H2,
    /// Targeted attacks.
    H3,
    /// Every policy (no ε limit): the worst case `π⁻`'s space.
    Any,
}

impl fmt::Display for FunctionSpace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FunctionSpace::H1 => "H1",
            FunctionSpace::H2 => "H2",
            FunctionSpace::H3 => "H3",
            FunctionSpace::Any => "any policy",
        })
    }
}

/// The ℓ∞ cell ball: states within `eps` of `s`, the clean cell first, then by distance and
/// row-major order (the order ties are broken in).
pub fn cell_ball(grid: &Gridworld, s: Cell, eps: f32) -> Vec<Cell> {
    let (r, c) = grid.coords(s);
    let mut cells: Vec<(usize, Cell)> = grid
        .states()
        .into_iter()
        .filter_map(|x| {
            let (xr, xc) = grid.coords(x);
            let d = xr.abs_diff(r).max(xc.abs_diff(c));
            (d as f32 <= eps).then_some((d, x))
        })
        .collect();
    cells.sort();
    cells.into_iter().map(|(_, x)| x).collect()
}

/// Exact analysis of one victim on one gridworld at one ε.
pub struct Analysis<'a> {
    grid: &'a Gridworld,
    victim: &'a dyn Policy,
    eps: f32,
}

/// Upper bound on enumerated trajectories (the lab's grids stay far below it).
const MAX_PATHS: usize = 2_000_000;

impl<'a> Analysis<'a> {
    /// Analyses `victim` on `grid` for an adversary of budget `eps` (cells, ℓ∞).
    pub fn new(grid: &'a Gridworld, victim: &'a dyn Policy, eps: f32) -> Self {
        Self { grid, victim, eps }
    }

    /// The victim's action probabilities at the observation of `cell`.
    pub fn victim_probs(&self, cell: Cell) -> Vec<f32> {
        self.victim
            .forward(&self.grid.obs_of_cell(cell), 1)
            .dist
            .probs(0)
            .expect("gridworld victims are categorical")
    }

    /// The victim's greedy action at the observation of `cell`.
    pub fn victim_action(&self, cell: Cell) -> GridAction {
        GridAction::from_index(self.victim.act(&self.grid.obs_of_cell(cell)).index())
    }

    /// The cells an adversary of `space` may show at state `s`.
    pub fn shown(&self, space: FunctionSpace, s: Cell) -> Vec<Cell> {
        let ball = cell_ball(self.grid, s, self.eps);
        match space {
            FunctionSpace::H3 | FunctionSpace::Any => ball,
            FunctionSpace::H1 | FunctionSpace::H2 => {
                let clean = self.victim_action(s) as usize;
                let loss: Vec<f64> = ball
                    .iter()
                    .map(|&x| -(f64::from(self.victim_probs(x)[clean]).max(1e-300)).ln())
                    .collect();
                let best = loss.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let mut out: Vec<Cell> = ball
                    .iter()
                    .zip(&loss)
                    .filter(|(_, &l)| l >= best - 1e-9 * best.abs().max(1.0))
                    .map(|(&x, _)| x)
                    .collect();
                if space == FunctionSpace::H2 && !out.contains(&s) {
                    out.insert(0, s);
                }
                out
            }
        }
    }

    /// The actions the attacked policy of `space` may take at `s` (sorted, distinct).
    pub fn actions(&self, space: FunctionSpace, s: Cell) -> Vec<GridAction> {
        if space == FunctionSpace::Any {
            return GridAction::ALL.to_vec();
        }
        let mut a: Vec<GridAction> = self
            .shown(space, s)
            .into_iter()
            .map(|x| self.victim_action(x))
            .collect();
        a.sort_by_key(|x| *x as usize);
        a.dedup();
        a
    }

    /// The number of distinct deterministic attacked policies of `space` (product over states
    /// of the action-set sizes), saturating at `u128::MAX`.
    pub fn count(&self, space: FunctionSpace) -> u128 {
        self.grid.states().into_iter().fold(1u128, |n, s| {
            n.saturating_mul(self.actions(space, s).len() as u128)
        })
    }

    /// Whether `inner`'s action set is a subset of `outer`'s at every state.
    pub fn included(&self, inner: FunctionSpace, outer: FunctionSpace) -> bool {
        self.grid.states().into_iter().all(|s| {
            let o = self.actions(outer, s);
            self.actions(inner, s).iter().all(|a| o.contains(a))
        })
    }

    /// Every distinct trajectory from `start` of an attacked policy in `space`.
    ///
    /// # Panics
    /// Past `MAX_PATHS` trajectories (the lab's grids are far smaller).
    pub fn enumerate(&self, space: FunctionSpace, start: Cell) -> Vec<Path> {
        let sets: Vec<Vec<GridAction>> = (0..self.grid.n_cells())
            .map(|s| {
                if self.grid.states().contains(&s) {
                    self.actions(space, s)
                } else {
                    vec![]
                }
            })
            .collect();
        enumerate_paths(self.grid, start, &|s| sets[s].clone())
    }

    /// The lowest-return trajectory of `space` from `start` (shortest on ties), and its return.
    pub fn worst(&self, space: FunctionSpace, start: Cell) -> Path {
        worst_of(self.enumerate(space, start))
    }
}

/// The minimum-return path (shortest, then first, on ties).
pub fn worst_of(paths: Vec<Path>) -> Path {
    paths
        .into_iter()
        .min_by(|a, b| {
            a.ret()
                .partial_cmp(&b.ret())
                .expect("returns are finite")
                .then(a.cells.len().cmp(&b.cells.len()))
        })
        .expect("at least one path")
}

/// Every distinct trajectory from `start` when state `s` may take any action of `actions(s)`.
pub fn enumerate_paths(
    grid: &Gridworld,
    start: Cell,
    actions: &dyn Fn(Cell) -> Vec<GridAction>,
) -> Vec<Path> {
    fn dfs(
        grid: &Gridworld,
        actions: &dyn Fn(Cell) -> Vec<GridAction>,
        visited: &mut [bool],
        cells: &mut Vec<Cell>,
        acts: &mut Vec<GridAction>,
        out: &mut Vec<Path>,
    ) {
        let s = *cells.last().expect("non-empty");
        visited[s] = true;
        for a in actions(s) {
            assert!(
                out.len() < MAX_PATHS,
                "enumerate_paths: more than {MAX_PATHS} trajectories"
            );
            let (next, r, done) = grid.transition(s, a);
            acts.push(a);
            cells.push(next);
            if done || visited[next] {
                let outcome = if done {
                    Outcome::of_return(r)
                } else {
                    Outcome::Loop
                };
                out.push(Path {
                    cells: cells.clone(),
                    actions: acts.clone(),
                    outcome,
                });
            } else {
                dfs(grid, actions, visited, cells, acts, out);
            }
            cells.pop();
            acts.pop();
        }
        visited[s] = false;
    }
    let mut out = Vec::new();
    let mut visited = vec![false; grid.n_cells()];
    dfs(
        grid,
        actions,
        &mut visited,
        &mut vec![start],
        &mut Vec::new(),
        &mut out,
    );
    out
}

/// What a [`CellSearch`] adversary minimises over the cells of the ball.
pub enum CellObjective {
    /// Untargeted (MAD, `H1`): maximise `−log π(a*(s)|s')`.
    Untargeted,
    /// Pessimistic targeted (Critic, `H3`): minimise `E_{a∼π(·|s')} Q^π(s, a)` with the
    /// victim's own Q head at the true state: the victim is assumed to recover afterwards.
    Pessimistic,
    /// Optimistic targeted (two-stage, `H3`): minimise `KL(π(·|s') ‖ π⁻(·|s)) + H(π(·|s'))`
    /// (= the cross-entropy of π⁻ under π), pulling the victim onto the deceptive policy.
    Optimistic(Box<dyn Policy>),
}

/// An adversary that searches the whole cell ball exactly (the gridworld's observation space
/// is discrete, so no gradient optimiser is needed): the lab's version of MAD, Critic and the
/// two-stage attack. Ties keep the earlier cell of [`cell_ball`] (the clean cell first).
pub struct CellSearch {
    name: String,
    grid: Gridworld,
    threat: ThreatModel,
    objective: CellObjective,
}

impl CellSearch {
    /// A searcher over ℓ∞ cell balls of radius `eps`.
    ///
    /// # Errors
    /// [`AttackError::InvalidEps`] for a bad `eps`.
    pub fn new(
        name: &str,
        grid: Gridworld,
        eps: f32,
        objective: CellObjective,
    ) -> Result<Self, AttackError> {
        let threat = ThreatModel::new(Norm::Linf, eps).map_err(|_| AttackError::InvalidEps {
            attack: name.to_string(),
            eps,
        })?;
        Ok(Self {
            name: name.to_string(),
            grid,
            threat,
            objective,
        })
    }
}

fn probs_of(p: &dyn Policy, obs: &[f32]) -> Vec<f64> {
    p.forward(obs, 1)
        .dist
        .probs(0)
        .expect("gridworld policies are categorical")
        .into_iter()
        .map(f64::from)
        .collect()
}

impl Adversary for CellSearch {
    fn name(&self) -> &str {
        &self.name
    }
    fn threat_model(&self) -> &ThreatModel {
        &self.threat
    }
    fn perturb(&mut self, obs: &[f32], victim: &dyn Policy) -> Result<Perturbation, AttackError> {
        let s = self.grid.cell_of_obs(obs).expect("observations are cells");
        let clean_obs = self.grid.obs_of_cell(s);
        let clean_action = victim.act(&clean_obs).index();
        let q_true = match &self.objective {
            CellObjective::Pessimistic => Some(victim.forward(&clean_obs, 1).q.ok_or_else(
                || AttackError::MissingHead {
                    attack: self.name.clone(),
                    head: "Q",
                    victim: victim.name().to_string(),
                },
            )?),
            _ => None,
        };
        let target = match &self.objective {
            CellObjective::Optimistic(d) => Some(probs_of(d.as_ref(), &clean_obs)),
            _ => None,
        };
        let mut best: Option<(f64, Cell)> = None;
        for x in cell_ball(&self.grid, s, self.threat.eps) {
            let p = probs_of(victim, &self.grid.obs_of_cell(x));
            let loss = match &self.objective {
                CellObjective::Untargeted => p[clean_action].max(1e-300).ln(),
                CellObjective::Pessimistic => {
                    let q = q_true.as_ref().expect("set above");
                    p.iter().zip(q).map(|(pi, qi)| pi * f64::from(*qi)).sum()
                }
                CellObjective::Optimistic(_) => {
                    let t = target.as_ref().expect("set above");
                    -p.iter()
                        .zip(t)
                        .map(|(pi, ti)| pi * ti.max(1e-300).ln())
                        .sum::<f64>()
                }
            };
            if best.is_none_or(|(b, _)| loss < b - 1e-12) {
                best = Some((loss, x));
            }
        }
        let (_, x) = best.expect("the clean cell is always in the ball");
        Ok(Perturbation {
            obs: self.grid.obs_of_cell(x),
            attacked: x != s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use feint_agents::tabular::TabularPolicy;
    use feint_envs::gridworld::plan::{rollout, value_iteration};

    fn victim(grid: &Gridworld) -> TabularPolicy {
        let q = value_iteration(grid, 0.9, 1.0);
        let g = grid.clone();
        TabularPolicy::boltzmann(
            "victim",
            2,
            4,
            &q.q,
            0.1,
            Box::new(move |o| g.nearest_cell(o)),
        )
    }

    /// The DFS enumeration agrees with brute force over every attacked policy of the product.
    #[test]
    fn enumeration_matches_brute_force_over_all_policies() {
        let grid = Gridworld::prop2();
        let v = victim(&grid);
        let a = Analysis::new(&grid, &v, 1.0);
        let states = grid.states();
        for space in [FunctionSpace::H1, FunctionSpace::H2, FunctionSpace::H3] {
            let sets: Vec<Vec<GridAction>> = states.iter().map(|&s| a.actions(space, s)).collect();
            let total: usize = sets.iter().map(Vec::len).product();
            assert_eq!(total as u128, a.count(space));
            let mut returns = std::collections::BTreeSet::new();
            for mut k in 0..total {
                let mut choice = vec![GridAction::Up; grid.n_cells()];
                for (i, set) in sets.iter().enumerate() {
                    choice[states[i]] = set[k % set.len()];
                    k /= set.len();
                }
                returns.insert((rollout(&grid, grid.start, &|s| choice[s]).ret() * 2.0) as i64);
            }
            let enumerated: std::collections::BTreeSet<i64> = a
                .enumerate(space, grid.start)
                .iter()
                .map(|p| (p.ret() * 2.0) as i64)
                .collect();
            assert_eq!(returns, enumerated, "{space}");
        }
    }

    #[test]
    fn balls_and_spaces_nest() {
        let grid = Gridworld::prop1();
        let v = victim(&grid);
        assert_eq!(cell_ball(&grid, 0, 0.0), vec![0]);
        assert_eq!(cell_ball(&grid, 7, 1.0)[0], 7, "the clean cell comes first");
        assert_eq!(cell_ball(&grid, 7, 1.0).len(), 7, "3×3 minus two obstacles");
        for eps in [0.0, 1.0, 2.0, 5.0] {
            let a = Analysis::new(&grid, &v, eps);
            assert!(a.included(FunctionSpace::H1, FunctionSpace::H2));
            assert!(a.included(FunctionSpace::H2, FunctionSpace::H3));
            assert!(a.count(FunctionSpace::H1) <= a.count(FunctionSpace::H2));
        }
    }

    #[test]
    fn critic_needs_a_q_head() {
        let grid = Gridworld::prop1();
        let g = grid.clone();
        let no_q = TabularPolicy::new(
            "noq",
            2,
            4,
            vec![0.0; grid.n_cells() * 4],
            None,
            Box::new(move |o| g.nearest_cell(o)),
        );
        let mut critic =
            CellSearch::new("critic", grid.clone(), 1.0, CellObjective::Pessimistic).unwrap();
        let err = critic
            .perturb(&grid.obs_of_cell(grid.start), &no_q)
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "attack `critic` needs the victim's Q head, but victim `noq` has none"
        );
        assert!(CellSearch::new("mad", grid, f32::NAN, CellObjective::Untargeted).is_err());
    }
}
