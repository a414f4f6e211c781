//! Neural networks on dfdx, and the only module that names dfdx types.
//!
//! - [`Mlp`]: a multilayer perceptron sized at run time: hidden widths and activation from
//!   an [`MlpSpec`] (CleanRL's 64-64 tanh by default), input and output widths from the env.
//! - [`ActorCriticNet`]: CleanRL's separate actor and critic MLPs, plus a state-independent
//!   log-std row (used only by Gaussian policies). [`QNet`]: one MLP with an output per
//!   action (DQN).
//! - Orthogonal init (gain √2 hidden, 0.01 policy head, 1 value head, zero biases), as
//!   CleanRL's `layer_init`.
//! - `Params`: every network lists its parameter tensors, named as in its safetensors
//!   file, in a fixed order. One walk over that list serves global-norm gradient clipping
//!   (`clip_grad_norm`; dfdx has none), our own Adam and RMSprop ([`Optim`], whose state can
//!   be saved, so a resumed run continues bit for bit), Polyak averaging and the weights on
//!   disk.
//!
//! dfdx 0.13's `Linear` takes its sizes as const generics, and its module machinery
//! (`TensorCollection`) only visits const-shaped tensors, so an MLP here is weight and bias
//! tensors of runtime dims (`Dense`), multiplied with the same `matmul` and broadcast add
//! `Linear` makes: a network computes bit for bit what the const-generic one of the same
//! shape did.
//!
//! An MLP's input and output are at least [`MIN_WIDTH`] wide: narrower observations are
//! zero-padded and surplus outputs masked, as every network was before sizes were chosen at
//! run time, so a zoo entry retrained today reproduces its committed checkpoint bit for bit.
//! Padding leaves the function and the init unchanged in distribution (a subset of
//! orthonormal columns, or rows, is still orthonormal) and costs a few percent of a 64 × 64
//! layer's work. Wider envs get exactly their widths; the metadata records both.

use dfdx::prelude::{
    Axes2, Axis, Const, Cpu, Gradients, NoneTape, OwnedTape, RealizeTo, Shape, Tape, Tensor,
};
use dfdx::shapes::HasShape;
use dfdx::tensor::TensorFromVec;
use dfdx::tensor_ops::{BroadcastTo, PermuteTo, TryMatMul};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The narrowest input and output of an MLP (narrower observations are zero-padded, surplus
/// outputs masked; see the module docs).
pub const MIN_WIDTH: usize = 32;
/// The default hidden width (CleanRL's).
pub const HIDDEN: usize = 64;

/// The dfdx device (CPU).
pub(crate) type Dev = Cpu;

/// The tape every trained tensor carries on [`Dev`].
pub(crate) type Tp = OwnedTape<f32, Dev>;

/// A batch of rows of a runtime width, with tape `T`.
pub(crate) type Rows<T = NoneTape> = Tensor<(usize, usize), f32, Dev, T>;

/// The hidden activation of an MLP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `tanh` (CleanRL's PPO, SA-PPO's and ATLA's MLPs).
    #[default]
    Tanh,
    /// `max(0, x)`.
    Relu,
}

impl Activation {
    /// Its name in metadata and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Tanh => "tanh",
            Activation::Relu => "relu",
        }
    }

    /// The activation called `name`.
    ///
    /// # Errors
    /// An unknown name, listing the known ones.
    pub fn parse(name: &str) -> Result<Self, String> {
        match name {
            "tanh" => Ok(Activation::Tanh),
            "relu" => Ok(Activation::Relu),
            other => Err(format!("unknown activation `{other}`; known: tanh, relu")),
        }
    }

    pub(crate) fn apply<T: Tape<f32, Dev>>(self, x: Rows<T>) -> Rows<T> {
        match self {
            Activation::Tanh => x.tanh(),
            Activation::Relu => x.relu(),
        }
    }
}

