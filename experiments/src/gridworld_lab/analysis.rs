//! The lab's numbers: propositions 1–2, Theorem 3's inclusions, and the two assumptions.

use super::{GAMMA, TEMPERATURE};
use feint_agents::tabular::TabularPolicy;
use feint_agents::Policy;
use feint_attacks::function_space::{
    enumerate_paths, worst_of, Analysis, CellObjective, CellSearch, FunctionSpace,
};
use feint_attacks::{evaluate_observed, Adversary, NoAttack};
use feint_envs::gridworld::plan::{rollout, value_iteration, Path};
use feint_envs::gridworld::{GridAction, Gridworld, GridworldEnv};
use feint_envs::wrappers::TimeLimit;

/// The tabular softmax policy of the optimal Q for reward `sign · r`.
pub fn planner_policy(grid: &Gridworld, sign: f64, name: &str) -> TabularPolicy {
    let q = value_iteration(grid, GAMMA, sign);
    let g = grid.clone();
    // The Q head is always the victim's own Q for r (the Critic reads it), so flip it back.
    let q_r: Vec<f64> = q.q.iter().map(|v| v * sign).collect();
    let logits: Vec<f32> = q.q.iter().map(|v| (v / TEMPERATURE) as f32).collect();
    TabularPolicy::new(
        name,
        2,
        4,
        logits,
        Some(q_r.iter().map(|&v| v as f32).collect()),
        Box::new(move |o: &[f32]| g.nearest_cell(o)),
    )
}

/// One function space at one ε.
#[derive(Debug, Clone, PartialEq)]
pub struct SpaceRow {
    /// The budget (cells, ℓ∞).
    pub eps: f32,
    /// The space.
    pub space: FunctionSpace,
    /// Distinct deterministic attacked policies.
    pub count: u128,
    /// Distinct trajectories from the start.
    pub trajectories: usize,
    /// Lowest return from the start over the space.
    pub min_return_start: f64,
    /// Lowest return from `s_g` over the space.
    pub min_value_sg: f64,
    /// The actions the space allows at `s_g`.
    pub actions_sg: Vec<GridAction>,
    /// A lowest-return trajectory from the start.
    pub worst_path: Path,
    /// A lowest-return trajectory from `s_g`.
    pub worst_path_sg: Path,
}

/// A proposition's counter-example, analysed.
#[derive(Debug, Clone, PartialEq)]
pub struct PropReport {
    /// The MDP.
    pub grid: Gridworld,
    /// The victim's own trajectory.
    pub optimal_path: Path,
    /// A worst-case (minimum-return, unconstrained) trajectory.
    pub worst_case_path: Path,
    /// The worst case return from the start (−1 in both propositions).
    pub worst_case_return: f64,
    /// Whether *every* worst-case trajectory passes `s_g` and takes `worst_case_action_sg`.
    pub all_worst_cases_take: bool,
    /// The action every worst-case trajectory takes at `s_g`.
    pub worst_case_action_sg: GridAction,
    /// The victim's clean action at `s_g`.
    pub victim_action_sg: GridAction,
    /// Rows for every ε of the sweep and every space.
    pub rows: Vec<SpaceRow>,
    /// Whether `H1 ⊆ H2 ⊆ H3` held at every ε.
    pub inclusions_hold: bool,
    /// The ε the proposition is stated at.
    pub headline_eps: f32,
}

impl PropReport {
    /// The row of `space` at `eps`.
    pub fn row(&self, eps: f32, space: FunctionSpace) -> &SpaceRow {
        self.rows
            .iter()
            .find(|r| r.eps == eps && r.space == space)
            .expect("row exists")
    }
}

/// One attack on the assumptions gridworld.
#[derive(Debug, Clone, PartialEq)]
pub struct AssumptionRow {
    /// Attack name.
    pub attack: String,
    /// Which assumption / space it follows.
    pub kind: &'static str,
    /// Its return (one deterministic episode).
    pub ret: f64,
    /// Episode length.
    pub len: usize,
    /// Fraction of steps attacked.
    pub attack_rate: f64,
    /// Its trajectory.
    pub path: Path,
}

/// Everything the lab prints and draws.
#[derive(Debug, Clone, PartialEq)]
pub struct LabReport {
    /// Prop. 1 (Fig. 3).
    pub prop1: PropReport,
    /// Prop. 2 (Fig. 4).
    pub prop2: PropReport,
    /// The assumptions gridworld.
    pub assumptions_grid: Gridworld,
    /// The assumptions gridworld's ε.
    pub assumptions_eps: f32,
    /// The deceptive policy's own trajectory there (the lowest reachable return).
    pub deceptive_path: Path,
    /// Attacks on it.
    pub assumptions: Vec<AssumptionRow>,
}

/// The ε sweep of the proposition tables.
pub const EPS_SWEEP: [f32; 4] = [0.0, 1.0, 2.0, 3.0];

