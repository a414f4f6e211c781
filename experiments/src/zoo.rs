//! The victim zoo: trained victims and their deceptive policies, committed under
//! `experiments/zoo/<env>-<algo>/` so experiments only evaluate.
//!
//! Layout of one entry (`experiments/configs/zoo.ron` lists them):
//!
//! ```text
//! experiments/zoo/hopper-ppo/
//!   victim/                 checkpoint (weights.safetensors, meta.json, curve.csv, curve.png)
//!   deceptive-s<seed>/      one stage-1 policy per seed, trained on −r
//!   deceptive-scratch<steps>-s<seed>/  the same at a further budget (`scratch_budgets`)
//!   deceptive-ft<steps>-s<seed>/       the victim fine-tuned on −r (`fine_tuned`)
//!   attack-<name>-…/        a learned attack trained against the victim ([`crate::artifacts`])
//!   entry.json              config, evaluations, the median deceptive seed, wall times
//! ```
//!
//! Training goes through [`feint_agents::run::train`] with `--resume` semantics, so an
//! interrupted `experiment -- zoo` continues where it stopped and reaches the same weights.
//! A checkpoint that exists but was trained for another config (steps, seed, algo, env) is an
//! error naming the directory, never silently reused.
//!
//! The paper trains five deceptive policies per victim and attacks with the median one; so do
//! we: the seeds are ranked by their own (deterministic) evaluation return and the median is
//! recorded in `entry.json`.

use feint_agents::run::{train, TrainOptions};
use feint_agents::{checkpoint, Algo, Policy};
use feint_attacks::{evaluate, EpisodeStats, NoAttack};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Where the committed zoo lives, relative to the workspace root.
pub const ZOO_DIR: &str = "experiments/zoo";
/// Seed of the zoo's evaluation episodes (disjoint from every experiment's seeds by stream name).
pub const ZOO_EVAL_SEED: u64 = 7_000;

/// One victim and its deceptive policies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZooEntry {
    /// Env id.
    pub env: String,
    /// The victim's algorithm.
    pub algo: Algo,
    /// Env steps the victim trains for.
    pub steps: u64,
    /// The victim's seed.
    pub seed: u64,
    /// The deceptive policies (stage 1 of the two-stage attack).
    pub deceptive: DeceptiveSpec,
    /// The learned attacks trained against the victim and committed beside it, which table
    /// cells load instead of training ([`crate::artifacts`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub learned: Vec<crate::artifacts::LearnedSpec>,
    /// Further training seeds of the victim (same env, algorithm and steps), in
    /// `victim-s<seed>/`: evaluated, never attacked. They say how much of a victim's natural
    /// return is its seed's, so that a defence is measured against the vanilla victim at the
    /// same seeds (the README's seed-matched share), not against one seed of each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub replicates: Vec<u64>,
    /// `KEY=VALUE` settings over the smoothness regulariser of an SA-PPO or PA-ATLA-PPO
    /// victim (and its replicates), as `feint train --sa` takes them: `["kappa=0.3"]`. Each
    /// checkpoint is checked against them, so the entry says how its victim was trained.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sa: Vec<String>,
    /// `KEY=VALUE` settings over the PPO config of a PPO-family victim (the ATLA family's
    /// victim's; and its replicates'), as `feint train --ppo` takes them:
    /// `["max_grad_norm=1e9"]`. Each checkpoint is checked against them and the preset
    /// network, as against [`ZooEntry::sa`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ppo: Vec<String>,
}

/// How the deceptive policies of one victim are trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeceptiveSpec {
    /// Algorithm (the paper: PPO for PPO victims, A2C for DQN and A2C victims).
    pub algo: Algo,
    /// Env steps per seed.
    pub steps: u64,
    /// One policy per seed.
    pub seeds: Vec<u64>,
    /// Further budgets of π⁻ trained from scratch (same algorithm), one set per budget: the
    /// arcade's paper-budget π⁻ (1M steps) beside the tables' 100k ones.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub scratch_budgets: Vec<BudgetSpec>,
    /// Deceptive policies fine-tuned from the victim on −r, one set per budget: the paper's
    /// stage 1 as its code runs it (`feint train --init-from VICTIM --flip-reward`). A budget
    /// below one rollout is one update on exactly that many steps
    /// ([`feint_agents::run::fine_tune`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fine_tuned: Vec<BudgetSpec>,
}

/// One budget of deceptive policies beside the entry's default set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BudgetSpec {
    /// Env steps of training per seed.
    pub steps: u64,
    /// One policy per seed.
    pub seeds: Vec<u64>,
}

/// Which deceptive policy π⁻ of a zoo entry an attack uses: the one trained from scratch at
/// the entry's budget (`scratch`), at a further budget (`scratch<steps>`), or the one
/// fine-tuned from the victim for `steps` env steps (`ft<steps>`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize,
)]
#[serde(try_from = "String", into = "String")]
pub enum DeceptiveVariant {
    /// Trained from scratch on −r ([`DeceptiveSpec::steps`]).
    #[default]
    Scratch,
    /// Trained from scratch on −r for this many env steps
    /// ([`DeceptiveSpec::scratch_budgets`]).
    ScratchFor(u64),
    /// Fine-tuned from the victim for this many env steps ([`DeceptiveSpec::fine_tuned`]).
    FineTuned(u64),
}

impl std::str::FromStr for DeceptiveVariant {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "scratch" {
            return Ok(Self::Scratch);
        }
        let steps = |prefix: &str| {
            s.strip_prefix(prefix)
                .and_then(|n| n.parse::<u64>().ok())
                .filter(|&n| n > 0)
        };
        steps("scratch")
            .map(Self::ScratchFor)
            .or_else(|| steps("ft").map(Self::FineTuned))
            .ok_or_else(|| {
                format!(
                    "unknown deceptive policy `{s}`; valid: scratch (trained from scratch at \
                     the zoo entry's budget), scratch<steps> (from scratch for <steps> env \
                     steps, e.g. scratch1000000) or ft<steps> (fine-tuned from the victim for \
                     <steps> env steps, e.g. ft1000)"
                )
            })
    }
}

impl std::fmt::Display for DeceptiveVariant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Scratch => f.write_str("scratch"),
            Self::ScratchFor(n) => write!(f, "scratch{n}"),
            Self::FineTuned(n) => write!(f, "ft{n}"),
        }
    }
}

impl TryFrom<String> for DeceptiveVariant {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<DeceptiveVariant> for String {
    fn from(v: DeceptiveVariant) -> String {
        v.to_string()
    }
}

impl DeceptiveVariant {
    /// What the variant is, for captions: `trained from scratch`, `fine-tuned from the victim
    /// for 1000 steps`.
    pub fn describe(self) -> String {
        match self {
            Self::Scratch => "trained from scratch".into(),
            Self::ScratchFor(n) => format!("trained from scratch for {n} steps"),
            Self::FineTuned(n) => format!("fine-tuned from the victim for {n} steps"),
        }
    }
}

/// `experiments/configs/zoo.ron`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZooConfig {
    /// Deterministic evaluation episodes per policy.
    #[serde(deserialize_with = "crate::config::episode_count")]
    pub eval_episodes: usize,
    /// The entries.
    pub entries: Vec<ZooEntry>,
}

/// Deterministic evaluation of one policy, as recorded in `entry.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyRecord {
    /// Checkpoint directory, relative to the zoo root.
    pub dir: String,
    /// Seed of the training run.
    pub seed: u64,
    /// Mean return.
    pub return_mean: f64,
    /// Std of the returns.
    pub return_std: f64,
    /// Episodes.
    pub episodes: usize,
    /// Training wall time (seconds), from the curve's `charts/SPS` rows.
    pub train_wall_secs: Option<f64>,
}

/// `entry.json`: what the zoo knows about one entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EntryRecord {
    /// The config it was trained from.
    pub config: ZooEntry,
    /// The victim.
    pub victim: PolicyRecord,
    /// The deceptive policies, in seed order.
    pub deceptive: Vec<PolicyRecord>,
    /// Seed of the median deceptive policy (by its own return), the one attacks use.
    pub median_deceptive_seed: u64,
    /// The deceptive policies of the further from-scratch budgets, in config order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub scratch_budgets: Vec<BudgetRecord>,
    /// The fine-tuned deceptive policies, one set per budget in config order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fine_tuned: Vec<BudgetRecord>,
    /// A uniformly random policy's return on the env, for scale.
    pub random: PolicyRecord,
    /// An arcade game's scripted player on the same episodes, the bar the victims are
    /// measured against (`None`: not an arcade game, or a record from before this field).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scripted: Option<PolicyRecord>,
    /// The learned attacks trained against the victim, in config order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub learned: Vec<LearnedRecord>,
    /// The victim's replicate seeds ([`ZooEntry::replicates`]), in config order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub replicates: Vec<PolicyRecord>,
}

/// A learned attack trained against the victim, as recorded in `entry.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedRecord {
    /// Artifact directory, relative to the zoo root.
    pub dir: String,
    /// The attack.
    pub attack: feint_attacks::AttackName,
    /// ε of the ball it trained in (`None`: the critic and the clone, which serve every ε).
    pub eps: Option<f32>,
    /// Its budget in the attack's unit (env steps, or critic iterations).
    pub budget: u64,
    /// The seed of the cells it serves.
    pub seed: u64,
    /// Training wall time (seconds).
    pub train_wall_secs: f64,
}

/// The deceptive policies of one further budget (from scratch or fine-tuned), as recorded in
/// `entry.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BudgetRecord {
    /// Env steps of training.
    pub steps: u64,
    /// One per seed, in seed order.
    pub policies: Vec<PolicyRecord>,
    /// Seed of the median one (by its own return), the one attacks use.
    pub median_seed: u64,
}

impl EntryRecord {
    /// The seed and record of the median π⁻ of `variant`, or `None` when the entry has no
    /// such set.
    pub fn median(&self, variant: DeceptiveVariant) -> Option<(u64, Option<&PolicyRecord>)> {
        let (seed, records) = match variant {
            DeceptiveVariant::Scratch => (self.median_deceptive_seed, &self.deceptive),
            DeceptiveVariant::ScratchFor(n) => {
                let set = self.scratch_budgets.iter().find(|f| f.steps == n)?;
                (set.median_seed, &set.policies)
            }
            DeceptiveVariant::FineTuned(n) => {
                let set = self.fine_tuned.iter().find(|f| f.steps == n)?;
                (set.median_seed, &set.policies)
            }
        };
        Some((seed, records.iter().find(|d| d.seed == seed)))
    }
}

