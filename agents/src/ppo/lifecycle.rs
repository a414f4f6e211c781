//! A PPO run's life cycle: how it starts (fresh, on envs from a factory, as a learner without
//! envs, or fine-tuned from a checkpoint), what its checkpoint holds, and how it resumes. The
//! algorithm itself, one iteration, is in the parent module.

use super::{Ppo, PpoConfig, Regulariser};
use crate::checkpoint::{self, CheckpointMeta, InitFrom, NetworkMeta, SaveFile, SpaceMeta};
use crate::net_policy::{ActKind, Net, NetPolicy};
use crate::nets::{AcNet, Layout};
use crate::nn::{Dev, Optim, OptimKind};
use crate::normalize::{ObsNormalizer, RewardScaler};
use crate::rollout::{EnvPool, EnvPoolState};
use crate::trainer::{stream_rng, Algo, EvalStats, IterLog, RngState, Trainer};
use crate::AgentError;
use feint_envs::Space;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// What `train_state.json` holds for PPO (with the weights in `weights.safetensors`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct PpoState {
    config: PpoConfig,
    env: String,
    seed: u64,
    flip_reward: bool,
    total_steps: u64,
    iteration: u64,
    global_step: u64,
    optim: Optim,
    obs_norm: ObsNormalizer,
    reward_scaler: RewardScaler,
    pool: EnvPoolState,
    action_rng: RngState,
    shuffle_rng: RngState,
    /// The checkpoint a fine-tuned run started from (absent in runs from scratch).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    init_from: Option<InitFrom>,
    /// The regulariser's state ([`Regulariser::saved`]; SA-PPO's, absent in PPO and A2C
    /// states), restored by whoever attaches it again ([`crate::sappo::resume`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) sa: Option<serde_json::Value>,
    /// The action space of a learner without envs (ATLA's adversary); others read theirs
    /// from the env.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    space: Option<SpaceMeta>,
}

/// What a fine-tuned run ([`Ppo::fine_tuned`]) takes from the checkpoint it starts from.
pub(crate) struct FineTuneSource {
    /// The checkpoint's metadata.
    pub(crate) meta: CheckpointMeta,
    /// Its actor-critic.
    pub(crate) net: AcNet,
    /// The device the network lives on.
    pub(crate) dev: Dev,
    /// What its training left besides the weights.
    pub(crate) trained: Trained,
    /// Where it came from, for `meta.json`.
    pub(crate) init_from: InitFrom,
}

/// A source checkpoint's PPO training state, or, where it kept none (the committed zoo keeps
/// only weights and metadata), its config and the optimiser to start afresh.
pub(crate) enum Trained {
    /// Its `train_state.json` (the victim's part, for ATLA-PPO).
    State(Box<PpoState>),
    /// Its PPO config from `meta.json` and the kind of a fresh optimiser.
    Config { config: PpoConfig, optim: OptimKind },
}

/// Who a learner is: its algorithm, env (or MDP) name, seed, run length and reward sign.
pub(crate) struct LearnerId<'a> {
    pub(crate) algo: Algo,
    pub(crate) env_id: &'a str,
    pub(crate) seed: u64,
    pub(crate) total_steps: u64,
    pub(crate) flip_reward: bool,
}

impl PpoState {
    /// The saved run's config.
    pub(crate) fn config(&self) -> &PpoConfig {
        &self.config
    }

    /// The saved run's config, to be changed by a run that starts from it
    /// ([`crate::run::fine_tune`]'s settings).
    pub(crate) fn config_mut(&mut self) -> &mut PpoConfig {
        &mut self.config
    }

    /// Env steps of the saved run.
    pub(crate) fn global_step(&self) -> u64 {
        self.global_step
    }

    /// The saved run's envs, restored by replay.
    pub(crate) fn restore_pool(&self) -> Result<EnvPool, AgentError> {
        EnvPool::restore(&self.env, self.config.num_envs, self.seed, &self.pool)
    }
}

