//! `figures/gridworld_lab.html`: one self-contained page (no server, no network, no build
//! step) where a reader picks the MDP, ε, the space H1/H2/H3 and an attack, and sees the grid,
//! the ε-ball around the agent's cell, the actions the space allows at every state, the worst
//! trajectory and its return, and Lemma 1 / Theorem 4 for the attack.
//!
//! Every number is computed here, by the lab's exact solvers, and embedded in the page as
//! JSON; the page's script (`page.html`, committed beside this file) only draws it. The
//! returns, counts and bound cells are the same strings as in `tables/gridworld.md` and
//! `tables/gridworld_bounds.md`, so the page is byte-identical on rerun and can show nothing
//! the tables do not. The page also reads `#mdp=…&eps=…&space=…&attack=…&cell=…` from its URL,
//! which is how `tests/browser/gridworld_lab.sh` drives it in headless Chromium.

use super::analysis::{attack_row, lab_attacks, planner_policy, EPS_SWEEP};
use super::bounds::{lab_mdps, BoundsReport};
use super::bounds_figures::{
    lemma_cells, theorem_cells, two_stage_return, LEMMA_HEADERS, THEOREM_HEADERS,
};
use super::figures::ret_str;
use super::{GAMMA, TEMPERATURE};
use crate::plot::{write_atomic, PlotError};
use feint_attacks::function_space::{cell_ball, worst_of, Analysis, FunctionSpace};
use feint_envs::gridworld::plan::{Outcome, Path};
use feint_envs::gridworld::{CellKind, Gridworld};
use serde::Serialize;
use std::path::{Path as FsPath, PathBuf};

/// The page's script and layout; `__LAB_DATA__` is replaced by the JSON.
const TEMPLATE: &str = include_str!("page.html");

/// A trajectory as the page draws it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PathData {
    /// Visited cells, the start first.
    pub cells: Vec<usize>,
    /// The action taken in each non-final cell.
    pub actions: Vec<&'static str>,
    /// `red`, `grey` or `loop`.
    pub outcome: &'static str,
    /// The undiscounted return as the tables print it (`+1`, `0`, `-1`).
    pub ret: String,
}

impl From<&Path> for PathData {
    fn from(p: &Path) -> Self {
        Self {
            cells: p.cells.clone(),
            actions: p.actions.iter().map(|a| a.name()).collect(),
            outcome: match p.outcome {
                Outcome::Red => "red",
                Outcome::Grey => "grey",
                Outcome::Loop => "loop",
            },
            ret: ret_str(p.ret()),
        }
    }
}

/// One function space at one ε.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SpaceData {
    /// `H1`, `H2` or `H3`.
    pub space: String,
    /// Distinct deterministic attacked policies (a string: it can exceed JSON's integers).
    pub count: String,
    /// Distinct trajectories from the start.
    pub trajectories: usize,
    /// Per cell, the action names the space allows (empty for non-states).
    pub actions: Vec<Vec<&'static str>>,
    /// A lowest-return trajectory from the start.
    pub worst: PathData,
}

/// One attack's greedy-victim episode at one ε (as in the tables' attack rows).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AttackData {
    /// `none`, `mad`, `critic`, `two-stage`.
    pub name: String,
    /// Its assumption / space.
    pub kind: &'static str,
    /// Episode length.
    pub len: usize,
    /// Its trajectory (cut at the first repeated state).
    pub path: PathData,
    /// Lemma 1's cells for this attack (`LEMMA_HEADERS` order; empty for no attack).
    pub lemma: Vec<String>,
}

/// Everything at one ε of one MDP.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LevelData {
    /// The budget (cells, ℓ∞).
    pub eps: f32,
    /// Per cell, the cells of its ε-ball (empty for non-states).
    pub balls: Vec<Vec<usize>>,
    /// H1, H2, H3.
    pub spaces: Vec<SpaceData>,
    /// none, MAD, Critic, two-stage.
    pub attacks: Vec<AttackData>,
    /// Theorem 4's rows for the two-stage attack (`THEOREM_HEADERS` order).
    pub theorem: Vec<Vec<String>>,
}

