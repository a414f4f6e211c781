//! Robust Sarsa (Zhang et al. 2020, "Robust Deep RL against Adversarial Perturbations on State
//! Observations", the RS attack): a critic `Q_RS(s, a)` of the *victim's* policy, learned from
//! its clean rollouts with a Sarsa TD loss plus a robustness penalty from interval bounds of the
//! MLP over an ℓ∞ ball around its input, so that the attack (`feint_attacks::RobustSarsa`)
//! can minimise `Q_RS(s, μ(ŝ))` over perturbed observations `ŝ`.
//!
//! After SA-PPO's `sarsa_steps` / `test.py --sarsa-enable` (huanzhang12/SA_PPO), in order:
//! config → IBP → critic → one loop with phases. Per iteration: collect `num_steps` transitions
//! of the victim (sampling its own distribution, as SA-PPO does), then `update_epochs` ×
//! `num_minibatches` Adam steps on
//!
//! `L = Huber(Q(s,a), r + γ·(1 − terminated)·Q(s',a')) + reg · mean(max(ub − Q, Q − lb)²)`,
//!
//! where `(lb, ub)` are interval (IBP) bounds of `Q` over `‖[ŝ, â] − [s, a]‖∞ ≤ eps` (state in
//! the critic's own normalised units, action raw). As in SA-PPO, `eps` is 0 for the first third
//! of the updates, ramps linearly over the second third and stays at `eps` for the last, and
//! the learning rate is constant for two thirds of the iterations then decays linearly.
//!
//! Divergences, deliberate:
//! - The TD target bootstraps from the true next transition `(s', a')` of the same episode
//!   (SA-PPO pairs row `i` with row `i+1` of a *shuffled* minibatch); truncated episodes
//!   bootstrap from the victim's action at the final observation; terminal ones do not.
//! - Pure IBP bounds (SA-PPO mixes in CROWN bounds early on, `beta < 1`); IBP is looser, so
//!   the penalty is at least as strong.
//! - The critic normalises states with its own frozen normaliser, fit on the first
//!   iteration's data (SA-PPO's env normaliser plays this role).
//!
//! Metrics (per iteration): `losses/td_loss`, `losses/reg_loss`, `losses/heldout_td_loss` (the
//! TD loss on the iteration's fresh data before training on it), `charts/episodic_return`.

use crate::attack_support::{collect_victim_rollouts, progress_bar, VictimRollouts};
use crate::nn::{
    self, Activation, Dense, Dev, Mlp, MlpSpec, Optim, OptimKind, Params, Tp, MIN_WIDTH,
};
use crate::normalize::ObsNormalizer;
use crate::trainer::stream_rng;
use crate::{AgentError, CheckpointError, Policy};
use dfdx::losses::huber_loss;
use dfdx::prelude::*;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The critic's network, SA-PPO's `ValueDenseNet` on `[s, a]`: 64-64 tanh to one output.
/// Its input is the normalised state padded to `max(obs_dim, 32)` floats, then the action
/// padded to `max(act_dim, 32)` (the padding of [`crate::nn::MIN_WIDTH`]).
type Rows<T> = nn::Rows<T>;

/// The weights file of a saved critic ([`SarsaCritic::save`]).
pub const CRITIC_WEIGHTS_FILE: &str = "critic.safetensors";
/// The metadata file of a saved critic: its sizes and state normaliser.
pub const CRITIC_META_FILE: &str = "critic.json";

/// What [`CRITIC_META_FILE`] holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CriticMeta {
    obs_dim: usize,
    act_dim: usize,
    discrete: bool,
    norm: ObsNormalizer,
}