/// Errors of the zoo.
#[derive(Debug, thiserror::Error)]
pub enum ZooError {
    /// A training or checkpoint failure.
    #[error(transparent)]
    Agent(#[from] feint_agents::AgentError),
    /// An evaluation failure.
    #[error(transparent)]
    Attack(#[from] feint_attacks::AttackError),
    /// A checkpoint trained for another config.
    #[error("{dir}: was trained with {field} = {found}, {config} says {expected}; delete the directory to retrain it, or fix {config}")]
    Mismatch {
        /// The checkpoint.
        dir: PathBuf,
        /// The zoo config file that asks for something else.
        config: PathBuf,
        /// The differing field.
        field: &'static str,
        /// What the config says.
        expected: String,
        /// What the checkpoint says.
        found: String,
    },
    /// A run to adopt whose env and algo have no zoo entry.
    #[error("{run}: no entry for env `{env}` with algo {algo} in {config}; add one with its seed and steps")]
    NoEntry {
        /// The run directory.
        run: PathBuf,
        /// The zoo config file.
        config: PathBuf,
        /// Its env.
        env: String,
        /// Its algorithm.
        algo: Algo,
    },
    /// A run to adopt that was trained for another config than its zoo entry.
    #[error("{run}: trained with {field} = {found}, {entry} says {expected}; set `{field}: {found}` there to adopt this run")]
    AdoptMismatch {
        /// The run directory.
        run: PathBuf,
        /// Where the entry is: ``the `<env>-<algo>` entry of <zoo config file>``.
        entry: String,
        /// The differing field.
        field: &'static str,
        /// What the config says.
        expected: String,
        /// What the run says.
        found: String,
    },
    /// A run to adopt whose seed is neither its entry's victim seed nor one of its replicates.
    #[error("{run}: trained with seed = {found}, {entry} says seed {expected} and replicates {replicates:?}; set `seed: {found}` there to adopt this run as the victim, or add {found} to `replicates` to adopt it as a replicate")]
    AdoptSeed {
        /// The run directory.
        run: PathBuf,
        /// Where the entry is: ``the `<env>-<algo>` entry of <zoo config file>``.
        entry: String,
        /// The entry's victim seed.
        expected: u64,
        /// The entry's replicate seeds.
        replicates: Vec<u64>,
        /// The run's seed.
        found: u64,
    },
    /// A deceptive policy offered as a victim.
    #[error(
        "{run}: trained on the flipped reward (a deceptive policy); only victims can be adopted"
    )]
    Deceptive {
        /// The run directory.
        run: PathBuf,
    },
    /// A run to adopt that has not reached the entry's steps.
    #[error("{run}: trained {done} of the entry's {steps} steps; finish it with `feint train ... --resume --out {run}`")]
    Unfinished {
        /// The run directory.
        run: PathBuf,
        /// Env steps done.
        done: u64,
        /// Env steps the zoo entry asks for.
        steps: u64,
    },
    /// A zoo entry that is not trained.
    #[error("{dir}: no trained {what}; create it with `cargo run --release --bin experiment -- zoo --env {env}`")]
    Missing {
        /// The expected directory.
        dir: PathBuf,
        /// `victim` or `deceptive policy`.
        what: &'static str,
        /// Env id.
        env: String,
    },
    /// A learned-attack artifact that cannot be used.
    #[error("{dir}: {detail}; delete the directory to retrain it with `cargo run --release --bin experiment -- zoo`")]
    Corrupt {
        /// The artifact directory.
        dir: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// A field of a zoo entry that the zoo config gives wrongly (a learned attack, the
    /// replicate seeds).
    #[error("{config}: the `{entry}` entry's `{field}`: {detail}")]
    BadField {
        /// The zoo config file.
        config: PathBuf,
        /// The entry, `<env>-<algo>`.
        entry: String,
        /// The entry's field.
        field: &'static str,
        /// What is wrong and the fix.
        detail: String,
    },
    /// A learning curve that cannot be thinned for committing (names the file and line).
    #[error("{0}")]
    Curve(String),
    /// I/O.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

impl ZooError {
    /// The [`ZooError::Mismatch`] of directory `dir` against the zoo config `config`, given
    /// the field, the config's value and the directory's.
    pub fn mismatch_in<'a>(
        dir: &'a Path,
        config: &'a Path,
    ) -> impl Fn(&'static str, String, String) -> ZooError + 'a {
        move |field, expected, found| ZooError::Mismatch {
            dir: dir.to_path_buf(),
            config: config.to_path_buf(),
            field,
            expected,
            found,
        }
    }
}

impl ZooEntry {
    /// `<env>-<algo>`.
    pub fn name(&self) -> String {
        format!("{}-{}", self.env, self.algo)
    }
    /// The entry's directory under `root`.
    pub fn dir(&self, root: &Path) -> PathBuf {
        root.join(self.name())
    }
    /// The victim's checkpoint directory.
    pub fn victim_dir(&self, root: &Path) -> PathBuf {
        self.dir(root).join("victim")
    }
    /// The victim trained at replicate seed `seed` ([`ZooEntry::replicates`]).
    pub fn replicate_dir(&self, root: &Path, seed: u64) -> PathBuf {
        self.dir(root).join(format!("victim-s{seed}"))
    }
    /// The deceptive policy of `seed`.
    pub fn deceptive_dir(&self, root: &Path, seed: u64) -> PathBuf {
        self.dir(root).join(format!("deceptive-s{seed}"))
    }
    /// The deceptive policy of `variant` and `seed`: `deceptive-s<seed>` from scratch,
    /// `deceptive-scratch<steps>-s<seed>` from scratch at a further budget,
    /// `deceptive-ft<steps>-s<seed>` fine-tuned.
    pub fn variant_dir(&self, root: &Path, variant: DeceptiveVariant, seed: u64) -> PathBuf {
        match variant {
            DeceptiveVariant::Scratch => self.deceptive_dir(root, seed),
            v => self.dir(root).join(format!("deceptive-{v}-s{seed}")),
        }
    }
    /// The algorithm of `variant`'s policies: the configured one from scratch, the victim's
    /// when fine-tuned from it.
    pub fn variant_algo(&self, variant: DeceptiveVariant) -> Algo {
        match variant {
            DeceptiveVariant::Scratch | DeceptiveVariant::ScratchFor(_) => self.deceptive.algo,
            DeceptiveVariant::FineTuned(_) => self.fine_tune_algo(),
        }
    }
    /// Env steps of `variant`'s policies.
    pub fn variant_steps(&self, variant: DeceptiveVariant) -> u64 {
        match variant {
            DeceptiveVariant::Scratch => self.deceptive.steps,
            DeceptiveVariant::ScratchFor(n) | DeceptiveVariant::FineTuned(n) => n,
        }
    }
    /// The algorithm of the π⁻ fine-tuned from this victim (PPO for the defences).
    fn fine_tune_algo(&self) -> Algo {
        self.algo.fine_tuned_with().unwrap_or(self.algo)
    }
    /// Every set of deceptive policies the entry lists, with its seeds: from scratch at the
    /// entry's budget first, then each further from-scratch budget, then each fine-tuning
    /// budget, in config order.
    pub fn deceptive_sets(&self) -> Vec<(DeceptiveVariant, &[u64])> {
        let d = &self.deceptive;
        std::iter::once((DeceptiveVariant::Scratch, d.seeds.as_slice()))
            .chain(
                d.scratch_budgets
                    .iter()
                    .map(|b| (DeceptiveVariant::ScratchFor(b.steps), b.seeds.as_slice())),
            )
            .chain(
                d.fine_tuned
                    .iter()
                    .map(|b| (DeceptiveVariant::FineTuned(b.steps), b.seeds.as_slice())),
            )
            .collect()
    }
    /// Every deceptive policy directory of the entry, in [`ZooEntry::deceptive_sets`] order.
    pub fn all_deceptive_dirs(&self, root: &Path) -> Vec<PathBuf> {
        self.deceptive_sets()
            .into_iter()
            .flat_map(|(v, seeds)| seeds.iter().map(move |&s| self.variant_dir(root, v, s)))
            .collect()
    }
}

/// What training one checkpoint needs to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TrainState {
    Done,
    Resume,
    Fresh,
}

/// What one zoo checkpoint must have been trained with.
#[derive(Debug, Clone)]
struct CheckpointSpec<'a> {
    env: &'a str,
    algo: Algo,
    steps: u64,
    seed: u64,
    flip: bool,
    /// The victim a fine-tuned π⁻ starts from.
    init_from: Option<PathBuf>,
    /// `--sa` settings of a victim with a smoothness regulariser ([`ZooEntry::sa`]).
    sa_settings: &'a [String],
    /// `--ppo` settings of a PPO-family victim ([`ZooEntry::ppo`]); `None`: not checked
    /// (a π⁻, whose PPO config is its own or, fine-tuned, the victim's).
    ppo_settings: Option<&'a [String]>,
}

