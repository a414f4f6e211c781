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

/// Action probabilities at one cell, in [`GridAction`] index order.
pub type ActionProbs = [f64; 4];

/// The one-step backup `Σ_a p(a) [r(s, a) + γ V(s')]` (no continuation past a terminal).
fn backup(grid: &Gridworld, gamma: f64, s: Cell, p: &ActionProbs, v: &[f64]) -> f64 {
    GridAction::ALL
        .iter()
        .zip(p)
        .map(|(&a, &pa)| {
            let (next, r, done) = grid.transition(s, a);
            pa * (r + if done { 0.0 } else { gamma * v[next] })
        })
        .sum()
}

/// `Q^π` of the deterministic policy `policy` (reward `r`, discount `gamma`).
pub fn evaluate_q(grid: &Gridworld, gamma: f64, policy: &dyn Fn(Cell) -> GridAction) -> QTable {
    evaluate_q_stochastic(grid, gamma, &|s| {
        let mut p = [0.0; 4];
        p[policy(s) as usize] = 1.0;
        p
    })
}

/// `Q^π` of the stochastic policy `policy` (`π(·|s)` per state; reward `r`, discount
/// `gamma`), by iterative policy evaluation to a fixed point (changes below 1e-13).
pub fn evaluate_q_stochastic(
    grid: &Gridworld,
    gamma: f64,
    policy: &dyn Fn(Cell) -> ActionProbs,
) -> QTable {
    let n = grid.n_cells();
    let states = grid.states();
    let probs: Vec<ActionProbs> = (0..n)
        .map(|s| {
            if states.contains(&s) {
                policy(s)
            } else {
                [0.0; 4]
            }
        })
        .collect();
    let mut v = vec![0.0; n];
    for _ in 0..10_000 {
        let mut delta: f64 = 0.0;
        for &s in &states {
            let new = backup(grid, gamma, s, &probs[s], &v);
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

/// The lowest discounted return (reward `r`) a chooser can force when, at every state `s`, it
/// picks one of the action distributions `options(s)` and keeps that choice (a stationary
/// deterministic choice; the optimal one, as in any MDP): value iteration with a minimum over
/// the options. Returns `V` per cell and the chosen option's index per cell (the first within
/// 1e-12 of the minimum; 0 for non-states).
///
/// This is the optimal-adversary problem of an SA-MDP whose adversary picks the shown cell.
///
/// # Panics
/// If `options(s)` is empty at a state (every state needs at least one choice).
pub fn min_over_options(
    grid: &Gridworld,
    gamma: f64,
    options: &dyn Fn(Cell) -> Vec<ActionProbs>,
) -> (Vec<f64>, Vec<usize>) {
    let n = grid.n_cells();
    let states = grid.states();
    let opts: Vec<Vec<ActionProbs>> = (0..n)
        .map(|s| {
            if states.contains(&s) {
                options(s)
            } else {
                Vec::new()
            }
        })
        .collect();
    assert!(
        states.iter().all(|&s| !opts[s].is_empty()),
        "min_over_options: every state needs at least one option"
    );
    let mut v = vec![0.0; n];
    let mut choice = vec![0; n];
    for _ in 0..10_000 {
        let mut delta: f64 = 0.0;
        for &s in &states {
            let values: Vec<f64> = opts[s]
                .iter()
                .map(|p| backup(grid, gamma, s, p, &v))
                .collect();
            let best = values.iter().copied().fold(f64::INFINITY, f64::min);
            choice[s] = values.iter().position(|&x| x <= best + 1e-12).unwrap_or(0);
            delta = delta.max((best - v[s]).abs());
            v[s] = best;
        }
        if delta < 1e-13 {
            break;
        }
    }
    (v, choice)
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

    #[test]
    fn stochastic_evaluation_and_the_minimum_over_options() {
        let g = Gridworld::prop1();
        // The uniform policy: Q^π satisfies its own Bellman equation.
        let q = evaluate_q_stochastic(&g, 0.9, &|_| [0.25; 4]);
        for s in g.states() {
            for a in GridAction::ALL {
                let (next, r, done) = g.transition(s, a);
                let v_next = if done {
                    0.0
                } else {
                    q.row(next).iter().sum::<f64>() / 4.0
                };
                assert!((q.row(s)[a as usize] - (r + 0.9 * v_next)).abs() < 1e-10);
            }
        }
        // Choosing among the four one-hot actions is the flipped-reward planner: min V = −V⁻.
        let one_hot = |a: usize| {
            let mut p = [0.0; 4];
            p[a] = 1.0;
            p
        };
        let (v, choice) = min_over_options(&g, 0.9, &|_| (0..4).map(one_hot).collect());
        let qd = value_iteration(&g, 0.9, -1.0);
        for s in g.states() {
            assert!((v[s] + qd.value(s)).abs() < 1e-10, "cell {s}");
            assert_eq!(choice[s], qd.greedy(s) as usize, "cell {s}");
        }
        // From S the lowest return is grey after 6 moves (S → s_g → (1,4) → grey): −γ^5.
        assert!(
            (v[g.start] + 0.9f64.powi(5)).abs() < 1e-10,
            "{}",
            v[g.start]
        );
    }
}
