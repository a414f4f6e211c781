//! The network of a policy, chosen from the env's observation shape: the 64-64 tanh MLPs of
//! [`crate::nn`] for vectors, the conv torso of [`crate::conv`] for `[4, 48, 48]` frames.
//!
//! `AcNet` (PPO, A2C) and `QFn` (DQN) hide which one a trainer or policy holds: they take
//! prepared input rows (normalised and padded to [`Arch::input_width`]) and return
//! `ACT_MAX`-wide outputs, with and without a tape, and input gradients for the attacks.

use crate::conv::{PixelActorCritic, PixelQNet, PIXEL_C, PIXEL_FEAT, PIXEL_HW, PIXEL_IN};
use crate::nn::{self, ActorCriticNet, Dev, Optim, QNet, ACT_MAX, HIDDEN, OBS_MAX};
use dfdx::prelude::*;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

type Tp = OwnedTape<f32, Dev>;
/// A taped batch of `ACT_MAX`-wide head outputs.
pub(crate) type Head = Tensor<(usize, Const<ACT_MAX>), f32, Dev, Tp>;
/// A taped batch of scalars.
pub(crate) type Col = Tensor<(usize,), f32, Dev, Tp>;

/// Which network family a policy uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Arch {
    /// 64-64 tanh MLPs on (padded) vectors of at most `OBS_MAX` floats.
    Mlp,
    /// The conv torso on `[4, 48, 48]` frames in `[0, 1]`.
    Pixel,
}

impl Arch {
    /// The architecture for observations of `shape`.
    ///
    /// # Errors
    /// A description of why no network takes the shape (for `AgentError::Unsupported`).
    pub fn for_obs(shape: &[usize]) -> Result<Self, String> {
        match shape {
            [n] if *n <= OBS_MAX => Ok(Arch::Mlp),
            [n] => Err(format!(
                "vector observations have {n} floats; the MLP takes at most {OBS_MAX}"
            )),
            [c, h, w] if (*c, *h, *w) == (PIXEL_C, PIXEL_HW, PIXEL_HW) => Ok(Arch::Pixel),
            other => Err(format!(
                "observations of shape {other:?}: the networks take vectors of at most \
                 {OBS_MAX} floats or [{PIXEL_C}, {PIXEL_HW}, {PIXEL_HW}] frames"
            )),
        }
    }

    /// Floats per input row (vectors are zero-padded to it).
    pub fn input_width(self) -> usize {
        match self {
            Arch::Mlp => OBS_MAX,
            Arch::Pixel => PIXEL_IN,
        }
    }

    /// Whether running observation normalisation applies (never to pixels: they are already
    /// in `[0, 1]`, and the attacks' ε is in pixel units).
    pub fn normalises(self) -> bool {
        self == Arch::Mlp
    }

    /// `(kind, hidden widths, activation)` as checkpoint metadata records them.
    pub(crate) fn describe(self, q: bool) -> (String, Vec<usize>, &'static str) {
        let head = if q { "q" } else { "actor-critic" };
        match self {
            Arch::Mlp => (format!("{head}-mlp"), vec![HIDDEN, HIDDEN], "tanh"),
            Arch::Pixel => (
                format!("{head}-cnn-c8s4x16-c4s2x32-fc256"),
                vec![crate::conv::CONV1_F, crate::conv::CONV2_F, PIXEL_FEAT],
                "relu",
            ),
        }
    }
}

/// An input tensor of `batch` prepared rows of const width `$n` (the two families differ).
macro_rules! with_input {
    ($dev:expr, $x:expr, $batch:expr, $n:ty) => {
        $dev.tensor_from_vec($x, ($batch, Const::<$n>))
    };
}

/// Actor-critic of PPO and A2C.
// One per trainer or policy, never stored in bulk.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub(crate) enum AcNet {
    /// Separate actor and critic MLPs with a log-std row.
    Mlp(ActorCriticNet),
    /// Shared conv torso, categorical and value heads.
    Pixel(PixelActorCritic),
}

impl AcNet {
    /// A freshly initialised network of `arch`.
    pub(crate) fn new(arch: Arch, dev: &Dev, rng: &mut ChaCha8Rng) -> Self {
        match arch {
            Arch::Mlp => AcNet::Mlp(ActorCriticNet::new(dev, rng)),
            Arch::Pixel => AcNet::Pixel(PixelActorCritic::new(dev, rng)),
        }
    }

    /// Its architecture.
    pub(crate) fn arch(&self) -> Arch {
        match self {
            AcNet::Mlp(_) => Arch::Mlp,
            AcNet::Pixel(_) => Arch::Pixel,
        }
    }

    /// The state-independent log-std (Gaussian MLP policies only).
    pub(crate) fn log_std(&self) -> Option<&Tensor<Rank1<ACT_MAX>, f32, Dev>> {
        match self {
            AcNet::Mlp(n) => Some(&n.log_std),
            AcNet::Pixel(_) => None,
        }
    }