impl Ppo {
    /// A fresh run of `total_steps` env steps on env `env_id`.
    ///
    /// # Errors
    /// A bad config, an unknown env, or observations no network takes (see
    /// [`Arch::for_obs`](crate::nets::Arch::for_obs)).
    pub fn new(
        env_id: &str,
        cfg: PpoConfig,
        seed: u64,
        total_steps: u64,
        flip_reward: bool,
    ) -> Result<Self, AgentError> {
        let adam = OptimKind::Adam { eps: cfg.adam_eps };
        Self::new_as(Algo::Ppo, adam, env_id, cfg, seed, total_steps, flip_reward)
    }

    /// A fresh run named `algo` with optimiser `optim` (A2C uses RMSprop).
    pub(crate) fn new_as(
        algo: Algo,
        optim: OptimKind,
        env_id: &str,
        cfg: PpoConfig,
        seed: u64,
        total_steps: u64,
        flip_reward: bool,
    ) -> Result<Self, AgentError> {
        cfg.validate()?;
        let pool = EnvPool::new(env_id, cfg.num_envs, seed)?;
        Self::with_pool(
            algo,
            optim,
            env_id,
            pool,
            cfg,
            seed,
            total_steps,
            flip_reward,
        )
    }

    /// A fresh PPO run of `total_steps` on envs built by `factory` (an MDP with no registry
    /// id, such as the learned adversary's), named `name` in logs and checkpoints.
    ///
    /// Checkpoints of such a run save as usual, but [`Ppo::resume`] rebuilds envs from the
    /// registry, so it cannot resume them (it fails with an unknown-env error naming `name`).
    ///
    /// # Errors
    /// A bad config, or an env no network takes.
    pub fn from_factory(
        name: &str,
        factory: &crate::rollout::EnvFactory,
        cfg: PpoConfig,
        seed: u64,
        total_steps: u64,
    ) -> Result<Self, AgentError> {
        cfg.validate()?;
        let pool = EnvPool::from_factory(factory, cfg.num_envs, seed);
        let adam = OptimKind::Adam { eps: cfg.adam_eps };
        Self::with_pool(Algo::Ppo, adam, name, pool, cfg, seed, total_steps, false)
    }

    #[allow(clippy::too_many_arguments)] // the run's identity, one field each
    fn with_pool(
        algo: Algo,
        optim: OptimKind,
        env_id: &str,
        pool: EnvPool,
        cfg: PpoConfig,
        seed: u64,
        total_steps: u64,
        flip_reward: bool,
    ) -> Result<Self, AgentError> {
        let space = pool.action_space().clone();
        let (obs_dim, shape, first) = (pool.obs_dim(), pool.obs_shape(), pool.obs.clone());
        let id = LearnerId {
            algo,
            env_id,
            seed,
            total_steps,
            flip_reward,
        };
        let mut ppo = Self::learner(id, optim, &space, &shape, &first, cfg)?;
        ppo.pool = pool;
        debug_assert_eq!(ppo.obs_dim, obs_dim);
        Ok(ppo)
    }

