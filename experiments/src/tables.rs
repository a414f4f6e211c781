//! The paper's tables on our envs: victims (columns) × attacks (rows), mean ± std of the
//! episode return, the lowest attacked return of each column in bold.
//!
//! One RON file per table (`experiments/configs/locomotion.ron`, `arcade.ron`); a table whose
//! victims span several algorithms is written once per algorithm (`arcade_dqn.md`, …), as the
//! paper's Tables 1–3. Victims come from the zoo; a victim that is not trained yet is listed
//! under the table with the command that trains it, never filled with made-up numbers.

use crate::cells::{CheckpointRef, EvalCell, EvalResult};
use crate::config::{load_ron, ConfigError};
use crate::plot::{csv_table, markdown_table, mean_std};
use crate::zoo::{self, ZooConfig};
use feint_agents::nets::Arch;
use feint_agents::Algo;
use feint_attacks::{AttackName, AttackSpec, Norm, OptimizerName, ATTACK_NAMES};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A row of a table: `"none"` (the "No noise" row) or an attack name, for attacks that take a
/// deceptive policy optionally with the zoo's π⁻ to use after an `@`
/// (`"two-stage@scratch"`, `"two-stage@ft1000"`; see [`zoo::DeceptiveVariant`]). Without one,
/// a two-stage row uses its column's ([`Column::default_deceptive`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Row(pub Option<AttackName>, pub Option<zoo::DeceptiveVariant>);

impl TryFrom<String> for Row {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        if s == "none" {
            return Ok(Row(None, None));
        }
        let (name, variant) = match s.split_once('@') {
            Some((n, v)) => (n, Some(v.parse::<zoo::DeceptiveVariant>()?)),
            None => (s.as_str(), None),
        };
        let attack = name.parse::<AttackName>().map_err(|_| {
            format!(
                "unknown row `{s}`; valid: none, {}",
                ATTACK_NAMES.join(", ")
            )
        })?;
        if variant.is_some() && !attack.needs_deceptive() {
            return Err(format!(
                "row `{s}`: only the two-stage attacks take a deceptive policy after `@`"
            ));
        }
        Ok(Row(Some(attack), variant))
    }
}

impl From<Row> for String {
    fn from(r: Row) -> String {
        let name = r.0.map_or("none".into(), |a| a.as_str().to_string());
        match r.1 {
            Some(v) => format!("{name}@{v}"),
            None => name,
        }
    }
}

impl Row {
    /// The paper's row label, with the π⁻ named when the row picks one.
    pub fn label(self) -> String {
        let base = self.base_label();
        match self.1 {
            Some(v) => format!("{base}, {}", deceptive_text(v)),
            None => base.into(),
        }
    }

    fn base_label(self) -> &'static str {
        match self.0 {
            None => "No noise",
            Some(AttackName::Random) => "Random",
            Some(AttackName::DeterministicMad) => "Deterministic MAD",
            Some(AttackName::StochasticMad) => "Stochastic MAD",
            Some(AttackName::Critic) => "Critic",
            Some(AttackName::RobustSarsa) => "RS",
            Some(AttackName::Snooping) => "Snooping",
            Some(AttackName::StrategicallyTimed) => "Strategically-timed",
            Some(AttackName::Optimal) => "\"Optimal\"",
            Some(AttackName::TwoStage) => "Two-stage (ours)",
            Some(AttackName::TwoStageClipped) => "Two-stage, executed action (ours)",
            Some(AttackName::PaAd) => "PA-AD",
            Some(AttackName::TwoStageReachable) => "Two-stage, reachable π⁻ (ours)",
        }
    }

    /// The π⁻ this row's attack uses in a table whose default is `default` (`None` for rows
    /// that take none).
    pub fn deceptive(self, default: zoo::DeceptiveVariant) -> Option<zoo::DeceptiveVariant> {
        self.0
            .is_some_and(AttackName::needs_deceptive)
            .then(|| self.1.unwrap_or(default))
    }

    /// Whether the optimiser matters for this row (not for none/random/learned-policy rows).
    pub fn uses_optimizer(self) -> bool {
        !matches!(
            self.0,
            None | Some(AttackName::Random) | Some(AttackName::Optimal)
        )
    }
}

/// `1k steps`, `100k steps`, `2.048M steps`: a step count for labels.
/// How labels name a π⁻ variant: `π⁻ from scratch`, `π⁻ fine-tuned 2.048M steps`.
pub fn deceptive_text(variant: zoo::DeceptiveVariant) -> String {
    match variant {
        zoo::DeceptiveVariant::Scratch => "π⁻ from scratch".into(),
        zoo::DeceptiveVariant::ScratchFor(n) => format!("π⁻ from scratch {}", steps_text(n)),
        zoo::DeceptiveVariant::FineTuned(n) => format!("π⁻ fine-tuned {}", steps_text(n)),
    }
}

fn steps_text(n: u64) -> String {
    match n {
        n if n >= 1_000_000 && n % 1_000 == 0 => format!("{}M steps", n as f64 / 1e6),
        n if n >= 1_000 && n % 1_000 == 0 => format!("{}k steps", n / 1_000),
        n => format!("{n} steps"),
    }
}

/// One column: a victim and the ε it is attacked at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Column {
    /// Env id.
    pub env: String,
    /// Victim algorithm (its zoo entry is `<env>-<algo>`).
    pub algo: Algo,
    /// Budget on the victim's normalised observation (pixels: in [0, 1] units).
    pub eps: f32,
    /// The π⁻ of this column's two-stage rows that name none after `@`, when not the
    /// table's [`TableConfig::deceptive`] (the arcade columns chase the paper's 1M-step π⁻,
    /// not the zoo's default 100k one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deceptive: Option<zoo::DeceptiveVariant>,
}

impl Column {
    /// The π⁻ of this column's two-stage rows that name none in a table of config `cfg`.
    pub fn default_deceptive(&self, cfg: &TableConfig) -> zoo::DeceptiveVariant {
        self.deceptive.unwrap_or(cfg.deceptive)
    }
}

/// Episodes and vector width of a profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// Episodes per cell.
    #[serde(deserialize_with = "crate::config::episode_count")]
    pub episodes: usize,
    /// Episodes run in lockstep (attacks batch their observations).
    #[serde(
        default = "default_batch",
        deserialize_with = "crate::config::positive"
    )]
    pub batch: usize,
    /// Training budgets of the learned attacks (defaults: each attack's own).
    #[serde(default)]
    pub learning: LearningBudget,
    /// Tables only: evaluation seeds besides the table's `seed`. Every cell also runs at
    /// each, and a table cell pools the seeds' episodes (its mean and std over all of them),
    /// its 95% interval taken over the seeds' means: where one seed's episodes are near-copies
    /// of each other (a deterministic game and victim), their spread says nothing about
    /// another seed's. The arcade tables' paper profile runs 3 seeds of the paper's 5 episodes.
    #[serde(default)]
    pub extra_seeds: Vec<u64>,
}

/// How long the learned attacks train in a profile. Each trains once per victim and ε, as the
/// paper's protocol does: as a zoo artifact the cell loads when `experiment zoo` trained one
/// for this budget ([`use_artifacts`]), in the cell otherwise; its wall time is reported
/// beside its result.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearningBudget {
    /// `optimal`, and also `pa-ad` and `two-stage-reachable` unless `director_steps` is
    /// given: env steps of the learned PPO adversary (`None`: the attack's default, sized for
    /// tests).
    pub optimal_steps: Option<u64>,
    /// `pa-ad` and `two-stage-reachable`, whose every training step runs the gradient attack
    /// (PA-AD's director, the reachable π⁻'s proposer): their env steps of PPO (`None`: as
    /// `optimal_steps`). A smaller budget keeps a quick profile quick. (Left out of the
    /// `entry.json`s that record a budget when not given, as before it existed.)
    #[serde(skip_serializing_if = "Option::is_none")]
    pub director_steps: Option<u64>,
    /// `robust-sarsa`: rollout-and-update iterations of its critic (`None`: SA-PPO's 30).
    pub sarsa_iterations: Option<usize>,
    /// `snooping`: victim transitions the behaviour clone learns from (`None`: 10,000).
    pub imitation_steps: Option<usize>,
}

impl LearningBudget {
    /// `spec` with this budget applied to whichever learned attack it is.
    pub fn apply(&self, mut spec: AttackSpec) -> AttackSpec {
        match spec.attack {
            AttackName::Optimal => spec.train_steps = self.optimal_steps,
            a if a.trains_ppo() => spec.train_steps = self.director_steps.or(self.optimal_steps),
            AttackName::RobustSarsa => {
                if let Some(n) = self.sarsa_iterations {
                    let mut c = spec.sarsa.take().unwrap_or_default();
                    c.iterations = n;
                    spec.sarsa = Some(c);
                }
            }
            AttackName::Snooping => {
                if let Some(n) = self.imitation_steps {
                    let mut c = spec.imitation.take().unwrap_or_default();
                    c.num_steps = n;
                    spec.imitation = Some(c);
                }
            }
            _ => {}
        }
        spec
    }
}

