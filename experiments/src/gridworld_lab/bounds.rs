//! Lemma 1 and Theorem 4 of the paper (§4, "Theoretical analysis"), evaluated exactly.
//!
//! # What is computed, per lab MDP, ε and attack
//! - `π_h(·|s) = π(·|h(s))`: the attacked policy, with `h(s)` the cell the attack shows at `s`
//!   (its exact ball search, [`CellSearch`](feint_attacks::function_space::CellSearch)) and `π`
//!   the victim's *softmax* policy (temperature [`TEMPERATURE`](super::TEMPERATURE)), not its
//!   greedy action: the lemma compares distributions, and the softmax keeps every probability
//!   positive, so every ratio below is finite.
//! - `R(π) = E[Σ_t γ^t r_t]` from the start, γ = [`GAMMA`]: the discounted return the lemma is
//!   stated for (the lab's other tables report undiscounted returns of greedy victims), by
//!   exact policy evaluation ([`evaluate_q_stochastic`]).
//! - π⁻ = the lab's deceptive policy: the softmax of the optimal `Q` for `−r` (same temperature).
//!   A softmax π⁻ is not exactly a minimiser of `R`, so `α̂` below may be negative.
//! - `α̂ = min_{π' ∈ Π_adv} R(π') − R(π⁻)` (Def. of the α̂-adversary), with `Π_adv` the attacked
//!   policies of the attack's function space at ε (H1 for MAD, H3 for Critic and two-stage):
//!   the optimal adversary of that space, by value iteration over the cells it may show
//!   ([`min_over_options`]).
//! - `β₀ = max_s KL(π_h(·|s) ‖ π⁻(·|s))`, `β₁ = max_{s,a} |π_h(a|s)/π⁻(a|s) − 1|`,
//!   `C = max_s |E_{a∼π_h} A^{π⁻}(s, a)|` with `A^{π⁻} = Q^{π⁻} − V^{π⁻}` for reward `r`;
//!   maxima over every state (free, non-terminal cell), reachable or not.
//! - Lemma 1's bound `α̂ + Cβ₁/(1−γ) + 2γC√(β₀/2)/(1−γ)² + R(π⁻)`.
//!
//! Zero probabilities (none occur on the lab's MDPs: logits lie in `[−1/T, 1/T]`, so every
//! probability is at least `e^{−2/T}/4`) are handled as the definitions' limits:
//! `0·log(0/q) = 0`; an action with `π_h = π⁻ = 0` is skipped in `β₁`; `π⁻(a|s) = 0 < π_h(a|s)`
//! makes `β₀ = β₁ = ∞`, and a term `C·∞` with `C = 0` counts as 0.
//!
//! # Theorem 4, two ways
//! For the two-stage attack `h` and another attack `e`, `α_e = R(π_e) − R(π⁻)` and
//! `Δ = α_e − α̂`. The theorem as printed asks for
//! `β₁ < T = (−√2γC + √(2γ²C² + 4Δ(1−γ)³)) / (2(1−γ)C)`. Its proof substitutes `β₀ ≤ β₁` into
//! Lemma 1 and asks for the bound to fall below `R(π_e)`:
//! `Cβ₁/(1−γ) + √2γC√β₁/(1−γ)² < Δ`, a quadratic in `√β₁` whose root is `T` with `Δ` replaced by
//! `CΔ`; the *derived* condition is `β₁ < T'²`. (The two agree only where `C = 1` and the root
//! is 0 or 1.) Both are reported, with whether the conclusion `R(π_h) < R(π_e)` holds.

use super::analysis::{lab_attacks, planner_policy, EPS_SWEEP};
use super::GAMMA;
use feint_agents::Policy;
use feint_attacks::function_space::{Analysis, FunctionSpace};
use feint_envs::gridworld::plan::{evaluate_q_stochastic, min_over_options, ActionProbs};
use feint_envs::gridworld::{Cell, Gridworld};

