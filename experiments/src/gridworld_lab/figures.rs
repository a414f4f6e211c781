//! The lab's figures and markdown table.

use super::analysis::{LabReport, PropReport};
use super::{GAMMA, TEMPERATURE};
use crate::plot::{markdown_table, save, write_atomic, Arrow, GridFigure, GridPanel, PlotError};
use feint_attacks::function_space::FunctionSpace;
use feint_envs::gridworld::plan::{Outcome, Path};
use feint_envs::gridworld::{CellKind, GridAction, Gridworld};
use plotters::style::RGBColor;
use std::fmt::Write as _;
use std::path::{Path as FsPath, PathBuf};

const C_FREE: RGBColor = RGBColor(250, 250, 250);
const C_ONE_WAY: RGBColor = RGBColor(222, 235, 247);
const C_OBSTACLE: RGBColor = RGBColor(70, 70, 70);
const C_RED: RGBColor = RGBColor(235, 120, 120);
const C_GREY: RGBColor = RGBColor(175, 175, 175);
const C_GREEN: RGBColor = RGBColor(150, 215, 150);
const A_OPTIMAL: RGBColor = RGBColor(200, 20, 20);
const A_WORST: RGBColor = RGBColor(0, 0, 0);
const A_H1: RGBColor = RGBColor(0, 114, 178);
const A_H2: RGBColor = RGBColor(230, 140, 0);
const A_H3: RGBColor = RGBColor(140, 60, 170);

pub(super) fn ret_str(r: f64) -> String {
    format!("{r:+.0}").replace("+0", "0")
}

fn panel(
    grid: &Gridworld,
    title: &str,
    path: &Path,
    color: RGBColor,
    caption: String,
) -> GridPanel {
    let colors = (0..grid.n_cells())
        .map(|c| match grid.kinds[c] {
            CellKind::Obstacle => C_OBSTACLE,
            CellKind::Red => C_RED,
            CellKind::Grey => C_GREY,
            CellKind::Free if Some(c) == grid.s_g => C_GREEN,
            CellKind::Free if grid.one_way[c] => C_ONE_WAY,
            CellKind::Free => C_FREE,
        })
        .collect();
    let labels = (0..grid.n_cells())
        .map(|c| {
            let mut l = String::new();
            if c == grid.start {
                l.push('S');
            }
            if Some(c) == grid.s_g {
                l.push_str("s_g");
            }
            match grid.kinds[c] {
                CellKind::Red => l.push_str("+1"),
                CellKind::Grey => l.push_str("−1"),
                _ => {}
            }
            l
        })
        .collect();
    let mut arrows: Vec<Arrow> = path
        .cells
        .windows(2)
        .map(|w| Arrow {
            from: grid.coords(w[0]),
            to: grid.coords(w[1]),
            color,
        })
        .collect();
    // Mark where a looping trajectory closes its loop (a bump already draws its own circle).
    let last = *path.cells.last().expect("paths are non-empty");
    if path.outcome == Outcome::Loop
        && path.cells.len() >= 2
        && path.cells[path.cells.len() - 2] != last
    {
        arrows.push(Arrow {
            from: grid.coords(last),
            to: grid.coords(last),
            color,
        });
    }
    GridPanel {
        title: title.to_string(),
        width: grid.width,
        height: grid.height,
        colors,
        labels,
        arrows,
        caption,
    }
}

fn legend(one_way: bool) -> Vec<(RGBColor, String)> {
    let mut l = vec![
        (C_RED, "red terminal: +1".to_string()),
        (C_GREY, "grey terminal: −1".to_string()),
        (C_GREEN, "s_g (green state)".to_string()),
        (C_OBSTACLE, "obstacle".to_string()),
        (A_OPTIMAL, "victim π* (optimal)".to_string()),
        (A_WORST, "worst case π⁻ (flipped reward)".to_string()),
        (A_H1, "best H1 attack (untargeted, every step)".to_string()),
        (A_H2, "best H2 attack (untargeted, timed)".to_string()),
        (A_H3, "best H3 attack (targeted)".to_string()),
    ];
    if one_way {
        l.push((C_ONE_WAY, "one-way: only right/down move".to_string()));
    }
    l.push((
        RGBColor(255, 255, 255),
        "○ = loops forever (return 0)".to_string(),
    ));
    l
}

