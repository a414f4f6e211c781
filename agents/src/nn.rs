//! Neural networks on dfdx, and the only module that names dfdx types.
//!
//! - [`ActorCriticNet`]: CleanRL's separate 64-64 tanh actor and critic, plus a
//!   state-independent log-std row (used only by Gaussian policies).
//! - [`QNet`]: a 64-64 tanh MLP with one output per action (DQN).
//! - Orthogonal init (gain √2 hidden, 0.01 policy head, 1 value head, zero biases), as
//!   CleanRL's `layer_init`.
//! - Global-norm gradient clipping (`clip_grad_norm`; dfdx has none), written with a
//!   `TensorVisitor`, and our own Adam and RMSprop ([`Optim`]) whose state can be saved, so a
//!   resumed run continues bit for bit (dfdx's optimizers keep their moments private).
//!
//! Layer sizes are const generics in dfdx, so every vector network takes `OBS_MAX` inputs
//! and has [`ACT_MAX`] action outputs: observations are zero-padded and surplus outputs are
//! masked. Padding leaves the function and the init unchanged in distribution (a subset of
//! orthonormal columns, or rows, is still orthonormal) and costs a few percent of the 64×64
//! layer's work.

use dfdx::nn::modules::{Linear, Tanh};
use dfdx::prelude::{
    BuildModule, Cpu, Gradients, LoadFromSafetensors, Module, ModuleVisitor, RecursiveWalker,
    SaveToSafetensors, Shape, Tensor, TensorCollection, TensorOptions, TensorVisitor,
    ViewTensorMut, ViewTensorRef,
};
use dfdx::shapes::HasShape;
use dfdx::tensor::TensorFrom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Widest vector observation the networks take (Ant has 27).
pub const OBS_MAX: usize = 32;
/// Most action outputs a network has: the 18 Atari actions, and the learned ("optimal")
/// adversary of Ant, whose action is a 27-dim perturbation of Ant's observation.
pub const ACT_MAX: usize = 32;
/// Hidden width.
pub const HIDDEN: usize = 64;

/// The dfdx device (CPU).
pub(crate) type Dev = Cpu;

/// `OBS_MAX → 64 → tanh → 64 → tanh → O`.
pub(crate) type Mlp<const O: usize> = (
    Linear<OBS_MAX, HIDDEN, f32, Dev>,
    Tanh,
    Linear<HIDDEN, HIDDEN, f32, Dev>,
    Tanh,
    Linear<HIDDEN, O, f32, Dev>,
);

/// A batch of padded observations.
pub(crate) type ObsT = Tensor<(usize, dfdx::shapes::Const<OBS_MAX>), f32, Dev>;

/// Actor and critic of PPO and A2C (separate MLPs, as CleanRL's `Agent`).
#[derive(Debug, Clone)]
pub struct ActorCriticNet {
    /// Logits (categorical) or means (Gaussian); `ACT_MAX` outputs, the first `n` used.
    pub(crate) actor: Mlp<ACT_MAX>,
    /// `V(s)`.
    pub(crate) critic: Mlp<1>,
    /// State-independent log-std of Gaussian policies (unused by categorical ones).
    pub(crate) log_std: Tensor<dfdx::shapes::Rank1<ACT_MAX>, f32, Dev>,
}

impl TensorCollection<f32, Dev> for ActorCriticNet {
    type To<E2: dfdx::shapes::Dtype, D2: dfdx::tensor_ops::Device<E2>> = ActorCriticNetAs<E2, D2>;

    fn iter_tensors<V: ModuleVisitor<Self, f32, Dev>>(
        visitor: &mut V,
    ) -> Result<Option<Self::To<V::E2, V::D2>>, V::Err> {
        visitor.visit_fields(
            (
                Self::module("actor", |s| &s.actor, |s| &mut s.actor),
                Self::module("critic", |s| &s.critic, |s| &mut s.critic),
                Self::tensor(
                    "log_std",
                    |s| &s.log_std,
                    |s| &mut s.log_std,
                    TensorOptions::reset_to_zeros(),
                ),
            ),
            |(_a, _c, _l)| ActorCriticNetAs(std::marker::PhantomData),
        )
    }
}

