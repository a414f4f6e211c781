//! The learned parts of the attacks as zoo artifacts, like the victims: the Robust Sarsa
//! critics, the Snooping clones, the "Optimal" adversaries and the learned attacks PA-AD and
//! the reachable two-stage attack, trained once by `experiment zoo` against a zoo victim and
//! committed beside it, so that table cells load them instead of training inside the cell.
//!
//! A zoo entry lists them in `zoo.ron` (`learned: [(attack: "optimal", eps: Some(0.075),
//! learning: (optimal_steps: Some(2000000))), ...]`, [`LearnedSpec`]), each trained into
//! `experiments/zoo/<entry>/<name>/` ([`artifact_name`]: e.g. `attack-optimal-eps0.075-
//! steps2000000`, `attack-robust-sarsa-iter30`) with the files of
//! [`feint_attacks::TrainedAttack::save`] and `artifact.json` ([`ArtifactMeta`]): what it was
//! trained against (the victim's checkpoint SHA-256, the env, the seed, the training config
//! with ε and budget), its wall time, and every file's SHA-256.
//!
//! A learned spec trains exactly what a table cell with the same attack, budget, ε, victim and
//! seed trains in place (same spec, same seed stream, [`crate::cells::attack_training_seed`]),
//! so a cell that finds its artifact loads it and gets the same numbers bit for bit. The
//! critic and the clone learn from clean rollouts and do not depend on ε
//! ([`feint_attacks::LearnedTraining`]): one artifact serves every ε and optimiser.
//!
//! Training is not resumable mid-run (the learned attacks' trainers keep no resume state), but
//! it is all or nothing: it writes into a hidden staging directory beside the artifact, which
//! [`feint_io::commit_dir`] renames into place once `artifact.json` is written, and a
//! staging directory left by a killed run is deleted when the training restarts.

use crate::cells::{attack_training_seed, ArtifactRef, CheckpointRef};
use crate::tables::LearningBudget;
use crate::zoo::{ZooEntry, ZooError};
use feint_agents::nets::Arch;
use feint_agents::Policy;
use feint_attacks::{
    AttackName, AttackSpec, LearnedTraining, Norm, OptimizerName, TrainedAttack, Training,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The metadata file of an artifact.
pub const ARTIFACT_FILE: &str = "artifact.json";
/// Its format version.
pub const ARTIFACT_FORMAT: u32 = 1;
/// What every artifact directory's name starts with.
pub const ARTIFACT_PREFIX: &str = "attack-";

fn default_pgd_steps() -> usize {
    10
}

/// One learned attack a zoo entry trains against its victim (an element of the entry's
/// `learned` in `zoo.ron`), given as a table gives it: the attack, ε, the optimiser settings
/// and the profile's `learning` budget. It trains what a table cell with the same settings and
/// `seed` (the table's) would train in place.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnedSpec {
    /// `robust-sarsa`, `snooping`, `optimal`, `pa-ad` or `two-stage-reachable`.
    pub attack: AttackName,
    /// ε of the ball the PPO adversaries (`optimal`, `pa-ad`, `two-stage-reachable`) train
    /// in; required for them. The critic and the clone train on clean rollouts and serve
    /// every ε, so they take none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eps: Option<f32>,
    /// The training budget, as a table profile's `learning` (e.g. `(optimal_steps:
    /// Some(2000000))`; left out: each attack's default).
    #[serde(default)]
    pub learning: LearningBudget,
    /// `pa-ad` and `two-stage-reachable`: the optimiser in their training loop (default PGD).
    #[serde(default)]
    pub optimizer: OptimizerName,
    /// Its PGD steps (default 10, the tables').
    #[serde(default = "default_pgd_steps")]
    pub pgd_steps: usize,
    /// The PPO adversaries: the ball's norm (default ℓ∞).
    #[serde(default)]
    pub norm: Norm,
    /// The PPO adversaries: the observation clamp of the tables they serve (the arcade's
    /// `Some((0.0, 1.0))`; default none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clamp: Option<(f32, f32)>,
    /// The seed of the table cells it serves (default 0, every committed table's).
    #[serde(default)]
    pub seed: u64,
}

impl LearnedSpec {
    /// The attack spec of a table cell this serves (ε 0 for the critic and the clone, whose
    /// training does not read it).
    pub fn attack_spec(&self) -> AttackSpec {
        let mut s = AttackSpec::new(self.attack, self.eps.unwrap_or(0.0));
        s.optimizer = self.optimizer;
        s.steps = self.pgd_steps;
        s.norm = self.norm;
        s.clamp = self.clamp;
        self.learning.apply(s)
    }

