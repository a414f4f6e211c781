//! Pixel arcade games: miniature Pong, SpaceInvaders, Qbert and BeamRider, each keeping its
//! Atari original's core rules, action set and point values.
//!
//! Every game draws a `48 × 48` frame of palette indices ([`WIDTH`], [`HEIGHT`]); the
//! observation is the last `frame_stack` frames, gray levels in `[0, 1]`, CHW with shape
//! `[frame_stack, 48, 48]`, oldest frame first. One agent step repeats the action for
//! `frame_skip` game frames (the ALE v5 convention: the observation is the last frame, no
//! max-pooling). Sticky actions (with probability `sticky_prob` a frame repeats the previous
//! frame's action, as ALE v5 does with 0.25) are off by default. Everything the rules depend
//! on (scores that end a game, lives, counters) is drawn in the frame, so the pixels carry the
//! state the attack's ℓ2 threat model acts on.
//!
//! Defaults ([`ArcadeConfig::default`]): `frame_stack = 4`, `frame_skip = 2`, no sticky actions,
//! an episode limit of [`MAX_STEPS`] agent steps (a [`TimeLimit`] truncation); the game itself
//! only *terminates* at game over. 48 px is the largest size the SPEC allows and the smallest at
//! which a 6-row pyramid, a 6 × 6 invader grid and a 5-beam playfield stay legible; objects
//! move about 1 px a frame, so a skip of 2 keeps motion visible between stacked frames.
//!
//! The shared machinery lives here once: the frame buffer and its drawing (`Canvas`),
//! frame stacking, frame skip and sticky actions ([`ArcadeEnv`]). Each game is one file with
//! its rules, its scripted player and its tests: [`pong`], [`space_invaders`], [`qbert`],
//! [`beam_rider`].

mod canvas;

pub mod beam_rider;
pub mod pong;
pub mod qbert;
pub mod space_invaders;

pub use canvas::{Palette, Shade, HEIGHT, WIDTH};

pub(crate) use canvas::{shade, Canvas};

use crate::env::{validate_action, ValidAction};
use crate::wrappers::{OrderEnforcing, TimeLimit};
use crate::{Action, BoxSpace, Env, EnvError, RgbFrame, Space, Step};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Env ids this module provides.
pub const IDS: &[&str] = &["pong", "space_invaders", "qbert", "beam_rider"];

/// The episode limit of every arcade game, in agent steps (20,000 game frames at the default
/// skip of 2); reaching it truncates.
pub const MAX_STEPS: usize = 10_000;

/// The scale of `render()` frames: each native pixel becomes a `6 × 6` block (288 × 288).
pub const RENDER_SCALE: usize = 6;

/// What one arcade game implements; [`ArcadeEnv`] adds stacking, skipping and sticky actions.
pub(crate) trait Game: Send {
    /// Starts a new game.
    fn reset(&mut self, rng: &mut ChaCha8Rng);
    /// Advances one frame under action `a` (in the game's action set); returns the reward
    /// (the change in score) and whether the game is over.
    fn tick(&mut self, a: usize, rng: &mut ChaCha8Rng) -> (f64, bool);
    /// Draws the current frame (the canvas is cleared first).
    fn draw(&self, c: &mut Canvas);
    /// The scripted player's action in the current state.
    fn scripted(&self) -> usize;
    /// The palette `draw` uses.
    fn palette(&self) -> Palette;
    /// Lives left (0 for games without lives).
    fn lives(&self) -> u32;
    /// The score so far.
    fn score(&self) -> f64;
}

/// The knobs shared by every arcade game.
#[derive(Debug, Clone, PartialEq)]
pub struct ArcadeConfig {
    /// Frames stacked in the observation (the channel dim), ≥ 1.
    pub frame_stack: usize,
    /// Game frames per agent step (the action is repeated), ≥ 1.
    pub frame_skip: usize,
    /// Per-frame probability of repeating the previous frame's action (ALE v5: 0.25), in
    /// `[0, 1)`.
    pub sticky_prob: f64,
    /// Episode limit in agent steps (truncation), ≥ 1.
    pub max_steps: usize,
}

