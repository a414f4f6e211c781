//! BeamRider (Activision) in miniature: a ship jumping between five beams, shooting up them.
//!
//! **Rules.** The ship sits at the bottom and slides between 5 vertical beams (2 px a frame).
//! White saucers enter at the top of a random beam, descend, now and then switch to a
//! neighbouring beam, and drop shots down their beam. FIRE fires the laser lariat: unlimited,
//! one at a time, short range (20 px). UP fires a torpedo: 3 per sector (drawn as pips), long
//! range. Each sector needs 15 saucer kills (the counter is drawn top right); then the
//! Sentinel crosses the top of the screen, and only a torpedo can hit it. When it has passed
//! (or been hit) the next sector starts with 15 saucers and 3 torpedoes; standing in for the
//! original's rejuvenator, every second sector cleared gives a bonus life (at most 6). From sector 2, laser-proof blockers
//! descend the beams too (torpedoes destroy them). A saucer, blocker or shot reaching the ship
//! costs a life (3 lives, drawn bottom right) and plays a 40-frame explosion; the game ends at
//! 0 lives. Saucers and their shots get faster each sector up to sector 7. The sector number
//! is drawn top centre (orange), the score top left.
//!
//! **Scoring**: a saucer is worth `40 + 4 × sector` (44 in sector 1), as measured in ALE; the
//! Sentinel a fixed 500 (the original's value was not measured); blockers 0.
//!
//! **Actions** (ALE's minimal set): `NOOP FIRE UP RIGHT LEFT UPRIGHT UPLEFT RIGHTFIRE
//! LEFTFIRE`.
//!
//! **Reward** per step in `{0} ∪ {40 + 4s} ∪ {500}` (or their sums); unbounded return.
//! **Episode limit**: [`super::MAX_STEPS`] agent steps (truncation).
//!
//! **Baselines** (100 episodes, env seeds 0–99, default config, population std, as printed by
//! `cargo run --release --bin bench -- games-baselines`): uniform random 245.96 ± 138.60 (370 steps
//! a game); the scripted player (lasers a saucer in range on its beam, otherwise moves toward the
//! nearest saucer's beam, leaves a beam with a shot or blocker coming down it, torpedoes the
//! Sentinel) 35,361.68 ± 15,607.55 (6,694 steps).

use super::{shade, Canvas, Game, Palette, WIDTH};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Action names, in ALE's minimal-action-set order.
pub const ACTIONS: &[&str] = &[
    "NOOP",
    "FIRE",
    "UP",
    "RIGHT",
    "LEFT",
    "UPRIGHT",
    "UPLEFT",
    "RIGHTFIRE",
    "LEFTFIRE",
];

/// The x centre of each beam.
pub(crate) const BEAM_X: [i32; 5] = [4, 14, 24, 34, 44];
const TOP: i32 = 8;
const SHIP_Y: i32 = 40;
const LASER_RANGE: i32 = 20;
const SECTOR_KILLS: u32 = 15;
const TORPEDOES: u32 = 3;
const LIVES: u32 = 3;
const MAX_LIVES: u32 = 6;
const EXPLOSION_FRAMES: u32 = 40;
const SENTINEL_BONUS: u64 = 500;
const SENTINEL_Y: i32 = 9;
const SENTINEL_W: i32 = 7;

const PALETTE: Palette = &[
    shade(0, [0, 0, 40]),        // space
    shade(60, [40, 90, 200]),    // beams
    shade(255, [240, 240, 240]), // saucers
    shade(170, [210, 210, 64]),  // ship, lives, torpedo pips
    shade(200, [255, 120, 60]),  // laser and torpedoes
    shade(230, [255, 80, 200]),  // enemy shots
    shade(120, [160, 160, 160]), // blockers
    shade(140, [80, 220, 120]),  // Sentinel, HUD
    shade(215, [255, 200, 80]),  // explosion
];

/// Something on a beam: `x` in pixels, `y` in sixteenths of a pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Mover {
    pub x: i32,
    pub y: i32,
    /// The beam it is heading to (saucers switching beams slide toward it).
    pub beam: usize,
}

