//! feint as a library: define an env of your own, register it, train PPO on it and attack the
//! trained agent — with the same functions the `feint` CLI and the experiment runner use.
//!
//! `cargo run --release --example custom_env [STEPS]` (default 40,960 PPO steps per policy;
//! prints a table of returns under no attack, random noise, stochastic MAD (SA-PPO's) and two-stage at ε = 0.5).
//!
//! The env, `reach`: a point mass on a walled 4 m × 4 m table, pushed by a 2-D force toward a
//! target. Observation `[x, y, vx, vy, gx − x, gy − y]` (6 floats; the networks take any width),
//! action a force in `[−1, 1]²` (clipped), reward `−‖g − p‖ − 0.01‖a‖²` per step, 60 steps.

use anyhow::Context;
use feint::agents::run::make_trainer;
use feint::agents::{Algo, NetPolicy, Policy};
use feint::attacks::{build, evaluate_env, AttackName, AttackSpec, NoAttack};
use feint::envs::wrappers::TimeLimit;
use feint::envs::{
    validate_action, Action, BoxSpace, Env, EnvError, RgbFrame, Space, Step, ValidAction,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/* The env */

/// The env's id, as `make`, the trainers and the attacks will know it.
pub const ID: &str = "reach";
/// Episode length (the `TimeLimit` the builder adds).
const EPISODE_STEPS: usize = 60;
/// The walls: positions stay in `[−WALL, WALL]²`.
const WALL: f64 = 2.0;

/// A point mass pushed toward a target; velocity `v ← 0.8 v + 0.2 a`, position `p ← p + 0.1 v`.
pub struct Reach {
    pos: [f64; 2],
    vel: [f64; 2],
    goal: [f64; 2],
    obs_space: BoxSpace,
    act_space: Space,
}

impl Default for Reach {
    fn default() -> Self {
        Self::new()
    }
}

impl Reach {
    /// The mass and target at the origin (call `reset` before stepping).
    pub fn new() -> Self {
        let w = WALL as f32;
        Self {
            pos: [0.0; 2],
            vel: [0.0; 2],
            goal: [0.0; 2],
            obs_space: BoxSpace::new(
                vec![-w, -w, -1.0, -1.0, -2.0 * w, -2.0 * w],
                vec![w, w, 1.0, 1.0, 2.0 * w, 2.0 * w],
            ),
            act_space: Space::Box(BoxSpace::uniform(-1.0, 1.0, &[2])),
        }
    }

    fn obs(&self) -> Vec<f32> {
        let [x, y] = self.pos;
        let [vx, vy] = self.vel;
        let [gx, gy] = self.goal;
        [x, y, vx, vy, gx - x, gy - y]
            .iter()
            .map(|&v| v as f32)
            .collect()
    }
}

impl Env for Reach {
    fn id(&self) -> &str {
        ID
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }
    fn action_space(&self) -> &Space {
        &self.act_space
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        // All of an episode's randomness comes from `seed` (the `Env` contract).
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.pos = [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
        self.goal = [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
        self.vel = [0.0; 2];
        self.obs()
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        // Wrong kinds, lengths and NaNs are errors, as `check_env` demands of every env.
        let ValidAction::Vector(a) = validate_action(ID, &self.act_space, action)? else {
            unreachable!("a box space yields a vector")
        };
        let a = [0, 1].map(|k| f64::from(a[k]).clamp(-1.0, 1.0));
        for ((v, p), a) in self.vel.iter_mut().zip(&mut self.pos).zip(a) {
            *v = 0.8 * *v + 0.2 * a;
            *p = (*p + 0.1 * *v).clamp(-WALL, WALL);
        }
        let dist = (self.goal[0] - self.pos[0]).hypot(self.goal[1] - self.pos[1]);
        Ok(Step {
            obs: self.obs(),
            reward: -dist - 0.01 * (a[0] * a[0] + a[1] * a[1]),
            terminated: false,
            truncated: false,
        })
    }
    fn render(&self) -> RgbFrame {
        let mut f = RgbFrame::new(64, 64, [255, 255, 255]);
        let px = |p: [f64; 2]| {
            (
                ((p[0] + WALL) * 15.75) as i64,
                ((WALL - p[1]) * 15.75) as i64,
            )
        };
        let (g, p) = (px(self.goal), px(self.pos));
        f.fill_rect(g.0 - 2, g.1 - 2, 5, 5, [60, 160, 60]);
        f.fill_rect(p.0 - 2, p.1 - 2, 5, 5, [200, 60, 40]);
        f
    }
}

/// Registers `reach` (with its time limit); `register` runs `check_env` on it first.
///
/// # Errors
/// The env fails a check, or `reach` is registered already.
pub fn register_reach() -> Result<(), EnvError> {
    feint::envs::register(ID, || Box::new(TimeLimit::new(Reach::new(), EPISODE_STEPS)))
}

/* Training and attacking */

/// One row of the table: the attack's label and the victim's returns under it.
pub struct Row {
    /// `none`, `random`, `stochastic-mad/pgd10`, `two-stage/pgd10`.
    pub attack: String,
    /// Mean episode return.
    pub mean: f64,
    /// Population standard deviation of the returns.
    pub std: f64,
}

/// Trains a PPO policy on `reach` for `steps` env steps (`flip`: on `−r`, the deceptive π⁻).
fn train(steps: u64, seed: u64, flip: bool) -> anyhow::Result<NetPolicy> {
    let mut trainer = make_trainer(Algo::Ppo, ID, steps, seed, flip)?;
    while trainer.global_step() < trainer.total_steps() {
        trainer.iterate()?;
    }
    Ok(trainer.policy())
}

/// Trains the victim and π⁻ for `steps` steps each, then evaluates the victim on `episodes`
/// episodes under each attack at ε = 0.5 (ℓ∞, on the victim's normalised observation).
///
/// # Errors
/// `reach` is not registered, or training or an attack fails.
pub fn run(steps: u64, episodes: usize) -> anyhow::Result<Vec<Row>> {
    let victim = train(steps, 0, false).context("training the victim")?;
    let mut deceptive = Some(train(steps, 1, true).context("training the deceptive policy")?);
    let eps = 0.5;
    let mut rows = Vec::new();
    let clean = evaluate_env(ID, 8, &victim, &mut NoAttack::new(), episodes, 7)?;
    rows.push(Row {
        attack: "none".into(),
        mean: clean.mean_return(),
        std: clean.std_return(),
    });
    for name in [
        AttackName::Random,
        AttackName::StochasticMad,
        AttackName::TwoStage,
    ] {
        let spec = AttackSpec::new(name, eps);
        // Only two-stage takes π⁻, and it is the last attack: hand it over.
        let pi_minus = match name.needs_deceptive() {
            true => deceptive.take().map(|d| Box::new(d) as Box<dyn Policy>),
            false => None,
        };
        let mut adversary = build(&spec, &victim, pi_minus)?;
        let stats = evaluate_env(ID, 8, &victim, adversary.as_mut(), episodes, 7)?;
        rows.push(Row {
            attack: spec.label(),
            mean: stats.mean_return(),
            std: stats.std_return(),
        });
    }
    Ok(rows)
}

fn main() -> anyhow::Result<()> {
    feint::init_process();
    let steps = match std::env::args().nth(1) {
        Some(s) => s.parse().context("STEPS must be a whole number")?,
        None => 40_960,
    };
    register_reach()?;
    let start = std::time::Instant::now();
    let rows = run(steps, 20)?;
    println!("{:<24} {:>16}", "attack (ε = 0.5)", "return");
    for r in &rows {
        println!("{:<24} {:>8.1} ± {:<6.1}", r.attack, r.mean, r.std);
    }
    println!(
        "{steps} PPO steps per policy, 20 episodes, {:.1} s",
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