/// The part of an MLP's shape a user chooses: its hidden layers (the env fixes the input
/// and output widths).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpSpec {
    /// Width of each hidden layer, input side first (at least one).
    pub hidden: Vec<usize>,
    /// Activation after every hidden layer.
    pub activation: Activation,
}

impl Default for MlpSpec {
    /// CleanRL's 64-64 tanh.
    fn default() -> Self {
        Self {
            hidden: vec![HIDDEN, HIDDEN],
            activation: Activation::Tanh,
        }
    }
}

impl MlpSpec {
    /// Whether it is the default 64-64 tanh (configs leave it out then).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Checks it describes a network.
    ///
    /// # Errors
    /// No hidden layer, a zero width, or more than 16,384 units in a layer, as a reason.
    pub fn validate(&self) -> Result<(), String> {
        if self.hidden.is_empty() {
            return Err("needs at least one hidden layer (e.g. 64,64)".into());
        }
        if let Some(w) = self.hidden.iter().find(|&&w| w == 0 || w > 16_384) {
            return Err(format!(
                "hidden width {w}: each layer needs 1 to 16384 units"
            ));
        }
        Ok(())
    }

    /// Parses `--hidden 256,256`.
    ///
    /// # Errors
    /// A width that is not a positive integer.
    pub fn parse_hidden(text: &str) -> Result<Vec<usize>, String> {
        text.split(',')
            .map(|w| {
                w.trim()
                    .parse::<usize>()
                    .ok()
                    .filter(|&w| w > 0)
                    .ok_or_else(|| {
                        format!("`{text}`: hidden widths are positive integers, e.g. 256,256")
                    })
            })
            .collect()
    }
}

/// One parameter tensor, whatever its shape, as the optimiser, the gradient clipping and
/// the weights on disk see it.
pub(crate) trait Param {
    /// Its dims.
    fn dims(&self) -> Vec<usize>;
    /// Its values, row-major.
    fn values(&self) -> Vec<f32>;
    /// Overwrites its values.
    fn set_values(&mut self, v: &[f32]);
    /// Its gradient in `grads` (allocated by [`Params::alloc_grads`]).
    fn grad(&self, grads: &Gradients<f32, Dev>) -> Vec<f32>;
    /// Multiplies its gradient in `grads` by `factor`.
    fn scale_grad(&self, grads: &mut Gradients<f32, Dev>, factor: f32);
    /// Allocates a zero gradient for it in `grads`.
    fn alloc_grad(&self, grads: &mut Gradients<f32, Dev>);
}

impl<S: Shape> Param for Tensor<S, f32, Dev> {
    fn dims(&self) -> Vec<usize> {
        self.shape().concrete().into_iter().collect()
    }
    // `copy_into`, a memcpy of the contiguous buffer, not `as_vec`, which walks the strides.
    fn values(&self) -> Vec<f32> {
        let mut v = vec![0.0; self.shape().num_elements()];
        self.copy_into(&mut v);
        v
    }
    fn set_values(&mut self, v: &[f32]) {
        self.copy_from(v);
    }
    fn grad(&self, grads: &Gradients<f32, Dev>) -> Vec<f32> {
        let mut v = vec![0.0; self.shape().num_elements()];
        grads.get(self).copy_into(&mut v);
        v
    }
    fn scale_grad(&self, grads: &mut Gradients<f32, Dev>, factor: f32) {
        for v in grads.get_or_alloc_mut(self).expect("cpu alloc").iter_mut() {
            *v *= factor;
        }
    }
    fn alloc_grad(&self, grads: &mut Gradients<f32, Dev>) {
        grads.try_alloc_for(self).expect("cpu alloc");
    }
}

/// A parameter's name in the safetensors file, such as `actor.2.weight`: the non-empty parts
/// of `module`, `index` and `field` joined by dots (as dfdx names a module's tensors). Kept
/// in parts so the optimiser's walk over the parameters allocates no strings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ParamName {
    /// The module path (`actor`, `torso.conv1`; empty at the top level).
    pub(crate) module: &'static str,
    /// The layer's index in an MLP (dfdx's tuple index: `2k` for layer `k`).
    pub(crate) index: Option<usize>,
    /// `weight`, `bias`, `log_std`.
    pub(crate) field: &'static str,
}