/// The game state.
#[derive(Debug, Clone)]
pub(crate) struct BeamRider {
    pub ship_beam: usize,
    pub ship_x: i32,
    pub laser: Option<Mover>,
    pub torpedo: Option<Mover>,
    pub saucers: Vec<Mover>,
    pub blockers: Vec<Mover>,
    pub shots: Vec<Mover>,
    /// The Sentinel's x (sixteenths), while it crosses.
    pub sentinel: Option<i32>,
    pub sector: u32,
    pub enemies_left: u32,
    pub torpedoes: u32,
    pub lives: u32,
    pub explosion: u32,
    pub spawn_clock: u32,
    pub score: u64,
    pub over: bool,
}

impl BeamRider {
    pub fn new() -> Self {
        Self {
            ship_beam: 2,
            ship_x: BEAM_X[2],
            laser: None,
            torpedo: None,
            saucers: Vec::new(),
            blockers: Vec::new(),
            shots: Vec::new(),
            sentinel: None,
            sector: 1,
            enemies_left: SECTOR_KILLS,
            torpedoes: TORPEDOES,
            lives: LIVES,
            explosion: 0,
            spawn_clock: 30,
            score: 0,
            over: false,
        }
    }

    /// Level of difficulty, 0 in sector 1 up to 6 from sector 7 on.
    fn level(&self) -> i32 {
        self.sector.min(7) as i32 - 1
    }

    fn saucer_value(&self) -> u64 {
        40 + 4 * u64::from(self.sector)
    }

    fn on_beam(&self) -> bool {
        self.ship_x == BEAM_X[self.ship_beam]
    }

    fn next_sector(&mut self) {
        // Standing in for the rejuvenator: a life for every second sector cleared.
        if self.sector % 2 == 0 {
            self.lives = (self.lives + 1).min(MAX_LIVES);
        }
        self.sector += 1;
        self.enemies_left = SECTOR_KILLS;
        self.torpedoes = TORPEDOES;
        self.spawn_clock = 40;
    }

    fn die(&mut self) {
        self.lives -= 1;
        self.explosion = EXPLOSION_FRAMES;
        self.saucers.clear();
        self.blockers.clear();
        self.shots.clear();
        self.laser = None;
        self.torpedo = None;
    }
}

/// Whether a projectile at `p` (pixels `x`, sixteenths `y`) overlaps a `w`-wide, 2-px-tall
/// object at `o`.
fn hits(p: &Mover, o: &Mover, w: i32) -> bool {
    let (py, oy) = (p.y / 16, o.y / 16);
    (p.x - o.x).abs() <= w / 2 && py >= oy - 1 && py <= oy + 2
}

