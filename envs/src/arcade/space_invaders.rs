//! Space Invaders (Atari, game 1) in miniature: a cannon against a marching invader grid.
//!
//! **Rules.** 6 rows × 6 invaders march sideways, stepping 1 px down and turning at the
//! edges; the fewer are left, the faster they march (one 1-px step every `1 + alive / 3`
//! frames: 13 frames with 36 left, every frame with 1 or 2). Bottom invaders drop bombs (up
//! to 3 in flight, seeded choice of column). The cannon moves 1 px a frame along the bottom
//! and has one shot in flight at a time (the arcade rule). Three shields erode pixel by pixel
//! under shots from both sides and under invaders passing through them. A bomb on the cannon
//! costs a life (3 lives, drawn top right) and plays a 40-frame explosion; the game ends at 0
//! lives or when an invader reaches the cannon's row. A cleared wave is followed by a new
//! one starting 2 px lower (down to 8 px lower), with fresh shields. A command ship crosses the
//! top now and then (seeded, about once every 800 frames).
//!
//! **Scoring** (as measured in ALE): invaders are worth 5, 10, 15, 20, 25, 30 from the bottom
//! row up (630 a wave); the command ship 200. The score is drawn top left.
//!
//! **Actions** (ALE's minimal set): `NOOP FIRE RIGHT LEFT RIGHTFIRE LEFTFIRE`.
//!
//! **Reward** per step in `{0, 5, 10, …, 30, 200}` (a step may sum two hits); unbounded
//! return. **Episode limit**: [`super::MAX_STEPS`] agent steps (truncation).
//!
//! **Baselines** (100 episodes, env seeds 0–99, default config, population std, as printed by
//! `cargo run --release --bin bench -- games-baselines`): uniform random 935.35 ± 474.49 (798 steps
//! a game); the scripted player (aims under the nearest bottom invader, fires when aligned,
//! sidesteps bombs falling toward it) 2,404.90 ± 949.83 (1,473 steps).

use super::{shade, Canvas, Game, Palette, WIDTH};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Action names, in ALE's minimal-action-set order.
pub const ACTIONS: &[&str] = &["NOOP", "FIRE", "RIGHT", "LEFT", "RIGHTFIRE", "LEFTFIRE"];

pub(crate) const ROWS: usize = 6;
pub(crate) const COLS: usize = 6;
const ALIEN_W: i32 = 4;
const ALIEN_H: i32 = 3;
const PITCH_X: i32 = 6;
const PITCH_Y: i32 = 4;
const GRID_TOP: i32 = 9;
const SHIELD_Y: i32 = 36;
const CANNON_Y: i32 = 41;
const CANNON_W: i32 = 5;
const FLOOR_Y: i32 = 45;
const UFO_Y: i32 = 6;
const MAX_BOMBS: usize = 3;
const EXPLOSION_FRAMES: u32 = 40;
const LIVES: u32 = 3;
/// Bomb speed in sixteenths of a pixel a frame.
const BOMB_SPEED: i32 = 12;

const PALETTE: Palette = &[
    shade(0, [0, 0, 0]),         // space
    shade(90, [50, 132, 50]),    // ground line
    shade(140, [181, 83, 40]),   // shields
    shade(170, [134, 134, 29]),  // cannon, lives, score
    shade(210, [188, 144, 252]), // invaders
    shade(255, [255, 255, 255]), // shots and bombs
    shade(120, [200, 72, 72]),   // command ship
    shade(230, [252, 224, 112]), // explosion
];

const SPRITES: [[[u8; 3]; 2]; 3] = [
    [[0b0110, 0b1111, 0b1001], [0b0110, 0b1111, 0b0110]], // top rows
    [[0b1001, 0b1111, 0b0110], [0b0110, 0b1111, 0b1001]], // middle rows
    [[0b1111, 0b1011, 0b1001], [0b1111, 0b1101, 0b0110]], // bottom rows
];

