//! Q*bert (Parker Brothers, 1983) in miniature: hop on a cube pyramid to change its colours.
//!
//! **Rules.** A pyramid of 6 rows, 21 cubes. Q*bert hops diagonally (a hop takes 8 frames;
//! input is read only between hops). Landing on a cube changes its top colour: in level 1
//! (rounds 1–4) to the target colour; in level 2 first to an intermediate colour, then to the
//! target; from level 3 on, landing on a target cube turns it back. When every cube shows the
//! target colour the round is cleared: the pyramid flashes for 32 frames, the 3,100 round
//! bonus is paid, and the next round starts (4 rounds a level; enemies hop faster each round
//! up to round 8). Hopping off the pyramid is a fall that costs a life (Q*bert respawns on the
//! top cube), except onto one of the two discs (off the ends of the fourth row: up-left from its
//! left cube, up-right from its right cube), which carries Q*bert to the top;
//! if Coily is out at that moment, he jumps after Q*bert and falls (+500). Red balls drop in
//! at row 1 and bounce down and off the pyramid; a purple ball drops in, bounces to the
//! bottom row and hatches into Coily, who chases Q*bert one hop at a time. Meeting an enemy
//! costs a life (Q*bert respawns in place, enemies cleared, 24 frames of freeze with Q*bert
//! blinking). 4 lives; the game ends at 0. Drawn: score (top left), lives (pips under it),
//! the target colour (swatch), level and round (top right), unused discs.
//!
//! **Scoring** (as measured in ALE): 25 per cube turned to the target colour, 0 for the
//! intermediate colour, a 3,100 round bonus, 500 for luring Coily off with a disc.
//!
//! **Actions** (ALE's minimal set): `NOOP FIRE UP RIGHT LEFT DOWN`, with UP = up-right,
//! RIGHT = down-right, LEFT = up-left, DOWN = down-left (ALE's mapping); FIRE does nothing.
//!
//! **Reward** per step in `{0, 25, 500, 3100}` (or their sums); unbounded return.
//! **Episode limit**: [`super::MAX_STEPS`] agent steps (truncation).
//!
//! **Baselines** (100 episodes, env seeds 0–99, default config, population std, as printed by
//! `cargo run --release --bin bench -- games-baselines`): uniform random 138.25 ± 90.86 (108 steps
//! a game); the scripted player (hops toward the nearest cube not yet at the target colour along
//! the pyramid, never off it, avoiding cubes an enemy is on or about to reach; rides a disc when
//! Coily is next to it) 24,693.50 ± 5,646.74 (1,529 steps).

use super::{shade, Canvas, Game, Palette};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Action names, in ALE's minimal-action-set order.
pub const ACTIONS: &[&str] = &["NOOP", "FIRE", "UP", "RIGHT", "LEFT", "DOWN"];

pub(crate) const ROWS: i32 = 6;
const CUBES: usize = 21;
const HOP: u32 = 8;
const FALL: u32 = 20;
const DISC_RIDE: u32 = 24;
const FREEZE: u32 = 24;
const CELEBRATE: u32 = 32;
const LIVES: u32 = 4;
const ROUND_BONUS: u64 = 3100;
const COILY_BONUS: u64 = 500;
/// The disc cells: off the pyramid beside row 3, reached by UP-LEFT from (3, 0) and UP-RIGHT
/// from (3, 3).
const DISCS: [(i32, i32); 2] = [(2, -1), (2, 3)];

const PALETTE: Palette = &[
    shade(0, [0, 0, 0]),         // background
    shade(70, [60, 80, 200]),    // cube top: start colour
    shade(150, [200, 120, 200]), // cube top: intermediate colour
    shade(230, [230, 220, 80]),  // cube top: target colour
    shade(100, [120, 140, 140]), // cube left side
    shade(40, [50, 70, 70]),     // cube right side
    shade(190, [255, 140, 20]),  // Q*bert
    shade(125, [220, 40, 40]),   // red ball
    shade(170, [150, 60, 200]),  // purple ball, Coily
    shade(210, [120, 220, 255]), // discs
    shade(255, [255, 255, 255]), // HUD digits
];

