//! Checkpoints: a directory with `weights.safetensors` (the network) and `meta.json`
//! ([`CheckpointMeta`]: algo, env, network shape, normaliser stats, seed, steps, evaluation
//! return mean ± std, crate version), plus `train_state.json` (and DQN's extra files) to
//! resume training from.
//!
//! [`load_policy`] checks the env and algo asked for against the metadata and reports any
//! mismatch, missing file or truncated file as a [`CheckpointError`] naming it.
//!
//! Saving is one commit: every file is written to a temporary file beside it, hashed and
//! synced, the files are renamed into place, and `meta.json` — the manifest, holding each
//! file's SHA-256 — is renamed last. Loading checks each file it reads against the manifest,
//! so a checkpoint torn by a kill mid-save, or a weights file copied in from another run, is
//! an error naming the file rather than a silently mixed checkpoint.

use crate::conv::{CONV1_F, CONV2_F, PIXEL_ACTIONS, PIXEL_FEAT, PIXEL_IN};
use crate::net_policy::{Net, NetPolicy};
use crate::nets::{AcNet, Arch, Layout, QFn};
use crate::nn::{Activation, Dev, MlpSpec};
use crate::normalize::ObsNormalizer;
use crate::trainer::{Algo, EvalStats};
use crate::{CheckpointError, Policy};
use feint_envs::{BoxSpace, Space};
use rand::SeedableRng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The metadata file's format version.
pub const FORMAT: u32 = 1;
/// File names inside a checkpoint directory.
pub const META_FILE: &str = "meta.json";
/// The network weights.
pub const WEIGHTS_FILE: &str = "weights.safetensors";
/// The trainer state `--resume` reads.
pub const STATE_FILE: &str = "train_state.json";
/// DQN's target network (resume state).
pub const TARGET_FILE: &str = "target.safetensors";
/// DQN's pixel replay buffer (resume state): the filled observations, then the filled next
/// observations, `len × obs_dim` bytes each.
pub const REPLAY_FILE: &str = "replay.bin";
/// ATLA-PPO's adversary (resume state; the victim is `weights.safetensors`).
pub const ADVERSARY_FILE: &str = "adversary.safetensors";
/// Every file of a checkpoint that only `--resume` reads (a policy loads from meta and
/// weights alone): the trainer state, DQN's target network and pixel replay rows, and
/// ATLA-PPO's adversary.
pub const RESUME_FILES: [&str; 4] = [STATE_FILE, TARGET_FILE, REPLAY_FILE, ADVERSARY_FILE];

/// An action space as stored in metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SpaceMeta {
    /// `Discrete(n)`.
    Discrete {
        /// Number of actions.
        n: usize,
    },
    /// A box.
    Box {
        /// Lower bounds.
        low: Vec<f32>,
        /// Upper bounds.
        high: Vec<f32>,
    },
}

impl SpaceMeta {
    /// The stored form of `s`.
    pub fn of(s: &Space) -> Self {
        match s {
            Space::Discrete(n) => SpaceMeta::Discrete { n: *n },
            Space::Box(b) => SpaceMeta::Box {
                low: b.low.clone(),
                high: b.high.clone(),
            },
        }
    }
    /// The space.
    pub fn space(&self) -> Space {
        match self {
            SpaceMeta::Discrete { n } => Space::Discrete(*n),
            SpaceMeta::Box { low, high } => Space::Box(BoxSpace::new(low.clone(), high.clone())),
        }
    }
}

/// The network's shape, as stored in metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetworkMeta {
    /// `actor-critic-mlp`, `q-mlp`, or the pixel networks `actor-critic-cnn-…` / `q-cnn-…`
    /// (the suffix spells the conv stack, see [`crate::conv`]).
    pub kind: String,
    /// Hidden layer widths (pixel networks: the two convs' filters and the feature width).
    pub hidden: Vec<usize>,
    /// Hidden activation.
    pub activation: String,
    /// Padded input width (observations are zero-padded to it).
    pub input: usize,
    /// Padded output width.
    pub output: usize,
}

/// The kind name of an MLP network (`q` for DQN, `actor-critic` otherwise).
fn mlp_kind(algo: Algo) -> &'static str {
    if algo == Algo::Dqn {
        "q-mlp"
    } else {
        "actor-critic-mlp"
    }
}

