//! The trainers' vector env: `n` envs in lockstep with same-step auto-reset (the semantics of
//! [`feint_envs::VecEnv`]), whose state can be saved and restored by replay, so that
//! `--resume` continues an interrupted run bit for bit.
//!
//! Episode `k` of slot `i` is reset with `SeedStream(seed, "train-env").child(i).get(k)`; the
//! saved state is the episode counters and the actions of each running episode, which are
//! replayed on restore (envs are deterministic given seed and actions).

use crate::AgentError;
use feint_envs::{Action, Env, EpisodeRecord, SeedStream, Space, Step, VecStep};
use serde::{Deserialize, Serialize};

/// A serialisable action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) enum SavedAction {
    D(usize),
    C(Vec<f32>),
}

impl From<&Action> for SavedAction {
    fn from(a: &Action) -> Self {
        match a {
            Action::Discrete(i) => SavedAction::D(*i),
            Action::Continuous(v) => SavedAction::C(v.clone()),
        }
    }
}

impl From<&SavedAction> for Action {
    fn from(a: &SavedAction) -> Self {
        match a {
            SavedAction::D(i) => Action::Discrete(*i),
            SavedAction::C(v) => Action::Continuous(v.clone()),
        }
    }
}

/// What [`EnvPool::restore`] needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct EnvPoolState {
    episode: Vec<u64>,
    history: Vec<Vec<SavedAction>>,
}

/// Builds one env; what `EnvPool::from_factory` and `Ppo::from_factory` take.
pub type EnvFactory = dyn Fn() -> Box<dyn Env> + Send + Sync;

/// `n` envs stepped together (the default pool has none: a learner whose rollouts another
/// trainer drives, as ATLA's adversary, holds one).
#[derive(Default)]
pub(crate) struct EnvPool {
    envs: Vec<Box<dyn Env>>,
    seeds: Vec<SeedStream>,
    episode: Vec<u64>,
    history: Vec<Vec<SavedAction>>,
    ret: Vec<f64>,
    len: Vec<usize>,
    /// The observation each slot acts on next.
    pub obs: Vec<Vec<f32>>,
}

