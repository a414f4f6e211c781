//! The experiment's unit of work: evaluate one victim under one attack at one ε for a number
//! of seeded episodes ([`EvalCell`]). Every table and figure is assembled from these, through
//! the cached [`crate::runner`].
//!
//! A cell's cache key covers everything its numbers depend on: env, attack spec (ε, norm,
//! optimiser, parameters), episodes, seed, the learned attacks' training budgets, the code
//! version, and the *content* of the victim and deceptive checkpoints (SHA-256 of their
//! files) and of a learned attack's zoo artifact ([`ArtifactRef`]), so retraining a zoo policy
//! or artifact invalidates exactly the cells that used it. The vector width (`batch`) is not
//! in the key: results do not depend on it (tested in feint-attacks).
//!
//! A learned attack's cell loads its trained part from the zoo when [`EvalCell::artifact`]
//! names one ([`crate::artifacts`]), and otherwise trains it in the cell; both give the same
//! numbers (the zoo trains on the cell's own seed stream, [`attack_training_seed`]).

use crate::cache::sha256_hex;
use crate::runner::Cell;
use feint_agents::{checkpoint, Algo, Policy};
use feint_attacks::{
    build_trained, evaluate_env, Adversary, AttackName, AttackSpec, NoAttack, TrainedAttack,
    Training,
};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// A checkpoint, identified by content.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CheckpointRef {
    /// Its directory, to load it from. Not part of the cache key (the content hash is), so
    /// moving or cloning the repository elsewhere keeps cached results valid.
    #[serde(skip)]
    pub dir: PathBuf,
    /// The algorithm it was trained with.
    pub algo: Algo,
    /// SHA-256 over `meta.json` and the weights.
    pub sha256: String,
}

impl CheckpointRef {
    /// Hashes the checkpoint in `dir`.
    ///
    /// # Errors
    /// A missing or unreadable checkpoint file, naming it.
    pub fn of(dir: &Path, algo: Algo) -> Result<Self, String> {
        let mut bytes = Vec::new();
        for f in ["meta.json", "weights.safetensors"] {
            let p = dir.join(f);
            bytes.extend(std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))?);
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            algo,
            sha256: sha256_hex(&bytes),
        })
    }

    /// Loads it as a policy for `env`.
    ///
    /// # Errors
    /// A checkpoint error (wrong env or algo, corrupt files), as text.
    pub fn load(&self, env: &str) -> Result<Box<dyn Policy>, String> {
        checkpoint::load_policy(&self.dir, env, self.algo).map_err(|e| e.to_string())
    }
}

/// A learned attack's trained part in the zoo, identified by content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArtifactRef {
    /// Its directory, to load it from (not part of the cache key, as [`CheckpointRef::dir`]).
    #[serde(skip)]
    pub dir: PathBuf,
    /// SHA-256 of its `artifact.json`, which records the SHA-256 of every file it holds.
    pub sha256: String,
    /// Wall time its training took (seconds), from its metadata.
    #[serde(skip)]
    pub train_wall_secs: f64,
}

/// The seed a learned attack trains on for cells of seed `seed`: a stream of its own, separate
/// from the evaluation episodes'. The zoo trains its artifacts on it too.
pub fn attack_training_seed(seed: u64) -> u64 {
    feint_envs::derive_seed(seed, "attack-training", 0)
}

/// The estimated cost of training `spec`'s learned attack, in env steps of "Optimal"'s PPO
/// (0 for attacks that train nothing): "Optimal" trains a PPO adversary for `train_steps`;
/// PA-AD and the reachable two-stage attack too, with their FGSM/PGD inside every step
/// (`bench attacks`, 2048 hopper steps: 0.5 s for Optimal, 0.7 s with FGSM, 1.4 s with
/// PGD(10), i.e. 1 + calls/6); the Sarsa critic and the behaviour clone train for a fixed,
/// shorter while.
pub fn training_cost(spec: &AttackSpec) -> f64 {
    let steps = spec.train_steps.unwrap_or(20_480) as f64;
    match spec.attack {
        AttackName::Optimal => steps,
        ppo if ppo.trains_ppo() => steps * (1.0 + gradient_calls(spec) / 6.0),
        learned if learned.is_learned() => 5_000.0,
        _ => 0.0,
    }
}

/// Victim calls per attacked step of `spec`'s optimiser.
fn gradient_calls(spec: &AttackSpec) -> f64 {
    match spec.optimizer {
        feint_attacks::OptimizerName::Pgd => spec.steps as f64 + 2.0,
        feint_attacks::OptimizerName::Fgsm => 3.0,
    }
}

/// One evaluation: `victim` on `env` under `attack` (`None`: no noise).
#[derive(Debug, Clone, Serialize)]
pub struct EvalCell {
    /// Env id.
    pub env: String,
    /// The victim.
    pub victim: CheckpointRef,
    /// π⁻ for the two-stage attack.
    pub deceptive: Option<CheckpointRef>,
    /// The attack (`None`: the "No noise" row).
    pub attack: Option<AttackSpec>,
    /// Episodes.
    pub episodes: usize,
    /// Seed of the episodes and the attack's randomness.
    pub seed: u64,
    /// Episodes stepped in lockstep (the attack batches their observations).
    #[serde(skip)]
    pub batch: usize,
    /// The zoo artifact a learned attack loads instead of training (`None`: it trains here).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub artifact: Option<ArtifactRef>,
}

