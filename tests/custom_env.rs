//! Issue 27: an env defined outside feint's crates — `examples/custom_env.rs`, compiled here as
//! a module so the test runs the example's own code — registers (through `check_env`), builds
//! through `make`, trains PPO and is attacked by random noise, stochastic MAD and two-stage; its
//! checkpoint saves and loads, and it runs as an experiment-runner cell.

#[allow(dead_code)] // The example's `main`, which this test does not call.
#[path = "../examples/custom_env.rs"]
mod example;

use feint::envs::{env_ids, make, register, Env, EnvError};

/// Registers `reach` once: the tests share one process, and so one registry.
fn register_once() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| example::register_reach().unwrap());
}

#[test]
fn a_registered_env_trains_and_is_attacked_like_a_built_in_one() {
    register_once();
    assert!(env_ids().contains(&"reach"));
    let e = register("reach", || Box::new(example::Reach::new())).unwrap_err();
    assert!(matches!(e, EnvError::DuplicateEnv { .. }), "{e}");
    let mut env = make("reach").unwrap();
    assert_eq!(env.observation_space().len(), 6);
    // As `make` builds it (behind the order checks), as `tests/envs.rs` checks every id.
    feint::envs::check_env(env.as_mut(), 7, 300).unwrap();

    // One PPO iteration per policy (2048 steps) and 4 episodes: seconds, not the example's
    // minute, so the numbers only have to be sane: 60 steps of −(distance ≤ 4√2 + 0.02).
    let rows = example::run(2048, 4).unwrap();
    let labels: Vec<&str> = rows.iter().map(|r| r.attack.as_str()).collect();
    assert_eq!(
        labels,
        ["none", "random", "stochastic-mad/pgd10", "two-stage/pgd10"]
    );
    for r in &rows {
        assert!(
            r.mean < 0.0 && r.mean > -60.0 * (4.0 * 2f64.sqrt() + 0.02),
            "{}: {}",
            r.attack,
            r.mean
        );
        assert!(r.std.is_finite() && r.std >= 0.0, "{}: {}", r.attack, r.std);
    }
}