impl std::fmt::Display for ParamName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if !self.module.is_empty() {
            write!(f, "{}.", self.module)?;
        }
        if let Some(i) = self.index {
            write!(f, "{i}.")?;
        }
        f.write_str(self.field)
    }
}

/// A network's parameters, each with its name in the safetensors file, in one fixed order
/// (the optimiser's moments are indexed by it, so it never changes for a saved network).
pub(crate) trait Params {
    /// Every parameter, in order.
    fn params(&self) -> Vec<(ParamName, &dyn Param)>;
    /// Every parameter, in the same order, to update.
    fn params_mut(&mut self) -> Vec<(ParamName, &mut dyn Param)>;

    /// Zeroed gradients for every parameter.
    fn alloc_grads(&self) -> Gradients<f32, Dev> {
        let mut g = Gradients::leaky();
        for (_, p) in self.params() {
            p.alloc_grad(&mut g);
        }
        g
    }
}

/// A fully connected layer `y = x·Wᵀ + b` with runtime widths, computed as dfdx's `Linear`
/// computes it (a matmul with the permuted weight, then a broadcast add).
#[derive(Debug, Clone)]
pub(crate) struct Dense {
    /// `outputs × inputs`.
    pub(crate) weight: Tensor<(usize, usize), f32, Dev>,
    /// `outputs`.
    pub(crate) bias: Tensor<(usize,), f32, Dev>,
}

impl Dense {
    /// Orthogonal weights times `gain`, zero bias.
    fn new(dev: &Dev, inputs: usize, outputs: usize, gain: f64, rng: &mut ChaCha8Rng) -> Self {
        Self {
            weight: dev.tensor_from_vec(orthogonal(outputs, inputs, gain, rng), (outputs, inputs)),
            bias: dev.tensor_from_vec(vec![0.0; outputs], (outputs,)),
        }
    }

    /// Input width.
    pub(crate) fn inputs(&self) -> usize {
        self.weight.shape().1
    }

    /// Output width.
    pub(crate) fn outputs(&self) -> usize {
        self.weight.shape().0
    }

    pub(crate) fn forward<T: Tape<f32, Dev>>(&self, x: Rows<T>) -> Rows<T> {
        let w = self
            .weight
            .retaped::<T>()
            .permute::<(usize, usize), Axes2<1, 0>>();
        let o = x.matmul(w);
        // dfdx's broadcast kernels index with the shape's dims: a const width turns their
        // divisions into shifts, which made the 64-64 nets' updates 2% faster (bench train).
        // Same operation, same bits, whichever path adds the bias.
        match o.shape().1 {
            HIDDEN => add_bias::<HIDDEN, T>(o, &self.bias),
            MIN_WIDTH => add_bias::<MIN_WIDTH, T>(o, &self.bias),
            1 => add_bias::<1, T>(o, &self.bias),
            _ => {
                let shape = *o.shape();
                o + self
                    .bias
                    .retaped::<T>()
                    .broadcast_like::<(usize, usize), Axis<0>>(&shape)
            }
        }
    }
}

/// `o + b` row by row, with the width `N` as a const (see [`Dense::forward`]).
fn add_bias<const N: usize, T: Tape<f32, Dev>>(
    o: Rows<T>,
    bias: &Tensor<(usize,), f32, Dev>,
) -> Rows<T> {
    let batch = o.shape().0;
    let (Ok(o), Ok(b)) = (
        o.try_realize::<(usize, Const<N>)>(),
        bias.clone().try_realize::<(Const<N>,)>(),
    ) else {
        unreachable!("the caller matched the width {N}")
    };
    let sum = o + b.retaped::<T>().broadcast_like(&(batch, Const::<N>));
    match sum.try_realize::<(usize, usize)>() {
        Ok(s) => s,
        Err(_) => unreachable!("a const width realizes as a runtime one"),
    }
}

