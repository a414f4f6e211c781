//! Exact planning on a [`Gridworld`]: value iteration, policy evaluation, exact rollouts.
//!
//! Values are discounted by `gamma` (< 1, so that "optimal" means "shortest way to red");
//! episode returns reported by [`rollout`] are undiscounted, as RL tables report them.

use super::{Cell, GridAction, Gridworld};

/// `Q(s, a)` for every cell (rows of 4; zeros for non-states).
#[derive(Debug, Clone, PartialEq)]
pub struct QTable {
    /// `n_cells * 4` values, row-major by cell.
    pub q: Vec<f64>,
}

impl QTable {
    /// `Q(cell, ·)`.
    pub fn row(&self, cell: Cell) -> &[f64] {
        &self.q[cell * 4..cell * 4 + 4]
    }

    /// `max_a Q(cell, a)`.
    pub fn value(&self, cell: Cell) -> f64 {
        self.row(cell)
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The greedy action; ties (within 1e-12) go to the lowest index.
    pub fn greedy(&self, cell: Cell) -> GridAction {
        let row = self.row(cell);
        let best = self.value(cell);
        GridAction::from_index(row.iter().position(|&v| v >= best - 1e-12).unwrap_or(0))
    }
}

/// Optimal `Q` for reward `sign · r` (sign `+1`: the victim's task; `−1`: the flipped reward
/// that defines the deceptive policy π⁻), by value iteration to a fixed point.
pub fn value_iteration(grid: &Gridworld, gamma: f64, sign: f64) -> QTable {
    assert!(
        (0.0..1.0).contains(&gamma),
        "value_iteration: gamma must be in [0, 1)"
    );
    let n = grid.n_cells();
    let states = grid.states();
    let mut v = vec![0.0; n];
    let mut q = vec![0.0; n * 4];
    for _ in 0..10_000 {
        let mut delta: f64 = 0.0;
        for &s in &states {
            for a in GridAction::ALL {
                let (next, r, done) = grid.transition(s, a);
                let cont = if done { 0.0 } else { gamma * v[next] };
                q[s * 4 + a as usize] = sign * r + cont;
            }
            let best = q[s * 4..s * 4 + 4]
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            delta = delta.max((best - v[s]).abs());
            v[s] = best;
        }
        if delta < 1e-13 {
            break;
        }
    }
    QTable { q }
}

/// `Q^π` of the deterministic policy `policy` (reward `r`, discount `gamma`).
pub fn evaluate_q(grid: &Gridworld, gamma: f64, policy: &dyn Fn(Cell) -> GridAction) -> QTable {
    let n = grid.n_cells();
    let states = grid.states();
    let mut v = vec![0.0; n];
    for _ in 0..10_000 {
        let mut delta: f64 = 0.0;
        for &s in &states {
            let (next, r, done) = grid.transition(s, policy(s));
            let new = r + if done { 0.0 } else { gamma * v[next] };
            delta = delta.max((new - v[s]).abs());
            v[s] = new;
        }
        if delta < 1e-13 {
            break;
        }
    }
    let mut q = vec![0.0; n * 4];
    for &s in &states {
        for a in GridAction::ALL {
            let (next, r, done) = grid.transition(s, a);
            q[s * 4 + a as usize] = r + if done { 0.0 } else { gamma * v[next] };
        }
    }
    QTable { q }
}

/// How a deterministic rollout ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Entered red (+1).
    Red,
    /// Entered grey (−1).
    Grey,
    /// Revisited a state: a deterministic stationary policy then loops forever (return 0).
    Loop,
}

impl Outcome {
    /// The outcome of an undiscounted return: +1 red, −1 grey, 0 a loop (the inverse of
    /// [`Path::ret`]; one place for the mapping that rollouts, enumerations and the lab share).
    pub fn of_return(ret: f64) -> Self {
        if ret > 0.0 {
            Outcome::Red
        } else if ret < 0.0 {
            Outcome::Grey
        } else {
            Outcome::Loop
        }
    }
}

/// An exact rollout of a deterministic stationary policy.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    /// Visited cells, the start first, the terminal (if any) last.
    pub cells: Vec<Cell>,
    /// The action taken in each non-final cell.
    pub actions: Vec<GridAction>,
    /// How it ended.
    pub outcome: Outcome,
}

impl Path {
    /// The undiscounted return: +1, −1 or 0.
    pub fn ret(&self) -> f64 {
        match self.outcome {
            Outcome::Red => 1.0,
            Outcome::Grey => -1.0,
            Outcome::Loop => 0.0,
        }
    }
}

/// Follows `policy` from `start` until a terminal or a repeated state.
pub fn rollout(grid: &Gridworld, start: Cell, policy: &dyn Fn(Cell) -> GridAction) -> Path {
    let mut seen = vec![false; grid.n_cells()];
    let mut cells = vec![start];
    let mut actions = Vec::new();
    let mut s = start;
    loop {
        seen[s] = true;
        let a = policy(s);
        actions.push(a);
        let (next, r, done) = grid.transition(s, a);
        cells.push(next);
        if done {
            let outcome = Outcome::of_return(r);
            return Path {
                cells,
                actions,
                outcome,
            };
        }
        if seen[next] {
            return Path {
                cells,
                actions,
                outcome: Outcome::Loop,
            };
        }
        s = next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn optimal_and_deceptive_policies_of_prop1() {
        let g = Gridworld::prop1();
        let q = value_iteration(&g, 0.9, 1.0);
        let opt = rollout(&g, g.start, &|s| q.greedy(s));
        assert_eq!(opt.outcome, Outcome::Red);
        assert_eq!(opt.actions.len(), 6, "shortest path to red is 6 moves");
        // V*(start) = γ^5 (reward on the sixth move).
        assert!((q.value(g.start) - 0.9f64.powi(5)).abs() < 1e-9);
        let qd = value_iteration(&g, 0.9, -1.0);
        let dec = rollout(&g, g.start, &|s| qd.greedy(s));
        assert_eq!(dec.outcome, Outcome::Grey);
        // Q^π of the optimal policy equals Q*.
        let qpi = evaluate_q(&g, 0.9, &|s| q.greedy(s));
        for (a, b) in qpi.q.iter().zip(&q.q) {
            assert!((a - b).abs() < 1e-9);
        }
    }
}