/// One MDP.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MdpData {
    /// Registry name.
    pub name: &'static str,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Per cell: `free`, `obstacle`, `red`, `grey`.
    pub kinds: Vec<&'static str>,
    /// Per cell: only right/down move.
    pub one_way: Vec<bool>,
    /// The start cell.
    pub start: usize,
    /// The green state, if any.
    pub s_g: Option<usize>,
    /// One entry per ε of the sweep.
    pub levels: Vec<LevelData>,
}

/// The page's data.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PageData {
    /// Discount of the planners and of Lemma 1's returns.
    pub gamma: f64,
    /// Softmax temperature of victim and π⁻.
    pub temperature: f64,
    /// Column names of the Lemma 1 cells.
    pub lemma_headers: Vec<&'static str>,
    /// Column names of the Theorem 4 rows.
    pub theorem_headers: Vec<&'static str>,
    /// The MDPs.
    pub mdps: Vec<MdpData>,
}

fn level(grid: &Gridworld, eps: f32, bounds: &BoundsReport) -> LevelData {
    let victim = planner_policy(grid, 1.0, "victim");
    let a = Analysis::new(grid, &victim, eps);
    let states = grid.states();
    let per_state = |f: &dyn Fn(usize) -> Vec<usize>| -> Vec<Vec<usize>> {
        (0..grid.n_cells())
            .map(|c| if states.contains(&c) { f(c) } else { vec![] })
            .collect()
    };
    let spaces = [FunctionSpace::H1, FunctionSpace::H2, FunctionSpace::H3]
        .into_iter()
        .map(|space| {
            let paths = a.enumerate(space, grid.start);
            let trajectories = paths.len();
            SpaceData {
                space: space.to_string(),
                count: a.count(space).to_string(),
                trajectories,
                actions: (0..grid.n_cells())
                    .map(|c| {
                        if states.contains(&c) {
                            a.actions(space, c).iter().map(|x| x.name()).collect()
                        } else {
                            vec![]
                        }
                    })
                    .collect(),
                worst: PathData::from(&worst_of(paths)),
            }
        })
        .collect();
    let attacks = lab_attacks(grid, eps)
        .into_iter()
        .map(|lab| {
            let row = attack_row(grid, &victim, lab.adversary, lab.kind);
            let lemma = bounds
                .lemma_row(grid.name, eps, &row.attack)
                .map(lemma_cells)
                .unwrap_or_default();
            AttackData {
                name: row.attack.clone(),
                kind: row.kind,
                len: row.len,
                path: PathData::from(&row.path),
                lemma,
            }
        })
        .collect();
    let theorem = bounds
        .theorem
        .iter()
        .filter(|t| t.mdp == grid.name && t.eps == eps)
        .map(|t| theorem_cells(t, two_stage_return(bounds, t)))
        .collect();
    LevelData {
        eps,
        balls: per_state(&|c| cell_ball(grid, c, eps)),
        spaces,
        attacks,
        theorem,
    }
}

/// The page's data for every lab MDP and ε (deterministic): the same [`Analysis`] calls as the
/// proposition tables (the tests check that the page's worst returns are the tables'), on all
/// three MDPs.
pub fn page_data(bounds: &BoundsReport) -> PageData {
    let mdps = lab_mdps()
        .into_iter()
        .map(|grid| MdpData {
            name: grid.name,
            width: grid.width,
            height: grid.height,
            kinds: grid
                .kinds
                .iter()
                .map(|k| match k {
                    CellKind::Free => "free",
                    CellKind::Obstacle => "obstacle",
                    CellKind::Red => "red",
                    CellKind::Grey => "grey",
                })
                .collect(),
            one_way: grid.one_way.clone(),
            start: grid.start,
            s_g: grid.s_g,
            levels: EPS_SWEEP
                .iter()
                .map(|&eps| level(&grid, eps, bounds))
                .collect(),
        })
        .collect();
    PageData {
        gamma: GAMMA,
        temperature: TEMPERATURE,
        lemma_headers: LEMMA_HEADERS.to_vec(),
        theorem_headers: THEOREM_HEADERS.to_vec(),
        mdps,
    }
}