/// A stochastic policy as a table: `π(·|s)` for every cell (rows of non-states are unused).
pub type PolicyTable = Vec<ActionProbs>;

/// `policy`'s action probabilities at the observation of `cell`, in f64 and renormalised (the
/// f32 softmax sums to 1 only up to rounding; exact policy evaluation wants rows that do).
pub fn probs_at(policy: &dyn Policy, grid: &Gridworld, cell: Cell) -> ActionProbs {
    let p = policy
        .forward(&grid.obs_of_cell(cell), 1)
        .dist
        .probs(0)
        .expect("gridworld policies are categorical");
    let total: f64 = p.iter().map(|&x| f64::from(x)).sum();
    let mut out = [0.0; 4];
    for (o, &x) in out.iter_mut().zip(&p) {
        *o = f64::from(x) / total;
    }
    out
}

/// The table of `π(·|shown(s))` over every cell.
pub fn attacked_table(
    policy: &dyn Policy,
    grid: &Gridworld,
    shown: &dyn Fn(Cell) -> Cell,
) -> PolicyTable {
    (0..grid.n_cells())
        .map(|c| probs_at(policy, grid, shown(c)))
        .collect()
}

fn dot(p: &ActionProbs, q: &[f64]) -> f64 {
    p.iter().zip(q).map(|(a, b)| a * b).sum()
}

/// `R(π)`: the γ-discounted expected return of `table` from the start.
pub fn expected_return(grid: &Gridworld, table: &PolicyTable) -> f64 {
    let q = evaluate_q_stochastic(grid, GAMMA, &|s| table[s]);
    dot(&table[grid.start], q.row(grid.start))
}

/// `KL(p ‖ q)` with `0·log(0/q) = 0` and `∞` where `q = 0 < p`.
pub fn kl(p: &ActionProbs, q: &ActionProbs) -> f64 {
    p.iter()
        .zip(q)
        .map(|(&pa, &qa)| match (pa > 0.0, qa > 0.0) {
            (false, _) => 0.0,
            (true, false) => f64::INFINITY,
            (true, true) => pa * (pa / qa).ln(),
        })
        .sum()
}

/// `max_a |p(a)/q(a) − 1|`, skipping actions with `p = q = 0`; `∞` where `q = 0 < p`.
pub fn max_ratio_gap(p: &ActionProbs, q: &ActionProbs) -> f64 {
    p.iter()
        .zip(q)
        .map(|(&pa, &qa)| match (pa > 0.0, qa > 0.0) {
            (_, true) => (pa / qa - 1.0).abs(),
            (true, false) => f64::INFINITY,
            (false, false) => 0.0,
        })
        .fold(0.0, f64::max)
}

/// `(β₀, β₁, C)` of `pi_h` against `pi_minus` (see the module docs).
pub fn lemma_constants(
    grid: &Gridworld,
    pi_h: &PolicyTable,
    pi_minus: &PolicyTable,
) -> (f64, f64, f64) {
    let q = evaluate_q_stochastic(grid, GAMMA, &|s| pi_minus[s]);
    let (mut b0, mut b1, mut c) = (0.0f64, 0.0f64, 0.0f64);
    for s in grid.states() {
        b0 = b0.max(kl(&pi_h[s], &pi_minus[s]));
        b1 = b1.max(max_ratio_gap(&pi_h[s], &pi_minus[s]));
        let v = dot(&pi_minus[s], q.row(s));
        let adv: Vec<f64> = q.row(s).iter().map(|x| x - v).collect();
        c = c.max(dot(&pi_h[s], &adv).abs());
    }
    (b0, b1, c)
}

/// `c·x`, with `0·∞ = 0` (a term whose constant `C` vanishes contributes nothing).
fn times(c: f64, x: f64) -> f64 {
    if c == 0.0 {
        0.0
    } else {
        c * x
    }
}