/// The kind name of a pixel network: the conv stack spelt out, and `-gaussian` for an
/// actor-critic with a Gaussian head.
fn pixel_kind(algo: Algo, gaussian: bool) -> &'static str {
    match (algo == Algo::Dqn, gaussian) {
        (true, _) => "q-cnn-c8s4x16-c4s2x32-fc256",
        (false, false) => "actor-critic-cnn-c8s4x16-c4s2x32-fc256",
        (false, true) => "actor-critic-cnn-c8s4x16-c4s2x32-fc256-gaussian",
    }
}

impl NetworkMeta {
    /// The record of a network of `layout` trained by `algo`.
    pub fn of(algo: Algo, layout: &Layout) -> Self {
        match layout {
            Layout::Mlp {
                input,
                spec,
                output,
            } => Self {
                kind: mlp_kind(algo).into(),
                hidden: spec.hidden.clone(),
                activation: spec.activation.name().into(),
                input: *input,
                output: *output,
            },
            Layout::Pixel { gaussian } => Self {
                kind: pixel_kind(algo, *gaussian).into(),
                hidden: vec![CONV1_F, CONV2_F, PIXEL_FEAT],
                activation: "relu".into(),
                input: PIXEL_IN,
                output: PIXEL_ACTIONS,
            },
        }
    }

    /// The layout this describes for a network trained by `algo`.
    ///
    /// # Errors
    /// A network kind this build does not have, or an MLP without hidden layers, as a reason.
    pub fn layout(&self, algo: Algo) -> Result<Layout, String> {
        if self.kind == mlp_kind(algo) {
            let spec = MlpSpec {
                hidden: self.hidden.clone(),
                activation: Activation::parse(&self.activation)
                    .map_err(|e| format!("field `network.activation`: {e}"))?,
            };
            spec.validate()
                .map_err(|e| format!("field `network.hidden`: {e}"))?;
            if self.input == 0 || self.output == 0 {
                return Err("fields `network.input` and `network.output` must be positive".into());
            }
            return Ok(Layout::Mlp {
                input: self.input,
                spec,
                output: self.output,
            });
        }
        let heads: &[bool] = if algo == Algo::Dqn {
            &[false]
        } else {
            &[false, true]
        };
        for &gaussian in heads {
            let pixel = Layout::Pixel { gaussian };
            if *self == Self::of(algo, &pixel) {
                return Ok(pixel);
            }
        }
        Err(format!(
            "network {self:?}: this build has `{}` MLPs (any widths) and the pixel networks {:?}",
            mlp_kind(algo),
            heads
                .iter()
                .map(|&gaussian| Self::of(algo, &Layout::Pixel { gaussian }).kind)
                .collect::<Vec<_>>()
        ))
    }
}

/// Everything `meta.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// [`FORMAT`].
    pub format: u32,
    /// The algorithm.
    pub algo: Algo,
    /// The env id.
    pub env: String,
    /// Floats per observation.
    pub obs_dim: usize,
    /// The action space.
    pub action_space: SpaceMeta,
    /// The network.
    pub network: NetworkMeta,
    /// The frozen observation normaliser.
    pub obs_norm: ObsNormalizer,
    /// The run's seed.
    pub seed: u64,
    /// Env steps trained.
    pub steps: u64,
    /// Trained on the negated reward (a deceptive policy).
    pub flip_reward: bool,
    /// Deterministic evaluation at save time, if run.
    pub eval: Option<EvalStats>,
    /// `feint-agents` version that wrote it.
    pub crate_version: String,
    /// The trainer config, as JSON.
    pub config: serde_json::Value,
    /// The manifest: SHA-256 (lower-case hex) of every other file of the checkpoint, by file
    /// name. Filled in by the save; empty in checkpoints written before it was recorded.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub files: BTreeMap<String, String>,
    /// The checkpoint this run was fine-tuned from (`feint train --init-from`); `None` for a
    /// run trained from scratch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<InitFrom>,
}

