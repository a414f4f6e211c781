//! Every registered env passes the invariant checker; unknown ids are clear errors.

#[test]
fn every_registered_env_passes_check_env() {
    for id in feint::envs::env_ids() {
        let mut env = feint::envs::make(id).unwrap();
        feint::envs::check_env(env.as_mut(), 7, 300).unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn gridworld_time_limit_truncates_without_terminating() {
    use feint::envs::Action;
    let mut env = feint::envs::make("gridworld-prop1").unwrap();
    env.reset(0);
    // Up in the one-way corner never moves: the 50-step limit truncates.
    for t in 1..=50 {
        let s = env.step(&Action::Discrete(0)).unwrap();
        assert!(!s.terminated);
        assert_eq!(s.truncated, t == 50, "step {t}");
    }
}
