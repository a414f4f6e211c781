//! The network of a policy, chosen from the env's observation shape: the MLPs of
//! [`crate::nn`] for vectors (sized at run time, [`Layout`]), the conv torso of
//! [`crate::conv`] for `[4, 48, 48]` frames.
//!
//! `AcNet` (PPO, A2C) and `QFn` (DQN) hide which one a trainer or policy holds: they take
//! prepared input rows (normalised and padded to the network's input width) and return
//! rows of its output width, with and without a tape, and input gradients for the attacks.

use crate::conv::{PixelActorCritic, PixelQNet, PIXEL_ACTIONS, PIXEL_C, PIXEL_HW, PIXEL_IN};
use crate::nn::{self, ActorCriticNet, Dev, MlpSpec, Optim, Params, QNet, Tp, MIN_WIDTH};
use dfdx::prelude::*;
use feint_envs::Space;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A taped batch of head outputs (a row per input, the network's output width).
pub(crate) type Head = Tensor<(usize, usize), f32, Dev, Tp>;
/// A taped batch of scalars.
pub(crate) type Col = Tensor<(usize,), f32, Dev, Tp>;

/// Which network family a policy uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Arch {
    /// MLPs on vectors.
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
            [n] if *n > 0 => Ok(Arch::Mlp),
            [c, h, w] if (*c, *h, *w) == (PIXEL_C, PIXEL_HW, PIXEL_HW) => Ok(Arch::Pixel),
            other => Err(format!(
                "observations of shape {other:?}: the networks take non-empty vectors or \
                 [{PIXEL_C}, {PIXEL_HW}, {PIXEL_HW}] frames"
            )),
        }
    }

    /// The architecture for env `id`'s observations (builds the env once to read its
    /// observation shape).
    ///
    /// # Errors
    /// An unknown env id, or observations no network takes, as a reason.
    pub fn of_env(id: &str) -> Result<Self, String> {
        let env = feint_envs::make(id).map_err(|e| e.to_string())?;
        Self::for_obs(&env.observation_space().shape)
    }

    /// Whether running observation normalisation applies (never to pixels: they are already
    /// in `[0, 1]`, and the attacks' ε is in pixel units).
    pub fn normalises(self) -> bool {
        self == Arch::Mlp
    }
}

/// A network's whole shape: what a checkpoint records and a network is rebuilt from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Layout {
    /// An MLP on `input` floats (observations zero-padded to it) with `output` head outputs.
    Mlp {
        /// Floats per input row (at least the observation's).
        input: usize,
        /// Hidden layers and activation.
        spec: MlpSpec,
        /// Head outputs (at least the action space's).
        output: usize,
    },
    /// The conv torso and [`PIXEL_ACTIONS`]-wide heads.
    Pixel {
        /// A Gaussian head (means and a state-independent log-std, for continuous actions,
        /// e.g. a learned adversary on frames) instead of the categorical one.
        gaussian: bool,
    },
}

impl Layout {
    /// A new network of family `arch` for `obs_dim`-float observations and `outputs` head
    /// outputs: an MLP with hidden layers `spec` takes those widths, each at least
    /// [`MIN_WIDTH`] (see [`crate::nn`]); a pixel network gets the categorical head
    /// ([`Layout::for_env`] picks the Gaussian one for continuous actions).
    pub fn new(arch: Arch, obs_dim: usize, outputs: usize, spec: &MlpSpec) -> Self {
        match arch {
            Arch::Mlp => Layout::Mlp {
                input: obs_dim.max(MIN_WIDTH),
                spec: spec.clone(),
                output: outputs.max(MIN_WIDTH),
            },
            Arch::Pixel => Layout::Pixel { gaussian: false },
        }
    }

    /// The network a new run trains for observations of `obs_shape` and actions in `space`:
    /// an MLP of hidden layers `spec` ([`Layout::new`]), or the pixel network with a Gaussian
    /// head for continuous actions and a categorical one for discrete actions.
    ///
    /// # Errors
    /// Why no network fits (for [`crate::AgentError::Unsupported`]).
    pub fn for_env(obs_shape: &[usize], space: &Space, spec: &MlpSpec) -> Result<Self, String> {
        let arch = Arch::for_obs(obs_shape)?;
        let outputs = match space {
            Space::Discrete(n) => *n,
            Space::Box(b) => b.len(),
        };
        if outputs == 0 {
            return Err("an action space with no actions".into());
        }
        if arch == Arch::Pixel {
            if outputs > PIXEL_ACTIONS {
                return Err(format!(
                    "the pixel network has {PIXEL_ACTIONS} action outputs; the env has {outputs}"
                ));
            }
            if !spec.is_default() {
                return Err("the pixel network's size is fixed; `network` (--hidden, \
                            --activation) applies to vector observations"
                    .into());
            }
        }
        Ok(
            match Layout::new(arch, obs_shape.iter().product(), outputs, spec) {
                Layout::Pixel { .. } => Layout::Pixel {
                    gaussian: matches!(space, Space::Box(_)),
                },
                mlp => mlp,
            },
        )
    }