/// Where a fine-tuned run started (`feint train --init-from DIR`), recorded in its metadata.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitFrom {
    /// The directory as given.
    pub dir: String,
    /// SHA-256 of its weights file: which trained policy, wherever it is stored.
    pub weights_sha256: String,
    /// Env steps that checkpoint had trained.
    pub steps: u64,
    /// Whether its optimiser and reward-normaliser state was loaded too (only a checkpoint
    /// that kept its `train_state.json` has them; the committed zoo victims do not).
    pub optimizer_state: bool,
}

impl InitFrom {
    /// The record of checkpoint `dir` whose metadata is `meta`.
    ///
    /// # Errors
    /// An unreadable weights file.
    pub fn of(
        dir: &Path,
        meta: &CheckpointMeta,
        optimizer_state: bool,
    ) -> Result<Self, CheckpointError> {
        let (_, bytes) = read_verified(dir, meta, WEIGHTS_FILE)?;
        Ok(Self {
            dir: dir.display().to_string(),
            weights_sha256: sha256_hex(&bytes),
            steps: meta.steps,
            optimizer_state,
        })
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Lower-case hex SHA-256 of `bytes` (the checkpoint manifest's, and the result cache's).
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Writes one file's content to the (temporary) path it is given.
type WriteTo<'a> = Box<dyn FnOnce(&Path) -> Result<(), String> + 'a>;

/// One file of a checkpoint being saved: its name in the directory and how to write it.
pub(crate) struct SaveFile<'a> {
    name: &'static str,
    write: WriteTo<'a>,
}

impl<'a> SaveFile<'a> {
    /// `bytes` as file `name`.
    pub(crate) fn bytes(name: &'static str, bytes: Vec<u8>) -> Self {
        Self {
            name,
            write: Box::new(move |p| std::fs::write(p, bytes).map_err(|e| e.to_string())),
        }
    }
    /// `value` as JSON file `name`.
    pub(crate) fn json<T: Serialize>(name: &'static str, value: &T) -> Self {
        Self::bytes(name, serde_json::to_vec(value).expect("state serialises"))
    }
    /// `net`'s weights as file `name`.
    pub(crate) fn net(name: &'static str, net: &'a Net) -> Self {
        Self {
            name,
            write: Box::new(move |p| match net {
                Net::ActorCritic(n) => n.save(p),
                Net::Q(n) => n.save(p),
            }),
        }
    }
    /// `q`'s weights (DQN's target network) as file `name`.
    pub(crate) fn q(name: &'static str, q: &'a QFn) -> Self {
        Self {
            name,
            write: Box::new(move |p| q.save(p)),
        }
    }
}

/// Saves a checkpoint into `dir` (created if missing) as one commit: `files` are written
/// beside their targets, hashed and synced, renamed into place, and `meta.json` (with the
/// hashes as its manifest, [`CheckpointMeta::files`]) goes last. If any file fails, no file
/// of the previous checkpoint has been replaced.
pub(crate) fn save(
    dir: &Path,
    meta: &CheckpointMeta,
    files: Vec<SaveFile<'_>>,
) -> Result<(), CheckpointError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut staged: Vec<(PathBuf, PathBuf)> = Vec::new();
    let mut manifest = BTreeMap::new();
    let mut stage = |f: SaveFile<'_>| -> Result<(), CheckpointError> {
        let path = dir.join(f.name);
        let tmp = feint_io::temp_path_beside(&path);
        staged.push((tmp.clone(), path.clone()));
        (f.write)(&tmp).map_err(|detail| CheckpointError::Write {
            path: path.clone(),
            detail,
        })?;
        let bytes = std::fs::read(&tmp).map_err(io(&tmp))?;
        manifest.insert(f.name.to_string(), sha256_hex(&bytes));
        Ok(())
    };
    let staged_all = files.into_iter().try_for_each(&mut stage).and_then(|()| {
        // The manifest goes last, so it only ever vouches for files already in place.
        let meta = CheckpointMeta {
            files: manifest,
            ..meta.clone()
        };
        let m = dir.join(META_FILE);
        let tmp = feint_io::temp_path_beside(&m);
        staged.push((tmp.clone(), m.clone()));
        let text = serde_json::to_string_pretty(&meta).expect("metadata serialises");
        std::fs::write(&tmp, text).map_err(|e| CheckpointError::Write {
            path: m.clone(),
            detail: e.to_string(),
        })
    });
    let committed = staged_all
        .and_then(|()| keep_committed_copies(dir, &staged))
        .and_then(|()| {
            feint_io::commit_all(&staged).map_err(|e| CheckpointError::Write {
                path: dir.to_path_buf(),
                detail: e.to_string(),
            })
        });
    match &committed {
        // The new manifest vouches for the new files: the old copies are no longer needed.
        Ok(()) => staged.iter().for_each(|(_, path)| {
            let _ = std::fs::remove_file(committed_copy(path));
        }),
        Err(_) => staged.iter().for_each(|(tmp, _)| {
            let _ = std::fs::remove_file(tmp);
        }),
    }
    committed
}

