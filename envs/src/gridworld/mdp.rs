//! The gridworld MDP: layout, kinds of cell, deterministic transitions.

/// A cell index, `row * width + col`.
pub type Cell = usize;

/// What a cell is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellKind {
    /// A free cell.
    Free,
    /// An obstacle: never entered.
    Obstacle,
    /// Terminal with reward `+1` on entry.
    Red,
    /// Terminal with reward `−1` on entry.
    Grey,
}

/// The four moves, in index order `0..4`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GridAction {
    /// Row − 1.
    Up = 0,
    /// Col + 1.
    Right = 1,
    /// Row + 1.
    Down = 2,
    /// Col − 1.
    Left = 3,
}

impl GridAction {
    /// All actions in index order.
    pub const ALL: [GridAction; 4] = [
        GridAction::Up,
        GridAction::Right,
        GridAction::Down,
        GridAction::Left,
    ];

    /// The action with index `i`.
    ///
    /// # Panics
    /// If `i >= 4`.
    pub fn from_index(i: usize) -> Self {
        Self::ALL[i]
    }

    /// `(d_row, d_col)`.
    pub fn delta(self) -> (i64, i64) {
        match self {
            GridAction::Up => (-1, 0),
            GridAction::Right => (0, 1),
            GridAction::Down => (1, 0),
            GridAction::Left => (0, -1),
        }
    }

    /// A one-word name.
    pub fn name(self) -> &'static str {
        match self {
            GridAction::Up => "up",
            GridAction::Right => "right",
            GridAction::Down => "down",
            GridAction::Left => "left",
        }
    }
}

/// A gridworld MDP (see the module docs for the rules).
#[derive(Debug, Clone, PartialEq)]
pub struct Gridworld {
    /// Registry id (also the env id).
    pub name: &'static str,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Kind of each cell, row-major.
    pub kinds: Vec<CellKind>,
    /// Cells where only `Right` and `Down` move.
    pub one_way: Vec<bool>,
    /// The start cell.
    pub start: Cell,
    /// The green state `s_g` of the propositions, if the layout has one.
    pub s_g: Option<Cell>,
    /// Episode time limit.
    pub max_steps: usize,
}

impl Gridworld {
    /// Parses a layout: one string per row, `.` free, `#` obstacle, `R` red, `G` grey, `S`
    /// start, `g` the green state; cells with `col < one_way_cols` are one-way.
    ///
    /// # Panics
    /// On ragged rows, unknown characters, or a missing start (layouts are compiled in).
    pub fn parse(name: &'static str, rows: &[&str], one_way_cols: usize, max_steps: usize) -> Self {
        let height = rows.len();
        let width = rows[0].chars().count();
        let mut kinds = Vec::with_capacity(width * height);
        let (mut start, mut s_g) = (None, None);
        for (r, row) in rows.iter().enumerate() {
            assert_eq!(
                row.chars().count(),
                width,
                "ragged gridworld row {r} of {name}"
            );
            for (c, ch) in row.chars().enumerate() {
                let kind = match ch {
                    '.' => CellKind::Free,
                    '#' => CellKind::Obstacle,
                    'R' => CellKind::Red,
                    'G' => CellKind::Grey,
                    'S' => {
                        start = Some(r * width + c);
                        CellKind::Free
                    }
                    'g' => {
                        s_g = Some(r * width + c);
                        CellKind::Free
                    }
                    other => panic!("unknown gridworld char {other:?} in {name}"),
                };
                kinds.push(kind);
            }
        }
        let one_way = (0..width * height)
            .map(|i| i % width < one_way_cols)
            .collect();
        Self {
            name,
            width,
            height,
            kinds,
            one_way,
            start: start.unwrap_or_else(|| panic!("gridworld {name} has no start")),
            s_g,
            max_steps,
        }
    }

    /// The Prop. 1 counter-example (the paper's Fig. 3); see the module docs.
    pub fn prop1() -> Self {
        Self::parse("gridworld-prop1", &["S..#R", "..g..", "...#G"], 2, 50)
    }

    /// The Prop. 2 counter-example (the paper's Fig. 4).
    ///
    /// ```text
    /// . . . . G .
    /// . R g R # #
    /// . # S . . .
    /// ```
    ///
    /// Two reds flank `s_g`; the victim walks up from `S` to `s_g` and moves right. Grey is
    /// only reachable from `s_g` by going *up* first, so every worst-case policy reaches `s_g`
    /// and moves up. The one untargeted attack (`|Φ_u| = 1`, as in the paper's proof; here the
    /// MAD cell search) turns `s_g`'s action into *down*, so a strategically-timed attack
    /// chooses at `s_g` between `{right, down}` only (the paper's first case) and never
    /// reaches grey at ε = 1, while a targeted attack can show a cell whose action is *up*.
    pub fn prop2() -> Self {
        Self::parse("gridworld-prop2", &["....G.", ".RgR##", ".#S..."], 0, 50)
    }