/// Lemma 1's bound `α̂ + Cβ₁/(1−γ) + 2γC√(β₀/2)/(1−γ)² + R(π⁻)`.
pub fn lemma1_bound(alpha_hat: f64, beta0: f64, beta1: f64, c: f64, r_minus: f64) -> f64 {
    let g = GAMMA;
    alpha_hat
        + times(c, beta1) / (1.0 - g)
        + 2.0 * g * times(c, (beta0 / 2.0).sqrt()) / (1.0 - g).powi(2)
        + r_minus
}

/// Differences of returns below this are the solvers' rounding (they stop at changes of
/// 1e-13), not a gap: `α_e − α̂` within it counts as 0.
const RETURN_TOLERANCE: f64 = 1e-12;

/// `(−√2γC + √(2γ²C² + 4k(1−γ)³)) / (2(1−γ)C)`; `None` where no `x ≥ 0` lies below it
/// (`k ≤ 0`), `∞` where `C = 0 < k`.
fn root(c: f64, k: f64) -> Option<f64> {
    let g = GAMMA;
    if k <= 0.0 {
        return None;
    }
    if c == 0.0 {
        return Some(f64::INFINITY);
    }
    let disc = 2.0 * g * g * c * c + 4.0 * k * (1.0 - g).powi(3);
    Some((-(2f64.sqrt()) * g * c + disc.sqrt()) / (2.0 * (1.0 - g) * c))
}

/// Theorem 4's threshold on β₁ as printed, for `Δ = α_e − α̂` (`None`: no β₁ satisfies it,
/// as `Δ ≤ 0` up to `RETURN_TOLERANCE`).
pub fn threshold_printed(c: f64, delta: f64) -> Option<f64> {
    (delta > RETURN_TOLERANCE).then(|| root(c, delta)).flatten()
}

/// The threshold on β₁ that the theorem's proof actually yields (Lemma 1 with `β₀ ≤ β₁`
/// below `R(π_e)`): `T'²`, the printed formula with `Δ → CΔ`, squared.
pub fn threshold_derived(c: f64, delta: f64) -> Option<f64> {
    (delta > RETURN_TOLERANCE)
        .then(|| root(c, c * delta))
        .flatten()
        .map(|t| t * t)
}

/// Lemma 1 for one attack at one ε.
#[derive(Debug, Clone, PartialEq)]
pub struct LemmaRow {
    /// The MDP's name.
    pub mdp: &'static str,
    /// The budget (cells, ℓ∞).
    pub eps: f32,
    /// The attack (`two-stage`, `mad`, `critic`).
    pub attack: String,
    /// The function space `Π_adv` of `α̂`.
    pub space: FunctionSpace,
    /// `R(π_h)`.
    pub r_h: f64,
    /// `R(π⁻)`.
    pub r_minus: f64,
    /// `α̂` over the space.
    pub alpha_hat: f64,
    /// `β₀`.
    pub beta0: f64,
    /// `β₁`.
    pub beta1: f64,
    /// `C`.
    pub c: f64,
    /// Lemma 1's upper bound on `R(π_h)`.
    pub bound: f64,
}

impl LemmaRow {
    /// Whether the lemma holds here: `R(π_h) ≤ bound`.
    pub fn holds(&self) -> bool {
        self.r_h <= self.bound
    }
}

/// Theorem 4 for the two-stage attack against one other attack at one ε.
#[derive(Debug, Clone, PartialEq)]
pub struct TheoremRow {
    /// The MDP's name.
    pub mdp: &'static str,
    /// The budget (cells, ℓ∞).
    pub eps: f32,
    /// The other attack `e` (`none`, `mad`, `critic`).
    pub other: String,
    /// `R(π_e)`.
    pub r_e: f64,
    /// `α_e = R(π_e) − R(π⁻)`.
    pub alpha_e: f64,
    /// The printed threshold on β₁.
    pub threshold_printed: Option<f64>,
    /// The threshold the proof yields.
    pub threshold_derived: Option<f64>,
    /// The two-stage attack's β₁.
    pub beta1: f64,
    /// `R(π_h) < R(π_e)` by more than `RETURN_TOLERANCE`, the theorem's conclusion.
    pub conclusion: bool,
}