/// A cube position; `c` may leave `0..=r` (off the pyramid).
pub(crate) type Cell = (i32, i32);

fn on_pyramid((r, c): Cell) -> bool {
    (0..ROWS).contains(&r) && (0..=r).contains(&c)
}

fn index((r, c): Cell) -> usize {
    (r * (r + 1) / 2 + c) as usize
}

/// The four hops, by action: UP (up-right), RIGHT (down-right), LEFT (up-left), DOWN
/// (down-left).
fn hop_target((r, c): Cell, a: usize) -> Option<Cell> {
    match a {
        2 => Some((r - 1, c)),
        3 => Some((r + 1, c + 1)),
        4 => Some((r - 1, c - 1)),
        5 => Some((r + 1, c)),
        _ => None,
    }
}

/// Top-left pixel of a cube's top face.
fn cube_xy((r, c): Cell) -> (i32, i32) {
    (21 - 3 * r + 6 * c, 10 + 5 * r)
}

/// Something that hops from cube to cube.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Hopper {
    pub from: Cell,
    pub to: Cell,
    /// Frames into the current hop; `HOP` or more means standing on `to`.
    pub t: u32,
}

impl Hopper {
    fn at(cell: Cell) -> Self {
        Self {
            from: cell,
            to: cell,
            t: HOP,
        }
    }

    fn standing(&self) -> bool {
        self.t >= HOP
    }

    /// The cell it counts as being on (the destination from mid-hop).
    fn cell(&self) -> Cell {
        if self.t >= HOP / 2 {
            self.to
        } else {
            self.from
        }
    }

    fn hop(&mut self, to: Cell) {
        self.from = self.to;
        self.to = to;
        self.t = 0;
    }

    /// Pixel position of its sprite's top-left (standing above the face), mid-hop arcs.
    fn xy(&self) -> (i32, i32) {
        let (x0, y0) = cube_xy(self.from);
        let (x1, y1) = cube_xy(self.to);
        let t = self.t.min(HOP) as i32;
        let h = HOP as i32;
        let arc = if t > 0 && t < h { 2 } else { 0 };
        (x0 + (x1 - x0) * t / h, y0 + (y1 - y0) * t / h - arc)
    }
}

/// Enemy kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    Red,
    /// The purple ball before it hatches; the counter runs at the bottom row.
    Egg(u32),
    Coily,
}

/// An enemy: its kind, position, and the frames it rests between hops.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Enemy {
    pub kind: Kind,
    pub pos: Hopper,
    pub rest: u32,
}

/// What Q*bert is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Mode {
    Play,
    /// Falling off the pyramid; frames left.
    Falling(u32),
    /// Riding disc `i` to the top; frames left.
    Disc(usize, u32),
    /// Squashed: frozen in place; frames left.
    Frozen(u32),
    /// Round cleared, pyramid flashing; frames left.
    Celebrate(u32),
}

/// The game state.
#[derive(Debug, Clone)]
pub(crate) struct Qbert {
    pub cubes: [u8; CUBES],
    pub qbert: Hopper,
    pub mode: Mode,
    pub enemies: Vec<Enemy>,
    pub discs: [bool; 2],
    pub round: u32,
    pub lives: u32,
    pub spawn_clock: u32,
    pub score: u64,
    pub over: bool,
}

impl Qbert {
    pub fn new() -> Self {
        Self {
            cubes: [0; CUBES],
            qbert: Hopper::at((0, 0)),
            mode: Mode::Play,
            enemies: Vec::new(),
            discs: [true; 2],
            round: 1,
            lives: LIVES,
            spawn_clock: 60,
            score: 0,
            over: false,
        }
    }

    /// Level 1.. (4 rounds a level).
    pub fn level(&self) -> u32 {
        (self.round - 1) / 4 + 1
    }

    /// Frames an enemy rests between hops; shorter in later rounds.
    fn rest(&self, kind: Kind) -> u32 {
        let base = match kind {
            Kind::Coily => 14,
            _ => 10,
        };
        base - self.round.min(8)
    }