/// The game state, in pixels unless said otherwise.
#[derive(Debug, Clone)]
pub(crate) struct SpaceInvaders {
    pub alive: [[bool; COLS]; ROWS],
    pub grid_x: i32,
    pub grid_y: i32,
    pub dir: i32,
    pub march_clock: u32,
    pub anim: usize,
    pub cannon_x: i32,
    /// The player's shot `(x, y)`.
    pub shot: Option<(i32, i32)>,
    /// Bombs `(x, y in sixteenths)`.
    pub bombs: Vec<(i32, i32)>,
    /// Shield pixels, one bit per column, rows `SHIELD_Y..SHIELD_Y + 3`.
    pub shields: [u64; 3],
    /// The command ship `(x in sixteenths, direction)`.
    pub ufo: Option<(i32, i32)>,
    pub lives: u32,
    pub explosion: u32,
    pub wave: u32,
    pub score: u64,
    pub over: bool,
}

impl SpaceInvaders {
    pub fn new() -> Self {
        let mut g = Self {
            alive: [[true; COLS]; ROWS],
            grid_x: 6,
            grid_y: GRID_TOP,
            dir: 1,
            march_clock: 0,
            anim: 0,
            cannon_x: 21,
            shot: None,
            bombs: Vec::with_capacity(MAX_BOMBS),
            shields: [0; 3],
            ufo: None,
            lives: LIVES,
            explosion: 0,
            wave: 0,
            score: 0,
            over: false,
        };
        g.new_wave();
        g
    }

    fn new_wave(&mut self) {
        self.alive = [[true; COLS]; ROWS];
        self.grid_x = 6;
        self.grid_y = GRID_TOP + 2 * self.wave.min(4) as i32;
        self.dir = 1;
        self.march_clock = 0;
        self.bombs.clear();
        self.shot = None;
        // Three 6-px shields with notched bottoms.
        let mut rows = [0u64; 3];
        for sx in [7, 21, 35] {
            rows[0] |= 0b011110 << sx;
            rows[1] |= 0b111111 << sx;
            rows[2] |= 0b110011 << sx;
        }
        self.shields = rows;
    }

    pub fn alive_count(&self) -> u32 {
        self.alive.iter().flatten().filter(|&&a| a).count() as u32
    }

    fn alien_pos(&self, r: usize, c: usize) -> (i32, i32) {
        (
            self.grid_x + c as i32 * PITCH_X,
            self.grid_y + r as i32 * PITCH_Y,
        )
    }

    /// Erodes the shield pixel at `(x, y)` if there is one; returns whether there was.
    fn erode(&mut self, x: i32, y: i32) -> bool {
        let row = y - SHIELD_Y;
        if !(0..3).contains(&row) || !(0..WIDTH as i32).contains(&x) {
            return false;
        }
        let bit = 1u64 << x;
        if self.shields[row as usize] & bit != 0 {
            self.shields[row as usize] &= !bit;
            true
        } else {
            false
        }
    }

    /// The alien hit by a shot pixel at `(x, y)`.
    fn alien_at(&self, x: i32, y: i32) -> Option<(usize, usize)> {
        let (dx, dy) = (x - self.grid_x, y - self.grid_y);
        if dx < 0 || dy < 0 || dx % PITCH_X >= ALIEN_W || dy % PITCH_Y >= ALIEN_H {
            return None;
        }
        let (c, r) = ((dx / PITCH_X) as usize, (dy / PITCH_Y) as usize);
        (r < ROWS && c < COLS && self.alive[r][c]).then_some((r, c))
    }

    fn march(&mut self) {
        let period = 1 + self.alive_count() / 3;
        self.march_clock += 1;
        if self.march_clock < period {
            return;
        }
        self.march_clock = 0;
        self.anim ^= 1;
        let cols: Vec<usize> = (0..COLS)
            .filter(|&c| (0..ROWS).any(|r| self.alive[r][c]))
            .collect();
        let (Some(&first), Some(&last)) = (cols.first(), cols.last()) else {
            return;
        };
        let left = self.grid_x + first as i32 * PITCH_X + self.dir;
        let right = self.grid_x + last as i32 * PITCH_X + ALIEN_W + self.dir;
        if left < 1 || right > WIDTH as i32 - 1 {
            self.grid_y += 1;
            self.dir = -self.dir;
        } else {
            self.grid_x += self.dir;
        }
        // Invaders wear away the shields they pass through; reaching the cannon row ends it.
        for r in 0..ROWS {
            for c in 0..COLS {
                if self.alive[r][c] {
                    let (x, y) = self.alien_pos(r, c);
                    for yy in y..y + ALIEN_H {
                        for xx in x..x + ALIEN_W {
                            self.erode(xx, yy);
                        }
                    }
                    if y + ALIEN_H > CANNON_Y {
                        self.over = true;
                    }
                }
            }
        }
    }
}