/// An MLP: `Dense` layers with the activation between them (none after the last).
#[derive(Debug, Clone)]
pub struct Mlp {
    pub(crate) layers: Vec<Dense>,
    pub(crate) activation: Activation,
}

impl Mlp {
    /// `input → spec.hidden… → output`, initialised as CleanRL's `layer_init`: orthogonal
    /// weights, gain √2 for the hidden layers and `head_gain` for the last, zero biases.
    pub(crate) fn new(
        dev: &Dev,
        input: usize,
        spec: &MlpSpec,
        output: usize,
        head_gain: f64,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let s2 = std::f64::consts::SQRT_2;
        let mut layers = Vec::with_capacity(spec.hidden.len() + 1);
        let mut width = input;
        for &h in &spec.hidden {
            layers.push(Dense::new(dev, width, h, s2, rng));
            width = h;
        }
        layers.push(Dense::new(dev, width, output, head_gain, rng));
        Self {
            layers,
            activation: spec.activation,
        }
    }

    /// Floats per input row.
    pub(crate) fn input(&self) -> usize {
        self.layers[0].inputs()
    }

    /// Outputs per row.
    pub(crate) fn output(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs()
    }

    /// Its hidden layers.
    pub(crate) fn spec(&self) -> MlpSpec {
        MlpSpec {
            hidden: self.layers[..self.layers.len() - 1]
                .iter()
                .map(Dense::outputs)
                .collect(),
            activation: self.activation,
        }
    }

    /// The outputs of a batch of rows.
    pub(crate) fn forward<T: Tape<f32, Dev>>(&self, mut x: Rows<T>) -> Rows<T> {
        let last = self.layers.len() - 1;
        for (k, l) in self.layers.iter().enumerate() {
            x = l.forward(x);
            if k < last {
                x = self.activation.apply(x);
            }
        }
        x
    }

    /// Its parameters in module `module`: layer `k` is `{module}.{2k}.weight` and `.bias`,
    /// the names dfdx gives a tuple `(Linear, Tanh, Linear, …)`, so old checkpoints load.
    fn params_under(&self, module: &'static str) -> Vec<(ParamName, &dyn Param)> {
        let mut out: Vec<(ParamName, &dyn Param)> = Vec::with_capacity(2 * self.layers.len());
        for (k, l) in self.layers.iter().enumerate() {
            let name = |field| ParamName {
                module,
                index: Some(2 * k),
                field,
            };
            out.push((name("weight"), &l.weight));
            out.push((name("bias"), &l.bias));
        }
        out
    }

    fn params_under_mut(&mut self, module: &'static str) -> Vec<(ParamName, &mut dyn Param)> {
        let mut out: Vec<(ParamName, &mut dyn Param)> = Vec::with_capacity(2 * self.layers.len());
        for (k, l) in self.layers.iter_mut().enumerate() {
            let name = |field| ParamName {
                module,
                index: Some(2 * k),
                field,
            };
            out.push((name("weight"), &mut l.weight));
            out.push((name("bias"), &mut l.bias));
        }
        out
    }
}

impl Params for Mlp {
    fn params(&self) -> Vec<(ParamName, &dyn Param)> {
        self.params_under("")
    }
    fn params_mut(&mut self) -> Vec<(ParamName, &mut dyn Param)> {
        self.params_under_mut("")
    }
}

/// The name of a top-level tensor such as `log_std`.
pub(crate) const fn top(field: &'static str) -> ParamName {
    ParamName {
        module: "",
        index: None,
        field,
    }
}

/// Actor and critic of PPO and A2C (separate MLPs, as CleanRL's `Agent`).
#[derive(Debug, Clone)]
pub struct ActorCriticNet {
    /// Logits (categorical) or means (Gaussian); at least [`MIN_WIDTH`] outputs, the first
    /// `n` used.
    pub(crate) actor: Mlp,
    /// `V(s)`.
    pub(crate) critic: Mlp,
    /// State-independent log-std of Gaussian policies (unused by categorical ones), as wide
    /// as the actor's output.
    pub(crate) log_std: Tensor<(usize,), f32, Dev>,
}

