//! The learned attacks as artifacts: [`TrainedAttack`] is what [`crate::build_trained`] trains
//! for `robust-sarsa`, `snooping`, `optimal`, `pa-ad` and `two-stage-reachable`, kept in a form
//! that can be saved into a directory and loaded back, so that a long training (2M steps of
//! PPO for "Optimal") happens once and every evaluation against the same victim reuses it.
//!
//! The files reuse the agents crate's formats: the PPO adversaries and the behaviour clone are
//! policy checkpoints ([`feint_agents::checkpoint::save_policy`]: `meta.json` +
//! `weights.safetensors`, the clone's agreement report in the metadata's `config`), the Sarsa
//! critic is [`feint_agents::sarsa::SarsaCritic::save`]'s `critic.json` + `critic.safetensors`.
//! Only what training produced is saved: the threat model and the per-step optimiser come from
//! the spec the attack is loaded with, as they do when it is trained in place, so a loaded
//! attack perturbs bit for bit as the freshly trained one (tested).
//!
//! What the artifact was trained against (the victim, ε, budget, seed) is the caller's to
//! record and check: attacks see the victim only through [`Policy`].

use crate::{
    ActionMap, Adversary, AttackError, AttackName, AttackSpec, LearnedAdversary, OptimalAttack,
    PaAdActor, PaAdAttack, ReachableAttack, ReachableTarget, RobustSarsa, RobustSarsaConfig,
    Snooping, SnoopingConfig, Squash, ThreatModel, Training,
};
use feint_agents::checkpoint;
use feint_agents::nets::Arch;
use feint_agents::sarsa::{SarsaCritic, CRITIC_META_FILE, CRITIC_WEIGHTS_FILE};
use feint_agents::CheckpointError;
use feint_agents::{imitation, Policy};
use feint_envs::Space;
use std::path::Path;
use std::sync::Arc;

/// A trained learned attack, one variant per learned kind.
pub enum TrainedAttack {
    /// A Robust Sarsa critic.
    RobustSarsa(RobustSarsa),
    /// A behaviour clone of the victim.
    Snooping(Snooping),
    /// The "Optimal" PPO adversary.
    Optimal(OptimalAttack),
    /// PA-AD's PPO director.
    PaAd(PaAdAttack),
    /// The reachable two-stage attack's PPO proposer.
    Reachable(ReachableAttack),
}

impl TrainedAttack {
    /// Trains the learned attack `spec` names against `victim` as `training` says (see
    /// [`crate::build_trained`]). Deterministic given `training.seed`.
    ///
    /// # Errors
    /// Any [`AttackSpec::validate`] error, [`AttackError::NeedsTraining`]'s opposite
    /// ([`AttackError::InvalidSpec`] on `attack`) for an attack that trains nothing, and
    /// [`AttackError::Unsupported`] carrying a training failure.
    pub fn train(
        spec: &AttackSpec,
        victim: &Arc<dyn Policy>,
        training: Training<'_>,
    ) -> Result<Self, AttackError> {
        spec.validate()?;
        let threat = spec.threat(victim.as_ref())?;
        let Training {
            env_id,
            seed,
            progress,
        } = training;
        let arch = Arch::of_env(env_id).map_err(|detail| AttackError::Unsupported {
            attack: spec.attack.to_string(),
            detail,
        })?;
        let ppo = PpoTraining {
            env_id,
            victim,
            threat: &threat,
            cfg: &spec.optimal_config(arch),
            seed,
            progress,
        };
        Ok(match spec.attack {
            AttackName::RobustSarsa => {
                let cfg = RobustSarsaConfig {
                    sarsa: spec.sarsa.clone().unwrap_or_default(),
                    optimizer: spec.optimizer(),
                };
                Self::RobustSarsa(RobustSarsa::train(
                    env_id,
                    victim.as_ref(),
                    threat,
                    &cfg,
                    seed,
                    progress,
                )?)
            }
            AttackName::Snooping => {
                let cfg = SnoopingConfig {
                    imitation: spec.imitation.clone().unwrap_or_default(),
                    optimizer: spec.optimizer(),
                };
                Self::Snooping(Snooping::fit(
                    env_id,
                    victim.as_ref(),
                    threat,
                    &cfg,
                    seed,
                    progress,
                )?)
            }
            AttackName::Optimal => Self::Optimal(ppo.train(Squash)?),
            AttackName::PaAd => Self::PaAd(ppo.train(PaAdActor {
                optimizer: spec.optimizer(),
            })?),
            AttackName::TwoStageReachable => Self::Reachable(ppo.train(ReachableTarget {
                optimizer: spec.optimizer(),
            })?),
            other => return Err(not_learned(other)),
        })
    }

