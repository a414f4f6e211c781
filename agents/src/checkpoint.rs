//! Checkpoints: a directory with `weights.safetensors` (the network) and `meta.json`
//! ([`CheckpointMeta`]: algo, env, network shape, normaliser stats, seed, steps, evaluation
//! return mean ± std, crate version), plus `train_state.json` (and DQN's extra files) to
//! resume training from.
//!
//! [`load_policy`] checks the env and algo asked for against the metadata and reports any
//! mismatch, missing file or truncated file as a [`CheckpointError`] naming it.

use crate::net_policy::{ActKind, Net, NetPolicy};
use crate::nets::{AcNet, Arch, QFn};
use crate::nn::{Dev, ACT_MAX};
use crate::normalize::ObsNormalizer;
use crate::trainer::{Algo, EvalStats};
use crate::{CheckpointError, Policy};
use feint_envs::{BoxSpace, Space};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The metadata file's format version.
pub const FORMAT: u32 = 1;
/// File names inside a checkpoint directory.
pub const META_FILE: &str = "meta.json";
/// The network weights.
pub const WEIGHTS_FILE: &str = "weights.safetensors";
/// The trainer state `--resume` reads.
pub const STATE_FILE: &str = "train_state.json";
/// Every file of a checkpoint that only `--resume` reads (a policy loads from meta and
/// weights alone): the trainer state, and DQN's target network and pixel replay rows.
pub const RESUME_FILES: [&str; 3] = [STATE_FILE, crate::dqn::TARGET_FILE, crate::dqn::REPLAY_FILE];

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

impl NetworkMeta {
    /// The network `algo` trains for observations of architecture `arch`.
    pub fn of(algo: Algo, arch: Arch) -> Self {
        let (kind, hidden, activation) = arch.describe(algo == Algo::Dqn);
        Self {
            kind,
            hidden,
            activation: activation.into(),
            input: arch.input_width(),
            output: ACT_MAX,
        }
    }

    /// Which architecture this describes, if this build has it.
    pub fn arch(&self, algo: Algo) -> Option<Arch> {
        [Arch::Mlp, Arch::Pixel]
            .into_iter()
            .find(|&a| Self::of(algo, a) == *self)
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
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `meta.json` and the weights of `net` into `dir` (created if missing).
pub(crate) fn write(dir: &Path, meta: &CheckpointMeta, net: &Net) -> Result<(), CheckpointError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let w = dir.join(WEIGHTS_FILE);
    let tmp = w.with_extension("tmp");
    let r = match net {
        Net::ActorCritic(n) => n.save(&tmp),
        Net::Q(n) => n.save(&tmp),
    };
    r.map_err(|detail| CheckpointError::Corrupt {
        path: w.clone(),
        detail,
    })?;
    std::fs::rename(&tmp, &w).map_err(io(&w))?;
    let m = dir.join(META_FILE);
    let text = serde_json::to_string_pretty(meta).expect("metadata serialises");
    write_atomic(&m, text.as_bytes()).map_err(io(&m))
}

/// Writes via a temporary file and a rename, so an interrupted write leaves the old file.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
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
    let Some(arch) = meta.network.arch(meta.algo) else {
        return Err(bad(format!(
            "network {:?} but this build has {:?} and {:?}",
            meta.network,
            NetworkMeta::of(meta.algo, Arch::Mlp),
            NetworkMeta::of(meta.algo, Arch::Pixel),
        )));
    };
    if arch == Arch::Pixel && meta.obs_dim != arch.input_width() {
        return Err(bad(format!(
            "a pixel network takes {} floats but obs_dim is {}",
            arch.input_width(),
            meta.obs_dim
        )));
    }
    Ok(meta)
}

/// Loads the policy in checkpoint `dir`, whatever its env and algo.
///
/// # Errors
/// A [`CheckpointError`] naming the missing, truncated or incompatible file.
pub fn load(dir: &Path) -> Result<(CheckpointMeta, NetPolicy), CheckpointError> {
    let meta = read_meta(dir)?;
    let dev = Dev::default();
    // Fresh nets of the right shape; their init is overwritten by the weights.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let w: PathBuf = dir.join(WEIGHTS_FILE);
    let corrupt = |detail: String| CheckpointError::Corrupt {
        path: w.clone(),
        detail,
    };
    if !w.exists() {
        return Err(CheckpointError::Io {
            path: w.clone(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no weights file"),
        });
    }
    let arch = meta
        .network
        .arch(meta.algo)
        .expect("read_meta checked the network");
    let net = if meta.algo == Algo::Dqn {
        let mut n = QFn::new(arch, &dev, &mut rng);
        n.load(&w).map_err(corrupt)?;
        Net::Q(n)
    } else {
        let mut n = AcNet::new(arch, &dev, &mut rng);
        n.load(&w).map_err(corrupt)?;
        Net::ActorCritic(n)
    };
    let space = meta.action_space.space();
    let mut norm = meta.obs_norm.clone();
    norm.frozen = true;
    let policy = NetPolicy {
        name: format!("{}:{}", meta.algo, meta.env),
        obs_dim: meta.obs_dim,
        kind: ActKind::of(&space),
        space,
        norm,
        net,
        dev,
    };
    Ok((meta, policy))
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
    // The network must take this env's observations (guards hand-edited metadata).
    if let Ok(e) = feint_envs::make(env) {
        let shape = &e.observation_space().shape;
        let fits = Arch::for_obs(shape).ok() == meta.network.arch(meta.algo)
            && e.observation_space().len() == meta.obs_dim;
        if !fits {
            return Err(CheckpointError::Incompatible {
                path: dir.to_path_buf(),
                detail: format!(
                    "network `{}` on {} floats cannot take env `{env}`'s observations of shape {shape:?}",
                    meta.network.kind, meta.obs_dim
                ),
            });
        }
    }
    Ok(Box::new(load(dir)?.1))
}