impl Game for SpaceInvaders {
    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        *self = Self::new();
        // The grid starts its march at a seeded phase.
        self.march_clock = rng.gen_range(0..12);
    }

    fn tick(&mut self, a: usize, rng: &mut ChaCha8Rng) -> (f64, bool) {
        if self.over {
            return (0.0, true);
        }
        let mut reward = 0u64;

        // Cannon (frozen while exploding).
        if self.explosion > 0 {
            self.explosion -= 1;
            if self.explosion == 0 {
                if self.lives == 0 {
                    self.over = true;
                    return (0.0, true);
                }
                self.cannon_x = 21;
            }
        } else {
            let dx = match a {
                2 | 4 => 1,
                3 | 5 => -1,
                _ => 0,
            };
            self.cannon_x = (self.cannon_x + dx).clamp(1, WIDTH as i32 - 1 - CANNON_W);
            if matches!(a, 1 | 4 | 5) && self.shot.is_none() {
                self.shot = Some((self.cannon_x + CANNON_W / 2, CANNON_Y - 2));
            }
        }

        // The player's shot: 2 px a frame, checked pixel by pixel.
        if let Some((x, mut y)) = self.shot {
            let mut alive = true;
            for _ in 0..2 {
                y -= 1;
                if y < UFO_Y - 1 {
                    alive = false;
                    break;
                }
                if let Some((r, c)) = self.alien_at(x, y) {
                    self.alive[r][c] = false;
                    reward += 5 * (ROWS - r) as u64;
                    alive = false;
                    break;
                }
                if self.erode(x, y) || self.erode(x, y + 1) {
                    alive = false;
                    break;
                }
                if let Some((ux, _)) = self.ufo {
                    let ux = ux.div_euclid(16);
                    if (UFO_Y..UFO_Y + 2).contains(&y) && (ux..ux + 5).contains(&x) {
                        self.ufo = None;
                        reward += 200;
                        alive = false;
                        break;
                    }
                }
            }
            self.shot = alive.then_some((x, y));
        }

        // Invaders march; a cleared wave starts the next one.
        if self.alive_count() == 0 {
            self.wave += 1;
            self.new_wave();
        } else {
            self.march();
        }

        // Bombs: drop, fall, erode shields, hit the cannon.
        if self.bombs.len() < MAX_BOMBS && rng.gen::<f32>() < 0.02 + 0.004 * self.wave.min(6) as f32
        {
            let c = rng.gen_range(0..COLS);
            if let Some(r) = (0..ROWS).rev().find(|&r| self.alive[r][c]) {
                let (x, y) = self.alien_pos(r, c);
                self.bombs
                    .push((x + 1 + rng.gen_range(0..2), (y + ALIEN_H) * 16));
            }
        }
        let mut hit = false;
        let cannon_x = self.cannon_x;
        let exploding = self.explosion > 0;
        let mut bombs = std::mem::take(&mut self.bombs);
        bombs.retain_mut(|(x, y)| {
            *y += BOMB_SPEED;
            let py = *y / 16;
            if self.erode(*x, py + 1) || self.erode(*x, py) {
                return false;
            }
            if !exploding
                && (CANNON_Y..CANNON_Y + 3).contains(&(py + 1))
                && (cannon_x..cannon_x + CANNON_W).contains(x)
            {
                hit = true;
                return false;
            }
            py < FLOOR_Y
        });
        self.bombs = bombs;
        if hit {
            self.lives -= 1;
            self.explosion = EXPLOSION_FRAMES;
            self.bombs.clear();
            self.shot = None;
        }

        // The command ship.
        match self.ufo {
            Some((x, d)) => {
                let nx = x + d * 8;
                self.ufo = (-5 * 16..WIDTH as i32 * 16)
                    .contains(&nx)
                    .then_some((nx, d));
            }
            None => {
                if rng.gen::<f32>() < 1.0 / 800.0 {
                    self.ufo = Some(if rng.gen::<bool>() {
                        (-5 * 16, 1)
                    } else {
                        (WIDTH as i32 * 16 - 1, -1)
                    });
                }
            }
        }

        self.score += reward;
        (reward as f64, self.over)
    }

    fn draw(&self, c: &mut Canvas) {
        c.number(0, 0, self.score, 4, 3);
        c.pips(39, 1, self.lives, 3);
        if let Some((x, _)) = self.ufo {
            c.sprite(x.div_euclid(16), UFO_Y, 5, &[0b01110, 0b11111], 6);
        }
        for r in 0..ROWS {
            let kind = [0, 0, 1, 1, 2, 2][r];
            for col in 0..COLS {
                if self.alive[r][col] {
                    let (x, y) = self.alien_pos(r, col);
                    c.sprite(x, y, ALIEN_W, &SPRITES[kind][self.anim], 4);
                }
            }
        }
        for (row, bits) in self.shields.iter().enumerate() {
            let mut b = *bits;
            while b != 0 {
                let x = b.trailing_zeros() as i32;
                c.set(x, SHIELD_Y + row as i32, 2);
                b &= b - 1;
            }
        }
        if self.explosion > 0 {
            let rows: [u8; 3] = if self.explosion % 8 < 4 {
                [0b10101, 0b01110, 0b10101]
            } else {
                [0b01010, 0b10101, 0b01010]
            };
            c.sprite(self.cannon_x, CANNON_Y, CANNON_W, &rows, 7);
        } else {
            c.sprite(
                self.cannon_x,
                CANNON_Y,
                CANNON_W,
                &[0b00100, 0b11111, 0b11111],
                3,
            );
        }
        if let Some((x, y)) = self.shot {
            c.rect(x, y, 1, 2, 5);
        }
        for &(x, y) in &self.bombs {
            c.rect(x, y / 16, 1, 2, 5);
        }
        c.rect(0, FLOOR_Y, WIDTH as i32, 1, 1);
    }

    fn scripted(&self) -> usize {
        let centre = self.cannon_x + CANNON_W / 2;
        // How close the nearest low bomb passes to a cannon centred at `x` (9 if none).
        let threat = |x: i32| {
            self.bombs
                .iter()
                .filter(|(_, by)| *by / 16 > SHIELD_Y - 14)
                .map(|(bx, _)| (bx - x).abs())
                .min()
                .unwrap_or(9)
                .min(9)
        };
        let max_x = WIDTH as i32 - 1 - CANNON_W;
        let reachable = |dx: i32| (1..=max_x).contains(&(self.cannon_x + dx));
        // Aim under the nearest column's bottom invader.
        let target = (0..COLS)
            .filter_map(|c| {
                (0..ROWS)
                    .rev()
                    .find(|&r| self.alive[r][c])
                    .map(|r| self.alien_pos(r, c).0 + 1)
            })
            .min_by_key(|x| (x - centre).abs());
        let want = match target {
            Some(x) => (x - centre).signum(),
            None => 0,
        };
        // Safe means no low bomb within 3 px; prefer the aimed move, then the safest one.
        let safe = |dx: i32| reachable(dx * 2) && threat(centre + 2 * dx) > 3;
        let dx = if safe(want) {
            want
        } else {
            [0, 1, -1]
                .into_iter()
                .filter(|&d| reachable(2 * d))
                .max_by_key(|&d| (threat(centre + 2 * d), -(d - want).abs()))
                .unwrap_or(0)
        };
        match dx {
            1 => 4,
            -1 => 5,
            _ => 1,
        }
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

    fn fresh() -> (SpaceInvaders, ChaCha8Rng) {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut g = SpaceInvaders::new();
        g.reset(&mut rng);
        (g, rng)
    }

    #[test]
    fn a_hit_alien_scores_its_row_value_and_disappears() {
        let (mut g, mut rng) = fresh();
        // Shoot straight up under the bottom-left invader, between the shields.
        let (ax, _) = g.alien_pos(ROWS - 1, 0);
        g.cannon_x = ax + 1 - CANNON_W / 2;
        g.shields = [0; 3];
        g.march_clock = 0;
        g.dir = 0; // hold the grid still for the test
        let mut total = 0.0;
        for t in 0..30 {
            total += g.tick(if t == 0 { 1 } else { 0 }, &mut rng).0;
            g.bombs.clear();
            if total > 0.0 {
                break;
            }
        }
        assert_eq!(total, 5.0, "bottom row is worth 5");
        assert!(!g.alive[ROWS - 1][0]);
        assert_eq!(g.alive_count(), 35);
        assert_eq!(g.score, 5);
    }

    #[test]
    fn the_top_row_is_worth_30_and_the_grid_speeds_up_as_it_thins() {
        let (mut g, mut rng) = fresh();
        g.alive = [[false; COLS]; ROWS];
        g.alive[0][2] = true;
        g.shields = [0; 3];
        let (ax, _) = g.alien_pos(0, 2);
        g.cannon_x = ax + 1 - CANNON_W / 2;
        g.dir = 0;
        let x0 = g.grid_x;
        let mut total = 0.0;
        for t in 0..40 {
            total += g.tick(if t == 0 { 1 } else { 0 }, &mut rng).0;
            g.bombs.clear();
            if total > 0.0 {
                break;
            }
        }
        assert_eq!(total, 30.0);
        assert_eq!(g.grid_x, x0);
        // One invader left: it steps every frame; 36 left: every 13 frames.
        let (mut g, mut rng) = fresh();
        g.march_clock = 0;
        let x0 = g.grid_x;
        for _ in 0..26 {
            g.tick(0, &mut rng);
        }
        assert_eq!(g.grid_x - x0, 2);
        g.alive = [[false; COLS]; ROWS];
        g.alive[3][3] = true;
        let x1 = g.grid_x;
        for _ in 0..5 {
            g.tick(0, &mut rng);
        }
        assert_eq!(g.grid_x - x1, 5);
    }

    #[test]
    fn a_bomb_costs_a_life_and_three_end_the_game() {
        let (mut g, mut rng) = fresh();
        for life in (0..3).rev() {
            g.bombs = vec![(g.cannon_x + 2, (CANNON_Y - 3) * 16)];
            for _ in 0..6 {
                g.tick(0, &mut rng);
            }
            assert_eq!(g.lives, life);
            assert!(g.explosion > 0);
            let mut over = false;
            for _ in 0..EXPLOSION_FRAMES {
                g.bombs.clear();
                over = g.tick(0, &mut rng).1;
            }
            assert_eq!(over, life == 0, "life {life}");
        }
    }

    #[test]
    fn shields_erode_and_invaders_landing_end_the_game() {
        let (mut g, mut rng) = fresh();
        let before: u32 = g.shields.iter().map(|r| r.count_ones()).sum();
        g.cannon_x = 7;
        g.shot = Some((9, SHIELD_Y + 3));
        g.tick(0, &mut rng);
        let after: u32 = g.shields.iter().map(|r| r.count_ones()).sum();
        assert_eq!(before - after, 1);
        assert!(g.shot.is_none());
        let (mut g, mut rng) = fresh();
        g.grid_y = CANNON_Y - 5 * PITCH_Y - ALIEN_H + 1;
        g.march_clock = 100;
        assert!(g.tick(0, &mut rng).1, "landed");
    }

    #[test]
    fn a_cleared_wave_restarts_lower_with_fresh_shields() {
        let (mut g, mut rng) = fresh();
        g.alive = [[false; COLS]; ROWS];
        g.shields = [0; 3];
        g.tick(0, &mut rng);
        assert_eq!(g.wave, 1);
        assert_eq!(g.alive_count(), 36);
        assert_eq!(g.grid_y, GRID_TOP + 2);
        assert!(g.shields[1].count_ones() == 18);
    }
}