/// The dtype/device-converted form of a network: we never convert, so it carries nothing.
#[derive(Debug)]
pub struct ActorCriticNetAs<E, D>(std::marker::PhantomData<(E, D)>);

/// The Q-network of DQN.
#[derive(Debug, Clone)]
pub struct QNet {
    /// `Q(s, ·)`: `ACT_MAX` outputs, the first `n` used.
    pub(crate) q: Mlp<ACT_MAX>,
}

impl TensorCollection<f32, Dev> for QNet {
    type To<E2: dfdx::shapes::Dtype, D2: dfdx::tensor_ops::Device<E2>> = ActorCriticNetAs<E2, D2>;

    fn iter_tensors<V: ModuleVisitor<Self, f32, Dev>>(
        visitor: &mut V,
    ) -> Result<Option<Self::To<V::E2, V::D2>>, V::Err> {
        visitor.visit_fields(Self::module("q", |s| &s.q, |s| &mut s.q), |_q| {
            ActorCriticNetAs(std::marker::PhantomData)
        })
    }
}

/// An orthogonal `(rows, cols)` matrix times `gain` (row-major), as `torch.nn.init.orthogonal_`:
/// Gram–Schmidt on the tall orientation of a standard-normal matrix.
#[allow(clippy::needless_range_loop)] // index arithmetic over three matrices
pub(crate) fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let (tall, short) = (rows.max(cols), rows.min(cols));
    // `short` column vectors of length `tall`.
    let mut q: Vec<Vec<f64>> = (0..short)
        .map(|_| (0..tall).map(|_| rng.sample(StandardNormal)).collect())
        .collect();
    for j in 0..short {
        for k in 0..j {
            let d: f64 = (0..tall).map(|i| q[j][i] * q[k][i]).sum();
            for i in 0..tall {
                q[j][i] -= d * q[k][i];
            }
        }
        let n = q[j].iter().map(|v| v * v).sum::<f64>().sqrt();
        for v in &mut q[j] {
            *v /= n;
        }
    }
    let mut w = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            // Tall = rows: column c of W is q[c]; tall = cols: row r of W is q[r].
            let v = if rows >= cols { q[c][r] } else { q[r][c] };
            w[r * cols + c] = (gain * v) as f32;
        }
    }
    w
}

/// Fills an MLP with CleanRL's `layer_init`: orthogonal weights (gain √2 for hidden layers,
/// `head_gain` for the last) and zero biases.
fn init_mlp<const O: usize>(m: &mut Mlp<O>, head_gain: f64, rng: &mut ChaCha8Rng) {
    let s2 = std::f64::consts::SQRT_2;
    m.0.weight.copy_from(&orthogonal(HIDDEN, OBS_MAX, s2, rng));
    m.0.bias.copy_from(&[0.0; HIDDEN]);
    m.2.weight.copy_from(&orthogonal(HIDDEN, HIDDEN, s2, rng));
    m.2.bias.copy_from(&[0.0; HIDDEN]);
    m.4.weight.copy_from(&orthogonal(O, HIDDEN, head_gain, rng));
    m.4.bias.copy_from(&vec![0.0; O]);
}

fn build_mlp<const O: usize>(dev: &Dev) -> Mlp<O> {
    <Mlp<O> as BuildModule<Dev, f32>>::build(dev)
}

impl ActorCriticNet {
    /// A freshly initialised actor-critic (log-std 0, as CleanRL).
    pub(crate) fn new(dev: &Dev, rng: &mut ChaCha8Rng) -> Self {
        let mut actor = build_mlp::<ACT_MAX>(dev);
        let mut critic = build_mlp::<1>(dev);
        init_mlp(&mut actor, 0.01, rng);
        init_mlp(&mut critic, 1.0, rng);
        let log_std = dev.tensor([0.0f32; ACT_MAX]);
        Self {
            actor,
            critic,
            log_std,
        }
    }
}

impl QNet {
    /// A freshly initialised Q-network (orthogonal, head gain 1).
    pub(crate) fn new(dev: &Dev, rng: &mut ChaCha8Rng) -> Self {
        let mut q = build_mlp::<ACT_MAX>(dev);
        init_mlp(&mut q, 1.0, rng);
        Self { q }
    }
}