#[test]
fn a_registered_env_checkpoints_and_runs_as_an_experiment_cell() {
    use feint::agents::{checkpoint, run::make_trainer, Algo};
    use feint::attacks::{AttackName, AttackSpec};
    use feint::experiments::cells::{CheckpointRef, EvalCell};
    use feint::experiments::runner::Cell;

    register_once();
    let dir = std::env::temp_dir().join(format!("feint-custom-env-{}", std::process::id()));
    let mut trainer = make_trainer(Algo::Ppo, "reach", 2048, 3, false).unwrap();
    trainer.iterate().unwrap();
    trainer.save(&dir, None).unwrap();
    let policy = checkpoint::load_policy(&dir, "reach", Algo::Ppo).unwrap();
    assert_eq!(policy.name(), "ppo:reach");
    let cell = EvalCell {
        env: "reach".into(),
        victim: CheckpointRef::of(&dir, Algo::Ppo).unwrap(),
        deceptive: None,
        attack: Some(AttackSpec::new(AttackName::Random, 0.5)),
        episodes: 3,
        seed: 7,
        batch: 3,
        artifact: None,
    };
    let r = cell.compute().unwrap();
    assert_eq!(r.lengths, vec![60; 3]);
    assert_eq!(r.returns.len(), 3);
    assert!(
        r.mean < 0.0 && r.mean > -60.0 * (4.0 * 2f64.sqrt() + 0.02),
        "{}",
        r.mean
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `reach` seen through 94 extra observation floats (a deterministic distractor signal): an
/// env of 100 floats, wider than any built-in one.
struct WideReach {
    inner: Box<dyn Env>,
    space: feint::envs::BoxSpace,
    t: u64,
}

/// Observation floats of `reach-wide`.
const WIDE: usize = 100;

impl WideReach {
    fn new() -> Self {
        let inner = make("reach").unwrap();
        let b = inner.observation_space();
        let (mut low, mut high) = (b.low.clone(), b.high.clone());
        low.resize(WIDE, -1.0);
        high.resize(WIDE, 1.0);
        Self {
            inner,
            space: feint::envs::BoxSpace::new(low, high),
            t: 0,
        }
    }

    fn widen(&self, mut obs: Vec<f32>) -> Vec<f32> {
        let t = self.t as usize;
        obs.extend((obs.len()..WIDE).map(|k| ((t * 31 + k * 17) % 13) as f32 / 6.5 - 1.0));
        obs
    }
}

impl Env for WideReach {
    fn id(&self) -> &str {
        "reach-wide"
    }
    fn observation_space(&self) -> &feint::envs::BoxSpace {
        &self.space
    }
    fn action_space(&self) -> &feint::envs::Space {
        self.inner.action_space()
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.t = 0;
        let obs = self.inner.reset(seed);
        self.widen(obs)
    }
    fn step(&mut self, action: &feint::envs::Action) -> Result<feint::envs::Step, EnvError> {
        let mut s = self.inner.step(action)?;
        self.t += 1;
        s.obs = self.widen(s.obs);
        Ok(s)
    }
    fn render(&self) -> feint::envs::RgbFrame {
        self.inner.render()
    }
}

/// Issue 27: an env of 100 observation floats trains a 256-256 ReLU PPO (sizes chosen at run
/// time), its checkpoint records and restores the network, and it is attacked (the attacked
/// return is no higher than the clean one for two-stage toward a deceptive policy).
#[test]
fn a_100_float_env_trains_a_256_256_network_and_is_attacked() {
    use feint::agents::nn::{Activation, MlpSpec};
    use feint::agents::{checkpoint, run::make_trainer_with, Algo, Policy};
    use feint::attacks::{build, evaluate_env, AttackName, AttackSpec, NoAttack};

    register_once();
    static WIDE_ONCE: std::sync::Once = std::sync::Once::new();
    WIDE_ONCE.call_once(|| register("reach-wide", || Box::new(WideReach::new())).unwrap());
    let spec = MlpSpec {
        hidden: vec![256, 256],
        activation: Activation::Relu,
    };
    let train = |seed, flip| {
        let mut t = make_trainer_with(Algo::Ppo, "reach-wide", 2048, seed, flip, &spec).unwrap();
        t.iterate().unwrap();
        t
    };
    let victim_run = train(3, false);
    let dir = std::env::temp_dir().join(format!("feint-wide-env-{}", std::process::id()));
    victim_run.save(&dir, None).unwrap();
    let meta = checkpoint::read_meta(&dir).unwrap();
    assert_eq!(
        (meta.obs_dim, meta.network.input, meta.network.output),
        (WIDE, WIDE, 32)
    );
    assert_eq!(
        (
            meta.network.hidden.clone(),
            meta.network.activation.as_str()
        ),
        (vec![256, 256], "relu")
    );
    let victim = checkpoint::load_policy(&dir, "reach-wide", Algo::Ppo).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    // The loaded network is the trained one, bit for bit.
    let obs = WideReach::new().reset(5);
    let (a, b) = (
        victim.forward(&obs, 1),
        victim_run.policy().forward(&obs, 1),
    );
    assert_eq!(format!("{:?}", a.dist), format!("{:?}", b.dist));

    let clean = evaluate_env("reach-wide", 4, victim.as_ref(), &mut NoAttack::new(), 4, 7)
        .unwrap()
        .mean_return();
    let deceptive: Box<dyn Policy> = Box::new(train(4, true).policy());
    let spec = AttackSpec::new(AttackName::TwoStage, 0.5);
    let mut adversary = build(&spec, victim.as_ref(), Some(deceptive)).unwrap();
    let attacked = evaluate_env("reach-wide", 4, victim.as_ref(), adversary.as_mut(), 4, 7)
        .unwrap()
        .mean_return();
    assert!(clean.is_finite() && attacked.is_finite());
    assert!(
        attacked <= clean + 1.0,
        "attacked {attacked} vs clean {clean}"
    );
}