    /// A fresh learner without envs: observations of `obs_shape` (the first batch `first`,
    /// for the normaliser), actions in `space`. Its rollouts are driven through
    /// [`Ppo::iterate_on`] by a trainer that owns the envs (ATLA's adversary).
    pub(crate) fn learner(
        id: LearnerId<'_>,
        optim: OptimKind,
        space: &Space,
        obs_shape: &[usize],
        first: &[Vec<f32>],
        cfg: PpoConfig,
    ) -> Result<Self, AgentError> {
        let LearnerId {
            algo,
            env_id,
            seed,
            total_steps,
            flip_reward,
        } = id;
        cfg.validate()?;
        let space = space.clone();
        let obs_dim = obs_shape.iter().product();
        let layout = Layout::for_env(obs_shape, &space, &cfg.network)
            .map_err(|reason| AgentError::unsupported(algo, env_id, reason))?;
        if cfg.norm_obs && !layout.arch().normalises() {
            return Err(AgentError::Config {
                field: "norm_obs",
                reason: "must be false for pixel observations (already in [0, 1]; attacks \
                         measure ε in pixel units)"
                    .into(),
            });
        }
        let dev = Dev::default();
        let net = AcNet::new(&layout, &dev, &mut stream_rng(seed, "init"));
        let mut obs_norm = ObsNormalizer::new(obs_dim, cfg.norm_obs);
        obs_norm.observe(first);
        Ok(Self {
            algo,
            optim: Optim::new(optim, cfg.learning_rate),
            reward_scaler: RewardScaler::new(cfg.num_envs, cfg.gamma, cfg.norm_reward),
            kind: ActKind::of(&space),
            env_id: env_id.to_string(),
            action_rng: stream_rng(seed, "exploration"),
            shuffle_rng: stream_rng(seed, "shuffle"),
            init_from: None,
            cfg,
            seed,
            flip_reward,
            total_steps,
            iteration: 0,
            global_step: 0,
            dev,
            net,
            obs_norm,
            pool: EnvPool::default(),
            space,
            obs_dim,
            sa: None,
        })
    }

    /// Adds `term` to every minibatch of this run, which is renamed after it.
    pub(crate) fn with_regulariser(mut self, term: Box<dyn Regulariser>) -> Self {
        self.algo = term.algo();
        self.sa = Some(term);
        self
    }

    /// The run renamed `algo` (a regulariser names the run after itself; PA-ATLA's victim
    /// carries SA-PPO's but is PA-ATLA-PPO's).
    pub(crate) fn renamed(mut self, algo: Algo) -> Self {
        self.algo = algo;
        self
    }

    /// The run's seed.
    pub(crate) fn seed(&self) -> u64 {
        self.seed
    }

    /// The run's algorithm name.
    pub fn algo(&self) -> Algo {
        self.algo
    }

    /// Resumes the run saved in checkpoint `dir`.
    ///
    /// # Errors
    /// A missing or corrupt state file, or an env error during replay.
    pub fn resume(dir: &Path) -> Result<Self, AgentError> {
        match Self::resume_parts(dir)? {
            (ppo, None) => Ok(ppo),
            (ppo, Some(_)) => Err(crate::CheckpointError::WrongAlgo {
                path: dir.to_path_buf(),
                expected: "ppo or a2c (an sa-ppo run resumes with sappo::resume)".into(),
                found: ppo.algo.to_string(),
            }
            .into()),
        }
    }

    /// The run saved in checkpoint `dir` without its regulariser, and the regulariser's
    /// saved state, for its module to attach again.
    ///
    /// # Errors
    /// As [`Ppo::resume`].
    pub(crate) fn resume_parts(
        dir: &Path,
    ) -> Result<(Self, Option<serde_json::Value>), AgentError> {
        let (meta, policy) = checkpoint::load(dir)?;
        let mut st: PpoState = checkpoint::read_state(dir, &meta, |s: &PpoState| s.global_step)?;
        let Net::ActorCritic(net) = policy.net else {
            return Err(crate::CheckpointError::WrongAlgo {
                path: dir.to_path_buf(),
                expected: "ppo, a2c or sa-ppo".into(),
                found: meta.algo.to_string(),
            }
            .into());
        };
        let pool = st.restore_pool()?;
        let sa = st.sa.take();
        Ok((Self::from_state(meta.algo, st, net, policy.dev, pool), sa))
    }