impl Game for BeamRider {
    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        *self = Self::new();
        self.spawn_clock = rng.gen_range(20..40);
    }

    fn tick(&mut self, a: usize, rng: &mut ChaCha8Rng) -> (f64, bool) {
        if self.over {
            return (0.0, true);
        }
        if self.explosion > 0 {
            self.explosion -= 1;
            if self.explosion == 0 && self.lives == 0 {
                self.over = true;
            }
            if self.explosion == 0 {
                self.ship_beam = 2;
                self.ship_x = BEAM_X[2];
                self.spawn_clock = 30;
            }
            return (0.0, self.over);
        }
        let mut reward = 0;
        let lvl = self.level();

        // Ship: slide toward the chosen beam; fire from a beam.
        if self.on_beam() {
            match a {
                3 | 5 | 7 if self.ship_beam < 4 => self.ship_beam += 1,
                4 | 6 | 8 if self.ship_beam > 0 => self.ship_beam -= 1,
                _ => {}
            }
        }
        let tx = BEAM_X[self.ship_beam];
        self.ship_x += (tx - self.ship_x).clamp(-2, 2);
        if self.on_beam() {
            let shot = Mover {
                x: self.ship_x,
                y: (SHIP_Y - 2) * 16,
                beam: self.ship_beam,
            };
            if matches!(a, 1 | 7 | 8) && self.laser.is_none() {
                self.laser = Some(shot);
            }
            if matches!(a, 2 | 5 | 6) && self.torpedo.is_none() && self.torpedoes > 0 {
                self.torpedoes -= 1;
                self.torpedo = Some(shot);
            }
        }

        // Enemies move and shoot.
        let speed = 8 + 2 * lvl;
        for s in &mut self.saucers {
            s.y += speed;
            let bx = BEAM_X[s.beam];
            s.x += (bx - s.x).clamp(-1, 1);
            if s.x == bx && rng.gen::<f32>() < 0.01 {
                s.beam = if s.beam == 0 || (s.beam < 4 && rng.gen::<bool>()) {
                    s.beam + 1
                } else {
                    s.beam - 1
                };
            }
            if s.x == bx && s.y / 16 < SHIP_Y - 8 && rng.gen::<f32>() < 0.006 + 0.002 * lvl as f32 {
                self.shots.push(Mover {
                    x: s.x,
                    y: s.y + 32,
                    beam: s.beam,
                });
            }
        }
        self.saucers.retain(|s| s.y / 16 < SHIP_Y + 4);
        for b in &mut self.blockers {
            b.y += 14 + lvl;
        }
        self.blockers.retain(|b| b.y / 16 < SHIP_Y + 4);
        for s in &mut self.shots {
            s.y += 16 + 2 * lvl;
        }
        self.shots.retain(|s| s.y / 16 < SHIP_Y + 4);

        // Spawning: saucers while the sector needs kills, then the Sentinel.
        if self.enemies_left > 0 {
            self.spawn_clock = self.spawn_clock.saturating_sub(1);
            let on_screen = self.saucers.len() as u32;
            if self.spawn_clock == 0 && on_screen < 3.min(self.enemies_left) {
                let beam = rng.gen_range(0..5);
                self.saucers.push(Mover {
                    x: BEAM_X[beam],
                    y: TOP * 16,
                    beam,
                });
                self.spawn_clock = rng.gen_range(20..50);
            }
            if self.sector >= 2 && self.blockers.is_empty() && rng.gen::<f32>() < 0.004 {
                let beam = rng.gen_range(0..5);
                self.blockers.push(Mover {
                    x: BEAM_X[beam],
                    y: TOP * 16,
                    beam,
                });
            }
        } else if self.sentinel.is_none() && self.saucers.is_empty() {
            self.sentinel = Some(-SENTINEL_W * 16);
        }
        if let Some(x) = self.sentinel {
            let nx = x + 8;
            if nx / 16 > WIDTH as i32 {
                self.sentinel = None;
                self.next_sector();
            } else {
                self.sentinel = Some(nx);
            }
        }

        // Laser: 2 px a frame up to its range; stopped by blockers, kills saucers.
        if let Some(mut l) = self.laser.take() {
            let mut alive = true;
            for _ in 0..2 {
                l.y -= 16;
                if l.y / 16 < SHIP_Y - 2 - LASER_RANGE {
                    alive = false;
                    break;
                }
                if self.blockers.iter().any(|b| hits(&l, b, 3)) {
                    alive = false;
                    break;
                }
                if let Some(i) = self.saucers.iter().position(|s| hits(&l, s, 5)) {
                    self.saucers.remove(i);
                    reward += self.saucer_value();
                    self.enemies_left = self.enemies_left.saturating_sub(1);
                    alive = false;
                    break;
                }
            }
            if alive {
                self.laser = Some(l);
            }
        }
        // Torpedo: 2 px a frame to the top; kills anything, including the Sentinel.
        if let Some(mut t) = self.torpedo.take() {
            let mut alive = true;
            for _ in 0..2 {
                t.y -= 16;
                if t.y / 16 < TOP {
                    alive = false;
                    break;
                }
                if let Some(i) = self.blockers.iter().position(|b| hits(&t, b, 3)) {
                    self.blockers.remove(i);
                    alive = false;
                    break;
                }
                if let Some(i) = self.saucers.iter().position(|s| hits(&t, s, 5)) {
                    self.saucers.remove(i);
                    reward += self.saucer_value();
                    self.enemies_left = self.enemies_left.saturating_sub(1);
                    alive = false;
                    break;
                }
                if let Some(sx) = self.sentinel {
                    let sx = sx.div_euclid(16);
                    if (SENTINEL_Y..SENTINEL_Y + 2).contains(&(t.y / 16))
                        && (sx..sx + SENTINEL_W).contains(&t.x)
                    {
                        reward += SENTINEL_BONUS;
                        self.sentinel = None;
                        self.next_sector();
                        alive = false;
                        break;
                    }
                }
            }
            if alive {
                self.torpedo = Some(t);
            }
        }

        // Collisions with the ship.
        let ship = Mover {
            x: self.ship_x,
            y: SHIP_Y * 16,
            beam: self.ship_beam,
        };
        let crash = |m: &Mover, w: i32| {
            (m.x - ship.x).abs() <= w / 2 + 2 && {
                let y = m.y / 16;
                y + 1 >= SHIP_Y && y <= SHIP_Y + 2
            }
        };
        if self.saucers.iter().any(|s| crash(s, 5))
            || self.blockers.iter().any(|b| crash(b, 3))
            || self.shots.iter().any(|s| crash(s, 1))
        {
            self.die();
        }

        self.score += reward;
        (reward as f64, self.over)
    }

    fn draw(&self, c: &mut Canvas) {
        c.number(0, 0, self.score, 5, 7);
        c.number(26, 0, u64::from(self.sector), 2, 4);
        c.number(40, 0, u64::from(self.enemies_left), 2, 2);
        c.pips(0, 6, self.torpedoes, 4);
        for &x in &BEAM_X {
            c.rect(x, TOP, 1, SHIP_Y + 3 - TOP, 1);
        }
        c.rect(0, SHIP_Y + 4, WIDTH as i32, 1, 1);
        c.pips(WIDTH as i32 - 3 * self.lives as i32, 46, self.lives, 3);
        if let Some(x) = self.sentinel {
            c.sprite(
                x.div_euclid(16),
                SENTINEL_Y,
                SENTINEL_W,
                &[0b0011100, 0b1111111],
                7,
            );
        }
        for s in &self.saucers {
            c.sprite(s.x - 2, s.y / 16, 5, &[0b01110, 0b11111], 2);
        }
        for b in &self.blockers {
            c.rect(b.x - 1, b.y / 16, 3, 3, 6);
        }
        for s in &self.shots {
            c.rect(s.x, s.y / 16, 1, 2, 5);
        }
        if let Some(l) = self.laser {
            c.rect(l.x, l.y / 16, 1, 2, 4);
        }
        if let Some(t) = self.torpedo {
            c.rect(t.x, t.y / 16, 1, 3, 4);
        }
        if self.explosion > 0 {
            let rows: [u8; 3] = if self.explosion % 8 < 4 {
                [0b10101, 0b01110, 0b10101]
            } else {
                [0b01010, 0b10101, 0b01010]
            };
            c.sprite(self.ship_x - 2, SHIP_Y, 5, &rows, 8);
        } else {
            c.sprite(self.ship_x - 2, SHIP_Y, 5, &[0b00100, 0b01110, 0b11011], 3);
        }
    }

    fn scripted(&self) -> usize {
        let beam = self.ship_beam;
        // Torpedo the Sentinel, leading it by the torpedo's travel time.
        if let Some(sx) = self.sentinel {
            let travel = (SHIP_Y - SENTINEL_Y) / 2;
            let centre = (sx + travel * 8) / 16 + SENTINEL_W / 2;
            if self.torpedoes > 0 && self.torpedo.is_none() && (centre - self.ship_x).abs() <= 1 {
                return 2;
            }
        }
        // Danger on a beam: a shot or blocker coming down it near the ship.
        let danger = |b: usize| {
            self.shots
                .iter()
                .chain(&self.blockers)
                .any(|m| m.beam == b && m.y / 16 > SHIP_Y - 16)
                || self
                    .saucers
                    .iter()
                    .any(|s| s.beam == b && s.y / 16 > SHIP_Y - 6)
        };
        if self.on_beam() && danger(beam) {
            let right = beam < 4 && (beam == 0 || !danger(beam + 1));
            return if right { 3 } else { 4 };
        }
        // Laser a saucer in range on this beam.
        let in_range = self
            .saucers
            .iter()
            .any(|s| s.beam == beam && s.x == BEAM_X[beam] && s.y / 16 >= SHIP_Y - 2 - LASER_RANGE);
        if in_range && self.laser.is_none() {
            return 1;
        }
        // Otherwise go to the nearest (lowest) saucer's beam.
        if let Some(s) = self.saucers.iter().max_by_key(|s| s.y) {
            if s.beam > beam && !danger(beam + 1) {
                return 3;
            }
            if s.beam < beam && !danger(beam - 1) {
                return 4;
            }
        }
        0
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

    fn fresh() -> (BeamRider, ChaCha8Rng) {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut g = BeamRider::new();
        g.reset(&mut rng);
        (g, rng)
    }

    fn saucer_at(beam: usize, y: i32) -> Mover {
        Mover {
            x: BEAM_X[beam],
            y: y * 16,
            beam,
        }
    }

    #[test]
    fn a_lasered_saucer_scores_44_in_sector_1() {
        let (mut g, mut rng) = fresh();
        g.spawn_clock = 1000;
        g.saucers = vec![saucer_at(2, 26)];
        let mut total = 0.0;
        for t in 0..20 {
            total += g.tick(if t == 0 { 1 } else { 0 }, &mut rng).0;
        }
        assert_eq!(total, 44.0);
        assert_eq!(g.enemies_left, 14);
        assert!(g.saucers.is_empty());
    }

    #[test]
    fn the_laser_has_a_short_range_and_blockers_stop_it() {
        let (mut g, mut rng) = fresh();
        g.spawn_clock = 1000;
        g.saucers = vec![saucer_at(2, TOP)];
        g.tick(1, &mut rng);
        for _ in 0..12 {
            g.saucers[0].y = TOP * 16; // hold it out of range
            assert_eq!(g.tick(0, &mut rng).0, 0.0);
        }
        assert!(
            g.laser.is_none(),
            "the lariat fizzles after {LASER_RANGE} px"
        );
        g.sector = 2;
        g.saucers = vec![saucer_at(2, 22)];
        g.blockers = vec![saucer_at(2, 30)];
        g.tick(1, &mut rng);
        assert!(g.laser.is_some());
        for _ in 0..4 {
            g.tick(0, &mut rng);
        }
        assert!(
            g.laser.is_none() && g.saucers.len() == 1,
            "the blocker absorbed it"
        );
    }

    #[test]
    fn clearing_the_sectors_saucers_brings_the_sentinel_then_the_next_sector() {
        let (mut g, mut rng) = fresh();
        g.enemies_left = 1;
        g.spawn_clock = 1000;
        g.saucers = vec![saucer_at(2, 26)];
        g.tick(1, &mut rng);
        for _ in 0..10 {
            g.tick(0, &mut rng);
        }
        assert_eq!(g.enemies_left, 0);
        assert!(g.sentinel.is_some(), "the Sentinel appears");
        assert_eq!(g.sector, 1);
        for _ in 0..200 {
            g.tick(0, &mut rng);
            g.shots.clear();
        }
        assert_eq!(g.sector, 2);
        assert_eq!((g.enemies_left, g.torpedoes, g.lives), (15, 3, 3));
        // Clearing sector 2 pays a bonus life.
        g.enemies_left = 0;
        g.saucers.clear();
        for _ in 0..200 {
            g.tick(0, &mut rng);
            g.shots.clear();
            g.blockers.clear();
        }
        assert_eq!((g.sector, g.lives), (3, 4));
        // Sector 3 saucers are worth 40 + 4 * 3.
        assert_eq!(g.saucer_value(), 52);
    }

    #[test]
    fn a_torpedo_on_the_sentinel_pays_the_bonus_and_torpedoes_are_limited() {
        let (mut g, mut rng) = fresh();
        g.enemies_left = 0;
        g.spawn_clock = 1000;
        let mut total = 0.0;
        let mut fired = 0;
        for _ in 0..400 {
            let a = g.scripted();
            if a == 2 && g.torpedo.is_none() && g.on_beam() {
                fired += 1;
            }
            total += g.tick(a, &mut rng).0;
            g.shots.clear();
            if g.sector == 2 {
                break;
            }
        }
        assert_eq!(total, 500.0, "fired {fired}");
        assert_eq!(g.sector, 2);
        let (mut g, mut rng) = fresh();
        g.spawn_clock = 1000;
        for _ in 0..200 {
            g.tick(2, &mut rng);
        }
        assert_eq!(g.torpedoes, 0);
    }

    #[test]
    fn a_shot_on_the_ship_costs_a_life() {
        let (mut g, mut rng) = fresh();
        g.spawn_clock = 1000;
        g.shots = vec![saucer_at(2, SHIP_Y - 4)];
        for _ in 0..4 {
            g.tick(0, &mut rng);
        }
        assert_eq!(g.lives, 2);
        assert!(g.explosion > 0);
    }
}
