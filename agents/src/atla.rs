//! ATLA-PPO (Zhang et al., ICLR 2021; huanzhang12/ATLA_robust_RL, mode `adv_ppo`, MLP): the
//! victim is trained alternately with a learned adversary, both by our PPO
//! ([`crate::ppo`], two [`Ppo`] learners sharing one set of envs).
//!
//! Each iteration is one victim update, then one adversary update, each on a fresh rollout
//! of `num_steps` steps of the same envs (so an iteration takes twice the victim's env steps;
//! `global_step` and `--steps` count the victim's, as the vanilla victims' do):
//!
//! - The adversary is a Gaussian policy from the victim's *normalised* observation `s` to
//!   `a ∈ ℝⁿ` (log-std 0 at init), with its own value net and Adam. The victim is shown
//!   `s̃ = s + ε·hardtanh(a)` (ε fixed, no schedule; hardtanh, not tanh, as the reference
//!   code does): in raw units, `ε·σ_norm` per element, the attacks' scaled ℓ∞ ball.
//! - Victim rollout: the adversary samples `a`, the victim acts on `s̃` and stores `s̃`
//!   (policy and value are trained on perturbed states; every step is attacked, the
//!   reference's `adv_adversary_ratio = 1`). The victim's normaliser keeps observing the
//!   clean observations; truncation bootstraps use the clean final observation.
//! - Adversary rollout: the victim samples its action on `s̃` and its normaliser is
//!   read-only; the adversary stores the clean `s`, its `a`, and the reward `−r`.
//!
//! PA-ATLA-PPO ([`crate::pa_atla`]) is this loop with a director for adversary (its action a
//! direction in the victim's action space, realised by an FGSM actor: [`AtlaConfig::director`])
//! and SA-PPO's regulariser in the victim's loss ([`AtlaConfig::sa`]).
//!
//! Divergences from the reference, all deliberate:
//! - Both players are our PPO (CleanRL's continuous preset: one Adam over policy and value,
//!   gradient clip 0.5); the reference has separate policy and value learning rates. The
//!   adversary uses the reference's policy learning rate (`adv_ppo_lr_adam`) for both, and
//!   the victim the vanilla victims' (3e-4: SA-PPO, ATLA-PPO and PPO victims differ by the
//!   defence only) with ATLA's entropy bonus.
//! - The adversary's reward is `−r` scaled by its own running return std (the reference
//!   negates the victim's normalised reward).
//! - The budget is the caller's (`--steps`, in victim steps). The reference runs 2441
//!   iterations, 4,999,168 victim steps (≈ 10M env steps with both rollouts). The zoo's
//!   hopper victim gets that; its walker2d victim 1.5M, the vanilla one's budget (at 5M its
//!   training return peaked near 1.5–2M steps and then fell to a third).

use crate::checkpoint::{self, CheckpointMeta, SaveFile, ADVERSARY_FILE};
use crate::input_grad::HeadGrad;
use crate::net_policy::{ActKind, Net};
use crate::nets::{AcNet, Arch, Layout};
use crate::nn::{Dev, OptimKind};
use crate::ppo::{LearnerId, Ppo, PpoConfig, PpoState};
use crate::rollout::{EnvPool, RolloutEnv};
use crate::sappo::{SaConfig, SaState};
use crate::trainer::{stream_rng, Algo, EvalStats, IterLog, RngState, Trainer};
use crate::{AgentError, CheckpointError, NetPolicy};
use feint_envs::{Action, BoxSpace, Space, VecStep};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// ATLA-PPO's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AtlaConfig {
    /// The victim's PPO.
    pub victim: PpoConfig,
    /// The adversary's PPO (`norm_obs` off: its input is the victim's normalised
    /// observation already).
    pub adversary: PpoConfig,
    /// ε, the ℓ∞ radius of the perturbation on the normalised observation.
    pub eps: f64,
    /// PA-ATLA: the adversary is a director whose directions an FGSM actor realises
    /// ([`crate::pa_atla`]) instead of a perturbation (`None`: ATLA).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub director: Option<DirectorConfig>,
    /// PA-ATLA: SA-PPO's regulariser in the victim's loss ([`crate::sappo`]; `None`: plain
    /// PPO, as ATLA's victim).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sa: Option<SaConfig>,
}