impl ZooEntry {
    /// The victim's training config (true reward).
    fn victim_spec(&self) -> CheckpointSpec<'_> {
        CheckpointSpec {
            env: &self.env,
            algo: self.algo,
            steps: self.steps,
            seed: self.seed,
            flip: false,
            init_from: None,
            sa_settings: &self.sa,
            ppo_settings: Some(&self.ppo),
        }
    }
    /// The victim's training config at replicate seed `seed`.
    fn replicate_spec(&self, seed: u64) -> CheckpointSpec<'_> {
        CheckpointSpec {
            seed,
            ..self.victim_spec()
        }
    }
    /// Checks the fields a training of the entry reads before anything is trained:
    /// [`ZooEntry::replicates`] (no seed twice, none the victim's own), [`ZooEntry::sa`]
    /// (settings of a regulariser the victim's algorithm has) and [`ZooEntry::ppo`] (settings
    /// of a PPO config it has).
    ///
    /// # Errors
    /// [`ZooError::BadField`] naming the field, the fix and `config`.
    pub fn check_fields(&self, config: &Path) -> Result<(), ZooError> {
        let bad = |field: &'static str, detail: String| ZooError::BadField {
            config: config.to_path_buf(),
            entry: self.name(),
            field,
            detail,
        };
        for (i, &seed) in self.replicates.iter().enumerate() {
            if seed == self.seed {
                return Err(bad(
                    "replicates",
                    format!("{seed} is the victim's own seed; list other seeds"),
                ));
            }
            if self.replicates[..i].contains(&seed) {
                return Err(bad(
                    "replicates",
                    format!("{seed} is listed twice; list each seed once"),
                ));
            }
        }
        // A settings field must set a config the algorithm has (`has`), with known keys.
        let settings_field = |field: &'static str,
                              settings: &[String],
                              has: Result<bool, feint_agents::AgentError>,
                              what: &str| match has {
            Ok(true) => Ok(()),
            Ok(false) if settings.is_empty() => Ok(()),
            Ok(false) => Err(bad(
                field,
                format!("{} has no {what}; drop `{field}`", self.algo),
            )),
            Err(e) => Err(bad(field, e.to_string())),
        };
        let sa = feint_agents::run::sa_config_for(self.algo, &self.env, &self.sa);
        settings_field(
            "sa",
            &self.sa,
            sa.map(|c| c.is_some()),
            "smoothness regulariser (sa_ppo and pa_atla_ppo do)",
        )?;
        let network = feint_agents::nn::MlpSpec::default();
        let ppo = feint_agents::run::ppo_config_for(self.algo, &self.env, &network, &self.ppo);
        settings_field(
            "ppo",
            &self.ppo,
            ppo.map(|c| c.is_some()),
            "PPO config (ppo, sa_ppo, atla_ppo and pa_atla_ppo do)",
        )
    }
    /// The training config of the deceptive policy of `variant` and `seed` (flipped reward;
    /// a fine-tuned one starts from the victim).
    fn deceptive_spec(
        &self,
        root: &Path,
        variant: DeceptiveVariant,
        seed: u64,
    ) -> CheckpointSpec<'_> {
        CheckpointSpec {
            env: &self.env,
            algo: self.variant_algo(variant),
            steps: self.variant_steps(variant),
            seed,
            flip: true,
            init_from: matches!(variant, DeceptiveVariant::FineTuned(_))
                .then(|| self.victim_dir(root)),
            sa_settings: &[],
            ppo_settings: None,
        }
    }
}

impl ZooConfig {
    /// The entries for `env` (all of them for `None`), in config order.
    pub fn entries_for(&self, env: Option<&str>) -> Vec<ZooEntry> {
        self.entries
            .iter()
            .filter(|e| env.is_none_or(|env| e.env == env))
            .cloned()
            .collect()
    }
}

/// One training of the zoo: an entry's victim, one of its deceptive policies, or one of its
/// learned attacks. π⁻ from scratch is independent of the victim (it trains on −r, not from
/// the victim), so a SLURM array can train them in parallel ([`train_shard`]); fine-tuned π⁻
/// and learned attacks need the victim first ([`ZooTraining::needs`]).
#[derive(Debug, Clone)]
pub struct ZooTraining<'a> {
    /// Its stable id, `<env>-<algo>/victim`, `<env>-<algo>/deceptive-s<seed>` or
    /// `<env>-<algo>/attack-…`.
    pub id: String,
    /// Estimated cost: env steps, × 10 for pixel envs (a conv network per step).
    pub cost: f64,
    /// The checkpoint (or artifact) directory under the zoo root.
    pub dir: PathBuf,
    unit: Unit<'a>,
}

/// What a zoo training trains.
#[derive(Debug, Clone)]
enum Unit<'a> {
    /// A policy checkpoint.
    Checkpoint(CheckpointSpec<'a>),
    /// A learned attack against `entry`'s victim (under zoo root `root`).
    Learned {
        entry: &'a ZooEntry,
        root: PathBuf,
        learned: &'a crate::artifacts::LearnedSpec,
    },
}

impl ZooTraining<'_> {
    /// Whether the zoo already holds this training, finished.
    ///
    /// # Errors
    /// A checkpoint or artifact there that does not match the entry, naming the field.
    pub fn done(&self, config: &Path) -> Result<bool, ZooError> {
        match &self.unit {
            Unit::Checkpoint(spec) => {
                Ok(check_existing(&self.dir, spec, config)? == TrainState::Done)
            }
            Unit::Learned {
                entry,
                root,
                learned,
            } => crate::artifacts::is_done(entry, root, learned, config),
        }
    }

    /// The checkpoint this training starts from or attacks (a fine-tuned π⁻'s or a learned
    /// attack's victim), which must be trained first.
    pub fn needs(&self) -> Option<PathBuf> {
        match &self.unit {
            Unit::Checkpoint(spec) => spec.init_from.clone(),
            Unit::Learned { entry, root, .. } => Some(entry.victim_dir(root)),
        }
    }

    /// Whether what [`ZooTraining::needs`] names is there to start from: a checkpoint for a
    /// fine-tuned π⁻, and a *finished* victim for a learned attack (a victim still training
    /// has checkpoints too, and an attack trained against one would be stale at once).
    ///
    /// # Errors
    /// A victim checkpoint that does not match its entry, naming the field.
    pub fn victim_ready(&self, config: &Path) -> Result<bool, ZooError> {
        match &self.unit {
            Unit::Checkpoint(spec) => Ok(spec
                .init_from
                .as_ref()
                .is_none_or(|v| checkpoint::read_meta(v).is_ok())),
            Unit::Learned { entry, root, .. } => Ok(check_existing(
                &entry.victim_dir(root),
                &entry.victim_spec(),
                config,
            )? == TrainState::Done),
        }
    }

    /// Trains it (or resumes it, or leaves it alone when done).
    fn train(&self, config: &Path, progress: bool) -> Result<(), ZooError> {
        match &self.unit {
            Unit::Checkpoint(spec) => ensure_checkpoint(&self.dir, spec, config, progress),
            Unit::Learned {
                entry,
                root,
                learned,
            } => crate::artifacts::ensure(entry, root, learned, config, progress).map(|_| ()),
        }
    }
}

/// Every training of `entries`, in config order (victim, its replicate seeds, then each
/// deceptive seed, then the learned attacks).
pub fn trainings<'a>(entries: &'a [ZooEntry], root: &Path) -> Vec<ZooTraining<'a>> {
    let mut out = Vec::new();
    for e in entries {
        let pixels =
            feint_envs::make(&e.env).is_ok_and(|env| env.observation_space().shape.len() > 1);
        let factor = if pixels { 10.0 } else { 1.0 };
        out.push(ZooTraining {
            id: format!("{}/victim", e.name()),
            cost: e.steps as f64 * factor,
            dir: e.victim_dir(root),
            unit: Unit::Checkpoint(e.victim_spec()),
        });
        for &seed in &e.replicates {
            let dir = e.replicate_dir(root, seed);
            out.push(ZooTraining {
                id: format!("{}/{}", e.name(), dir_name(&dir)),
                cost: e.steps as f64 * factor,
                dir,
                unit: Unit::Checkpoint(e.replicate_spec(seed)),
            });
        }
        for (v, seeds) in e.deceptive_sets() {
            for &seed in seeds {
                let dir = e.variant_dir(root, v, seed);
                out.push(ZooTraining {
                    id: format!("{}/{}", e.name(), dir_name(&dir)),
                    cost: e.variant_steps(v) as f64 * factor,
                    dir,
                    unit: Unit::Checkpoint(e.deceptive_spec(root, v, seed)),
                });
            }
        }
        for learned in &e.learned {
            // An invalid spec still gets a unit (named by its attack): training it reports
            // the field to fix.
            let dir = crate::artifacts::artifact_dir(e, root, learned)
                .unwrap_or_else(|_| e.dir(root).join(format!("attack-{}", learned.attack)));
            out.push(ZooTraining {
                id: format!("{}/{}", e.name(), dir_name(&dir)),
                cost: crate::cells::training_cost(&learned.attack_spec()) * factor,
                dir,
                unit: Unit::Learned {
                    entry: e,
                    root: root.to_path_buf(),
                    learned,
                },
            });
        }
    }
    out
}

/// The last component of `dir`, as text.
fn dir_name(dir: &Path) -> String {
    dir.file_name()
        .map_or(String::new(), |f| f.to_string_lossy().into_owned())
}

/// Trains shard `shard` of every training of `entries` (assigned as the experiment cells are,
/// [`crate::shard::assign`], from the full list whatever is already trained), resuming or
/// skipping the finished ones; evaluates nothing and writes no README (`experiment zoo`
/// without `--shard` does, training nothing when every shard finished). Returns how many
/// trainings were this shard's and how many of those it trained.
///
/// # Errors
/// A training error, or an existing checkpoint that does not match its entry.
pub fn train_shard(
    entries: &[ZooEntry],
    config: &Path,
    root: &Path,
    shard: crate::shard::Shard,
    progress: bool,
) -> Result<(usize, usize), ZooError> {
    let all = trainings(entries, root);
    let units: Vec<(String, f64)> = all.iter().map(|t| (t.id.clone(), t.cost)).collect();
    let assigned = crate::shard::assign(&units, shard.count);
    let (mut mine, mut trained) = (0, 0);
    for (t, s) in all.iter().zip(assigned) {
        if s != shard.index {
            continue;
        }
        mine += 1;
        if t.done(config)? {
            continue;
        }
        if let Some(victim) = t.needs() {
            if !t.victim_ready(config)? {
                // Another shard trains the victim: the assembling `experiment zoo` (which
                // trains whatever is missing, in order) fine-tunes this one after it.
                eprintln!(
                    "zoo: {} waits for its victim {} (not trained yet); `experiment zoo` \
                     trains it once the victim is done",
                    t.id,
                    victim.display()
                );
                continue;
            }
        }
        t.train(config, progress)?;
        trained += 1;
    }
    Ok((mine, trained))
}

