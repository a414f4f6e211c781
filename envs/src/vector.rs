//! Vector envs: `n` copies stepped in lockstep with same-step auto-reset.
//!
//! When a sub-env's episode ends, [`VecStep::final_obs`] holds its last observation (the one
//! to bootstrap from on truncation), `obs` already holds the next episode's first observation,
//! and [`VecStep::episode`] the finished episode's return and length. Episode `k` of slot `i`
//! is reset with seed `SeedStream(seed, "vec-env").child(i).get(k)`, so runs are reproducible.

use crate::{Action, Env, EnvError, SeedStream, Space, Step};

/// A finished episode's totals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeRecord {
    /// Undiscounted return.
    pub ret: f64,
    /// Number of steps.
    pub len: usize,
}

/// One sub-env's result of [`VecEnv::step`].
#[derive(Debug, Clone, PartialEq)]
pub struct VecStep {
    /// The observation to act on next (a fresh episode's first one after an end).
    pub obs: Vec<f32>,
    /// The transition's reward.
    pub reward: f64,
    /// The transition ended in a terminal state.
    pub terminated: bool,
    /// The transition was truncated.
    pub truncated: bool,
    /// The last observation of the finished episode, when it ended.
    pub final_obs: Option<Vec<f32>>,
    /// Totals of the finished episode, when it ended.
    pub episode: Option<EpisodeRecord>,
}

/// `n` envs stepped together.
pub struct VecEnv {
    envs: Vec<Box<dyn Env>>,
    seeds: Vec<SeedStream>,
    episode: Vec<u64>,
    ret: Vec<f64>,
    len: Vec<usize>,
}

impl VecEnv {
    /// Wraps `envs` (at least one, all with the same spaces).
    ///
    /// # Panics
    /// If `envs` is empty or their spaces differ.
    pub fn new(envs: Vec<Box<dyn Env>>, seed: u64) -> Self {
        assert!(!envs.is_empty(), "VecEnv::new: no envs");
        for e in &envs[1..] {
            assert!(
                e.observation_space() == envs[0].observation_space()
                    && e.action_space() == envs[0].action_space(),
                "VecEnv::new: sub-envs have different spaces"
            );
        }
        let root = SeedStream::new(seed, "vec-env");
        let n = envs.len();
        Self {
            seeds: (0..n).map(|i| root.child(&i.to_string())).collect(),
            envs,
            episode: vec![0; n],
            ret: vec![0.0; n],
            len: vec![0; n],
        }
    }

    /// Number of sub-envs.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Always false (at least one sub-env).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The shared action space.
    pub fn action_space(&self) -> &Space {
        self.envs[0].action_space()
    }

    /// The shared observation length.
    pub fn obs_dim(&self) -> usize {
        self.envs[0].observation_space().len()
    }

    /// The sub-envs (e.g. to render one).
    pub fn envs(&self) -> &[Box<dyn Env>] {
        &self.envs
    }

    /// Resets every sub-env with its next episode seed; returns the first observations.
    pub fn reset(&mut self) -> Vec<Vec<f32>> {
        (0..self.envs.len()).map(|i| self.reset_slot(i)).collect()
    }

    fn reset_slot(&mut self, i: usize) -> Vec<f32> {
        let seed = self.seeds[i].get(self.episode[i]);
        self.episode[i] += 1;
        self.ret[i] = 0.0;
        self.len[i] = 0;
        self.envs[i].reset(seed)
    }

    /// Steps sub-env `i` with `actions[i]`, auto-resetting those that end.
    ///
    /// # Errors
    /// The first sub-env's [`EnvError`] for a bad action.
    ///
    /// # Panics
    /// If `actions.len() != self.len()`.
    pub fn step(&mut self, actions: &[Action]) -> Result<Vec<VecStep>, EnvError> {
        assert_eq!(
            actions.len(),
            self.envs.len(),
            "VecEnv::step: one action per env"
        );
        let mut out = Vec::with_capacity(actions.len());
        for (i, a) in actions.iter().enumerate() {
            let Step {
                obs,
                reward,
                terminated,
                truncated,
            } = self.envs[i].step(a)?;
            self.ret[i] += reward;
            self.len[i] += 1;
            let (obs, final_obs, episode) = if terminated || truncated {
                let record = EpisodeRecord {
                    ret: self.ret[i],
                    len: self.len[i],
                };
                (self.reset_slot(i), Some(obs), Some(record))
            } else {
                (obs, None, None)
            };
            out.push(VecStep {
                obs,
                reward,
                terminated,
                truncated,
                final_obs,
                episode,
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::make;

    #[test]
    fn auto_reset_reports_final_obs_and_episode_totals() {
        let envs: Vec<Box<dyn Env>> = vec![
            make("gridworld-prop1").unwrap(),
            make("gridworld-prop1").unwrap(),
        ];
        let mut v = VecEnv::new(envs, 0);
        let first = v.reset();
        assert_eq!(first, vec![vec![0.0, 0.0]; 2]);
        // Slot 0 walks the optimal path (right, right, down, right, right, up); slot 1 bumps up.
        let plan = [1, 1, 2, 1, 1, 0];
        for (t, &a) in plan.iter().enumerate() {
            let out = v.step(&[Action::Discrete(a), Action::Discrete(0)]).unwrap();
            assert!(out[1].episode.is_none());
            if t < 5 {
                assert!(out[0].final_obs.is_none());
            } else {
                assert!(out[0].terminated && !out[0].truncated);
                assert_eq!(
                    out[0].final_obs.as_deref(),
                    Some(&[0.0, 4.0][..]),
                    "the red cell"
                );
                assert_eq!(out[0].obs, vec![0.0, 0.0], "already reset");
                assert_eq!(out[0].episode, Some(EpisodeRecord { ret: 1.0, len: 6 }));
            }
        }
        // Slot 1 is truncated by the 50-step limit, then reset.
        let mut truncated_at = None;
        for t in 6..60 {
            let out = v.step(&[Action::Discrete(0), Action::Discrete(0)]).unwrap();
            if out[1].truncated {
                truncated_at = Some(t + 1);
                assert_eq!(out[1].episode, Some(EpisodeRecord { ret: 0.0, len: 50 }));
                break;
            }
        }
        assert_eq!(truncated_at, Some(50));
    }
}
