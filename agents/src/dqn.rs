//! Double DQN (van Hasselt et al. 2016) after CleanRL's `dqn.py`: replay buffer, target
//! network, linear ε-greedy schedule, Adam, Huber loss (SB3's choice; CleanRL uses MSE).
//!
//! Truncation as `dqn.py`: the buffer stores `terminated` only, and on truncation the real
//! final observation (not the next episode's first) as `next_obs`, so the target bootstraps
//! through time limits. Metrics: `losses/td_loss`, `losses/q_values`, `charts/epsilon`,
//! `losses/grad_norm`. One [`Trainer::iterate`] is `train_frequency` env steps and, once
//! learning has started, one gradient step (CleanRL's loop, blocked).

use crate::checkpoint::{
    self, CheckpointMeta, NetworkMeta, SaveFile, SpaceMeta, REPLAY_FILE, TARGET_FILE,
};
use crate::net_policy::{pad_rows_to, unpad, Net, NetPolicy};
use crate::nets::{Arch, Layout, QFn};
use crate::nn::{Dev, MlpSpec, Optim, OptimKind};
use crate::normalize::ObsNormalizer;
use crate::policy::argmax;
use crate::rollout::{EnvPool, EnvPoolState};
use crate::trainer::{stream_rng, training_reward, Algo, EvalStats, IterLog, RngState, Trainer};
use crate::AgentError;
use dfdx::prelude::*;
use feint_envs::{Action, Space};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// DQN hyperparameters; `Default` is CleanRL `dqn.py`; [`DqnConfig::cartpole`] is the
/// rl-baselines3-zoo CartPole-v1 tuning (adapted to our 64-64 tanh net).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DqnConfig {
    /// Adam learning rate (CleanRL: 2.5e-4).
    pub learning_rate: f64,
    /// Replay capacity (CleanRL: 10,000).
    pub buffer_size: usize,
    /// Discount (CleanRL: 0.99).
    pub gamma: f64,
    /// Target soft-update rate; 1 copies (CleanRL: 1.0).
    pub tau: f64,
    /// Env steps between target updates (CleanRL: 500).
    pub target_network_frequency: u64,
    /// Minibatch size (CleanRL: 128).
    pub batch_size: usize,
    /// Initial ε (CleanRL: 1.0).
    pub start_e: f64,
    /// Final ε (CleanRL: 0.05).
    pub end_e: f64,
    /// Fraction of the run over which ε decays (CleanRL: 0.5).
    pub exploration_fraction: f64,
    /// Env steps before learning starts (CleanRL: 10,000).
    pub learning_starts: u64,
    /// Env steps between gradient phases (CleanRL: 10).
    pub train_frequency: u64,
    /// Gradient steps per phase (CleanRL: 1).
    pub gradient_steps: usize,
    /// Huber loss threshold (SB3 `smooth_l1_loss`: 1.0).
    pub huber_delta: f64,
    /// Global gradient-norm clip (SB3 DQN: 10).
    pub max_grad_norm: f64,
    /// Adam ε (PyTorch default: 1e-8).
    pub adam_eps: f64,
    /// Store the reward's sign in the replay (CleanRL `dqn_atari.py`: `ClipRewardEnv`).
    pub clip_reward: bool,
    /// The Q-network's hidden layers (CleanRL: 64-64; ours tanh; vector envs only, the pixel
    /// network's size is fixed). Left out of configs when it is the default.
    #[serde(skip_serializing_if = "MlpSpec::is_default")]
    pub network: MlpSpec,
}

impl Default for DqnConfig {
    fn default() -> Self {
        Self {
            learning_rate: 2.5e-4,
            buffer_size: 10_000,
            gamma: 0.99,
            tau: 1.0,
            target_network_frequency: 500,
            batch_size: 128,
            start_e: 1.0,
            end_e: 0.05,
            exploration_fraction: 0.5,
            learning_starts: 10_000,
            train_frequency: 10,
            gradient_steps: 1,
            huber_delta: 1.0,
            max_grad_norm: 10.0,
            adam_eps: 1e-8,
            clip_reward: false,
            network: MlpSpec::default(),
        }
    }
}