/// An input tensor from padded rows (tests; the trainers go through [`crate::nets`]).
#[cfg(test)]
pub(crate) fn obs_tensor(dev: &Dev, padded: Vec<f32>, batch: usize) -> ObsT {
    use dfdx::tensor::TensorFromVec;
    dev.tensor_from_vec(padded, (batch, dfdx::shapes::Const::<OBS_MAX>))
}

/// Forward of an MLP without a tape: `batch × O` outputs, row-major.
pub(crate) fn mlp_forward<const O: usize>(m: &Mlp<O>, x: ObsT) -> Vec<f32> {
    m.forward(x).as_vec()
}

// ---------------------------------------------------------------------------------------------
// Gradient clipping
// ---------------------------------------------------------------------------------------------

/// Sums the squares of every parameter's gradient.
struct SquaredNorm<'a> {
    grads: &'a Gradients<f32, Dev>,
    total: f64,
}

impl TensorVisitor<f32, Dev> for SquaredNorm<'_> {
    type Viewer = ViewTensorRef;
    type Err = dfdx::tensor::CpuError;
    type E2 = f32;
    type D2 = Dev;

    fn visit<S: Shape>(
        &mut self,
        opts: TensorOptions<S, f32, Dev>,
        t: &Tensor<S, f32, Dev>,
    ) -> Result<Option<Tensor<S, f32, Dev>>, Self::Err> {
        if opts.do_gradient_update {
            let mut g = vec![0.0f32; t.shape().num_elements()];
            self.grads.get(t).copy_into(&mut g);
            self.total += g.iter().map(|&v| f64::from(v) * f64::from(v)).sum::<f64>();
        }
        Ok(None)
    }
}

/// Multiplies every parameter's gradient by `factor`.
struct ScaleGrads<'a> {
    grads: &'a mut Gradients<f32, Dev>,
    factor: f32,
}

impl TensorVisitor<f32, Dev> for ScaleGrads<'_> {
    type Viewer = ViewTensorRef;
    type Err = dfdx::tensor::CpuError;
    type E2 = f32;
    type D2 = Dev;

    fn visit<S: Shape>(
        &mut self,
        opts: TensorOptions<S, f32, Dev>,
        t: &Tensor<S, f32, Dev>,
    ) -> Result<Option<Tensor<S, f32, Dev>>, Self::Err> {
        if opts.do_gradient_update {
            for v in self.grads.get_or_alloc_mut(t)?.iter_mut() {
                *v *= self.factor;
            }
        }
        Ok(None)
    }
}

/// The global L2 norm of all of `net`'s parameter gradients.
pub(crate) fn grad_norm<N: TensorCollection<f32, Dev>>(
    net: &N,
    grads: &Gradients<f32, Dev>,
) -> f64 {
    let mut v = SquaredNorm { grads, total: 0.0 };
    N::iter_tensors(&mut RecursiveWalker { m: net, f: &mut v }).expect("cpu visit");
    v.total.sqrt()
}

/// Global-norm gradient clipping, as `torch.nn.utils.clip_grad_norm_`: if the norm over all
/// parameters exceeds `max_norm`, every gradient is scaled by `max_norm / (norm + 1e-6)`.
/// Returns the norm before clipping.
pub(crate) fn clip_grad_norm<N: TensorCollection<f32, Dev>>(
    net: &N,
    grads: &mut Gradients<f32, Dev>,
    max_norm: f64,
) -> f64 {
    let norm = grad_norm(net, grads);
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        let mut v = ScaleGrads {
            grads,
            factor: coef as f32,
        };
        N::iter_tensors(&mut RecursiveWalker { m: net, f: &mut v }).expect("cpu visit");
    }
    norm
}

// ---------------------------------------------------------------------------------------------
// Optimisers (state visible, so checkpoints can resume exactly)
// ---------------------------------------------------------------------------------------------

/// Which update rule an [`Optim`] applies.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum OptimKind {
    /// PyTorch `Adam(betas=(0.9, 0.999), eps)`.
    Adam {
        /// Denominator epsilon (CleanRL: 1e-5).
        eps: f64,
    },
    /// PyTorch `RMSprop(alpha, eps)` (SB3 A2C: alpha 0.99, eps 1e-5).
    RmsProp {
        /// Smoothing constant.
        alpha: f64,
        /// Denominator epsilon.
        eps: f64,
    },
}