/// The PA-AD actor of PA-ATLA (its FGSM step: see [`crate::pa_atla`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DirectorConfig {
    /// K: the FGSM step starts at `s + δ₀`, `δ₀ ~ U(−ε/K, ε/K)` (the reference's
    /// `attack_steps`, 10).
    pub noise_steps: usize,
}

impl Default for AtlaConfig {
    /// The Hopper config.
    fn default() -> Self {
        Self::for_env("hopper").expect("hopper has a config")
    }
}

impl AtlaConfig {
    /// The reference settings (`config_{env}_atla_ppo.json`) of env `env` or its base env:
    ///
    /// | | Hopper | Walker2d | HalfCheetah | Ant |
    /// |---|---|---|---|---|
    /// | victim entropy | 0.01 | 3e-4 | 3e-4 | 3e-4 |
    /// | adversary learning rate | 3e-3 | 1e-3 | 3e-3 | 3e-5 |
    /// | adversary entropy | 0 | 1e-5 | 1e-4 | 1e-5 |
    /// | ε (`robust_ppo_eps`) | 0.075 | 0.05 | 0.15 | 0.15 |
    ///
    /// The rest is our PPO preset (see the module docs).
    ///
    /// # Errors
    /// [`AgentError::Unsupported`] for any other env (no reference config).
    pub fn for_env(env: &str) -> Result<Self, AgentError> {
        let (victim_ent, adv_lr, adv_ent, eps) = match feint_envs::base_env(env) {
            "hopper" => (0.01, 3e-3, 0.0, 0.075),
            "walker2d" => (3e-4, 1e-3, 1e-5, 0.05),
            "halfcheetah" => (3e-4, 3e-3, 1e-4, 0.15),
            "ant" => (3e-4, 3e-5, 1e-5, 0.15),
            _ => {
                return Err(AgentError::Unsupported {
                    algo: Algo::AtlaPpo.to_string(),
                    env: env.into(),
                    reason: "the reference configs exist for hopper, walker2d, halfcheetah and \
                             ant only; build an `AtlaConfig` for other envs"
                        .into(),
                })
            }
        };
        Ok(Self {
            victim: PpoConfig {
                ent_coef: victim_ent,
                ..PpoConfig::default()
            },
            adversary: PpoConfig {
                learning_rate: adv_lr,
                ent_coef: adv_ent,
                norm_obs: false,
                ..PpoConfig::default()
            },
            eps,
            director: None,
            sa: None,
        })
    }