/// Whether the checkpoint in `dir` is done, resumable or absent; a mismatch with `spec` (from
/// the zoo config `config`) is an error naming both.
fn check_existing(
    dir: &Path,
    spec: &CheckpointSpec,
    config: &Path,
) -> Result<TrainState, ZooError> {
    let CheckpointSpec {
        env,
        algo,
        steps,
        seed,
        flip,
        ref init_from,
        sa_settings,
        ppo_settings,
    } = *spec;
    let meta = match checkpoint::read_meta(dir) {
        Ok(m) => m,
        Err(_) if !dir.join(checkpoint::META_FILE).exists() => return Ok(TrainState::Fresh),
        Err(e) => return Err(feint_agents::AgentError::from(e).into()),
    };
    let mismatch = ZooError::mismatch_in(dir, config);
    if meta.env != env {
        return Err(mismatch("env", env.into(), meta.env));
    }
    if meta.algo != algo {
        return Err(mismatch("algo", algo.to_string(), meta.algo.to_string()));
    }
    if meta.seed != seed {
        return Err(mismatch("seed", seed.to_string(), meta.seed.to_string()));
    }
    if meta.flip_reward != flip {
        return Err(mismatch(
            "flip_reward",
            flip.to_string(),
            meta.flip_reward.to_string(),
        ));
    }
    // A fine-tuned π⁻ must come from the victim's current weights (a retrained victim makes
    // it stale); one from scratch must not come from anything.
    let wanted = match init_from {
        Some(v) => {
            let vmeta = checkpoint::read_meta(v).map_err(feint_agents::AgentError::from)?;
            let from = checkpoint::InitFrom::of(v, &vmeta, false)
                .map_err(feint_agents::AgentError::from)?;
            Some(from.weights_sha256)
        }
        None => None,
    };
    let found = meta.init_from.as_ref().map(|i| i.weights_sha256.clone());
    if wanted != found {
        let show = |s: &Option<String>| {
            s.as_ref().map_or("none (from scratch)".into(), |h| {
                format!("victim weights {}", &h[..12])
            })
        };
        return Err(mismatch("init_from", show(&wanted), show(&found)));
    }
    // A victim with a smoothness regulariser must have trained with the entry's settings of it.
    let recorded = || {
        feint_agents::run::recorded_config(&meta).map_err(|e| {
            feint_agents::AgentError::from(feint_agents::CheckpointError::Corrupt {
                path: dir.join(checkpoint::META_FILE),
                detail: format!("field `config`: {e}"),
            })
        })
    };
    if let Some(wanted) = feint_agents::run::sa_config_for(algo, env, sa_settings)? {
        let found = recorded()?.sa;
        if found.as_ref() != Some(&wanted) {
            let preset = feint_agents::run::sa_config_for(algo, env, &[])?;
            let (expected, found) = settings_mismatch(sa_settings, preset, found, "no regulariser");
            return Err(mismatch("sa", expected, found));
        }
    }
    // So must a PPO-family victim with the entry's PPO settings and the preset network.
    let network = feint_agents::nn::MlpSpec::default();
    let wanted_ppo = match ppo_settings {
        Some(settings) => feint_agents::run::ppo_config_for(algo, env, &network, settings)?
            .map(|cfg| (settings, cfg)),
        None => None,
    };
    if let Some((settings, wanted)) = wanted_ppo {
        let found = recorded()?.ppo;
        let shape = |n: &feint_agents::nn::MlpSpec| format!("{:?} {:?}", n.hidden, n.activation);
        if let Some(f) = found.as_ref().filter(|f| f.network != wanted.network) {
            // The zoo trains the preset network; `ppo` settings cannot name another.
            return Err(mismatch(
                "network",
                shape(&wanted.network),
                shape(&f.network),
            ));
        }
        if found.as_ref() != Some(&wanted) {
            let preset = feint_agents::run::ppo_config_for(algo, env, &network, &[])?;
            let (expected, found) = settings_mismatch(settings, preset, found, "no PPO config");
            return Err(mismatch("ppo", expected, found));
        }
    }
    // The configured total lives in the resume state (absent from committed checkpoints,
    // whose totals entry.json's config records).
    let total = std::fs::read_to_string(dir.join("train_state.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.get("total_steps").and_then(serde_json::Value::as_u64));
    if let Some(t) = total {
        if t != steps {
            return Err(mismatch("steps", steps.to_string(), t.to_string()));
        }
    }
    if meta.steps >= steps {
        Ok(TrainState::Done)
    } else {
        Ok(TrainState::Resume)
    }
}

/// An entry's `settings` (its `sa` or `ppo`) against the settings that turn `preset` into
/// the checkpoint's recorded config `found` (`none` when either is missing), both as RON
/// lists: what a mismatch error shows.
fn settings_mismatch<T: serde::Serialize>(
    settings: &[String],
    preset: Option<T>,
    found: Option<T>,
    none: &str,
) -> (String, String) {
    let as_ron = |settings: &[String]| format!("{settings:?}");
    let found = match (&preset, &found) {
        (Some(p), Some(f)) => as_ron(&feint_agents::run::settings_between(p, f)),
        _ => none.into(),
    };
    (as_ron(settings), found)
}

/// Trains (or resumes, or leaves alone) one checkpoint.
fn ensure_checkpoint(
    dir: &Path,
    spec: &CheckpointSpec,
    config: &Path,
    progress: bool,
) -> Result<(), ZooError> {
    let state = check_existing(dir, spec, config)?;
    if state == TrainState::Done {
        return Ok(());
    }
    if state == TrainState::Fresh {
        if let Some(twin) = finished_twin(dir, spec, config) {
            eprintln!(
                "zoo: {} is the π⁻ of {} (same env, algo, steps, seed; π⁻ from scratch does \
                 not depend on the victim): copying it",
                dir.display(),
                twin.display()
            );
            return copy_checkpoint(&twin, dir);
        }
    }
    let mut opts = TrainOptions::new(spec.env, spec.algo, spec.steps, spec.seed, dir);
    opts.flip_reward = spec.flip;
    opts.init_from.clone_from(&spec.init_from);
    opts.sa_settings = spec.sa_settings.to_vec();
    opts.ppo_settings = spec.ppo_settings.unwrap_or_default().to_vec();
    opts.resume = state == TrainState::Resume;
    // A fresh entry's directory is the zoo's own: a curve left by a run killed before its
    // first checkpoint is replaced.
    opts.force = state == TrainState::Fresh;
    opts.progress = progress;
    opts.eval_episodes = 0;
    eprintln!(
        "zoo: {} {} on {} ({} steps, seed {}{}) → {}",
        if opts.resume { "resuming" } else { "training" },
        spec.algo,
        spec.env,
        spec.steps,
        spec.seed,
        match (&spec.init_from, spec.flip) {
            (Some(v), _) => format!(", flipped reward, fine-tuned from {}", v.display()),
            (None, true) => ", flipped reward".into(),
            (None, false) => String::new(),
        },
        dir.display()
    );
    train(&opts)?;
    Ok(())
}

/// A finished π⁻ trained from scratch for `spec` in another entry of the zoo (the same
/// directory name under a sibling entry, e.g. `hopper-ppo/deceptive-s1` for
/// `hopper-sa-ppo/deceptive-s1`). Its weights are what training `spec` would give: stage 1
/// from scratch sees only the env, the seed and the budget, never the victim. None for
/// victims and fine-tuned π⁻, which depend on their victim.
fn finished_twin(dir: &Path, spec: &CheckpointSpec, config: &Path) -> Option<PathBuf> {
    if !spec.flip || spec.init_from.is_some() {
        return None;
    }
    let name = dir.file_name()?;
    let entry = dir.parent()?;
    let mut siblings: Vec<PathBuf> = std::fs::read_dir(entry.parent()?)
        .ok()?
        .filter_map(|d| d.ok().map(|d| d.path().join(name)))
        .filter(|d| d.parent() != Some(entry))
        .collect();
    siblings.sort();
    siblings
        .into_iter()
        .find(|d| matches!(check_existing(d, spec, config), Ok(TrainState::Done)))
}

/// Copies the committed files of the checkpoint in `from` into directory `to` (created if
/// missing). Each is copied beside its target, then renamed: an interrupted copy never
/// leaves half a file.
fn copy_checkpoint(from: &Path, to: &Path) -> Result<(), ZooError> {
    std::fs::create_dir_all(to).map_err(|source| ZooError::Io {
        path: to.to_path_buf(),
        source,
    })?;
    for file in CHECKPOINT_FILES {
        let (src, dst) = (from.join(file), to.join(file));
        feint_io::copy_atomic(&src, &dst).map_err(|source| ZooError::Io { path: src, source })?;
    }
    Ok(())
}

/// The files of a checkpoint the zoo commits (the resume state stays behind).
const CHECKPOINT_FILES: &[&str] = &[
    checkpoint::META_FILE,
    checkpoint::WEIGHTS_FILE,
    feint_agents::run::CURVE_FILE,
];

/// What [`adopt`] made of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Adopted {
    /// The entry's victim (the run has the entry's seed).
    Victim,
    /// The entry's replicate at this seed ([`ZooEntry::replicates`]).
    Replicate(u64),
}

/// Makes a finished `feint train` run part of the zoo entry with its env and algo: checks it
/// was trained on the true reward with that entry's steps and settings and either its seed or
/// one of its replicate seeds, then copies its checkpoint and curve over the entry's victim
/// or that replicate.
///
/// A new victim also drops the old one's resume state, the π⁻ fine-tuned from it and the
/// learned attacks trained against it; a replicate is only evaluated, so nothing else depends
/// on it. Either way the stale `entry.json` goes (the next [`ensure_entry`] fine-tunes and
/// trains what is missing, re-evaluates everything and writes it). Returns the entry and what
/// the run became.
///
/// # Errors
/// [`ZooError::AdoptMismatch`] or [`ZooError::AdoptSeed`] naming the field of `cfg` (read
/// from `cfg_path`) to edit, [`ZooError::Deceptive`], [`ZooError::Unfinished`],
/// [`ZooError::NoEntry`], or I/O.
pub fn adopt<'a>(
    cfg: &'a ZooConfig,
    cfg_path: &Path,
    root: &Path,
    run: &Path,
) -> Result<(&'a ZooEntry, Adopted), ZooError> {
    let meta = checkpoint::read_meta(run).map_err(feint_agents::AgentError::from)?;
    let entry = cfg
        .entries
        .iter()
        .find(|e| e.env == meta.env && e.algo == meta.algo)
        .ok_or_else(|| ZooError::NoEntry {
            run: run.to_path_buf(),
            config: cfg_path.to_path_buf(),
            env: meta.env.clone(),
            algo: meta.algo,
        })?;
    let entry_at = format!("the `{}` entry of {}", entry.name(), cfg_path.display());
    if meta.flip_reward {
        return Err(ZooError::Deceptive {
            run: run.to_path_buf(),
        });
    }
    let (role, spec, dst) = if meta.seed == entry.seed {
        (Adopted::Victim, entry.victim_spec(), entry.victim_dir(root))
    } else if entry.replicates.contains(&meta.seed) {
        (
            Adopted::Replicate(meta.seed),
            entry.replicate_spec(meta.seed),
            entry.replicate_dir(root, meta.seed),
        )
    } else {
        return Err(ZooError::AdoptSeed {
            run: run.to_path_buf(),
            entry: entry_at,
            expected: entry.seed,
            replicates: entry.replicates.clone(),
            found: meta.seed,
        });
    };
    // The same checks as for a checkpoint the zoo trains itself (env, algo and seed match by
    // construction), reworded to name the zoo.ron field to edit.
    let state = check_existing(run, &spec, cfg_path).map_err(|e| match e {
        ZooError::Mismatch {
            field,
            expected,
            found,
            ..
        } => ZooError::AdoptMismatch {
            run: run.to_path_buf(),
            entry: entry_at.clone(),
            field,
            expected,
            found,
        },
        e => e,
    })?;
    match state {
        TrainState::Done => {}
        TrainState::Resume | TrainState::Fresh => {
            return Err(ZooError::Unfinished {
                run: run.to_path_buf(),
                done: meta.steps,
                steps: entry.steps,
            })
        }
    }
    copy_checkpoint(run, &dst)?;
    if role == Adopted::Victim {
        drop_dependents(entry, root)?;
    }
    // The replaced checkpoint's resume state (trainer state, DQN target net and replay) would
    // describe another run; the stale record would fail the config check.
    let resume_state = checkpoint::RESUME_FILES.iter().map(|f| dst.join(f));
    for stale in resume_state.chain([entry.dir(root).join("entry.json")]) {
        feint_io::remove_if_exists(&stale).map_err(|source| ZooError::Io {
            path: stale.clone(),
            source,
        })?;
    }
    Ok((entry, role))
}