    /// The attack's name.
    pub fn attack(&self) -> AttackName {
        match self {
            Self::RobustSarsa(_) => AttackName::RobustSarsa,
            Self::Snooping(_) => AttackName::Snooping,
            Self::Optimal(_) => AttackName::Optimal,
            Self::PaAd(_) => AttackName::PaAd,
            Self::Reachable(_) => AttackName::TwoStageReachable,
        }
    }

    /// The files [`TrainedAttack::save`] writes for `attack` (names inside the directory).
    pub fn files(attack: AttackName) -> &'static [&'static str] {
        match attack {
            AttackName::RobustSarsa => &[CRITIC_META_FILE, CRITIC_WEIGHTS_FILE],
            _ => &[checkpoint::META_FILE, checkpoint::WEIGHTS_FILE],
        }
    }

    /// Saves what training produced into `dir` (created if missing), each file written
    /// atomically; `env_id` and `seed` are the training's, recorded in a checkpoint's
    /// metadata.
    ///
    /// # Errors
    /// [`AttackError::Artifact`] naming the file that could not be written.
    pub fn save(&self, dir: &Path, env_id: &str, seed: u64) -> Result<(), AttackError> {
        let done = match self {
            Self::RobustSarsa(a) => a.critic().save(dir),
            Self::Snooping(a) => imitation::save_clone(dir, a.proxy(), a.report(), env_id, seed),
            Self::Optimal(a) => save_ppo(a, dir, env_id, seed),
            Self::PaAd(a) => save_ppo(a, dir, env_id, seed),
            Self::Reachable(a) => save_ppo(a, dir, env_id, seed),
        };
        done.map_err(|e| artifact_err(dir, &e))
    }

    /// Loads the attack `spec` names from `dir` (written by [`TrainedAttack::save`]) against
    /// `victim`: the trained part from the files, the threat model and optimiser from `spec`.
    ///
    /// # Errors
    /// Any [`AttackSpec::validate`] error; [`AttackError::Artifact`] naming the directory for
    /// a missing or corrupt file, or a network that does not fit `victim` or the attack.
    pub fn load(dir: &Path, spec: &AttackSpec, victim: &dyn Policy) -> Result<Self, AttackError> {
        spec.validate()?;
        let threat = spec.threat(victim)?;
        let err = |e: CheckpointError| artifact_err(dir, &e);
        let loaded = match spec.attack {
            AttackName::RobustSarsa => {
                let critic = SarsaCritic::load(dir).map_err(err)?;
                Self::RobustSarsa(RobustSarsa::from_critic(critic, threat, spec.optimizer()))
            }
            AttackName::Snooping => {
                let (proxy, report) = imitation::load_clone(dir).map_err(err)?;
                check_fits(dir, &proxy, victim, victim.action_space())?;
                Self::Snooping(Snooping::from_clone(
                    proxy,
                    report,
                    threat,
                    spec.optimizer(),
                ))
            }
            AttackName::Optimal => Self::Optimal(load_ppo(dir, Squash, threat, victim)?),
            AttackName::PaAd => Self::PaAd(load_ppo(
                dir,
                PaAdActor {
                    optimizer: spec.optimizer(),
                },
                threat,
                victim,
            )?),
            AttackName::TwoStageReachable => Self::Reachable(load_ppo(
                dir,
                ReachableTarget {
                    optimizer: spec.optimizer(),
                },
                threat,
                victim,
            )?),
            other => return Err(not_learned(other)),
        };
        Ok(loaded)
    }

    /// The attack as an adversary.
    pub fn into_adversary(self) -> Box<dyn Adversary> {
        match self {
            Self::RobustSarsa(a) => Box::new(a),
            Self::Snooping(a) => Box::new(a),
            Self::Optimal(a) => Box::new(a),
            Self::PaAd(a) => Box::new(a),
            Self::Reachable(a) => Box::new(a),
        }
    }
}