    /// The layout of MLP `m` (an actor-critic's is its actor's: the critic shares input and
    /// hidden layers).
    pub(crate) fn of_mlp(m: &nn::Mlp) -> Self {
        Layout::Mlp {
            input: m.input(),
            spec: m.spec(),
            output: m.output(),
        }
    }

    /// Its family.
    pub fn arch(&self) -> Arch {
        match self {
            Layout::Mlp { .. } => Arch::Mlp,
            Layout::Pixel { .. } => Arch::Pixel,
        }
    }

    /// Floats per input row.
    pub fn input_width(&self) -> usize {
        match self {
            Layout::Mlp { input, .. } => *input,
            Layout::Pixel { .. } => PIXEL_IN,
        }
    }

    /// Head outputs per row.
    pub fn output_width(&self) -> usize {
        match self {
            Layout::Mlp { output, .. } => *output,
            Layout::Pixel { .. } => PIXEL_ACTIONS,
        }
    }
}

/// The layout of a 64-64 tanh MLP of [`MIN_WIDTH`] inputs and outputs (tests).
#[cfg(test)]
pub(crate) fn padded_mlp() -> Layout {
    Layout::new(Arch::Mlp, 1, 1, &MlpSpec::default())
}

/// An input tensor of `batch` prepared pixel rows.
fn pixel_rows(dev: &Dev, x: Vec<f32>, batch: usize) -> Tensor<(usize, Const<PIXEL_IN>), f32, Dev> {
    dev.tensor_from_vec(x, (batch, Const::<PIXEL_IN>))
}

/// Actor-critic of PPO and A2C.
// One per trainer or policy, never stored in bulk.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub(crate) enum AcNet {
    /// Separate actor and critic MLPs with a log-std row.
    Mlp(ActorCriticNet),
    /// Shared conv torso, categorical (or Gaussian) and value heads.
    Pixel(PixelActorCritic),
}

impl AcNet {
    /// A freshly initialised network of `layout`.
    pub(crate) fn new(layout: &Layout, dev: &Dev, rng: &mut ChaCha8Rng) -> Self {
        match layout {
            Layout::Mlp {
                input,
                spec,
                output,
            } => AcNet::Mlp(ActorCriticNet::new(dev, *input, spec, *output, rng)),
            Layout::Pixel { gaussian } => AcNet::Pixel(PixelActorCritic::new(dev, *gaussian, rng)),
        }
    }

    /// Its shape.
    pub(crate) fn layout(&self) -> Layout {
        match self {
            AcNet::Mlp(n) => Layout::of_mlp(&n.actor),
            AcNet::Pixel(n) => Layout::Pixel {
                gaussian: n.log_std.is_some(),
            },
        }
    }

    /// Its architecture.
    pub(crate) fn arch(&self) -> Arch {
        match self {
            AcNet::Mlp(_) => Arch::Mlp,
            AcNet::Pixel(_) => Arch::Pixel,
        }
    }

    /// Floats per prepared input row.
    pub(crate) fn input_width(&self) -> usize {
        match self {
            AcNet::Mlp(n) => n.actor.input(),
            AcNet::Pixel(_) => PIXEL_IN,
        }
    }

    /// Head outputs per row.
    pub(crate) fn output_width(&self) -> usize {
        match self {
            AcNet::Mlp(n) => n.actor.output(),
            AcNet::Pixel(_) => PIXEL_ACTIONS,
        }
    }

    /// The state-independent log-std (Gaussian heads; every MLP has one, used or not),
    /// output-width long.
    pub(crate) fn log_std(&self) -> Option<&Tensor<(usize,), f32, Dev>> {
        match self {
            AcNet::Mlp(n) => Some(&n.log_std),
            AcNet::Pixel(n) => n.log_std.as_ref(),
        }
    }