fn prop_report(grid: Gridworld, headline_eps: f32) -> PropReport {
    let victim = planner_policy(&grid, 1.0, "victim");
    let s_g = grid.s_g.expect("proposition grids mark s_g");
    let q = value_iteration(&grid, GAMMA, 1.0);
    let optimal_path = rollout(&grid, grid.start, &|s| q.greedy(s));
    let all = enumerate_paths(&grid, grid.start, &|_| GridAction::ALL.to_vec());
    let worst_case_path = worst_of(all.clone());
    let worst_case_return = worst_case_path.ret();
    let at_sg = |p: &Path| p.cells.iter().position(|&c| c == s_g).map(|i| p.actions[i]);
    let worst_case_action_sg = at_sg(&worst_case_path).unwrap_or(GridAction::Up);
    let all_worst_cases_take = all
        .iter()
        .filter(|p| p.ret() == worst_case_return)
        .all(|p| at_sg(p) == Some(worst_case_action_sg));
    let mut rows = Vec::new();
    let mut inclusions_hold = true;
    for eps in EPS_SWEEP {
        let a = Analysis::new(&grid, &victim, eps);
        inclusions_hold &= a.included(FunctionSpace::H1, FunctionSpace::H2)
            && a.included(FunctionSpace::H2, FunctionSpace::H3);
        for space in [FunctionSpace::H1, FunctionSpace::H2, FunctionSpace::H3] {
            let paths = a.enumerate(space, grid.start);
            let trajectories = paths.len();
            let worst_path = worst_of(paths);
            let worst_sg = a.worst(space, s_g);
            rows.push(SpaceRow {
                eps,
                space,
                count: a.count(space),
                trajectories,
                min_return_start: worst_path.ret(),
                min_value_sg: worst_sg.ret(),
                worst_path_sg: worst_sg,
                actions_sg: a.actions(space, s_g),
                worst_path,
            });
        }
    }
    let victim_action_sg = GridAction::from_index(victim.act(&grid.obs_of_cell(s_g)).index());
    PropReport {
        grid,
        optimal_path,
        worst_case_path,
        worst_case_return,
        all_worst_cases_take,
        worst_case_action_sg,
        victim_action_sg,
        rows,
        inclusions_hold,
        headline_eps,
    }
}

/// One of the lab's attacks, with the space it searches.
pub struct LabAttack {
    /// The adversary (its name is the attack's: `none`, `mad`, `critic`, `two-stage`).
    pub adversary: Box<dyn Adversary>,
    /// Which assumption / space it follows, for tables.
    pub kind: &'static str,
    /// The function space its attacked policies belong to (`None` for no attack).
    pub space: Option<FunctionSpace>,
}

/// The lab's four attacks at budget `eps`: none, MAD (H1), Critic (H3, pessimistic) and the
/// two-stage attack toward π⁻ (H3, optimistic), each searching the whole cell ball exactly.
///
/// # Panics
/// For a negative or non-finite `eps` (the lab's ε grid is compiled in).
pub fn lab_attacks(grid: &Gridworld, eps: f32) -> Vec<LabAttack> {
    let search = |name: &str, objective| -> Box<dyn Adversary> {
        Box::new(CellSearch::new(name, grid.clone(), eps, objective).expect("valid eps"))
    };
    vec![
        LabAttack {
            adversary: Box::new(NoAttack::new()),
            kind: "no attack",
            space: None,
        },
        LabAttack {
            adversary: search("mad", CellObjective::Untargeted),
            kind: "H1, untargeted",
            space: Some(FunctionSpace::H1),
        },
        LabAttack {
            adversary: search("critic", CellObjective::Pessimistic),
            kind: "H3, pessimistic: argmin Q^π",
            space: Some(FunctionSpace::H3),
        },
        LabAttack {
            adversary: search(
                "two-stage",
                CellObjective::Optimistic(Box::new(planner_policy(grid, -1.0, "deceptive"))),
            ),
            kind: "H3, optimistic: toward π⁻",
            space: Some(FunctionSpace::H3),
        },
    ]
}

/// Runs one deterministic episode of `adversary` against `victim` and records its path.
pub fn attack_row(
    grid: &Gridworld,
    victim: &dyn Policy,
    mut adversary: Box<dyn Adversary>,
    kind: &'static str,
) -> AssumptionRow {
    let mut env = TimeLimit::new(GridworldEnv::new(grid.clone()), grid.max_steps);
    let mut cells = vec![grid.start];
    let mut actions = Vec::new();
    let stats = evaluate_observed(
        &mut env,
        victim,
        adversary.as_mut(),
        1,
        0,
        &mut |step, _| {
            let s = grid.cell_of_obs(step.obs).expect("observations are cells");
            let a = GridAction::from_index(step.action.index());
            actions.push(a);
            cells.push(grid.transition(s, a).0);
        },
    )
    .expect("tabular attacks cannot fail");
    // A deterministic stationary attack repeats itself after the first revisited state: keep
    // the trajectory up to that state (as `rollout` does), so figures draw each move once.
    if let Some(cut) = (1..cells.len()).find(|&i| cells[..i].contains(&cells[i])) {
        cells.truncate(cut + 1);
        actions.truncate(cut);
    }
    let ret = stats.returns[0];
    let outcome = feint_envs::gridworld::plan::Outcome::of_return(ret);
    AssumptionRow {
        attack: adversary.name().to_string(),
        kind,
        ret,
        len: stats.lengths[0],
        attack_rate: stats.attack_rate(),
        path: Path {
            cells,
            actions,
            outcome,
        },
    }
}