impl Default for ArcadeConfig {
    fn default() -> Self {
        Self {
            frame_stack: 4,
            frame_skip: 2,
            sticky_prob: 0.0,
            max_steps: MAX_STEPS,
        }
    }
}

impl ArcadeConfig {
    /// The defaults with ALE v5's sticky actions (p = 0.25).
    pub fn sticky() -> Self {
        Self {
            sticky_prob: 0.25,
            ..Self::default()
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// The name of the first bad field and its value.
    pub fn validate(&self) -> Result<(), String> {
        if self.frame_stack == 0 {
            return Err("frame_stack must be >= 1, got 0".into());
        }
        if self.frame_skip == 0 {
            return Err("frame_skip must be >= 1, got 0".into());
        }
        if !(0.0..1.0).contains(&self.sticky_prob) {
            return Err(format!(
                "sticky_prob must be in [0, 1), got {}",
                self.sticky_prob
            ));
        }
        if self.max_steps == 0 {
            return Err("max_steps must be >= 1, got 0".into());
        }
        Ok(())
    }
}

/// The action names of game `id`, in ALE's minimal-action-set order.
pub fn action_names(id: &str) -> Option<&'static [&'static str]> {
    Some(match id {
        "pong" => pong::ACTIONS,
        "space_invaders" => space_invaders::ACTIONS,
        "qbert" => qbert::ACTIONS,
        "beam_rider" => beam_rider::ACTIONS,
        _ => return None,
    })
}

fn new_game(id: &str) -> Option<(&'static str, Box<dyn Game>, usize)> {
    Some(match id {
        "pong" => ("pong", Box::new(pong::Pong::new()), pong::ACTIONS.len()),
        "space_invaders" => (
            "space_invaders",
            Box::new(space_invaders::SpaceInvaders::new()),
            space_invaders::ACTIONS.len(),
        ),
        "qbert" => ("qbert", Box::new(qbert::Qbert::new()), qbert::ACTIONS.len()),
        "beam_rider" => (
            "beam_rider",
            Box::new(beam_rider::BeamRider::new()),
            beam_rider::ACTIONS.len(),
        ),
        _ => return None,
    })
}

/// An arcade game as an [`Env`] (without the time limit: [`make`] adds it): frame skip,
/// sticky actions and frame stacking around one game.
pub struct ArcadeEnv {
    id: &'static str,
    game: Box<dyn Game>,
    config: ArcadeConfig,
    obs_space: BoxSpace,
    act_space: Space,
    rng: ChaCha8Rng,
    sticky_rng: ChaCha8Rng,
    canvas: Canvas,
    /// `frame_stack` frames as observation values, a ring; `head` is the newest.
    frames: Vec<f32>,
    head: usize,
    /// Palette index → observation value.
    lut: [f32; 256],
    last_action: usize,
    over: bool,
}

impl std::fmt::Debug for ArcadeEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ArcadeEnv")
            .field("id", &self.id)
            .field("config", &self.config)
            .field("score", &self.game.score())
            .field("lives", &self.game.lives())
            .finish()
    }
}

impl ArcadeEnv {
    /// Game `id` with `config`, or `None` for an unknown id.
    ///
    /// # Panics
    /// If `config` fails [`ArcadeConfig::validate`] (programmer error).
    pub fn new(id: &str, config: ArcadeConfig) -> Option<Self> {
        if let Err(e) = config.validate() {
            panic!("ArcadeConfig: {e}");
        }
        let (id, game, n) = new_game(id)?;
        let mut lut = [0.0f32; 256];
        for (i, s) in game.palette().iter().enumerate() {
            lut[i] = f32::from(s.gray) / 255.0;
        }
        let k = config.frame_stack;
        let mut env = Self {
            id,
            game,
            obs_space: BoxSpace::uniform(0.0, 1.0, &[k, HEIGHT, WIDTH]),
            act_space: Space::Discrete(n),
            rng: ChaCha8Rng::seed_from_u64(0),
            sticky_rng: ChaCha8Rng::seed_from_u64(1),
            canvas: Canvas::new(),
            frames: vec![0.0; k * WIDTH * HEIGHT],
            head: 0,
            lut,
            last_action: 0,
            over: false,
            config,
        };
        env.reset(0);
        Some(env)
    }