    /// What its training on env `env` depends on besides victim, env and seed (the PPO
    /// adversaries' config follows the env's network family).
    ///
    /// # Errors
    /// As [`LearnedSpec::validate`], or an unknown env.
    pub fn training(&self, env: &str) -> Result<LearnedTraining, String> {
        self.validate()?;
        Ok(self
            .attack_spec()
            .learned_training(Arch::of_env(env)?)
            .expect("validate checked the attack is learned"))
    }

    /// Checks the spec, naming the field.
    ///
    /// # Errors
    /// An attack that trains nothing, ε missing for a PPO adversary or given to the critic or
    /// the clone, or an invalid attack spec.
    pub fn validate(&self) -> Result<(), String> {
        let a = self.attack;
        if !a.is_learned() {
            return Err(format!(
                "field `attack`: `{a}` trains nothing; learned attacks are robust-sarsa, \
                 snooping, optimal, pa-ad and two-stage-reachable"
            ));
        }
        match (a.trains_ppo(), self.eps) {
            (true, None) => {
                return Err(format!(
                    "field `eps`: {a} trains inside the ε-ball; give the ε of the table \
                     columns it serves, e.g. `eps: Some(0.075)`"
                ))
            }
            (false, Some(_)) => {
                return Err(format!(
                    "field `eps`: {a} trains on clean rollouts, so one artifact serves every \
                     ε; drop `eps`"
                ))
            }
            _ => {}
        }
        self.attack_spec().validate().map_err(|e| {
            format!("{e} (from `learning`, `optimizer`, `pgd_steps`, `eps` or `clamp`)")
        })
    }
}

/// The directory name of the artifact of `training` for cells of seed `seed`:
/// `attack-<attack>[-eps<ε>][-l2][-clamped][-<optimizer>]-<iter|steps><budget>[-s<seed>]`.
/// Trainings that differ only in other config fields share a name; the metadata tells them
/// apart (a mismatch is an error naming the field).
pub fn artifact_name(t: &LearnedTraining, seed: u64) -> String {
    let mut n = format!("{ARTIFACT_PREFIX}{}", t.attack);
    if let Some(e) = t.eps {
        n += &format!("-eps{e}");
    }
    if t.norm == Some(Norm::L2) {
        n += "-l2";
    }
    if t.clamp.is_some() {
        n += "-clamped";
    }
    if let Some(o) = t.optimizer {
        n += &format!("-{}", o.name());
    }
    let unit = if t.attack == AttackName::RobustSarsa {
        "iter"
    } else {
        "steps"
    };
    n += &format!("-{unit}{}", t.budget());
    if seed != 0 {
        n += &format!("-s{seed}");
    }
    n
}

/// `artifact.json`: what an artifact was trained against, and its files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArtifactMeta {
    /// [`ARTIFACT_FORMAT`].
    pub format: u32,
    /// The env it trained on.
    pub env: String,
    /// SHA-256 of the victim's checkpoint (`meta.json` and weights, as
    /// [`CheckpointRef::sha256`]: the normaliser in the metadata counts too).
    pub victim_sha256: String,
    /// The seed of the cells it serves (its training seed is derived from it,
    /// [`attack_training_seed`]).
    pub seed: u64,
    /// What trained it: the attack, its config and budget, and for the PPO adversaries ε.
    pub training: LearnedTraining,
    /// Wall time of the training (seconds).
    pub train_wall_secs: f64,
    /// SHA-256 of every file it holds, by name.
    pub files: BTreeMap<String, String>,
}

/// What an artifact must have been trained against.
struct Wanted<'a> {
    env: &'a str,
    victim_sha256: &'a str,
    seed: u64,
    training: &'a LearnedTraining,
}

