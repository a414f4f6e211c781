//! What every trainer shares: the [`Algo`] names, the [`Trainer`] interface the CLI drives
//! (one iteration at a time, so checkpoints fall on iteration boundaries), saved RNG states,
//! and deterministic evaluation.

use crate::{AgentError, Policy};
use feint_envs::SeedStream;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A training algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// Proximal policy optimisation ([`crate::ppo`]).
    Ppo,
    /// Advantage actor-critic ([`crate::a2c`]).
    A2c,
    /// Double DQN ([`crate::dqn`]).
    Dqn,
    /// SA-PPO: PPO with the state-adversarial smoothness regulariser ([`crate::sappo`]).
    /// `sa_ppo` in RON configs, whose identifiers cannot hold a dash.
    #[serde(rename = "sa-ppo", alias = "sa_ppo")]
    SaPpo,
    /// ATLA-PPO: PPO trained alternately with a learned adversary ([`crate::atla`]).
    /// `atla_ppo` in RON configs.
    #[serde(rename = "atla-ppo", alias = "atla_ppo")]
    AtlaPpo,
    /// PA-ATLA-PPO: SA-PPO trained alternately with a PA-AD adversary, a learned director
    /// whose directions an FGSM actor realises ([`crate::atla`], [`crate::pa_atla`]).
    /// `pa_atla_ppo` in RON configs.
    #[serde(rename = "pa-atla-ppo", alias = "pa_atla_ppo")]
    PaAtlaPpo,
}

impl Algo {
    /// Every algorithm, in the order `--help` lists them.
    pub const ALL: [Algo; 6] = [
        Algo::Ppo,
        Algo::A2c,
        Algo::Dqn,
        Algo::SaPpo,
        Algo::AtlaPpo,
        Algo::PaAtlaPpo,
    ];

    /// The lowercase name (`ppo`, `a2c`, `dqn`, `sa-ppo`, `atla-ppo`, `pa-atla-ppo`).
    pub fn name(self) -> &'static str {
        match self {
            Algo::Ppo => "ppo",
            Algo::A2c => "a2c",
            Algo::Dqn => "dqn",
            Algo::SaPpo => "sa-ppo",
            Algo::AtlaPpo => "atla-ppo",
            Algo::PaAtlaPpo => "pa-atla-ppo",
        }
    }

    /// The algorithm that fine-tunes a checkpoint trained with `self` (`--init-from`): the
    /// defences' π⁻ is plain PPO on −r (the defence belongs to the victim, not to π⁻); DQN
    /// has no policy head to fine-tune.
    pub fn fine_tuned_with(self) -> Option<Algo> {
        match self {
            Algo::Ppo | Algo::SaPpo | Algo::AtlaPpo | Algo::PaAtlaPpo => Some(Algo::Ppo),
            Algo::A2c => Some(Algo::A2c),
            Algo::Dqn => None,
        }
    }
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Algo {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Algo::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| {
                let valid: Vec<&str> = Algo::ALL.iter().map(|a| a.name()).collect();
                format!("unknown algo `{s}`; valid: {}", valid.join(", "))
            })
    }
}

/// What one training iteration reports.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IterLog {
    /// Env steps taken so far (all sub-envs).
    pub global_step: u64,
    /// Episodes that ended in this iteration: `(global_step at the end, env return, length)`.
    /// Returns are the env's own rewards, even under `--flip-reward`.
    pub episodes: Vec<(u64, f64, usize)>,
    /// CleanRL-keyed metrics (`losses/value_loss`, `charts/learning_rate`, …).
    pub metrics: Vec<(&'static str, f64)>,
}

/// A trainer the CLI can drive, checkpoint and resume.
pub trait Trainer {
    /// Runs one iteration (rollout and update for PPO/A2C; a block of steps for DQN).
    ///
    /// # Errors
    /// An env error.
    fn iterate(&mut self) -> Result<IterLog, AgentError>;
    /// Env steps taken so far.
    fn global_step(&self) -> u64;
    /// Total env steps this run is configured for.
    fn total_steps(&self) -> u64;
    /// A frozen copy of the current policy.
    fn policy(&self) -> crate::NetPolicy;
    /// Writes a checkpoint (weights, metadata with `eval`, and the state to resume from).
    ///
    /// # Errors
    /// An I/O error.
    fn save(&self, dir: &Path, eval: Option<EvalStats>) -> Result<(), AgentError>;
}

/// The reward a trainer learns from, given the env's reward `r`: negated under
/// `--flip-reward` (stage 1 of the two-stage attack), then, with `clip`, reduced to its sign
/// (the Atari wrappers' `ClipRewardEnv`, which SB3's and CleanRL's Atari runs use). Flipping
/// and clipping commute. Episode returns in logs and evaluations stay the env's own.
pub(crate) fn training_reward(r: f64, flip: bool, clip: bool) -> f64 {
    let r = if flip { -r } else { r };
    if clip {
        // `signum` maps 0.0 to 1.0; a zero reward must stay zero.
        if r > 0.0 {
            1.0
        } else if r < 0.0 {
            -1.0
        } else {
            0.0
        }
    } else {
        r
    }
}