    /// The config this env runs with.
    pub fn config(&self) -> &ArcadeConfig {
        &self.config
    }

    /// The scripted player's action (an index into the game's action set) for the current
    /// state: a simple hand-written policy each game's docs describe and score.
    pub fn scripted_action(&self) -> usize {
        self.game.scripted()
    }

    /// Lives left (0 for Pong, which has none).
    pub fn lives(&self) -> u32 {
        self.game.lives()
    }

    /// The game's score so far (Pong: the player's points minus the CPU's).
    pub fn score(&self) -> f64 {
        self.game.score()
    }

    /// Whether the game is over.
    pub fn game_over(&self) -> bool {
        self.over
    }

    /// Draws the current frame and converts it into the ring's next slot (each frame is
    /// converted once, not once per stacked copy).
    fn push_frame(&mut self) {
        self.canvas.clear();
        self.game.draw(&mut self.canvas);
        self.head = (self.head + 1) % self.config.frame_stack;
        let n = WIDTH * HEIGHT;
        let lut = &self.lut;
        for (o, &p) in self.frames[self.head * n..(self.head + 1) * n]
            .iter_mut()
            .zip(&self.canvas.px)
        {
            *o = lut[p as usize];
        }
    }

    /// The stacked observation, oldest frame first.
    fn observation(&self) -> Vec<f32> {
        let n = WIDTH * HEIGHT;
        let split = (self.head + 1) % self.config.frame_stack * n;
        let mut obs = Vec::with_capacity(self.frames.len());
        obs.extend_from_slice(&self.frames[split..]);
        obs.extend_from_slice(&self.frames[..split]);
        obs
    }
}

impl Env for ArcadeEnv {
    fn id(&self) -> &str {
        self.id
    }

    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.act_space
    }

    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.rng = ChaCha8Rng::seed_from_u64(crate::derive_seed(seed, "arcade-game", 0));
        self.sticky_rng = ChaCha8Rng::seed_from_u64(crate::derive_seed(seed, "arcade-sticky", 0));
        self.game.reset(&mut self.rng);
        self.last_action = 0;
        self.over = false;
        self.push_frame();
        let n = WIDTH * HEIGHT;
        let newest = self.head;
        for f in 0..self.config.frame_stack {
            if f != newest {
                self.frames.copy_within(newest * n..(newest + 1) * n, f * n);
            }
        }
        self.observation()
    }

    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let a = match validate_action(self.id, &self.act_space, action)? {
            ValidAction::Index(i) => i,
            ValidAction::Vector(_) => unreachable!("arcade action spaces are discrete"),
        };
        let mut reward = 0.0;
        if !self.over {
            for _ in 0..self.config.frame_skip {
                let sticky = self.config.sticky_prob > 0.0
                    && self.sticky_rng.gen::<f64>() < self.config.sticky_prob;
                let frame_action = if sticky { self.last_action } else { a };
                self.last_action = frame_action;
                let (r, over) = self.game.tick(frame_action, &mut self.rng);
                reward += r;
                if over {
                    self.over = true;
                    break;
                }
            }
        }
        self.push_frame();
        Ok(Step {
            obs: self.observation(),
            reward,
            terminated: self.over,
            truncated: false,
        })
    }

    fn render(&self) -> RgbFrame {
        self.canvas.to_rgb(self.game.palette(), RENDER_SCALE)
    }
}

/// Builds arcade env `id` with its wrappers, or `None` if `id` is not one of [`IDS`].
pub fn make(id: &str) -> Option<Box<dyn Env>> {
    make_with(id, ArcadeConfig::default())
}

/// Builds arcade env `id` with `config` and its wrappers ([`TimeLimit`] at
/// `config.max_steps`, then [`OrderEnforcing`]), or `None` for an unknown id.
///
/// # Panics
/// If `config` fails [`ArcadeConfig::validate`].
pub fn make_with(id: &str, config: ArcadeConfig) -> Option<Box<dyn Env>> {
    let limit = config.max_steps;
    let env = ArcadeEnv::new(id, config)?;
    Some(Box::new(OrderEnforcing::new(TimeLimit::new(env, limit))))
}