/// The artifact in `dir` if it is there, checked against `want`; `config` is the zoo config
/// the expectation comes from (named in errors).
///
/// # Errors
/// [`ZooError::Mismatch`] naming the directory and the first differing field (`env`,
/// `victim_sha256`, `seed`, `eps`, `budget`, `training`), [`ZooError::Corrupt`] for an
/// unreadable `artifact.json` or a file whose SHA-256 differs from the one it records.
fn check(dir: &Path, want: &Wanted<'_>, config: &Path) -> Result<Option<ArtifactMeta>, ZooError> {
    let Some(meta) = read_meta(dir)? else {
        return Ok(None);
    };
    let mismatch = ZooError::mismatch_in(dir, config);
    let json = |t: &LearnedTraining| serde_json::to_string(t).expect("configs serialise");
    let fmt_eps = |e: Option<f32>| e.map_or("none".into(), |e| e.to_string());
    if meta.format != ARTIFACT_FORMAT {
        return Err(mismatch(
            "format",
            ARTIFACT_FORMAT.to_string(),
            meta.format.to_string(),
        ));
    }
    if meta.env != want.env {
        return Err(mismatch("env", want.env.into(), meta.env));
    }
    if meta.victim_sha256 != want.victim_sha256 {
        return Err(mismatch(
            "victim_sha256",
            format!("the zoo victim's {}", want.victim_sha256),
            format!("{} (another victim: retrain it)", meta.victim_sha256),
        ));
    }
    if meta.seed != want.seed {
        return Err(mismatch(
            "seed",
            want.seed.to_string(),
            meta.seed.to_string(),
        ));
    }
    if meta.training.eps != want.training.eps {
        return Err(mismatch(
            "eps",
            fmt_eps(want.training.eps),
            fmt_eps(meta.training.eps),
        ));
    }
    if meta.training.budget() != want.training.budget() {
        return Err(mismatch(
            "budget",
            want.training.budget().to_string(),
            meta.training.budget().to_string(),
        ));
    }
    if meta.training != *want.training {
        return Err(mismatch(
            "training",
            json(want.training),
            json(&meta.training),
        ));
    }
    Ok(Some(meta))
}

/// The metadata of the artifact in `dir`, `None` when it has no `artifact.json`; every file
/// the attack needs is checked against the SHA-256 the metadata records.
///
/// # Errors
/// [`ZooError::Corrupt`] naming the directory for an unparsable `artifact.json`, a missing
/// file or one from another training; [`ZooError::Io`] for an unreadable `artifact.json`.
pub fn read_meta(dir: &Path) -> Result<Option<ArtifactMeta>, ZooError> {
    let path = dir.join(ARTIFACT_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(ZooError::Io { path, source }),
    };
    let corrupt = |detail: String| ZooError::Corrupt {
        dir: dir.to_path_buf(),
        detail,
    };
    let meta: ArtifactMeta = serde_json::from_str(&text)
        .map_err(|e| corrupt(format!("{ARTIFACT_FILE} does not parse: {e}")))?;
    for name in TrainedAttack::files(meta.training.attack) {
        let p = dir.join(name);
        let bytes = std::fs::read(&p).map_err(|e| corrupt(format!("{name}: {e}")))?;
        let found = feint_agents::checkpoint::sha256_hex(&bytes);
        if meta.files.get(*name) != Some(&found) {
            return Err(corrupt(format!(
                "{name}: its SHA-256 is not the one {ARTIFACT_FILE} records (a file from \
                 another training)"
            )));
        }
    }
    Ok(Some(meta))
}

/// The artifact directory of `learned` in `entry` under the zoo root `root`.
///
/// # Errors
/// As [`LearnedSpec::validate`].
pub fn artifact_dir(
    entry: &ZooEntry,
    root: &Path,
    learned: &LearnedSpec,
) -> Result<PathBuf, String> {
    Ok(entry
        .dir(root)
        .join(artifact_name(&learned.training(&entry.env)?, learned.seed)))
}

/// Whether the artifact of `learned` is trained and matches the victim as it is now (false
/// while the victim is not trained; [`crate::zoo::ZooTraining::victim_ready`] says whether it
/// is finished).
///
/// # Errors
/// A mismatch or corrupt artifact, naming the directory and field.
pub fn is_done(
    entry: &ZooEntry,
    root: &Path,
    learned: &LearnedSpec,
    config: &Path,
) -> Result<bool, ZooError> {
    let vdir = entry.victim_dir(root);
    let Ok(victim) = CheckpointRef::of(&vdir, entry.algo) else {
        return Ok(false);
    };
    let training = learned
        .training(&entry.env)
        .map_err(|e| invalid(config, entry, &e))?;
    let dir = entry.dir(root).join(artifact_name(&training, learned.seed));
    let want = Wanted {
        env: &entry.env,
        victim_sha256: &victim.sha256,
        seed: learned.seed,
        training: &training,
    };
    Ok(check(&dir, &want, config)?.is_some())
}