    /// Heads (`batch × ACT_MAX`) and values (`batch`) without a tape.
    pub(crate) fn forward(&self, dev: &Dev, x: Vec<f32>, batch: usize) -> (Vec<f32>, Vec<f32>) {
        match self {
            AcNet::Mlp(n) => {
                let x = with_input!(dev, x, batch, OBS_MAX);
                (
                    nn::mlp_forward(&n.actor, x.clone()),
                    nn::mlp_forward(&n.critic, x),
                )
            }
            AcNet::Pixel(n) => {
                let f = n.torso.forward(with_input!(dev, x, batch, PIXEL_IN));
                (
                    n.actor.forward(f.clone()).as_vec(),
                    n.critic.forward(f).as_vec(),
                )
            }
        }
    }

    /// Values only (the MLP skips its actor).
    pub(crate) fn values(&self, dev: &Dev, x: Vec<f32>, batch: usize) -> Vec<f32> {
        match self {
            AcNet::Mlp(n) => nn::mlp_forward(&n.critic, with_input!(dev, x, batch, OBS_MAX)),
            AcNet::Pixel(_) => self.forward(dev, x, batch).1,
        }
    }

    /// Taped heads and values for a training loss; gradients accumulate into `grads`.
    pub(crate) fn forward_traced(
        &self,
        dev: &Dev,
        x: Vec<f32>,
        batch: usize,
        grads: Gradients<f32, Dev>,
    ) -> (Head, Col) {
        match self {
            AcNet::Mlp(n) => {
                let x = with_input!(dev, x, batch, OBS_MAX);
                let head = n.actor.forward(x.clone().traced(grads));
                let v = n.critic.forward(x.retaped::<Tp>());
                (head, v.reshape_like(&(batch,)))
            }
            AcNet::Pixel(n) => {
                let f = n
                    .torso
                    .forward(with_input!(dev, x, batch, PIXEL_IN).traced(grads));
                let head = n.actor.forward(f.retaped::<Tp>());
                let v = n.critic.forward(f);
                (head, v.reshape_like(&(batch,)))
            }
        }
    }

    /// Taped heads alone, on a fresh tape (it joins a loss's tape at the first operation
    /// that combines the two, so its parameter gradients add to the loss's).
    pub(crate) fn actor_traced(&self, dev: &Dev, x: Vec<f32>, batch: usize) -> Head {
        match self {
            AcNet::Mlp(n) => n
                .actor
                .forward(with_input!(dev, x, batch, OBS_MAX).leaky_trace()),
            AcNet::Pixel(n) => n.actor.forward(
                n.torso
                    .forward(with_input!(dev, x, batch, PIXEL_IN).leaky_trace()),
            ),
        }
    }

    /// Zeroed gradients for every parameter.
    pub(crate) fn alloc_grads(&self) -> Gradients<f32, Dev> {
        match self {
            AcNet::Mlp(n) => n.alloc_grads(),
            AcNet::Pixel(n) => n.alloc_grads(),
        }
    }

    /// Clips `grads` to global norm `max_norm` and takes one `optim` step; returns the norm
    /// before clipping.
    pub(crate) fn clip_and_step(
        &mut self,
        optim: &mut Optim,
        grads: &mut Gradients<f32, Dev>,
        max_norm: f64,
    ) -> f64 {
        match self {
            AcNet::Mlp(n) => {
                let norm = nn::clip_grad_norm(n, grads, max_norm);
                optim.step(n, grads);
                norm
            }
            AcNet::Pixel(n) => {
                let norm = nn::clip_grad_norm(n, grads, max_norm);
                optim.step(n, grads);
                norm
            }
        }
    }

    /// Saves the weights as safetensors.
    pub(crate) fn save(&self, path: &Path) -> Result<(), String> {
        match self {
            AcNet::Mlp(n) => nn::save_weights(n, path),
            AcNet::Pixel(n) => nn::save_weights(n, path),
        }
    }

    /// Loads safetensors weights (names and shapes must match).
    pub(crate) fn load(&mut self, path: &Path) -> Result<(), String> {
        match self {
            AcNet::Mlp(n) => nn::load_weights(n, path),
            AcNet::Pixel(n) => nn::load_weights(n, path),
        }
    }
}

/// Q-network of DQN.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub(crate) enum QFn {
    /// 64-64 tanh MLP.
    Mlp(QNet),
    /// Conv torso and Q head.
    Pixel(PixelQNet),
}

impl QFn {
    /// A freshly initialised network of `arch`.
    pub(crate) fn new(arch: Arch, dev: &Dev, rng: &mut ChaCha8Rng) -> Self {
        match arch {
            Arch::Mlp => QFn::Mlp(QNet::new(dev, rng)),
            Arch::Pixel => QFn::Pixel(PixelQNet::new(dev, rng)),
        }
    }

    /// Its architecture.
    pub(crate) fn arch(&self) -> Arch {
        match self {
            QFn::Mlp(_) => Arch::Mlp,
            QFn::Pixel(_) => Arch::Pixel,
        }
    }

    /// `Q(s, ·)`, `batch × ACT_MAX`, without a tape.
    pub(crate) fn forward(&self, dev: &Dev, x: Vec<f32>, batch: usize) -> Vec<f32> {
        match self {
            QFn::Mlp(n) => nn::mlp_forward(&n.q, with_input!(dev, x, batch, OBS_MAX)),
            QFn::Pixel(n) => {
                n.q.forward(n.torso.forward(with_input!(dev, x, batch, PIXEL_IN)))
                    .as_vec()
            }
        }
    }