    /// Heads (`batch × output width`) and values (`batch`) without a tape.
    pub(crate) fn forward(&self, dev: &Dev, x: Vec<f32>, batch: usize) -> (Vec<f32>, Vec<f32>) {
        match self {
            AcNet::Mlp(n) => {
                let x = nn::rows(dev, x, batch, n.actor.input());
                (
                    nn::mlp_forward(&n.actor, x.clone()),
                    nn::mlp_forward(&n.critic, x),
                )
            }
            AcNet::Pixel(n) => {
                let f = n.torso.forward(pixel_rows(dev, x, batch));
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
            AcNet::Mlp(n) => nn::mlp_forward(&n.critic, nn::rows(dev, x, batch, n.critic.input())),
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
                let x = nn::rows(dev, x, batch, n.actor.input());
                let head = n.actor.forward(x.clone().traced(grads));
                let v = n.critic.forward(x.retaped::<Tp>());
                (head, v.reshape_like(&(batch,)))
            }
            AcNet::Pixel(n) => {
                let f = n.torso.forward(pixel_rows(dev, x, batch).traced(grads));
                let head = n.actor.forward(f.retaped::<Tp>());
                let v = n.critic.forward(f);
                (head.realize::<(usize, usize)>(), v.reshape_like(&(batch,)))
            }
        }
    }

    /// Taped heads alone, on a fresh tape (it joins a loss's tape at the first operation
    /// that combines the two, so its parameter gradients add to the loss's).
    pub(crate) fn actor_traced(&self, dev: &Dev, x: Vec<f32>, batch: usize) -> Head {
        match self {
            AcNet::Mlp(n) => n
                .actor
                .forward(nn::rows(dev, x, batch, n.actor.input()).leaky_trace()),
            AcNet::Pixel(n) => n
                .actor
                .forward(n.torso.forward(pixel_rows(dev, x, batch).leaky_trace()))
                .realize::<(usize, usize)>(),
        }
    }

    /// Its parameters, in order.
    fn net(&self) -> &dyn Params {
        match self {
            AcNet::Mlp(n) => n,
            AcNet::Pixel(n) => n,
        }
    }

    fn net_mut(&mut self) -> &mut dyn Params {
        match self {
            AcNet::Mlp(n) => n,
            AcNet::Pixel(n) => n,
        }
    }

    /// Zeroed gradients for every parameter.
    pub(crate) fn alloc_grads(&self) -> Gradients<f32, Dev> {
        self.net().alloc_grads()
    }

    /// Clips `grads` to global norm `max_norm` and takes one `optim` step; returns the norm
    /// before clipping.
    pub(crate) fn clip_and_step(
        &mut self,
        optim: &mut Optim,
        grads: &mut Gradients<f32, Dev>,
        max_norm: f64,
    ) -> f64 {
        let norm = nn::clip_grad_norm(self.net(), grads, max_norm);
        optim.step(self.net_mut(), grads);
        norm
    }

    /// Saves the weights as safetensors.
    pub(crate) fn save(&self, path: &Path) -> Result<(), String> {
        nn::save_weights(self.net(), path)
    }

    /// Loads safetensors weights (names and shapes must match).
    pub(crate) fn load(&mut self, path: &Path) -> Result<(), String> {
        nn::load_weights(self.net_mut(), path)
    }
}

/// Q-network of DQN.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub(crate) enum QFn {
    /// An MLP.
    Mlp(QNet),
    /// Conv torso and Q head.
    Pixel(PixelQNet),
}

impl QFn {
    /// A freshly initialised network of `layout`.
    pub(crate) fn new(layout: &Layout, dev: &Dev, rng: &mut ChaCha8Rng) -> Self {
        match layout {
            Layout::Mlp {
                input,
                spec,
                output,
            } => QFn::Mlp(QNet::new(dev, *input, spec, *output, rng)),
            Layout::Pixel { .. } => QFn::Pixel(PixelQNet::new(dev, rng)),
        }
    }

    /// Its shape.
    pub(crate) fn layout(&self) -> Layout {
        match self {
            QFn::Mlp(n) => Layout::of_mlp(&n.q),
            QFn::Pixel(_) => Layout::Pixel { gaussian: false },
        }
    }

    /// Floats per prepared input row.
    pub(crate) fn input_width(&self) -> usize {
        self.layout().input_width()
    }

    /// Q-values per row.
    pub(crate) fn output_width(&self) -> usize {
        match self {
            QFn::Mlp(n) => n.q.output(),
            QFn::Pixel(_) => PIXEL_ACTIONS,
        }
    }

