//! Pong (Atari *Video Olympics*) in miniature: the agent's right paddle against a CPU paddle.
//!
//! **Rules.** A 2 × 2 ball crosses a court bounded by walls at the top and bottom. The agent
//! moves the right paddle (7 px, 1.5 px a frame), the CPU the left one, tracking the ball's
//! height at a capped 0.75 px a frame. The ball moves 1.25 px a frame horizontally; its
//! vertical speed is set by where it hits the paddle (centre: flat, edges: up to 1.5 px a
//! frame), so steep returns beat the CPU; the CPU's returns wobble by up to ±0.375 px a frame
//! (seeded), so no rally loops forever. A ball past the agent's paddle is −1, past the CPU's
//! +1; after every point the ball is served automatically from the centre toward the agent at
//! a seeded height and angle. The game ends when a side reaches 21 (as in the original), so
//! the return lies in `[−21, 21]`. No lives. Both scores are drawn at the top (CPU left, agent
//! right), so the frame shows how close the game is to its end.
//!
//! **Actions** (ALE's minimal set): `NOOP FIRE RIGHT LEFT RIGHTFIRE LEFTFIRE`; RIGHT moves the
//! paddle up and LEFT down, as in ALE; FIRE does nothing (serves are automatic).
//!
//! **Reward** per step in `{−1, 0, +1}`; return in `[−21, 21]`. **Episode limit**:
//! [`super::MAX_STEPS`] agent steps (truncation); games end well before it.
//!
//! **Baselines** (100 episodes, env seeds 0–99, default config, population std, as printed by
//! `cargo run --release --bin bench -- games-baselines`): uniform random −18.53 ± 1.60 (460 steps a
//! game); the scripted player (predicts where the ball meets its paddle and hits it off the
//! paddle's edge, away from the CPU) +21.00 ± 0.00 (1,269 steps).

use super::{shade, Canvas, Game, Palette, HEIGHT, WIDTH};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Action names, in ALE's minimal-action-set order.
pub const ACTIONS: &[&str] = &["NOOP", "FIRE", "RIGHT", "LEFT", "RIGHTFIRE", "LEFTFIRE"];

/// Sub-pixels per pixel.
const S: i32 = 16;
const TOP: i32 = 8; // first playable row (the wall is row 7)
const BOTTOM: i32 = 46; // the bottom wall row
const PADDLE_H: i32 = 7;
const CPU_X: i32 = 3;
const PLAYER_X: i32 = 43;
const BALL: i32 = 2;
const BALL_VX: i32 = 20;
const MAX_VY: i32 = 24;
const PLAYER_SPEED: i32 = 24;
const CPU_SPEED: i32 = 12;
const WIN: u32 = 21;

const PALETTE: Palette = &[
    shade(0, [144, 72, 17]),     // court
    shade(110, [236, 236, 236]), // walls and centre line
    shade(150, [213, 130, 74]),  // CPU paddle and score
    shade(200, [92, 186, 92]),   // agent paddle and score
    shade(255, [236, 236, 236]), // ball
];

/// The game state; positions in sixteenths of a pixel (top-left corners).
#[derive(Debug, Clone)]
pub(crate) struct Pong {
    pub ball_x: i32,
    pub ball_y: i32,
    pub vx: i32,
    pub vy: i32,
    pub player_y: i32,
    pub cpu_y: i32,
    pub player_points: u32,
    pub cpu_points: u32,
}

impl Pong {
    pub fn new() -> Self {
        Self {
            ball_x: 23 * S,
            ball_y: 26 * S,
            vx: BALL_VX,
            vy: 0,
            player_y: 23 * S,
            cpu_y: 23 * S,
            player_points: 0,
            cpu_points: 0,
        }
    }

    fn serve(&mut self, rng: &mut ChaCha8Rng) {
        self.ball_x = 23 * S;
        self.ball_y = rng.gen_range(14 * S..34 * S);
        self.vx = BALL_VX;
        self.vy = [-16, -8, 8, 16][rng.gen_range(0..4)];
    }