    /// The colour a cube turns to on landing, and the points it pays.
    fn land_colour(&self, colour: u8) -> (u8, u64) {
        match (self.level(), colour) {
            (1, 2) => (2, 0),
            (1, _) => (2, 25),
            (2, 0) => (1, 0),
            (2, 1) => (2, 25),
            (2, _) => (2, 0),
            (_, 2) => (0, 0),
            _ => (2, 25),
        }
    }

    fn lose_life(&mut self, rng: &mut ChaCha8Rng) {
        self.lives -= 1;
        self.enemies.clear();
        self.spawn_clock = rng.gen_range(40..80);
        if self.lives == 0 {
            self.over = true;
        }
    }

    fn next_round(&mut self) {
        self.round += 1;
        self.cubes = [0; CUBES];
        self.qbert = Hopper::at((0, 0));
        self.enemies.clear();
        self.discs = [true; 2];
        self.spawn_clock = 60;
    }

    fn enemy_moves(&mut self, rng: &mut ChaCha8Rng) {
        let target = self.qbert.cell();
        let mut i = 0;
        while i < self.enemies.len() {
            let rest = self.rest(self.enemies[i].kind);
            let e = &mut self.enemies[i];
            if !e.pos.standing() {
                e.pos.t += 1;
                if e.pos.standing() && !on_pyramid(e.pos.to) {
                    self.enemies.swap_remove(i);
                    continue;
                }
            } else if e.rest > 0 {
                e.rest -= 1;
            } else {
                let (r, c) = e.pos.to;
                match e.kind {
                    Kind::Red => {
                        let dc = i32::from(rng.gen::<bool>());
                        e.pos.hop((r + 1, c + dc));
                    }
                    Kind::Egg(n) if r == ROWS - 1 => {
                        e.kind = if n == 0 {
                            Kind::Coily
                        } else {
                            Kind::Egg(n - 1)
                        };
                    }
                    Kind::Egg(_) => {
                        let dc = i32::from(rng.gen::<bool>());
                        e.pos.hop((r + 1, c + dc));
                    }
                    Kind::Coily => {
                        let best = (2..6)
                            .filter_map(|a| hop_target((r, c), a))
                            .filter(|&t| on_pyramid(t))
                            .min_by_key(|&t| distance(t, target));
                        if let Some(t) = best {
                            e.pos.hop(t);
                        }
                    }
                }
                e.rest = rest;
            }
            i += 1;
        }
    }

    fn spawn(&mut self, rng: &mut ChaCha8Rng) {
        self.spawn_clock = self.spawn_clock.saturating_sub(1);
        if self.spawn_clock > 0 {
            return;
        }
        self.spawn_clock = rng.gen_range(80..160);
        let has_coily = self
            .enemies
            .iter()
            .any(|e| matches!(e.kind, Kind::Egg(_) | Kind::Coily));
        let reds = self.enemies.iter().filter(|e| e.kind == Kind::Red).count();
        let kind = if !has_coily && rng.gen::<bool>() {
            Kind::Egg(16)
        } else if reds < 2 {
            Kind::Red
        } else {
            return;
        };
        let cell = (1, rng.gen_range(0..2));
        // Enemies drop in from above the row-1 cube.
        let mut pos = Hopper::at(cell);
        pos.from = (cell.0 - 2, cell.1);
        pos.t = 0;
        self.enemies.push(Enemy { kind, pos, rest: 8 });
    }

    fn squashed(&self) -> bool {
        let q = self.qbert.cell();
        self.enemies
            .iter()
            .any(|e| on_pyramid(e.pos.cell()) && e.pos.cell() == q && e.pos.t >= HOP / 2)
    }
}

/// Hops between two cells of the pyramid. In coordinates `u = c`, `v = r − c` the four hops
/// are the four unit steps and the pyramid is the triangle `u, v ≥ 0, u + v < 6`, so the
/// distance is Manhattan.
fn distance(a: Cell, b: Cell) -> i32 {
    (b.1 - a.1).abs() + ((b.0 - b.1) - (a.0 - a.1)).abs()
}