impl DqnConfig {
    /// CartPole-v1 for our 64-64 tanh net: CleanRL `dqn.py` (target copied every 500 steps,
    /// ε to 0.05) with a faster start, sized for a 100k-step run: lr 1e-3, batch 64, buffer
    /// 50k, learning from step 1,000, one gradient step every 4 env steps, ε decaying over 20%
    /// of the run. CleanRL's own defaults (lr 2.5e-4, train every 10, learning from 10k) need
    /// its 500k steps; the rl-baselines3-zoo tuning this replaced (lr 2.3e-3, 128 gradient
    /// steps every 256, target every 10) reached only 148.5 after 50k steps with this net.
    /// Measured on seeds 0 and 1: 500 ± 0 after 100k steps (the curve oscillates on the way).
    pub fn cartpole() -> Self {
        Self {
            learning_rate: 1e-3,
            buffer_size: 50_000,
            target_network_frequency: 500,
            batch_size: 64,
            end_e: 0.05,
            exploration_fraction: 0.2,
            learning_starts: 1000,
            train_frequency: 4,
            gradient_steps: 1,
            ..Self::default()
        }
    }

    /// The pixel preset, CleanRL `dqn_atari.py` scaled to our ≤ 3M-step budget: lr 1e-4,
    /// batch 32, train every 4 steps, target copied every 1000 steps, ε 1 → 0.01 over 10% of
    /// the run (as CleanRL); the buffer (CleanRL: 1M) is 50k transitions (0.9 GB as bytes) and
    /// learning starts at 10k (CleanRL: 80k of 10M); rewards clipped to their sign.
    pub fn pixels() -> Self {
        Self {
            learning_rate: 1e-4,
            buffer_size: 50_000,
            target_network_frequency: 1000,
            batch_size: 32,
            end_e: 0.01,
            exploration_fraction: 0.1,
            learning_starts: 10_000,
            train_frequency: 4,
            clip_reward: true,
            ..Self::default()
        }
    }

    /// The preset for an env: [`DqnConfig::pixels`] for pixels, [`DqnConfig::cartpole`] for
    /// CartPole, else [`DqnConfig::default`].
    pub fn for_env(env: &str, arch: Arch) -> Self {
        match (arch, env) {
            (Arch::Pixel, _) => Self::pixels(),
            (Arch::Mlp, "cartpole") => Self::cartpole(),
            (Arch::Mlp, _) => Self::default(),
        }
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
        if self.buffer_size < self.batch_size {
            return bad("buffer_size", "must be ≥ batch_size");
        }
        if let Err(reason) = self.network.validate() {
            return bad("network.hidden", &reason);
        }
        if self.train_frequency == 0 || self.target_network_frequency == 0 {
            return bad(
                "train_frequency",
                "and target_network_frequency must be ≥ 1",
            );
        }
        if !(0.0..=1.0).contains(&self.tau) || self.tau == 0.0 {
            return bad("tau", "must be in (0, 1]");
        }
        Ok(())
    }
}

/// CleanRL's `linear_schedule`: from `start` to `end` over `duration` steps, then `end`.
pub fn linear_schedule(start: f64, end: f64, duration: f64, t: f64) -> f64 {
    let slope = (end - start) / duration.max(1.0);
    (slope * t + start).max(end.min(start))
}

/// A circular replay buffer of raw transitions.
///
/// Pixel observations are stored as bytes (`quantised`): arcade frames are gray levels
/// `g / 255`, so `round(255 · v)` is exact and a 50k-transition buffer takes 0.9 GB instead
/// of 3.7 GB. The byte rows are not serialised with the rest (JSON would be ~4× their size);
/// [`Dqn::save`] writes them to [`REPLAY_FILE`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Replay {
    obs_dim: usize,
    cap: usize,
    pos: usize,
    len: usize,
    #[serde(default)]
    quantised: bool,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    #[serde(skip)]
    obs_q: Vec<u8>,
    #[serde(skip)]
    next_q: Vec<u8>,
    action: Vec<usize>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
}

