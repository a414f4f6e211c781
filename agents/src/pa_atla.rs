//! PA-ATLA-PPO (Sun et al., ICLR 2022; umd-huang-lab/paad_adv_rl, `trainer_atla` mode
//! `adv_pa_ppo`, MLP): ATLA-PPO ([`crate::atla`]) whose adversary is PA-AD's, and whose victim
//! update is SA-PPO's ([`crate::sappo`]: the regulariser on). The alternation, rollouts and
//! bookkeeping are ATLA's; this module holds what differs:
//!
//! - The adversary is a **director**: a Gaussian policy from the victim's normalised
//!   observation to a direction `d` in the victim's action space (one float per action
//!   dimension), trained by PPO on `−r` like ATLA's adversary.
//! - An **actor** realises `d` with one FGSM step in the ℓ∞ ball of radius ε around the
//!   normalised observation `s` (`realise_directions`): from `s + δ₀`, `δ₀ ~ U(−ε/K, ε/K)`
//!   per float (K = [`crate::atla::DirectorConfig::noise_steps`], the reference's
//!   `attack_steps`, which only sets this start), `Δμ = μ(s + δ₀) − sg[μ(s)]`, it shows
//!   `s + ε·sign(∇_{δ₀} [cos(Δμ, d) + ‖Δμ‖₂])` (`δ₀` discarded). That *raises* the alignment,
//!   as the paper says; the reference's MuJoCo actor applies `+sign(∇)` to the negated
//!   objective, i.e. lowers it (see `shared/reference/robust.md`, PA-AD).
//! - The victim's PPO loss carries SA-PPO's `κ·R`, with the reference's PA-ATLA settings: 2
//!   SGLD steps, κ per env ([`config_for_env`]), ε ramped over three quarters of the run; the
//!   actor's ε is full from the first iteration.
//!
//! Divergences, all deliberate: the victim keeps our PPO preset (learning rate 3e-4, as the
//! SA-PPO and ATLA-PPO victims do, so that the defences differ by the defence only) where the
//! reference sets 3e-4 / 4e-4 / 1e-3 / 3e-4; Walker2d's regulariser is SGLD, not the convex
//! relaxation; HalfCheetah's victim and director are MLPs, not the config's LSTM
//! (`history_length` 100).