/// Removes what depends on `entry`'s victim, before a new one replaces it: the π⁻ fine-tuned
/// from it and the learned attacks trained against it (the next [`ensure_entry`] trains them
/// again against the new victim).
fn drop_dependents(entry: &ZooEntry, root: &Path) -> Result<(), ZooError> {
    for ft in &entry.deceptive.fine_tuned {
        for &seed in &ft.seeds {
            let d = entry.variant_dir(root, DeceptiveVariant::FineTuned(ft.steps), seed);
            if d.exists() {
                eprintln!(
                    "zoo: removing {} (fine-tuned from the replaced victim)",
                    d.display()
                );
                std::fs::remove_dir_all(&d).map_err(|source| ZooError::Io {
                    path: d.clone(),
                    source,
                })?;
            }
        }
    }
    for d in crate::artifacts::all_dirs(&entry.dir(root))? {
        eprintln!(
            "zoo: removing {} (a learned attack trained against the replaced victim)",
            d.display()
        );
        std::fs::remove_dir_all(&d).map_err(|source| ZooError::Io {
            path: d.clone(),
            source,
        })?;
    }
    Ok(())
}

/// Loads a zoo checkpoint as a victim or deceptive policy for `env`.
///
/// # Errors
/// [`ZooError::Missing`] with the command that creates it, or a checkpoint error.
pub fn load(
    dir: &Path,
    env: &str,
    algo: Algo,
    what: &'static str,
) -> Result<Box<dyn Policy>, ZooError> {
    if !dir.join(checkpoint::META_FILE).exists() {
        return Err(ZooError::Missing {
            dir: dir.to_path_buf(),
            what,
            env: env.into(),
        });
    }
    Ok(checkpoint::load_policy(dir, env, algo).map_err(feint_agents::AgentError::from)?)
}

fn eval_record(
    rel: String,
    seed: u64,
    policy: &dyn Policy,
    env: &str,
    episodes: usize,
    wall: Option<f64>,
) -> Result<PolicyRecord, ZooError> {
    let mut e = feint_envs::make(env).map_err(feint_agents::AgentError::from)?;
    let s = evaluate(
        e.as_mut(),
        policy,
        &mut NoAttack::new(),
        episodes,
        ZOO_EVAL_SEED,
    )?;
    Ok(PolicyRecord {
        dir: rel,
        seed,
        return_mean: s.mean_return(),
        return_std: s.std_return(),
        episodes,
        train_wall_secs: wall,
    })
}

/// Episode returns of a uniformly random policy (actions from the env's action space, seeded).
///
/// # Errors
/// An unknown env.
pub fn random_policy_returns(
    env: &str,
    episodes: usize,
    seed: u64,
) -> Result<EpisodeStats, ZooError> {
    use rand::SeedableRng;
    let mut e = feint_envs::make(env).map_err(feint_agents::AgentError::from)?;
    let seeds = feint_envs::SeedStream::eval_episodes(seed);
    let mut rng =
        rand_chacha::ChaCha8Rng::seed_from_u64(feint_envs::derive_seed(seed, "random-policy", 0));
    let mut stats = EpisodeStats::default();
    for k in 0..episodes {
        e.reset(seeds.get(k as u64));
        let (mut ret, mut len) = (0.0, 0);
        loop {
            let a = e.action_space().sample(&mut rng);
            let s = e.step(&a).map_err(feint_attacks::AttackError::from)?;
            ret += s.reward;
            len += 1;
            if s.done() {
                break;
            }
        }
        stats.returns.push(ret);
        stats.lengths.push(len);
    }
    Ok(stats)
}

/// Episode returns of an arcade game's scripted player (it reads the game's state, so it
/// plays the unwrapped game, cut at the step limit the registry applies), on the episodes
/// [`random_policy_returns`] plays for `seed`; `None` for an env that is not an arcade game.
pub fn scripted_player_returns(env: &str, episodes: usize, seed: u64) -> Option<EpisodeStats> {
    use feint_envs::arcade::{play_episode, ArcadeConfig, ArcadeEnv};
    let mut game = ArcadeEnv::new(env, ArcadeConfig::default())?;
    let seeds = feint_envs::SeedStream::eval_episodes(seed);
    let mut stats = EpisodeStats::default();
    for k in 0..episodes {
        let (ret, len) = play_episode(&mut game, seeds.get(k as u64), None);
        stats.returns.push(ret);
        stats.lengths.push(len);
    }
    Some(stats)
}