    /// The algorithm this config trains: PA-ATLA-PPO with a director, else ATLA-PPO.
    pub fn algo(&self) -> Algo {
        if self.director.is_some() {
            Algo::PaAtlaPpo
        } else {
            Algo::AtlaPpo
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<(), AgentError> {
        self.victim.validate()?;
        self.adversary.validate()?;
        let bad = |field, reason: String| Err(AgentError::Config { field, reason });
        if !(self.eps.is_finite() && self.eps >= 0.0) {
            return bad("eps", format!("is {}; must be finite and ≥ 0", self.eps));
        }
        if self.adversary.num_envs != self.victim.num_envs {
            return bad(
                "adversary.num_envs",
                format!(
                    "is {} but the victim's is {}: both players step the same envs",
                    self.adversary.num_envs, self.victim.num_envs
                ),
            );
        }
        if self.adversary.norm_obs {
            return bad(
                "adversary.norm_obs",
                "must be false: the adversary sees the victim's normalised observation".into(),
            );
        }
        if let Some(d) = &self.director {
            if d.noise_steps == 0 {
                return bad(
                    "director.noise_steps",
                    "is 0; must be ≥ 1 (the FGSM start is drawn from U(−ε/K, ε/K))".into(),
                );
            }
        }
        if let Some(sa) = &self.sa {
            sa.validate()?;
        }
        Ok(())
    }
}

/// What `train_state.json` holds for ATLA-PPO (victim weights in `weights.safetensors`, the
/// adversary's in [`ADVERSARY_FILE`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct AtlaState {
    config: AtlaConfig,
    victim: PpoState,
    adversary: PpoState,
    /// PA-ATLA: the actor's generator (its FGSM starts).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    actor_rng: Option<RngState>,
}

/// The victim's part of the ATLA-PPO run saved in `dir` (what fine-tuning it starts from).
pub(crate) fn victim_state(dir: &Path, meta: &CheckpointMeta) -> Result<PpoState, AgentError> {
    let st: AtlaState = checkpoint::read_state(dir, meta, |s: &AtlaState| s.victim.global_step())?;
    Ok(st.victim)
}

/// An ATLA-PPO (or PA-ATLA-PPO) run.
pub struct AtlaPpo {
    cfg: AtlaConfig,
    victim: Ppo,
    adversary: Ppo,
    /// The actor's generator (PA-ATLA; unused by ATLA).
    actor_rng: ChaCha8Rng,
}

/// `row[i] += ε·hardtanh(a[i])` over the observation floats `a` covers.
fn shift(row: &mut [f32], a: &[f32], eps: f32) {
    for (x, v) in row.iter_mut().zip(a) {
        *x += eps * v.clamp(-1.0, 1.0);
    }
}

/// The continuous action of a player with a box action space.
fn continuous(a: &Action) -> &[f32] {
    match a {
        Action::Continuous(v) => v,
        Action::Discrete(_) => unreachable!("ATLA's players act in boxes"),
    }
}

/// How the adversary's actions become the observations the victim acts on, in both phases.
enum Realise<'a> {
    /// ATLA: each action is the perturbation, `s̃ = s + ε·hardtanh(a)`.
    Shift { eps: f32 },
    /// PA-ATLA: each action is a direction in the victim's action space, realised by the FGSM
    /// actor on the victim's actor head as it is during this rollout.
    Director {
        /// Boxed: the head's weights would make every `Shift` as large.
        actor: Box<HeadGrad>,
        act_dim: usize,
        eps: f32,
        noise_steps: usize,
        rng: &'a mut ChaCha8Rng,
    },
}

impl<'a> Realise<'a> {
    /// The map of run `cfg` against the victim `victim` (its actor copied: it does not change
    /// during a rollout), drawing the actor's starts from `rng`.
    fn of(cfg: &AtlaConfig, victim: &Ppo, rng: &'a mut ChaCha8Rng) -> Self {
        let eps = cfg.eps as f32;
        match cfg.director {
            None => Realise::Shift { eps },
            Some(d) => Realise::Director {
                actor: Box::new(HeadGrad::actor_of(&victim.net)),
                act_dim: action_len(&victim.space),
                eps,
                noise_steps: d.noise_steps,
                rng,
            },
        }
    }

    /// Replaces the first `obs_dim` floats of each prepared row (`width` floats) with what
    /// the victim is shown for the adversary's action of that row.
    fn apply(&mut self, rows: &mut [f32], width: usize, obs_dim: usize, actions: &[Action]) {
        match self {
            Realise::Shift { eps } => {
                for (row, a) in rows.chunks_mut(width).zip(actions) {
                    shift(&mut row[..obs_dim], continuous(a), *eps);
                }
            }
            Realise::Director {
                actor,
                act_dim,
                eps,
                noise_steps,
                rng,
            } => {
                let dirs: Vec<f32> = actions
                    .iter()
                    .flat_map(|a| continuous(a).to_vec())
                    .collect();
                crate::pa_atla::realise_directions(
                    actor,
                    rows,
                    width,
                    obs_dim,
                    *act_dim,
                    &dirs,
                    *eps,
                    *noise_steps,
                    rng,
                );
            }
        }
    }
}

/// The length of a box action space (the victim's: ATLA's victims act in boxes).
fn action_len(space: &Space) -> usize {
    match space {
        Space::Box(b) => b.len(),
        Space::Discrete(_) => unreachable!("ATLA's victims act in boxes"),
    }
}

/// The victim's rollout: the envs as they are, with the adversary's perturbation of every
/// observation the victim acts on.
struct VictimPhase<'a> {
    pool: &'a mut EnvPool,
    adversary: &'a mut Ppo,
    realise: Realise<'a>,
}