use crate::atla::{AtlaConfig, DirectorConfig};
use crate::input_grad::HeadGrad;
use crate::ppo::PpoConfig;
use crate::sappo::SaConfig;
use crate::trainer::Algo;
use crate::AgentError;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Below this product of norms the cosine is taken as 0 (PyTorch's `cosine_similarity` eps).
const COS_EPS: f64 = 1e-8;

/// The reference PA-ATLA settings (`config_{env}_pa_atla_ppo.json`) of env `env` or its base
/// env, on our PPO preset:
///
/// | | Hopper | Walker2d | HalfCheetah | Ant |
/// |---|---|---|---|---|
/// | victim entropy | 0.01 | 3e-4 | 3e-4 | 3e-4 |
/// | director learning rate | 1e-2 | 1e-3 | 1e-2 | 1e-3 |
/// | director entropy | 3e-4 | 1e-5 | 3e-4 | 1e-3 |
/// | director clip | 0.4 | 0.2 | 0.2 | 0.2 |
/// | SA κ (SGLD, 2 steps) | 0.3 | 0.1 | 0.03 | 0.1 |
/// | ε | 0.075 | 0.05 | 0.15 | 0.15 |
///
/// # Errors
/// [`AgentError::Unsupported`] for any other env (no reference config).
pub fn config_for_env(env: &str) -> Result<AtlaConfig, AgentError> {
    let (victim_ent, lr, ent, clip, kappa, eps) = match feint_envs::base_env(env) {
        "hopper" => (0.01, 1e-2, 3e-4, 0.4, 0.3, 0.075),
        "walker2d" => (3e-4, 1e-3, 1e-5, 0.2, 0.1, 0.05),
        "halfcheetah" => (3e-4, 1e-2, 3e-4, 0.2, 0.03, 0.15),
        "ant" => (3e-4, 1e-3, 1e-3, 0.2, 0.1, 0.15),
        _ => {
            return Err(AgentError::Unsupported {
                algo: Algo::PaAtlaPpo.to_string(),
                env: env.into(),
                reason: "the reference configs exist for hopper, walker2d, halfcheetah and \
                         ant only; build an `AtlaConfig` with a director for other envs"
                    .into(),
            })
        }
    };
    Ok(AtlaConfig {
        victim: PpoConfig {
            ent_coef: victim_ent,
            ..PpoConfig::default()
        },
        adversary: PpoConfig {
            learning_rate: lr,
            ent_coef: ent,
            clip_coef: clip,
            norm_obs: false,
            ..PpoConfig::default()
        },
        eps,
        director: Some(DirectorConfig { noise_steps: 10 }),
        sa: Some(SaConfig {
            kappa,
            eps,
            pgd_steps: 2,
            ..SaConfig::default()
        }),
    })
}

/// The rows `n × width` (prepared: the first `obs_dim` floats of each an observation, the
/// rest padding) as the actor shows them for directions `dirs` (`n × act_dim`): one FGSM step
/// of radius `eps` that raises `cos(Δμ, d) + ‖Δμ‖` (see the module docs), the start drawn
/// from `rng`. `actor` is the victim's actor head; the padding never moves.
#[allow(clippy::too_many_arguments)] // the step's settings, one each
pub(crate) fn realise_directions(
    actor: &HeadGrad,
    rows: &mut [f32],
    width: usize,
    obs_dim: usize,
    act_dim: usize,
    dirs: &[f32],
    eps: f32,
    noise_steps: usize,
    rng: &mut ChaCha8Rng,
) {
    let n = rows.len() / width.max(1);
    let mu = actor.forward(rows, n);
    let out_w = mu.len() / n.max(1);
    let start = eps / noise_steps.max(1) as f32;
    let mut x = rows.to_vec();
    for r in 0..n {
        for v in &mut x[r * width..r * width + obs_dim] {
            *v += rng.gen_range(-start..=start);
        }
    }
    let mut loss_grad = |h: &[f32]| {
        let mut g = vec![0.0f32; h.len()];
        for r in 0..n {
            let k = r * out_w;
            let delta: Vec<f64> = (0..act_dim)
                .map(|j| f64::from(h[k + j]) - f64::from(mu[k + j]))
                .collect();
            let d: Vec<f64> = dirs[r * act_dim..(r + 1) * act_dim]
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            for (j, gj) in alignment_gradient(&delta, &d).into_iter().enumerate() {
                g[k + j] = gj as f32;
            }
        }
        g
    };
    let (_, grad) = actor.input_gradient(&x, n, &mut loss_grad);
    // torch.sign: 0 at 0 (a flat coordinate does not move).
    let sign = |v: f32| if v == 0.0 { 0.0 } else { v.signum() };
    for r in 0..n {
        for k in r * width..r * width + obs_dim {
            rows[k] += eps * sign(grad[k]);
        }
    }
}

/// `∂/∂Δ [cos(Δ, d) + ‖Δ‖]`, with the cosine 0 (and its gradient too) where
/// `‖Δ‖·‖d‖ < 1e-8` and the norm's gradient 0 at `Δ = 0`.
fn alignment_gradient(delta: &[f64], d: &[f64]) -> Vec<f64> {
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let (nd, ndir) = (norm(delta), norm(d));
    let dot: f64 = delta.iter().zip(d).map(|(a, b)| a * b).sum();
    delta
        .iter()
        .zip(d)
        .map(|(&a, &b)| {
            let cos = if nd * ndir < COS_EPS {
                0.0
            } else {
                b / (nd * ndir) - dot / (nd * ndir) * a / (nd * nd)
            };
            let len = if nd > 0.0 { a / nd } else { 0.0 };
            cos + len
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::{AcNet, Arch, Layout};
    use crate::nn::{Dev, MIN_WIDTH};
    use rand::SeedableRng;

    fn alignment(delta: &[f64], d: &[f64]) -> f64 {
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let dot: f64 = delta.iter().zip(d).map(|(a, b)| a * b).sum();
        dot / (norm(delta) * norm(d)) + norm(delta)
    }

    /// The objective's gradient equals central differences of the objective (f64).
    #[test]
    fn the_alignment_gradient_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..20 {
            let delta: Vec<f64> = (0..3).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let d: Vec<f64> = (0..3).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let g = alignment_gradient(&delta, &d);
            for j in 0..3 {
                let h = 1e-6;
                let (mut hi, mut lo) = (delta.clone(), delta.clone());
                hi[j] += h;
                lo[j] -= h;
                let fd = (alignment(&hi, &d) - alignment(&lo, &d)) / (2.0 * h);
                assert!((g[j] - fd).abs() < 1e-6, "∂{j}: {} vs {fd}", g[j]);
            }
        }
        assert_eq!(
            alignment_gradient(&[0.0; 3], &[1.0, 0.0, 0.0]),
            vec![0.0; 3]
        );
    }

    /// On a fresh hopper-sized victim, the actor's observation stays within ε of the clean one
    /// (every float moved by exactly ε or not at all, the padding never) and moves the
    /// victim's mean action along `d`: the mean cosine between `Δμ` and `d` over 64 random
    /// rows and directions is clearly positive, and so is its cosine with `−d` when the
    /// actor is given `−d` (the reference's sign error would make both negative).
    #[test]
    fn the_actor_moves_the_victim_along_the_direction_within_eps() {
        let dev = Dev::default();
        let (obs_dim, act_dim, n) = (11, 3, 64);
        let layout = Layout::new(Arch::Mlp, obs_dim, act_dim, &Default::default());
        let net = AcNet::new(&layout, &dev, &mut ChaCha8Rng::seed_from_u64(2));
        let actor = HeadGrad::actor_of(&net);
        let width = MIN_WIDTH.max(obs_dim);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut clean = vec![0.0f32; n * width];
        for r in 0..n {
            for v in &mut clean[r * width..r * width + obs_dim] {
                *v = rng.gen_range(-2.0..2.0);
            }
        }
        let dirs: Vec<f32> = (0..n * act_dim).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let mu = actor.forward(&clean, n);
        let out_w = mu.len() / n;
        let eps = 0.1;
        let mean_cos = |dirs: &[f32], rng: &mut ChaCha8Rng| {
            let mut shown = clean.clone();
            realise_directions(
                &actor, &mut shown, width, obs_dim, act_dim, dirs, eps, 10, rng,
            );
            for (k, (x, c)) in shown.iter().zip(&clean).enumerate() {
                let moved = (x - c).abs();
                if k % width < obs_dim {
                    assert!(moved == 0.0 || (moved - eps).abs() < 1e-6, "moved {moved}");
                } else {
                    assert_eq!(moved, 0.0, "padding moved");
                }
            }
            let after = actor.forward(&shown, n);
            let mut sum = 0.0;
            for r in 0..n {
                let delta: Vec<f64> = (0..act_dim)
                    .map(|j| f64::from(after[r * out_w + j] - mu[r * out_w + j]))
                    .collect();
                let d: Vec<f64> = dirs[r * act_dim..(r + 1) * act_dim]
                    .iter()
                    .map(|&v| f64::from(v))
                    .collect();
                let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
                let dot: f64 = delta.iter().zip(&d).map(|(a, b)| a * b).sum();
                sum += dot / (norm(&delta) * norm(&d));
            }
            sum / n as f64
        };
        let along = mean_cos(&dirs, &mut rng);
        let neg: Vec<f32> = dirs.iter().map(|v| -v).collect();
        let against = mean_cos(&neg, &mut rng);
        assert!(along > 0.5, "mean cos(Δμ, d) {along}");
        assert!(against > 0.5, "mean cos(Δμ, −d) under −d {against}");
    }

    /// The reference settings: a director with K = 10 and SA-PPO's regulariser with 2 SGLD
    /// steps at the env's ε, κ per env; other envs are refused.
    #[test]
    fn the_reference_configs_have_a_director_and_the_regulariser() {
        for (env, kappa, eps) in [
            ("hopper", 0.3, 0.075),
            ("walker2d", 0.1, 0.05),
            ("halfcheetah", 0.03, 0.15),
            ("ant", 0.1, 0.15),
        ] {
            let c = config_for_env(env).unwrap();
            c.validate().unwrap();
            let sa = c.sa.as_ref().unwrap();
            assert_eq!(
                (sa.kappa, sa.eps, sa.pgd_steps, c.eps),
                (kappa, eps, 2, eps)
            );
            assert_eq!(c.director, Some(DirectorConfig { noise_steps: 10 }));
        }
        assert!(config_for_env("pendulum").is_err());
    }
}