/// What one cell measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalResult {
    /// Return of every episode.
    pub returns: Vec<f64>,
    /// Length of every episode.
    pub lengths: Vec<usize>,
    /// Mean return.
    pub mean: f64,
    /// Population std of the returns.
    pub std: f64,
    /// Wall time inside the adversary per attacked step (µs; batched, so per observation).
    pub attack_us_per_step: f64,
    /// Fraction of steps attacked.
    pub attack_rate: f64,
    /// Wall time of the evaluation (seconds).
    pub eval_secs: f64,
    /// Wall time spent training the attack before evaluating (seconds; learned attacks; 0
    /// when it was loaded from the zoo).
    pub train_secs: f64,
    /// A learned attack loaded from its zoo artifact: that training's wall time (seconds),
    /// from the artifact's metadata. `None` when the cell trained it (or trains nothing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub artifact_train_secs: Option<f64>,
    /// Vector width used.
    pub batch: usize,
    /// How close the attacked victim came to a targeted attack's target (two-stage cells;
    /// `None` for the others), [`feint_attacks::TargetGap`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_gap: Option<feint_attacks::GapSummary>,
}

#[cfg(test)]
impl EvalResult {
    /// A result with these episode returns, their mean and population std, and nothing else
    /// measured (the tests of what reads results).
    pub(crate) fn of_returns(returns: &[f64]) -> Self {
        let n = returns.len() as f64;
        let mean = returns.iter().sum::<f64>() / n;
        EvalResult {
            returns: returns.to_vec(),
            lengths: vec![1; returns.len()],
            mean,
            std: (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt(),
            attack_us_per_step: 0.0,
            attack_rate: 1.0,
            eval_secs: 0.0,
            train_secs: 0.0,
            artifact_train_secs: None,
            batch: 1,
            target_gap: None,
        }
    }
}

impl EvalCell {
    /// The attack's label, e.g. `two-stage/pgd10`, or `none`.
    pub fn attack_label(&self) -> String {
        self.attack
            .as_ref()
            .map_or("none".into(), AttackSpec::label)
    }

    /// The cell's adversary; learned attacks load their zoo artifact or train here, on seed
    /// streams derived from the cell's seed but separate from its evaluation episodes.
    fn adversary(&self, victim: &Arc<dyn Policy>) -> Result<Box<dyn Adversary>, String> {
        let Some(spec) = &self.attack else {
            return Ok(Box::new(NoAttack::new()));
        };
        if let Some(a) = &self.artifact {
            return TrainedAttack::load(&a.dir, spec, victim.as_ref())
                .map(TrainedAttack::into_adversary)
                .map_err(|e| e.to_string());
        }
        let deceptive = match &self.deceptive {
            Some(d) => Some(d.load(&self.env)?),
            None => None,
        };
        let training = Training {
            env_id: &self.env,
            seed: attack_training_seed(self.seed),
            progress: false,
        };
        build_trained(spec, victim, deceptive, training).map_err(|e| e.to_string())
    }
}

impl Cell for EvalCell {
    type Output = EvalResult;

    fn kind(&self) -> &'static str {
        "eval"
    }

    fn label(&self) -> String {
        let eps = self.attack.as_ref().map_or(0.0, |a| a.eps);
        format!(
            "{} {} {} ε={eps}",
            self.env,
            self.victim.algo,
            self.attack_label()
        )
    }

    fn compute(&self) -> Result<EvalResult, String> {
        let victim: Arc<dyn Policy> = self.victim.load(&self.env)?.into();
        let t_train = Instant::now();
        let mut adversary = self.adversary(&victim)?;
        let (train_secs, artifact_train_secs) = match &self.artifact {
            Some(a) => (0.0, Some(a.train_wall_secs)),
            None => (t_train.elapsed().as_secs_f64(), None),
        };
        let batch = self.batch.clamp(1, self.episodes.max(1));
        let t = Instant::now();
        let s = evaluate_env(
            &self.env,
            batch,
            victim.as_ref(),
            adversary.as_mut(),
            self.episodes,
            self.seed,
        )
        .map_err(|e| e.to_string())?;
        Ok(EvalResult {
            mean: s.mean_return(),
            std: s.std_return(),
            attack_us_per_step: s.attack_us_per_step(),
            attack_rate: s.attack_rate(),
            eval_secs: t.elapsed().as_secs_f64(),
            train_secs,
            artifact_train_secs,
            batch,
            target_gap: s
                .target_gap
                .as_ref()
                .and_then(feint_attacks::TargetGap::summary),
            returns: s.returns,
            lengths: s.lengths,
        })
    }

    fn cost(&self) -> f64 {
        // Env steps × gradient calls per step, plus a learned attack's training; a pixel step
        // costs ≈ 40 locomotion steps under PGD (bench attacks).
        let pixels =
            feint_envs::make(&self.env).is_ok_and(|e| e.observation_space().shape.len() > 1);
        let per_step = if pixels { 40.0 } else { 1.0 };
        // A learned attack's training, unless it is loaded from the zoo.
        let (calls, training) = self.attack.as_ref().map_or((1.0, 0.0), |a| {
            let training = match self.artifact {
                Some(_) => 0.0,
                None => training_cost(a) / 10.0,
            };
            (gradient_calls(a), training)
        });
        self.episodes as f64 * 1000.0 * per_step * calls / 1000.0 + training
    }

    fn reproducible(&self, out: &EvalResult) -> serde_json::Value {
        let timeless = EvalResult {
            attack_us_per_step: 0.0,
            eval_secs: 0.0,
            train_secs: 0.0,
            ..out.clone()
        };
        serde_json::to_value(timeless).expect("results serialise to JSON")
    }

    fn summary(&self, r: &EvalResult) -> String {
        format!(
            "return {:.1} ± {:.1} over {} episodes, {:.0} µs/step attack, {:.1} s",
            r.mean,
            r.std,
            r.returns.len(),
            r.attack_us_per_step,
            r.eval_secs + r.train_secs
        )
    }
}