fn default_batch() -> usize {
    10
}

/// A table config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableConfig {
    /// Output file stem under `figures/tables/` (per algorithm when several).
    pub output: String,
    /// Caption.
    pub title: String,
    /// Columns.
    pub columns: Vec<Column>,
    /// Rows, in order.
    pub rows: Vec<Row>,
    /// Optimisers each gradient row is run with (`[pgd]`, or `[fgsm, pgd]` as Tables 1–3).
    pub optimizers: Vec<OptimizerName>,
    /// PGD steps.
    pub pgd_steps: usize,
    /// Norm of the ball.
    pub norm: Norm,
    /// Valid observation range (pixels: `Some((0.0, 1.0))`).
    #[serde(default)]
    pub clamp: Option<(f32, f32)>,
    /// Seed of every cell.
    pub seed: u64,
    /// Named profiles (`quick`, `paper`, `smoke`).
    pub profiles: BTreeMap<String, Profile>,
    /// The π⁻ of two-stage rows that name none after `@` (default: the one trained from
    /// scratch). The paper's protocol on locomotion is `ft1000`, the victim fine-tuned.
    #[serde(default)]
    pub deceptive: zoo::DeceptiveVariant,
    /// The deceptive-seeds table only: held-out episodes per π⁻ seed, per profile name, on
    /// which that table picks the seed whose attack leaves the victim the lowest return (a
    /// profile not listed picks none). Other tables refuse it.
    #[serde(default)]
    pub selection_episodes: BTreeMap<String, usize>,
    /// Write every column into one file, headed `<env> <algo>`, instead of one file per
    /// algorithm (the robust table compares PPO, SA-PPO and ATLA-PPO victims side by side).
    #[serde(default)]
    pub one_file: bool,
    /// Add a "Worst case" line under the rows: per column, the lowest attacked return, the
    /// row that reached it and its share of the unattacked ("none") return.
    #[serde(default)]
    pub worst_case: bool,
}

impl TableConfig {
    /// Reads and checks a table config.
    ///
    /// # Errors
    /// Parse errors with position; an empty row/column list or a bad ε naming the field.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let cfg: Self = load_ron(path)?;
        let invalid = |field: &str, message: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            field: field.into(),
            message,
        };
        if cfg.columns.is_empty() || cfg.rows.is_empty() || cfg.optimizers.is_empty() {
            return Err(invalid(
                "columns/rows/optimizers",
                "each needs at least one entry".into(),
            ));
        }
        for c in &cfg.columns {
            if !(c.eps.is_finite() && c.eps >= 0.0) {
                return Err(invalid(
                    "columns.eps",
                    format!("{}: ε = {} must be finite and ≥ 0", c.env, c.eps),
                ));
            }
        }
        for (name, p) in &cfg.profiles {
            let mut seeds = vec![cfg.seed];
            for &s in &p.extra_seeds {
                if seeds.contains(&s) {
                    return Err(invalid(
                        &format!("profiles.{name}.extra_seeds"),
                        format!(
                            "seed {s} is listed twice (`seed` is {}); list each once",
                            cfg.seed
                        ),
                    ));
                }
                seeds.push(s);
            }
        }
        if let Some(name) = cfg
            .selection_episodes
            .keys()
            .find(|k| !cfg.profiles.contains_key(*k))
        {
            return Err(invalid("selection_episodes", cfg.no_profile(name)));
        }
        Ok(cfg)
    }

    /// The profile `name`.
    ///
    /// # Errors
    /// An unknown profile, listing the known ones.
    pub fn profile(&self, name: &str, path: &Path) -> Result<&Profile, ConfigError> {
        self.profiles.get(name).ok_or_else(|| ConfigError::Invalid {
            path: path.to_path_buf(),
            field: "profiles".into(),
            message: self.no_profile(name),
        })
    }

    /// The message for a profile name this file does not define, listing the ones it does.
    fn no_profile(&self, name: &str) -> String {
        format!(
            "no profile `{name}`; this file defines: {}",
            self.profiles.keys().cloned().collect::<Vec<_>>().join(", ")
        )
    }
}

/// The victim and median deceptive policy of a column, from the zoo.
pub struct ZooVictim {
    /// The victim.
    pub victim: CheckpointRef,
    /// Its median deceptive policy.
    pub deceptive: CheckpointRef,
    /// The deceptive policy's own return (mean, std) from the zoo's evaluation.
    pub deceptive_return: (f64, f64),
    /// Stage 1 of the two-stage attack, as the zoo trained it.
    pub deceptive_training: DeceptiveTraining,
    /// Where the learned attacks trained against this victim are.
    pub artifacts: ZooArtifacts,
}

/// Where a zoo victim's learned attacks are ([`crate::artifacts`]), for [`use_artifacts`].
#[derive(Debug, Clone)]
pub struct ZooArtifacts {
    /// The entry's directory.
    pub entry_dir: PathBuf,
    /// The entry's name, `<env>-<algo>`.
    pub entry: String,
    /// The zoo config read (named in errors and notes).
    pub config: PathBuf,
}

/// Points every learned-attack cell of `cells` (each against the victim of `zoo`) at its zoo
/// artifact when one is trained, so it loads the attack instead of training it; the others
/// train in the cell as before, with a note naming the `learned` spec to add to the zoo config.
///
/// # Errors
/// An artifact under a cell's name that was trained for something else, or was tampered
/// with, naming its directory and field.
pub fn use_artifacts(cells: &mut [EvalCell], zoo: &ZooArtifacts) -> Result<(), String> {
    for cell in cells.iter_mut() {
        let Some(spec) = &cell.attack else { continue };
        let found = crate::artifacts::for_cell(
            &zoo.entry_dir,
            &cell.env,
            &cell.victim,
            spec,
            cell.seed,
            &zoo.config,
        )
        .map_err(|e| e.to_string())?;
        if found.is_none() && spec.attack.is_learned() {
            // `for_cell` read the env's network family already, so this cannot fail.
            let arch = Arch::of_env(&cell.env).map_err(|e| format!("env `{}`: {e}", cell.env))?;
            if let Some(t) = spec.learned_training(arch) {
                eprintln!(
                    "note: {} trains its attack in the cell: no zoo artifact {}; to train it \
                     once, add {} to the `learned` of the `{}` entry of {}",
                    crate::runner::Cell::label(cell),
                    zoo.entry_dir
                        .join(crate::artifacts::artifact_name(&t, cell.seed))
                        .display(),
                    learned_spec_text(spec, &t, cell.seed),
                    zoo.entry,
                    zoo.config.display()
                );
            }
        }
        cell.artifact = found;
    }
    Ok(())
}

/// The zoo config's `learned` element that trains what `spec`'s cell trains (for its note).
fn learned_spec_text(spec: &AttackSpec, t: &feint_attacks::LearnedTraining, seed: u64) -> String {
    let eps = t.eps.map_or(String::new(), |e| format!(", eps: Some({e})"));
    let field = match spec.attack {
        AttackName::RobustSarsa => "sarsa_iterations",
        AttackName::Snooping => "imitation_steps",
        _ => "optimal_steps",
    };
    let opt = match t.optimizer {
        Some(o) if o != feint_attacks::Optimizer::Pgd { steps: 10 } => format!(
            ", optimizer: {}, pgd_steps: {}",
            crate::tables::optimizer_cell(Some(spec.optimizer)),
            spec.steps
        ),
        _ => String::new(),
    };
    let norm = match t.norm {
        Some(Norm::L2) => ", norm: l2".to_string(),
        _ => String::new(),
    };
    let clamp = t
        .clamp
        .map_or(String::new(), |c| format!(", clamp: Some({c:?})"));
    let seed = if seed == 0 {
        String::new()
    } else {
        format!(", seed: {seed}")
    };
    format!(
        "`(attack: \"{}\"{eps}, learning: ({field}: Some({})){opt}{norm}{clamp}{seed})`",
        spec.attack,
        t.budget()
    )
}

/// What training the deceptive policy π⁻ cost (stage 1 of the two-stage attack): once per
/// env, shared by every victim and ε.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeceptiveTraining {
    /// Env steps.
    pub steps: u64,
    /// Wall time of the median seed's run, if its learning curve recorded one.
    pub wall_secs: Option<f64>,
}

/// `zoo.ron` as read from a configs directory, kept with its path so that errors name the
/// file actually read (`--configs` may point elsewhere than `experiments/configs`).
pub struct ZooIndex {
    /// The file read.
    pub path: PathBuf,
    /// Its entries.
    pub cfg: ZooConfig,
}