/// A pixel value `g / 255` as its byte `g`.
fn quantise(v: f32) -> u8 {
    // Pixels are clamped to [0, 1] by the env, so the cast cannot wrap.
    (v * 255.0).round().clamp(0.0, 255.0) as u8
}

impl Replay {
    fn new(obs_dim: usize, cap: usize, quantised: bool) -> Self {
        let (nf, nq) = if quantised {
            (0, cap * obs_dim)
        } else {
            (cap * obs_dim, 0)
        };
        Self {
            obs_dim,
            cap,
            pos: 0,
            len: 0,
            quantised,
            obs: vec![0.0; nf],
            next_obs: vec![0.0; nf],
            obs_q: vec![0; nq],
            next_q: vec![0; nq],
            action: vec![0; cap],
            reward: vec![0.0; cap],
            terminated: vec![false; cap],
        }
    }

    /// Appends row `i` of the observations (`next`: of the next observations) to `out`.
    fn row_into(&self, i: usize, next: bool, out: &mut Vec<f32>) {
        let d = self.obs_dim;
        if self.quantised {
            let src = if next { &self.next_q } else { &self.obs_q };
            out.extend(
                src[i * d..(i + 1) * d]
                    .iter()
                    .map(|&g| f32::from(g) / 255.0),
            );
        } else {
            let src = if next { &self.next_obs } else { &self.obs };
            out.extend_from_slice(&src[i * d..(i + 1) * d]);
        }
    }

    fn push(&mut self, o: &[f32], a: usize, r: f32, next: &[f32], term: bool) {
        let d = self.obs_dim;
        let i = self.pos;
        if self.quantised {
            for (q, &v) in self.obs_q[i * d..(i + 1) * d].iter_mut().zip(o) {
                *q = quantise(v);
            }
            for (q, &v) in self.next_q[i * d..(i + 1) * d].iter_mut().zip(next) {
                *q = quantise(v);
            }
        } else {
            self.obs[i * d..(i + 1) * d].copy_from_slice(o);
            self.next_obs[i * d..(i + 1) * d].copy_from_slice(next);
        }
        self.action[i] = a;
        self.reward[i] = r;
        self.terminated[i] = term;
        self.pos = (self.pos + 1) % self.cap;
        self.len = (self.len + 1).min(self.cap);
    }
}

/// What `train_state.json` holds for DQN (weights in `weights.safetensors`, the target net
/// in `target.safetensors`).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct DqnState {
    config: DqnConfig,
    env: String,
    seed: u64,
    flip_reward: bool,
    total_steps: u64,
    global_step: u64,
    optim: Optim,
    pool: EnvPoolState,
    replay: Replay,
    action_rng: RngState,
    sample_rng: RngState,
}

/// A DQN run.
pub struct Dqn {
    cfg: DqnConfig,
    env_id: String,
    seed: u64,
    flip_reward: bool,
    total_steps: u64,
    global_step: u64,
    dev: Dev,
    q: QFn,
    target: QFn,
    optim: Optim,
    pool: EnvPool,
    replay: Replay,
    n_actions: usize,
    obs_dim: usize,
    space: Space,
    action_rng: ChaCha8Rng,
    sample_rng: ChaCha8Rng,
}