    /// The run in state `st` with network `net` and envs `pool` (restored by the caller).
    pub(crate) fn from_state(
        algo: Algo,
        st: PpoState,
        net: AcNet,
        dev: Dev,
        pool: EnvPool,
    ) -> Self {
        let space = match pool.len() {
            0 => st.space.as_ref().map(SpaceMeta::space),
            _ => Some(pool.action_space().clone()),
        }
        .expect("a saved learner without envs records its action space");
        Self {
            algo,
            kind: ActKind::of(&space),
            obs_dim: st.obs_norm.rms.mean.len(),
            space,
            pool,
            dev,
            net,
            // Attached again by its module ([`Ppo::resume_parts`]).
            sa: None,
            cfg: st.config,
            env_id: st.env,
            seed: st.seed,
            flip_reward: st.flip_reward,
            total_steps: st.total_steps,
            iteration: st.iteration,
            global_step: st.global_step,
            optim: st.optim,
            obs_norm: st.obs_norm,
            reward_scaler: st.reward_scaler,
            action_rng: st.action_rng.rng(),
            shuffle_rng: st.shuffle_rng.rng(),
            init_from: st.init_from,
        }
    }

    /// A run of `total_steps` env steps that starts from the trained network in `source`
    /// instead of a fresh one (`feint train --init-from`, resolved by
    /// [`crate::run::fine_tune`], which knows what each algorithm's checkpoint holds): the
    /// paper's stage 1 as its code runs it, where π⁻ is the victim fine-tuned on `−r`
    /// (`flip_reward`).
    ///
    /// Taken from `source`: actor and critic weights, the observation normaliser (which keeps
    /// updating, as in the reference), and, when the checkpoint kept its training state, the
    /// trainer config, optimiser moments and reward normaliser; otherwise its config from
    /// `meta.json` and a fresh optimiser of `source.optim` and reward normaliser. The envs,
    /// the generators and the step count start afresh from `seed`.
    ///
    /// A budget shorter than one rollout is one update on a `total_steps`-step rollout (so
    /// "1,000 env steps" means 1,000, not one 2,048-step rollout), split into the divisor of
    /// the rollout closest to the configured minibatch size.
    ///
    /// # Errors
    /// An invalid config, or an env error.
    pub(crate) fn fine_tuned(
        source: FineTuneSource,
        seed: u64,
        total_steps: u64,
        flip_reward: bool,
    ) -> Result<Self, AgentError> {
        let FineTuneSource {
            meta,
            net,
            dev,
            trained,
            init_from,
        } = source;
        let (mut cfg, optim, obs_norm, reward_scaler) = match trained {
            Trained::State(st) => (st.config, Ok(st.optim), st.obs_norm, Some(st.reward_scaler)),
            Trained::Config { config, optim } => (config, Err(optim), meta.obs_norm.clone(), None),
        };
        fit_rollout_to_budget(&mut cfg, total_steps);
        cfg.validate()?;
        let mut optim = optim.unwrap_or_else(|kind| Optim::new(kind, cfg.learning_rate));
        // A kept optimiser's rate is where its own run left it (annealed toward 0); this run
        // starts its schedule at its config's rate, as a fresh optimiser does.
        optim.lr = cfg.learning_rate;
        let pool = EnvPool::new(&meta.env, cfg.num_envs, seed)?;
        let space = pool.action_space().clone();
        let mut obs_norm = obs_norm;
        obs_norm.frozen = false;
        obs_norm.observe(&pool.obs);
        let algo = meta.algo.fine_tuned_with().unwrap_or(Algo::Ppo);
        Ok(Self {
            algo,
            reward_scaler: reward_scaler
                .unwrap_or_else(|| RewardScaler::new(cfg.num_envs, cfg.gamma, cfg.norm_reward)),
            kind: ActKind::of(&space),
            obs_dim: pool.obs_dim(),
            space,
            pool,
            dev,
            net,
            env_id: meta.env,
            action_rng: stream_rng(seed, "exploration"),
            shuffle_rng: stream_rng(seed, "shuffle"),
            init_from: Some(init_from),
            sa: None,
            cfg,
            seed,
            flip_reward,
            total_steps,
            iteration: 0,
            global_step: 0,
            optim,
            obs_norm,
        })
    }