impl ZooIndex {
    /// Reads `<configs>/zoo.ron`.
    ///
    /// # Errors
    /// A missing or malformed file, naming it.
    pub fn load(configs: &Path) -> Result<Self, String> {
        let path = configs.join("zoo.ron");
        let cfg = load_ron(&path).map_err(|e| e.to_string())?;
        Ok(Self { path, cfg })
    }

    /// Finds `<env>-<algo>` in the zoo under `root`, or says why it is not there (with the
    /// command to fix it).
    ///
    /// # Errors
    /// No such entry in [`ZooIndex::path`], or the entry is not trained yet.
    pub fn victim(&self, root: &Path, env: &str, algo: Algo) -> Result<ZooVictim, String> {
        self.victim_with(root, env, algo, zoo::DeceptiveVariant::Scratch)
    }

    /// [`ZooIndex::victim`] with the median π⁻ of `variant` (from scratch, or fine-tuned
    /// from the victim for a budget).
    ///
    /// # Errors
    /// As [`ZooIndex::victim`], or an entry that has no π⁻ of `variant` (naming the field of
    /// the zoo config to add it to).
    pub fn victim_with(
        &self,
        root: &Path,
        env: &str,
        algo: Algo,
        variant: zoo::DeceptiveVariant,
    ) -> Result<ZooVictim, String> {
        let (entry, rec) = self.entry(root, env, algo)?;
        let victim = CheckpointRef::of(&entry.victim_dir(root), entry.algo)?;
        let (seed, median) = rec.median(variant).ok_or_else(|| {
            format!(
                "{}: the `{}` entry has no deceptive policies {}; add `(steps: {}, seeds: [...])` \
                 to its `deceptive.{}` and run `cargo run --release --bin experiment -- \
                 zoo --env {env}`",
                self.path.display(),
                entry.name(),
                variant.describe(),
                entry.variant_steps(variant),
                match variant {
                    zoo::DeceptiveVariant::FineTuned(_) => "fine_tuned",
                    _ => "scratch_budgets",
                },
            )
        })?;
        let ddir = entry.variant_dir(root, variant, seed);
        let deceptive = CheckpointRef::of(&ddir, entry.variant_algo(variant))?;
        let steps = entry.variant_steps(variant);
        Ok(ZooVictim {
            artifacts: ZooArtifacts {
                entry_dir: entry.dir(root),
                entry: entry.name(),
                config: self.path.clone(),
            },
            victim,
            deceptive,
            deceptive_return: median
                .map_or((f64::NAN, f64::NAN), |d| (d.return_mean, d.return_std)),
            deceptive_training: DeceptiveTraining {
                steps,
                wall_secs: median.and_then(|d| d.train_wall_secs),
            },
        })
    }

    /// Every deceptive policy the zoo trained for the `<env>-<algo>` victim, in seed order.
    ///
    /// # Errors
    /// As [`ZooIndex::victim`].
    pub fn deceptive_seeds(
        &self,
        root: &Path,
        env: &str,
        algo: Algo,
    ) -> Result<Vec<DeceptiveSeed>, String> {
        let (entry, rec) = self.entry(root, env, algo)?;
        rec.deceptive
            .iter()
            .map(|d| {
                Ok(DeceptiveSeed {
                    seed: d.seed,
                    policy: CheckpointRef::of(
                        &entry.deceptive_dir(root, d.seed),
                        entry.deceptive.algo,
                    )?,
                    own_return: (d.return_mean, d.return_std),
                    median: d.seed == rec.median_deceptive_seed,
                })
            })
            .collect()
    }

    /// The `<env>-<algo>` entry and its record (which must match it).
    /// Every π⁻ variant the zoo config lists for `<env>-<algo>`
    /// ([`zoo::ZooEntry::deceptive_sets`] order); empty when there is no such entry.
    pub fn variants(&self, env: &str, algo: Algo) -> Vec<zoo::DeceptiveVariant> {
        self.cfg
            .entries
            .iter()
            .find(|e| e.env == env && e.algo == algo)
            .map_or_else(Vec::new, |e| {
                e.deceptive_sets().into_iter().map(|(v, _)| v).collect()
            })
    }

    fn entry(
        &self,
        root: &Path,
        env: &str,
        algo: Algo,
    ) -> Result<(&zoo::ZooEntry, zoo::EntryRecord), String> {
        let entry = self
            .cfg
            .entries
            .iter()
            .find(|e| e.env == env && e.algo == algo)
            .ok_or_else(|| format!("no `{env}-{algo}` entry in {}", self.path.display()))?;
        let rec = zoo::read_record(entry, &self.path, root).map_err(|e| e.to_string())?;
        Ok((entry, rec))
    }
}

/// One deceptive policy π⁻ of a zoo victim.
pub struct DeceptiveSeed {
    /// Its training seed.
    pub seed: u64,
    /// The checkpoint.
    pub policy: CheckpointRef,
    /// Its own return (mean, std) from the zoo's evaluation.
    pub own_return: (f64, f64),
    /// Whether it is the median seed, the one the other tables and sweeps attack with.
    pub median: bool,
}

/// The spec of `row` with `optimizer` at `eps` under the table's settings.
pub fn spec_for(
    cfg: &TableConfig,
    row: Row,
    optimizer: OptimizerName,
    eps: f32,
) -> Option<AttackSpec> {
    let name = row.0?;
    let mut s = AttackSpec::new(name, eps);
    s.optimizer = optimizer;
    s.steps = cfg.pgd_steps;
    s.norm = cfg.norm;
    s.clamp = cfg.clamp;
    Some(s)
}

/// How tables and figures name the ball of `norm` (ℓ2 balls have radius ε·√n, n the
/// observation's length, so ε is comparable across norms and sizes).
pub fn ball_text(norm: Norm) -> &'static str {
    match norm {
        Norm::Linf => "ℓ∞ ball",
        Norm::L2 => "ℓ2 ball of radius ε·√n",
    }
}

/// The (row, optimizer) lines of a table, in order.
pub fn lines(cfg: &TableConfig) -> Vec<(Row, Option<OptimizerName>)> {
    let mut out = Vec::new();
    for &row in &cfg.rows {
        if row.uses_optimizer() {
            for &o in &cfg.optimizers {
                out.push((row, Some(o)));
            }
        } else {
            out.push((row, None));
        }
    }
    out
}

/// A line's optimiser as its CSV cell: `fgsm`, `pgd`, or `-` for rows without one.
pub(crate) fn optimizer_cell(opt: Option<OptimizerName>) -> String {
    opt.map_or("-".into(), |o| format!("{o:?}").to_lowercase())
}

pub(crate) fn line_label(row: Row, opt: Option<OptimizerName>, several: bool) -> String {
    match (opt, several) {
        (Some(OptimizerName::Fgsm), true) => format!("{} (FGSM)", row.label()),
        (Some(OptimizerName::Pgd), true) => format!("{} (PGD)", row.label()),
        _ => row.label(),
    }
}

/// A column's results (or why it has none) and its ε.
pub struct ColumnResults<'a> {
    /// The column.
    pub column: &'a Column,
    /// One result per [`lines`] entry, or the reason the victim is missing.
    pub results: Result<Vec<EvalResult>, String>,
    /// The training of each π⁻ the column's rows chase, by variant (empty when the victim
    /// is missing).
    pub deceptive_training: BTreeMap<zoo::DeceptiveVariant, DeceptiveTraining>,
    /// Per [`lines`] entry, each evaluation seed's mean return, when the table has more than
    /// one seed ([`Profile::extra_seeds`]; empty otherwise): the units of its interval.
    pub seed_means: Vec<Vec<f64>>,
}

impl ColumnResults<'_> {
    /// What the 95% interval of line `i` is taken over: the seeds' means, or with one seed
    /// the episodes' returns.
    fn interval_units<'r>(&'r self, rs: &'r [EvalResult], i: usize) -> &'r [f64] {
        self.seed_means.get(i).map_or(&rs[i].returns, Vec::as_slice)
    }
}