impl Dqn {
    /// A fresh run of `total_steps` env steps.
    ///
    /// # Errors
    /// A bad config, an unknown env, or a continuous action space.
    pub fn new(
        env_id: &str,
        cfg: DqnConfig,
        seed: u64,
        total_steps: u64,
        flip_reward: bool,
    ) -> Result<Self, AgentError> {
        cfg.validate()?;
        let pool = EnvPool::new(env_id, 1, seed)?;
        let space = pool.action_space().clone();
        let Space::Discrete(n_actions) = space else {
            return Err(AgentError::Unsupported {
                algo: "dqn".into(),
                env: env_id.into(),
                reason: "DQN needs a discrete action space".into(),
            });
        };
        let obs_dim = pool.obs_dim();
        let layout = Layout::for_env(&pool.obs_shape(), &space, &cfg.network)
            .map_err(|reason| AgentError::unsupported(Algo::Dqn, env_id, reason))?;
        let dev = Dev::default();
        let q = QFn::new(&layout, &dev, &mut stream_rng(seed, "init"));
        Ok(Self {
            target: q.clone(),
            optim: Optim::new(OptimKind::Adam { eps: cfg.adam_eps }, cfg.learning_rate),
            replay: Replay::new(obs_dim, cfg.buffer_size, layout.arch() == Arch::Pixel),
            env_id: env_id.into(),
            action_rng: stream_rng(seed, "exploration"),
            sample_rng: stream_rng(seed, "replay"),
            cfg,
            seed,
            flip_reward,
            total_steps,
            global_step: 0,
            dev,
            q,
            pool,
            n_actions,
            obs_dim,
            space,
        })
    }

    /// Resumes the run saved in checkpoint `dir`.
    ///
    /// # Errors
    /// A missing or corrupt file, or an env error during replay.
    pub fn resume(dir: &Path) -> Result<Self, AgentError> {
        let (meta, policy) = checkpoint::load(dir)?;
        let mut st: DqnState = checkpoint::read_state(dir, &meta, |s: &DqnState| s.global_step)?;
        let Net::Q(q) = policy.net else {
            unreachable!("a dqn checkpoint loads a Q-network")
        };
        let mut target = q.clone();
        let (tp, _) = checkpoint::read_verified(dir, &meta, TARGET_FILE)?;
        target
            .load(&tp)
            .map_err(|detail| crate::CheckpointError::Corrupt {
                path: tp.clone(),
                detail,
            })?;
        if st.replay.quantised {
            let rp = dir.join(REPLAY_FILE);
            let (_, bytes) = checkpoint::read_verified(dir, &meta, REPLAY_FILE)?;
            let n = st.replay.len * st.replay.obs_dim;
            if bytes.len() != 2 * n {
                return Err(crate::CheckpointError::Corrupt {
                    path: rp,
                    detail: format!("{} bytes, expected 2 × {n}", bytes.len()),
                }
                .into());
            }
            let full = st.replay.cap * st.replay.obs_dim;
            st.replay.obs_q = vec![0; full];
            st.replay.next_q = vec![0; full];
            st.replay.obs_q[..n].copy_from_slice(&bytes[..n]);
            st.replay.next_q[..n].copy_from_slice(&bytes[n..]);
        }
        let pool = EnvPool::restore(&st.env, 1, st.seed, &st.pool)?;
        let space = pool.action_space().clone();
        Ok(Self {
            n_actions: space.n().unwrap_or(0),
            obs_dim: pool.obs_dim(),
            space,
            pool,
            dev: policy.dev,
            q,
            target,
            cfg: st.config,
            env_id: st.env,
            seed: st.seed,
            flip_reward: st.flip_reward,
            total_steps: st.total_steps,
            global_step: st.global_step,
            optim: st.optim,
            replay: st.replay,
            action_rng: st.action_rng.rng(),
            sample_rng: st.sample_rng.rng(),
        })
    }

    /// Raw rows as network input (DQN never normalises; vectors are zero-padded).
    fn prepare(&self, raw: &[f32], batch: usize) -> Vec<f32> {
        let norm = ObsNormalizer::new(self.obs_dim, false);
        let width = self.q.input_width();
        pad_rows_to(&norm, raw, self.obs_dim, batch, width)
    }

    fn q_values(&self, net: &QFn, raw: &[f32], batch: usize) -> Vec<f32> {
        let x = self.prepare(raw, batch);
        unpad(&net.forward(&self.dev, x, batch), batch, self.n_actions)
    }