impl Params for ActorCriticNet {
    fn params(&self) -> Vec<(ParamName, &dyn Param)> {
        let mut p = self.actor.params_under("actor");
        p.extend(self.critic.params_under("critic"));
        p.push((top("log_std"), &self.log_std));
        p
    }
    fn params_mut(&mut self) -> Vec<(ParamName, &mut dyn Param)> {
        let mut p = self.actor.params_under_mut("actor");
        p.extend(self.critic.params_under_mut("critic"));
        p.push((top("log_std"), &mut self.log_std));
        p
    }
}

/// The Q-network of DQN.
#[derive(Debug, Clone)]
pub struct QNet {
    /// `Q(s, ·)`: at least [`MIN_WIDTH`] outputs, the first `n` used.
    pub(crate) q: Mlp,
}

impl Params for QNet {
    fn params(&self) -> Vec<(ParamName, &dyn Param)> {
        self.q.params_under("q")
    }
    fn params_mut(&mut self) -> Vec<(ParamName, &mut dyn Param)> {
        self.q.params_under_mut("q")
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

impl ActorCriticNet {
    /// A freshly initialised actor-critic on `input` floats with `output` actor outputs
    /// (log-std 0, as CleanRL).
    pub(crate) fn new(
        dev: &Dev,
        input: usize,
        spec: &MlpSpec,
        output: usize,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let actor = Mlp::new(dev, input, spec, output, 0.01, rng);
        let critic = Mlp::new(dev, input, spec, 1, 1.0, rng);
        let log_std = dev.tensor_from_vec(vec![0.0f32; output], (output,));
        Self {
            actor,
            critic,
            log_std,
        }
    }
}

impl QNet {
    /// A freshly initialised Q-network (orthogonal, head gain 1).
    pub(crate) fn new(
        dev: &Dev,
        input: usize,
        spec: &MlpSpec,
        output: usize,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        Self {
            q: Mlp::new(dev, input, spec, output, 1.0, rng),
        }
    }
}

#[cfg(test)]
impl ActorCriticNet {
    /// A 64-64 tanh actor-critic of [`MIN_WIDTH`] inputs and outputs (tests).
    pub(crate) fn padded(dev: &Dev, rng: &mut ChaCha8Rng) -> Self {
        Self::new(dev, MIN_WIDTH, &MlpSpec::default(), MIN_WIDTH, rng)
    }
}

#[cfg(test)]
impl QNet {
    /// A 64-64 tanh Q-network of [`MIN_WIDTH`] inputs and outputs (tests).
    pub(crate) fn padded(dev: &Dev, rng: &mut ChaCha8Rng) -> Self {
        Self::new(dev, MIN_WIDTH, &MlpSpec::default(), MIN_WIDTH, rng)
    }
}

/// A batch of `batch` prepared rows of `width` floats.
pub(crate) fn rows(dev: &Dev, x: Vec<f32>, batch: usize, width: usize) -> Rows {
    dev.tensor_from_vec(x, (batch, width))
}

/// Forward of an MLP without a tape: `batch × output` values, row-major.
pub(crate) fn mlp_forward(m: &Mlp, x: Rows) -> Vec<f32> {
    m.forward(x).as_vec()
}

// ---------------------------------------------------------------------------------------------
// Gradient clipping
// ---------------------------------------------------------------------------------------------

/// The global L2 norm of all of `net`'s parameter gradients.
pub(crate) fn grad_norm<N: Params + ?Sized>(net: &N, grads: &Gradients<f32, Dev>) -> f64 {
    let total: f64 = net
        .params()
        .into_iter()
        .map(|(_, p)| {
            p.grad(grads)
                .iter()
                .map(|&v| f64::from(v) * f64::from(v))
                .sum::<f64>()
        })
        .sum();
    total.sqrt()
}

/// Global-norm gradient clipping, as `torch.nn.utils.clip_grad_norm_`: if the norm over all
/// parameters exceeds `max_norm`, every gradient is scaled by `max_norm / (norm + 1e-6)`.
/// Returns the norm before clipping.
pub(crate) fn clip_grad_norm<N: Params + ?Sized>(
    net: &N,
    grads: &mut Gradients<f32, Dev>,
    max_norm: f64,
) -> f64 {
    let norm = grad_norm(net, grads);
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        for (_, p) in net.params() {
            p.scale_grad(grads, coef as f32);
        }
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
    #[allow(clippy::needless_range_loop)] // element-wise update of four parallel buffers
    pub(crate) fn step<N: Params + ?Sized>(&mut self, net: &mut N, grads: &Gradients<f32, Dev>) {
        self.t += 1;
        for (i, (_, p)) in net.params_mut().into_iter().enumerate() {
            let g = p.grad(grads);
            let mut w = p.values();
            if self.m.len() <= i {
                self.m.push(vec![0.0; w.len()]);
                self.v.push(vec![0.0; w.len()]);
            }
            let lr = self.lr as f32;
            match self.kind {
                OptimKind::Adam { eps } => {
                    let (b1, b2, eps) = (0.9f32, 0.999f32, eps as f32);
                    let c1 = 1.0 - b1.powi(self.t);
                    let c2 = 1.0 - b2.powi(self.t);
                    let (m, v) = (&mut self.m[i], &mut self.v[i]);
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
                    let v = &mut self.v[i];
                    for k in 0..w.len() {
                        v[k] = a * v[k] + (1.0 - a) * g[k] * g[k];
                        w[k] -= lr * g[k] / (v[k].sqrt() + eps);
                    }
                }
            }
            p.set_values(&w);
        }
    }
}

/// Polyak averaging of a target network: `target ← τ·src + (1 − τ)·target` for every
/// parameter (`τ = 1` copies).
pub(crate) fn soft_update<N: Params + ?Sized>(target: &mut N, src: &N, tau: f32) {
    let src: Vec<Vec<f32>> = src.params().into_iter().map(|(_, p)| p.values()).collect();
    for ((_, t), s) in target.params_mut().into_iter().zip(&src) {
        let v: Vec<f32> = t
            .values()
            .iter()
            .zip(s)
            .map(|(a, b)| tau * b + (1.0 - tau) * a)
            .collect();
        t.set_values(&v);
    }
}

// ---------------------------------------------------------------------------------------------
// Weights on disk
// ---------------------------------------------------------------------------------------------

/// Saves `net`'s weights as safetensors (little-endian f32, one tensor per parameter, named
/// as [`Params`] lists them).
pub(crate) fn save_weights<N: Params + ?Sized>(net: &N, path: &Path) -> Result<(), String> {
    let tensors: Vec<(String, Vec<usize>, Vec<u8>)> = net
        .params()
        .into_iter()
        .map(|(name, p)| {
            let bytes = p.values().iter().flat_map(|v| v.to_le_bytes()).collect();
            (name.to_string(), p.dims(), bytes)
        })
        .collect();
    let views = tensors
        .iter()
        .map(|(name, dims, bytes)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, dims.clone(), bytes)
                .map(|v| (name.clone(), v))
                .map_err(|e| format!("{e:?}"))
        })
        .collect::<Result<Vec<_>, String>>()?;
    safetensors::serialize_to_file(views, &None, path).map_err(|e| format!("{e:?}"))
}