fn prop_figure(p: &PropReport, name: &str) -> GridFigure {
    let g = &p.grid;
    let eps = p.headline_eps;
    let row = |s| p.row(eps, s);
    let sg = |path: &Path| -> String {
        let s_g = g.s_g.expect("marked");
        match path.cells.iter().position(|&c| c == s_g) {
            Some(i) if i < path.actions.len() => format!("at s_g: {}", path.actions[i].name()),
            _ => "never reaches s_g".to_string(),
        }
    };
    let mut panels = vec![
        panel(
            g,
            "victim π* (no attack)",
            &p.optimal_path,
            A_OPTIMAL,
            format!(
                "return {}; {}",
                ret_str(p.optimal_path.ret()),
                sg(&p.optimal_path)
            ),
        ),
        panel(
            g,
            "worst case π⁻ (any policy)",
            &p.worst_case_path,
            A_WORST,
            format!(
                "return {}; {}\nevery worst case takes {} at s_g",
                ret_str(p.worst_case_return),
                sg(&p.worst_case_path),
                p.worst_case_action_sg.name()
            ),
        ),
    ];
    for (space, color) in [
        (FunctionSpace::H1, A_H1),
        (FunctionSpace::H2, A_H2),
        (FunctionSpace::H3, A_H3),
    ] {
        let r = row(space);
        let acts: Vec<&str> = r.actions_sg.iter().map(|a| a.name()).collect();
        panels.push(panel(
            g,
            &format!("best {space} attack from s_g, ε = {eps}"),
            &r.worst_path_sg,
            color,
            format!(
                "min V(s_g) = {}; min return from S {}\nactions it allows at s_g: {{{}}}",
                ret_str(r.min_value_sg),
                ret_str(r.min_return_start),
                acts.join(", ")
            ),
        ));
    }
    GridFigure {
        title: format!(
            "{name}: H1{} cannot reach the worst case (−1); H3 can (ε = {eps} cell{}, ℓ∞)",
            if name.contains('2') { " and H2" } else { "" },
            if eps == 1.0 { "" } else { "s" }
        ),
        panels,
        columns: 3,
        legend: legend(g.one_way.iter().any(|&b| b)),
        cell: 56,
    }
}

fn assumptions_figure(r: &LabReport) -> GridFigure {
    let g = &r.assumptions_grid;
    let colors = [A_OPTIMAL, A_H1, A_H2, A_H3];
    let mut panels: Vec<GridPanel> = r
        .assumptions
        .iter()
        .zip(colors)
        .map(|(row, color)| {
            panel(
                g,
                &format!("{} — {}", row.attack, row.kind),
                &row.path,
                color,
                format!(
                    "return {} after {} steps ({:.0}% attacked)",
                    ret_str(row.ret),
                    row.len,
                    100.0 * row.attack_rate
                ),
            )
        })
        .collect();
    panels.push(panel(
        g,
        "deceptive π⁻ itself (lowest reachable)",
        &r.deceptive_path,
        A_WORST,
        format!("return {}", ret_str(r.deceptive_path.ret())),
    ));
    GridFigure {
        title: format!(
            "Pessimistic vs optimistic assumption (ε = {} cell, ℓ∞): only the two-stage attack reaches −1",
            r.assumptions_eps
        ),
        panels,
        columns: 3,
        legend: vec![
            (C_RED, "red terminal: +1".into()),
            (C_GREY, "grey terminal: −1".into()),
            (A_OPTIMAL, "no attack".into()),
            (A_H1, "MAD (untargeted)".into()),
            (A_H2, "Critic: argmin Q^π (pessimistic)".into()),
            (A_H3, "two-stage: toward π⁻ (optimistic)".into()),
            (A_WORST, "π⁻ (value iteration on −r)".into()),
            (RGBColor(255, 255, 255), "○ = loops forever (return 0)".into()),
        ],
        cell: 56,
    }
}

fn actions_str(a: &[GridAction]) -> String {
    format!(
        "{{{}}}",
        a.iter().map(|x| x.name()).collect::<Vec<_>>().join(", ")
    )
}