/// An optimiser with serialisable state: per parameter tensor (in visit order) its first and
/// second moments.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Optim {
    /// The update rule.
    pub kind: OptimKind,
    /// The learning rate (annealed by the trainers).
    pub lr: f64,
    /// Steps taken.
    pub t: i32,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
}

struct OptimStep<'a> {
    opt: &'a mut Optim,
    grads: &'a Gradients<f32, Dev>,
    index: usize,
}

#[allow(clippy::needless_range_loop)] // element-wise update of four parallel buffers
impl TensorVisitor<f32, Dev> for OptimStep<'_> {
    type Viewer = ViewTensorMut;
    type Err = dfdx::tensor::CpuError;
    type E2 = f32;
    type D2 = Dev;

    fn visit<S: Shape>(
        &mut self,
        opts: TensorOptions<S, f32, Dev>,
        p: &mut Tensor<S, f32, Dev>,
    ) -> Result<Option<Tensor<S, f32, Dev>>, Self::Err> {
        if !opts.do_gradient_update {
            return Ok(None);
        }
        let i = self.index;
        self.index += 1;
        // Parameters and their gradients are contiguous: physical copies are memcpys.
        let mut g = vec![0.0f32; p.shape().num_elements()];
        self.grads.get(&*p).copy_into(&mut g);
        let mut w = vec![0.0f32; g.len()];
        p.copy_into(&mut w);
        let opt = &mut *self.opt;
        if opt.m.len() <= i {
            opt.m.push(vec![0.0; w.len()]);
            opt.v.push(vec![0.0; w.len()]);
        }
        let lr = opt.lr as f32;
        match opt.kind {
            OptimKind::Adam { eps } => {
                let (b1, b2, eps) = (0.9f32, 0.999f32, eps as f32);
                let c1 = 1.0 - b1.powi(opt.t);
                let c2 = 1.0 - b2.powi(opt.t);
                let (m, v) = (&mut opt.m[i], &mut opt.v[i]);
                for k in 0..w.len() {
                    m[k] = b1 * m[k] + (1.0 - b1) * g[k];
                    v[k] = b2 * v[k] + (1.0 - b2) * g[k] * g[k];
                    let m_hat = m[k] / c1;
                    let v_hat = v[k] / c2;
                    w[k] -= lr * m_hat / (v_hat.sqrt() + eps);
                }
            }
            OptimKind::RmsProp { alpha, eps } => {
                let (a, eps) = (alpha as f32, eps as f32);
                let v = &mut opt.v[i];
                for k in 0..w.len() {
                    v[k] = a * v[k] + (1.0 - a) * g[k] * g[k];
                    w[k] -= lr * g[k] / (v[k].sqrt() + eps);
                }
            }
        }
        p.copy_from(&w);
        Ok(None)
    }
}

impl Optim {
    /// A fresh optimiser.
    pub fn new(kind: OptimKind, lr: f64) -> Self {
        Self {
            kind,
            lr,
            t: 0,
            m: Vec::new(),
            v: Vec::new(),
        }
    }

    /// One update of `net` with `grads`.
    pub(crate) fn step<N: TensorCollection<f32, Dev>>(
        &mut self,
        net: &mut N,
        grads: &Gradients<f32, Dev>,
    ) {
        self.t += 1;
        let mut v = OptimStep {
            opt: self,
            grads,
            index: 0,
        };
        N::iter_tensors(&mut RecursiveWalker { m: net, f: &mut v }).expect("cpu visit");
    }
}

/// Collects every parameter tensor's values, in visit order.
struct CollectParams(Vec<Vec<f32>>);

impl TensorVisitor<f32, Dev> for CollectParams {
    type Viewer = ViewTensorRef;
    type Err = dfdx::tensor::CpuError;
    type E2 = f32;
    type D2 = Dev;

    fn visit<S: Shape>(
        &mut self,
        _opts: TensorOptions<S, f32, Dev>,
        t: &Tensor<S, f32, Dev>,
    ) -> Result<Option<Tensor<S, f32, Dev>>, Self::Err> {
        self.0.push(t.as_vec());
        Ok(None)
    }
}