/// Saves `policy`, a network trained outside the [`crate::Trainer`]s (a learned attack's PPO
/// adversary, a behaviour clone), as a checkpoint in `dir` that [`load`] reads back bit for
/// bit: the weights, the frozen normaliser and the spaces, with the one-commit save of every
/// checkpoint. `env` is the id it acts on (an id `feint_envs::make` does not know, such as
/// `optimal:hopper` for an adversary's MDP, skips [`load`]'s env check), `seed` and `steps`
/// describe its training and `config` what trained it. The metadata's `algo` is the network
/// family [`load`] rebuilds: `ppo` for an actor-critic, `dqn` for a Q-network.
///
/// # Errors
/// A file that cannot be written, naming it.
pub fn save_policy<C: Serialize>(
    dir: &Path,
    policy: &NetPolicy,
    env: &str,
    seed: u64,
    steps: u64,
    config: &C,
) -> Result<(), CheckpointError> {
    let algo = match policy.net {
        Net::Q(_) => Algo::Dqn,
        Net::ActorCritic(_) => Algo::Ppo,
    };
    let meta = CheckpointMeta {
        format: FORMAT,
        algo,
        env: env.into(),
        obs_dim: policy.obs_dim,
        action_space: SpaceMeta::of(&policy.space),
        network: NetworkMeta::of(algo, &policy.net.layout()),
        obs_norm: policy.norm.clone(),
        seed,
        steps,
        flip_reward: false,
        eval: None,
        crate_version: env!("CARGO_PKG_VERSION").into(),
        config: serde_json::to_value(config).map_err(|e| CheckpointError::Write {
            path: dir.join(META_FILE),
            detail: e.to_string(),
        })?,
        files: BTreeMap::new(),
        init_from: None,
    };
    save(dir, &meta, vec![SaveFile::net(WEIGHTS_FILE, &policy.net)])
}

/// Where a checkpoint file's committed copy waits while the next save replaces it.
fn committed_copy(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(String::new, |f| f.to_string_lossy().into_owned());
    path.with_file_name(format!(".{name}.committed"))
}

/// Before a save renames its files over the last save's, each file that the current
/// `meta.json` vouches for is hard-linked to its committed copy: a kill between the renames
/// (a process can be descheduled there for a whole time slice) then leaves the old manifest
/// with the old files still on disk, and [`read_verified`] loads the last complete save. A
/// file the manifest does not vouch for (torn by an earlier kill) keeps the copy it has.
fn keep_committed_copies(dir: &Path, staged: &[(PathBuf, PathBuf)]) -> Result<(), CheckpointError> {
    let Ok(current) = read_meta(dir) else {
        return Ok(()); // nothing committed yet
    };
    for (_, path) in staged {
        let name = path.file_name().map(|f| f.to_string_lossy().into_owned());
        let Some(want) = name.and_then(|n| current.files.get(&n).cloned()) else {
            continue;
        };
        let Ok(bytes) = std::fs::read(path) else {
            continue;
        };
        if sha256_hex(&bytes) == want {
            let copy = committed_copy(path);
            let _ = std::fs::remove_file(&copy);
            std::fs::hard_link(path, &copy)
                .or_else(|_| std::fs::copy(path, &copy).map(|_| ()))
                .map_err(|e| CheckpointError::Write {
                    path: copy.clone(),
                    detail: e.to_string(),
                })?;
        }
    }
    Ok(())
}