/// Loads safetensors weights into `net` (every parameter's name and dims must be in the
/// file) and rejects non-finite ones: a NaN weight would make every gradient attack on the
/// network silently a no-op.
pub(crate) fn load_weights<N: Params + ?Sized>(net: &mut N, path: &Path) -> Result<(), String> {
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    let file = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| format!("{e:?}"))?;
    let mut bad = 0;
    let mut total = 0;
    for (name, p) in net.params_mut() {
        let name = name.to_string();
        let t = file
            .tensor(&name)
            .map_err(|_| format!("it has no tensor `{name}`"))?;
        if t.dtype() != safetensors::Dtype::F32 || t.shape() != p.dims().as_slice() {
            return Err(format!(
                "tensor `{name}` is {:?} {:?}; the network's is F32 {:?}",
                t.dtype(),
                t.shape(),
                p.dims()
            ));
        }
        let v: Vec<f32> = t
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        bad += v.iter().filter(|x| !x.is_finite()).count();
        total += v.len();
        p.set_values(&v);
    }
    match bad {
        0 => Ok(()),
        bad => Err(format!(
            "{bad} of its {total} weights are NaN or infinite (the run that saved it diverged); \
             retrain it"
        )),
    }
}

/// All parameters of a network, flattened in order.
#[cfg(test)]
pub(crate) fn flat_params<N: Params + ?Sized>(net: &N) -> Vec<f32> {
    net.params()
        .into_iter()
        .flat_map(|(_, p)| p.values())
        .collect()
}