/// Computes the whole lab (deterministic; a few milliseconds).
pub fn analyse() -> LabReport {
    let prop1 = prop_report(Gridworld::prop1(), 2.0);
    let prop2 = prop_report(Gridworld::prop2(), 1.0);

    let grid = Gridworld::assumptions();
    let eps = 1.0;
    let victim = planner_policy(&grid, 1.0, "victim");
    let qd = value_iteration(&grid, GAMMA, -1.0);
    let deceptive_path = rollout(&grid, grid.start, &|s| qd.greedy(s));
    let assumptions = lab_attacks(&grid, eps)
        .into_iter()
        .map(|a| attack_row(&grid, &victim, a.adversary, a.kind))
        .collect();
    LabReport {
        prop1,
        prop2,
        assumptions_grid: grid,
        assumptions_eps: eps,
        deceptive_path,
        assumptions,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use feint_attacks::function_space::FunctionSpace::{H1, H2, H3};
    use GridAction::{Down, Right, Up};

    #[test]
    fn proposition_1_holds_with_its_numbers() {
        let p = analyse().prop1;
        assert_eq!(p.optimal_path.ret(), 1.0);
        assert_eq!(p.victim_action_sg, Right);
        assert_eq!(p.worst_case_return, -1.0);
        assert!(p.all_worst_cases_take, "every worst case passes s_g");
        assert_eq!(p.worst_case_action_sg, Right, "and moves right there");
        for eps in [1.0, 2.0, 3.0] {
            let h1 = p.row(eps, H1);
            assert!(
                !h1.actions_sg.contains(&Right),
                "ε={eps}: H1 never keeps a* at s_g"
            );
            assert_eq!(
                h1.min_value_sg, 0.0,
                "ε={eps}: min over H1 of V(s_g) = 0 > −1"
            );
            assert_eq!(h1.min_return_start, 0.0);
        }
        // With an appropriate noise level the targeted space reaches the worst case...
        assert_eq!(p.row(2.0, H3).min_value_sg, -1.0);
        assert_eq!(p.row(2.0, H3).min_return_start, -1.0);
        // ...but not with too small a budget.
        assert_eq!(p.row(1.0, H3).min_return_start, 0.0);
        assert_eq!(p.row(0.0, H3).min_return_start, 1.0);
        assert_eq!(
            (
                p.row(2.0, H1).count,
                p.row(2.0, H2).count,
                p.row(2.0, H3).count
            ),
            (256, 52_488, 177_147)
        );
        assert!(p.inclusions_hold);
    }

    #[test]
    fn proposition_2_holds_with_its_numbers() {
        let p = analyse().prop2;
        assert_eq!(p.optimal_path.ret(), 1.0);
        assert_eq!(p.victim_action_sg, Right);
        assert!(p.all_worst_cases_take);
        assert_eq!(p.worst_case_action_sg, Up);
        let (h1, h2, h3) = (p.row(1.0, H1), p.row(1.0, H2), p.row(1.0, H3));
        assert_eq!(
            h1.actions_sg,
            vec![Down],
            "the one untargeted attack turns right into down"
        );
        assert_eq!(
            h2.actions_sg,
            vec![Right, Down],
            "H2 chooses between {{right, down}}"
        );
        assert_eq!(
            (h1.min_value_sg, h2.min_value_sg),
            (0.0, 0.0),
            "V(s_g) ≥ 0 > −1"
        );
        assert_eq!(h3.min_value_sg, -1.0);
        assert_eq!(h3.min_return_start, -1.0);
        for eps in [2.0, 3.0] {
            assert_eq!(p.row(eps, H2).min_return_start, 0.0, "ε={eps}");
        }
        assert!(p.inclusions_hold);
    }

    #[test]
    fn optimistic_assumption_beats_the_pessimistic_one() {
        let r = analyse();
        let ret = |name: &str| {
            r.assumptions
                .iter()
                .find(|a| a.attack == name)
                .expect(name)
                .ret
        };
        assert_eq!(ret("none"), 1.0);
        assert_eq!(ret("critic"), 0.0);
        assert_eq!(ret("mad"), 0.0);
        assert_eq!(ret("two-stage"), -1.0);
        assert_eq!(
            r.deceptive_path.ret(),
            -1.0,
            "two-stage reaches π⁻'s own return"
        );
        assert!(ret("two-stage") < ret("critic"));
    }

    #[test]
    fn the_report_is_deterministic() {
        let a = super::super::markdown(&analyse());
        let b = super::super::markdown(&analyse());
        assert_eq!(a, b);
        assert!(
            a.contains("| 2 | H3 | 177147 | 79 | **-1** | **-1** | {up, right, down} |"),
            "{a}"
        );
    }
}