/// How the PPO adversaries of one spec train (they differ only in their action map).
struct PpoTraining<'a> {
    env_id: &'a str,
    victim: &'a Arc<dyn Policy>,
    threat: &'a ThreatModel,
    cfg: &'a crate::OptimalConfig,
    seed: u64,
    progress: bool,
}

impl PpoTraining<'_> {
    fn train<M: ActionMap>(&self, map: M) -> Result<LearnedAdversary<M>, AttackError> {
        LearnedAdversary::train_with(
            map,
            self.env_id,
            self.victim.clone(),
            self.threat.clone(),
            self.cfg,
            self.seed,
            self.progress,
        )
    }
}

fn not_learned(attack: AttackName) -> AttackError {
    AttackError::InvalidSpec {
        attack: attack.to_string(),
        field: "attack",
        detail: "trains nothing, so there is no trained attack to build, save or load; use \
                 feint_attacks::build"
            .into(),
    }
}

fn artifact_err(dir: &Path, e: &dyn std::fmt::Display) -> AttackError {
    AttackError::Artifact {
        dir: dir.display().to_string(),
        detail: e.to_string(),
    }
}

/// The checkpoint env id of a PPO adversary's policy: its MDP's, as the trainer names it.
fn ppo_env<M: ActionMap>(map: &M, env_id: &str) -> String {
    format!("{}:{env_id}", map.attack())
}

fn save_ppo<M: ActionMap>(
    a: &LearnedAdversary<M>,
    dir: &Path,
    env_id: &str,
    seed: u64,
) -> Result<(), CheckpointError> {
    let env = ppo_env(a.map(), env_id);
    let config = PpoArtifactConfig {
        attack: a.map().attack(),
        total_steps: a.total_steps(),
    };
    checkpoint::save_policy(dir, a.policy(), &env, seed, a.total_steps(), &config)
}

/// What a PPO adversary's checkpoint records as its config.
#[derive(serde::Serialize)]
struct PpoArtifactConfig {
    attack: &'static str,
    total_steps: u64,
}

fn load_ppo<M: ActionMap>(
    dir: &Path,
    map: M,
    threat: ThreatModel,
    victim: &dyn Policy,
) -> Result<LearnedAdversary<M>, AttackError> {
    let (meta, policy) = checkpoint::load(dir).map_err(|e| artifact_err(dir, &e))?;
    let space = Space::Box(map.action_space(victim.obs_dim(), victim)?);
    check_fits(dir, &policy, victim, &space)?;
    Ok(LearnedAdversary::from_policy(
        policy, map, threat, meta.steps,
    ))
}

/// A loaded network must take the victim's observations and act in the attack's space.
fn check_fits(
    dir: &Path,
    policy: &dyn Policy,
    victim: &dyn Policy,
    space: &Space,
) -> Result<(), AttackError> {
    if policy.obs_dim() != victim.obs_dim() || policy.action_space() != space {
        return Err(artifact_err(
            dir,
            &format!(
                "its network takes {}-float observations and acts in {:?}, but this attack on \
                 victim `{}` needs {} floats and {space:?}; it was trained for another victim \
                 or attack: retrain it",
                policy.obs_dim(),
                policy.action_space(),
                victim.name(),
                victim.obs_dim()
            ),
        ));
    }
    Ok(())
}