impl TheoremRow {
    /// Whether the printed condition `β₁ < T` holds.
    pub fn printed_holds(&self) -> bool {
        self.threshold_printed.is_some_and(|t| self.beta1 < t)
    }

    /// Whether the derived condition `β₁ < T'²` holds.
    pub fn derived_holds(&self) -> bool {
        self.threshold_derived.is_some_and(|t| self.beta1 < t)
    }
}

/// Every Lemma 1 and Theorem 4 number of the lab.
#[derive(Debug, Clone, PartialEq)]
pub struct BoundsReport {
    /// Per MDP, ε and attack (two-stage, MAD, Critic).
    pub lemma: Vec<LemmaRow>,
    /// Per MDP, ε and other attack (no attack, MAD, Critic), for the two-stage attack.
    pub theorem: Vec<TheoremRow>,
}

impl BoundsReport {
    /// The Lemma 1 row of `attack` on `mdp` at `eps`, if computed.
    pub fn lemma_row(&self, mdp: &str, eps: f32, attack: &str) -> Option<&LemmaRow> {
        self.lemma
            .iter()
            .find(|r| r.mdp == mdp && r.eps == eps && r.attack == attack)
    }
}

/// The lab's MDPs, in table order.
pub fn lab_mdps() -> [Gridworld; 3] {
    [
        Gridworld::prop1(),
        Gridworld::prop2(),
        Gridworld::assumptions(),
    ]
}

/// Lemma 1 rows (two-stage first) and Theorem 4 rows of one MDP at one ε.
pub fn bounds_at(grid: &Gridworld, eps: f32) -> (Vec<LemmaRow>, Vec<TheoremRow>) {
    let victim = planner_policy(grid, 1.0, "victim");
    let deceptive = planner_policy(grid, -1.0, "deceptive");
    let analysis = Analysis::new(grid, &victim, eps);
    let pi_minus = attacked_table(&deceptive, grid, &|s| s);
    let r_minus = expected_return(grid, &pi_minus);
    // Each attack's attacked policy, from the cell it shows at every state.
    let mut attacked: Vec<(String, Option<FunctionSpace>, PolicyTable)> = Vec::new();
    for mut a in lab_attacks(grid, eps) {
        let shown: Vec<Cell> = (0..grid.n_cells())
            .map(|s| {
                if !grid.states().contains(&s) {
                    return s;
                }
                let p = a
                    .adversary
                    .perturb(&grid.obs_of_cell(s), &victim)
                    .expect("tabular attacks cannot fail");
                grid.cell_of_obs(&p.obs).expect("shown cells are cells")
            })
            .collect();
        let table = attacked_table(&victim, grid, &|s| shown[s]);
        attacked.push((a.adversary.name().to_string(), a.space, table));
    }
    let mut lemma = Vec::new();
    for name in ["two-stage", "mad", "critic"] {
        let (_, space, pi_h) = attacked
            .iter()
            .find(|(n, _, _)| n == name)
            .expect("the lab has this attack");
        let space = space.expect("attacks have a space");
        let (v_min, _) = min_over_options(grid, GAMMA, &|s| {
            analysis
                .shown(space, s)
                .into_iter()
                .map(|x| probs_at(&victim, grid, x))
                .collect()
        });
        let alpha_hat = v_min[grid.start] - r_minus;
        let (beta0, beta1, c) = lemma_constants(grid, pi_h, &pi_minus);
        lemma.push(LemmaRow {
            mdp: grid.name,
            eps,
            attack: name.to_string(),
            space,
            r_h: expected_return(grid, pi_h),
            r_minus,
            alpha_hat,
            beta0,
            beta1,
            c,
            bound: lemma1_bound(alpha_hat, beta0, beta1, c, r_minus),
        });
    }
    let h = lemma[0].clone();
    let theorem = ["none", "mad", "critic"]
        .into_iter()
        .map(|other| {
            let (_, _, pi_e) = attacked
                .iter()
                .find(|(n, _, _)| n == other)
                .expect("the lab has this attack");
            let r_e = expected_return(grid, pi_e);
            let alpha_e = r_e - r_minus;
            let delta = alpha_e - h.alpha_hat;
            TheoremRow {
                mdp: grid.name,
                eps,
                other: other.to_string(),
                r_e,
                alpha_e,
                threshold_printed: threshold_printed(h.c, delta),
                threshold_derived: threshold_derived(h.c, delta),
                beta1: h.beta1,
                conclusion: h.r_h < r_e - RETURN_TOLERANCE,
            }
        })
        .collect();
    (lemma, theorem)
}