fn invalid(config: &Path, entry: &ZooEntry, e: &str) -> ZooError {
    ZooError::BadField {
        config: config.to_path_buf(),
        entry: entry.name(),
        field: "learned",
        detail: e.into(),
    }
}

/// Trains the artifact of `learned` against the victim of `entry` unless it is there and
/// matches (see the module docs); returns its metadata.
///
/// # Errors
/// A mismatch with an existing artifact, the victim missing, a training error, or I/O.
pub fn ensure(
    entry: &ZooEntry,
    root: &Path,
    learned: &LearnedSpec,
    config: &Path,
    progress: bool,
) -> Result<ArtifactMeta, ZooError> {
    let training = learned
        .training(&entry.env)
        .map_err(|e| invalid(config, entry, &e))?;
    let vdir = entry.victim_dir(root);
    let victim_ref = CheckpointRef::of(&vdir, entry.algo).map_err(|_| ZooError::Missing {
        dir: vdir.clone(),
        what: "victim",
        env: entry.env.clone(),
    })?;
    let name = artifact_name(&training, learned.seed);
    let dir = entry.dir(root).join(&name);
    let want = Wanted {
        env: &entry.env,
        victim_sha256: &victim_ref.sha256,
        seed: learned.seed,
        training: &training,
    };
    if let Some(meta) = check(&dir, &want, config)? {
        return Ok(meta);
    }
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ZooError::Io { path, source }
    };
    // Left by a killed training: it never was an artifact, start again.
    let staging = entry.dir(root).join(format!(".{name}.partial"));
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(io(&staging))?;
    }
    let victim: Arc<dyn Policy> = crate::zoo::load(&vdir, &entry.env, entry.algo, "victim")?.into();
    let spec = learned.attack_spec();
    let seed = attack_training_seed(learned.seed);
    eprintln!(
        "zoo: training {} against {} ({}, budget {}) → {}",
        spec.attack,
        entry.name(),
        learned.eps.map_or("every ε".into(), |e| format!("ε {e}")),
        training.budget(),
        dir.display()
    );
    let t0 = std::time::Instant::now();
    let trained = TrainedAttack::train(
        &spec,
        &victim,
        Training {
            env_id: &entry.env,
            seed,
            progress,
        },
    )?;
    let train_wall_secs = t0.elapsed().as_secs_f64();
    trained.save(&staging, &entry.env, seed)?;
    let mut files = BTreeMap::new();
    for f in TrainedAttack::files(spec.attack) {
        let p = staging.join(f);
        let bytes = std::fs::read(&p).map_err(io(&p))?;
        files.insert(
            (*f).to_string(),
            feint_agents::checkpoint::sha256_hex(&bytes),
        );
    }
    let meta = ArtifactMeta {
        format: ARTIFACT_FORMAT,
        env: entry.env.clone(),
        victim_sha256: victim_ref.sha256,
        seed: learned.seed,
        training,
        train_wall_secs,
        files,
    };
    let m = staging.join(ARTIFACT_FILE);
    let text = serde_json::to_string_pretty(&meta).expect("metadata serialises");
    crate::plot::write_atomic(&m, &text).map_err(io(&m))?;
    feint_io::commit_dir(&staging, &dir).map_err(io(&dir))?;
    Ok(meta)
}

/// The zoo artifact a table cell of `spec` (seed `seed`) against the zoo victim `victim` of
/// the entry in `entry_dir` loads instead of training, if one is trained: `None` for attacks
/// that train nothing and when the zoo has no such artifact (the cell then trains in place).
///
/// # Errors
/// An artifact under the cell's name that was trained for something else (another victim,
/// ε, budget or config) or whose files were changed, naming the directory and field;
/// `config` is the zoo config read (named in the error).
pub fn for_cell(
    entry_dir: &Path,
    env: &str,
    victim: &CheckpointRef,
    spec: &AttackSpec,
    seed: u64,
    config: &Path,
) -> Result<Option<ArtifactRef>, ZooError> {
    // Building the env to read its network family is worth it only for a learned attack.
    if !spec.attack.is_learned() {
        return Ok(None);
    }
    let arch = Arch::of_env(env).map_err(|detail| ZooError::BadField {
        config: config.to_path_buf(),
        entry: format!("{env}-{}", victim.algo),
        field: "learned",
        detail,
    })?;
    let Some(training) = spec.learned_training(arch) else {
        return Ok(None);
    };
    let dir = entry_dir.join(artifact_name(&training, seed));
    let want = Wanted {
        env,
        victim_sha256: &victim.sha256,
        seed,
        training: &training,
    };
    let Some(meta) = check(&dir, &want, config)? else {
        return Ok(None);
    };
    let path = dir.join(ARTIFACT_FILE);
    let bytes = std::fs::read(&path).map_err(|source| ZooError::Io {
        path: path.clone(),
        source,
    })?;
    Ok(Some(ArtifactRef {
        dir,
        sha256: feint_agents::checkpoint::sha256_hex(&bytes),
        train_wall_secs: meta.train_wall_secs,
    }))
}