impl Game for Qbert {
    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        *self = Self::new();
        self.spawn_clock = rng.gen_range(40..80);
    }

    fn tick(&mut self, a: usize, rng: &mut ChaCha8Rng) -> (f64, bool) {
        if self.over {
            return (0.0, true);
        }
        let mut reward = 0;
        match self.mode {
            Mode::Celebrate(n) => {
                if n > 1 {
                    self.mode = Mode::Celebrate(n - 1);
                } else {
                    reward += ROUND_BONUS;
                    self.mode = Mode::Play;
                    self.next_round();
                }
            }
            Mode::Falling(n) => {
                if n > 1 {
                    self.mode = Mode::Falling(n - 1);
                } else {
                    self.mode = Mode::Play;
                    self.qbert = Hopper::at((0, 0));
                    self.lose_life(rng);
                }
            }
            Mode::Disc(i, n) => {
                if n > 1 {
                    self.mode = Mode::Disc(i, n - 1);
                } else {
                    self.mode = Mode::Play;
                    self.qbert = Hopper::at((0, 0));
                }
            }
            Mode::Frozen(n) => {
                self.mode = if n > 1 {
                    Mode::Frozen(n - 1)
                } else {
                    Mode::Play
                };
            }
            Mode::Play => {
                if self.qbert.standing() {
                    if let Some(t) = hop_target(self.qbert.to, a) {
                        self.qbert.hop(t);
                    }
                } else {
                    self.qbert.t += 1;
                    if self.qbert.standing() {
                        let to = self.qbert.to;
                        if on_pyramid(to) {
                            let i = index(to);
                            let (colour, points) = self.land_colour(self.cubes[i]);
                            self.cubes[i] = colour;
                            reward += points;
                            if self.cubes.iter().all(|&c| c == 2) {
                                self.mode = Mode::Celebrate(CELEBRATE);
                                self.enemies.clear();
                            }
                        } else if let Some(d) = DISCS
                            .iter()
                            .position(|&d| d == to)
                            .filter(|&d| self.discs[d])
                        {
                            self.discs[d] = false;
                            self.mode = Mode::Disc(d, DISC_RIDE);
                            let coily = self.enemies.iter().any(|e| e.kind == Kind::Coily);
                            self.enemies.clear();
                            self.spawn_clock = DISC_RIDE + 60;
                            if coily {
                                reward += COILY_BONUS;
                            }
                        } else {
                            self.mode = Mode::Falling(FALL);
                        }
                    }
                }
                if self.mode == Mode::Play {
                    self.spawn(rng);
                    self.enemy_moves(rng);
                    if self.squashed() {
                        self.lose_life(rng);
                        self.qbert = Hopper::at(self.qbert.cell());
                        if !self.over {
                            self.mode = Mode::Frozen(FREEZE);
                        }
                    }
                }
            }
        }
        self.score += reward;
        (reward as f64, self.over)
    }

    fn draw(&self, c: &mut Canvas) {
        c.number(0, 0, self.score, 5, 10);
        c.pips(0, 6, self.lives, 6);
        c.rect(26, 1, 4, 3, 3);
        c.number(36, 0, u64::from(self.level()), 1, 10);
        c.number(44, 0, u64::from((self.round - 1) % 4 + 1), 1, 10);
        let flash = matches!(self.mode, Mode::Celebrate(n) if n % 8 < 4);
        for r in 0..ROWS {
            for col in 0..=r {
                let (x, y) = cube_xy((r, col));
                let top = if flash {
                    1
                } else {
                    1 + self.cubes[index((r, col))]
                };
                c.rect(x, y, 6, 2, top);
                c.rect(x, y + 2, 3, 3, 4);
                c.rect(x + 3, y + 2, 3, 3, 5);
            }
        }
        for (d, &cell) in DISCS.iter().enumerate() {
            if self.discs[d] {
                let (x, y) = cube_xy(cell);
                c.rect(x + 1, y + 1, 4, 1, 9);
            }
        }
        for e in &self.enemies {
            let (x, y) = e.pos.xy();
            match e.kind {
                Kind::Red => c.rect(x + 2, y - 2, 2, 2, 7),
                Kind::Egg(_) => c.rect(x + 2, y - 2, 2, 2, 8),
                Kind::Coily => c.sprite(x + 1, y - 4, 3, &[0b110, 0b010, 0b111, 0b101], 8),
            }
        }
        let (x, y) = match self.mode {
            Mode::Falling(n) => {
                let (x, y) = self.qbert.xy();
                (x, y + (FALL - n) as i32 * 2)
            }
            Mode::Disc(d, n) => {
                let (x0, y0) = cube_xy(DISCS[d]);
                let (x1, y1) = cube_xy((0, 0));
                let k = (DISC_RIDE - n) as i32;
                let h = DISC_RIDE as i32;
                let (x, y) = (x0 + (x1 - x0) * k / h, y0 - 4 + (y1 - 6 - y0 + 4) * k / h);
                c.rect(x + 1, y + 4, 4, 1, 9);
                (x, y + 3)
            }
            _ => self.qbert.xy(),
        };
        let blink = matches!(self.mode, Mode::Frozen(n) if n % 4 < 2);
        if !blink {
            c.sprite(x + 1, y - 3, 4, &[0b0110, 0b1111, 0b0110, 0b1001], 6);
        }
    }

    fn scripted(&self) -> usize {
        if self.mode != Mode::Play || !self.qbert.standing() {
            return 0;
        }
        let here = self.qbert.to;
        let danger = |t: Cell| {
            self.enemies.iter().any(|e| {
                let near = match e.kind {
                    Kind::Coily => distance(e.pos.to, t) <= 1,
                    _ => false,
                };
                near || e.pos.to == t || e.pos.cell() == t || {
                    // A standing ball hops down next.
                    e.kind != Kind::Coily
                        && e.pos.standing()
                        && (t == (e.pos.to.0 + 1, e.pos.to.1)
                            || t == (e.pos.to.0 + 1, e.pos.to.1 + 1))
                }
            })
        };
        // Take a disc when Coily is close.
        let coily_close = self
            .enemies
            .iter()
            .any(|e| e.kind == Kind::Coily && distance(e.pos.to, here) <= 2);
        if coily_close {
            for a in 2..6 {
                if let Some(t) = hop_target(here, a) {
                    if let Some(d) = DISCS.iter().position(|&d| d == t) {
                        if self.discs[d] {
                            return a;
                        }
                    }
                }
            }
        }
        let goals: Vec<Cell> = (0..ROWS)
            .flat_map(|r| (0..=r).map(move |c| (r, c)))
            .filter(|&cell| self.cubes[index(cell)] != 2)
            .collect();
        let score = |t: Cell| goals.iter().map(|&g| distance(t, g)).min().unwrap_or(0);
        let moves: Vec<(usize, Cell)> = (2..6)
            .filter_map(|a| hop_target(here, a).map(|t| (a, t)))
            .filter(|&(_, t)| on_pyramid(t))
            .collect();
        moves
            .iter()
            .filter(|&&(_, t)| !danger(t))
            .min_by_key(|&&(_, t)| score(t))
            .or_else(|| moves.first())
            .map_or(0, |&(a, _)| a)
    }

    fn palette(&self) -> Palette {
        PALETTE
    }

    fn lives(&self) -> u32 {
        self.lives
    }

    fn score(&self) -> f64 {
        self.score as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn fresh() -> (Qbert, ChaCha8Rng) {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut g = Qbert::new();
        g.reset(&mut rng);
        (g, rng)
    }

    /// Hops with action `a`, then waits for the hop to finish; returns the reward.
    fn hop(g: &mut Qbert, rng: &mut ChaCha8Rng, a: usize) -> f64 {
        let mut r = g.tick(a, rng).0;
        for _ in 0..HOP {
            r += g.tick(0, rng).0;
        }
        r
    }

    #[test]
    fn hopping_off_the_pyramid_costs_a_life_and_respawns_on_top() {
        let (mut g, mut rng) = fresh();
        g.spawn_clock = 10_000;
        assert_eq!(hop(&mut g, &mut rng, 3), 25.0, "down-right onto (1, 1)");
        assert_eq!(g.qbert.to, (1, 1));
        assert_eq!(hop(&mut g, &mut rng, 2), 0.0, "up-right off the pyramid");
        assert!(matches!(g.mode, Mode::Falling(_)));
        for _ in 0..FALL {
            g.tick(0, &mut rng);
        }
        assert_eq!(g.lives, LIVES - 1);
        assert_eq!(g.qbert.to, (0, 0));
        assert_eq!(g.mode, Mode::Play);
    }

    #[test]
    fn every_cube_changed_pays_25_each_then_the_round_bonus() {
        let (mut g, mut rng) = fresh();
        g.spawn_clock = 10_000;
        g.cubes = [2; CUBES];
        g.cubes[index((1, 1))] = 0;
        g.cubes[index((0, 0))] = 2;
        assert_eq!(hop(&mut g, &mut rng, 3), 25.0);
        assert!(matches!(g.mode, Mode::Celebrate(_)));
        let mut bonus = 0.0;
        for _ in 0..CELEBRATE {
            bonus += g.tick(0, &mut rng).0;
        }
        assert_eq!(bonus, 3100.0);
        assert_eq!(g.round, 2);
        assert!(g.cubes.iter().all(|&c| c == 0));
    }

    #[test]
    fn level_two_needs_two_landings_and_level_three_turns_cubes_back() {
        let (mut g, mut rng) = fresh();
        g.spawn_clock = 10_000;
        g.round = 5;
        assert_eq!(hop(&mut g, &mut rng, 5), 0.0, "intermediate colour pays 0");
        assert_eq!(g.cubes[index((1, 0))], 1);
        assert_eq!(hop(&mut g, &mut rng, 2), 0.0);
        assert_eq!(hop(&mut g, &mut rng, 5), 25.0);
        assert_eq!(g.cubes[index((1, 0))], 2);
        g.round = 9;
        hop(&mut g, &mut rng, 2);
        hop(&mut g, &mut rng, 5);
        assert_eq!(g.cubes[index((1, 0))], 0, "turned back");
    }

    #[test]
    fn meeting_a_ball_costs_a_life_and_a_disc_drops_coily_for_500() {
        let (mut g, mut rng) = fresh();
        g.spawn_clock = 10_000;
        g.enemies.push(Enemy {
            kind: Kind::Red,
            pos: Hopper::at((1, 0)),
            rest: 1000,
        });
        hop(&mut g, &mut rng, 5);
        assert_eq!(g.lives, LIVES - 1);
        assert!(matches!(g.mode, Mode::Frozen(_)));
        assert!(g.enemies.is_empty());

        let (mut g, mut rng) = fresh();
        g.spawn_clock = 10_000;
        g.qbert = Hopper::at((3, 0));
        g.enemies.push(Enemy {
            kind: Kind::Coily,
            pos: Hopper::at((5, 5)),
            rest: 1000,
        });
        assert_eq!(hop(&mut g, &mut rng, 4), 500.0);
        assert!(!g.discs[0]);
        for _ in 0..DISC_RIDE {
            g.tick(0, &mut rng);
        }
        assert_eq!((g.qbert.to, g.lives), ((0, 0), LIVES));
    }

    #[test]
    fn distance_counts_hops() {
        assert_eq!(distance((0, 0), (5, 5)), 5);
        assert_eq!(distance((0, 0), (5, 0)), 5);
        assert_eq!(distance((5, 0), (5, 5)), 10);
        assert_eq!(distance((3, 1), (1, 0)), 2);
        assert_eq!(distance((3, 3), (3, 0)), 6);
        // Check against breadth-first search on the pyramid.
        let cells: Vec<Cell> = (0..ROWS)
            .flat_map(|r| (0..=r).map(move |c| (r, c)))
            .collect();
        for &a in &cells {
            let mut dist = [usize::MAX; CUBES];
            dist[index(a)] = 0;
            let mut queue = std::collections::VecDeque::from([a]);
            while let Some(x) = queue.pop_front() {
                for m in 2..6 {
                    let t = hop_target(x, m).unwrap();
                    if on_pyramid(t) && dist[index(t)] == usize::MAX {
                        dist[index(t)] = dist[index(x)] + 1;
                        queue.push_back(t);
                    }
                }
            }
            for &b in &cells {
                assert_eq!(distance(a, b) as usize, dist[index(b)], "{a:?} -> {b:?}");
            }
        }
    }
}