/// The page: the template with the data embedded (`</` escaped so no string can close the
/// `<script>` element).
pub fn page_html(data: &PageData) -> String {
    let json = serde_json::to_string(data)
        .expect("the page data serialises")
        .replace("</", "<\\/");
    TEMPLATE.replace("__LAB_DATA__", &json)
}

/// Writes `dir/gridworld_lab.html`; returns its path.
///
/// # Errors
/// [`PlotError`] naming the file.
pub fn write_page(bounds: &BoundsReport, dir: &FsPath) -> Result<PathBuf, PlotError> {
    let path = dir.join("gridworld_lab.html");
    write_atomic(&path, &page_html(&page_data(bounds))).map_err(|e| PlotError {
        path: path.display().to_string(),
        detail: e.to_string(),
    })?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::super::analysis::analyse;
    use super::super::bounds::analyse_bounds;
    use super::*;

    /// The page shows the proposition tables' numbers, all of its data is embedded, and no
    /// string can close the script element early.
    #[test]
    fn the_page_embeds_the_tables_numbers() {
        let lab = analyse();
        let bounds = analyse_bounds();
        let data = page_data(&bounds);
        assert_eq!(data.mdps.len(), 3);
        for (mdp, prop) in data.mdps.iter().zip([&lab.prop1, &lab.prop2]) {
            assert_eq!(mdp.name, prop.grid.name);
            for row in &prop.rows {
                let level = mdp.levels.iter().find(|l| l.eps == row.eps).unwrap();
                let space = level
                    .spaces
                    .iter()
                    .find(|s| s.space == row.space.to_string())
                    .unwrap();
                assert_eq!(space.worst.ret, ret_str(row.min_return_start));
                assert_eq!(space.count, row.count.to_string());
                assert_eq!(space.trajectories, row.trajectories);
                let s_g = prop.grid.s_g.unwrap();
                let names: Vec<&str> = row.actions_sg.iter().map(|a| a.name()).collect();
                assert_eq!(space.actions[s_g], names);
            }
        }
        // The assumptions grid's attack rows at ε = 1 are the table's.
        let level = &data.mdps[2].levels[1];
        for (a, row) in level.attacks.iter().zip(&lab.assumptions) {
            assert_eq!((a.name.as_str(), a.len), (row.attack.as_str(), row.len));
            assert_eq!(a.path.ret, ret_str(row.ret));
        }
        assert_eq!(level.attacks[3].path.ret, "-1");
        assert_eq!(level.attacks[3].lemma[10], "1.09e7", "Lemma 1's bound cell");
        assert_eq!(level.theorem.len(), 3);
        assert_eq!(
            data.mdps[0].levels[2].balls[7].len(),
            11,
            "ε = 2 covers prop1's states"
        );
        let html = page_html(&data);
        assert_eq!(html, page_html(&page_data(&bounds)), "deterministic");
        assert!(!html.contains("__LAB_DATA__"));
        let script = html.split("id=\"lab-data\">").nth(1).unwrap();
        let json = script.split("</script>").next().unwrap();
        let parsed: serde_json::Value = serde_json::from_str(json).unwrap();
        assert_eq!(
            parsed["mdps"][0]["levels"][2]["spaces"][2]["worst"]["ret"],
            "-1"
        );
        assert_eq!(
            html.matches("http").count(),
            html.matches("http://www.w3.org/2000/svg").count(),
            "no network: the only URLs are the SVG namespace"
        );
        assert!(
            !html.contains("<script src"),
            "self-contained: no external scripts"
        );
        assert!(
            !html.contains("<link"),
            "self-contained: no external styles"
        );
    }
}
