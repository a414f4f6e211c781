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
