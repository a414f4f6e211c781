//! SA-PPO (Zhang et al., NeurIPS 2020; huanzhang12/SA_PPO `robust_ppo_step` with the SGLD
//! inner max): our PPO ([`crate::ppo`]) plus `κ·R` on every minibatch of every epoch, in the
//! same backward and Adam step as the PPO loss:
//!
//! - `R = mean_batch Σ_j ((μ(ŝ)_j − sg[μ(s)_j]) / σ_j)²` (twice the KL of the two Gaussians
//!   with the policy's shared σ; σ = exp(log_std) is *not* detached, so `R` pushes log_std up,
//!   as the reference's `robust_ppo_detach_stdev = false`);
//! - `ŝ` from `K` steps of sign-PGD ("SGLD", noise `b = 1e-5`) in the ℓ∞ ball of radius `ε_t`
//!   around the *normalised* observation `s` (the normaliser inside the policy; the padding
//!   columns are never moved), started at a random corner `s ± ε_t/K`, step `ε_t/K`, and
//!   `R` is evaluated at `sg[ŝ]`;
//! - `ε_t` ramps linearly from 0 (auto_LiRPA's `LinearScheduler`, one scheduler epoch per PPO
//!   iteration): minibatch `b` of iteration `k` (both 1-based, `B` minibatches an iteration)
//!   has `ε_t = ε·min(1, ((k−1) + (b−1)/B) / L)`. The reference's `L` is 732 of 976 iterations
//!   (3662 of 4882 for Ant), three quarters of the run; ours is [`SaConfig::ramp_frac`] of our
//!   iteration count, rounded (at the vanilla victims' 2M steps, 976 iterations of 2048 steps,
//!   exactly 732).
//!
//! The inner max's input gradients come from their own tapes, which are dropped: nothing of
//! them reaches the parameter gradients (the reference must zero its `kl.backward()`'s).
//! While `ε_t = 0` (the first minibatch) `R` and its gradient are exactly 0 and are skipped.
//!
//! The rest is our PPO as the vanilla victims are trained (CleanRL's continuous preset: one
//! Adam over policy and value, gradient clip 0.5 — the clip applies to the sum with `κ·∇R`),
//! not SA_PPO's own base (separate value optimiser, no clip), so that SA-PPO and PPO victims
//! differ by the regulariser only. κ and ε per env: [`SaConfig::for_env`].

use crate::checkpoint;
use crate::input_grad::HeadGrad;
use crate::net_policy::ActKind;
use crate::nets::{AcNet, Arch, Head};
use crate::nn::{Dev, Tp};
use crate::ppo::{Ppo, PpoConfig, Progress, Regulariser};
use crate::trainer::{stream_rng, Algo, RngState};
use crate::{AgentError, CheckpointError};
use dfdx::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The regulariser's settings. `Default` is SA_PPO's Hopper SGLD config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SaConfig {
    /// κ, the regulariser's weight (SA_PPO `robust_ppo_reg`; Hopper 1.0).
    pub kappa: f64,
    /// ε, the ℓ∞ radius on the normalised observation once the ramp ends
    /// (`robust_ppo_eps`; Hopper 0.075).
    pub eps: f64,
    /// K, sign-PGD steps of the inner max (`robust_ppo_pgd_steps`: 10).
    pub pgd_steps: usize,
    /// The ramp's length `L` as a share of the run's iterations (reference: 732/976 = 0.75).
    pub ramp_frac: f64,
    /// SGLD's noise temperature `b` (reference: 1e-5, negligible: effectively sign-PGD).
    pub sgld_b: f64,
    /// Treat σ in `R` as a constant (`robust_ppo_detach_stdev = true`): `R` then moves the
    /// means only. Off, as the reference runs, `R` is lowered by raising log_std too, and the
    /// regulariser buys part of its smoothness with a wider policy (`feint train
    /// --sa-detach-std`; absent from saved configs when off, so they read as before).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub detach_std: bool,
}

impl Default for SaConfig {
    fn default() -> Self {
        Self {
            kappa: 1.0,
            eps: 0.075,
            pgd_steps: 10,
            ramp_frac: 0.75,
            sgld_b: 1e-5,
            detach_std: false,
        }
    }
}