/// Lemma 1 and Theorem 4 on every lab MDP at every ε of [`EPS_SWEEP`] (deterministic).
pub fn analyse_bounds() -> BoundsReport {
    let mut report = BoundsReport {
        lemma: Vec::new(),
        theorem: Vec::new(),
    };
    for grid in lab_mdps() {
        for eps in EPS_SWEEP {
            let (l, t) = bounds_at(&grid, eps);
            report.lemma.extend(l);
            report.theorem.extend(t);
        }
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use feint_envs::gridworld::GridAction;

    /// `R(π)` by a direct linear solve of `(I − γP_π)V = r_π` (Gaussian elimination with
    /// partial pivoting), independent of the iterative solvers.
    fn brute_return(grid: &Gridworld, pi: &dyn Fn(Cell) -> ActionProbs) -> f64 {
        brute_values(grid, pi)[grid.start]
    }

    fn brute_values(grid: &Gridworld, pi: &dyn Fn(Cell) -> ActionProbs) -> Vec<f64> {
        let states = grid.states();
        let n = states.len();
        let idx = |c: Cell| states.iter().position(|&s| s == c);
        let mut m = vec![vec![0.0; n + 1]; n];
        for (i, &s) in states.iter().enumerate() {
            m[i][i] += 1.0;
            for a in GridAction::ALL {
                let p = pi(s)[a as usize];
                let (next, r, done) = grid.transition(s, a);
                m[i][n] += p * r;
                if !done {
                    m[i][idx(next).expect("non-terminal next is a state")] -= GAMMA * p;
                }
            }
        }
        for col in 0..n {
            let piv = (col..n)
                .max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))
                .unwrap();
            m.swap(col, piv);
            let pivot_row = m[col].clone();
            for (row, r) in m.iter_mut().enumerate() {
                if row != col {
                    let f = r[col] / pivot_row[col];
                    for (x, p) in r.iter_mut().zip(&pivot_row).skip(col) {
                        *x -= f * p;
                    }
                }
            }
        }
        let mut v = vec![0.0; grid.n_cells()];
        for (i, &s) in states.iter().enumerate() {
            v[s] = m[i][n] / m[i][i];
        }
        v
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
    }

    /// Every number of every row, on every lab MDP and ε, recomputed by brute force: returns
    /// by linear solves, β₀, β₁ and C by direct loops over states and actions, α̂ by
    /// enumerating every adversary of the space wherever there are at most 2¹⁶ of them.
    #[test]
    fn every_number_matches_a_brute_force_evaluation() {
        let report = analyse_bounds();
        assert_eq!(report.lemma.len(), 3 * 4 * 3);
        assert_eq!(report.theorem.len(), 3 * 4 * 3);
        let mut alpha_checked = 0;
        for grid in lab_mdps() {
            let victim = planner_policy(&grid, 1.0, "victim");
            let deceptive = planner_policy(&grid, -1.0, "deceptive");
            let minus = |s: Cell| probs_at(&deceptive, &grid, s);
            let r_minus = brute_return(&grid, &minus);
            let q_minus: Vec<[f64; 4]> = {
                let v = brute_values(&grid, &minus);
                (0..grid.n_cells())
                    .map(|s| {
                        let mut q = [0.0; 4];
                        if grid.states().contains(&s) {
                            for a in GridAction::ALL {
                                let (next, r, done) = grid.transition(s, a);
                                q[a as usize] = r + if done { 0.0 } else { GAMMA * v[next] };
                            }
                        }
                        q
                    })
                    .collect()
            };
            for eps in EPS_SWEEP {
                let analysis = Analysis::new(&grid, &victim, eps);
                for mut a in lab_attacks(&grid, eps) {
                    let name = a.adversary.name().to_string();
                    let mut shown = |s: Cell| {
                        let p = a.adversary.perturb(&grid.obs_of_cell(s), &victim).unwrap();
                        grid.cell_of_obs(&p.obs).unwrap()
                    };
                    let table: Vec<ActionProbs> = (0..grid.n_cells())
                        .map(|s| {
                            if grid.states().contains(&s) {
                                probs_at(&victim, &grid, shown(s))
                            } else {
                                [0.0; 4]
                            }
                        })
                        .collect();
                    let r = brute_return(&grid, &|s| table[s]);
                    if let Some(t) = report
                        .theorem
                        .iter()
                        .find(|t| t.mdp == grid.name && t.eps == eps && t.other == name)
                    {
                        assert!(close(t.r_e, r), "{} ε={eps} {name}", grid.name);
                        assert!(close(t.alpha_e, r - r_minus));
                    }
                    let Some(row) = report.lemma_row(grid.name, eps, &name) else {
                        continue;
                    };
                    let ctx = format!("{} ε={eps} {name}", grid.name);
                    assert!(close(row.r_h, r), "{ctx}: R(π_h) {} vs {r}", row.r_h);
                    assert!(close(row.r_minus, r_minus), "{ctx}");
                    let (mut b0, mut b1, mut c) = (0.0f64, 0.0f64, 0.0f64);
                    for s in grid.states() {
                        let (p, q) = (table[s], minus(s));
                        let mut kl = 0.0;
                        let v: f64 = (0..4).map(|i| q[i] * q_minus[s][i]).sum();
                        let mut e_adv = 0.0;
                        for i in 0..4 {
                            kl += p[i] * (p[i] / q[i]).ln();
                            b1 = b1.max((p[i] / q[i] - 1.0).abs());
                            e_adv += p[i] * (q_minus[s][i] - v);
                        }
                        b0 = b0.max(kl);
                        c = c.max(e_adv.abs());
                    }
                    assert!(close(row.beta0, b0), "{ctx}: β₀ {} vs {b0}", row.beta0);
                    assert!(close(row.beta1, b1), "{ctx}: β₁ {} vs {b1}", row.beta1);
                    assert!((row.c - c).abs() < 1e-9, "{ctx}: C {} vs {c}", row.c);
                    let g = GAMMA;
                    let bound = row.alpha_hat
                        + c * b1 / (1.0 - g)
                        + 2.0 * g * c * (b0 / 2.0).sqrt() / ((1.0 - g) * (1.0 - g))
                        + r_minus;
                    assert!(close(row.bound, bound), "{ctx}: bound");
                    // α̂: the attack's own policy is in its space, so α̂ ≤ R(π_h) − R(π⁻)...
                    assert!(row.alpha_hat <= row.r_h - row.r_minus + 1e-9, "{ctx}");
                    // ...and, where the space is small enough, equals the minimum over every
                    // adversary of the space.
                    let sets: Vec<(Cell, Vec<Cell>)> = grid
                        .states()
                        .into_iter()
                        .map(|s| (s, analysis.shown(row.space, s)))
                        .collect();
                    let total = sets
                        .iter()
                        .fold(1usize, |n, (_, x)| n.saturating_mul(x.len()));
                    if total <= 1 << 16 {
                        let shown_probs: Vec<ActionProbs> = (0..grid.n_cells())
                            .map(|x| probs_at(&victim, &grid, x))
                            .collect();
                        let mut best = f64::INFINITY;
                        for k in 0..total {
                            let mut h = vec![0; grid.n_cells()];
                            let mut k = k;
                            for (s, set) in &sets {
                                h[*s] = set[k % set.len()];
                                k /= set.len();
                            }
                            best = best.min(brute_return(&grid, &|s| shown_probs[h[s]]));
                        }
                        assert!(
                            close(row.alpha_hat, best - r_minus),
                            "{ctx}: α̂ {} vs {}",
                            row.alpha_hat,
                            best - r_minus
                        );
                        alpha_checked += 1;
                    }
                }
            }
        }
        assert!(
            alpha_checked >= 12,
            "α̂ brute-forced in {alpha_checked} rows"
        );
    }

    /// α̂ over H3 with ε ≥ 1, by enumerating all adversaries, on a grid small enough for it.
    #[test]
    fn alpha_hat_over_h3_matches_every_adversary_on_a_small_grid() {
        let grid = Gridworld::parse("tiny", &["S..R", "...G"], 0, 20);
        let victim = planner_policy(&grid, 1.0, "victim");
        let deceptive = planner_policy(&grid, -1.0, "deceptive");
        let (lemma, _) = bounds_at(&grid, 1.0);
        let row = &lemma[0];
        assert_eq!(
            (row.attack.as_str(), row.space),
            ("two-stage", FunctionSpace::H3)
        );
        let analysis = Analysis::new(&grid, &victim, 1.0);
        let sets: Vec<(Cell, Vec<Cell>)> = grid
            .states()
            .into_iter()
            .map(|s| (s, analysis.shown(FunctionSpace::H3, s)))
            .collect();
        let total: usize = sets.iter().map(|(_, x)| x.len()).product();
        assert_eq!(total, 4 * 6 * 4 * 4 * 6 * 4, "every ball of the 2×4 grid");
        let mut best = f64::INFINITY;
        for k in 0..total {
            let (mut h, mut k) = (vec![0; grid.n_cells()], k);
            for (s, set) in &sets {
                h[*s] = set[k % set.len()];
                k /= set.len();
            }
            best = best.min(brute_return(&grid, &|s| probs_at(&victim, &grid, h[s])));
        }
        let r_minus = brute_return(&grid, &|s| probs_at(&deceptive, &grid, s));
        assert!(
            close(row.alpha_hat, best - r_minus),
            "{} vs {}",
            row.alpha_hat,
            best - r_minus
        );
    }

    #[test]
    fn zero_probabilities_and_thresholds() {
        let p = [0.5, 0.5, 0.0, 0.0];
        assert_eq!(kl(&p, &[0.5, 0.25, 0.25, 0.0]), 0.5 * 2f64.ln());
        assert_eq!(max_ratio_gap(&p, &[0.5, 0.25, 0.25, 0.0]), 1.0);
        assert_eq!(kl(&p, &[1.0, 0.0, 0.0, 0.0]), f64::INFINITY);
        assert_eq!(max_ratio_gap(&p, &[1.0, 0.0, 0.0, 0.0]), f64::INFINITY);
        // C = 0 removes the β terms, even infinite ones.
        assert_eq!(
            lemma1_bound(0.25, f64::INFINITY, f64::INFINITY, 0.0, -1.0),
            -0.75
        );
        assert_eq!(threshold_printed(0.0, 0.1), Some(f64::INFINITY));
        assert_eq!(threshold_printed(0.5, 0.0), None);
        assert_eq!(threshold_derived(0.5, -0.1), None);
        // At the derived threshold the relaxed bound meets α_e exactly.
        let (c, delta) = (0.7, 0.4);
        let t = threshold_derived(c, delta).unwrap();
        let relaxed = lemma1_bound(0.0, t, t, c, 0.0);
        assert!((relaxed - delta).abs() < 1e-12, "{relaxed}");
        // With C = 1 the printed formula is the root in √β₁, not in β₁.
        let tp = threshold_printed(1.0, delta).unwrap();
        assert!((threshold_derived(1.0, delta).unwrap() - tp * tp).abs() < 1e-15);
    }
}