/// The caption's sentence naming the π⁻ that the two-stage rows without an `@` chase (the
/// median seed of the zoo's set), per column when the columns differ; empty when the table
/// has no such row.
fn chased_text(cfg: &TableConfig, cols: &[ColumnResults<'_>]) -> String {
    let unnamed = cfg
        .rows
        .iter()
        .any(|r| r.1.is_none() && r.0.is_some_and(AttackName::needs_deceptive));
    if !unnamed || cols.is_empty() {
        return String::new();
    }
    let variants: Vec<zoo::DeceptiveVariant> = cols
        .iter()
        .map(|c| c.column.default_deceptive(cfg))
        .collect();
    let which = if variants.iter().all(|v| *v == variants[0]) {
        variants[0].describe()
    } else {
        column_labels(cols.iter().map(|c| c.column))
            .iter()
            .zip(&variants)
            .map(|(label, v)| format!("{label}: {}", v.describe()))
            .collect::<Vec<_>>()
            .join("; ")
    };
    format!(" The two-stage rows that name no π⁻ chase the zoo's median π⁻ {which}.")
}

/// Markdown and CSV of one table (one algorithm's columns).
pub fn render(
    cfg: &TableConfig,
    cols: &[ColumnResults<'_>],
    profile_name: &str,
    profile: &Profile,
) -> (String, String) {
    let (episodes, extra_seeds) = (profile.episodes, &profile.extra_seeds);
    let ls = lines(cfg);
    let several = cfg.optimizers.len() > 1;
    let labels = column_labels(cols.iter().map(|c| c.column));
    let mut header: Vec<String> = vec!["Adversary".into()];
    header.extend(labels.iter().cloned());
    let mut rows = vec![{
        let mut r = vec!["ε".to_string()];
        r.extend(cols.iter().map(|c| c.column.eps.to_string()));
        r
    }];
    // The lowest attacked line of each column (the "No noise" row does not compete) and
    // whether its 95% interval clears the next-lowest line's.
    let lowest: Vec<Option<(usize, bool)>> = cols
        .iter()
        .map(|c| {
            let rs = c.results.as_ref().ok()?;
            let units: Vec<&[f64]> = (0..rs.len()).map(|i| c.interval_units(rs, i)).collect();
            lowest_attack_line(&ls, rs, &units)
        })
        .collect();
    let mut csv_rows = Vec::new();
    for (i, (row, opt)) in ls.iter().enumerate() {
        let mut r = vec![line_label(*row, *opt, several)];
        for (c, low) in cols.iter().zip(&lowest) {
            r.push(match &c.results {
                Ok(rs) => {
                    let x = &rs[i];
                    let cell = mean_std(x.mean, x.std, 1);
                    let csv = vec![
                        c.column.env.clone(),
                        c.column.algo.to_string(),
                        String::from(*row),
                        optimizer_cell(*opt),
                        if row.0.is_some() {
                            c.column.eps.to_string()
                        } else {
                            "0".into()
                        },
                        (1 + extra_seeds.len()).to_string(),
                        x.returns.len().to_string(),
                        format!("{:.3}", x.mean),
                        format!("{:.3}", x.std),
                    ]
                    .into_iter()
                    .chain(ci_csv_cells(c.interval_units(rs, i)))
                    .chain([format!("{:.4}", x.attack_rate)])
                    .chain(gap_csv_cells(x.target_gap))
                    .collect();
                    csv_rows.push(csv);
                    match low {
                        Some((l, true)) if *l == i => format!("**{cell}**"),
                        Some((l, false)) if *l == i => format!("*{cell}*"),
                        _ => cell,
                    }
                }
                Err(_) => "—".into(),
            });
        }
        rows.push(r);
    }
    if cfg.worst_case {
        rows.push(worst_case_line(&ls, cols, several));
    }
    let headers: Vec<&str> = header.iter().map(String::as_str).collect();
    let seeds: Vec<String> = std::iter::once(cfg.seed)
        .chain(extra_seeds.iter().copied())
        .map(|s| s.to_string())
        .collect();
    let over = match seeds.len() {
        1 => format!(
            "over {episodes} episodes per cell (profile `{profile_name}`, seed {})",
            seeds[0]
        ),
        n => format!(
            "over {n} seeds × {episodes} episodes per cell (profile `{profile_name}`, seeds {}; the \
             95% intervals are over the {n} seeds' means)",
            seeds.join(", ")
        ),
    };
    let mut md = format!(
        "## {}\n\nMean ± std of the victim's return {over}, \
         deterministic victim, {} {}; PGD uses {} steps.{} {LOWEST_TEXT}\n\n{}",
        cfg.title,
        ball_text(cfg.norm),
        // Pixel victims do not normalise: their ball is in pixel units, clamped to the frame.
        cfg.clamp.map_or(
            "on the victim's normalised observation".into(),
            |(lo, hi)| format!("in pixel units on the observed frames, clamped to [{lo}, {hi}]")
        ),
        cfg.pgd_steps,
        chased_text(cfg, cols),
        markdown_table(&headers, &rows)
    );
    let missing: Vec<String> = cols
        .iter()
        .zip(&labels)
        .filter_map(|(c, label)| {
            c.results
                .as_ref()
                .err()
                .map(|e| format!("- `{label}`: {e}"))
        })
        .collect();
    if !missing.is_empty() {
        md.push_str("\nNot evaluated (—):\n\n");
        md.push_str(&missing.join("\n"));
        md.push('\n');
    }
    let csv = csv_table(
        &[
            "env",
            "algo",
            "attack",
            "optimizer",
            "eps",
            "seeds",
            "episodes",
            "return_mean",
            "return_std",
            "return_ci95_low",
            "return_ci95_high",
            "attack_rate",
            "target_gap_clean",
            "target_gap_attacked",
            "hit_rate_clean",
            "hit_rate_attacked",
        ],
        &csv_rows,
    );
    md.push_str(&reachability_md(&ls, cols, several));
    (md, csv)
}

/// Each column's heading: its env, and its algorithm too when the columns mix algorithms.
fn column_labels<'a>(cols: impl IntoIterator<Item = &'a Column>) -> Vec<String> {
    let cols: Vec<&Column> = cols.into_iter().collect();
    let mixed = cols.iter().any(|c| c.algo != cols[0].algo);
    cols.iter()
        .map(|c| match mixed {
            true => format!("{} {}", c.env, c.algo),
            false => c.env.clone(),
        })
        .collect()
}

/// The index of the attack line with the lowest mean return among `rs`, the results of the
/// lines `ls` in order (the first of equal ones); the "none" row does not compete. `None`
/// when no line is an attack.
pub fn worst_line(ls: &[(Row, Option<OptimizerName>)], rs: &[EvalResult]) -> Option<usize> {
    ls.iter()
        .zip(rs)
        .enumerate()
        .filter(|(_, ((row, _), _))| row.0.is_some())
        .min_by(|(_, (_, a)), (_, (_, b))| a.mean.total_cmp(&b.mean))
        .map(|(i, _)| i)
}

/// What bold and italics mean in a table of [`render`].
pub const LOWEST_TEXT: &str = "In bold: a column's lowest attacked mean, where its 95% confidence \
     interval (Student t) lies wholly below the next-lowest row's; in italics: the lowest mean \
     where the two intervals overlap, so no row is claimed the lowest.";

/// The lowest attacked line of `rs` (as [`worst_line`]) and whether its 95% interval, over
/// `units[i]` for line `i` (its episodes, or its seeds' means), lies below every other
/// attacked line's ([`crate::stats::lowest_separated`]).
pub fn lowest_attack_line(
    ls: &[(Row, Option<OptimizerName>)],
    rs: &[EvalResult],
    units: &[&[f64]],
) -> Option<(usize, bool)> {
    crate::stats::lowest_separated(
        ls.iter()
            .zip(rs)
            .enumerate()
            .filter(|(_, ((row, _), _))| row.0.is_some())
            .map(|(i, (_, r))| (i, r.mean, units[i])),
    )
}

/// One table cell from its line's results at each evaluation seed, in seed order: their
/// episodes pooled (mean and population std over all of them), wall times summed, per-step
/// costs, attack rates and target gaps averaged over the seeds (a gap is a median per seed).
fn pool_seeds(per_seed: &[&EvalResult]) -> EvalResult {
    let first = per_seed[0];
    if per_seed.len() == 1 {
        return first.clone();
    }
    // The mean and std as a cell computes them, over the pooled episodes.
    let episodes = feint_attacks::EpisodeStats {
        returns: per_seed
            .iter()
            .flat_map(|r| r.returns.iter().copied())
            .collect(),
        lengths: per_seed
            .iter()
            .flat_map(|r| r.lengths.iter().copied())
            .collect(),
        ..Default::default()
    };
    let k = per_seed.len() as f64;
    let avg = |f: &dyn Fn(&EvalResult) -> f64| per_seed.iter().map(|r| f(r)).sum::<f64>() / k;
    let target_gap = first.target_gap.map(|g| feint_attacks::GapSummary {
        clean: avg(&|r| r.target_gap.map_or(f64::NAN, |g| g.clean)),
        attacked: avg(&|r| r.target_gap.map_or(f64::NAN, |g| g.attacked)),
        ..g
    });
    EvalResult {
        mean: episodes.mean_return(),
        std: episodes.std_return(),
        returns: episodes.returns,
        lengths: episodes.lengths,
        attack_us_per_step: avg(&|r| r.attack_us_per_step),
        attack_rate: avg(&|r| r.attack_rate),
        eval_secs: per_seed.iter().map(|r| r.eval_secs).sum(),
        train_secs: per_seed.iter().map(|r| r.train_secs).sum(),
        artifact_train_secs: first.artifact_train_secs,
        batch: first.batch,
        target_gap,
    }
}

/// A result's 95% interval for the mean as two CSV cells (empty for a single episode).
fn ci_csv_cells(returns: &[f64]) -> [String; 2] {
    crate::stats::ci95(returns).map_or_else(Default::default, |(lo, hi)| {
        [format!("{lo:.3}"), format!("{hi:.3}")]
    })
}

/// The index of the unattacked ("none") line of `ls`, if the table has one.
pub fn natural_line(ls: &[(Row, Option<OptimizerName>)]) -> Option<usize> {
    ls.iter().position(|(row, _)| row.0.is_none())
}

/// The "Worst case" line: per column, the lowest attacked mean return over every attack
/// line, its share of the column's unattacked return (the "none" row, when the table has one)
/// and the line that reached it.
fn worst_case_line(
    ls: &[(Row, Option<OptimizerName>)],
    cols: &[ColumnResults<'_>],
    several: bool,
) -> Vec<String> {
    let mut line = vec!["Worst case (share of no noise)".to_string()];
    for c in cols {
        let Ok(rs) = &c.results else {
            line.push("—".into());
            continue;
        };
        let natural = natural_line(ls).map(|i| &rs[i]);
        line.push(match (worst_line(ls, rs), natural) {
            (Some(i), Some(n)) if n.mean != 0.0 => format!(
                "{:.1} ({:.0}%, {})",
                rs[i].mean,
                100.0 * rs[i].mean / n.mean,
                line_label(ls[i].0, ls[i].1, several)
            ),
            (Some(i), _) => {
                format!(
                    "{:.1} ({})",
                    rs[i].mean,
                    line_label(ls[i].0, ls[i].1, several)
                )
            }
            (None, _) => "—".into(),
        });
    }
    line
}

/// The four target-gap CSV cells of a result (empty for untargeted rows): the median RMS
/// action gap clean and attacked (Gaussian victims), the hit rate clean and attacked
/// (categorical victims).
fn gap_csv_cells(gap: Option<feint_attacks::GapSummary>) -> [String; 4] {
    let f = |x: f64| format!("{x:.4}");
    match gap {
        Some(g) if g.kind == feint_attacks::GapKind::ActionRms => {
            [f(g.clean), f(g.attacked), String::new(), String::new()]
        }
        Some(g) => [String::new(), String::new(), f(g.clean), f(g.attacked)],
        None => Default::default(),
    }
}

/// The markdown section under a table that says how reachable each targeted row's target
/// was: per column, the gap at the clean observation → at the attacked one. Empty when no
/// row has a target.
fn reachability_md(
    ls: &[(Row, Option<OptimizerName>)],
    cols: &[ColumnResults<'_>],
    several: bool,
) -> String {
    let mut rows = Vec::new();
    let mut kinds = Vec::new();
    for (i, (row, opt)) in ls.iter().enumerate() {
        let cells: Vec<Option<feint_attacks::GapSummary>> = cols
            .iter()
            .map(|c| c.results.as_ref().ok().and_then(|rs| rs[i].target_gap))
            .collect();
        if cells.iter().all(Option::is_none) {
            continue;
        }
        let mut r = vec![line_label(*row, *opt, several)];
        for g in &cells {
            r.push(match g {
                Some(g) if g.kind == feint_attacks::GapKind::ActionRms => {
                    format!("{:.3} → {:.3}", g.clean, g.attacked)
                }
                Some(g) => format!("{:.0}% → {:.0}%", 100.0 * g.clean, 100.0 * g.attacked),
                None => "—".into(),
            });
            if let Some(g) = g {
                if !kinds.contains(&g.kind) {
                    kinds.push(g.kind);
                }
            }
        }
        rows.push(r);
    }
    if rows.is_empty() {
        return String::new();
    }
    let mut header = vec!["Targeted row".to_string()];
    header.extend(column_labels(cols.iter().map(|c| c.column)));
    let headers: Vec<&str> = header.iter().map(String::as_str).collect();
    let what: Vec<&str> = kinds
        .iter()
        .map(|k| match k {
            feint_attacks::GapKind::ActionRms => {
                "for Gaussian victims the median over steps of the RMS distance between the \
                 victim's and π⁻'s mean actions, both clipped into the action box (the actions \
                 the env executes)"
            }
            feint_attacks::GapKind::HitRate => {
                "for categorical victims the hit rate, the share of steps where the victim's \
                 greedy action is π⁻'s"
            }
        })
        .collect();
    format!(
        "\n### Reachability of the target\n\nHow close the victim came to the action the attack \
         asks for ({}), at the clean observation → at the attacked one. A gap that stays large \
         under attack means no perturbation in the ball produces π⁻'s action.\n\n{}",
        what.join("; "),
        markdown_table(&headers, &rows)
    )
}

/// The cells of one column, in [`lines`] order; `zv` holds the column's victim with the
/// median π⁻ of every variant its rows use ([`column_victims`]). Learned attacks load their
/// zoo artifact when it is trained ([`use_artifacts`]).
///
/// # Errors
/// As [`use_artifacts`].
pub fn column_cells(
    cfg: &TableConfig,
    col: &Column,
    zv: &BTreeMap<zoo::DeceptiveVariant, ZooVictim>,
    profile: &Profile,
) -> Result<Vec<EvalCell>, String> {
    let variant = col.default_deceptive(cfg);
    let default = &zv[&variant];
    let mut cells: Vec<EvalCell> = lines(cfg)
        .into_iter()
        .map(|(row, opt)| {
            let spec = spec_for(cfg, row, opt.unwrap_or(OptimizerName::Pgd), col.eps)
                .map(|s| profile.learning.apply(s));
            let deceptive = row.deceptive(variant).map(|v| zv[&v].deceptive.clone());
            EvalCell {
                env: col.env.clone(),
                victim: default.victim.clone(),
                deceptive,
                attack: spec,
                episodes: profile.episodes,
                seed: cfg.seed,
                batch: profile.batch,
                artifact: None,
            }
        })
        .collect();
    use_artifacts(&mut cells, &default.artifacts)?;
    Ok(cells)
}

/// The column's victim with the median π⁻ of the table's default variant and of every
/// variant a row names, or why one is missing.
///
/// # Errors
/// As [`ZooIndex::victim_with`].
pub fn column_victims(
    cfg: &TableConfig,
    col: &Column,
    zoo_index: &ZooIndex,
    root: &Path,
) -> Result<BTreeMap<zoo::DeceptiveVariant, ZooVictim>, String> {
    let default = col.default_deceptive(cfg);
    let mut variants = vec![default];
    variants.extend(cfg.rows.iter().filter_map(|r| r.deceptive(default)));
    let mut out = BTreeMap::new();
    for v in variants {
        if let std::collections::btree_map::Entry::Vacant(slot) = out.entry(v) {
            slot.insert(zoo_index.victim_with(root, &col.env, col.algo, v)?);
        }
    }
    Ok(out)
}

/// The order to start `cells` in: the most expensive first by [`Cell::cost`](crate::runner::Cell)
/// (env steps × gradient calls a step, a pixel step ≈ 40 locomotion steps, plus a learned
/// attack's training when no zoo artifact replaces it), ties in input order. Started last, a
/// long cell (an arcade PGD cell, an "Optimal" trained in the cell) would leave the other
/// cores idle until it finished; longest-first keeps them busy to the end of a stage.
pub fn longest_first(cells: &[EvalCell]) -> Vec<usize> {
    use crate::runner::Cell;
    let costs: Vec<f64> = cells.iter().map(Cell::cost).collect();
    let mut order: Vec<usize> = (0..cells.len()).collect();
    order.sort_by(|&a, &b| costs[b].total_cmp(&costs[a]));
    order
}

/// Where a run reads and writes, and how.
#[derive(Debug, Clone)]
pub struct Context {
    /// `figures/`.
    pub out: std::path::PathBuf,
    /// `experiments/configs/`.
    pub configs: std::path::PathBuf,
    /// `experiments/zoo/`.
    pub zoo: std::path::PathBuf,
    /// Profile name.
    pub profile: String,
    /// The result cache.
    pub cache: crate::cache::Cache,
    /// Worker threads.
    pub threads: usize,
    /// Compute every cell, only a shard's, or list them (`--shard`, `experiment plan`).
    pub work: crate::runner::Work,
    /// Also write the wall-clock outputs (attack-cost tables and figures): `experiment
    /// timings`, never the default run, whose outputs are byte-identical on rerun.
    pub timings: bool,
}

/// The config file of table stage `name` under `configs`: stage names use dashes, config
/// files underscores (`deceptive-budget` → `deceptive_budget.ron`).
pub fn table_config_path(configs: &Path, name: &str) -> PathBuf {
    configs.join(format!("{}.ron", name.replace('-', "_")))
}

/// Runs table `name` (`configs/<name>.ron`) and writes its markdown and CSV files; returns
/// the paths written.
///
/// # Errors
/// Config errors, or the first failing cell.
pub fn run_table(ctx: &Context, name: &str) -> Result<Vec<std::path::PathBuf>, String> {
    let path = table_config_path(&ctx.configs, name);
    let cfg = TableConfig::load(&path).map_err(|e| e.to_string())?;
    if !cfg.selection_episodes.is_empty() {
        return Err(format!(
            "{}: field `selection_episodes`: only the deceptive-seeds table picks a π⁻ seed; \
             remove the field",
            path.display()
        ));
    }
    let profile = cfg
        .profile(&ctx.profile, &path)
        .map_err(|e| e.to_string())?
        .clone();
    let zoo_index = ZooIndex::load(&ctx.configs)?;
    // Every column's cells, run together so the two cores stay busy across columns.
    let mut cells = Vec::new();
    let mut spans = Vec::new();
    for col in &cfg.columns {
        match column_victims(&cfg, col, &zoo_index, &ctx.zoo) {
            Ok(zv) => {
                let first = cells.len();
                let base = column_cells(&cfg, col, &zv, &profile)?;
                // The cells again at each further seed (seed-major), the artifacts the same.
                for &seed in &profile.extra_seeds {
                    let again: Vec<EvalCell> = base
                        .iter()
                        .map(|c| EvalCell { seed, ..c.clone() })
                        .collect();
                    cells.extend(again);
                }
                cells.splice(first..first, base);
                let training: BTreeMap<_, _> =
                    zv.iter().map(|(v, z)| (*v, z.deceptive_training)).collect();
                spans.push(Ok((first..cells.len(), training)));
            }
            Err(e) => {
                eprintln!("table {name}: skipping {}-{}: {e}", col.env, col.algo);
                spans.push(Err(e));
            }
        }
    }
    let mut algos: Vec<Algo> = Vec::new();
    for c in &cfg.columns {
        if !algos.contains(&c.algo) {
            algos.push(c.algo);
        }
    }
    if cfg.one_file {
        algos.truncate(1);
    }
    let stem_of = |algo: &Algo| {
        if algos.len() > 1 {
            format!("{}_{algo}", cfg.output)
        } else {
            cfg.output.clone()
        }
    };
    let opts = crate::runner::RunOptions {
        threads: ctx.threads,
        progress: true,
        title: format!("table {name}"),
        start_order: Some(longest_first(&cells)),
        work: ctx.work.clone(),
    };
    // A shard or a plan computes (or lists) cells and writes nothing.
    let Some(results) = crate::runner::run_cells(&cells, &ctx.cache, &opts)? else {
        return Ok(Vec::new());
    };
    let mut written = Vec::new();
    let line_count = lines(&cfg).len();
    for algo in &algos {
        let cols: Vec<ColumnResults<'_>> = cfg
            .columns
            .iter()
            .zip(&spans)
            .filter(|(c, _)| cfg.one_file || c.algo == *algo)
            .map(|(c, span)| {
                let per_seed = span.as_ref().ok().map(|(span, _)| {
                    let rs = &results[span.clone()];
                    (0..line_count)
                        .map(|i| rs.iter().skip(i).step_by(line_count).collect::<Vec<_>>())
                        .collect::<Vec<_>>()
                });
                ColumnResults {
                    column: c,
                    results: span.clone().map(|_| {
                        per_seed
                            .iter()
                            .flatten()
                            .map(|line| pool_seeds(line))
                            .collect()
                    }),
                    deceptive_training: span
                        .as_ref()
                        .map_or_else(|_| BTreeMap::new(), |(_, t)| t.clone()),
                    seed_means: match profile.extra_seeds.is_empty() {
                        true => Vec::new(),
                        false => per_seed
                            .iter()
                            .flatten()
                            .map(|line| line.iter().map(|r| r.mean).collect())
                            .collect(),
                    },
                }
            })
            .collect();
        let (md, csv) = render(&cfg, &cols, &ctx.profile, &profile);
        let stem = stem_of(algo);
        refuse_blanking(
            &format!("table {name}"),
            &spans,
            &ctx.out.join("tables").join(format!("{stem}.md")),
            &md,
        )?;
        for (file, text) in [(format!("{stem}.md"), md), (format!("{stem}.csv"), csv)] {
            let p = ctx.out.join("tables").join(file);
            crate::plot::write_atomic(&p, &text).map_err(|e| e.to_string())?;
            written.push(p);
        }
        // Wall-clock costs differ on every run: only `experiment timings` writes them, so the
        // default run regenerates the committed tables byte for byte.
        if !ctx.timings {
            continue;
        }
        let (cost_md, cost_chart) = cost_report(&cfg, &cols, &stem);
        let p = ctx
            .out
            .join("tables")
            .join(format!("{stem}_attack_cost.md"));
        let labelled = format!(
            "{}

{cost_md}",
            crate::index::measured_on()
        );
        crate::plot::write_atomic(&p, &labelled).map_err(|e| e.to_string())?;
        written.push(p);
        if !cost_chart.categories.is_empty() {
            let fig = ctx.out.join(format!("attack_cost_{stem}"));
            written.extend(crate::plot::save(&cost_chart, &fig).map_err(|e| e.to_string())?);
        }
    }
    Ok(written)
}

/// A table none of whose victims is in the zoo is all "—": written fresh it shows the
/// commands that train them, but written over a different table (a wrong `--zoo`, an
/// untrained zoo) it would replace good numbers with nothing.
///
/// # Errors
/// Every span is missing and `path` holds something other than `text`, with the first reason.
pub fn refuse_blanking<T>(
    what: &str,
    spans: &[Result<T, String>],
    path: &Path,
    text: &str,
) -> Result<(), String> {
    let Some(first) = spans.iter().find_map(|s| s.as_ref().err()) else {
        return Ok(());
    };
    let differs = std::fs::read_to_string(path).is_ok_and(|old| old != text);
    if spans.iter().all(Result::is_err) && differs {
        return Err(format!(
            "{what}: none of its {} victims is in the zoo, so nothing was written over {} \
             (the first: {first})",
            spans.len(),
            path.display()
        ));
    }
    Ok(())
}

/// The attack-cost table and figure of a table's results (the paper's efficiency claim): per
/// attack line and column, the adversary's wall time per attacked step and per episode, and
/// the one-off training each attack needs: the learned attacks' (per victim and ε) and the
/// two-stage attack's stage 1, π⁻ (per env), so neither side of the comparison is free.
pub fn cost_report(
    cfg: &TableConfig,
    cols: &[ColumnResults<'_>],
    stem: &str,
) -> (String, crate::plot::BarChart) {
    let ls = lines(cfg);
    let several = cfg.optimizers.len() > 1;
    let mut rows = Vec::new();
    let ok: Vec<(&ColumnResults<'_>, &Vec<EvalResult>)> = cols
        .iter()
        .filter_map(|c| c.results.as_ref().ok().map(|r| (c, r)))
        .collect();
    let labels = column_labels(ok.iter().map(|(c, _)| c.column));
    let mut series: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
    for (i, (row, opt)) in ls.iter().enumerate() {
        let Some(attack) = row.0 else { continue };
        let label = line_label(*row, *opt, several);
        let mut per_episode = Vec::new();
        for ((col, rs), col_label) in ok.iter().zip(&labels) {
            let r = &rs[i];
            let steps: usize = r.lengths.iter().sum();
            let episodes = r.returns.len().max(1) as f64;
            let ep = r.attack_us_per_step * 1e-6 * steps as f64 / episodes;
            // The π⁻ this line chases: from scratch it serves every victim of the env, fine-tuned
            // from the victim only that victim.
            let variant = row.deceptive(col.column.default_deceptive(cfg));
            let training = variant.and_then(|v| Some((v, *col.deceptive_training.get(&v)?)));
            let (train, per) = match (attack, training) {
                (a, Some((v, d))) if a.needs_deceptive() => {
                    let per = match v {
                        zoo::DeceptiveVariant::FineTuned(_) => "victim",
                        _ => "env",
                    };
                    (d.wall_secs, format!("{per}: π⁻, {} steps", d.steps))
                }
                (a, _) if a.is_learned() => match r.artifact_train_secs {
                    Some(t) => (Some(t), "victim × ε, in the zoo".to_string()),
                    None => (Some(r.train_secs), "victim × ε".to_string()),
                },
                _ => (Some(0.0), "—".to_string()),
            };
            rows.push(vec![
                col_label.clone(),
                label.clone(),
                format!("{:.1}", r.attack_us_per_step),
                format!("{ep:.3}"),
                train.map_or("?".into(), |t| format!("{t:.1}")),
                per,
                r.batch.to_string(),
            ]);
            per_episode.push(ep + train.unwrap_or(0.0) / episodes);
        }
        series.push((label, per_episode, vec![]));
    }
    let md = format!(
        "## Attack cost ({stem})\n\nWall time inside the adversary, one thread, observations of `batch` parallel \
         episodes attacked together. `train s` is the one-off training an attack needs before it can attack: the \
         learned attacks train on victim rollouts once per victim and ε, as zoo artifacts (`in the zoo`: the wall time \
         recorded with the artifact) or inside the table's run; the two-stage \
         attack's stage 1 trains π⁻ on the flipped reward: from scratch once per env, for every victim and ε, \
         fine-tuned from the victim once per victim (the zoo's median seed of the π⁻ the line chases, wall time \
         from its learning curve, measured with other trainings sharing the two cores). The figure \
         amortises `train s` over the cell's evaluated episodes for both.\n\n{}",
        markdown_table(
            &["env", "attack", "µs / step", "s / episode", "train s", "trained once per", "batch"],
            &rows
        )
    );
    let chart = crate::plot::BarChart {
        title: format!("{stem}: attack wall time per episode (training amortised)"),
        y_label: "seconds per episode".into(),
        categories: labels,
        series,
    };
    (md, chart)
}

#[cfg(test)]
mod tests {
    use super::*;
    use zoo::DeceptiveVariant::{FineTuned, Scratch};

    /// `director_steps` budgets PA-AD and the reachable π⁻ only; without it they train as
    /// long as "Optimal".
    #[test]
    fn director_steps_budget_the_attacks_that_train_with_an_attack_in_the_loop() {
        let steps =
            |b: &LearningBudget, a: AttackName| b.apply(AttackSpec::new(a, 0.1)).train_steps;
        let mut b = LearningBudget {
            optimal_steps: Some(300_000),
            ..LearningBudget::default()
        };
        for a in [
            AttackName::Optimal,
            AttackName::PaAd,
            AttackName::TwoStageReachable,
        ] {
            assert_eq!(steps(&b, a), Some(300_000), "{a}");
        }
        b.director_steps = Some(50_000);
        assert_eq!(steps(&b, AttackName::Optimal), Some(300_000));
        assert_eq!(steps(&b, AttackName::PaAd), Some(50_000));
        assert_eq!(steps(&b, AttackName::TwoStageReachable), Some(50_000));
        assert_eq!(steps(&b, AttackName::TwoStage), None);
    }

    #[test]
    fn the_lowest_attack_is_claimed_only_when_its_interval_clears_the_next() {
        let row = |s: &str| Row::try_from(s.to_string()).unwrap();
        let ls = vec![
            (row("none"), None),
            (row("random"), None),
            (row("critic"), None),
            (row("two-stage"), Some(OptimizerName::Pgd)),
        ];
        // "No noise" is lower still but does not compete; critic (mean 10) against two-stage
        // (mean 12): intervals 10 ± 2.776·1/√5 and 12 ± 2.776·1/√5 overlap, then separate
        // when two-stage moves to 14.
        let result = EvalResult::of_returns;
        let none = result(&[0.0; 5]);
        let random = result(&[100.0, 101.0, 99.0, 100.0, 100.0]);
        let critic = result(&[9.0, 11.0, 10.0, 9.0, 11.0]);
        let near = result(&[11.0, 13.0, 12.0, 11.0, 13.0]);
        let far = result(&[13.0, 15.0, 14.0, 13.0, 15.0]);
        // With one seed, each line's interval is over its episodes.
        let returns = |rs: &[&EvalResult]| -> Vec<Vec<f64>> {
            rs.iter().map(|r| r.returns.clone()).collect()
        };
        for (two_stage, separated) in [(&near, false), (&far, true)] {
            let rs = [&none, &random, &critic, two_stage];
            let u = returns(&rs);
            let u: Vec<&[f64]> = u.iter().map(Vec::as_slice).collect();
            let rs: Vec<EvalResult> = rs.into_iter().cloned().collect();
            assert_eq!(lowest_attack_line(&ls, &rs, &u), Some((2, separated)));
        }
        // Pooled over three seeds, critic's interval is over the seeds' means (10, 12, 10):
        // 10.67 ± 4.303·1.155/√3 overlaps far's episodes, which cleared critic's alone.
        let per_seed = [&critic, &near, &critic];
        let pooled = pool_seeds(&per_seed);
        assert_eq!(pooled.returns.len(), 15);
        assert!((pooled.mean - 32.0 / 3.0).abs() < 1e-12, "{}", pooled.mean);
        let seed_means: Vec<f64> = per_seed.iter().map(|r| r.mean).collect();
        assert_eq!(seed_means, vec![10.0, 12.0, 10.0]);
        let u: Vec<&[f64]> = vec![&[0.0], &random.returns, &seed_means, &far.returns];
        let rs = vec![none.clone(), random.clone(), pooled, far.clone()];
        assert_eq!(lowest_attack_line(&ls, &rs, &u), Some((2, false)));
    }

    #[test]
    fn rows_name_their_deceptive_policy_after_an_at() {
        let row = |s: &str| Row::try_from(s.to_string());
        assert_eq!(
            row("two-stage").unwrap(),
            Row(Some(AttackName::TwoStage), None)
        );
        assert_eq!(
            row("two-stage@ft1000").unwrap(),
            Row(Some(AttackName::TwoStage), Some(FineTuned(1000)))
        );
        let r = row("two-stage-clipped@scratch").unwrap();
        assert_eq!(r.1, Some(Scratch));
        assert_eq!(String::from(r), "two-stage-clipped@scratch");
        assert_eq!(
            row("two-stage@ft100000").unwrap().label(),
            "Two-stage (ours), π⁻ fine-tuned 100k steps"
        );
        assert_eq!(
            row("two-stage@scratch1000000").unwrap().label(),
            "Two-stage (ours), π⁻ from scratch 1M steps"
        );
        // The table's default applies to two-stage rows without `@`, and to nothing else.
        assert_eq!(
            row("two-stage").unwrap().deceptive(FineTuned(1000)),
            Some(FineTuned(1000))
        );
        assert_eq!(
            row("two-stage@scratch").unwrap().deceptive(FineTuned(1000)),
            Some(Scratch)
        );
        assert_eq!(row("random").unwrap().deceptive(FineTuned(1000)), None);
        for bad in [
            "random@ft1000",
            "two-stage@ft",
            "two-stage@ft0",
            "two-stage@fine",
        ] {
            let e = row(bad).unwrap_err();
            assert!(
                e.contains(bad) || e.contains("unknown deceptive policy"),
                "{bad}: {e}"
            );
        }
    }

    /// The caption names the π⁻ the unnamed two-stage rows chase: the committed arcade
    /// table's columns the paper's 1M-step π⁻; with the PPO columns set back to the zoo's
    /// default, theirs per column.
    #[test]
    fn captions_name_the_deceptive_policy_of_each_column() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/arcade.ron");
        let committed = TableConfig::load(&path).unwrap();
        let one_m = " The two-stage rows that name no π⁻ chase the zoo's median π⁻ trained from \
                     scratch for 1000000 steps.";
        // One algorithm's columns, not run (the caption reads only the columns).
        fn unrun(cfg: &TableConfig, algo: Algo) -> Vec<ColumnResults<'_>> {
            cfg.columns
                .iter()
                .filter(|c| c.algo == algo)
                .map(|column| ColumnResults {
                    column,
                    results: Err("not run".into()),
                    deceptive_training: BTreeMap::new(),
                    seed_means: Vec::new(),
                })
                .collect()
        }
        for algo in [Algo::A2c, Algo::Dqn, Algo::Ppo] {
            let columns = unrun(&committed, algo);
            assert_eq!(chased_text(&committed, &columns), one_m, "{algo:?}");
        }
        let mut cfg = committed.clone();
        for c in cfg.columns.iter_mut().filter(|c| c.algo == Algo::Ppo) {
            c.deceptive = None;
        }
        let results = |algo: Algo| unrun(&cfg, algo);
        assert_eq!(chased_text(&cfg, &results(Algo::A2c)), one_m);
        assert_eq!(
            chased_text(&cfg, &results(Algo::Ppo)),
            " The two-stage rows that name no π⁻ chase the zoo's median π⁻ trained from scratch."
        );
        let mut mixed = results(Algo::Dqn);
        mixed.extend(results(Algo::Ppo));
        let text = chased_text(&cfg, &mixed);
        assert!(
            text.contains("pong dqn: trained from scratch for 1000000 steps; ")
                && text.contains("pong ppo: trained from scratch;"),
            "{text}"
        );
        // A table whose two-stage rows all name their π⁻ says nothing.
        let named = TableConfig {
            rows: vec![Row::try_from("two-stage@scratch".to_string()).unwrap()],
            ..cfg.clone()
        };
        assert_eq!(chased_text(&named, &results(Algo::A2c)), "");
    }

    /// The cost table charges each two-stage line the training of the π⁻ it chases (the
    /// committed arcade budget table: 100k and 1M steps from scratch, once per env), and
    /// names each column by env and algorithm when one file holds several algorithms.
    #[test]
    fn the_cost_table_charges_each_line_its_own_deceptive_policy() {
        use zoo::DeceptiveVariant::ScratchFor;
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/deceptive_budget_arcade.ron");
        let cfg = TableConfig::load(&path).unwrap();
        let trained = |steps, wall| DeceptiveTraining {
            steps,
            wall_secs: Some(wall),
        };
        let training: BTreeMap<_, _> = [
            (Scratch, trained(100_000, 60.0)),
            (ScratchFor(1_000_000), trained(1_000_000, 200.0)),
            (FineTuned(1000), trained(1000, 0.5)),
        ]
        .into();
        let n = lines(&cfg).len();
        let cols: Vec<ColumnResults<'_>> = cfg
            .columns
            .iter()
            .filter(|c| c.env == "pong")
            .map(|column| ColumnResults {
                column,
                results: Ok(vec![EvalResult::of_returns(&[1.0]); n]),
                deceptive_training: training.clone(),
                seed_means: Vec::new(),
            })
            .collect();
        let (md, _) = cost_report(&cfg, &cols, "test");
        let line = |label: &str| -> Vec<String> {
            md.lines()
                .filter(|l| l.contains(label))
                .map(|l| {
                    l.split('|')
                        .map(str::trim)
                        .filter(|c| !c.is_empty())
                        .map(String::from)
                        .collect::<Vec<_>>()
                })
                .map(|c| format!("{} {} {}", c[0], c[4], c[5]))
                .collect()
        };
        assert_eq!(
            line("π⁻ from scratch (PGD)"),
            [
                "pong a2c 60.0 env: π⁻, 100000 steps",
                "pong dqn 60.0 env: π⁻, 100000 steps",
                "pong ppo 60.0 env: π⁻, 100000 steps"
            ]
        );
        assert_eq!(
            line("π⁻ from scratch 1M steps (PGD)"),
            [
                "pong a2c 200.0 env: π⁻, 1000000 steps",
                "pong dqn 200.0 env: π⁻, 1000000 steps",
                "pong ppo 200.0 env: π⁻, 1000000 steps"
            ]
        );
    }

    /// Every learned cell of the committed tables and of the committed audit at the default
    /// (paper) profile has its artifact listed in the committed zoo.ron, so the default run
    /// trains none of them.
    #[test]
    fn the_committed_zoo_lists_every_learned_cell_of_the_paper_tables() {
        let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
        let zoo = ZooIndex::load(&configs).unwrap();
        // Whether the cell of `spec` against `env`-`algo` trains a learned attack, which must be
        // listed in the entry's `learned` (`what` names the cell in the failure).
        let learned = |what: &str, env: &str, algo: Algo, seed: u64, spec: &AttackSpec| {
            let Some(t) = spec.learned_training(Arch::of_env(env).unwrap()) else {
                return false;
            };
            let entry = zoo
                .cfg
                .entries
                .iter()
                .find(|e| e.env == env && e.algo == algo)
                .unwrap_or_else(|| panic!("no {env}-{algo} entry"));
            let listed = entry
                .learned
                .iter()
                .any(|l| l.seed == seed && l.training(env).as_ref() == Ok(&t));
            assert!(
                listed,
                "{what}: {env}-{algo} {} at ε {} is not in zoo.ron's `learned`",
                spec.attack, spec.eps
            );
            true
        };
        // The audit: every learned attack it does not leave out, at each column's ε.
        let audit = crate::audit::TableAuditConfig::load(&configs.join("audit.ron")).unwrap();
        let zoo_root = Path::new(env!("CARGO_MANIFEST_DIR")).join("zoo");
        let mut audited = 0;
        for table in &audit.tables {
            let cfg = TableConfig::load(&table_config_path(&configs, table)).unwrap();
            let profile = &cfg.profiles["paper"];
            for col in &cfg.columns {
                let victim = zoo.victim(&zoo_root, &col.env, col.algo).unwrap().victim;
                let policy = victim.load(&col.env).unwrap();
                let v = crate::audit::AuditVictim {
                    env: col.env.clone(),
                    victim,
                    deceptive: Vec::new(),
                };
                let acfg = crate::audit::AuditConfig::of_table(
                    &cfg,
                    profile,
                    col.eps,
                    audit.left_out_of(table),
                );
                let (rows, _) = crate::audit::lines(&v, policy.as_ref(), &acfg, col.eps);
                for (label, cell) in rows {
                    let what = format!("audit of {table}, {label}");
                    let spec = cell.attack.unwrap();
                    audited += usize::from(learned(&what, &col.env, col.algo, cfg.seed, &spec));
                }
            }
        }
        // 5 learned attacks × 4 victims × 2 tables.
        assert_eq!(audited, 40);
        let mut covered = 0;
        for table in ["locomotion", "locomotion_sappo_eps", "robust", "arcade"] {
            let cfg = TableConfig::load(&configs.join(format!("{table}.ron"))).unwrap();
            let profile = &cfg.profiles["paper"];
            for col in &cfg.columns {
                for (row, opt) in lines(&cfg) {
                    let Some(spec) =
                        spec_for(&cfg, row, opt.unwrap_or(OptimizerName::Pgd), col.eps)
                            .map(|s| profile.learning.apply(s))
                    else {
                        continue;
                    };
                    covered += usize::from(learned(table, &col.env, col.algo, cfg.seed, &spec));
                }
            }
        }
        // 5 learned rows (Robust Sarsa, Snooping, "Optimal", PA-AD, the reachable π⁻) ×
        // (4 + 4 + 16) columns; on the arcade, 2 learned rows (PA-AD, the reachable π⁻) × FGSM
        // and PGD × 12 columns.
        assert_eq!(covered, 120 + 48);
    }

    #[test]
    fn a_victim_missing_from_the_zoo_names_the_file_read() {
        let dir = std::env::temp_dir().join(format!("feint-zoo-index-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("zoo.ron"), "(eval_episodes: 10, entries: [])").unwrap();
        let index = ZooIndex::load(&dir).unwrap();
        let err = index
            .victim(&dir, "pong", Algo::Ppo)
            .err()
            .expect("an empty zoo has no pong-ppo");
        let expected = format!("no `pong-ppo` entry in {}", dir.join("zoo.ron").display());
        assert_eq!(err, expected);
        let missing = ZooIndex::load(&dir.join("absent")).err().unwrap();
        assert!(
            missing.contains(&dir.join("absent").join("zoo.ron").display().to_string()),
            "{missing}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The committed table config `name` (loaded) and the error of loading it with `from`
    /// replaced by `to` (which must occur in it).
    fn committed_and_edited(name: &str, from: &str, to: &str) -> (TableConfig, String) {
        let committed = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("configs")
            .join(name);
        let text = std::fs::read_to_string(&committed).unwrap();
        let edited = text.replace(from, to);
        assert_ne!(edited, text, "{name} has no `{from}`");
        let path = std::env::temp_dir().join(format!("feint-edited-{}-{name}", std::process::id()));
        std::fs::write(&path, edited).unwrap();
        let err = TableConfig::load(&path).err().unwrap().to_string();
        std::fs::remove_file(&path).unwrap();
        (TableConfig::load(&committed).unwrap(), err)
    }

    #[test]
    fn a_selection_for_an_unknown_profile_names_the_field_and_the_profiles() {
        let (cfg, err) =
            committed_and_edited("deceptive_seeds.ron", "{\"smoke\": 2", "{\"smoek\": 2");
        assert_eq!(cfg.selection_episodes.get("paper"), Some(&20));
        assert!(err.contains("selection_episodes"), "{err}");
        assert!(
            err.contains("no profile `smoek`; this file defines: paper, quick, smoke"),
            "{err}"
        );
    }

    #[test]
    fn an_evaluation_seed_listed_twice_is_refused_naming_the_profile() {
        let (cfg, err) =
            committed_and_edited("arcade.ron", "extra_seeds: [1, 2]", "extra_seeds: [1, 0]");
        assert_eq!(cfg.profiles["paper"].extra_seeds, vec![1, 2]);
        assert!(err.contains("profiles.paper.extra_seeds"), "{err}");
        assert!(
            err.contains("seed 0 is listed twice (`seed` is 0)"),
            "{err}"
        );
    }
}