/// Robust Sarsa hyperparameters. Defaults: SA-PPO/ATLA `test.py` and the Hopper config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SarsaConfig {
    /// Rollout-and-update iterations (`--sarsa-steps`: 30).
    pub iterations: usize,
    /// Victim transitions collected per iteration (`t`: 2048).
    pub num_steps: usize,
    /// Epochs over each iteration's data (`val_epochs`: 10).
    pub update_epochs: usize,
    /// Minibatches per epoch (`num_minibatches`: 32).
    pub num_minibatches: usize,
    /// Adam learning rate (`val_lr`: 2.5e-4).
    pub learning_rate: f64,
    /// Adam ε (`adam_eps`: 1e-5).
    pub adam_eps: f64,
    /// Decay the learning rate linearly over the last third of the iterations (SA-PPO: yes).
    pub anneal_lr: bool,
    /// Discount (`gamma`: 0.99).
    pub gamma: f64,
    /// ℓ∞ radius of the robustness ball over `[s, a]` (`--sarsa-eps`: 0.02 in ATLA's
    /// `test.py`, 0.3 in SA-PPO's; their scan covers 0.02–0.3).
    pub eps: f64,
    /// Weight of the robustness penalty (`--sarsa-reg`: 0.1; scanned 0.1–10).
    pub reg: f64,
    /// Huber threshold of the TD loss (`SmoothL1Loss`: 1).
    pub huber_delta: f64,
    /// Sample the victim's own action distribution while collecting (SA-PPO: yes); `false`
    /// collects its deterministic actions, which leaves `∂Q/∂a` unidentified off the policy.
    pub explore: bool,
}

impl Default for SarsaConfig {
    fn default() -> Self {
        Self {
            iterations: 30,
            num_steps: 2048,
            update_epochs: 10,
            num_minibatches: 32,
            learning_rate: 2.5e-4,
            adam_eps: 1e-5,
            anneal_lr: true,
            gamma: 0.99,
            eps: 0.02,
            reg: 0.1,
            huber_delta: 1.0,
            explore: true,
        }
    }
}