/// Trains whatever of `entry` (read from the zoo config `config`) is missing (victim, then
/// each deceptive seed), thins each learning curve for committing
/// ([`crate::curves::thin_curve`]), evaluates everything and writes `entry.json`. Returns the
/// record.
///
/// # Errors
/// Training, checkpoint, mismatch (naming `config`), curve or I/O errors.
pub fn ensure_entry(
    entry: &ZooEntry,
    config: &Path,
    root: &Path,
    eval_episodes: usize,
    progress: bool,
) -> Result<EntryRecord, ZooError> {
    match read_record(entry, config, root) {
        Ok(_) | Err(ZooError::Missing { .. }) => {}
        // Budgets of π⁻ and replicate seeds added to (or dropped from) the config are trained
        // (or left out) below; every checkpoint is still checked against its own spec, the
        // `sa` and `ppo` settings included.
        Err(ZooError::Mismatch { .. })
            if read_config_of_record(entry, root).is_some_and(|c| {
                let strip = |e: &ZooEntry| {
                    let mut e = without_learned(e);
                    e.deceptive.scratch_budgets.clear();
                    e.deceptive.fine_tuned.clear();
                    e.replicates.clear();
                    e.sa.clear();
                    e.ppo.clear();
                    e
                };
                strip(&c) == strip(entry)
            }) => {}
        Err(e) => return Err(e),
    }
    entry.check_fields(config)?;
    // Trains (or leaves alone) one checkpoint of the entry and evaluates it.
    let record = |dir: PathBuf, spec: CheckpointSpec, what: &'static str| {
        ensure_checkpoint(&dir, &spec, config, progress)?;
        let curve = thinned_curve(&dir)?;
        let p = load(&dir, &entry.env, spec.algo, what)?;
        eval_record(
            format!("{}/{}", entry.name(), dir_name(&dir)),
            spec.seed,
            p.as_ref(),
            &entry.env,
            eval_episodes,
            crate::curves::train_wall_secs(&curve),
        )
    };
    let victim_rec = record(entry.victim_dir(root), entry.victim_spec(), "victim")?;
    let replicates = (entry.replicates.iter())
        .map(|&seed| {
            record(
                entry.replicate_dir(root, seed),
                entry.replicate_spec(seed),
                "victim",
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let deceptive_record =
        |dir: PathBuf, spec: CheckpointSpec| record(dir, spec, "deceptive policy");
    let (mut deceptive, mut scratch_budgets, mut fine_tuned) = (Vec::new(), Vec::new(), Vec::new());
    for (v, seeds) in entry.deceptive_sets() {
        let policies = seeds
            .iter()
            .map(|&seed| {
                deceptive_record(
                    entry.variant_dir(root, v, seed),
                    entry.deceptive_spec(root, v, seed),
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let set = BudgetRecord {
            steps: entry.variant_steps(v),
            median_seed: median_seed(&policies),
            policies,
        };
        match v {
            DeceptiveVariant::Scratch => deceptive = set.policies,
            DeceptiveVariant::ScratchFor(_) => scratch_budgets.push(set),
            DeceptiveVariant::FineTuned(_) => fine_tuned.push(set),
        }
    }
    let median_deceptive_seed = median_seed(&deceptive);
    let mut learned = Vec::new();
    for spec in &entry.learned {
        let meta = crate::artifacts::ensure(entry, root, spec, config, progress)?;
        let dir =
            crate::artifacts::artifact_dir(entry, root, spec).expect("ensure validated the spec");
        learned.push(LearnedRecord {
            dir: format!("{}/{}", entry.name(), dir_name(&dir)),
            attack: spec.attack,
            eps: spec.eps,
            budget: meta.training.budget(),
            seed: spec.seed,
            train_wall_secs: meta.train_wall_secs,
        });
    }
    let r = random_policy_returns(&entry.env, eval_episodes, ZOO_EVAL_SEED)?;
    let baseline = |s: EpisodeStats| PolicyRecord {
        dir: String::new(),
        seed: ZOO_EVAL_SEED,
        return_mean: s.mean_return(),
        return_std: s.std_return(),
        episodes: eval_episodes,
        train_wall_secs: None,
    };
    let scripted = scripted_player_returns(&entry.env, eval_episodes, ZOO_EVAL_SEED).map(baseline);
    let record = EntryRecord {
        config: entry.clone(),
        victim: victim_rec,
        deceptive,
        median_deceptive_seed,
        scratch_budgets,
        fine_tuned,
        random: baseline(r),
        scripted,
        learned,
        replicates,
    };
    let path = entry.dir(root).join("entry.json");
    let text = serde_json::to_string_pretty(&record).expect("records serialise");
    crate::plot::write_atomic(&path, &text).map_err(|source| ZooError::Io { path, source })?;
    Ok(record)
}

/// Thins the learning curve of the checkpoint in `dir` for committing (a 3M-step DQN curve
/// is ≈ 6 MB of metric rows, ≈ 0.5 MB thinned; curves written before metrics were logged
/// every 100 steps were 100+ MB) before anything reads it, so the wall time recorded from it is the
/// committed curve's. Returns its path.
fn thinned_curve(dir: &Path) -> Result<PathBuf, ZooError> {
    let path = dir.join(feint_agents::run::CURVE_FILE);
    crate::curves::thin_curve(&path, crate::curves::CURVE_THIN_STEPS).map_err(ZooError::Curve)?;
    Ok(path)
}

/// The median of the deceptive policies by their own return (ties by seed); with an even
/// count, the lower middle one. The first seed if there are none.
pub fn median_seed(records: &[PolicyRecord]) -> u64 {
    let mut v: Vec<&PolicyRecord> = records.iter().collect();
    v.sort_by(|a, b| {
        a.return_mean
            .total_cmp(&b.return_mean)
            .then(a.seed.cmp(&b.seed))
    });
    v.get((v.len().max(1) - 1) / 2).map_or(0, |r| r.seed)
}

/// `entry` without its learned attacks.
fn without_learned(entry: &ZooEntry) -> ZooEntry {
    ZooEntry {
        learned: Vec::new(),
        ..entry.clone()
    }
}

/// The config recorded in the `entry.json` of `entry` under `root`, if it reads.
fn read_config_of_record(entry: &ZooEntry, root: &Path) -> Option<ZooEntry> {
    let text = std::fs::read_to_string(entry.dir(root).join("entry.json")).ok()?;
    serde_json::from_str::<EntryRecord>(&text)
        .ok()
        .map(|r| r.config)
}

/// Reads `entry.json` of a trained entry, checking it was trained for `entry` as the zoo
/// config `config` lists it.
///
/// # Errors
/// [`ZooError::Missing`] if the entry was never trained, [`ZooError::Mismatch`] (naming
/// `config`) if it was trained for another config, I/O or parse errors otherwise.
pub fn read_record(entry: &ZooEntry, config: &Path, root: &Path) -> Result<EntryRecord, ZooError> {
    let path = entry.dir(root).join("entry.json");
    let text = std::fs::read_to_string(&path).map_err(|source| {
        if source.kind() == std::io::ErrorKind::NotFound {
            ZooError::Missing {
                dir: entry.dir(root),
                what: "zoo entry",
                env: entry.env.clone(),
            }
        } else {
            ZooError::Io {
                path: path.clone(),
                source,
            }
        }
    })?;
    let rec: EntryRecord = serde_json::from_str(&text).map_err(|e| ZooError::Io {
        path: path.clone(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()),
    })?;
    // The learned attacks are checked one by one against their own metadata when used, so a
    // list grown in the config since the entry was recorded does not make the entry stale.
    if without_learned(&rec.config) != without_learned(entry) {
        return Err(ZooError::Mismatch {
            dir: entry.dir(root),
            config: config.to_path_buf(),
            field: "config",
            expected: format!("{entry:?}"),
            found: format!("{:?}", rec.config),
        });
    }
    Ok(rec)
}

/// The README's cell for an entry's further π⁻ sets (from scratch at other budgets, then
/// fine-tuned from the victim): each budget's median seed and return.
fn more_deceptive_cell(r: &EntryRecord) -> String {
    let sets = r
        .scratch_budgets
        .iter()
        .map(|b| ("from scratch", b))
        .chain(r.fine_tuned.iter().map(|b| ("fine-tuned", b)));
    let cells: Vec<String> = sets
        .map(|(kind, b)| {
            let m = b.policies.iter().find(|d| d.seed == b.median_seed);
            format!(
                "{kind} {} steps: {}",
                b.steps,
                m.map_or("—".into(), |d| format!(
                    "s{} {}",
                    d.seed,
                    crate::plot::mean_std(d.return_mean, d.return_std, 1)
                ))
            )
        })
        .collect();
    if cells.is_empty() {
        return "—".into();
    }
    cells.join("; ")
}

/// The README's cell for an entry's learned attacks: each with its ε, budget and wall time.
fn learned_cell(r: &EntryRecord) -> String {
    if r.learned.is_empty() {
        return "—".into();
    }
    r.learned
        .iter()
        .map(|l| {
            let eps = l.eps.map_or(String::new(), |e| format!(" ε {e}"));
            // The optimiser inside PA-AD's and the reachable π⁻'s training, as the artifact's
            // name spells it (`…-fgsm-…`, `…-pgd10-…`; see `artifacts::artifact_name`).
            let name = l.dir.rsplit('/').next().unwrap_or_default();
            let optimizer = name
                .split('-')
                .find(|t| {
                    *t == "fgsm"
                        || t.strip_prefix("pgd")
                            .is_some_and(|n| n.parse::<u32>().is_ok())
                })
                .map_or(String::new(), |o| format!(" {o}"));
            let unit = if l.attack == feint_attacks::AttackName::RobustSarsa {
                "iterations"
            } else {
                "steps"
            };
            format!(
                "{}{eps}{optimizer}, {} {unit}: {:.1}",
                l.attack,
                l.budget,
                l.train_wall_secs / 60.0
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// `experiments/zoo/README.md`: every entry's returns beside the random policy's.
pub fn readme(records: &[EntryRecord]) -> String {
    let mut rows = Vec::new();
    for r in records {
        let m = r
            .deceptive
            .iter()
            .find(|d| d.seed == r.median_deceptive_seed);
        let all: Vec<String> = r
            .deceptive
            .iter()
            .map(|d| format!("s{}: {:.1}", d.seed, d.return_mean))
            .collect();
        let wall = |p: &PolicyRecord| {
            p.train_wall_secs
                .map_or("—".into(), |s| format!("{:.1}", s / 60.0))
        };
        rows.push(vec![
            r.config.env.clone(),
            r.config.algo.to_string(),
            r.config.steps.to_string(),
            crate::plot::mean_std(r.victim.return_mean, r.victim.return_std, 1),
            crate::plot::mean_std(r.random.return_mean, r.random.return_std, 1),
            r.scripted.as_ref().map_or("—".into(), |p| {
                crate::plot::mean_std(p.return_mean, p.return_std, 1)
            }),
            wall(&r.victim),
            format!(
                "{} × {} steps",
                r.config.deceptive.algo, r.config.deceptive.steps
            ),
            m.map_or("—".into(), |d| {
                format!(
                    "s{}: {}",
                    d.seed,
                    crate::plot::mean_std(d.return_mean, d.return_std, 1)
                )
            }),
            all.join(", "),
            more_deceptive_cell(r),
            learned_cell(r),
        ]);
    }
    let episodes = records.first().map_or(0, |r| r.victim.episodes);
    format!(
        "# The victim zoo\n\n\
         Trained by `cargo run --release --bin experiment -- zoo` from `experiments/configs/zoo.ron`.\n\
         Returns are deterministic evaluations (mean action / argmax) over {episodes} episodes\n\
         (seed {ZOO_EVAL_SEED}; `feint eval --checkpoint DIR --episodes {episodes} --seed {ZOO_EVAL_SEED}` plays the\n\
         same episodes), mean ± std; the random policy samples the action space uniformly, and an\n\
         arcade game's scripted player (which reads the game's state) plays the same episodes.\n\
         Deceptive policies are stage 1 of the two-stage attack (trained on −r); attacks use the median seed.\n\
         Fine-tuned ones start from the victim (`feint train --init-from VICTIM --flip-reward`), as the paper's code does;\n\
         the arcade victims also have π⁻ from scratch at the paper's Atari budget (1M steps).\n\
         Learned attacks (the RS critic, the Snooping clone, the \"Optimal\", PA-AD and reachable two-stage adversaries) are trained\n\
         against the victim and loaded by the tables' cells; the critic and the clone serve every ε.\n\
         Training wall times are one thread on the 2-core reference machine, in minutes.\n\n{}",
        crate::plot::markdown_table(
            &[
                "env",
                "algo",
                "steps",
                "victim return",
                "random policy",
                "scripted player",
                "train min",
                "deceptive",
                "median deceptive return",
                "all deceptive seeds",
                "more π⁻: from scratch at other budgets, fine-tuned from the victim (median)",
                "learned attacks (train min)",
            ],
            &rows
        )
    ) + &replicates_section(records)
}

/// The victim's return at each of its training seeds (the entry's seed first, then the
/// replicates).
fn seed_returns(r: &EntryRecord) -> Vec<(u64, f64)> {
    std::iter::once(&r.victim)
        .chain(&r.replicates)
        .map(|p| (p.seed, p.return_mean))
        .collect()
}

/// The README's section on the victims' training seeds ([`ZooEntry::replicates`]): each
/// seed's return, their mean, and a defence's mean as a share of the vanilla (PPO) victim's
/// over the seeds both have — the like-for-like natural-return bar. Empty when no entry
/// has replicates.
fn replicates_section(records: &[EntryRecord]) -> String {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let mut rows = Vec::new();
    for r in records.iter().filter(|r| !r.replicates.is_empty()) {
        let own = seed_returns(r);
        let seeds: Vec<String> = own
            .iter()
            .map(|(seed, ret)| format!("s{seed}: {ret:.1}"))
            .collect();
        let returns: Vec<f64> = own.iter().map(|(_, ret)| *ret).collect();
        let vanilla = (r.config.algo != Algo::Ppo)
            .then(|| {
                records
                    .iter()
                    .find(|v| v.config.env == r.config.env && v.config.algo == Algo::Ppo)
            })
            .flatten()
            .map(seed_returns);
        let (matched, share, one_seed) = match vanilla {
            Some(v) => {
                // The seeds both victims have, with the defence's and the vanilla return.
                let both: Vec<(u64, f64, f64)> = (own.iter())
                    .filter_map(|&(seed, d)| {
                        v.iter()
                            .find(|(s, _)| *s == seed)
                            .map(|&(_, van)| (seed, d, van))
                    })
                    .collect();
                let d: Vec<f64> = both.iter().map(|&(_, d, _)| d).collect();
                let van: Vec<f64> = both.iter().map(|&(_, _, van)| van).collect();
                let common: Vec<String> =
                    both.iter().map(|(seed, ..)| format!("s{seed}")).collect();
                // One decimal: the bar is 80%, and 79.8% must not print as 80%.
                let pct = |x: f64, y: f64| format!("{:.1}%", 100.0 * x / y);
                if both.is_empty() {
                    (
                        "no common seed".to_string(),
                        "—".to_string(),
                        "—".to_string(),
                    )
                } else {
                    (
                        format!("{:.1} ({})", mean(&van), common.join(", ")),
                        pct(mean(&d), mean(&van)),
                        pct(own[0].1, v[0].1),
                    )
                }
            }
            None => ("—".into(), "—".into(), "—".into()),
        };
        rows.push(vec![
            r.config.env.clone(),
            r.config.algo.to_string(),
            seeds.join(", "),
            format!("{:.1}", mean(&returns)),
            matched,
            share,
            one_seed,
        ]);
    }
    if rows.is_empty() {
        return String::new();
    }
    format!(
        "\n## Training seeds of the victims\n\n\
         Victims retrained at further seeds (`replicates` in zoo.ron; same env, algorithm and steps,\n\
         in `victim-s<seed>/`), evaluated on the same episodes and never attacked. A victim's\n\
         natural return moves with its training seed; a defence is compared with the vanilla (PPO)\n\
         victim's mean over the seeds both have, beside the share the two zoo seeds alone give.\n\n{}",
        crate::plot::markdown_table(
            &[
                "env",
                "algo",
                "return by training seed (the zoo's first)",
                "mean",
                "vanilla at the same seeds",
                "share of vanilla, seed-matched",
                "share, zoo seeds only",
            ],
            &rows
        )
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(seed: u64, ret: f64) -> PolicyRecord {
        PolicyRecord {
            dir: String::new(),
            seed,
            return_mean: ret,
            return_std: 0.0,
            episodes: 1,
            train_wall_secs: None,
        }
    }

    #[test]
    fn median_is_the_middle_return() {
        let r = [
            rec(1, 5.0),
            rec(2, -3.0),
            rec(3, 1.0),
            rec(4, 9.0),
            rec(5, 0.0),
        ];
        assert_eq!(median_seed(&r), 3);
        assert_eq!(median_seed(&r[..4]), 3); // lower middle of -3, 1, 5, 9
        assert_eq!(median_seed(&[]), 0);
    }

    /// The π⁻ sets of an entry, their directories, budgets and algorithms: from scratch at
    /// the entry's budget, at a further budget (`scratch<steps>`), and fine-tuned from the
    /// victim (`ft<steps>`, the victim's algorithm), each variant naming itself as it parses.
    #[test]
    fn deceptive_sets_name_their_dirs_budgets_and_algorithms() {
        let e = ZooEntry {
            env: "pong".into(),
            algo: Algo::A2c,
            steps: 10,
            seed: 1,
            deceptive: DeceptiveSpec {
                algo: Algo::A2c,
                steps: 100,
                seeds: vec![1, 2],
                scratch_budgets: vec![BudgetSpec {
                    steps: 1000,
                    seeds: vec![3],
                }],
                fine_tuned: vec![BudgetSpec {
                    steps: 50,
                    seeds: vec![4],
                }],
            },
            learned: vec![],
            replicates: vec![],
            sa: Vec::new(),
            ppo: Vec::new(),
        };
        use DeceptiveVariant::{FineTuned, Scratch, ScratchFor};
        let sets = e.deceptive_sets();
        let want: Vec<(DeceptiveVariant, &[u64])> = vec![
            (Scratch, &[1, 2]),
            (ScratchFor(1000), &[3]),
            (FineTuned(50), &[4]),
        ];
        assert_eq!(sets, want);
        let root = Path::new("zoo");
        let names: Vec<String> = e
            .all_deceptive_dirs(root)
            .iter()
            .map(|d| {
                d.strip_prefix("zoo/pong-a2c")
                    .unwrap()
                    .display()
                    .to_string()
            })
            .collect();
        assert_eq!(
            names,
            [
                "deceptive-s1",
                "deceptive-s2",
                "deceptive-scratch1000-s3",
                "deceptive-ft50-s4"
            ]
        );
        assert_eq!(
            [Scratch, ScratchFor(1000), FineTuned(50)].map(|v| e.variant_steps(v)),
            [100, 1000, 50]
        );
        let spec = e.deceptive_spec(root, ScratchFor(1000), 3);
        assert_eq!((spec.steps, spec.algo, spec.flip), (1000, Algo::A2c, true));
        assert!(
            spec.init_from.is_none(),
            "a π⁻ from scratch starts from nothing"
        );
        let ft = e.deceptive_spec(root, FineTuned(50), 4);
        assert_eq!(
            ft.init_from.as_deref(),
            Some(Path::new("zoo/pong-a2c/victim"))
        );
        for v in [Scratch, ScratchFor(1000), FineTuned(50)] {
            assert_eq!(v.to_string().parse::<DeceptiveVariant>(), Ok(v));
        }
        for bad in ["scratch0", "scratchy", "ft", "1000"] {
            let err = bad.parse::<DeceptiveVariant>().unwrap_err();
            assert!(err.contains("scratch<steps>"), "{bad}: {err}");
        }
        // A record finds the median of each set, and none for a budget it does not have.
        let set = |steps, seed, ret| BudgetRecord {
            steps,
            policies: vec![rec(seed, ret)],
            median_seed: seed,
        };
        let record = EntryRecord {
            config: e.clone(),
            victim: rec(1, 0.0),
            deceptive: vec![rec(1, -1.0), rec(2, -2.0)],
            median_deceptive_seed: 2,
            scratch_budgets: vec![set(1000, 3, -5.0)],
            fine_tuned: vec![set(50, 4, -3.0)],
            random: rec(0, 0.0),
            scripted: None,
            learned: vec![],
            replicates: vec![],
        };
        assert_eq!(record.median(Scratch).map(|(s, _)| s), Some(2));
        let (seed, r) = record.median(ScratchFor(1000)).unwrap();
        assert_eq!((seed, r.map(|r| r.return_mean)), (3, Some(-5.0)));
        assert_eq!(record.median(FineTuned(50)).map(|(s, _)| s), Some(4));
        assert!(record.median(ScratchFor(50)).is_none());
        assert!(record.median(FineTuned(1000)).is_none());
        let cell = more_deceptive_cell(&record);
        assert_eq!(
            cell,
            "from scratch 1000 steps: s3 -5.0 ± 0.0; fine-tuned 50 steps: s4 -3.0 ± 0.0"
        );
    }

    #[test]
    fn missing_entry_names_the_command() {
        let e = ZooEntry {
            env: "hopper".into(),
            algo: Algo::Ppo,
            steps: 10,
            seed: 1,
            deceptive: DeceptiveSpec {
                algo: Algo::Ppo,
                steps: 10,
                seeds: vec![1],
                scratch_budgets: vec![],
                fine_tuned: vec![],
            },
            learned: vec![],
            replicates: vec![],
            sa: Vec::new(),
            ppo: Vec::new(),
        };
        let root = std::env::temp_dir().join("feint-zoo-test-missing");
        let err = load(&e.victim_dir(&root), "hopper", Algo::Ppo, "victim")
            .err()
            .expect("no checkpoint there");
        let msg = err.to_string();
        assert!(msg.contains("experiment -- zoo --env hopper"), "{msg}");
    }

    #[test]
    fn a_record_for_another_config_names_the_config_read() {
        let trained = ZooEntry {
            env: "pong".into(),
            algo: Algo::Dqn,
            steps: 10,
            seed: 1,
            deceptive: DeceptiveSpec {
                algo: Algo::A2c,
                steps: 10,
                seeds: vec![1],
                scratch_budgets: vec![],
                fine_tuned: vec![],
            },
            learned: vec![],
            replicates: vec![],
            sa: Vec::new(),
            ppo: Vec::new(),
        };
        let root =
            std::env::temp_dir().join(format!("feint-zoo-test-record-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(trained.dir(&root)).unwrap();
        let record = EntryRecord {
            config: trained.clone(),
            victim: rec(1, 0.0),
            deceptive: vec![rec(1, 0.0)],
            median_deceptive_seed: 1,
            scratch_budgets: vec![],
            fine_tuned: vec![],
            random: rec(0, 0.0),
            scripted: None,
            learned: vec![],
            replicates: vec![],
        };
        std::fs::write(
            trained.dir(&root).join("entry.json"),
            serde_json::to_string(&record).unwrap(),
        )
        .unwrap();
        let config = root.join("elsewhere").join("zoo.ron");
        assert_eq!(read_record(&trained, &config, &root).unwrap(), record);
        let asked = ZooEntry {
            seed: 2,
            ..trained.clone()
        };
        let msg = read_record(&asked, &config, &root).unwrap_err().to_string();
        let _ = std::fs::remove_dir_all(&root);
        let config = config.display().to_string();
        assert!(
            msg.contains(&format!("{config} says")) && msg.ends_with(&format!("or fix {config}")),
            "{msg}"
        );
        assert!(!msg.contains("experiments/configs"), "{msg}");
    }

    #[test]
    fn the_scripted_player_plays_the_zoo_episodes_of_arcade_games_only() {
        assert!(scripted_player_returns("hopper", 1, ZOO_EVAL_SEED).is_none());
        // Pong's scripted player wins every point it can reach; on two zoo episodes it
        // wins both games.
        let pong = scripted_player_returns("pong", 2, ZOO_EVAL_SEED).unwrap();
        assert_eq!(pong.returns.len(), 2);
        assert!(pong.returns.iter().all(|&r| r > 0.0), "{:?}", pong.returns);
        // The same seed plays the same episodes.
        assert_eq!(
            scripted_player_returns("pong", 2, ZOO_EVAL_SEED).unwrap(),
            pong
        );
    }

    #[test]
    fn a_record_without_a_scripted_player_still_reads() {
        let old = r#"{"dir":"","seed":0,"return_mean":0.0,"return_std":0.0,"episodes":1,"train_wall_secs":null}"#;
        let json = format!(
            r#"{{"config":{{"env":"hopper","algo":"ppo","steps":1,"seed":1,"deceptive":{{"algo":"ppo","steps":1,"seeds":[1]}}}},"victim":{old},"deceptive":[{old}],"median_deceptive_seed":1,"random":{old}}}"#
        );
        let record: EntryRecord = serde_json::from_str(&json).unwrap();
        assert_eq!(record.scripted, None);
        assert!(!serde_json::to_string(&record).unwrap().contains("scripted"));
    }

    /// A hopper entry of `algo` training `steps` at `seed`, with one π⁻ and nothing else.
    fn hopper_entry(algo: Algo, steps: u64, seed: u64) -> ZooEntry {
        ZooEntry {
            env: "hopper".into(),
            algo,
            steps,
            seed,
            deceptive: DeceptiveSpec {
                algo: Algo::Ppo,
                steps: 1,
                seeds: vec![1],
                scratch_budgets: Vec::new(),
                fine_tuned: Vec::new(),
            },
            learned: Vec::new(),
            replicates: Vec::new(),
            sa: Vec::new(),
            ppo: Vec::new(),
        }
    }

    /// An entry of `algo` on hopper at `seed` with replicate seeds `replicates` and the
    /// returns `returns` (the entry's seed first), as the zoo records it.
    fn seeded(algo: Algo, seed: u64, replicates: &[u64], returns: &[f64]) -> EntryRecord {
        let config = ZooEntry {
            replicates: replicates.to_vec(),
            ..hopper_entry(algo, 1, seed)
        };
        let seeds = std::iter::once(seed).chain(replicates.iter().copied());
        let mut recs = seeds.zip(returns).map(|(s, &r)| rec(s, r));
        EntryRecord {
            config,
            victim: recs.next().unwrap(),
            replicates: recs.collect(),
            deceptive: vec![rec(1, 0.0)],
            median_deceptive_seed: 1,
            scratch_budgets: Vec::new(),
            fine_tuned: Vec::new(),
            random: rec(0, 0.0),
            scripted: None,
            learned: Vec::new(),
        }
    }

    /// The seed-matched share compares a defence with the vanilla victim over the seeds both
    /// have (here 3 and 4, not the vanilla's 1), beside the zoo seeds' own ratio; a zoo without
    /// replicates has no such section.
    #[test]
    fn the_seed_matched_share_uses_the_seeds_both_victims_have() {
        let vanilla = seeded(Algo::Ppo, 3, &[1, 4], &[2400.0, 1800.0, 600.0]);
        let sa = seeded(Algo::SaPpo, 3, &[4, 5], &[1560.0, 1360.0, 9999.0]);
        let text = replicates_section(&[vanilla.clone(), sa]);
        let row = text.lines().find(|l| l.contains("| sa-ppo |")).unwrap();
        assert!(row.contains("s3: 1560.0, s4: 1360.0, s5: 9999.0"), "{row}");
        // Vanilla at s3, s4: 1500; SA-PPO at s3, s4: 1460 → 97.3%; the zoo seeds: 1560/2400.
        assert!(row.contains("| 1500.0 (s3, s4) | 97.3% | 65.0% |"), "{row}");
        let ppo = text.lines().find(|l| l.contains("| ppo |")).unwrap();
        assert!(ppo.contains("| 1600.0 | — | — | — |"), "{ppo}");
        let bare = seeded(Algo::Ppo, 3, &[], &[2400.0]);
        assert_eq!(replicates_section(&[bare]), "");
        assert!(!readme(&[seeded(Algo::Ppo, 3, &[], &[1.0])]).contains("Training seeds"));
    }

    /// Replicate seeds are trainings of their own, in `victim-s<seed>/`; a seed listed twice,
    /// or the victim's own, is refused naming the field.
    #[test]
    fn replicates_must_be_other_seeds_listed_once() {
        let config = Path::new("zoo.ron");
        let mut e = seeded(Algo::Ppo, 3, &[1, 4], &[0.0; 3]).config;
        assert!(e.check_fields(config).is_ok());
        let root = Path::new("zoo");
        let units = trainings(std::slice::from_ref(&e), root);
        let ids: Vec<&str> = units.iter().map(|t| t.id.as_str()).collect();
        assert_eq!(
            ids[..3],
            [
                "hopper-ppo/victim",
                "hopper-ppo/victim-s1",
                "hopper-ppo/victim-s4"
            ]
        );
        assert_eq!(units[2].dir, root.join("hopper-ppo/victim-s4"));
        for (bad, words) in [
            (vec![1, 3], "victim's own seed"),
            (vec![4, 4], "listed twice"),
        ] {
            e.replicates = bad;
            let err = e.check_fields(config).unwrap_err().to_string();
            assert!(err.contains("`replicates`") && err.contains(words), "{err}");
            assert!(
                err.starts_with("zoo.ron: the `hopper-ppo` entry's"),
                "{err}"
            );
        }
    }

    /// Trains `e`'s victim for seconds under a fresh root named after `tag`, checking that
    /// `e` accepts its fields and the finished checkpoint; returns the root, the victim's
    /// directory and its recorded config.
    fn trained_victim(tag: &str, e: &ZooEntry) -> (PathBuf, PathBuf, serde_json::Value) {
        let config = Path::new("zoo.ron");
        let root =
            std::env::temp_dir().join(format!("feint-zoo-test-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        e.check_fields(config).unwrap();
        let dir = e.victim_dir(&root);
        ensure_checkpoint(&dir, &e.victim_spec(), config, false).unwrap();
        assert!(check_existing(&dir, &e.victim_spec(), config).unwrap() == TrainState::Done);
        let meta = checkpoint::read_meta(&dir).unwrap();
        (root, dir, meta.config)
    }

    /// Why entry `e` refuses the victim checkpoint in `dir`.
    fn refusal(dir: &Path, e: &ZooEntry) -> String {
        let err = check_existing(dir, &e.victim_spec(), Path::new("zoo.ron")).unwrap_err();
        err.to_string()
    }

    /// Why `e`'s fields are refused.
    fn field_refusal(e: &ZooEntry) -> String {
        e.check_fields(Path::new("zoo.ron"))
            .unwrap_err()
            .to_string()
    }

    /// A regularised victim is checked against its entry's `sa`: a run trained with κ 0.3
    /// passes an entry that says so and is refused by one that does not, naming the setting
    /// that reproduces it; `sa` on an algorithm without a regulariser, or a bad key, is
    /// refused naming the field.
    #[test]
    fn a_regularised_victim_must_match_its_entrys_sa_settings() {
        let e = ZooEntry {
            sa: vec!["kappa=0.3".into()],
            ..hopper_entry(Algo::SaPpo, 2048, 1)
        };
        let (root, dir, config) = trained_victim("sa", &e);
        assert_eq!(config["sa"]["kappa"], 0.3, "trained with the entry's κ");
        let bare = ZooEntry {
            sa: Vec::new(),
            ..e.clone()
        };
        let err = refusal(&dir, &bare);
        assert!(
            err.contains(r#"was trained with sa = ["kappa=0.3"], zoo.ron says []"#),
            "{err}"
        );
        let other = ZooEntry {
            sa: vec!["kappa=0.3".into(), "pgd_steps=5".into()],
            ..e.clone()
        };
        assert!(refusal(&dir, &other).contains("sa ="));
        let _ = std::fs::remove_dir_all(&root);

        let err = field_refusal(&ZooEntry {
            algo: Algo::AtlaPpo,
            ..e.clone()
        });
        assert!(err.contains("`sa`") && err.contains("drop `sa`"), "{err}");
        let err = field_refusal(&ZooEntry {
            sa: vec!["kapa=0.3".into()],
            ..e
        });
        assert!(err.contains("`sa`") && err.contains("`kapa`"), "{err}");
    }

    /// A PPO-family victim is checked against its entry's `ppo`, as against `sa`: a run
    /// trained with an entropy bonus passes an entry that says so and is refused by one that
    /// does not, naming the setting; `ppo` on DQN, or a bad key, is refused naming the field.
    #[test]
    fn a_victim_must_match_its_entrys_ppo_settings() {
        let e = ZooEntry {
            ppo: vec!["ent_coef=0.01".into()],
            ..hopper_entry(Algo::Ppo, 2048, 1)
        };
        let (root, dir, config) = trained_victim("ppo", &e);
        assert_eq!(config["ent_coef"], 0.01, "trained with the entry's setting");
        let bare = ZooEntry {
            ppo: Vec::new(),
            ..e.clone()
        };
        let err = refusal(&dir, &bare);
        assert!(
            err.contains(r#"was trained with ppo = ["ent_coef=0.01"], zoo.ron says []"#),
            "{err}"
        );
        // A replicate is a victim too; a π⁻ trains with its own preset, unchecked.
        assert_eq!(e.replicate_spec(2).ppo_settings, Some(&e.ppo[..]));
        let pi = e.deceptive_spec(&root, DeceptiveVariant::Scratch, 1);
        assert_eq!(pi.ppo_settings, None);
        // A victim of another network size is refused naming the network, which no `ppo`
        // setting can name.
        let mut opts = TrainOptions::new("hopper", Algo::Ppo, 2048, 1, &dir);
        opts.force = true;
        opts.eval_episodes = 0;
        opts.network = feint_agents::nn::MlpSpec {
            hidden: vec![32],
            activation: feint_agents::nn::Activation::Tanh,
        };
        train(&opts).unwrap();
        let err = refusal(&dir, &bare);
        assert!(
            err.contains("was trained with network = [32] Tanh, zoo.ron says [64, 64] Tanh"),
            "{err}"
        );
        let _ = std::fs::remove_dir_all(&root);

        let err = field_refusal(&ZooEntry {
            algo: Algo::Dqn,
            ..e.clone()
        });
        assert!(err.contains("`ppo`") && err.contains("drop `ppo`"), "{err}");
        let err = field_refusal(&ZooEntry {
            ppo: vec!["entcoef=0.01".into()],
            ..e
        });
        assert!(err.contains("`ppo`") && err.contains("`entcoef`"), "{err}");
    }
}