/// Reads file `name` of checkpoint `dir`, checked against the manifest in `meta`; when the
/// file is from an interrupted later save, its committed copy (see `keep_committed_copies`)
/// is used. Returns the path that matched and its bytes.
///
/// # Errors
/// [`CheckpointError::Io`] if it cannot be read, [`CheckpointError::Corrupt`] if neither the
/// file nor its committed copy has the manifest's SHA-256 (a file from another run).
pub fn read_verified(
    dir: &Path,
    meta: &CheckpointMeta,
    name: &str,
) -> Result<(PathBuf, Vec<u8>), CheckpointError> {
    let path = dir.join(name);
    let bytes = std::fs::read(&path).map_err(io(&path))?;
    let Some(want) = meta.files.get(name) else {
        unverified_notice(dir);
        return Ok((path, bytes));
    };
    if sha256_hex(&bytes) == *want {
        return Ok((path, bytes));
    }
    let copy = committed_copy(&path);
    match std::fs::read(&copy) {
        Ok(old) if sha256_hex(&old) == *want => Ok((copy, old)),
        _ => Err(CheckpointError::Corrupt {
            path,
            detail: format!(
                "its SHA-256 is not the one {META_FILE} records: the file comes from another \
                 run (or the checkpoint is torn); restore the whole directory from one save, or \
                 retrain"
            ),
        }),
    }
}

/// Records the manifest of a checkpoint written before checksums were ([`CheckpointMeta::files`]
/// empty): the SHA-256 of its weights and of whichever resume files it has, into `meta.json`
/// (written atomically; nothing else in it changes). Run it on checkpoints you trust — it
/// vouches for the files as they are now. Returns the files recorded.
///
/// # Errors
/// A missing or unreadable checkpoint, or one that already has a manifest.
pub fn record_checksums(dir: &Path) -> Result<Vec<String>, CheckpointError> {
    let mut meta = read_meta(dir)?;
    if !meta.files.is_empty() {
        return Err(CheckpointError::Incompatible {
            path: dir.to_path_buf(),
            detail: format!("{META_FILE} already records checksums; nothing to do"),
        });
    }
    for name in std::iter::once(WEIGHTS_FILE).chain(RESUME_FILES) {
        let path = dir.join(name);
        match std::fs::read(&path) {
            Ok(bytes) => {
                meta.files.insert(name.to_string(), sha256_hex(&bytes));
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound && name != WEIGHTS_FILE => {}
            Err(source) => return Err(CheckpointError::Io { path, source }),
        }
    }
    let m = dir.join(META_FILE);
    let text = serde_json::to_string_pretty(&meta).expect("metadata serialises");
    feint_io::write_atomic(&m, text.as_bytes()).map_err(|e| CheckpointError::Write {
        path: m.clone(),
        detail: e.to_string(),
    })?;
    Ok(meta.files.into_keys().collect())
}

/// Says once per directory and process that a checkpoint predates the manifest.
fn unverified_notice(dir: &Path) {
    static SEEN: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());
    let mut seen = SEEN.lock().unwrap_or_else(|p| p.into_inner());
    if !seen.iter().any(|d| d == dir) {
        seen.push(dir.to_path_buf());
        eprintln!(
            "notice: checkpoint {} has no checksums in {META_FILE} (written before they were \
             recorded); its files are loaded unverified (`feint rehash --checkpoint DIR` \
             records them)",
            dir.display()
        );
    }
}

/// Reads the trainer state `train_state.json` of checkpoint `dir`, verified against the
/// manifest, and checks that it is the state of the same save as `meta` (`global_step` of the
/// state equals `meta.steps`).
///
/// # Errors
/// A missing, corrupt or torn state file, naming it.
pub(crate) fn read_state<T: DeserializeOwned>(
    dir: &Path,
    meta: &CheckpointMeta,
    global_step: impl FnOnce(&T) -> u64,
) -> Result<T, CheckpointError> {
    let p = dir.join(STATE_FILE);
    let (_, bytes) = read_verified(dir, meta, STATE_FILE)?;
    let state: T = serde_json::from_slice(&bytes).map_err(|e| CheckpointError::Corrupt {
        path: p.clone(),
        detail: e.to_string(),
    })?;
    let step = global_step(&state);
    if step != meta.steps {
        return Err(CheckpointError::Corrupt {
            path: p,
            detail: format!(
                "the state is at step {step} but {META_FILE} says {}: the checkpoint is torn; \
                 restore the whole directory from one save, or retrain",
                meta.steps
            ),
        });
    }
    Ok(state)
}