/// Moves every parameter toward the collected source values: `t ← τ·src + (1 − τ)·t`.
struct Lerp {
    src: Vec<Vec<f32>>,
    tau: f32,
    index: usize,
}

impl TensorVisitor<f32, Dev> for Lerp {
    type Viewer = ViewTensorMut;
    type Err = dfdx::tensor::CpuError;
    type E2 = f32;
    type D2 = Dev;

    fn visit<S: Shape>(
        &mut self,
        _opts: TensorOptions<S, f32, Dev>,
        t: &mut Tensor<S, f32, Dev>,
    ) -> Result<Option<Tensor<S, f32, Dev>>, Self::Err> {
        let src = &self.src[self.index];
        self.index += 1;
        let tau = self.tau;
        let v: Vec<f32> = t
            .as_vec()
            .iter()
            .zip(src)
            .map(|(a, b)| tau * b + (1.0 - tau) * a)
            .collect();
        t.copy_from(&v);
        Ok(None)
    }
}

/// Polyak averaging of a target network: `target ← τ·src + (1 − τ)·target` for every
/// parameter (`τ = 1` copies).
pub(crate) fn soft_update<N: TensorCollection<f32, Dev>>(target: &mut N, src: &N, tau: f32) {
    let mut c = CollectParams(Vec::new());
    N::iter_tensors(&mut RecursiveWalker { m: src, f: &mut c }).expect("cpu visit");
    let mut l = Lerp {
        src: c.0,
        tau,
        index: 0,
    };
    N::iter_tensors(&mut RecursiveWalker {
        m: target,
        f: &mut l,
    })
    .expect("cpu visit");
}

// ---------------------------------------------------------------------------------------------
// Weights on disk
// ---------------------------------------------------------------------------------------------

/// Saves `net`'s weights as safetensors.
pub(crate) fn save_weights<N: SaveToSafetensors<f32, Dev>>(
    net: &N,
    path: &Path,
) -> Result<(), String> {
    net.save_safetensors(path).map_err(|e| format!("{e:?}"))
}

/// Loads safetensors weights into `net` (names and shapes must match) and rejects non-finite
/// ones: a NaN weight would make every gradient attack on the network silently a no-op.
pub(crate) fn load_weights<N: LoadFromSafetensors<f32, Dev>>(
    net: &mut N,
    path: &Path,
) -> Result<(), String> {
    net.load_safetensors(path).map_err(|e| format!("{e:?}"))?;
    let params = flat_params(net);
    match params.iter().filter(|v| !v.is_finite()).count() {
        0 => Ok(()),
        bad => Err(format!(
            "{bad} of its {} weights are NaN or infinite (the run that saved it diverged); \
             retrain it",
            params.len()
        )),
    }
}

/// All parameters of a network, flattened in visit order.
pub(crate) fn flat_params<N: TensorCollection<f32, Dev>>(net: &N) -> Vec<f32> {
    struct Collect(Vec<f32>);
    impl TensorVisitor<f32, Dev> for Collect {
        type Viewer = ViewTensorRef;
        type Err = dfdx::tensor::CpuError;
        type E2 = f32;
        type D2 = Dev;
        fn visit<S: Shape>(
            &mut self,
            _opts: TensorOptions<S, f32, Dev>,
            t: &Tensor<S, f32, Dev>,
        ) -> Result<Option<Tensor<S, f32, Dev>>, Self::Err> {
            self.0.extend(t.as_vec());
            Ok(None)
        }
    }
    let mut c = Collect(Vec::new());
    N::iter_tensors(&mut RecursiveWalker { m: net, f: &mut c }).expect("cpu visit");
    c.0
}

/// One layer of an MLP in f64, `(rows, cols, weight (row-major), bias)`.
#[cfg(test)]
pub(crate) type Layer64 = (usize, usize, Vec<f64>, Vec<f64>);

/// The weight and bias of each layer of an MLP in f64 (for the reference forward in tests).
#[cfg(test)]
pub(crate) fn mlp_layers<const O: usize>(m: &Mlp<O>) -> Vec<Layer64> {
    let f = |t: Vec<f32>| t.into_iter().map(f64::from).collect::<Vec<f64>>();
    vec![
        (
            HIDDEN,
            OBS_MAX,
            f(m.0.weight.as_vec()),
            f(m.0.bias.as_vec()),
        ),
        (HIDDEN, HIDDEN, f(m.2.weight.as_vec()), f(m.2.bias.as_vec())),
        (O, HIDDEN, f(m.4.weight.as_vec()), f(m.4.bias.as_vec())),
    ]
}