    /// One gradient step on a sampled minibatch; returns `(td_loss, mean q, grad_norm)`.
    fn learn(&mut self) -> (f64, f64, f64) {
        let (b, d, n) = (self.cfg.batch_size, self.obs_dim, self.n_actions);
        let idx: Vec<usize> = (0..b)
            .map(|_| self.sample_rng.gen_range(0..self.replay.len))
            .collect();
        let mut o = Vec::with_capacity(b * d);
        let mut no = Vec::with_capacity(b * d);
        for &i in &idx {
            self.replay.row_into(i, false, &mut o);
            self.replay.row_into(i, true, &mut no);
        }
        // Double DQN target: the online net picks a', the target net evaluates it.
        let q_next_online = self.q_values(&self.q, &no, b);
        let q_next_target = self.q_values(&self.target, &no, b);
        let y: Vec<f32> = idx
            .iter()
            .enumerate()
            .map(|(k, &i)| {
                let a = argmax(&q_next_online[k * n..(k + 1) * n]);
                let not_done = if self.replay.terminated[i] { 0.0 } else { 1.0 };
                self.replay.reward[i]
                    + (self.cfg.gamma as f32) * not_done * q_next_target[k * n + a]
            })
            .collect();
        let row = self.q.output_width();
        let mut onehot = vec![0.0f32; b * row];
        for (k, &i) in idx.iter().enumerate() {
            onehot[k * row + self.replay.action[i]] = 1.0;
        }
        let x = self.prepare(&o, b);
        let grads = self.q.alloc_grads();
        let q_all = self.q.forward_traced(&self.dev, x, b, grads);
        let q_sa = (q_all * self.dev.tensor_from_vec(onehot, (b, row))).sum::<(usize,), Axis<1>>();
        let q_mean = q_sa.as_vec().iter().map(|&v| f64::from(v)).sum::<f64>() / b as f64;
        let y = self.dev.tensor_from_vec(y, (b,));
        let loss = dfdx::losses::huber_loss(q_sa, y, self.cfg.huber_delta as f32);
        let l = f64::from(loss.array());
        let mut g = loss.backward();
        let gn = self
            .q
            .clip_and_step(&mut self.optim, &mut g, self.cfg.max_grad_norm);
        (l, q_mean, gn)
    }

    fn soft_update_target(&mut self) {
        if self.cfg.tau >= 1.0 {
            self.target = self.q.clone();
        } else {
            self.target.soft_update(&self.q, self.cfg.tau as f32);
        }
    }
}

impl Trainer for Dqn {
    fn global_step(&self) -> u64 {
        self.global_step
    }
    fn total_steps(&self) -> u64 {
        self.total_steps
    }

    fn iterate(&mut self) -> Result<IterLog, AgentError> {
        let cfg = self.cfg.clone();
        let mut log = IterLog::default();
        let duration = cfg.exploration_fraction * self.total_steps as f64;
        let mut eps = cfg.start_e;
        // ---- Act ε-greedily for `train_frequency` steps -------------------------------------
        for _ in 0..cfg.train_frequency {
            eps = linear_schedule(cfg.start_e, cfg.end_e, duration, self.global_step as f64);
            let obs = self.pool.obs[0].clone();
            let a = if self.action_rng.gen::<f64>() < eps {
                self.action_rng.gen_range(0..self.n_actions)
            } else {
                argmax(&self.q_values(&self.q, &obs, 1))
            };
            let s = self.pool.step(&[Action::Discrete(a)])?.remove(0);
            self.global_step += 1;
            let r = training_reward(s.reward, self.flip_reward, cfg.clip_reward);
            // On truncation the real final observation is the next state (CleanRL dqn.py).
            let next = s.final_obs.as_deref().unwrap_or(&s.obs);
            self.replay.push(&obs, a, r as f32, next, s.terminated);
            if let Some(ep) = s.episode {
                log.episodes.push((self.global_step, ep.ret, ep.len));
            }
            if self.global_step > cfg.learning_starts
                && self.global_step % cfg.target_network_frequency == 0
            {
                self.soft_update_target();
            }
        }
        // ---- Learn --------------------------------------------------------------------------
        if self.global_step > cfg.learning_starts {
            let (mut l, mut qm, mut gn) = (0.0, 0.0, 0.0);
            for _ in 0..cfg.gradient_steps {
                (l, qm, gn) = self.learn();
            }
            log.metrics = vec![
                ("losses/td_loss", l),
                ("losses/q_values", qm),
                ("losses/grad_norm", gn),
            ];
        }
        log.metrics.push(("charts/epsilon", eps));
        log.global_step = self.global_step;
        Ok(log)
    }

