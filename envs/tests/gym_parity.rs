//! Issue 27 item 4: CartPole-v1 and Pendulum-v1 replay Gymnasium 1.4 (NumPy 2) trajectories
//! bit for bit — states, observations, rewards and termination flags — from the same start
//! states and actions. The trajectories are in `fixtures/*.csv`, written once by
//! `fixtures/gen_gym_parity.py` (which documents the layout); this test needs no Python.

use feint_envs::classic::{CartPole, Pendulum};
use feint_envs::{Action, Env};

/// One fixture row: `traj, step`, the action (empty on the start row), then the numbers.
struct Row {
    traj: usize,
    step: usize,
    action: Option<f64>,
    values: Vec<Option<f64>>,
}

fn read(csv: &str) -> Vec<Row> {
    let field = |f: &str| (!f.is_empty()).then(|| f.parse::<f64>().expect("a number"));
    csv.lines()
        .skip(1)
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            Row {
                traj: f[0].parse().expect("traj"),
                step: f[1].parse().expect("step"),
                action: field(f[2]),
                values: f[3..].iter().map(|x| field(x)).collect(),
            }
        })
        .collect()
}

/// The largest |a − b| seen per quantity and how many values were not bit-identical.
#[derive(Default, Debug)]
struct Deviation {
    max: Vec<(&'static str, f64)>,
    mismatches: usize,
    compared: usize,
}

impl Deviation {
    fn compare(&mut self, name: &'static str, ours: f64, gym: f64) {
        self.compared += 1;
        if ours.to_bits() != gym.to_bits() {
            self.mismatches += 1;
        }
        let d = (ours - gym).abs();
        match self.max.iter_mut().find(|(n, _)| *n == name) {
            Some((_, m)) => *m = m.max(d),
            None => self.max.push((name, d)),
        }
    }
}

/// Replays every trajectory of `rows` on `env`: `start` puts it in a row's state, `act`
/// turns a row's action into ours, `state` reads our state back.
fn replay<E: Env>(
    env: &mut E,
    rows: &[Row],
    names: &[&'static str],
    mut start: impl FnMut(&mut E, &[f64]),
    act: impl Fn(f64) -> Action,
    state: impl Fn(&E) -> Vec<f64>,
) -> Deviation {
    let n = names.len();
    let mut dev = Deviation::default();
    for row in rows {
        let nums: Vec<f64> = row.values.iter().flatten().copied().collect();
        if row.step == 0 {
            start(env, &nums[..n]);
            continue;
        }
        let action = row
            .action
            .unwrap_or_else(|| panic!("traj {} step {}", row.traj, row.step));
        let s = env.step(&act(action)).expect("a valid action");
        for ((name, ours), gym) in names.iter().zip(state(env)).zip(&nums[..n]) {
            dev.compare(name, ours, *gym);
        }
        let k = n + s.obs.len();
        for (ours, gym) in s.obs.iter().zip(&nums[n..k]) {
            dev.compare("obs", f64::from(*ours), *gym);
        }
        dev.compare("reward", s.reward, nums[k]);
        if let Some(&terminated) = nums.get(k + 1) {
            assert_eq!(
                s.terminated,
                terminated == 1.0,
                "traj {} step {}",
                row.traj,
                row.step
            );
        }
    }
    dev
}

#[test]
fn cartpole_matches_gymnasium_bit_for_bit() {
    let rows = read(include_str!("fixtures/cartpole.csv"));
    assert_eq!(rows.iter().filter(|r| r.step > 0).count(), 588);
    let mut env = CartPole::new();
    let dev = replay(
        &mut env,
        &rows,
        &["x", "x_dot", "theta", "theta_dot"],
        |e, s| {
            e.set_state(s).unwrap();
        },
        |a| Action::Discrete(a as usize),
        CartPole::state,
    );
    eprintln!("cartpole vs Gymnasium: {dev:?}");
    assert_eq!(dev.compared, 588 * 9);
    assert_eq!(dev.mismatches, 0, "{dev:?}");
}

#[test]
fn pendulum_matches_gymnasium_bit_for_bit() {
    let rows = read(include_str!("fixtures/pendulum.csv"));
    assert_eq!(rows.iter().filter(|r| r.step > 0).count(), 800);
    let mut env = Pendulum::new();
    let dev = replay(
        &mut env,
        &rows,
        &["th", "thdot"],
        |e, s| {
            e.set_state(s).unwrap();
        },
        // The fixture's actions are float32 values written as doubles: the cast is exact.
        |a| Action::Continuous(vec![a as f32]),
        Pendulum::state,
    );
    eprintln!("pendulum vs Gymnasium: {dev:?}");
    assert_eq!(dev.compared, 800 * 6);
    assert_eq!(dev.mismatches, 0, "{dev:?}");
}