/// Reads and parses `dir/meta.json`.
///
/// # Errors
/// [`CheckpointError::Io`] if missing, [`CheckpointError::Corrupt`] if it does not parse.
pub fn read_meta(dir: &Path) -> Result<CheckpointMeta, CheckpointError> {
    let m = dir.join(META_FILE);
    let text = std::fs::read_to_string(&m).map_err(io(&m))?;
    let meta: CheckpointMeta =
        serde_json::from_str(&text).map_err(|e| CheckpointError::Corrupt {
            path: m.clone(),
            detail: e.to_string(),
        })?;
    let bad = |detail: String| CheckpointError::Incompatible {
        path: dir.to_path_buf(),
        detail,
    };
    if meta.format != FORMAT {
        return Err(bad(format!(
            "metadata format {} but this build reads {FORMAT}",
            meta.format
        )));
    }
    let layout = meta.network.layout(meta.algo).map_err(bad)?;
    if matches!(layout, Layout::Pixel { .. }) && meta.obs_dim != PIXEL_IN {
        return Err(bad(format!(
            "a pixel network takes {PIXEL_IN} floats but obs_dim is {}",
            meta.obs_dim
        )));
    }
    check_shapes(&meta).map_err(bad)?;
    Ok(meta)
}

/// The metadata's sizes agree with each other and with the network (each failure would
/// otherwise be a panic deep in an evaluation): the observation fits the network's input, the
/// normaliser has one statistic per observation float, the action space fits the output.
fn check_shapes(meta: &CheckpointMeta) -> Result<(), String> {
    let input = meta.network.input;
    if meta.obs_dim == 0 || meta.obs_dim > input {
        return Err(format!(
            "field `obs_dim` is {} but the network takes 1..={input} floats",
            meta.obs_dim
        ));
    }
    let rms = &meta.obs_norm.rms;
    for (field, len) in [
        ("obs_norm.rms.mean", rms.mean.len()),
        ("obs_norm.rms.var", rms.var.len()),
    ] {
        if len != meta.obs_dim {
            return Err(format!(
                "field `{field}` has {len} values but `obs_dim` is {}",
                meta.obs_dim
            ));
        }
    }
    let finite = rms.mean.iter().chain(&rms.var).all(|v| v.is_finite())
        && rms.var.iter().all(|&v| v >= 0.0)
        && rms.count.is_finite()
        && meta.obs_norm.clip.is_finite()
        && meta.obs_norm.clip > 0.0;
    if !finite {
        return Err(
            "field `obs_norm` holds a NaN, infinite or negative statistic (the run that saved \
             it diverged); retrain it"
                .into(),
        );
    }
    match &meta.action_space {
        SpaceMeta::Discrete { n } if *n == 0 || *n > meta.network.output => Err(format!(
            "field `action_space.n` is {n} but the network has 1..={} outputs",
            meta.network.output
        )),
        SpaceMeta::Box { low, high } if low.len() != high.len() => Err(format!(
            "field `action_space`: `low` has {} bounds but `high` has {}",
            low.len(),
            high.len()
        )),
        SpaceMeta::Box { low, .. } if low.is_empty() || low.len() > meta.network.output => {
            Err(format!(
                "field `action_space` has {} dimensions but the network has 1..={} outputs",
                low.len(),
                meta.network.output
            ))
        }
        SpaceMeta::Box { low, high }
            if low
                .iter()
                .zip(high)
                .any(|(l, h)| l.partial_cmp(h).is_none_or(|o| o.is_gt())) =>
        {
            Err("field `action_space`: a `low` bound is above its `high` bound, or NaN".into())
        }
        _ => Ok(()),
    }
}