/// The f64 reference forward of an MLP on one padded input row `x` (tanh hidden layers).
#[cfg(test)]
#[allow(clippy::needless_range_loop)]
pub(crate) fn mlp64(layers: &[Layer64], mut x: Vec<f64>) -> Vec<f64> {
    for (k, (rows, cols, w, b)) in layers.iter().enumerate() {
        let mut y = vec![0.0f64; *rows];
        for r in 0..*rows {
            let mut s = b[r];
            for c in 0..*cols {
                s += w[r * cols + c] * x[c];
            }
            y[r] = if k + 1 < layers.len() { s.tanh() } else { s };
        }
        x = y;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use dfdx::prelude::*;
    use rand::SeedableRng;

    #[test]
    fn orthogonal_has_orthonormal_columns_or_rows() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for (r, c) in [(64, 32), (18, 64), (64, 64)] {
            let w = orthogonal(r, c, 1.0, &mut rng);
            let (n, len) = (r.min(c), r.max(c));
            let vec_of = |k: usize| -> Vec<f64> {
                (0..len)
                    .map(|i| if r >= c { w[i * c + k] } else { w[k * c + i] } as f64)
                    .collect()
            };
            for a in 0..n {
                for b in 0..n {
                    let d: f64 = vec_of(a).iter().zip(vec_of(b)).map(|(x, y)| x * y).sum();
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!((d - want).abs() < 1e-5, "{r}x{c} ({a},{b}) {d}");
                }
            }
        }
    }

    #[test]
    fn grad_clipping_scales_to_max_norm_and_leaves_small_grads() {
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let net = QNet::new(&dev, &mut rng);
        let x = obs_tensor(&dev, vec![1.0; 4 * OBS_MAX], 4);
        let run = |scale: f32| {
            let grads = net.alloc_grads();
            let y = net.q.forward(x.clone().traced(grads));
            (y * scale).square().sum::<(), _>().backward()
        };
        let mut g = run(10.0);
        let before = grad_norm(&net, &g);
        assert!(before > 1.0, "{before}");
        let returned = clip_grad_norm(&net, &mut g, 0.5);
        assert_eq!(returned, before);
        let after = grad_norm(&net, &g);
        assert!((after - 0.5).abs() < 1e-4, "{after}");
        // Direction kept: each gradient is a multiple of the unclipped one.
        let fresh = run(10.0);
        let a = g.get(&net.q.4.weight).as_vec();
        let b = fresh.get(&net.q.4.weight).as_vec();
        let k = (0.5 / (before + 1e-6)) as f32;
        for (x, y) in a.iter().zip(&b) {
            assert!((x - k * y).abs() <= 1e-6 * y.abs().max(1.0));
        }
        // Below the limit nothing changes.
        let mut small = run(1e-3);
        let n = grad_norm(&net, &small);
        assert!(n < 0.5);
        clip_grad_norm(&net, &mut small, 0.5);
        assert_eq!(grad_norm(&net, &small), n);
    }

    #[test]
    fn adam_first_step_moves_each_weight_by_lr() {
        // Adam's first step is lr · g/|g| (up to eps) for every element with g ≠ 0.
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut net = QNet::new(&dev, &mut rng);
        let before = flat_params(&net);
        let x = obs_tensor(&dev, vec![0.3; 2 * OBS_MAX], 2);
        let grads = net.alloc_grads();
        let g = net.q.forward(x.traced(grads)).sum::<(), _>().backward();
        let mut opt = Optim::new(OptimKind::Adam { eps: 1e-8 }, 1e-3);
        opt.step(&mut net, &g);
        let after = flat_params(&net);
        let moved: Vec<f32> = before
            .iter()
            .zip(&after)
            .map(|(a, b)| (a - b).abs())
            .collect();
        let big = moved.iter().filter(|&&d| d > 0.0).count();
        assert!(big > 1000);
        assert!(moved.iter().all(|&d| d == 0.0 || (d - 1e-3).abs() < 2e-5));
    }
}