impl SarsaConfig {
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
        if self.iterations == 0 {
            return bad("sarsa.iterations", "must be ≥ 1");
        }
        if self.num_steps < 2 {
            return bad("sarsa.num_steps", "must be ≥ 2");
        }
        if self.update_epochs == 0 {
            return bad("sarsa.update_epochs", "must be ≥ 1");
        }
        if self.num_minibatches == 0 || self.num_minibatches > self.num_steps {
            return bad("sarsa.num_minibatches", "must be in 1..=num_steps");
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad("sarsa.learning_rate", "must be a finite number > 0");
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("sarsa.gamma", "must be in [0, 1]");
        }
        if !(self.eps >= 0.0 && self.eps.is_finite()) {
            return bad("sarsa.eps", "must be a finite number ≥ 0");
        }
        if !(self.reg >= 0.0 && self.reg.is_finite()) {
            return bad("sarsa.reg", "must be a finite number ≥ 0");
        }
        if !(self.huber_delta > 0.0 && self.huber_delta.is_finite()) {
            return bad("sarsa.huber_delta", "must be a finite number > 0");
        }
        Ok(())
    }

    /// The robustness radius at update `k` (1-based) of `total`: 0 for the first third, a
    /// linear ramp over the second, `eps` after (SA-PPO's `LinearScheduler(start=n/3,
    /// length=n/3)`).
    pub fn eps_at(&self, k: usize, total: usize) -> f64 {
        let start = (total / 3) as f64;
        let length = ((total / 3).max(1)) as f64;
        self.eps * ((k as f64 - start) / length).clamp(0.0, 1.0)
    }

    /// The learning-rate factor of iteration `i` (0-based): 1 for the first two thirds, then
    /// linear decay (SA-PPO's `lr_sch`).
    pub fn lr_factor(&self, i: usize) -> f64 {
        if !self.anneal_lr {
            return 1.0;
        }
        let n = self.iterations as f64;
        let point = n * 2.0 / 3.0;
        let decreasing = n - point;
        if (i as f64) < point {
            1.0
        } else {
            (decreasing - i as f64 + point) / decreasing
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Interval bound propagation
// ---------------------------------------------------------------------------------------------

/// IBP through a linear layer: centre `W·c + b`, radius `|W|·r`.
fn linear_ibp(l: &Dense, c: Rows<Tp>, r: Rows<Tp>) -> (Rows<Tp>, Rows<Tp>) {
    let w_abs = l
        .weight
        .retaped::<Tp>()
        .abs()
        .permute::<(usize, usize), Axes2<1, 0>>();
    (l.forward(c), r.matmul(w_abs))
}

/// IBP through a monotone activation: `[f(c − r), f(c + r)]` as centre and radius.
fn activation_ibp(f: Activation, c: Rows<Tp>, r: Rows<Tp>) -> (Rows<Tp>, Rows<Tp>) {
    let lo = f.apply(c.retaped::<Tp>() - r.retaped::<Tp>());
    let hi = f.apply(c + r);
    let c2 = (hi.retaped::<Tp>() + lo.retaped::<Tp>()) * 0.5;
    let r2 = (hi - lo) * 0.5;
    (c2, r2)
}

/// Lower and upper IBP bounds of the critic's output over the box `centre ± radius`, on the
/// tape (so the penalty trains the weights).
fn ibp_bounds(net: &Mlp, centre: Rows<Tp>, radius: Rows<Tp>) -> [Rows<Tp>; 2] {
    let (mut c, mut r) = (centre, radius);
    let last = net.layers.len() - 1;
    for (k, l) in net.layers.iter().enumerate() {
        (c, r) = linear_ibp(l, c, r);
        if k < last {
            (c, r) = activation_ibp(net.activation, c, r);
        }
    }
    [c.retaped::<Tp>() - r.retaped::<Tp>(), c + r]
}

// ---------------------------------------------------------------------------------------------
// The critic
// ---------------------------------------------------------------------------------------------

/// A learned `Q_RS(s, a)` of a victim: what the Robust Sarsa attack queries.
///
/// States are raw env observations (normalised inside by the critic's frozen normaliser);
/// actions are raw Gaussian actions or, for discrete victims, one-hot rows (or any probability
/// rows, which is how the attack relaxes a categorical victim).
#[derive(Debug, Clone)]
pub struct SarsaCritic {
    net: Mlp,
    dev: Dev,
    norm: ObsNormalizer,
    obs_dim: usize,
    act_dim: usize,
    discrete: bool,
}

impl SarsaCritic {
    /// A freshly initialised critic (orthogonal weights, gain √2 hidden and 1 for the head;
    /// identity normaliser until [`train`] fits it).
    ///
    /// # Errors
    /// [`AgentError::Unsupported`] when the state or action is wider than the network takes.
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        discrete: bool,
        seed: u64,
    ) -> Result<Self, AgentError> {
        if obs_dim == 0 || act_dim == 0 {
            return Err(AgentError::Unsupported {
                algo: "robust-sarsa".into(),
                env: format!("obs {obs_dim}, actions {act_dim}"),
                reason: "the critic needs at least one observation and one action float".into(),
            });
        }
        let dev = Dev::default();
        let mut rng = stream_rng(seed, "sarsa/init");
        let input = obs_dim.max(MIN_WIDTH) + act_dim.max(MIN_WIDTH);
        let net = Mlp::new(&dev, input, &MlpSpec::default(), 1, 1.0, &mut rng);
        let mut norm = ObsNormalizer::new(obs_dim, false);
        norm.frozen = true;
        Ok(Self {
            net,
            dev,
            norm,
            obs_dim,
            act_dim,
            discrete,
        })
    }

    /// Floats per state.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Floats per action.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Whether actions are one-hot / probability rows of a discrete victim.
    pub fn discrete(&self) -> bool {
        self.discrete
    }

    /// The per-element std of the critic's state normaliser (`None` before training): the
    /// unit its robustness radius is measured in.
    pub fn obs_scale(&self) -> Option<Vec<f32>> {
        self.norm.scale()
    }

    fn check(&self, obs: &[f32], act: &[f32], batch: usize) {
        assert!(
            obs.len() == batch * self.obs_dim && act.len() == batch * self.act_dim,
            "SarsaCritic: {} state and {} action floats for a batch of {batch} \
             (expected {} and {})",
            obs.len(),
            act.len(),
            batch * self.obs_dim,
            batch * self.act_dim
        );
    }

    /// Saves the critic into `dir` (created if missing): its weights as
    /// [`CRITIC_WEIGHTS_FILE`] (safetensors) and its sizes and frozen state normaliser as
    /// [`CRITIC_META_FILE`] (JSON), each written atomically. [`SarsaCritic::load`] reads it
    /// back bit for bit.
    ///
    /// # Errors
    /// A file that cannot be written, naming it.
    pub fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        let write = |path: PathBuf, detail: String| CheckpointError::Write { path, detail };
        let w = dir.join(CRITIC_WEIGHTS_FILE);
        feint_io::write_atomic_via(&w, |tmp| {
            crate::nn::save_weights(&self.net, tmp)
                .map_err(|d| std::io::Error::other(format!("{}: {d}", tmp.display())))
        })
        .map_err(|e| write(w.clone(), e.to_string()))?;
        let meta = CriticMeta {
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            discrete: self.discrete,
            norm: self.norm.clone(),
        };
        let m = dir.join(CRITIC_META_FILE);
        let text = serde_json::to_string_pretty(&meta).expect("critic metadata serialises");
        feint_io::write_atomic(&m, text.as_bytes()).map_err(|e| write(m.clone(), e.to_string()))
    }

    /// Loads a critic [`SarsaCritic::save`] wrote into `dir`.
    ///
    /// # Errors
    /// A missing or unparsable file, sizes the critic cannot take, or non-finite weights,
    /// naming the file.
    pub fn load(dir: &Path) -> Result<Self, CheckpointError> {
        let m = dir.join(CRITIC_META_FILE);
        let text = std::fs::read_to_string(&m).map_err(|source| CheckpointError::Io {
            path: m.clone(),
            source,
        })?;
        let corrupt = |path: &Path, detail: String| CheckpointError::Corrupt {
            path: path.to_path_buf(),
            detail,
        };
        let meta: CriticMeta =
            serde_json::from_str(&text).map_err(|e| corrupt(&m, e.to_string()))?;
        if meta.norm.rms.mean.len() != meta.obs_dim || meta.norm.rms.var.len() != meta.obs_dim {
            return Err(corrupt(
                &m,
                format!(
                    "field `norm` has {} means and {} variances but `obs_dim` is {}",
                    meta.norm.rms.mean.len(),
                    meta.norm.rms.var.len(),
                    meta.obs_dim
                ),
            ));
        }
        // Fresh weights of the right shape, overwritten by the file's.
        let mut critic = Self::new(meta.obs_dim, meta.act_dim, meta.discrete, 0)
            .map_err(|e| corrupt(&m, e.to_string()))?;
        let w = dir.join(CRITIC_WEIGHTS_FILE);
        if !w.is_file() {
            return Err(CheckpointError::Io {
                path: w,
                source: std::io::ErrorKind::NotFound.into(),
            });
        }
        crate::nn::load_weights(&mut critic.net, &w).map_err(|d| corrupt(&w, d))?;
        critic.norm = meta.norm;
        critic.norm.frozen = true;
        Ok(critic)
    }

    /// Floats per network input row.
    fn width(&self) -> usize {
        self.net.input()
    }

    /// Where the action starts in an input row (after the padded state).
    fn act_offset(&self) -> usize {
        self.obs_dim.max(MIN_WIDTH)
    }

    /// Padded network inputs `[norm(s), 0…, a, 0…]`.
    fn inputs(&self, obs: &[f32], act: &[f32], batch: usize) -> Vec<f32> {
        let (w, off) = (self.width(), self.act_offset());
        let mut x = vec![0.0f32; batch * w];
        for b in 0..batch {
            let row = &mut x[b * w..(b + 1) * w];
            row[..self.obs_dim].copy_from_slice(&obs[b * self.obs_dim..(b + 1) * self.obs_dim]);
            self.norm.normalize_into(&mut row[..self.obs_dim]);
            row[off..off + self.act_dim]
                .copy_from_slice(&act[b * self.act_dim..(b + 1) * self.act_dim]);
        }
        x
    }

    fn tensor(&self, x: Vec<f32>, batch: usize) -> Rows<NoneTape> {
        nn::rows(&self.dev, x, batch, self.width())
    }

    /// `Q(s, a)` for `batch` rows.
    ///
    /// # Panics
    /// If the slices do not hold `batch` rows (programmer error).
    pub fn q(&self, obs: &[f32], act: &[f32], batch: usize) -> Vec<f32> {
        self.check(obs, act, batch);
        let x = self.tensor(self.inputs(obs, act, batch), batch);
        self.net.forward(x).as_vec()
    }

    /// `Q(s, a)` and `∂Q/∂a` (shaped like `act`) for `batch` rows.
    ///
    /// # Panics
    /// As [`SarsaCritic::q`].
    pub fn grad_action(&self, obs: &[f32], act: &[f32], batch: usize) -> (Vec<f32>, Vec<f32>) {
        self.check(obs, act, batch);
        let x = self.tensor(self.inputs(obs, act, batch), batch);
        let q = self.net.forward(x.leaky_trace());
        let qv = q.as_vec();
        let grads = q.sum::<(), _>().backward();
        let gx = grads.get(&x).as_vec();
        let (w, off) = (self.width(), self.act_offset());
        let mut ga = Vec::with_capacity(batch * self.act_dim);
        for b in 0..batch {
            ga.extend_from_slice(&gx[b * w + off..b * w + off + self.act_dim]);
        }
        (qv, ga)
    }

    /// Per-element input radii: `eps_obs` on the (normalised) state, `eps_act` on the action,
    /// 0 on the padding.
    fn radii(&self, eps_obs: f32, eps_act: f32, batch: usize) -> Vec<f32> {
        let (w, off) = (self.width(), self.act_offset());
        let mut r = vec![0.0f32; batch * w];
        for b in 0..batch {
            let row = &mut r[b * w..(b + 1) * w];
            row[..self.obs_dim].fill(eps_obs);
            row[off..off + self.act_dim].fill(eps_act);
        }
        r
    }

    /// IBP lower and upper bounds of `Q` over every `(ŝ, â)` with
    /// `|norm(ŝ)ᵢ − norm(s)ᵢ| ≤ eps_obs` and `|âⱼ − aⱼ| ≤ eps_act`.
    ///
    /// # Panics
    /// As [`SarsaCritic::q`].
    pub fn bounds(
        &self,
        obs: &[f32],
        act: &[f32],
        batch: usize,
        eps_obs: f32,
        eps_act: f32,
    ) -> (Vec<f32>, Vec<f32>) {
        self.check(obs, act, batch);
        let c = self
            .tensor(self.inputs(obs, act, batch), batch)
            .leaky_trace();
        let r = self
            .tensor(self.radii(eps_obs, eps_act, batch), batch)
            .retaped::<Tp>();
        let [lb, ub] = ibp_bounds(&self.net, c, r);
        (lb.as_vec(), ub.as_vec())
    }

    /// Sarsa targets `r + γ·(1 − terminated)·Q(s', a')` of `rows` of `data`.
    fn targets(&self, data: &VictimRollouts, rows: &[usize], gamma: f64) -> Vec<f32> {
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut so = Vec::with_capacity(rows.len() * o);
        let mut sa = Vec::with_capacity(rows.len() * a);
        for &i in rows {
            so.extend_from_slice(&data.next_obs[i * o..(i + 1) * o]);
            sa.extend_from_slice(&data.next_actions[i * a..(i + 1) * a]);
        }
        let qn = self.q(&so, &sa, rows.len());
        rows.iter()
            .zip(qn)
            .map(|(&i, q)| {
                let boot = if data.terminated[i] {
                    0.0
                } else {
                    gamma * f64::from(q)
                };
                (data.rewards[i] + boot) as f32
            })
            .collect()
    }

    fn gather(&self, data: &VictimRollouts, rows: &[usize]) -> (Vec<f32>, Vec<f32>) {
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut so = Vec::with_capacity(rows.len() * o);
        let mut sa = Vec::with_capacity(rows.len() * a);
        for &i in rows {
            so.extend_from_slice(&data.obs[i * o..(i + 1) * o]);
            sa.extend_from_slice(&data.actions[i * a..(i + 1) * a]);
        }
        (so, sa)
    }

    /// The mean Huber TD error over all of `data` (no update).
    ///
    /// # Panics
    /// If `data` does not match the critic's dimensions.
    pub fn td_loss(&self, data: &VictimRollouts, gamma: f64, huber_delta: f64) -> f64 {
        let rows: Vec<usize> = (0..data.len()).collect();
        let target = self.targets(data, &rows, gamma);
        let (so, sa) = self.gather(data, &rows);
        let q = self.q(&so, &sa, rows.len());
        let d = huber_delta as f32;
        let total: f64 = q
            .iter()
            .zip(&target)
            .map(|(q, t)| {
                let e = (q - t).abs();
                f64::from(if e < d {
                    0.5 * e * e
                } else {
                    d * (e - 0.5 * d)
                })
            })
            .sum();
        total / rows.len().max(1) as f64
    }

    /// One Adam step on `rows`: TD loss plus `reg ×` the IBP penalty at radius `eps`.
    /// Returns `(td_loss, reg_loss)`.
    fn update(
        &mut self,
        optim: &mut Optim,
        data: &VictimRollouts,
        rows: &[usize],
        cfg: &SarsaConfig,
        eps: f64,
    ) -> (f64, f64) {
        let n = rows.len();
        let target = self.targets(data, rows, cfg.gamma);
        let (so, sa) = self.gather(data, rows);
        let x = self.tensor(self.inputs(&so, &sa, n), n);
        let target = self.dev.tensor_from_vec(target, (n,));
        let grads = self.net.alloc_grads();
        let xc = x.traced(grads);
        let q = self.net.forward(xc.retaped::<Tp>());
        // The tape lives in `q` (and `xc`): the branch that uses both must consume the
        // originals, or the parameters' gradients are dropped with them.
        let (loss, td_v, reg_v) = if eps > 0.0 && cfg.reg > 0.0 {
            let td = huber_loss(
                q.retaped::<Tp>().reshape_like(&(n,)),
                target,
                cfg.huber_delta,
            );
            let r = self
                .tensor(self.radii(eps as f32, eps as f32, n), n)
                .retaped::<Tp>();
            let [lb, ub] = ibp_bounds(&self.net, xc, r);
            let diff = (ub - q.retaped::<Tp>()).maximum(q - lb);
            let reg = diff.square().mean::<(), _>() * cfg.reg as f32;
            let (td_v, reg_v) = (f64::from(td.array()), f64::from(reg.array()));
            (td + reg, td_v, reg_v)
        } else {
            let td = huber_loss(q.reshape_like(&(n,)), target, cfg.huber_delta);
            let td_v = f64::from(td.array());
            (td, td_v, 0.0)
        };
        let g = loss.backward();
        optim.step(&mut self.net, &g);
        (td_v, reg_v)
    }
}