    /// The vertical speed of a ball hitting a paddle whose top is at `paddle_y`.
    fn return_vy(&self, paddle_y: i32) -> i32 {
        let offset = (self.ball_y + BALL * S / 2) - (paddle_y + PADDLE_H * S / 2);
        let half = (PADDLE_H * S + BALL * S) / 2;
        (offset * MAX_VY / half).clamp(-MAX_VY, MAX_VY)
    }

    /// Where (top y, sub-pixels) the ball will be when it reaches the agent's paddle face.
    fn predict_y(&self) -> i32 {
        let (mut x, mut y, mut vy) = (self.ball_x, self.ball_y, self.vy);
        while x < (PLAYER_X - BALL) * S && self.vx > 0 {
            x += self.vx;
            y += vy;
            if y < TOP * S {
                y = 2 * TOP * S - y;
                vy = -vy;
            }
            if y > (BOTTOM - BALL) * S {
                y = 2 * (BOTTOM - BALL) * S - y;
                vy = -vy;
            }
        }
        y
    }
}

impl Game for Pong {
    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        *self = Self::new();
        self.serve(rng);
    }

    fn tick(&mut self, a: usize, rng: &mut ChaCha8Rng) -> (f64, bool) {
        // Paddles.
        let dy = match a {
            2 | 4 => -PLAYER_SPEED,
            3 | 5 => PLAYER_SPEED,
            _ => 0,
        };
        let max_y = (BOTTOM - PADDLE_H) * S;
        self.player_y = (self.player_y + dy).clamp(TOP * S, max_y);
        let target = self.ball_y + BALL * S / 2 - PADDLE_H * S / 2;
        let cpu_dy = (target - self.cpu_y).clamp(-CPU_SPEED, CPU_SPEED);
        self.cpu_y = (self.cpu_y + cpu_dy).clamp(TOP * S, max_y);

        // Ball and walls.
        self.ball_x += self.vx;
        self.ball_y += self.vy;
        if self.ball_y < TOP * S {
            self.ball_y = 2 * TOP * S - self.ball_y;
            self.vy = -self.vy;
        }
        if self.ball_y > (BOTTOM - BALL) * S {
            self.ball_y = 2 * (BOTTOM - BALL) * S - self.ball_y;
            self.vy = -self.vy;
        }

        // Paddles hit (the ball moves less than a paddle's 2 px width a frame: no tunnelling).
        let overlaps = |py: i32, by: i32| by + BALL * S > py && by < py + PADDLE_H * S;
        if self.vx > 0
            && self.ball_x + BALL * S > PLAYER_X * S
            && self.ball_x < (PLAYER_X + 2) * S
            && overlaps(self.player_y, self.ball_y)
        {
            self.vx = -BALL_VX;
            self.ball_x = (PLAYER_X - BALL) * S;
            self.vy = self.return_vy(self.player_y);
        } else if self.vx < 0
            && self.ball_x < (CPU_X + 2) * S
            && self.ball_x + BALL * S > CPU_X * S
            && overlaps(self.cpu_y, self.ball_y)
        {
            self.vx = BALL_VX;
            self.ball_x = (CPU_X + 2) * S;
            // The CPU's aim wobbles, so no rally repeats forever.
            self.vy = (self.return_vy(self.cpu_y) + rng.gen_range(-6..=6)).clamp(-MAX_VY, MAX_VY);
        }

        // Points.
        let mut reward = 0.0;
        if self.ball_x >= WIDTH as i32 * S {
            self.cpu_points += 1;
            reward = -1.0;
            self.serve(rng);
        } else if self.ball_x + BALL * S <= 0 {
            self.player_points += 1;
            reward = 1.0;
            self.serve(rng);
        }
        (reward, self.player_points >= WIN || self.cpu_points >= WIN)
    }

    fn draw(&self, c: &mut Canvas) {
        c.number(8, 1, u64::from(self.cpu_points), 2, 2);
        c.number(33, 1, u64::from(self.player_points), 2, 3);
        c.rect(0, TOP - 1, WIDTH as i32, 1, 1);
        c.rect(0, BOTTOM, WIDTH as i32, (HEIGHT as i32 - BOTTOM).min(1), 1);
        for y in (TOP + 1..BOTTOM).step_by(4) {
            c.rect(23, y, 1, 2, 1);
        }
        c.rect(CPU_X, self.cpu_y / S, 2, PADDLE_H, 2);
        c.rect(PLAYER_X, self.player_y / S, 2, PADDLE_H, 3);
        c.rect(self.ball_x.div_euclid(S), self.ball_y / S, BALL, BALL, 4);
    }

    fn scripted(&self) -> usize {
        let centre = self.player_y + PADDLE_H * S / 2;
        let desired = if self.vx > 0 {
            // Hit the ball off the paddle edge facing away from the CPU paddle.
            let ball_centre = self.predict_y() + BALL * S / 2;
            let cpu_high = self.cpu_y + PADDLE_H * S / 2 < (TOP + BOTTOM) * S / 2;
            let aim = if cpu_high { -3 * S } else { 3 * S };
            ball_centre - aim
        } else {
            (TOP + BOTTOM) * S / 2
        };
        if centre > desired + S {
            2
        } else if centre < desired - S {
            3
        } else {
            0
        }
    }

    fn palette(&self) -> Palette {
        PALETTE
    }

    fn lives(&self) -> u32 {
        0
    }

    fn score(&self) -> f64 {
        f64::from(self.player_points) - f64::from(self.cpu_points)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_ball_past_the_player_paddle_costs_a_point_and_serves_again() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut g = Pong::new();
        g.reset(&mut rng);
        // Paddle at the top, ball heading for the bottom right.
        g.player_y = TOP * S;
        g.ball_x = 40 * S;
        g.ball_y = 40 * S;
        g.vx = BALL_VX;
        g.vy = 0;
        let mut total = 0.0;
        let mut frames = 0;
        while total == 0.0 {
            total += g.tick(0, &mut rng).0;
            frames += 1;
            assert!(frames < 20, "the point ends within 20 frames");
        }
        assert_eq!(total, -1.0);
        assert_eq!((g.cpu_points, g.player_points), (1, 0));
        assert_eq!(g.ball_x, 23 * S, "served from the centre");
        assert!(g.vx > 0, "served toward the agent");
    }

    #[test]
    fn a_paddle_hit_returns_the_ball_with_an_angle_set_by_the_contact_point() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut g = Pong::new();
        g.reset(&mut rng);
        g.player_y = 20 * S;
        g.ball_x = 40 * S;
        g.ball_y = 20 * S; // near the paddle's top edge
        g.vy = 0;
        for _ in 0..4 {
            assert_eq!(g.tick(0, &mut rng).0, 0.0);
        }
        assert!(g.vx < 0, "returned");
        assert!(g.vy < -10, "an edge hit goes steep: vy = {}", g.vy);
    }

    #[test]
    fn a_game_ends_at_21_and_noop_loses_it() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut g = Pong::new();
        g.reset(&mut rng);
        let (mut total, mut frames) = (0.0, 0);
        loop {
            let (r, over) = g.tick(0, &mut rng);
            total += r;
            frames += 1;
            if over {
                break;
            }
        }
        assert_eq!(g.cpu_points, 21);
        assert!(total <= -15.0, "NOOP loses: {total}");
        assert!(frames < 5000, "{frames}");
    }

    #[test]
    fn the_scripted_player_beats_the_cpu() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut g = Pong::new();
        g.reset(&mut rng);
        let mut total = 0.0;
        for _ in 0..40_000 {
            let (r, over) = g.tick(g.scripted(), &mut rng);
            total += r;
            if over {
                break;
            }
        }
        assert!(total >= 15.0, "scripted return {total}");
    }
}