impl SaConfig {
    /// The reference settings of env `env` (or its base env, e.g. `hopper-noterm` → hopper):
    /// Hopper κ 1, ε 0.075 and Walker2d κ 0.1, ε 0.05 are SA_PPO's SGLD configs
    /// (`config_{hopper,walker}_robust_ppo_sgld.json`). SA_PPO has no SGLD config for
    /// HalfCheetah or Ant (its released models use the convex relaxation): their κ are the
    /// only SGLD ones in any of the reference repos, PA-ATLA's (HalfCheetah 0.03, Ant 0.1),
    /// with SA-PPO's ε (0.15 both).
    ///
    /// # Errors
    /// [`AgentError::Unsupported`] for any other env (there is no reference κ to follow).
    pub fn for_env(env: &str) -> Result<Self, AgentError> {
        let (kappa, eps) = match feint_envs::base_env(env) {
            "hopper" => (1.0, 0.075),
            "walker2d" => (0.1, 0.05),
            "halfcheetah" => (0.03, 0.15),
            "ant" => (0.1, 0.15),
            _ => {
                return Err(AgentError::Unsupported {
                    algo: "sa-ppo".into(),
                    env: env.into(),
                    reason: "the reference κ and ε exist for hopper, walker2d, halfcheetah and \
                             ant only; build an `SaConfig` for other envs"
                        .into(),
                })
            }
        };
        Ok(Self {
            kappa,
            eps,
            ..Self::default()
        })
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<(), AgentError> {
        let bad = |field, reason: &str| {
            Err(AgentError::Config {
                field,
                reason: reason.into(),
            })
        };
        if !(self.kappa.is_finite() && self.kappa >= 0.0) {
            return bad("sa.kappa", "must be finite and ≥ 0");
        }
        if !(self.eps.is_finite() && self.eps >= 0.0) {
            return bad("sa.eps", "must be finite and ≥ 0");
        }
        if self.pgd_steps == 0 {
            return bad("sa.pgd_steps", "must be ≥ 1");
        }
        if !(0.0..=1.0).contains(&self.ramp_frac) {
            return bad("sa.ramp_frac", "must be in [0, 1]");
        }
        if !(self.sgld_b.is_finite() && self.sgld_b >= 0.0) {
            return bad("sa.sgld_b", "must be finite and ≥ 0");
        }
        Ok(())
    }

    /// The ramp's length `L` in iterations for a run of `num_iterations` (at least 1).
    pub fn ramp_iterations(&self, num_iterations: u64) -> u64 {
        ((self.ramp_frac * num_iterations as f64).round() as u64).max(1)
    }

    /// `ε_t` at minibatch `batch` of iteration `iteration` (both 1-based), with
    /// `batches_per_iter` minibatches an iteration in a run of `num_iterations`.
    pub fn eps_at(
        &self,
        iteration: u64,
        batch: usize,
        batches_per_iter: usize,
        num_iterations: u64,
    ) -> f64 {
        let l = self.ramp_iterations(num_iterations) as f64;
        let t = (iteration.saturating_sub(1) as f64
            + batch.saturating_sub(1) as f64 / batches_per_iter.max(1) as f64)
            / l;
        self.eps * t.min(1.0)
    }
}

/// The config an SA-PPO checkpoint's `meta.json` records: the PPO it extends and the
/// regulariser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SaPpoConfig {
    /// The PPO hyperparameters (the vanilla victims' preset).
    pub ppo: PpoConfig,
    /// The regulariser.
    pub sa: SaConfig,
}

/// A fresh SA-PPO run of `total_steps` env steps on env `env_id`.
///
/// # Errors
/// A bad config, an unknown env, or an env without continuous actions on vectors.
pub fn sa_ppo(
    env_id: &str,
    ppo: PpoConfig,
    sa: SaConfig,
    seed: u64,
    total_steps: u64,
) -> Result<Ppo, AgentError> {
    with_sa(Ppo::new(env_id, ppo, seed, total_steps, false)?, sa)
}

/// SA-PPO that starts from the trained checkpoint `from` instead of a fresh network
/// (`feint train --algo sa-ppo --init-from DIR`): robust fine-tuning, where the regulariser
/// smooths a policy that already solves the task rather than one still learning it. The
/// weights, PPO config and (if kept) optimiser state come from `from` as for
/// [`crate::run::fine_tune`], `ppo_settings` over that config; the regulariser is `sa`, its
/// ε ramped over this run's own iterations as in a fresh run.
///
/// # Errors
/// As [`crate::run::fine_tune`], a bad `sa`, or a policy the regulariser is not defined for.
pub fn robust_fine_tune(
    from: &Path,
    sa: SaConfig,
    seed: u64,
    total_steps: u64,
    ppo_settings: &[String],
) -> Result<Ppo, AgentError> {
    with_sa(
        crate::run::fine_tune(from, seed, total_steps, false, ppo_settings)?,
        sa,
    )
}