/// One layer of an MLP in f64, `(rows, cols, weight (row-major), bias)`.
#[cfg(test)]
pub(crate) type Layer64 = (usize, usize, Vec<f64>, Vec<f64>);

/// The weight and bias of each layer of an MLP in f64 (for the reference forward in tests).
#[cfg(test)]
pub(crate) fn mlp_layers(m: &Mlp) -> Vec<Layer64> {
    let f = |t: Vec<f32>| t.into_iter().map(f64::from).collect::<Vec<f64>>();
    m.layers
        .iter()
        .map(|l| {
            (
                l.outputs(),
                l.inputs(),
                f(l.weight.as_vec()),
                f(l.bias.as_vec()),
            )
        })
        .collect()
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

    /// The runtime-sized MLP computes what dfdx's const-generic `(Linear, Tanh, Linear, Tanh,
    /// Linear)` of the same shape computed, bit for bit: outputs, the input gradient and every
    /// parameter's gradient. Every network trained before sizes were chosen at run time was
    /// that stack, so its checkpoint still gives the same numbers; and a network's safetensors
    /// names are the stack's, so the stack loads what the runtime network saves.
    #[test]
    fn runtime_mlp_is_the_const_generic_stack_bit_for_bit() {
        use dfdx::nn::modules::{Linear, Tanh};
        type Stack = (
            Linear<MIN_WIDTH, HIDDEN, f32, Dev>,
            Tanh,
            Linear<HIDDEN, HIDDEN, f32, Dev>,
            Tanh,
            Linear<HIDDEN, MIN_WIDTH, f32, Dev>,
        );
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let net = ActorCriticNet::padded(&dev, &mut rng);
        let dir = std::env::temp_dir().join(format!("feint-nn-stack-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("actor.safetensors");
        save_weights(&net.actor, &path).unwrap();
        let mut stack: Stack = BuildModule::build(&dev);
        stack.load_safetensors(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        let batch = 7;
        let x: Vec<f32> = (0..batch * MIN_WIDTH)
            .map(|i| ((i * 37 % 101) as f32 / 17.0) - 3.0)
            .collect();
        let gy: Vec<f32> = (0..batch * MIN_WIDTH)
            .map(|i| ((i * 53 % 89) as f32 / 44.0) - 1.0)
            .collect();
        let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<u32>>();

        let xr = rows(&dev, x.clone(), batch, MIN_WIDTH);
        let yr = net.actor.forward(xr.leaky_trace());
        let out_r = yr.as_vec();
        let gr = (yr * rows(&dev, gy.clone(), batch, MIN_WIDTH))
            .sum::<(), _>()
            .backward();
        let xc = dev.tensor_from_vec(x, (batch, Const::<MIN_WIDTH>));
        let yc = stack.forward(xc.leaky_trace());
        let out_c = yc.as_vec();
        let gyc = dev.tensor_from_vec(gy, (batch, Const::<MIN_WIDTH>));
        let gc = (yc * gyc).sum::<(), _>().backward();

        assert_eq!(bits(out_r), bits(out_c), "outputs");
        assert_eq!(
            bits(gr.get(&xr).as_vec()),
            bits(gc.get(&xc).as_vec()),
            "input gradient"
        );
        let layers = &net.actor.layers;
        let pairs = [
            (
                gr.get(&layers[0].weight).as_vec(),
                gc.get(&stack.0.weight).as_vec(),
            ),
            (
                gr.get(&layers[0].bias).as_vec(),
                gc.get(&stack.0.bias).as_vec(),
            ),
            (
                gr.get(&layers[1].weight).as_vec(),
                gc.get(&stack.2.weight).as_vec(),
            ),
            (
                gr.get(&layers[2].weight).as_vec(),
                gc.get(&stack.4.weight).as_vec(),
            ),
            (
                gr.get(&layers[2].bias).as_vec(),
                gc.get(&stack.4.bias).as_vec(),
            ),
        ];
        for (k, (a, b)) in pairs.into_iter().enumerate() {
            assert!(a.iter().any(|&v| v != 0.0), "parameter {k} has a gradient");
            assert_eq!(bits(a), bits(b), "parameter gradient {k}");
        }
    }

    /// Weights round-trip through safetensors exactly, whatever the size; a file of another
    /// shape is an error naming the tensor.
    #[test]
    fn weights_round_trip_and_a_wrong_shape_is_named() {
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let spec = MlpSpec {
            hidden: vec![256, 256],
            activation: Activation::Relu,
        };
        let net = ActorCriticNet::new(&dev, 100, &spec, 6, &mut rng);
        let dir = std::env::temp_dir().join(format!("feint-nn-rt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("w.safetensors");
        save_weights(&net, &path).unwrap();
        let mut back = ActorCriticNet::new(&dev, 100, &spec, 6, &mut ChaCha8Rng::seed_from_u64(11));
        assert_ne!(flat_params(&back), flat_params(&net));
        load_weights(&mut back, &path).unwrap();
        assert_eq!(flat_params(&back), flat_params(&net));
        let mut other = ActorCriticNet::padded(&dev, &mut rng);
        let err = load_weights(&mut other, &path).unwrap_err();
        assert!(
            err.contains("actor.0.weight") && err.contains("[256, 100]"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn hidden_sizes_parse_and_validate() {
        assert_eq!(MlpSpec::parse_hidden("256,256"), Ok(vec![256, 256]));
        assert_eq!(MlpSpec::parse_hidden(" 8 "), Ok(vec![8]));
        for bad in ["", "0,64", "64,,64", "a"] {
            assert!(MlpSpec::parse_hidden(bad).is_err(), "{bad}");
        }
        let none = MlpSpec {
            hidden: vec![],
            activation: Activation::Tanh,
        };
        assert!(none.validate().is_err());
        assert!(MlpSpec::default().validate().is_ok());
        assert_eq!(Activation::parse("relu"), Ok(Activation::Relu));
        assert!(Activation::parse("gelu")
            .unwrap_err()
            .contains("tanh, relu"));
    }

    #[test]
    fn grad_clipping_scales_to_max_norm_and_leaves_small_grads() {
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let net = QNet::padded(&dev, &mut rng);
        let x = rows(&dev, vec![1.0; 4 * MIN_WIDTH], 4, MIN_WIDTH);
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
        let a = g.get(&net.q.layers[2].weight).as_vec();
        let b = fresh.get(&net.q.layers[2].weight).as_vec();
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
        let mut net = QNet::padded(&dev, &mut rng);
        let before = flat_params(&net);
        let x = rows(&dev, vec![0.3; 2 * MIN_WIDTH], 2, MIN_WIDTH);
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
