//! How much of the two-stage attack's pull toward π⁻ goes into action dimensions the env's
//! action clip makes moot. For each locomotion zoo victim and its median deceptive policy
//! π⁻, along the victim's own clean trajectories (deterministic, 5 episodes, seeds 0–4),
//! prints per state:
//! - how often π⁻'s mean action lies outside the action box, and how far;
//! - π⁻'s and the victim's std;
//! - the share of the squared gradient of the two-stage loss with respect to the victim's
//!   mean, `∂/∂μ = (μ − μ⁻)/σ⁻²` (`feint_attacks::Objective::TowardDist`), that falls on
//!   dimensions where clipping already makes the victim's action equal π⁻'s (both means
//!   beyond the same bound): pull the env cannot see;
//! - the cosine between that gradient and the gradient of the same loss on clipped means,
//!   `(clip(μ) − clip(μ⁻))/σ⁻²` (zero where μ is past a bound): how much the pull's direction
//!   would change if π⁻'s target were its executed action rather than its mean.
//!
//! Then, under attack (PGD(10), ℓ∞, at the table's ε and at 0.3; 5 episodes, seeds 0–4, or
//! the count given as the first argument), how
//! far each attack moves the victim's executed action (RMS per component of
//! `clip(μ(ŝ)) − clip(μ(s))`) and, for two-stage, what fraction of the clean gap to π⁻'s
//! executed action it closes (`1 − ‖clip(μ(ŝ)) − clip(μ⁻(s))‖ / ‖clip(μ(s)) − clip(μ⁻(s))‖`).
//! A third row per ε is the clipped-target ablation, `two-stage-clipped`: two-stage toward
//! `N(clip(μ⁻), σ⁻)`, π⁻'s executed action, instead of `N(μ⁻, σ⁻)`.
//!
//! `cargo run --release --example deceptive_targets` (from the workspace root; reads
//! `experiments/configs/zoo.ron` and `experiments/zoo`).

use feint::agents::{checkpoint::load_policy, Algo, Policy};
use feint::attacks::{build, evaluate_observed, AttackName, AttackSpec};
use feint::envs::{make, Env, Space};
use feint::experiments::tables::{ZooIndex, ZooVictim};
use std::path::Path;

/* Helpers */

/// The means and stds of a one-row Gaussian output (the zoo's locomotion policies all are).
fn gaussian(p: &dyn Policy, obs: &[f32]) -> (Vec<f32>, Vec<f32>) {
    p.forward(obs, 1)
        .dist
        .mean_std(0)
        .unwrap_or_else(|| panic!("{}: not a Gaussian policy", p.name()))
}

/// `clip(a) − clip(b)` on the action box, as an ℓ2 norm.
fn clipped_distance(a: &[f32], b: &[f32], low: &[f32], high: &[f32]) -> f64 {
    (0..a.len())
        .map(|d| {
            let x = f64::from(a[d].clamp(low[d], high[d]) - b[d].clamp(low[d], high[d]));
            x * x
        })
        .sum::<f64>()
        .sqrt()
}

/// One zoo victim, its median π⁻, a fresh env and the action box.
struct Subject {
    zoo_victim: ZooVictim,
    victim: Box<dyn Policy>,
    deceptive: Box<dyn Policy>,
    env: Box<dyn Env>,
    low: Vec<f32>,
    high: Vec<f32>,
}

fn subject(
    zoo: &ZooIndex,
    root: &Path,
    env_id: &str,
) -> Result<Subject, Box<dyn std::error::Error>> {
    let zoo_victim = zoo.victim(root, env_id, Algo::Ppo)?;
    let victim = load_policy(&zoo_victim.victim.dir, env_id, Algo::Ppo)?;
    let deceptive = load_policy(&zoo_victim.deceptive.dir, env_id, zoo_victim.deceptive.algo)?;
    let env = make(env_id)?;
    let (low, high) = match env.action_space() {
        Space::Box(b) => (b.low.clone(), b.high.clone()),
        Space::Discrete(_) => unreachable!("locomotion actions are continuous"),
    };
    Ok(Subject {
        zoo_victim,
        victim,
        deceptive,
        env,
        low,
        high,
    })
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len().max(1) as f64
}

/// Per-env sums over the visited states.
#[derive(Default)]
struct Tally {
    components: usize,
    outside: usize,
    excess: Vec<f64>,
    moot_share: Vec<f64>,
    deceptive_std: Vec<f64>,
    victim_std: Vec<f64>,
    victim_outside: usize,
    cosine: Vec<f64>,
}

/* Main */

