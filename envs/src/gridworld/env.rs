//! [`GridworldEnv`]: a [`Gridworld`] behind the [`Env`] trait.

use super::{Cell, CellKind, GridAction, Gridworld};
use crate::env::{validate_action, ValidAction};
use crate::{Action, BoxSpace, Env, EnvError, RgbFrame, Space, Step};

/// A gridworld episode: observation `[row, col]`, `Discrete(4)` actions (up, right, down,
/// left). Deterministic: the seed is accepted and ignored, since nothing is random.
#[derive(Debug, Clone)]
pub struct GridworldEnv {
    grid: Gridworld,
    cell: Cell,
    obs_space: BoxSpace,
    act_space: Space,
}

impl GridworldEnv {
    /// An env on `grid` (not wrapped: add a `TimeLimit` or use [`crate::make`]).
    pub fn new(grid: Gridworld) -> Self {
        let obs_space = BoxSpace::new(
            vec![0.0, 0.0],
            vec![(grid.height - 1) as f32, (grid.width - 1) as f32],
        );
        Self {
            cell: grid.start,
            grid,
            obs_space,
            act_space: Space::Discrete(4),
        }
    }

    /// The MDP.
    pub fn grid(&self) -> &Gridworld {
        &self.grid
    }
}

/// Colours shared by env frames and the lab's figures.
pub(crate) const FREE: [u8; 3] = [245, 245, 245];
pub(crate) const OBSTACLE: [u8; 3] = [60, 60, 60];
pub(crate) const RED: [u8; 3] = [220, 40, 40];
pub(crate) const GREY: [u8; 3] = [150, 150, 150];
pub(crate) const GREEN: [u8; 3] = [90, 190, 90];
pub(crate) const AGENT: [u8; 3] = [30, 80, 220];

impl Env for GridworldEnv {
    fn id(&self) -> &str {
        self.grid.name
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }
    fn action_space(&self) -> &Space {
        &self.act_space
    }
    fn reset(&mut self, _seed: u64) -> Vec<f32> {
        self.cell = self.grid.start;
        self.grid.obs_of_cell(self.cell)
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let ValidAction::Index(a) = validate_action(self.grid.name, &self.act_space, action)?
        else {
            unreachable!("discrete space yields an index")
        };
        let (next, reward, terminated) = self.grid.transition(self.cell, GridAction::from_index(a));
        self.cell = next;
        Ok(Step {
            obs: self.grid.obs_of_cell(next),
            reward,
            terminated,
            truncated: false,
        })
    }
    fn render(&self) -> RgbFrame {
        const K: usize = 16;
        let g = &self.grid;
        let mut f = RgbFrame::new(g.width * K, g.height * K, [0; 3]);
        for c in 0..g.n_cells() {
            let (r, col) = g.coords(c);
            let color = match g.kinds[c] {
                CellKind::Free if Some(c) == g.s_g => GREEN,
                CellKind::Free => FREE,
                CellKind::Obstacle => OBSTACLE,
                CellKind::Red => RED,
                CellKind::Grey => GREY,
            };
            f.fill_rect(
                (col * K + 1) as i64,
                (r * K + 1) as i64,
                K as i64 - 2,
                K as i64 - 2,
                color,
            );
        }
        let (r, c) = g.coords(self.cell);
        f.fill_rect((c * K + 4) as i64, (r * K + 4) as i64, 8, 8, AGENT);
        f
    }
}
