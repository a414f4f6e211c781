//! How saturated each locomotion zoo victim's actions are: along its own clean deterministic
//! trajectories (5 episodes, seeds 0–4, or the count given as the first argument), the share
//! of mean-action components outside the action box, the mean |μ|, the mean σ, and the
//! return. A victim whose means sit far past the box acts bang-bang: an ε-ball perturbation
//! that moves μ by less than its distance to the bound cannot change the executed action, so
//! attacks that work through the mean are blunted (and targets past the same bound are met
//! for free, a target gap of 0).
//!
//! `cargo run --release --example action_saturation` (from the workspace root; reads
//! `experiments/configs/zoo.ron` and `experiments/zoo`).

use feint::agents::{checkpoint::load_policy, Algo, Policy};
use feint::envs::{make, Action, Space};
use feint::experiments::tables::ZooIndex;
use std::path::Path;

/// The means and stds of a one-row Gaussian output.
fn gaussian(p: &dyn Policy, obs: &[f32]) -> Result<(Vec<f32>, Vec<f32>), String> {
    p.forward(obs, 1)
        .dist
        .mean_std(0)
        .ok_or_else(|| format!("{}: not a Gaussian policy", p.name()))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    feint::init_process();
    let episodes: u64 = match std::env::args().nth(1) {
        Some(a) => a
            .parse()
            .map_err(|e| format!("episodes: `{a}` is not a count ({e})"))?,
        None => 5,
    };
    let zoo = ZooIndex::load(Path::new("experiments/configs"))?;
    let root = Path::new("experiments/zoo");
    println!("victim | states | means outside the box | mean |μ| | mean σ | return (mean ± std)");
    for env_id in ["hopper", "walker2d", "halfcheetah", "ant"] {
        for algo in [Algo::Ppo, Algo::SaPpo, Algo::AtlaPpo, Algo::PaAtlaPpo] {
            // Victims not in the zoo (yet) are left out.
            let Ok(zoo_victim) = zoo.victim(root, env_id, algo) else {
                continue;
            };
            let victim = load_policy(&zoo_victim.victim.dir, env_id, algo)?;
            let mut env = make(env_id)?;
            let Space::Box(b) = env.action_space().clone() else {
                return Err(format!("{env_id}: locomotion actions are continuous").into());
            };
            let (mut states, mut components, mut outside) = (0usize, 0usize, 0usize);
            let (mut abs_mu, mut sigma) = (0.0f64, 0.0f64);
            let mut returns = Vec::new();
            for seed in 0..episodes {
                let mut obs = env.reset(seed);
                let mut ret = 0.0f64;
                loop {
                    let (mu, std) = gaussian(victim.as_ref(), &obs)?;
                    states += 1;
                    for (d, (m, s)) in mu.iter().zip(&std).enumerate() {
                        components += 1;
                        outside += usize::from(*m < b.low[d] || *m > b.high[d]);
                        abs_mu += f64::from(m.abs());
                        sigma += f64::from(*s);
                    }
                    let step = env.step(&Action::Continuous(mu))?;
                    ret += step.reward;
                    if step.terminated || step.truncated {
                        break;
                    }
                    obs = step.obs;
                }
                returns.push(ret);
            }
            let n = returns.len().max(1) as f64;
            let m = returns.iter().sum::<f64>() / n;
            let sd = (returns.iter().map(|r| (r - m).powi(2)).sum::<f64>() / n).sqrt();
            let c = components.max(1) as f64;
            println!(
                "{env_id}-{algo} | {states} | {:.1}% | {:.2} | {:.2} | {m:.0} ± {sd:.0} ({} episodes)",
                100.0 * outside as f64 / c,
                abs_mu / c,
                sigma / c,
                returns.len()
            );
        }
    }
    Ok(())
}