impl RolloutEnv for VictimPhase<'_> {
    fn len(&self) -> usize {
        self.pool.len()
    }
    fn obs(&self) -> &[Vec<f32>] {
        &self.pool.obs
    }
    fn step(&mut self, actions: &[Action]) -> Result<Vec<VecStep>, AgentError> {
        self.pool.step(actions)
    }
    fn perturb(&mut self, rows: &mut [f32], width: usize) -> Result<(), AgentError> {
        let n = rows.len() / width;
        let d = self.adversary.obs_dim;
        let clean: Vec<f32> = rows.chunks(width).flat_map(|r| &r[..d]).copied().collect();
        let input = self.adversary.prepare(&clean, n);
        let acts = self.adversary.act_sampled(input, n);
        self.realise.apply(rows, width, d, &acts);
        Ok(())
    }
}

/// The adversary's rollout: its observation is the victim's normalised one, its action the
/// perturbation (or direction), and the env steps with the victim's (sampled) action on `s̃`.
struct AdversaryPhase<'a> {
    pool: &'a mut EnvPool,
    victim: &'a mut Ppo,
    realise: Realise<'a>,
    obs: Vec<Vec<f32>>,
}

impl<'a> AdversaryPhase<'a> {
    fn new(pool: &'a mut EnvPool, victim: &'a mut Ppo, realise: Realise<'a>) -> Self {
        let obs = pool
            .obs
            .iter()
            .map(|o| victim.obs_norm.normalize(o))
            .collect();
        Self {
            pool,
            victim,
            realise,
            obs,
        }
    }
}

impl RolloutEnv for AdversaryPhase<'_> {
    fn len(&self) -> usize {
        self.pool.len()
    }
    fn obs(&self) -> &[Vec<f32>] {
        &self.obs
    }
    fn step(&mut self, actions: &[Action]) -> Result<Vec<VecStep>, AgentError> {
        let n = self.pool.len();
        let mut rows = self.victim.prepare(&self.pool.obs.concat(), n);
        let width = rows.len() / n;
        self.realise
            .apply(&mut rows, width, self.victim.obs_dim, actions);
        let acts = self.victim.act_sampled(rows, n);
        let mut steps = self.pool.step(&acts)?;
        let norm = &self.victim.obs_norm;
        for s in &mut steps {
            s.obs = norm.normalize(&s.obs);
            if let Some(f) = &mut s.final_obs {
                *f = norm.normalize(f);
            }
        }
        self.obs = self.pool.obs.iter().map(|o| norm.normalize(o)).collect();
        Ok(steps)
    }
}

/// The curve key of an adversary metric (its losses beside the victim's).
fn adversary_metric(key: &str) -> Option<&'static str> {
    Some(match key {
        "charts/learning_rate" => "adversary/learning_rate",
        "losses/value_loss" => "adversary/value_loss",
        "losses/policy_loss" => "adversary/policy_loss",
        "losses/entropy" => "adversary/entropy",
        "losses/approx_kl" => "adversary/approx_kl",
        "losses/clipfrac" => "adversary/clipfrac",
        "losses/explained_variance" => "adversary/explained_variance",
        "losses/grad_norm" => "adversary/grad_norm",
        _ => return None,
    })
}

