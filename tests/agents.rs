//! Cross-crate tests for agents: checkpoints round-trip and refuse the wrong env, algo or a
//! truncated file; an interrupted run resumed from its checkpoint ends where the uninterrupted
//! one does; `flip_reward` learns the opposite of the victim.

use feint_agents::checkpoint::{self, load_policy, META_FILE, WEIGHTS_FILE};
use feint_agents::run::{self, make_trainer, resume_trainer, TrainOptions};
use feint_agents::{Algo, CheckpointError, Policy};
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("feint-agents-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const PROBE: [f32; 8] = [0.01, -0.2, 0.03, 0.4, -0.05, 0.1, 0.02, -0.3];

#[test]
fn checkpoint_round_trips_and_rejects_wrong_env_algo_and_truncation() {
    let dir = tmp("roundtrip");
    let mut t = make_trainer(Algo::Ppo, "cartpole", 1024, 3, false).unwrap();
    t.iterate().unwrap();
    t.save(&dir, None).unwrap();
    let before = t.policy().forward(&PROBE, 2);
    let p = load_policy(&dir, "cartpole", Algo::Ppo).unwrap();
    assert_eq!(p.forward(&PROBE, 2), before, "bit-identical after reload");
    assert_eq!(p.name(), "ppo:cartpole");

    let e = load_policy(&dir, "pendulum", Algo::Ppo).err().unwrap();
    assert!(matches!(e, CheckpointError::WrongEnv { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("`cartpole`") && msg.contains("`pendulum`"),
        "{msg}"
    );
    let e = load_policy(&dir, "cartpole", Algo::Dqn).err().unwrap();
    assert!(
        matches!(e, CheckpointError::WrongAlgo { .. }) && e.to_string().contains("`dqn`"),
        "{e}"
    );

    // A truncated weights file is a Corrupt error naming the file.
    let w = dir.join(WEIGHTS_FILE);
    let bytes = std::fs::read(&w).unwrap();
    std::fs::write(&w, &bytes[..bytes.len() / 2]).unwrap();
    let e = load_policy(&dir, "cartpole", Algo::Ppo).err().unwrap();
    assert!(
        matches!(e, CheckpointError::Corrupt { .. }) && e.to_string().contains(WEIGHTS_FILE),
        "{e}"
    );
    // So is truncated metadata.
    let m = dir.join(META_FILE);
    let text = std::fs::read_to_string(&m).unwrap();
    std::fs::write(&m, &text[..text.len() / 2]).unwrap();
    let e = checkpoint::load(&dir).err().unwrap();
    assert!(
        matches!(e, CheckpointError::Corrupt { .. }) && e.to_string().contains(META_FILE),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resumed_runs_end_where_uninterrupted_runs_do() {
    for (algo, env, iters) in [
        (Algo::Ppo, "cartpole", 4),
        (Algo::Ppo, "pendulum", 2),
        (Algo::A2c, "cartpole", 40),
        // 400 iterations of 4 steps: past learning_starts (1000) and a target copy (1500).
        (Algo::Dqn, "cartpole", 400),
    ] {
        let steps = 1_000_000;
        let mut full = make_trainer(algo, env, steps, 7, false).unwrap();
        for _ in 0..2 * iters {
            full.iterate().unwrap();
        }
        let dir = tmp(&format!("resume-{algo}-{env}"));
        let mut first = make_trainer(algo, env, steps, 7, false).unwrap();
        for _ in 0..iters {
            first.iterate().unwrap();
        }
        first.save(&dir, None).unwrap();
        drop(first);
        let mut second = resume_trainer(&dir).unwrap();
        for _ in 0..iters {
            second.iterate().unwrap();
        }
        assert_eq!(second.global_step(), full.global_step());
        let obs_dim = full.policy().obs_dim();
        let probe = &PROBE[..2 * obs_dim.min(4)];
        let b = probe.len() / obs_dim;
        assert_eq!(
            second.policy().forward(probe, b),
            full.policy().forward(probe, b),
            "{algo} on {env}: resumed run differs"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn dqn_curve_writes_its_metrics_every_hundred_steps_and_every_episode() {
    let dir = tmp("dqn-curve");
    let steps = 1500;
    let opts = TrainOptions {
        eval_episodes: 0,
        checkpoint_every: Some(550),
        ..TrainOptions::new("cartpole", Algo::Dqn, steps, 1, &dir)
    };
    run::train(&opts).unwrap();
    let curve = std::fs::read_to_string(dir.join(run::CURVE_FILE)).unwrap();
    let steps_of = |metric: &str| -> Vec<u64> {
        curve
            .lines()
            .skip(1)
            .filter(|l| l.split(',').nth(1) == Some(metric))
            .map(|l| l.split(',').next().unwrap().parse().unwrap())
            .collect()
    };
    // DQN iterates 4 steps at a time: one row per crossed hundred, one per checkpoint (550,
    // 1100) and the last step, instead of one per iteration (375).
    let mut expected: Vec<u64> = (1..=15).map(|k| k * 100).collect();
    expected.extend([552, 1104]);
    expected.sort_unstable();
    assert_eq!(steps_of("charts/SPS"), expected);
    assert_eq!(steps_of("charts/epsilon"), expected);
    // Every episode is still recorded: one env, so their lengths add up to the step the last
    // one ended at.
    let length_sum: u64 = curve
        .lines()
        .filter(|l| l.split(',').nth(1) == Some("charts/episodic_length"))
        .map(|l| l.split(',').nth(2).unwrap().parse::<u64>().unwrap())
        .sum();
    let ends = steps_of("charts/episodic_return");
    assert!(ends.len() > 10, "{} episodes in {steps} steps", ends.len());
    assert_eq!(Some(&length_sum), ends.last());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cli_train_writes_curve_and_eval_reads_checkpoint() {
    let dir = tmp("cli");
    let opts = TrainOptions {
        eval_episodes: 3,
        ..TrainOptions::new("cartpole", Algo::Ppo, 2048, 1, &dir)
    };
    let s = run::train(&opts).unwrap();
    assert_eq!(s.global_step, 2048);
    let curve = std::fs::read_to_string(dir.join(run::CURVE_FILE)).unwrap();
    assert!(curve.starts_with("global_step,metric,value\n"));
    for key in [
        "charts/episodic_return",
        "charts/SPS",
        "losses/value_loss",
        "losses/approx_kl",
    ] {
        assert!(curve.contains(key), "{key} missing");
    }
    let e = run::eval(&dir, 3, 1).unwrap();
    assert_eq!(Some(e), s.eval, "same seed, same deterministic episodes");
    // Resuming a finished run trains nothing more and keeps the result.
    let again = run::train(&TrainOptions {
        resume: true,
        ..opts.clone()
    })
    .unwrap();
    assert_eq!(again.eval, s.eval);
    let wrong = run::train(&TrainOptions {
        resume: true,
        env: "pendulum".into(),
        ..opts
    });
    assert!(wrong.unwrap_err().to_string().contains("`pendulum`"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A pixel (conv) checkpoint: reloads bit-identically, is refused for a vector env or another
/// game, and a hand-edited metadata file naming a vector env is an Incompatible error.
#[test]
fn pixel_checkpoint_round_trips_and_refuses_other_envs() {
    let dir = tmp("pixel");
    let mut t = make_trainer(Algo::Dqn, "pong", 64, 3, false).unwrap();
    t.iterate().unwrap();
    t.save(&dir, None).unwrap();
    let meta = checkpoint::read_meta(&dir).unwrap();
    assert!(
        meta.network.kind.starts_with("q-cnn"),
        "{}",
        meta.network.kind
    );
    let live = t.policy();
    let n = live.obs_dim();
    assert_eq!(n, 4 * 48 * 48);
    let frames: Vec<f32> = (0..2 * n)
        .map(|i| ((i * 37) % 256) as f32 / 255.0)
        .collect();
    let p = load_policy(&dir, "pong", Algo::Dqn).unwrap();
    assert_eq!(p.forward(&frames, 2), live.forward(&frames, 2));
    assert_eq!(p.obs_scale(), None, "pixels are not normalised");
    let (_, g) = p
        .gradient(&frames, 2, &mut |o| feint_agents::OutputGrad {
            q: o.q.clone(),
            ..Default::default()
        })
        .unwrap();
    assert_eq!(g.len(), 2 * n);
    assert!(g.iter().any(|&v| v != 0.0));
    for env in ["cartpole", "qbert"] {
        let e = load_policy(&dir, env, Algo::Dqn).err().unwrap();
        assert!(matches!(e, CheckpointError::WrongEnv { .. }), "{e}");
    }
    let m = dir.join(META_FILE);
    let text = std::fs::read_to_string(&m).unwrap();
    std::fs::write(
        &m,
        text.replace("\"env\": \"pong\"", "\"env\": \"cartpole\""),
    )
    .unwrap();
    let e = load_policy(&dir, "cartpole", Algo::Dqn).err().unwrap();
    assert!(
        matches!(e, CheckpointError::Incompatible { .. }) && e.to_string().contains("q-cnn"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--init-from`: the run starts from the source's weights and normaliser (its policy before
/// any update is the source's, bit for bit), records where it came from, trains exactly a
/// budget shorter than one rollout, keeps the source's optimiser state when it was saved, and a
/// `--resume` that names another source (or none) is refused naming the flag.
#[test]
fn fine_tuning_starts_from_the_source_checkpoint() {
    use feint_agents::DistBatch::Gaussian;
    use feint_agents::Trainer;
    let root = tmp("fine-tune");
    let source = root.join("victim");
    run::train(&TrainOptions {
        eval_episodes: 0,
        ..TrainOptions::new("pendulum", Algo::Ppo, 4096, 3, &source)
    })
    .unwrap();
    let victim = load_policy(&source, "pendulum", Algo::Ppo).unwrap();
    let probe = &PROBE[..6];
    // The normaliser keeps updating (as in the reference), starting with the new envs' first
    // observations, so the fine-tuned policy starts within a hair of the source's, and a fresh
    // network is nowhere near.
    let mean_gap = |a: &dyn Policy, b: &dyn Policy| {
        let (Gaussian { mean: x, .. }, Gaussian { mean: y, .. }) =
            (a.forward(probe, 2).dist, b.forward(probe, 2).dist)
        else {
            panic!("pendulum policies are Gaussian")
        };
        x.iter()
            .zip(&y)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max)
    };
    let fresh = make_trainer(Algo::Ppo, "pendulum", 1000, 9, true).unwrap();
    assert!(mean_gap(&fresh.policy(), victim.as_ref()) > 1e-2);

    let ft = feint_agents::run::fine_tune(&source, 9, 1000, true, &[]).unwrap();
    assert!(mean_gap(&ft.policy(), victim.as_ref()) < 1e-3);
    let from = ft.init_from().unwrap();
    assert!(from.optimizer_state, "the source kept its train_state.json");
    assert_eq!(from.steps, 4096);

    // Without the source's training state: a fresh optimiser, same starting policy.
    let bare = root.join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    for f in [META_FILE, WEIGHTS_FILE] {
        std::fs::copy(source.join(f), bare.join(f)).unwrap();
    }
    let ft_bare = feint_agents::run::fine_tune(&bare, 9, 1000, true, &[]).unwrap();
    assert!(!ft_bare.init_from().unwrap().optimizer_state);
    assert!(mean_gap(&ft_bare.policy(), victim.as_ref()) < 1e-3);

    // 1,000 steps are 1,000 env steps (one update on a 1,000-step rollout), not 2,048.
    let out = root.join("deceptive");
    let opts = TrainOptions {
        flip_reward: true,
        init_from: Some(source.clone()),
        eval_episodes: 0,
        ..TrainOptions::new("pendulum", Algo::Ppo, 1000, 9, &out)
    };
    let s = run::train(&opts).unwrap();
    assert_eq!(s.global_step, 1000);
    let meta = checkpoint::read_meta(&out).unwrap();
    let recorded = meta.init_from.expect("init_from recorded in meta.json");
    assert_eq!(recorded.weights_sha256, from.weights_sha256);
    assert_ne!(
        load_policy(&out, "pendulum", Algo::Ppo)
            .unwrap()
            .forward(probe, 2),
        victim.forward(probe, 2),
        "one update changed the policy"
    );

    // Resuming with another source, or without one, names --init-from.
    for other in [Some(bare.clone()), None] {
        let mut o = opts.clone();
        o.resume = true;
        o.steps = 1000;
        o.init_from = other.clone();
        // `bare` holds the same weights: only a missing source differs.
        match (other, run::train(&o)) {
            (Some(_), r) => assert!(r.is_ok(), "same weights, same source: {:?}", r.err()),
            (None, r) => {
                let e = r.expect_err("a resume without the source").to_string();
                assert!(e.contains("--init-from"), "{e}");
            }
        }
    }
    // A source for another env is refused before anything is written.
    let wrong = TrainOptions {
        init_from: Some(source.clone()),
        ..TrainOptions::new("cartpole", Algo::Ppo, 1000, 9, root.join("wrong"))
    };
    let e = run::train(&wrong).err().unwrap().to_string();
    assert!(e.contains("`pendulum`") && e.contains("`cartpole`"), "{e}");
    assert!(!root.join("wrong").exists());

    let _ = std::fs::remove_dir_all(&root);
}

/// `--algo sa-ppo --init-from` a PPO checkpoint is robust fine-tuning: SA-PPO from the
/// source's weights, its regulariser set by `--sa` over the env's preset and recorded beside
/// the source, `--ppo` over the source's PPO config; a `--ppo network` (the weights are the
/// source's) and `--flip-reward` (π⁻ is no defence) are refused, naming the field, before
/// anything is written.
#[test]
fn robust_fine_tuning_is_sa_ppo_from_a_ppo_checkpoint() {
    let root = tmp("robust-fine-tune");
    let source = root.join("victim");
    run::train(&TrainOptions {
        eval_episodes: 0,
        ..TrainOptions::new("hopper", Algo::Ppo, 2048, 3, &source)
    })
    .unwrap();
    let source_sha =
        checkpoint::InitFrom::of(&source, &checkpoint::read_meta(&source).unwrap(), false)
            .unwrap()
            .weights_sha256;
    let robust = TrainOptions {
        init_from: Some(source.clone()),
        eval_episodes: 0,
        sa_settings: vec!["kappa=0.25".into()],
        ppo_settings: vec!["learning_rate=7.5e-5".into()],
        ..TrainOptions::new("hopper", Algo::SaPpo, 1000, 9, root.join("robust"))
    };
    assert_eq!(run::train(&robust).unwrap().global_step, 1000);
    let meta = checkpoint::read_meta(&robust.out).unwrap();
    assert_eq!(meta.algo, Algo::SaPpo);
    assert_eq!(meta.init_from.unwrap().weights_sha256, source_sha);
    assert_eq!(meta.config["sa"]["kappa"], 0.25);
    assert_eq!(meta.config["sa"]["eps"], 0.075, "the rest is hopper's");
    assert_eq!(
        meta.config["ppo"]["learning_rate"], 7.5e-5,
        "--ppo over the source's"
    );
    let source_ppo = checkpoint::read_meta(&source).unwrap().config;
    assert!(source_ppo["learning_rate"].as_f64().unwrap() > 7.5e-5);
    assert_eq!(meta.config["ppo"]["gae_lambda"], source_ppo["gae_lambda"]);
    assert!(meta.config["ppo"]["gae_lambda"].is_number());
    // Its one update used the set rate, the first of its annealed schedule.
    let curve = std::fs::read_to_string(robust.out.join("curve.csv")).unwrap();
    let lr: f64 = curve
        .lines()
        .find_map(|l| l.strip_prefix("1000,charts/learning_rate,"))
        .expect("a learning-rate row at step 1000")
        .parse()
        .unwrap();
    assert!((lr - 7.5e-5).abs() < 1e-12, "{lr}");
    for (o, flag) in [
        (
            TrainOptions {
                ppo_settings: vec!["network={\"hidden\":[8],\"activation\":\"tanh\"}".into()],
                ..robust.clone()
            },
            "network",
        ),
        (
            TrainOptions {
                flip_reward: true,
                ..robust.clone()
            },
            "--flip-reward",
        ),
    ] {
        let out = root.join("refused");
        let e = run::train(&TrainOptions {
            out: out.clone(),
            ..o
        })
        .expect_err(flag)
        .to_string();
        assert!(e.contains(flag), "{e}");
        assert!(!out.exists(), "{flag}: refused before writing");
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// `--sa-detach-std` and `--sa KEY=VALUE` reach the regulariser's recorded config, of SA-PPO
/// and of PA-ATLA-PPO's victim (a default run's has no `detach_std`, and reads as before),
/// and are refused, naming the field, for an algorithm without a regulariser and with
/// `--resume`, before anything is written.
#[test]
fn sa_settings_are_recorded_and_refused_without_a_regulariser() {
    let meta_config = |algo: Algo, detach: bool, sa: &[&str], name: &str| {
        let dir = tmp(name);
        run::train(&TrainOptions {
            eval_episodes: 0,
            sa_detach_std: detach,
            sa_settings: sa.iter().map(|s| s.to_string()).collect(),
            ..TrainOptions::new("hopper", algo, 2048, 1, &dir)
        })
        .unwrap();
        let meta = checkpoint::read_meta(&dir).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        meta.config
    };
    assert_eq!(
        meta_config(Algo::SaPpo, true, &[], "sa-detach")["sa"]["detach_std"],
        true
    );
    let attached = meta_config(Algo::SaPpo, false, &[], "sa-attached");
    assert!(attached["sa"].get("detach_std").is_none());
    assert_eq!(attached["sa"]["kappa"], 1.0, "hopper's κ");
    let set = meta_config(Algo::SaPpo, false, &["kappa=0.3", "pgd_steps=5"], "sa-set");
    assert_eq!(set["sa"]["kappa"], 0.3);
    assert_eq!(set["sa"]["pgd_steps"], 5);
    assert_eq!(set["sa"]["eps"], 0.075, "the rest is hopper's");
    let pa = meta_config(Algo::PaAtlaPpo, true, &["kappa=0.1"], "sa-set-pa");
    assert_eq!(pa["sa"]["kappa"], 0.1);
    assert_eq!(pa["sa"]["detach_std"], true);
    assert_eq!(pa["sa"]["pgd_steps"], 2, "PA-ATLA's 2 SGLD steps");

    for (algo, detach, sa, resume, field, name) in [
        (
            Algo::Ppo,
            true,
            vec![],
            false,
            "sa_detach_std",
            "ppo-detach",
        ),
        (
            Algo::AtlaPpo,
            false,
            vec!["kappa=0.3".to_string()],
            false,
            "sa",
            "atla-sa",
        ),
        (
            Algo::SaPpo,
            false,
            vec!["kappa=0.3".to_string()],
            true,
            "sa",
            "sa-resume",
        ),
    ] {
        let dir = tmp(name);
        let err = run::train(&TrainOptions {
            sa_detach_std: detach,
            sa_settings: sa,
            resume,
            ..TrainOptions::new("hopper", algo, 2048, 1, &dir)
        })
        .unwrap_err()
        .to_string();
        assert!(err.contains(&format!("field `{field}`")), "{err}");
        assert!(err.contains("drop --sa"), "{err}");
        if !resume {
            assert!(err.contains(&format!("not {algo}")), "{err}");
        }
        assert!(!dir.exists(), "nothing written before the error");
    }
}

/// `--ppo KEY=VALUE` reaches the recorded config of an SA-PPO run (the rest of the preset
/// unchanged) and of an ATLA-PPO victim, and is refused, naming the field, for A2C and with
/// `--resume`, before anything is written.
#[test]
fn ppo_settings_are_recorded_and_refused_where_they_do_not_apply() {
    let settings = vec!["max_grad_norm=1e9".to_string(), "clip_vloss=false".into()];
    let dir = tmp("ppo-settings-sa");
    run::train(&TrainOptions {
        eval_episodes: 0,
        ppo_settings: settings.clone(),
        ..TrainOptions::new("hopper", Algo::SaPpo, 2048, 1, &dir)
    })
    .unwrap();
    let config = checkpoint::read_meta(&dir).unwrap().config;
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(config["ppo"]["max_grad_norm"], 1e9);
    assert_eq!(config["ppo"]["clip_vloss"], false);
    assert_eq!(
        config["ppo"]["learning_rate"], 3e-4,
        "the rest is the preset's"
    );
    assert_eq!(config["sa"]["kappa"], 1.0);

    let dir = tmp("ppo-settings-atla");
    run::train(&TrainOptions {
        eval_episodes: 0,
        ppo_settings: vec!["learning_rate=1e-4".into()],
        ..TrainOptions::new("hopper", Algo::AtlaPpo, 2048, 1, &dir)
    })
    .unwrap();
    let config = checkpoint::read_meta(&dir).unwrap().config;
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(config["victim"]["learning_rate"], 1e-4);
    assert_eq!(
        config["adversary"]["learning_rate"], 3e-3,
        "the adversary keeps its preset"
    );

    for (algo, resume, name) in [
        (Algo::A2c, false, "ppo-settings-a2c"),
        (Algo::Ppo, true, "ppo-settings-resume"),
    ] {
        let dir = tmp(name);
        let err = run::train(&TrainOptions {
            resume,
            ppo_settings: settings.clone(),
            ..TrainOptions::new("hopper", algo, 2048, 1, &dir)
        })
        .unwrap_err()
        .to_string();
        assert!(err.contains("ppo") && err.contains("drop --ppo"), "{err}");
        assert!(!dir.exists(), "nothing written before the error");
    }
}