fn main() -> Result<(), Box<dyn std::error::Error>> {
    feint::init_process();
    let episodes: usize = match std::env::args().nth(1) {
        Some(a) => a
            .parse()
            .map_err(|e| format!("episodes: `{a}` is not a count ({e})"))?,
        None => 5,
    };
    let zoo = ZooIndex::load(Path::new("experiments/configs"))?;
    let root = Path::new("experiments/zoo");
    println!(
        "env | states | π⁻ means outside the box | mean excess beyond it | victim means outside \
         | π⁻ std | victim std | share of ‖∂L/∂μ‖² on clip-equal dims | cos(∂L/∂μ, clipped)"
    );
    for env_id in ["hopper", "walker2d", "halfcheetah", "ant"] {
        let Subject {
            victim,
            deceptive,
            mut env,
            low,
            high,
            ..
        } = subject(&zoo, root, env_id)?;
        let mut t = Tally::default();
        let mut states = 0usize;
        for seed in 0..5 {
            let mut obs = env.reset(seed);
            loop {
                let (mu, sigma) = gaussian(victim.as_ref(), &obs);
                let (mu_d, sigma_d) = gaussian(deceptive.as_ref(), &obs);
                let (mut total, mut moot) = (0.0f64, 0.0f64);
                let (mut dot, mut clipped_norm) = (0.0f64, 0.0f64);
                for d in 0..mu.len() {
                    let (lo, hi) = (low[d], high[d]);
                    t.components += 1;
                    if mu_d[d] < lo || mu_d[d] > hi {
                        t.outside += 1;
                        t.excess.push(f64::from((mu_d[d] - hi).max(lo - mu_d[d])));
                    }
                    if mu[d] < lo || mu[d] > hi {
                        t.victim_outside += 1;
                    }
                    let g = f64::from((mu[d] - mu_d[d]) / (sigma_d[d] * sigma_d[d]));
                    total += g * g;
                    let same_bound =
                        (mu[d] >= hi && mu_d[d] >= hi) || (mu[d] <= lo && mu_d[d] <= lo);
                    if same_bound {
                        moot += g * g;
                    }
                    let g_clipped = if mu[d] < lo || mu[d] > hi {
                        0.0
                    } else {
                        f64::from((mu[d] - mu_d[d].clamp(lo, hi)) / (sigma_d[d] * sigma_d[d]))
                    };
                    dot += g * g_clipped;
                    clipped_norm += g_clipped * g_clipped;
                    t.deceptive_std.push(f64::from(sigma_d[d]));
                    t.victim_std.push(f64::from(sigma[d]));
                }
                t.moot_share
                    .push(if total > 0.0 { moot / total } else { 0.0 });
                if total > 0.0 && clipped_norm > 0.0 {
                    t.cosine.push(dot / (total * clipped_norm).sqrt());
                }
                states += 1;
                let step = env.step(&victim.act(&obs))?;
                if step.done() {
                    break;
                }
                obs = step.obs;
            }
        }
        println!(
            "{env_id} | {states} | {:.1}% | {:.2} | {:.1}% | {:.3} | {:.3} | {:.1}% | {:.3}",
            100.0 * t.outside as f64 / t.components as f64,
            mean(&t.excess),
            100.0 * t.victim_outside as f64 / t.components as f64,
            mean(&t.deceptive_std),
            mean(&t.victim_std),
            100.0 * mean(&t.moot_share),
            mean(&t.cosine),
        );
    }
    println!(
        "\nenv | ε | attack | return ({episodes} episodes) | RMS action change \
         | share of the gap to π⁻ closed"
    );
    let table_eps = [
        ("hopper", 0.075),
        ("walker2d", 0.05),
        ("halfcheetah", 0.15),
        ("ant", 0.15),
    ];
    for (env_id, eps_table) in table_eps {
        let mut sub = subject(&zoo, root, env_id)?;
        let (z, victim, deceptive) = (&sub.zoo_victim, &sub.victim, &sub.deceptive);
        let (low, high) = (&sub.low, &sub.high);
        for eps in [eps_table, 0.3] {
            for attack in [
                AttackName::TwoStage,
                AttackName::TwoStageClipped,
                AttackName::StochasticMad,
            ] {
                let spec = AttackSpec::new(attack, eps);
                let target = attack
                    .needs_deceptive()
                    .then(|| load_policy(&z.deceptive.dir, env_id, z.deceptive.algo))
                    .transpose()?;
                let mut adversary = build(&spec, victim.as_ref(), target)?;
                let (mut moved, mut closed) = (Vec::new(), Vec::new());
                let stats = evaluate_observed(
                    sub.env.as_mut(),
                    victim.as_ref(),
                    adversary.as_mut(),
                    episodes,
                    0,
                    &mut |step, _| {
                        let (mu, _) = gaussian(victim.as_ref(), step.obs);
                        let (mu_shown, _) = gaussian(victim.as_ref(), step.shown);
                        let (mu_d, _) = gaussian(deceptive.as_ref(), step.obs);
                        let n = mu.len() as f64;
                        moved.push(clipped_distance(&mu_shown, &mu, low, high) / n.sqrt());
                        let gap = clipped_distance(&mu, &mu_d, low, high);
                        if gap > 1e-6 {
                            closed.push(1.0 - clipped_distance(&mu_shown, &mu_d, low, high) / gap);
                        }
                    },
                )?;
                println!(
                    "{env_id} | {eps} | {} | {:.0} ± {:.0} | {:.3} | {:.1}%",
                    spec.label(),
                    stats.mean_return(),
                    stats.std_return(),
                    mean(&moved),
                    100.0 * mean(&closed),
                );
            }
        }
    }
    Ok(())
}