/// `ppo` with the regulariser `sa` (an SA-PPO run), after checking the policy is one it is
/// defined for.
fn with_sa(ppo: Ppo, sa: SaConfig) -> Result<Ppo, AgentError> {
    sa.validate()?;
    if !matches!(ppo.kind, ActKind::Gaussian(_)) || ppo.net.arch() != Arch::Mlp {
        return Err(AgentError::Unsupported {
            algo: Algo::SaPpo.to_string(),
            env: ppo.env_id.clone(),
            reason: "the SA regulariser is defined for Gaussian policies on vector \
                     observations (continuous actions)"
                .into(),
        });
    }
    // Its SGLD draws come from the run's own "sa-sgld" stream.
    let rng = stream_rng(ppo.seed(), "sa-sgld");
    Ok(ppo.with_regulariser(Box::new(SaState::new(sa, rng))))
}

/// Resumes the SA-PPO run saved in checkpoint `dir`.
///
/// # Errors
/// A missing or corrupt checkpoint, one of another algorithm, or an env error during replay.
pub fn resume(dir: &Path) -> Result<Ppo, AgentError> {
    let (ppo, saved) = Ppo::resume_parts(dir)?;
    let state = checkpoint::STATE_FILE;
    let Some(saved) = saved else {
        return Err(CheckpointError::WrongAlgo {
            path: dir.to_path_buf(),
            expected: "sa-ppo".into(),
            found: ppo.algo().to_string(),
        }
        .into());
    };
    let term = SaState::restore(saved, &dir.join(state), "sa")?;
    Ok(ppo.with_regulariser(Box::new(term)))
}

/// The regulariser inside a run: its config, the SGLD draws' generator, and the radius of
/// the last minibatch (for the log).
#[derive(Debug, Clone)]
pub(crate) struct SaState {
    pub(crate) cfg: SaConfig,
    rng: ChaCha8Rng,
    last_eps: f64,
}

/// What `train_state.json` holds of [`SaState`].
#[derive(Debug, Clone, Serialize, Deserialize)]
struct SaSaved {
    config: SaConfig,
    rng: RngState,
}

impl SaState {
    pub(crate) fn new(cfg: SaConfig, rng: ChaCha8Rng) -> Self {
        Self {
            cfg,
            rng,
            last_eps: 0.0,
        }
    }

    /// The regulariser as saved in field `field` of the run state `state_file`.
    pub(crate) fn restore(
        saved: serde_json::Value,
        state_file: &Path,
        field: &str,
    ) -> Result<Self, CheckpointError> {
        let saved: SaSaved =
            serde_json::from_value(saved).map_err(|e| CheckpointError::Corrupt {
                path: state_file.to_path_buf(),
                detail: format!("field `{field}`: {e}"),
            })?;
        Ok(Self::new(saved.config, saved.rng.rng()))
    }

    fn saved_state(&self) -> SaSaved {
        SaSaved {
            config: self.cfg.clone(),
            rng: RngState::of(&self.rng),
        }
    }
}

/// PPO's view of the regulariser: `κ·R` at the schedule's radius.
impl Regulariser for SaState {
    fn algo(&self) -> Algo {
        Algo::SaPpo
    }

    /// `κ·R` on the minibatch at the schedule's radius `ε_t` (the taped scalar on its own
    /// tape) and `R`'s value; `None` while `ε_t = 0` (`R` and its gradient are 0 there).
    fn term(
        &mut self,
        dev: &Dev,
        net: &AcNet,
        rows: &[f32],
        n: usize,
        obs_dim: usize,
        act_dim: usize,
        mu: &[f32],
        p: Progress,
    ) -> Option<(Tensor<(), f32, Dev, Tp>, f64)> {
        let eps_t = self
            .cfg
            .eps_at(p.iteration, p.batch, p.batches_per_iter, p.num_iterations);
        self.last_eps = eps_t;
        if eps_t <= 0.0 {
            return None;
        }
        let log_std = net.log_std().expect("SA-PPO runs Gaussian MLP policies");
        let inv_var: Vec<f32> = log_std.as_vec()[..act_dim]
            .iter()
            .map(|l| (-2.0 * l).exp())
            .collect();
        let ball = Ball {
            rows,
            n,
            obs_dim,
            eps: eps_t,
        };
        let s_hat = inner_max(
            net,
            &ball,
            act_dim,
            mu,
            &inv_var,
            self.cfg.pgd_steps,
            self.cfg.sgld_b,
            &mut self.rng,
        );
        let r = regulariser(dev, net, s_hat, n, act_dim, mu, self.cfg.detach_std);
        let value = f64::from(r.array());
        Some((r * self.cfg.kappa as f32, value))
    }

    fn metrics(&self, last: f64) -> Vec<(&'static str, f64)> {
        vec![
            ("losses/sa_regulariser", last),
            ("charts/sa_eps", self.last_eps),
        ]
    }

    fn config(&self, ppo: &PpoConfig) -> serde_json::Value {
        serde_json::to_value(SaPpoConfig {
            ppo: ppo.clone(),
            sa: self.cfg.clone(),
        })
        .expect("configs serialise")
    }