    fn policy(&self) -> NetPolicy {
        NetPolicy::new(
            format!("dqn:{}", self.env_id),
            self.obs_dim,
            self.space.clone(),
            ObsNormalizer::new(self.obs_dim, false),
            Net::Q(self.q.clone()),
            self.dev.clone(),
        )
    }

    fn save(&self, dir: &Path, eval: Option<EvalStats>) -> Result<(), AgentError> {
        let mut norm = ObsNormalizer::new(self.obs_dim, false);
        norm.frozen = true;
        let meta = CheckpointMeta {
            format: checkpoint::FORMAT,
            algo: Algo::Dqn,
            env: self.env_id.clone(),
            obs_dim: self.obs_dim,
            action_space: SpaceMeta::of(&self.space),
            network: NetworkMeta::of(Algo::Dqn, &self.q.layout()),
            obs_norm: norm,
            seed: self.seed,
            steps: self.global_step,
            flip_reward: self.flip_reward,
            eval,
            crate_version: env!("CARGO_PKG_VERSION").into(),
            config: serde_json::to_value(&self.cfg).expect("config serialises"),
            files: Default::default(),
            init_from: None,
        };
        let net = Net::Q(self.q.clone());
        let mut files = vec![
            SaveFile::net(checkpoint::WEIGHTS_FILE, &net),
            SaveFile::q(TARGET_FILE, &self.target),
        ];
        if self.replay.quantised {
            // Only the filled rows (`len` of them: the buffer fills from row 0).
            let n = self.replay.len * self.replay.obs_dim;
            let mut bytes = Vec::with_capacity(2 * n);
            bytes.extend_from_slice(&self.replay.obs_q[..n]);
            bytes.extend_from_slice(&self.replay.next_q[..n]);
            files.push(SaveFile::bytes(REPLAY_FILE, bytes));
        }
        files.push(SaveFile::json(
            checkpoint::STATE_FILE,
            &DqnState {
                config: self.cfg.clone(),
                env: self.env_id.clone(),
                seed: self.seed,
                flip_reward: self.flip_reward,
                total_steps: self.total_steps,
                global_step: self.global_step,
                optim: self.optim.clone(),
                pool: self.pool.state(),
                replay: self.replay.clone(),
                action_rng: RngState::of(&self.action_rng),
                sample_rng: RngState::of(&self.sample_rng),
            },
        ));
        Ok(checkpoint::save(dir, &meta, files)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trainer::evaluate_policy;

    #[test]
    fn schedule_and_config() {
        assert_eq!(linear_schedule(1.0, 0.05, 100.0, 0.0), 1.0);
        assert!((linear_schedule(1.0, 0.05, 100.0, 50.0) - 0.525).abs() < 1e-12);
        assert_eq!(linear_schedule(1.0, 0.05, 100.0, 1000.0), 0.05);
        DqnConfig::default().validate().unwrap();
        DqnConfig::cartpole().validate().unwrap();
    }

    /// Double DQN ([`DqnConfig::cartpole`]) solves CartPole-v1 on seed 0 within 100k steps.
    #[test]
    fn dqn_solves_cartpole() {
        let t0 = std::time::Instant::now();
        let steps = 100_000;
        let mut t = Dqn::new("cartpole", DqnConfig::cartpole(), 0, steps, false).unwrap();
        while t.global_step() < steps {
            t.iterate().unwrap();
        }
        let (s, _) = evaluate_policy(&t.policy(), "cartpole", 10, 0).unwrap();
        eprintln!(
            "dqn cartpole: {} ± {} after {} steps in {:.1}s",
            s.mean,
            s.std,
            t.global_step(),
            t0.elapsed().as_secs_f64()
        );
        assert!(s.mean >= 450.0, "mean return {}", s.mean);
    }
}