/// Loads the policy in checkpoint `dir`, whatever its env and algo.
///
/// # Errors
/// A [`CheckpointError`] naming the missing, truncated or incompatible file.
pub fn load(dir: &Path) -> Result<(CheckpointMeta, NetPolicy), CheckpointError> {
    let meta = read_meta(dir)?;
    fits_env(dir, &meta, &meta.env)?;
    let policy = build_policy(dir, &meta)?;
    Ok((meta, policy))
}

/// The policy of checkpoint `dir` whose metadata `meta` was read and checked.
fn build_policy(dir: &Path, meta: &CheckpointMeta) -> Result<NetPolicy, CheckpointError> {
    let dev = Dev::default();
    // Fresh nets of the right shape; their init is overwritten by the weights.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    // Checked against the manifest before the weights are parsed.
    let (w, _) = read_verified(dir, meta, WEIGHTS_FILE)?;
    let corrupt = |detail: String| CheckpointError::Corrupt {
        path: w.clone(),
        detail,
    };
    let layout = meta.network.layout(meta.algo).map_err(corrupt)?;
    let net = if meta.algo == Algo::Dqn {
        let mut n = QFn::new(&layout, &dev, &mut rng);
        n.load(&w).map_err(corrupt)?;
        Net::Q(n)
    } else {
        let mut n = AcNet::new(&layout, &dev, &mut rng);
        n.load(&w).map_err(corrupt)?;
        Net::ActorCritic(n)
    };
    let space = meta.action_space.space();
    Ok(NetPolicy::new(
        format!("{}:{}", meta.algo, meta.env),
        meta.obs_dim,
        space,
        meta.obs_norm.clone(),
        net,
        dev,
    ))
}

/// Loads the policy in checkpoint `dir`, checking it was trained on `env` (or on a variant of
/// the same base env, [`feint_envs::base_env`]: `hopper-noterm` acts on `hopper`) by `algo` and
/// that its network takes `env`'s observations (a pixel network for an arcade game, an MLP for
/// a vector env).
///
/// # Errors
/// [`CheckpointError::WrongEnv`] / [`CheckpointError::WrongAlgo`] naming both values,
/// [`CheckpointError::Incompatible`] if the network does not fit the env's observations, or
/// any error of [`load`].
pub fn load_policy(dir: &Path, env: &str, algo: Algo) -> Result<Box<dyn Policy>, CheckpointError> {
    let meta = read_meta(dir)?;
    if feint_envs::base_env(&meta.env) != feint_envs::base_env(env) {
        return Err(CheckpointError::WrongEnv {
            path: dir.to_path_buf(),
            expected: env.to_string(),
            found: meta.env,
        });
    }
    if meta.algo != algo {
        return Err(CheckpointError::WrongAlgo {
            path: dir.to_path_buf(),
            expected: algo.to_string(),
            found: meta.algo.to_string(),
        });
    }
    // `env` and the metadata's env share a base env, so one check against `env` suffices.
    fits_env(dir, &meta, env)?;
    Ok(Box::new(build_policy(dir, &meta)?))
}

/// The network must take `env`'s observations and act in its action space (guards
/// hand-edited metadata: a wrong `env` or `obs_dim` would otherwise panic mid-episode).
fn fits_env(dir: &Path, meta: &CheckpointMeta, env: &str) -> Result<(), CheckpointError> {
    let Ok(e) = feint_envs::make(env) else {
        return Ok(()); // an env this build does not know: the caller reports it
    };
    let shape = &e.observation_space().shape;
    let fits = Arch::for_obs(shape).ok() == meta.network.layout(meta.algo).ok().map(|l| l.arch())
        && e.observation_space().len() == meta.obs_dim;
    let bad = |detail: String| CheckpointError::Incompatible {
        path: dir.to_path_buf(),
        detail,
    };
    if !fits {
        return Err(bad(format!(
            "network `{}` on {} floats cannot take env `{env}`'s observations of shape {shape:?}",
            meta.network.kind, meta.obs_dim
        )));
    }
    let env_space = SpaceMeta::of(e.action_space());
    if meta.action_space != env_space {
        return Err(bad(format!(
            "field `action_space` is {:?} but env `{env}` acts in {env_space:?}",
            meta.action_space
        )));
    }
    Ok(())
}