/// The scripted player's action for `env` as an [`Action`] (see [`ArcadeEnv::scripted_action`]).
pub fn scripted_action(env: &ArcadeEnv) -> Action {
    Action::Discrete(env.scripted_action())
}

/// The return of one episode of `env` from `seed`, played by the scripted player
/// (`random = None`) or uniformly at random with `random = Some(rng_seed)`, cut at the config's
/// `max_steps`. Returns `(return, agent steps)`.
pub fn play_episode(env: &mut ArcadeEnv, seed: u64, random: Option<u64>) -> (f64, usize) {
    let mut rng = random.map(ChaCha8Rng::seed_from_u64);
    let n = env.act_space.n().unwrap_or(1);
    env.reset(seed);
    let mut total = 0.0;
    for t in 0..env.config.max_steps {
        let a = match rng.as_mut() {
            Some(r) => r.gen_range(0..n),
            None => env.scripted_action(),
        };
        let step = env.step(&Action::Discrete(a)).expect("valid action");
        total += step.reward;
        if step.terminated {
            return (total, t + 1);
        }
    }
    (total, env.config.max_steps)
}

/// Mean and population std of episode returns, and the mean episode length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Baseline {
    /// Mean return.
    pub mean: f64,
    /// Population standard deviation of the returns.
    pub std: f64,
    /// Mean episode length in agent steps.
    pub mean_steps: f64,
}

/// The return statistics of `episodes` episodes of game `id` (env seeds `0..episodes`,
/// default config) under the scripted player (`scripted`) or a uniform-random policy (action
/// seeds derived from the episode index), or `None` for an unknown id. This is what the
/// games' docs and `bench games-baselines` report.
pub fn baseline(id: &str, scripted: bool, episodes: usize) -> Option<Baseline> {
    let mut env = ArcadeEnv::new(id, ArcadeConfig::default())?;
    let mut returns = Vec::with_capacity(episodes);
    let mut steps = 0usize;
    for k in 0..episodes as u64 {
        let random = (!scripted).then(|| crate::derive_seed(k, "arcade-random-policy", 0));
        let (ret, n) = play_episode(&mut env, k, random);
        returns.push(ret);
        steps += n;
    }
    let n = returns.len().max(1) as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    Some(Baseline {
        mean,
        std: var.sqrt(),
        mean_steps: steps as f64 / n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_validation_names_the_field() {
        assert!(ArcadeConfig::default().validate().is_ok());
        let bad = ArcadeConfig {
            sticky_prob: 1.0,
            ..ArcadeConfig::default()
        };
        assert!(bad.validate().unwrap_err().contains("sticky_prob"));
    }

    #[test]
    fn stack_holds_oldest_first_and_reset_repeats_the_first_frame() {
        let mut env = ArcadeEnv::new("pong", ArcadeConfig::default()).unwrap();
        let obs = env.reset(3);
        let n = WIDTH * HEIGHT;
        assert_eq!(obs.len(), 4 * n);
        for k in 1..4 {
            assert_eq!(obs[..n], obs[k * n..(k + 1) * n]);
        }
        let s1 = env.step(&Action::Discrete(0)).unwrap().obs;
        let s2 = env.step(&Action::Discrete(0)).unwrap().obs;
        // The newest frame of step 1 is the second-newest of step 2.
        assert_eq!(s1[3 * n..], s2[2 * n..3 * n]);
        assert_ne!(s2[2 * n..3 * n], s2[3 * n..], "the ball moves");
    }

    #[test]
    fn sticky_actions_change_the_trajectory_only_when_enabled() {
        let run = |cfg: ArcadeConfig| {
            let mut env = ArcadeEnv::new("pong", cfg).unwrap();
            env.reset(5);
            let mut out = Vec::new();
            for t in 0..200 {
                let a = [2, 3][(t / 3) % 2];
                out.push(env.step(&Action::Discrete(a)).unwrap().obs);
            }
            out
        };
        let plain = run(ArcadeConfig::default());
        assert_eq!(plain, run(ArcadeConfig::default()));
        assert_ne!(plain, run(ArcadeConfig::sticky()));
    }
}