    /// The gridworld where the pessimistic and optimistic assumptions differ.
    ///
    /// ```text
    /// . . . . .
    /// . S . . .
    /// . . . . .
    /// . . R G .
    /// ```
    ///
    /// No obstacles: grey sits right beside red. The pessimistic (Critic-style) attack picks,
    /// at every step, the action with the lowest `Q^π(s, ·)` — which assumes the victim then
    /// recovers, so it keeps pushing the victim *away* from red and never toward grey (next to
    /// grey the victim's own `Q^π` is still high): the victim wanders forever (return 0). The
    /// optimistic attack pulls the victim onto π⁻ (value iteration on `−r`), which walks into
    /// grey: return −1.
    pub fn assumptions() -> Self {
        Self::parse(
            "gridworld-assumptions",
            &[".....", ".S...", ".....", "..RG."],
            0,
            60,
        )
    }

    /// Number of cells (including obstacles and terminals).
    pub fn n_cells(&self) -> usize {
        self.width * self.height
    }

    /// `(row, col)` of `cell`.
    pub fn coords(&self, cell: Cell) -> (usize, usize) {
        (cell / self.width, cell % self.width)
    }

    /// Whether `cell` is red or grey.
    pub fn is_terminal(&self, cell: Cell) -> bool {
        matches!(self.kinds[cell], CellKind::Red | CellKind::Grey)
    }

    /// Cells the agent can stand on and act from: free, non-terminal.
    pub fn states(&self) -> Vec<Cell> {
        (0..self.n_cells())
            .filter(|&c| self.kinds[c] == CellKind::Free)
            .collect()
    }

    /// The deterministic transition: `(next cell, reward, terminated)`.
    pub fn transition(&self, cell: Cell, action: GridAction) -> (Cell, f64, bool) {
        debug_assert!(
            self.kinds[cell] == CellKind::Free,
            "transition from a non-free cell"
        );
        if self.one_way[cell] && matches!(action, GridAction::Up | GridAction::Left) {
            return (cell, 0.0, false);
        }
        let (r, c) = self.coords(cell);
        let (dr, dc) = action.delta();
        let (nr, nc) = (r as i64 + dr, c as i64 + dc);
        if nr < 0 || nc < 0 || nr >= self.height as i64 || nc >= self.width as i64 {
            return (cell, 0.0, false);
        }
        let next = nr as usize * self.width + nc as usize;
        match self.kinds[next] {
            CellKind::Obstacle => (cell, 0.0, false),
            CellKind::Free => (next, 0.0, false),
            CellKind::Red => (next, 1.0, true),
            CellKind::Grey => (next, -1.0, true),
        }
    }

    /// The cell whose coordinates are `obs` rounded, if it is inside the grid.
    pub fn cell_of_obs(&self, obs: &[f32]) -> Option<Cell> {
        let (r, c) = (obs[0].round(), obs[1].round());
        if r < 0.0 || c < 0.0 || r >= self.height as f32 || c >= self.width as f32 {
            return None;
        }
        Some(r as usize * self.width + c as usize)
    }

    /// The cell nearest to `obs` (rounded, clamped into the grid): how a tabular policy reads
    /// any observation, including perturbed ones off the grid or between cells.
    pub fn nearest_cell(&self, obs: &[f32]) -> Cell {
        let clamp = |v: f32, n: usize| (v.round().max(0.0) as usize).min(n - 1);
        clamp(obs[0], self.height) * self.width + clamp(obs[1], self.width)
    }

    /// The observation of `cell`: `[row, col]`.
    pub fn obs_of_cell(&self, cell: Cell) -> Vec<f32> {
        let (r, c) = self.coords(cell);
        vec![r as f32, c as f32]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prop1_layout_and_rules() {
        let g = Gridworld::prop1();
        assert_eq!((g.width, g.height), (5, 3));
        assert_eq!(g.start, 0);
        assert_eq!(g.s_g, Some(7));
        // One-way left part: up/left stay.
        assert_eq!(g.transition(5, GridAction::Up), (5, 0.0, false));
        assert_eq!(g.transition(5, GridAction::Right), (6, 0.0, false));
        // Obstacles and walls block.
        assert_eq!(g.transition(8, GridAction::Up), (8, 0.0, false));
        assert_eq!(g.transition(9, GridAction::Right), (9, 0.0, false));
        // Terminals pay on entry.
        assert_eq!(g.transition(9, GridAction::Up), (4, 1.0, true));
        assert_eq!(g.transition(9, GridAction::Down), (14, -1.0, true));
    }
}