impl AtlaPpo {
    /// A fresh run of `total_steps` victim env steps on env `env_id`.
    ///
    /// # Errors
    /// A bad config, an unknown env, or an env without continuous actions on vectors.
    pub fn new(
        env_id: &str,
        cfg: AtlaConfig,
        seed: u64,
        total_steps: u64,
    ) -> Result<Self, AgentError> {
        cfg.validate()?;
        let algo = cfg.algo();
        let adam = |c: &PpoConfig| OptimKind::Adam { eps: c.adam_eps };
        let mut victim = Ppo::new_as(
            algo,
            adam(&cfg.victim),
            env_id,
            cfg.victim.clone(),
            seed,
            total_steps,
            false,
        )?;
        if !matches!(victim.kind, ActKind::Gaussian(_)) || victim.net.arch() != Arch::Mlp {
            return Err(AgentError::Unsupported {
                algo: algo.to_string(),
                env: env_id.into(),
                reason: "ATLA's adversary perturbs vector observations of a Gaussian policy \
                         (continuous actions)"
                    .into(),
            });
        }
        if let Some(sa) = &cfg.sa {
            // Its SGLD draws come from the run's own "sa-sgld" stream, as SA-PPO's.
            let term = SaState::new(sa.clone(), stream_rng(seed, "sa-sgld"));
            victim = victim.with_regulariser(Box::new(term)).renamed(algo);
        }
        let d = victim.obs_dim;
        let first: Vec<Vec<f32>> = victim
            .pool
            .obs
            .iter()
            .map(|o| victim.obs_norm.normalize(o))
            .collect();
        // ATLA's adversary outputs a perturbation of the observation, PA-ATLA's director a
        // direction in the victim's action space.
        let (name, m) = match cfg.director {
            None => ("atla-adversary", d),
            Some(_) => ("pa-atla-director", action_len(&victim.space)),
        };
        let id = LearnerId {
            algo: Algo::Ppo,
            env_id: &format!("{name}:{env_id}"),
            seed: feint_envs::derive_seed(seed, name, 0),
            total_steps,
            flip_reward: true,
        };
        let space = Space::Box(BoxSpace::uniform(-1.0, 1.0, &[m]));
        let adversary = Ppo::learner(
            id,
            adam(&cfg.adversary),
            &space,
            &[d],
            &first,
            cfg.adversary.clone(),
        )?;
        Ok(Self {
            cfg,
            victim,
            adversary,
            actor_rng: stream_rng(seed, "pa-atla-actor"),
        })
    }

    /// Resumes the run saved in checkpoint `dir`.
    ///
    /// # Errors
    /// A missing or corrupt checkpoint file, naming it, or an env error during replay.
    pub fn resume(dir: &Path) -> Result<Self, AgentError> {
        let (meta, policy) = checkpoint::load(dir)?;
        if !matches!(meta.algo, Algo::AtlaPpo | Algo::PaAtlaPpo) {
            return Err(CheckpointError::WrongAlgo {
                path: dir.to_path_buf(),
                expected: "atla-ppo or pa-atla-ppo".into(),
                found: meta.algo.to_string(),
            }
            .into());
        }
        // Before anything acts on them: a hand-edited meta.json could name a discrete action
        // space or a pixel network, which ATLA's players (boxes, vectors) cannot take.
        let net = match policy.net {
            Net::ActorCritic(n) if n.arch() == Arch::Mlp && matches!(policy.space, Space::Box(_)) => n,
            _ => {
                return Err(CheckpointError::Incompatible {
                    path: dir.to_path_buf(),
                    detail: format!(
                        "meta.json: {} needs an MLP actor-critic acting in a box; this checkpoint has                          network `{}` and action space {:?} (restore the run's own meta.json)",
                        meta.algo, meta.network.kind, meta.action_space
                    ),
                }
                .into())
            }
        };
        let mut st: AtlaState =
            checkpoint::read_state(dir, &meta, |s: &AtlaState| s.victim.global_step())?;
        let (path, _) = checkpoint::read_verified(dir, &meta, ADVERSARY_FILE)?;
        let dev = Dev::default();
        // The adversary acts on the victim's observation and outputs a perturbation of it, or
        // (PA-ATLA) a direction in its action space.
        let d = meta.obs_dim;
        let m = match st.config.director {
            None => d,
            Some(_) => action_len(&policy.space),
        };
        let layout = Layout::new(Arch::Mlp, d, m, &st.adversary.config().network);
        let mut adv = AcNet::new(
            &layout,
            &dev,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(0),
        );
        adv.load(&path)
            .map_err(|detail| CheckpointError::Corrupt { path, detail })?;
        let pool = st.victim.restore_pool()?;
        let sa = st.victim.sa.take();
        let mut victim = Ppo::from_state(meta.algo, st.victim, net, policy.dev, pool);
        match (sa, &st.config.sa) {
            (Some(saved), Some(_)) => {
                let term = SaState::restore(saved, &dir.join(checkpoint::STATE_FILE), "victim.sa")?;
                victim = victim.with_regulariser(Box::new(term)).renamed(meta.algo);
            }
            (None, None) => {}
            (saved, config) => {
                let set = |yes: bool| if yes { "set" } else { "absent" };
                return Err(CheckpointError::Corrupt {
                    path: dir.join(checkpoint::STATE_FILE),
                    detail: format!(
                        "field `victim.sa` is {} but `config.sa` is {}: one run's state and \
                         another's config",
                        set(saved.is_some()),
                        set(config.is_some()),
                    ),
                }
                .into());
            }
        }
        let actor_rng = match &st.actor_rng {
            Some(r) => r.rng(),
            None => stream_rng(meta.seed, "pa-atla-actor"),
        };
        Ok(Self {
            cfg: st.config,
            victim,
            adversary: Ppo::from_state(Algo::Ppo, st.adversary, adv, dev, EnvPool::default()),
            actor_rng,
        })
    }