/// Every artifact directory (and leftover staging directory) of the entry in `entry_dir`.
///
/// # Errors
/// An unreadable directory.
pub fn all_dirs(entry_dir: &Path) -> Result<Vec<PathBuf>, ZooError> {
    let read = match std::fs::read_dir(entry_dir) {
        Ok(r) => r,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(ZooError::Io {
                path: entry_dir.to_path_buf(),
                source,
            })
        }
    };
    let mut dirs: Vec<PathBuf> = read
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name().is_some_and(|f| {
                    let f = f.to_string_lossy();
                    f.starts_with(ARTIFACT_PREFIX) || f.starts_with(&format!(".{ARTIFACT_PREFIX}"))
                })
        })
        .collect();
    dirs.sort();
    Ok(dirs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(ron: &str) -> LearnedSpec {
        ron::from_str(ron).unwrap()
    }

    #[test]
    fn names_say_attack_eps_and_budget() {
        let t = |ron: &str| {
            let s = spec(ron);
            artifact_name(&s.training("hopper").unwrap(), s.seed)
        };
        assert_eq!(
            t(r#"(attack: "optimal", eps: Some(0.075), learning: (optimal_steps: Some(2000000)))"#),
            "attack-optimal-eps0.075-steps2000000"
        );
        assert_eq!(
            t(r#"(attack: "robust-sarsa")"#),
            "attack-robust-sarsa-iter30"
        );
        assert_eq!(
            t(r#"(attack: "snooping", learning: (imitation_steps: Some(1000)), seed: 3)"#),
            "attack-snooping-steps1000-s3"
        );
        assert_eq!(
            t(r#"(attack: "pa-ad", eps: Some(0.05), optimizer: fgsm)"#),
            "attack-pa-ad-eps0.05-fgsm-steps20480"
        );
    }

    #[test]
    fn bad_specs_name_the_field() {
        let e = spec(r#"(attack: "optimal")"#).validate().unwrap_err();
        assert!(e.starts_with("field `eps`: optimal trains inside"), "{e}");
        let e = spec(r#"(attack: "robust-sarsa", eps: Some(0.1))"#)
            .validate()
            .unwrap_err();
        assert!(e.contains("drop `eps`"), "{e}");
        let e = spec(r#"(attack: "random")"#).validate().unwrap_err();
        assert!(
            e.starts_with("field `attack`: `random` trains nothing"),
            "{e}"
        );
    }

    /// A spec of the zoo trains what the table cell with the same settings trains: their
    /// trainings are equal, so the cell finds the artifact under the same name.
    #[test]
    fn a_zoo_spec_and_the_table_cell_it_serves_agree() {
        let s =
            spec(r#"(attack: "optimal", eps: Some(0.075), learning: (optimal_steps: Some(2048)))"#);
        let mut cell = AttackSpec::new(AttackName::Optimal, 0.075);
        cell.train_steps = Some(2048);
        assert_eq!(
            cell.learned_training(Arch::Mlp).unwrap(),
            s.training("hopper").unwrap()
        );
        // The critic's training does not depend on ε or the optimiser.
        let rs = spec(r#"(attack: "robust-sarsa", learning: (sarsa_iterations: Some(2)))"#);
        let mut cell = LearningBudget {
            sarsa_iterations: Some(2),
            ..LearningBudget::default()
        }
        .apply(AttackSpec::new(AttackName::RobustSarsa, 0.15));
        cell.optimizer = OptimizerName::Fgsm;
        assert_eq!(
            cell.learned_training(Arch::Mlp).unwrap(),
            rs.training("hopper").unwrap()
        );
    }
}
