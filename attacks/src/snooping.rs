//! `snooping` (Inkawhich et al. 2020; H1, untargeted, black-box): behaviour-clone the victim
//! from its clean rollouts ([`feint_agents::imitation`]), attack the clone with MAD —
//! Gaussian clones: stochastic MAD (the σ-scaled mean distance); categorical clones:
//! deterministic MAD against the clone's greedy action, as Inkawhich et al. — and show the
//! victim the clone's adversarial observation (transfer). The victim is only queried for
//! rollouts while fitting; `perturb` never calls it. A batch of observations (parallel
//! episodes) is attacked in one call per optimiser step.

use crate::gradient_attack::checked_forward;
use crate::{
    optimize_batch, Adversary, AttackError, AttackRng, Objective, Optimizer, Perturbation, Search,
    ThreatModel,
};
use feint_agents::imitation::{self, ImitationConfig, ImitationReport};
use feint_agents::{DistBatch, NetPolicy, Policy};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The Snooping attack's config: the clone's training and the optimiser on the clone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SnoopingConfig {
    /// Behaviour cloning (see [`ImitationConfig`]).
    pub imitation: ImitationConfig,
    /// The optimiser of stochastic MAD on the clone. PGD by default: its random start matters
    /// because the MAD loss has zero gradient at the clean observation.
    pub optimizer: Optimizer,
}

impl Default for SnoopingConfig {
    fn default() -> Self {
        Self {
            imitation: ImitationConfig::default(),
            optimizer: Optimizer::Pgd { steps: 10 },
        }
    }
}

/// The Snooping adversary: a behaviour clone of the victim and the optimiser that attacks it.
pub struct Snooping {
    proxy: NetPolicy,
    report: ImitationReport,
    threat: ThreatModel,
    optimizer: Optimizer,
    rng: ChaCha8Rng,
}

impl Snooping {
    /// Clones `victim` on env `env_id` (`progress`: a bar) and returns the attack in `threat`.
    /// Deterministic given `seed`.
    ///
    /// # Errors
    /// [`AttackError::Unsupported`] carrying the cloning error (bad config field, unknown
    /// env, a victim wider than the networks take).
    pub fn fit(
        env_id: &str,
        victim: &dyn Policy,
        threat: ThreatModel,
        cfg: &SnoopingConfig,
        seed: u64,
        progress: bool,
    ) -> Result<Self, AttackError> {
        let (proxy, report) =
            imitation::behaviour_clone(env_id, victim, &cfg.imitation, seed, progress).map_err(
                |e| AttackError::Unsupported {
                    attack: "snooping".into(),
                    detail: e.to_string(),
                },
            )?;
        Ok(Self::from_clone(proxy, report, threat, cfg.optimizer))
    }

    /// The attack with an already fitted clone (loaded from a saved artifact,
    /// [`crate::TrainedAttack::load`]).
    pub fn from_clone(
        proxy: NetPolicy,
        report: ImitationReport,
        threat: ThreatModel,
        optimizer: Optimizer,
    ) -> Self {
        Self {
            proxy,
            report,
            threat,
            optimizer,
            rng: ChaCha8Rng::seed_from_u64(0),
        }
    }

    /// The same attack in another threat model (the clone does not depend on it), e.g. for a
    /// sweep over ε.
    pub fn set_threat(&mut self, threat: ThreatModel) {
        self.threat = threat;
    }

    /// The behaviour clone the attack optimises against.
    pub fn proxy(&self) -> &NetPolicy {
        &self.proxy
    }

    /// How well the clone agrees with the victim on held-out states.
    pub fn report(&self) -> &ImitationReport {
        &self.report
    }
}

impl Adversary for Snooping {
    fn name(&self) -> &str {
        "snooping"
    }
    fn threat_model(&self) -> &ThreatModel {
        &self.threat
    }
    fn reset(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }
    fn perturb(&mut self, obs: &[f32], victim: &dyn Policy) -> Result<Perturbation, AttackError> {
        crate::adversary::perturb_as_one_row(self, |a| &mut a.rng, obs, victim)
    }
    fn perturb_batch(
        &mut self,
        obs: &[f32],
        rngs: &mut [AttackRng],
        victim: &dyn Policy,
    ) -> Result<Vec<Perturbation>, AttackError> {
        if victim.obs_dim() != self.proxy.obs_dim() {
            return Err(AttackError::Unsupported {
                attack: "snooping".into(),
                detail: format!(
                    "the clone takes {}-float observations but victim `{}` has {}; fit it on \
                     this victim",
                    self.proxy.obs_dim(),
                    victim.name(),
                    victim.obs_dim()
                ),
            });
        }
        if rngs.is_empty() {
            return Ok(Vec::new());
        }
        let clean_out = checked_forward(&self.proxy, obs, rngs.len())?;
        let objective = match &clean_out.dist {
            // Inkawhich et al. attack the clone's greedy action; KL-MAD on a soft categorical
            // clone can "succeed" by making the same action more certain (measured on the
            // CartPole test: returns stayed at 500).
            d @ DistBatch::Categorical { .. } => {
                Objective::AwayFromAction((0..rngs.len()).map(|i| d.mode(i).index()).collect())
            }
            d @ DistBatch::Gaussian { .. } => Objective::AwayFromDist(d.clone()),
        };
        let out = optimize_batch(
            &self.proxy,
            obs,
            &clean_out,
            &self.threat,
            &objective,
            Search::from(self.optimizer),
            rngs,
        )?;
        Ok(out.into_iter().map(Perturbation::from).collect())
    }
}