    /// The checkpoint this run was fine-tuned from, if any.
    pub fn init_from(&self) -> Option<&InitFrom> {
        self.init_from.as_ref()
    }
}

/// Shrinks `cfg`'s rollout to `total_steps` when the budget is shorter than one rollout: one
/// update on exactly the budget, in the number of minibatches that divides it and comes closest
/// to the configured minibatch size.
fn fit_rollout_to_budget(cfg: &mut PpoConfig, total_steps: u64) {
    if total_steps >= cfg.batch_size() as u64 {
        return;
    }
    let want_mb = cfg.minibatch_size().max(1);
    cfg.num_steps = (total_steps as usize / cfg.num_envs).max(1);
    let batch = cfg.batch_size();
    cfg.num_minibatches = (1..=batch)
        .filter(|d| batch % d == 0)
        .min_by_key(|d| (batch / d).abs_diff(want_mb))
        .unwrap_or(1);
}

impl Trainer for Ppo {
    fn global_step(&self) -> u64 {
        self.global_step
    }
    fn total_steps(&self) -> u64 {
        self.total_steps
    }

    fn iterate(&mut self) -> Result<IterLog, AgentError> {
        let mut pool = std::mem::take(&mut self.pool);
        let log = self.iterate_on(&mut pool);
        self.pool = pool;
        log
    }

    fn policy(&self) -> NetPolicy {
        NetPolicy::new(
            format!("{}:{}", self.algo, self.env_id),
            self.obs_dim,
            self.space.clone(),
            self.obs_norm.clone(),
            Net::ActorCritic(self.net.clone()),
            self.dev.clone(),
        )
    }

    fn save(&self, dir: &Path, eval: Option<EvalStats>) -> Result<(), AgentError> {
        let net = Net::ActorCritic(self.net.clone());
        let state = SaveFile::json(checkpoint::STATE_FILE, &self.state());
        let weights = SaveFile::net(checkpoint::WEIGHTS_FILE, &net);
        Ok(checkpoint::save(
            dir,
            &self.meta(eval),
            vec![weights, state],
        )?)
    }
}

impl Ppo {
    /// The checkpoint metadata of the run now (`eval` at save time, if run).
    pub(crate) fn meta(&self, eval: Option<EvalStats>) -> CheckpointMeta {
        let config = match &self.sa {
            None => serde_json::to_value(&self.cfg).expect("configs serialise"),
            Some(sa) => sa.config(&self.cfg),
        };
        CheckpointMeta {
            format: checkpoint::FORMAT,
            algo: self.algo,
            env: self.env_id.clone(),
            obs_dim: self.obs_dim,
            action_space: SpaceMeta::of(&self.space),
            network: NetworkMeta::of(self.algo, &self.net.layout()),
            obs_norm: self.obs_norm.clone(),
            seed: self.seed,
            steps: self.global_step,
            flip_reward: self.flip_reward,
            eval,
            crate_version: env!("CARGO_PKG_VERSION").into(),
            config,
            files: Default::default(),
            init_from: self.init_from.clone(),
        }
    }

    /// Everything `--resume` needs besides the weights.
    pub(crate) fn state(&self) -> PpoState {
        PpoState {
            config: self.cfg.clone(),
            env: self.env_id.clone(),
            seed: self.seed,
            flip_reward: self.flip_reward,
            total_steps: self.total_steps,
            iteration: self.iteration,
            global_step: self.global_step,
            optim: self.optim.clone(),
            obs_norm: self.obs_norm.clone(),
            reward_scaler: self.reward_scaler.clone(),
            pool: self.pool.state(),
            action_rng: RngState::of(&self.action_rng),
            shuffle_rng: RngState::of(&self.shuffle_rng),
            sa: self.sa.as_ref().map(|sa| sa.saved()),
            space: (self.pool.len() == 0).then(|| SpaceMeta::of(&self.space)),
            init_from: self.init_from.clone(),
        }
    }
}
