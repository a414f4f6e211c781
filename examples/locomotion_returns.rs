//! Random-policy and zero-action returns of the four locomotion envs (seeds 0..19), to compare
//! with Gymnasium's v5 baselines; also writes a filmstrip PNG per env to the temp directory.
//!
//! `cargo run --release --example locomotion_returns`

use feint_envs::locomotion::{filmstrip, IDS};
use feint_envs::{make, Action, Env};

/* Helpers */

/// xorshift64* uniform in [−1, 1] (examples take no RNG dependency).
struct Xs(u64);

impl Xs {
    fn unit(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let u = (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32 / (1u64 << 24) as f32;
        2.0 * u - 1.0
    }
}

fn mean_std(x: &[f64]) -> (f64, f64) {
    let m = x.iter().sum::<f64>() / x.len() as f64;
    let v = x.iter().map(|y| (y - m).powi(2)).sum::<f64>() / x.len() as f64;
    (m, v.sqrt())
}

fn episode(env: &mut dyn Env, seed: u64, random: bool) -> (f64, usize) {
    let n = env.action_space().flat_dim();
    let mut rng = Xs(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    env.reset(seed);
    let (mut ret, mut len) = (0.0, 0);
    loop {
        let a: Vec<f32> = (0..n)
            .map(|_| if random { rng.unit() } else { 0.0 })
            .collect();
        let s = env.step(&Action::Continuous(a)).expect("valid action");
        ret += s.reward;
        len += 1;
        if s.done() {
            return (ret, len);
        }
    }
}

/* Main */

fn main() {
    feint::init_process();
    for id in IDS {
        let mut env = make(id).expect("registered");
        for random in [true, false] {
            let (rets, lens): (Vec<f64>, Vec<f64>) = (0..20)
                .map(|s| {
                    let (r, l) = episode(env.as_mut(), s, random);
                    (r, l as f64)
                })
                .unzip();
            let ((rm, rs), (lm, ls)) = (mean_std(&rets), mean_std(&lens));
            let kind = if random { "random" } else { "zero" };
            println!("env={id} policy={kind} return={rm:.1}±{rs:.1} length={lm:.1}±{ls:.1}");
        }
        let mut rng = Xs(1);
        let n = env.action_space().flat_dim();
        let strip = filmstrip(
            env.as_mut(),
            0,
            |_| Action::Continuous((0..n).map(|_| rng.unit()).collect()),
            60,
            10,
        );
        let path = std::env::temp_dir().join(format!("feint_{id}_filmstrip.png"));
        strip.save_png(&path).expect("write png");
        println!("env={id} filmstrip={}", path.display());
    }
}