/// Deterministic evaluation results.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalStats {
    /// Mean undiscounted return.
    pub mean: f64,
    /// Population standard deviation of the returns.
    pub std: f64,
    /// Number of episodes.
    pub episodes: usize,
}

/// Runs `episodes` deterministic episodes (argmax / mean action) of `policy` on env `env_id`;
/// episode `k` is reset with [`SeedStream::eval_episodes`]`(seed).get(k)`, the episodes
/// `feint_attacks::evaluate` plays for the same seed.
///
/// # Errors
/// An unknown env or a rejected action.
pub fn evaluate_policy(
    policy: &dyn Policy,
    env_id: &str,
    episodes: usize,
    seed: u64,
) -> Result<(EvalStats, Vec<f64>), AgentError> {
    check_episodes(episodes).map_err(|reason| AgentError::Config {
        field: "episodes",
        reason,
    })?;
    let mut env = feint_envs::make(env_id)?;
    let seeds = SeedStream::eval_episodes(seed);
    let mut returns = Vec::with_capacity(episodes);
    for k in 0..episodes {
        let mut obs = env.reset(seeds.get(k as u64));
        let mut ret = 0.0;
        loop {
            let s = env.step(&policy.act(&obs))?;
            ret += s.reward;
            if s.done() {
                break;
            }
            obs = s.obs;
        }
        returns.push(ret);
    }
    Ok((stats(&returns), returns))
}

/// The most episodes one evaluation runs: returns are kept per episode, and a count past this
/// is a typo (or `usize::MAX`), not a measurement anyone can wait for.
pub const MAX_EPISODES: usize = 1_000_000;

/// Checks an evaluation's episode count: zero episodes have no mean (it would print as
/// `-0 ± -0` and could be bolded as a table's lowest), and see [`MAX_EPISODES`].
///
/// # Errors
/// What is wrong and the valid range.
pub fn check_episodes(episodes: usize) -> Result<(), String> {
    if (1..=MAX_EPISODES).contains(&episodes) {
        Ok(())
    } else {
        Err(format!(
            "{episodes} episodes; an evaluation needs 1..={MAX_EPISODES}"
        ))
    }
}

/// Mean and population std of `x`.
pub(crate) fn stats(x: &[f64]) -> EvalStats {
    let n = x.len().max(1) as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    EvalStats {
        mean,
        std: var.sqrt(),
        episodes: x.len(),
    }
}

/// A ChaCha8 generator's exact position, for checkpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct RngState {
    seed: Vec<u8>,
    stream: u64,
    word_pos: String,
}

impl RngState {
    pub(crate) fn of(rng: &ChaCha8Rng) -> Self {
        Self {
            seed: rng.get_seed().to_vec(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }
    pub(crate) fn rng(&self) -> ChaCha8Rng {
        let mut seed = [0u8; 32];
        seed.copy_from_slice(&self.seed);
        let mut r = ChaCha8Rng::from_seed(seed);
        r.set_stream(self.stream);
        r.set_word_pos(self.word_pos.parse().expect("saved word position"));
        r
    }
}

/// The generator of stream `name` of experiment seed `seed`.
pub(crate) fn stream_rng(seed: u64, name: &str) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(feint_envs::derive_seed(seed, name, 0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn rng_state_round_trips_mid_stream() {
        let mut r = stream_rng(3, "x");
        for _ in 0..17 {
            r.gen::<u32>();
        }
        let saved: RngState =
            serde_json::from_str(&serde_json::to_string(&RngState::of(&r)).unwrap()).unwrap();
        let mut q = saved.rng();
        for _ in 0..100 {
            assert_eq!(r.gen::<u64>(), q.gen::<u64>());
        }
    }

    #[test]
    fn training_reward_flips_then_clips_to_the_sign() {
        let cases = [
            // (r, flip, clip, expected)
            (30.0, false, false, 30.0),
            (30.0, true, false, -30.0),
            (30.0, false, true, 1.0),
            (30.0, true, true, -1.0),
            (-0.25, false, true, -1.0),
            (-0.25, true, true, 1.0),
            (0.0, false, true, 0.0),
            (0.0, true, true, 0.0),
        ];
        for (r, flip, clip, want) in cases {
            assert_eq!(
                training_reward(r, flip, clip),
                want,
                "r={r} flip={flip} clip={clip}"
            );
        }
    }

    #[test]
    fn only_the_pixel_presets_clip_rewards() {
        use crate::{a2c::A2cConfig, dqn::DqnConfig, ppo::PpoConfig};
        assert!(PpoConfig::pixels().clip_reward);
        assert!(A2cConfig::pixels().as_ppo().clip_reward);
        assert!(DqnConfig::pixels().clip_reward);
        assert!(!PpoConfig::default().clip_reward && !PpoConfig::discrete().clip_reward);
        assert!(!A2cConfig::default().as_ppo().clip_reward);
        assert!(!DqnConfig::cartpole().clip_reward);
    }
}