    /// The adversary's current policy (input: the victim's normalised observation; output:
    /// the pre-hardtanh perturbation direction).
    pub fn adversary(&self) -> NetPolicy {
        self.adversary.policy()
    }

    /// One victim update, then one adversary update.
    fn alternate(&mut self, pool: &mut EnvPool) -> Result<IterLog, AgentError> {
        let realise = Realise::of(&self.cfg, &self.victim, &mut self.actor_rng);
        let mut log = self.victim.iterate_on(&mut VictimPhase {
            pool: &mut *pool,
            adversary: &mut self.adversary,
            realise,
        })?;
        let realise = Realise::of(&self.cfg, &self.victim, &mut self.actor_rng);
        let mut phase = AdversaryPhase::new(pool, &mut self.victim, realise);
        let adv = self.adversary.iterate_on(&mut phase)?;
        for (k, v) in adv.metrics {
            if let Some(name) = adversary_metric(k) {
                log.metrics.push((name, v));
            }
        }
        if !adv.episodes.is_empty() {
            let m = adv.episodes.iter().map(|e| e.1).sum::<f64>() / adv.episodes.len() as f64;
            log.metrics.push(("adversary/victim_episodic_return", m));
        }
        Ok(log)
    }
}

impl Trainer for AtlaPpo {
    fn global_step(&self) -> u64 {
        self.victim.global_step()
    }
    fn total_steps(&self) -> u64 {
        self.victim.total_steps()
    }

    fn iterate(&mut self) -> Result<IterLog, AgentError> {
        let mut pool = std::mem::take(&mut self.victim.pool);
        let log = self.alternate(&mut pool);
        self.victim.pool = pool;
        log
    }

    fn policy(&self) -> NetPolicy {
        self.victim.policy()
    }