impl EnvPool {
    /// `n` copies of env `env_id`, reset.
    pub fn new(env_id: &str, n: usize, seed: u64) -> Result<Self, AgentError> {
        let envs = (0..n)
            .map(|_| feint_envs::make(env_id))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self::from_envs(envs, seed))
    }

    /// `n` envs built by `factory` (e.g. an env wrapping a victim, which has no registry id),
    /// reset with the same seed streams as [`EnvPool::new`].
    pub fn from_factory(factory: &EnvFactory, n: usize, seed: u64) -> Self {
        Self::from_envs((0..n).map(|_| factory()).collect(), seed)
    }

    /// The pool of `envs`, each reset from its own child of the `train-env` seed stream.
    fn from_envs(envs: Vec<Box<dyn Env>>, seed: u64) -> Self {
        let n = envs.len();
        let root = SeedStream::new(seed, "train-env");
        let mut pool = Self {
            seeds: (0..n).map(|i| root.child(&i.to_string())).collect(),
            envs,
            episode: vec![0; n],
            history: vec![Vec::new(); n],
            ret: vec![0.0; n],
            len: vec![0; n],
            obs: vec![Vec::new(); n],
        };
        for i in 0..n {
            pool.obs[i] = pool.reset_slot(i);
        }
        pool
    }

    fn reset_slot(&mut self, i: usize) -> Vec<f32> {
        let seed = self.seeds[i].get(self.episode[i]);
        self.episode[i] += 1;
        self.ret[i] = 0.0;
        self.len[i] = 0;
        self.history[i].clear();
        self.envs[i].reset(seed)
    }

    /// Number of slots.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// The action space.
    pub fn action_space(&self) -> &Space {
        self.envs[0].action_space()
    }

    /// The observation length.
    pub fn obs_dim(&self) -> usize {
        self.envs[0].observation_space().len()
    }

    /// The observation shape (`[n]` for vectors, `[c, h, w]` for frames).
    pub fn obs_shape(&self) -> Vec<usize> {
        self.envs[0].observation_space().shape.clone()
    }

    /// Steps every slot, auto-resetting those that end; updates [`EnvPool::obs`].
    pub fn step(&mut self, actions: &[Action]) -> Result<Vec<VecStep>, AgentError> {
        let mut out = Vec::with_capacity(actions.len());
        for (i, a) in actions.iter().enumerate() {
            let Step {
                obs,
                reward,
                terminated,
                truncated,
            } = self.envs[i].step(a)?;
            self.history[i].push(a.into());
            self.ret[i] += reward;
            self.len[i] += 1;
            let (next, final_obs, episode) = if terminated || truncated {
                let rec = EpisodeRecord {
                    ret: self.ret[i],
                    len: self.len[i],
                };
                (self.reset_slot(i), Some(obs), Some(rec))
            } else {
                (obs, None, None)
            };
            self.obs[i] = next.clone();
            out.push(VecStep {
                obs: next,
                reward,
                terminated,
                truncated,
                final_obs,
                episode,
            });
        }
        Ok(out)
    }

    /// The state to save.
    pub fn state(&self) -> EnvPoolState {
        EnvPoolState {
            episode: self.episode.clone(),
            history: self.history.clone(),
        }
    }

    /// Rebuilds a pool in `state` by resetting each slot's running episode and replaying its
    /// actions.
    pub fn restore(
        env_id: &str,
        n: usize,
        seed: u64,
        state: &EnvPoolState,
    ) -> Result<Self, AgentError> {
        let mut pool = Self::new(env_id, n, seed)?;
        for i in 0..n {
            pool.episode[i] = state.episode[i] - 1;
            pool.obs[i] = pool.reset_slot(i);
            for a in &state.history[i] {
                let s = pool.envs[i].step(&Action::from(a))?;
                pool.history[i].push(a.clone());
                pool.ret[i] += s.reward;
                pool.len[i] += 1;
                pool.obs[i] = s.obs;
            }
        }
        Ok(pool)
    }
}

/// What a PPO rollout steps: `len()` slots in lockstep, the observation each acts on next
/// (before the learner's own normaliser), and a step that maps the learner's actions to the
/// slots' transitions. [`EnvPool`] is the plain case; ATLA's two phases wrap one pool (the
/// victim's rollout sees the adversary's perturbation, the adversary's rollout steps the env
/// with the victim's actions).
pub(crate) trait RolloutEnv {
    /// Number of slots.
    fn len(&self) -> usize;
    /// The observation each slot acts on next.
    fn obs(&self) -> &[Vec<f32>];
    /// Steps every slot with `actions` (one per slot), auto-resetting those that end.
    fn step(&mut self, actions: &[Action]) -> Result<Vec<VecStep>, AgentError>;
    /// Rewrites the learner's prepared (normalised, padded) input rows, `width` floats each,
    /// before it acts on and stores them; the identity by default.
    fn perturb(&mut self, _rows: &mut [f32], _width: usize) -> Result<(), AgentError> {
        Ok(())
    }
}

impl RolloutEnv for EnvPool {
    fn len(&self) -> usize {
        self.envs.len()
    }
    fn obs(&self) -> &[Vec<f32>] {
        &self.obs
    }
    fn step(&mut self, actions: &[Action]) -> Result<Vec<VecStep>, AgentError> {
        EnvPool::step(self, actions)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn restore_reproduces_the_running_episodes() {
        let mut a = EnvPool::new("cartpole", 3, 5).unwrap();
        for t in 0..40 {
            let acts: Vec<Action> = (0..3).map(|i| Action::Discrete((t + i) % 2)).collect();
            a.step(&acts).unwrap();
        }
        let mut b = EnvPool::restore("cartpole", 3, 5, &a.state()).unwrap();
        assert_eq!(a.obs, b.obs);
        for t in 0..100 {
            let acts: Vec<Action> = (0..3).map(|i| Action::Discrete((t * 7 + i) % 2)).collect();
            assert_eq!(a.step(&acts).unwrap(), b.step(&acts).unwrap());
        }
    }
}