    fn saved(&self) -> serde_json::Value {
        serde_json::to_value(self.saved_state()).expect("states serialise")
    }
}

/// The ℓ∞ ball of radius `eps` around each of `n` prepared rows, on their first `obs_dim`
/// floats.
pub(crate) struct Ball<'a> {
    pub(crate) rows: &'a [f32],
    pub(crate) n: usize,
    pub(crate) obs_dim: usize,
    pub(crate) eps: f64,
}

/// SA_PPO's SGLD search for the `ŝ` in `ball` that maximises
/// `mean_batch Σ_j ((μ(ŝ) − μ(s))_j / sg[σ_j])²` (see the module docs); returns the rows
/// with `ŝ` in place of `s`.
#[allow(clippy::too_many_arguments)] // the search's settings, one each
pub(crate) fn inner_max(
    net: &AcNet,
    ball: &Ball<'_>,
    act_dim: usize,
    mu: &[f32],
    inv_var: &[f32],
    steps: usize,
    b: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<f32> {
    let Ball {
        rows,
        n,
        obs_dim,
        eps,
    } = *ball;
    let width = rows.len() / n.max(1);
    let eta = eps / steps as f64;
    // torch.sign: 0 at 0 (a flat coordinate does not move).
    let sign = |v: f64| if v == 0.0 { 0.0 } else { v.signum() };
    let mut x = rows.to_vec();
    // ŝ₀ = s + η·sign(N(0, 2ηb)): a random corner of the η-box.
    for r in 0..n {
        for i in r * width..r * width + obs_dim {
            let z: f64 = rng.sample(StandardNormal);
            x[i] = (f64::from(rows[i]) + eta * sign(z)) as f32;
        }
    }
    let scale = 2.0 / n.max(1) as f32;
    let out_w = net.output_width();
    let mut loss_grad = |h: &[f32]| {
        let mut g = vec![0.0f32; h.len()];
        for r in 0..n {
            for (j, iv) in inv_var.iter().enumerate().take(act_dim) {
                let k = r * out_w + j;
                g[k] = scale * (h[k] - mu[k]) * iv;
            }
        }
        g
    };
    let actor = HeadGrad::actor_of(net);
    for i in 0..steps {
        let (_, g) = actor.input_gradient(&x, n, &mut loss_grad);
        let noise = (2.0 * eta * b).sqrt() / (i + 2) as f64;
        for r in 0..n {
            for k in r * width..r * width + obs_dim {
                let z: f64 = rng.sample(StandardNormal);
                let step = eta * sign(f64::from(g[k]) + noise * z);
                let s = f64::from(rows[k]);
                x[k] = (f64::from(x[k]) + step).clamp(s - eps, s + eps) as f32;
            }
        }
    }
    x
}

/// `R = mean_batch Σ_{j<act_dim} ((μ(ŝ)_j − μ_j) / σ_j)²` on a fresh tape: `s_hat` is a
/// constant (`sg[ŝ]`), so are the clean means `mu`; the actor's weights carry gradients, and
/// log_std too unless `detach_std` (then σ is `sg[σ]`).
pub(crate) fn regulariser(
    dev: &Dev,
    net: &AcNet,
    s_hat: Vec<f32>,
    n: usize,
    act_dim: usize,
    mu: &[f32],
    detach_std: bool,
) -> Tensor<(), f32, Dev, Tp> {
    let out_w = net.output_width();
    let shape = (n, out_w);
    let head: Head = net.actor_traced(dev, s_hat, n);
    let log_std = net.log_std().expect("SA-PPO runs Gaussian MLP policies");
    let mut mask = vec![0.0f32; n * out_w];
    for r in 0..n {
        mask[r * out_w..r * out_w + act_dim].fill(1.0);
    }
    let log_std = if detach_std {
        // A copy off every tape: the same values, no gradient.
        dev.tensor_from_vec(log_std.as_vec(), (log_std.shape().0,))
            .retaped::<Tp>()
    } else {
        log_std.retaped::<Tp>()
    };
    let inv_std = log_std
        .negate()
        .exp()
        .broadcast_like::<(usize, usize), Axis<0>>(&shape);
    let z = (head - dev.tensor_from_vec(mu.to_vec(), shape)) * inv_std;
    (z.square() * dev.tensor_from_vec(mask, shape))
        .sum::<(usize,), Axis<1>>()
        .mean::<(), _>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{flat_params, mlp64, mlp_layers, Layer64, MIN_WIDTH};
    use crate::trainer::{IterLog, Trainer};
    use rand::SeedableRng;

    /// `mean_batch Σ_{j<act_dim} ((h − μ)_j)² · inv_var_j` of `MIN_WIDTH`-wide head rows, in f64.
    fn kl2(heads: &[f32], mu: &[f32], inv_var: &[f32], n: usize) -> f64 {
        let mut s = 0.0;
        for b in 0..n {
            for (j, iv) in inv_var.iter().enumerate() {
                let d = f64::from(heads[b * MIN_WIDTH + j]) - f64::from(mu[b * MIN_WIDTH + j]);
                s += d * d * f64::from(*iv);
            }
        }
        s / n as f64
    }

    fn fresh_net(seed: u64) -> (Dev, AcNet) {
        let dev = Dev::default();
        let net = AcNet::new(
            &crate::nets::padded_mlp(),
            &dev,
            &mut ChaCha8Rng::seed_from_u64(seed),
        );
        (dev, net)
    }

    /// `n` padded rows with standard-normal observations in their first `obs_dim` floats.
    fn rows(n: usize, obs_dim: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
        let mut x = vec![0.0f32; n * MIN_WIDTH];
        for r in 0..n {
            for v in &mut x[r * MIN_WIDTH..r * MIN_WIDTH + obs_dim] {
                *v = rng.sample(StandardNormal);
            }
        }
        x
    }

    /// `x` moved to a random corner of the ℓ∞ ball of radius `eps` (observation floats only).
    fn corner(x: &[f32], n: usize, obs_dim: usize, eps: f32, rng: &mut ChaCha8Rng) -> Vec<f32> {
        let mut y = x.to_vec();
        for r in 0..n {
            for v in &mut y[r * MIN_WIDTH..r * MIN_WIDTH + obs_dim] {
                *v += if rng.gen::<bool>() { eps } else { -eps };
            }
        }
        y
    }

    #[test]
    fn the_ramp_runs_from_zero_to_eps_over_three_quarters_of_the_run() {
        let c = SaConfig::default();
        assert_eq!(c.ramp_iterations(976), 732, "the reference's L at 2M steps");
        assert_eq!(c.eps_at(1, 1, 320, 976), 0.0);
        let half_iter = c.eps_at(1, 161, 320, 976);
        assert!(
            (half_iter - 0.075 * 0.5 / 732.0).abs() < 1e-15,
            "{half_iter}"
        );
        assert!((c.eps_at(367, 1, 320, 976) - 0.0375).abs() < 1e-12);
        assert!(c.eps_at(732, 320, 320, 976) < 0.075);
        assert_eq!(c.eps_at(733, 1, 320, 976), 0.075);
        assert_eq!(c.eps_at(976, 320, 320, 976), 0.075);
        let walker = SaConfig::for_env("walker2d").unwrap();
        assert_eq!((walker.kappa, walker.eps), (0.1, 0.05));
        assert_eq!(
            SaConfig::for_env("hopper-noterm").unwrap(),
            SaConfig::default()
        );
        let e = SaConfig::for_env("cartpole").unwrap_err().to_string();
        assert!(e.contains("hopper, walker2d, halfcheetah and ant"), "{e}");
        let bad = SaConfig {
            pgd_steps: 0,
            ..SaConfig::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("sa.pgd_steps"));
    }

    /// The SGLD search is a maximiser: the KL it finds is 1.5× the best of 50 random corners of
    /// the whole ball (the strongest random points) and its own random start, and it stays in
    /// the ball without touching the padding.
    #[test]
    fn the_inner_max_raises_the_kl_above_random_points_of_the_ball() {
        let (dev, mut net) = fresh_net(1);
        // A trained policy's means move by O(1) per unit of normalised observation; the fresh
        // head (gain 0.01) moves them by ~0.01, where SGLD's noise (√(2ηb)/2 ≈ 2e-4) drowns
        // the batch-mean gradient. Scale the head to the trained regime.
        let AcNet::Mlp(m) = &mut net else {
            unreachable!("an MLP")
        };
        m.actor.layers[2].weight = m.actor.layers[2].weight.clone() * 100.0;
        let (n, obs_dim, act_dim, eps) = (64, 11, 3, 0.075);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let x = rows(n, obs_dim, &mut rng);
        let (mu, _) = net.forward(&dev, x.clone(), n);
        let inv_var = vec![1.0f32; act_dim];
        let kl = |r: &[f32]| kl2(&net.forward(&dev, r.to_vec(), n).0, &mu, &inv_var, n);
        let ball = Ball {
            rows: &x,
            n,
            obs_dim,
            eps,
        };
        let s_hat = inner_max(&net, &ball, act_dim, &mu, &inv_var, 10, 1e-5, &mut rng);
        for r in 0..n {
            for k in 0..MIN_WIDTH {
                let d = (s_hat[r * MIN_WIDTH + k] - x[r * MIN_WIDTH + k]).abs();
                if k < obs_dim {
                    assert!(
                        d <= eps as f32 * (1.0 + 1e-5),
                        "row {r} elem {k}: moved {d}"
                    );
                } else {
                    assert_eq!(d, 0.0, "padding moved");
                }
            }
        }
        let found = kl(&s_hat);
        let start = kl(&corner(&x, n, obs_dim, eps as f32 / 10.0, &mut rng));
        let best_random = (0..50)
            .map(|_| kl(&corner(&x, n, obs_dim, eps as f32, &mut rng)))
            .fold(0.0, f64::max);
        eprintln!(
            "kl: search {found:.3e}, best random corner {best_random:.3e}, start {start:.3e}"
        );
        assert!(found > 1.5 * best_random, "{found} vs {best_random}");
        assert!(found > 50.0 * start, "{found} vs {start}");
    }

    /// A fresh net (`net_seed`) with log_std `log_std` on its first outputs, `n` random rows
    /// (`rng_seed`), their clean means and a corner of the ε = 0.3 ball around them: a point
    /// where R is off zero.
    fn off_clean_point(
        net_seed: u64,
        rng_seed: u64,
        n: usize,
        obs_dim: usize,
        log_std: &[f32],
    ) -> (Dev, AcNet, Vec<f32>, Vec<f32>) {
        let (dev, mut net) = fresh_net(net_seed);
        let AcNet::Mlp(m) = &mut net else {
            unreachable!("an MLP")
        };
        let mut ls = [0.0f32; MIN_WIDTH];
        ls[..log_std.len()].copy_from_slice(log_std);
        m.log_std = dev.tensor_from_vec(ls.to_vec(), (MIN_WIDTH,));
        let mut rng = ChaCha8Rng::seed_from_u64(rng_seed);
        let x = rows(n, obs_dim, &mut rng);
        let (mu, _) = net.forward(&dev, x.clone(), n);
        let s_hat = corner(&x, n, obs_dim, 0.3, &mut rng);
        (dev, net, mu, s_hat)
    }

    /// With `detach_std`, R has the same value and the same gradient on the actor's weights,
    /// and none on log_std (`robust_ppo_detach_stdev = true`): it moves the means only.
    #[test]
    fn a_detached_sigma_takes_no_gradient_from_the_regulariser() {
        let (n, obs_dim, act_dim) = (6, 4, 2);
        let (dev, net, mu, s_hat) = off_clean_point(5, 6, n, obs_dim, &[-0.4, 0.1]);
        let AcNet::Mlp(m) = &net else {
            unreachable!("an MLP")
        };
        let grads = |detach: bool| {
            let r = regulariser(&dev, &net, s_hat.clone(), n, act_dim, &mu, detach);
            let value = r.array();
            // `+ 0·Σ log_std` puts log_std on the tape either way, so its gradient is R's.
            let g = (r + m.log_std.retaped::<Tp>().sum::<(), _>() * 0.0).backward();
            let w = g.get(&m.actor.layers[0].weight).as_vec();
            (value, w, g.get(&m.log_std).as_vec())
        };
        let (v_free, w_free, ls_free) = grads(false);
        let (v_det, w_det, ls_det) = grads(true);
        assert!(v_free > 1e-6, "R = {v_free}: off the clean state");
        assert_eq!(v_det, v_free);
        assert_eq!(w_det, w_free);
        assert!(ls_free[..act_dim].iter().all(|&g| g < 0.0), "{ls_free:?}");
        assert!(ls_det.iter().all(|&g| g == 0.0), "{ls_det:?}");
    }

    /// R's gradient reaches the actor's weights and log_std, and equals central finite
    /// differences of an f64 reimplementation of R (σ not detached: ∂R/∂log_std < 0).
    #[test]
    fn the_regulariser_gradient_matches_f64_finite_differences() {
        let (n, obs_dim, act_dim) = (8, 5, 2);
        let (dev, net, mu, s_hat) = off_clean_point(3, 4, n, obs_dim, &[-0.3, 0.2]);
        let r = regulariser(&dev, &net, s_hat.clone(), n, act_dim, &mu, false);
        let value = f64::from(r.array());
        let g = r.backward();
        let AcNet::Mlp(m) = &net else {
            unreachable!("an MLP")
        };
        let got = [
            g.get(&m.actor.layers[0].weight).as_vec(),
            g.get(&m.actor.layers[1].weight).as_vec(),
            g.get(&m.actor.layers[2].weight).as_vec(),
        ];
        let got_ls = g.get(&m.log_std).as_vec();
        let r64 = |layers: &[Layer64], ls: &[f64]| -> f64 {
            let mut s = 0.0;
            for b in 0..n {
                let row = s_hat[b * MIN_WIDTH..(b + 1) * MIN_WIDTH]
                    .iter()
                    .map(|&v| f64::from(v));
                let h = mlp64(layers, row.collect());
                for j in 0..act_dim {
                    let d = (h[j] - f64::from(mu[b * MIN_WIDTH + j])) / ls[j].exp();
                    s += d * d;
                }
            }
            s / n as f64
        };
        let layers = mlp_layers(&m.actor);
        let ls64: Vec<f64> = m.log_std.as_vec().iter().map(|&v| f64::from(v)).collect();
        let r0 = r64(&layers, &ls64);
        assert!(
            r0 > 1e-6,
            "R = {r0}: the test point must be off the clean state"
        );
        assert!((value - r0).abs() <= 1e-4 * r0, "R {value} vs f64 {r0}");
        let h = 1e-6;
        let close = |what: String, got: f32, fd: f64| {
            let got = f64::from(got);
            assert!(
                (got - fd).abs() <= 2e-3 * fd.abs() + 1e-7,
                "{what}: gradient {got} vs finite difference {fd}"
            );
        };
        // (layer, row, col): the first layer's observation columns, a hidden weight, and a
        // used mean output.
        for (l, row, col) in [
            (0, 5, 2),
            (0, 40, 4),
            (1, 7, 9),
            (1, 63, 0),
            (2, 0, 3),
            (2, 1, 60),
        ] {
            let cols = layers[l].1;
            let k = row * cols + col;
            let (mut up, mut dn) = (layers.clone(), layers.clone());
            up[l].2[k] += h;
            dn[l].2[k] -= h;
            let fd = (r64(&up, &ls64) - r64(&dn, &ls64)) / (2.0 * h);
            assert!(
                fd.abs() > 1e-8,
                "layer {l} ({row}, {col}) has no gradient to check"
            );
            close(format!("layer {l} ({row}, {col})"), got[l][k], fd);
        }
        for j in 0..act_dim {
            let (mut up, mut dn) = (ls64.clone(), ls64.clone());
            up[j] += h;
            dn[j] -= h;
            let fd = (r64(&layers, &up) - r64(&layers, &dn)) / (2.0 * h);
            assert!(got_ls[j] < 0.0, "R pushes log_std[{j}] up");
            close(format!("log_std[{j}]"), got_ls[j], fd);
        }
        assert!(
            got_ls[act_dim..].iter().all(|&v| v == 0.0),
            "unused outputs"
        );
    }

    fn small() -> PpoConfig {
        PpoConfig {
            num_steps: 128,
            num_minibatches: 4,
            update_epochs: 2,
            ..PpoConfig::default()
        }
    }

    fn sa(kappa: f64) -> SaConfig {
        SaConfig {
            kappa,
            eps: 0.1,
            ramp_frac: 0.5,
            ..SaConfig::default()
        }
    }

    fn weights(p: &Ppo) -> Vec<f32> {
        match &p.net {
            AcNet::Mlp(n) => flat_params(n),
            AcNet::Pixel(n) => flat_params(n),
        }
    }

    fn metric(log: &IterLog, key: &str) -> f64 {
        log.metrics.iter().find(|(k, _)| *k == key).expect(key).1
    }

    /// The hook adds exactly κ·R: with κ = 0 SA-PPO trains PPO's weights bit for bit, with
    /// κ = 1 other ones; R is reported from the first iteration (ε_t > 0 after its first
    /// minibatch) and ε_t is full once the ramp (3 of 6 iterations) is over.
    #[test]
    fn sa_ppo_is_ppo_plus_kappa_r() {
        let total = 6 * 128;
        let mut ppo = Ppo::new("pendulum", small(), 5, total, false).unwrap();
        let mut zero = sa_ppo("pendulum", small(), sa(0.0), 5, total).unwrap();
        let mut one = sa_ppo("pendulum", small(), sa(1.0), 5, total).unwrap();
        let mut logs = Vec::new();
        for _ in 0..6 {
            ppo.iterate().unwrap();
            zero.iterate().unwrap();
            logs.push(one.iterate().unwrap());
        }
        assert_eq!(weights(&zero), weights(&ppo));
        assert_ne!(weights(&one), weights(&ppo));
        assert!(metric(&logs[0], "losses/sa_regulariser") > 0.0);
        assert!(metric(&logs[0], "charts/sa_eps") < 0.1 / 3.0);
        assert_eq!(metric(&logs[5], "charts/sa_eps"), 0.1);
        assert_eq!(one.algo(), crate::Algo::SaPpo);
    }

    /// A run saved after 3 iterations and resumed for 3 more ends where 6 uninterrupted
    /// iterations do: weights, optimiser, normaliser and every generator, bit for bit.
    #[test]
    fn a_resumed_sa_ppo_run_equals_an_uninterrupted_one() {
        let total = 6 * 128;
        let mut full = sa_ppo("pendulum", small(), sa(1.0), 9, total).unwrap();
        for _ in 0..6 {
            full.iterate().unwrap();
        }
        let dir = std::env::temp_dir().join(format!("feint-sappo-resume-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut first = sa_ppo("pendulum", small(), sa(1.0), 9, total).unwrap();
        for _ in 0..3 {
            first.iterate().unwrap();
        }
        first.save(&dir, None).unwrap();
        drop(first);
        let meta = checkpoint::read_meta(&dir).unwrap();
        assert_eq!(meta.algo, crate::Algo::SaPpo);
        let cfg: SaPpoConfig = serde_json::from_value(meta.config).unwrap();
        assert_eq!(cfg.sa, sa(1.0));
        let mut second = crate::run::resume_trainer(&dir).unwrap();
        for _ in 0..3 {
            second.iterate().unwrap();
        }
        second.save(&dir, None).unwrap();
        let resumed = resume(&dir).unwrap();
        assert_eq!(resumed.algo(), crate::Algo::SaPpo);
        assert_eq!(weights(&resumed), weights(&full));
        // Plain PPO's resume would drop the regulariser: it refuses, naming the way.
        let e = Ppo::resume(&dir).err().expect("refused").to_string();
        assert!(e.contains("sappo::resume"), "{e}");
        assert_eq!(
            serde_json::to_string(&resumed.state()).unwrap(),
            serde_json::to_string(&full.state()).unwrap()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Robust fine-tuning (`--algo sa-ppo --init-from` a PPO checkpoint) is the plain
    /// fine-tune plus κ·R: it starts from the source's weights, with κ = 0 it trains the
    /// plain fine-tune's weights bit for bit and with κ = 1 other ones, and it resumes like a
    /// fresh SA-PPO run, its source still recorded.
    #[test]
    fn robust_fine_tuning_is_the_plain_fine_tune_plus_kappa_r() {
        let dir = std::env::temp_dir().join(format!("feint-sappo-rft-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let source = dir.join("victim");
        let mut victim = Ppo::new("pendulum", small(), 4, 2 * 128, false).unwrap();
        victim.iterate().unwrap();
        victim.save(&source, None).unwrap();
        let total = 4 * 128;
        let mut plain = crate::run::fine_tune(&source, 2, total, false, &[]).unwrap();
        let mut zero = robust_fine_tune(&source, sa(0.0), 2, total, &[]).unwrap();
        let mut one = robust_fine_tune(&source, sa(1.0), 2, total, &[]).unwrap();
        assert_eq!(one.algo(), crate::Algo::SaPpo);
        assert_eq!(weights(&one), weights(&victim));
        let sha = |p: &Ppo| p.init_from().unwrap().weights_sha256.clone();
        assert_eq!(sha(&one), sha(&plain));
        let mut log = None;
        for _ in 0..2 {
            plain.iterate().unwrap();
            zero.iterate().unwrap();
            log = Some(one.iterate().unwrap());
        }
        assert_eq!(weights(&zero), weights(&plain));
        assert_ne!(weights(&one), weights(&plain));
        assert!(metric(&log.unwrap(), "losses/sa_regulariser") > 0.0);

        let run = dir.join("run");
        one.save(&run, None).unwrap();
        let mut resumed = crate::run::resume_trainer(&run).unwrap();
        for _ in 0..2 {
            resumed.iterate().unwrap();
            one.iterate().unwrap();
        }
        resumed.save(&run, None).unwrap();
        let resumed = resume(&run).unwrap();
        assert_eq!(weights(&resumed), weights(&one));
        assert_eq!(sha(&resumed), sha(&plain));
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The paper's π⁻ of a defended victim: `--init-from` an SA-PPO checkpoint (with or
    /// without its train_state.json) starts plain PPO on −r from the victim's weights, with
    /// the victim's PPO hyperparameters and no regulariser.
    #[test]
    fn fine_tuning_an_sa_ppo_victim_is_plain_ppo_from_its_weights() {
        let dir = std::env::temp_dir().join(format!("feint-sappo-ft-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut victim = sa_ppo("pendulum", small(), sa(1.0), 4, 2 * 128).unwrap();
        victim.iterate().unwrap();
        victim.save(&dir, None).unwrap();
        for keep_state in [true, false] {
            if !keep_state {
                std::fs::remove_file(dir.join(checkpoint::STATE_FILE)).unwrap();
            }
            let ft = crate::run::fine_tune(&dir, 1, 100, true, &[]).unwrap();
            assert_eq!(ft.algo(), crate::Algo::Ppo);
            assert_eq!(ft.cfg.learning_rate, small().learning_rate);
            assert_eq!(weights(&ft), weights(&victim));
            assert_eq!(ft.init_from().unwrap().optimizer_state, keep_state);
            let mut ft = ft;
            let log = ft.iterate().unwrap();
            assert!(log
                .metrics
                .iter()
                .all(|(k, _)| *k != "losses/sa_regulariser"));
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