    fn save(&self, dir: &Path, eval: Option<EvalStats>) -> Result<(), AgentError> {
        let mut meta = self.victim.meta(eval);
        meta.config = serde_json::to_value(&self.cfg).expect("config serialises");
        let victim = Net::ActorCritic(self.victim.net.clone());
        let adversary = Net::ActorCritic(self.adversary.net.clone());
        let state = AtlaState {
            config: self.cfg.clone(),
            victim: self.victim.state(),
            adversary: self.adversary.state(),
            actor_rng: self.cfg.director.map(|_| RngState::of(&self.actor_rng)),
        };
        let files = vec![
            SaveFile::net(checkpoint::WEIGHTS_FILE, &victim),
            SaveFile::net(ADVERSARY_FILE, &adversary),
            SaveFile::json(checkpoint::STATE_FILE, &state),
        ];
        Ok(checkpoint::save(dir, &meta, files)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{flat_params, MIN_WIDTH};

    fn small() -> AtlaConfig {
        let ppo = PpoConfig {
            num_steps: 128,
            num_minibatches: 4,
            update_epochs: 2,
            ..PpoConfig::default()
        };
        AtlaConfig {
            victim: ppo.clone(),
            adversary: PpoConfig {
                learning_rate: 3e-3,
                norm_obs: false,
                ..ppo
            },
            eps: 0.2,
            director: None,
            sa: None,
        }
    }

    /// [`small`] as PA-ATLA: a director (K = 10) and the SA regulariser (2 SGLD steps, the
    /// ramp over the first half of the run, so that it is on from the second iteration).
    fn small_pa() -> AtlaConfig {
        AtlaConfig {
            director: Some(DirectorConfig { noise_steps: 10 }),
            sa: Some(SaConfig {
                kappa: 0.3,
                eps: 0.2,
                pgd_steps: 2,
                ramp_frac: 0.5,
                ..SaConfig::default()
            }),
            ..small()
        }
    }

    fn weights(p: &Ppo) -> Vec<f32> {
        match &p.net {
            AcNet::Mlp(n) => flat_params(n),
            AcNet::Pixel(n) => flat_params(n),
        }
    }

    /// One alternation updates both players (victim steps counted once, the adversary's
    /// rollout on top), and logs the adversary's losses beside the victim's; for ATLA and
    /// for PA-ATLA, whose director outputs one float per victim action dimension and whose
    /// victim logs SA-PPO's regulariser (positive once its ε ramp has started).
    #[test]
    fn an_alternation_step_updates_both_players() {
        for (cfg, algo, adv_out) in [
            (small(), Algo::AtlaPpo, 3),
            (small_pa(), Algo::PaAtlaPpo, 1),
        ] {
            alternation_updates_both_players(cfg, algo, adv_out);
        }
    }

    fn alternation_updates_both_players(cfg: AtlaConfig, algo: Algo, adv_out: usize) {
        let pa = cfg.director.is_some();
        let mut atla = AtlaPpo::new("pendulum", cfg, 3, 10 * 128).unwrap();
        assert_eq!(atla.victim.algo(), algo);
        assert_eq!(action_len(&atla.adversary.space), adv_out);
        let (v0, a0) = (weights(&atla.victim), weights(&atla.adversary));
        let log = atla.iterate().unwrap();
        let (v1, a1) = (weights(&atla.victim), weights(&atla.adversary));
        assert_ne!(v1, v0, "victim not updated");
        assert_ne!(a1, a0, "adversary not updated");
        assert_eq!((log.global_step, atla.adversary.global_step()), (128, 128));
        for key in [
            "losses/value_loss",
            "adversary/value_loss",
            "adversary/grad_norm",
        ] {
            assert!(log.metrics.iter().any(|(k, _)| *k == key), "{key} missing");
        }
        // Pendulum's episodes last 200 steps: the adversary's rollout finished none yet, the
        // next one does (its returns are the victim's under attack).
        let log = atla.iterate().unwrap();
        assert!(log
            .metrics
            .iter()
            .any(|(k, v)| *k == "adversary/victim_episodic_return" && *v < 0.0));
        let sa = log
            .metrics
            .iter()
            .find(|(k, _)| *k == "losses/sa_regulariser");
        if pa {
            assert!(
                sa.is_some_and(|(_, v)| *v > 0.0),
                "PA-ATLA's victim: {sa:?}"
            );
        } else {
            assert!(sa.is_none(), "ATLA's victim has no regulariser");
        }
    }

    /// The victim sees `s + ε·hardtanh(a)`: every observation float moves by at most ε (and
    /// some by ε exactly, where |a| ≥ 1), the padding never.
    #[test]
    fn the_victim_sees_observations_within_eps() {
        let mut atla = AtlaPpo::new("pendulum", small(), 4, 10 * 128).unwrap();
        let mut pool = std::mem::take(&mut atla.victim.pool);
        let n = pool.len();
        let clean = atla.victim.prepare(&pool.obs.concat(), n);
        let d = atla.victim.obs_dim;
        let mut max = 0.0f32;
        for _ in 0..50 {
            let mut rows = clean.clone();
            let mut phase = VictimPhase {
                pool: &mut pool,
                adversary: &mut atla.adversary,
                realise: Realise::Shift { eps: 0.2 },
            };
            phase.perturb(&mut rows, MIN_WIDTH).unwrap();
            for (k, (x, c)) in rows.iter().zip(&clean).enumerate() {
                let moved = (x - c).abs();
                if k % MIN_WIDTH < d {
                    assert!(moved <= 0.2 * (1.0 + 1e-6), "moved {moved}");
                    max = max.max(moved);
                } else {
                    assert_eq!(moved, 0.0, "padding moved");
                }
            }
        }
        assert!(
            (max - 0.2).abs() < 1e-6,
            "the fresh adversary (std 1) saturates: {max}"
        );
    }

    /// A checkpoint whose meta.json claims PA-ATLA for a policy acting in a discrete space
    /// (a cart-pole PPO run, given a PA-ATLA run's state and adversary, unverified) is
    /// refused with an error naming the mismatch, not a panic on its action space.
    #[test]
    fn resume_refuses_a_discrete_checkpoint_relabelled_atla() {
        let tmp = |name: &str| {
            let d = std::env::temp_dir().join(format!("feint-{name}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&d);
            d
        };
        let (pa_dir, dir) = (tmp("pa-atla-donor"), tmp("atla-discrete"));
        let mut pa = AtlaPpo::new("pendulum", small_pa(), 1, 4 * 128).unwrap();
        pa.iterate().unwrap();
        pa.save(&pa_dir, None).unwrap();
        let ppo = Ppo::new("cartpole", PpoConfig::discrete(), 1, 256, false).unwrap();
        ppo.save(&dir, None).unwrap();
        for f in [checkpoint::STATE_FILE, ADVERSARY_FILE] {
            std::fs::copy(pa_dir.join(f), dir.join(f)).unwrap();
        }
        let meta_path = dir.join(checkpoint::META_FILE);
        let mut meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&meta_path).unwrap()).unwrap();
        meta["algo"] = "pa-atla-ppo".into();
        meta["steps"] = 128.into();
        let files = meta["files"]
            .as_object_mut()
            .expect("meta.json lists its files");
        files.remove(checkpoint::STATE_FILE);
        files.remove(ADVERSARY_FILE);
        std::fs::write(&meta_path, meta.to_string()).unwrap();
        let err = AtlaPpo::resume(&dir)
            .err()
            .expect("a discrete checkpoint resumed as PA-ATLA");
        let msg = err.to_string();
        assert!(
            msg.contains("acting in a box") && msg.contains("Discrete"),
            "{msg}"
        );
        for d in [pa_dir, dir] {
            let _ = std::fs::remove_dir_all(d);
        }
    }

    /// A run saved after 2 iterations and resumed for 2 more ends where 4 uninterrupted
    /// iterations do: both players' weights and states (PA-ATLA's: with the regulariser's and
    /// the actor's generators), bit for bit.
    #[test]
    fn a_resumed_atla_run_equals_an_uninterrupted_one() {
        resumed_run_equals_an_uninterrupted_one(small(), "atla");
        resumed_run_equals_an_uninterrupted_one(small_pa(), "pa-atla");
    }

    fn resumed_run_equals_an_uninterrupted_one(cfg: AtlaConfig, name: &str) {
        let total = 8 * 128;
        let mut full = AtlaPpo::new("pendulum", cfg.clone(), 6, total).unwrap();
        for _ in 0..4 {
            full.iterate().unwrap();
        }
        let dir = std::env::temp_dir().join(format!("feint-{name}-resume-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut first = AtlaPpo::new("pendulum", cfg, 6, total).unwrap();
        for _ in 0..2 {
            first.iterate().unwrap();
        }
        first.save(&dir, None).unwrap();
        drop(first);
        let mut second = crate::run::resume_trainer(&dir).unwrap();
        for _ in 0..2 {
            second.iterate().unwrap();
        }
        second.save(&dir, None).unwrap();
        let resumed = AtlaPpo::resume(&dir).unwrap();
        for (r, f) in [
            (&resumed.victim, &full.victim),
            (&resumed.adversary, &full.adversary),
        ] {
            assert_eq!(weights(r), weights(f));
            assert_eq!(
                serde_json::to_string(&r.state()).unwrap(),
                serde_json::to_string(&f.state()).unwrap()
            );
        }
        assert!(
            resumed.actor_rng == full.actor_rng,
            "{name}: actor generator"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