fn prop_table(out: &mut String, p: &PropReport) {
    let _ = writeln!(
        out,
        "Victim π* return from S: **{}**, taking *{}* at s_g. Worst case over all policies: **{}**; \
         every worst-case trajectory passes s_g and takes *{}* there: **{}**.\n",
        ret_str(p.optimal_path.ret()),
        p.victim_action_sg.name(),
        ret_str(p.worst_case_return),
        p.worst_case_action_sg.name(),
        if p.all_worst_cases_take { "yes" } else { "no" }
    );
    let rows: Vec<Vec<String>> = p
        .rows
        .iter()
        .map(|r| {
            let bold = |v: f64| {
                if v == p.worst_case_return {
                    format!("**{}**", ret_str(v))
                } else {
                    ret_str(v)
                }
            };
            vec![
                format!("{}", r.eps),
                r.space.to_string(),
                r.count.to_string(),
                r.trajectories.to_string(),
                bold(r.min_return_start),
                bold(r.min_value_sg),
                actions_str(&r.actions_sg),
            ]
        })
        .collect();
    out.push_str(&markdown_table(
        &[
            "ε (cells)",
            "space",
            "attacked policies",
            "distinct trajectories from S",
            "min return from S",
            "min V(s_g)",
            "actions at s_g",
        ],
        &rows,
    ));
    let _ = writeln!(
        out,
        "\nTheorem 3 (π_H1 ⊆ π_H2 ⊆ π_H3, checked state by state at every ε above): **{}**.\n",
        if p.inclusions_hold { "holds" } else { "FAILS" }
    );
}

/// The lab's markdown report (deterministic: no dates, no timings).
pub fn markdown(r: &LabReport) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# Gridworld lab: the function-space argument, solved exactly\n\n\
         Generated by `cargo run --release --bin experiment -- gridworld`.\n\n\
         Perturbation model: the observation is the agent's cell; the adversary may show any free, \
         non-terminal cell within ℓ∞ distance ε (in cells), and the victim acts greedily on what it \
         is shown: π_h(s) = argmax π(·|h(s)). The victim is the softmax of the optimal Q* (value \
         iteration, γ = {GAMMA}, temperature {TEMPERATURE}). H1 = the shown cells maximising the \
         untargeted MAD loss −log π(a*(s)|s') at every state; H2 = H1 or no attack, per state; \
         H3 = any cell of the ball (targeted, Π_adv = Π). Returns are undiscounted (+1 red, −1 grey, \
         0 looping); every minimum is over an exhaustive enumeration of the trajectories the space's \
         attacked policies can produce.\n"
    );
    let _ = writeln!(
        out,
        "## Proposition 1 (weakness of H1), Fig. 3 → `gridworld_prop1.png`\n"
    );
    prop_table(&mut out, &r.prop1);
    let _ = writeln!(
        out,
        "## Proposition 2 (weakness of H2), Fig. 4 → `gridworld_prop2.png`\n"
    );
    prop_table(&mut out, &r.prop2);
    let _ = writeln!(
        out,
        "## Pessimistic vs optimistic assumption → `gridworld_assumptions.png`\n\n\
         ε = {} cell. The deceptive policy π⁻ (value iteration on −r) alone reaches **{}** (the lowest \
         reachable return). Each attack searches the whole ball exactly at every step.\n",
        r.assumptions_eps,
        ret_str(r.deceptive_path.ret())
    );
    let rows: Vec<Vec<String>> = r
        .assumptions
        .iter()
        .map(|a| {
            vec![
                a.attack.clone(),
                a.kind.to_string(),
                if a.ret == r.deceptive_path.ret() {
                    format!("**{}**", ret_str(a.ret))
                } else {
                    ret_str(a.ret)
                },
                a.len.to_string(),
                format!("{:.0}%", 100.0 * a.attack_rate),
            ]
        })
        .collect();
    out.push_str(&markdown_table(
        &[
            "attack",
            "space / assumption",
            "return",
            "episode length",
            "steps attacked",
        ],
        &rows,
    ));
    out
}

/// Writes the three figures (PNG + SVG) into `dir` and the table into `dir/tables`; returns
/// the files written.
///
/// # Errors
/// [`PlotError`] naming the file.
pub fn write_figures(r: &LabReport, dir: &FsPath) -> Result<Vec<PathBuf>, PlotError> {
    let mut files = Vec::new();
    files.extend(save(
        &prop_figure(&r.prop1, "Prop. 1"),
        &dir.join("gridworld_prop1"),
    )?);
    files.extend(save(
        &prop_figure(&r.prop2, "Prop. 2"),
        &dir.join("gridworld_prop2"),
    )?);
    files.extend(save(
        &assumptions_figure(r),
        &dir.join("gridworld_assumptions"),
    )?);
    let table = dir.join("tables").join("gridworld.md");
    write_atomic(&table, &markdown(r)).map_err(|e| PlotError {
        path: table.display().to_string(),
        detail: e.to_string(),
    })?;
    files.push(table);
    Ok(files)
}