    /// `Q(s, ·)`, `batch × output width`, without a tape.
    pub(crate) fn forward(&self, dev: &Dev, x: Vec<f32>, batch: usize) -> Vec<f32> {
        match self {
            QFn::Mlp(n) => nn::mlp_forward(&n.q, nn::rows(dev, x, batch, n.q.input())),
            QFn::Pixel(n) => {
                n.q.forward(n.torso.forward(pixel_rows(dev, x, batch)))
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
                n.q.forward(nn::rows(dev, x, batch, n.q.input()).traced(grads))
            }
            QFn::Pixel(n) => {
                n.q.forward(n.torso.forward(pixel_rows(dev, x, batch).traced(grads)))
                    .realize::<(usize, usize)>()
            }
        }
    }

    fn net(&self) -> &dyn Params {
        match self {
            QFn::Mlp(n) => n,
            QFn::Pixel(n) => n,
        }
    }

    fn net_mut(&mut self) -> &mut dyn Params {
        match self {
            QFn::Mlp(n) => n,
            QFn::Pixel(n) => n,
        }
    }

    /// Zeroed gradients for every parameter.
    pub(crate) fn alloc_grads(&self) -> Gradients<f32, Dev> {
        self.net().alloc_grads()
    }

    /// Clips and steps, as [`AcNet::clip_and_step`].
    pub(crate) fn clip_and_step(
        &mut self,
        optim: &mut Optim,
        grads: &mut Gradients<f32, Dev>,
        max_norm: f64,
    ) -> f64 {
        let norm = nn::clip_grad_norm(self.net(), grads, max_norm);
        optim.step(self.net_mut(), grads);
        norm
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
        nn::save_weights(self.net(), path)
    }

    /// Loads safetensors weights.
    pub(crate) fn load(&mut self, path: &Path) -> Result<(), String> {
        nn::load_weights(self.net_mut(), path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::OptimKind;
    use rand::{Rng, SeedableRng};
    use std::time::Instant;

    /// Frames with continuous actions get the pixel network with a Gaussian head (a log-std
    /// row of zeros, saved and named in the metadata as `…-gaussian`), discrete actions the
    /// categorical one; a Q-network has no Gaussian kind; more actions than the heads have
    /// are refused.
    #[test]
    fn pixel_layouts_follow_the_action_space_and_round_trip_through_metadata() {
        use crate::checkpoint::NetworkMeta;
        use crate::Algo;
        use feint_envs::BoxSpace;
        let frames = [PIXEL_C, PIXEL_HW, PIXEL_HW];
        let spec = MlpSpec::default();
        let boxed = Space::Box(BoxSpace::uniform(-3.0, 3.0, &[5]));
        let gaussian = Layout::for_env(&frames, &boxed, &spec).unwrap();
        assert_eq!(gaussian, Layout::Pixel { gaussian: true });
        let categorical = Layout::for_env(&frames, &Space::Discrete(6), &spec).unwrap();
        assert_eq!(categorical, Layout::Pixel { gaussian: false });
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let net = AcNet::new(&gaussian, &dev, &mut rng);
        assert_eq!(net.layout(), gaussian);
        assert_eq!(net.log_std().unwrap().as_vec(), vec![0.0; PIXEL_ACTIONS]);
        assert!(AcNet::new(&categorical, &dev, &mut rng).log_std().is_none());
        let names: Vec<String> = net
            .net()
            .params()
            .iter()
            .map(|(n, _)| n.to_string())
            .collect();
        assert_eq!(
            names.last().map(String::as_str),
            Some("log_std"),
            "{names:?}"
        );
        for (algo, layout) in [(Algo::Ppo, &gaussian), (Algo::A2c, &categorical)] {
            let meta = NetworkMeta::of(algo, layout);
            assert_eq!(
                meta.kind.ends_with("-gaussian"),
                *layout == gaussian,
                "{}",
                meta.kind
            );
            assert_eq!(meta.layout(algo).as_ref(), Ok(layout));
        }
        let e = NetworkMeta::of(Algo::Ppo, &gaussian)
            .layout(Algo::Dqn)
            .unwrap_err();
        assert!(e.contains("q-cnn"), "{e}");
        let wide = Space::Box(BoxSpace::uniform(-1.0, 1.0, &[PIXEL_ACTIONS + 1]));
        let e = Layout::for_env(&frames, &wide, &spec).unwrap_err();
        assert!(e.contains("32 action outputs"), "{e}");
    }

    /// Speed of the pixel network on one thread (release: `cargo test --release -p
    /// feint-agents pixel_net_speed -- --ignored --nocapture`): train steps at batch 32,
    /// single-frame forwards, batch-32 input gradients. A measurement, not a test.
    #[test]
    #[ignore = "a benchmark; run in release"]
    fn pixel_net_speed() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut net = AcNet::new(
            &crate::nets::Layout::Pixel { gaussian: false },
            &dev,
            &mut rng,
        );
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