    /// Taped `Q(s, ·)` for the TD loss.
    pub(crate) fn forward_traced(
        &self,
        dev: &Dev,
        x: Vec<f32>,
        batch: usize,
        grads: Gradients<f32, Dev>,
    ) -> Head {
        match self {
            QFn::Mlp(n) => {
                n.q.forward(with_input!(dev, x, batch, OBS_MAX).traced(grads))
            }
            QFn::Pixel(n) => n.q.forward(
                n.torso
                    .forward(with_input!(dev, x, batch, PIXEL_IN).traced(grads)),
            ),
        }
    }

    /// Zeroed gradients for every parameter.
    pub(crate) fn alloc_grads(&self) -> Gradients<f32, Dev> {
        match self {
            QFn::Mlp(n) => n.alloc_grads(),
            QFn::Pixel(n) => n.alloc_grads(),
        }
    }

    /// Clips and steps, as [`AcNet::clip_and_step`].
    pub(crate) fn clip_and_step(
        &mut self,
        optim: &mut Optim,
        grads: &mut Gradients<f32, Dev>,
        max_norm: f64,
    ) -> f64 {
        match self {
            QFn::Mlp(n) => {
                let norm = nn::clip_grad_norm(n, grads, max_norm);
                optim.step(n, grads);
                norm
            }
            QFn::Pixel(n) => {
                let norm = nn::clip_grad_norm(n, grads, max_norm);
                optim.step(n, grads);
                norm
            }
        }
    }

    /// `self ← τ·src + (1 − τ)·self`, parameter by parameter.
    ///
    /// # Panics
    /// If the two networks have different architectures (a programmer error).
    pub(crate) fn soft_update(&mut self, src: &QFn, tau: f32) {
        match (self, src) {
            (QFn::Mlp(t), QFn::Mlp(s)) => nn::soft_update(t, s, tau),
            (QFn::Pixel(t), QFn::Pixel(s)) => nn::soft_update(t, s, tau),
            _ => unreachable!("target and online nets share an architecture"),
        }
    }

    /// Saves the weights as safetensors.
    pub(crate) fn save(&self, path: &Path) -> Result<(), String> {
        match self {
            QFn::Mlp(n) => nn::save_weights(n, path),
            QFn::Pixel(n) => nn::save_weights(n, path),
        }
    }

    /// Loads safetensors weights.
    pub(crate) fn load(&mut self, path: &Path) -> Result<(), String> {
        match self {
            QFn::Mlp(n) => nn::load_weights(n, path),
            QFn::Pixel(n) => nn::load_weights(n, path),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::OptimKind;
    use rand::{Rng, SeedableRng};
    use std::time::Instant;

    /// Speed of the pixel network on one thread (release: `cargo test --release -p
    /// feint-agents pixel_net_speed -- --ignored --nocapture`): train steps at batch 32,
    /// single-frame forwards, batch-32 input gradients. A measurement, not a test.
    #[test]
    #[ignore = "a benchmark; run in release"]
    fn pixel_net_speed() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut net = AcNet::new(Arch::Pixel, &dev, &mut rng);
        let b = 32;
        let x: Vec<f32> = (0..b * PIXEL_IN).map(|_| rng.gen_range(0.0..1.0)).collect();
        let mut opt = Optim::new(OptimKind::Adam { eps: 1e-5 }, 1e-4);
        // On a shared machine wall time is not CPU time: report both, CPU time from
        // /proc/self/stat (utime + stime, in 1/100 s ticks).
        let cpu = || -> f64 {
            let st = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
            let f: Vec<&str> = st
                .rsplit(')')
                .next()
                .unwrap_or("")
                .split_whitespace()
                .collect();
            let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
            (tick(11) + tick(12)) / 100.0
        };
        let rate = |n: usize, f: &mut dyn FnMut()| {
            f();
            let (t, c) = (Instant::now(), cpu());
            for _ in 0..n {
                f();
            }
            let c = (cpu() - c).max(1e-2);
            format!(
                "{:.0} (wall) {:.0} (cpu)",
                n as f64 / t.elapsed().as_secs_f64(),
                n as f64 / c
            )
        };
        let train = rate(300, &mut || {
            let g = net.alloc_grads();
            let (h, v) = net.forward_traced(&dev, x.clone(), b, g);
            let loss = h.square().mean::<(), _>() + v.square().mean::<(), _>();
            let mut g = loss.backward();
            net.clip_and_step(&mut opt, &mut g, 0.5);
        });
        let one = x[..PIXEL_IN].to_vec();
        let fwd = rate(5000, &mut || {
            std::hint::black_box(net.forward(&dev, one.clone(), 1));
        });
        // Input gradients: `bench attacks` (they run off the tape, in `input_grad`).
        eprintln!(
            "pixel net: train_steps_per_sec(batch {b})={train} forwards_per_sec(batch 1)={fwd}"
        );
    }
}