/// What [`train`] reports, one entry per iteration.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SarsaLog {
    /// `losses/td_loss`: mean TD loss over the iteration's minibatches.
    pub td_loss: Vec<f64>,
    /// `losses/reg_loss`: mean weighted robustness penalty.
    pub reg_loss: Vec<f64>,
    /// `losses/heldout_td_loss`: TD loss on the iteration's fresh rollouts before training on
    /// them.
    pub heldout_td_loss: Vec<f64>,
    /// `charts/episodic_return`: the victim's returns on the collected episodes.
    pub returns: Vec<f64>,
}

/// Trains a Robust Sarsa critic of `victim` on env `env_id` (see the module docs); `progress`
/// shows a bar over iterations. A pure function of its arguments.
///
/// # Errors
/// A bad config, an unknown env, dimensions the critic cannot take, or an env error.
pub fn train(
    env_id: &str,
    victim: &dyn Policy,
    cfg: &SarsaConfig,
    seed: u64,
    progress: bool,
) -> Result<(SarsaCritic, SarsaLog), AgentError> {
    cfg.validate()?;
    let (act_dim, discrete) = crate::attack_support::action_layout(victim.action_space());
    let mut critic = SarsaCritic::new(victim.obs_dim(), act_dim, discrete, seed)?;
    let mut optim = Optim::new(OptimKind::Adam { eps: cfg.adam_eps }, cfg.learning_rate);
    let mut shuffle = stream_rng(seed, "sarsa/shuffle");
    let total_updates = cfg.iterations * cfg.update_epochs * cfg.num_minibatches;
    let mut k = 0;
    let mut log = SarsaLog::default();
    let bar = progress_bar(cfg.iterations as u64, progress, "robust-sarsa");
    for it in 0..cfg.iterations {
        // ---- Rollouts of the victim on clean observations -----------------------------------
        let data = collect_victim_rollouts(
            env_id,
            victim,
            cfg.num_steps,
            cfg.explore,
            feint_envs::derive_seed(seed, "sarsa/rollouts", it as u64),
        )?;
        if it == 0 {
            // Fit the critic's state normaliser once, on the first data, then freeze it.
            let rows: Vec<Vec<f32>> = data.obs.chunks(data.obs_dim).map(<[f32]>::to_vec).collect();
            let mut norm = ObsNormalizer::new(data.obs_dim, true);
            norm.observe(&rows);
            norm.frozen = true;
            critic.norm = norm;
        }
        log.heldout_td_loss
            .push(critic.td_loss(&data, cfg.gamma, cfg.huber_delta));
        log.returns.extend_from_slice(&data.episode_returns);
        optim.lr = cfg.learning_rate * cfg.lr_factor(it);

        // ---- Epochs × shuffled minibatches ---------------------------------------------------
        let mut idx: Vec<usize> = (0..data.len()).collect();
        let mb = data.len().div_ceil(cfg.num_minibatches);
        let (mut td_sum, mut reg_sum, mut count) = (0.0, 0.0, 0usize);
        for _ in 0..cfg.update_epochs {
            idx.shuffle(&mut shuffle);
            for chunk in idx.chunks(mb) {
                k += 1;
                let eps = cfg.eps_at(k, total_updates);
                let (td, reg) = critic.update(&mut optim, &data, chunk, cfg, eps);
                td_sum += td;
                reg_sum += reg;
                count += 1;
            }
        }
        log.td_loss.push(td_sum / count as f64);
        log.reg_loss.push(reg_sum / count as f64);
        bar.inc(1);
        bar.set_message(format!("td {:.4}", td_sum / count as f64));
    }
    bar.finish_and_clear();
    Ok((critic, log))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedules_follow_sa_ppo() {
        let cfg = SarsaConfig::default();
        cfg.validate().unwrap();
        assert_eq!(cfg.eps_at(1, 300), 0.0);
        assert_eq!(cfg.eps_at(100, 300), 0.0);
        assert!((cfg.eps_at(150, 300) - 0.01).abs() < 1e-12);
        assert_eq!(cfg.eps_at(250, 300), 0.02);
        assert_eq!(cfg.lr_factor(0), 1.0);
        assert_eq!(cfg.lr_factor(19), 1.0);
        assert!((cfg.lr_factor(20) - 1.0).abs() < 1e-12);
        assert!((cfg.lr_factor(29) - 0.1).abs() < 1e-12);
        let bad = SarsaConfig {
            eps: -1.0,
            ..SarsaConfig::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("sarsa.eps"));
    }

    /// `∂Q/∂a` matches central finite differences of `Q`.
    #[test]
    fn action_gradient_matches_finite_differences() {
        let c = SarsaCritic::new(3, 2, false, 4).unwrap();
        let s = [0.3, -0.2, 0.9];
        let a = [0.1, -0.4];
        let (_, g) = c.grad_action(&s, &a, 1);
        for j in 0..2 {
            let h = 1e-2;
            let (mut up, mut dn) = (a, a);
            up[j] += h;
            dn[j] -= h;
            let fd = (c.q(&s, &up, 1)[0] - c.q(&s, &dn, 1)[0]) / (2.0 * h);
            assert!(
                (fd - g[j]).abs() < 1e-3 + 0.01 * fd.abs(),
                "{j}: {fd} vs {}",
                g[j]
            );
        }
    }
}
