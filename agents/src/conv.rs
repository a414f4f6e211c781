//! The pixel encoder of the arcade games, on stable dfdx 0.13 (whose `Conv2D` needs nightly).
//!
//! A convolution here is **im2col → `Linear<K, F>`**: `im2col` is a small custom tape op that
//! lays every receptive field out as a row (forward: copy the contiguous runs of each patch;
//! backward: scatter-add them back), and a plain dfdx `Linear` multiplies the rows by the
//! filters. The parameters are ordinary `Linear`s, listed by `nn::Params` like an MLP's, so our
//! [`crate::nn::Optim`], gradient clipping and safetensors checkpoints treat both alike.
//!
//! The network ([`PixelTorso`], after the Nature-CNN of Mnih et al. 2015 and CleanRL's
//! `ppo_atari.py`, scaled to 48 × 48 frames): `[4, 48, 48]` → conv 8×8 stride 4, 16 filters,
//! ReLU (11 × 11) → conv 4×4 stride 2, 32 filters, ReLU (4 × 4) → linear 512 → 256, ReLU. The
//! actor, critic and Q heads sit on the 256 features; PPO and A2C share the torso between
//! actor and critic, as CleanRL's Atari agent does. Why this size and not the full Nature CNN
//! (32/64/64 filters, 512 features): measured on one thread (see the module tests' bench and the
//! issue note), the Nature CNN costs ≈2.4× the multiply-adds per frame (1.8 M vs 0.76 M) for
//! frames 3.5× smaller than Atari's 84 × 84, whose games are far simpler than Atari's.
//!
//! Layouts: the env's frames are CHW; the first conv's output rows are `(position, filter)`, so
//! the second conv reads an HWC image. `Geom` knows both: in CHW a patch is `c · k` runs of
//! `k` floats, in HWC `k` runs of `k · c` floats.

use crate::nn::{orthogonal, top, Dev, Param, ParamName, Params};
use dfdx::nn::modules::Linear;
use dfdx::prelude::{BuildModule, Module, ReshapeTo, SplitTape, Tensor};
use dfdx::shapes::{Const, Dtype, HasShape};
use dfdx::tensor::{PutTape, Storage, Tape, TensorFromVec};
use dfdx::tensor_ops::Device;
use rand_chacha::ChaCha8Rng;

/// Frames stacked in a pixel observation.
pub const PIXEL_C: usize = 4;
/// Frame height and width.
pub const PIXEL_HW: usize = 48;
/// Floats in a pixel observation (`4 × 48 × 48`).
pub const PIXEL_IN: usize = PIXEL_C * PIXEL_HW * PIXEL_HW;
/// Filters of the first conv.
pub const CONV1_F: usize = 16;
/// Filters of the second conv.
pub const CONV2_F: usize = 32;
/// Width of the torso's feature vector.
pub const PIXEL_FEAT: usize = 256;

/// First conv: 8 × 8, stride 4, on the CHW frames.
pub(crate) const GEOM1: Geom = Geom {
    c: PIXEL_C,
    h: PIXEL_HW,
    w: PIXEL_HW,
    k: 8,
    s: 4,
    layout: Layout::Chw,
};
const K1: usize = PIXEL_C * 8 * 8; // 256
const P1: usize = 11 * 11;
/// Second conv: 4 × 4, stride 2, on the first conv's 11 × 11 × 16 HWC output.
pub(crate) const GEOM2: Geom = Geom {
    c: CONV1_F,
    h: 11,
    w: 11,
    k: 4,
    s: 2,
    layout: Layout::Hwc,
};
const K2: usize = CONV1_F * 4 * 4; // 256
const P2: usize = 4 * 4;
const H1_LEN: usize = P1 * CONV1_F; // 1936
const FLAT: usize = P2 * CONV2_F; // 512

// The constants above must agree with the geometries (checked at compile time).
const _: () = assert!(GEOM1.patch() == K1 && GEOM1.positions() == P1);
const _: () = assert!(GEOM2.patch() == K2 && GEOM2.positions() == P2);
const _: () = assert!(GEOM2.input_len() == H1_LEN && GEOM1.input_len() == PIXEL_IN);

/// How an image is laid out in a row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Layout {
    /// Channel, row, column (the env's frames).
    Chw,
    /// Row, column, channel (a conv's output rows).
    Hwc,
}

/// A square, unpadded convolution's geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Geom {
    /// Input channels.
    pub c: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Kernel size.
    pub k: usize,
    /// Stride.
    pub s: usize,
    /// Input layout.
    pub layout: Layout,
}

impl Geom {
    /// Output height.
    pub const fn oh(&self) -> usize {
        (self.h - self.k) / self.s + 1
    }
    /// Output width.
    pub const fn ow(&self) -> usize {
        (self.w - self.k) / self.s + 1
    }
    /// Output positions.
    pub const fn positions(&self) -> usize {
        self.oh() * self.ow()
    }
    /// Floats per patch (`c · k · k`).
    pub const fn patch(&self) -> usize {
        self.c * self.k * self.k
    }
    /// Floats per input image.
    pub const fn input_len(&self) -> usize {
        self.c * self.h * self.w
    }

    /// Calls `f(src, dst, len)` for every contiguous run of one image's patches: `len` floats
    /// at offset `src` of the image go to offset `dst` of its `positions × patch` block.
    /// Patch element order: CHW `(c, ky, kx)` (as PyTorch), HWC `(ky, kx, c)`.
    #[inline]
    pub(crate) fn for_each_run(&self, mut f: impl FnMut(usize, usize, usize)) {
        let (k, s, ow) = (self.k, self.s, self.ow());
        for p in 0..self.positions() {
            let (oy, ox) = (p / ow, p % ow);
            let base = p * self.patch();
            match self.layout {
                Layout::Chw => {
                    for c in 0..self.c {
                        for ky in 0..k {
                            let src = c * self.h * self.w + (oy * s + ky) * self.w + ox * s;
                            f(src, base + (c * k + ky) * k, k);
                        }
                    }
                }
                Layout::Hwc => {
                    for ky in 0..k {
                        let src = ((oy * s + ky) * self.w + ox * s) * self.c;
                        f(src, base + ky * k * self.c, k * self.c);
                    }
                }
            }
        }
    }
}

/// im2col as a tape op: `(batch, input_len)` images → `(batch · positions, patch)` rows, one per
/// receptive field (image-major). Its backward scatter-adds each row's gradient back onto the
/// pixels it was copied from (overlapping patches add up).
///
/// # Panics
/// If `N` or `K` disagree with `g` (a programmer error: the geometries are constants).
pub(crate) fn im2col<E, const N: usize, const K: usize, T>(
    x: Tensor<(usize, Const<N>), E, Dev, T>,
    g: Geom,
) -> Tensor<(usize, Const<K>), E, Dev, T>
where
    E: Dtype,
    Dev: Device<E>,
    // dfdx's CPU buffers deref to `Vec<E>`; spelled out because the projection is opaque here.
    <Dev as Storage<E>>::Vec: std::ops::DerefMut<Target = Vec<E>>,
    T: Tape<E, Dev>,
{
    assert_eq!((N, K), (g.input_len(), g.patch()), "im2col geometry");
    let batch = x.shape().0;
    let n = g.input_len();
    let (x, mut tape) = x.split_tape();
    // The inputs (env frames, or a conv's reshaped output) are contiguous: copy the physical
    // buffer (a memcpy; `as_vec` walks strides element by element).
    let mut src = vec![E::default(); batch * n];
    x.copy_into(&mut src);
    let out = patches(&src, batch, g);
    let dev = x.device().clone();
    let out = dev.tensor_from_vec(out, (batch * g.positions(), Const::<K>));
    let (inp_ghost, out_ghost) = (x.ghost(), out.ghost());
    tape.add_backward_op(move |grads| {
        // Borrow the output gradient by moving it out, and put it back after (the public
        // `Gradients` API lends one buffer at a time).
        let go = std::mem::take(&mut **grads.get_or_alloc_mut(&out_ghost)?);
        add_patches_back(&go, batch, g, grads.get_or_alloc_mut(&inp_ghost)?);
        **grads.get_or_alloc_mut(&out_ghost)? = go;
        Ok(())
    });
    out.put_tape(tape)
}

/// Every receptive field of `batch` images (`g.input_len()` floats each) as a row, image-major:
/// im2col's forward, on plain buffers (the tape op above and [`crate::input_grad`] share it).
pub(crate) fn patches<E: Copy>(x: &[E], batch: usize, g: Geom) -> Vec<E> {
    let pp = g.positions() * g.patch();
    // The runs come in output order and tile each row, so the rows are appended, not zeroed
    // first (the buffer is large: 31k floats a frame).
    let mut out = Vec::with_capacity(batch * pp);
    for xi in x.chunks_exact(g.input_len()) {
        g.for_each_run(|s, d, len| {
            debug_assert_eq!(out.len() % pp, d, "im2col runs out of order");
            // In blocks of 8, a constant-size copy the compiler inlines: a run is one kernel
            // row (8 floats) or a few, too short for a `memmove` call per run to pay off
            // (it was 11% of an arcade PGD step).
            let mut blocks = xi[s..s + len].chunks_exact(8);
            for b in &mut blocks {
                out.extend_from_slice(b);
            }
            if !blocks.remainder().is_empty() {
                out.extend_from_slice(blocks.remainder());
            }
        });
    }
    assert_eq!(out.len(), batch * pp, "im2col runs tile the rows");
    out
}

/// im2col's backward on plain buffers: adds each row's gradient onto the pixels of `gi` it was
/// copied from (overlapping patches add up).
pub(crate) fn add_patches_back<E: Copy + std::ops::AddAssign>(
    rows: &[E],
    batch: usize,
    g: Geom,
    gi: &mut [E],
) {
    let (pp, n) = (g.positions() * g.patch(), g.input_len());
    for (gi, go) in gi[..batch * n]
        .chunks_exact_mut(n)
        .zip(rows.chunks_exact(pp))
    {
        g.for_each_run(|s, d, len| {
            for (a, &v) in gi[s..s + len].iter_mut().zip(&go[d..d + len]) {
                *a += v;
            }
        });
    }
}

/// A batch of pixel observations.
pub(crate) type PixelT<T = dfdx::tensor::NoneTape> = Tensor<(usize, Const<PIXEL_IN>), f32, Dev, T>;
/// A batch of torso features.
pub(crate) type FeatT<T = dfdx::tensor::NoneTape> = Tensor<(usize, Const<PIXEL_FEAT>), f32, Dev, T>;

/// The shared conv torso (see the module docs).
#[derive(Debug, Clone)]
pub struct PixelTorso {
    pub(crate) conv1: Linear<K1, CONV1_F, f32, Dev>,
    pub(crate) conv2: Linear<K2, CONV2_F, f32, Dev>,
    pub(crate) fc: Linear<FLAT, PIXEL_FEAT, f32, Dev>,
}

impl PixelTorso {
    /// Orthogonal init with gain √2 and zero biases (CleanRL `layer_init`).
    fn new(dev: &Dev, rng: &mut ChaCha8Rng) -> Self {
        let s2 = std::f64::consts::SQRT_2;
        let mut t = Self {
            conv1: BuildModule::build(dev),
            conv2: BuildModule::build(dev),
            fc: BuildModule::build(dev),
        };
        init_linear(&mut t.conv1, s2, rng);
        init_linear(&mut t.conv2, s2, rng);
        init_linear(&mut t.fc, s2, rng);
        t
    }

    /// `batch` frames → `batch × 256` features.
    pub(crate) fn forward<T: Tape<f32, Dev>>(&self, x: PixelT<T>) -> FeatT<T> {
        let batch = x.shape().0;
        let p1: Tensor<(usize, Const<K1>), f32, Dev, T> = im2col(x, GEOM1);
        let h1 = self.conv1.forward(p1).relu();
        let h1 = h1.reshape_like(&(batch, Const::<H1_LEN>));
        let p2: Tensor<(usize, Const<K2>), f32, Dev, T> = im2col(h1, GEOM2);
        let h2 = self.conv2.forward(p2).relu();
        let flat = h2.reshape_like(&(batch, Const::<FLAT>));
        self.fc.forward(flat).relu()
    }
}

/// Fills a `Linear` with an orthogonal `gain` matrix and zero bias.
pub(crate) fn init_linear<const I: usize, const O: usize>(
    l: &mut Linear<I, O, f32, Dev>,
    gain: f64,
    rng: &mut ChaCha8Rng,
) {
    l.weight.copy_from(&orthogonal(O, I, gain, rng));
    l.bias.copy_from(&[0.0; O]);
}

/// Outputs of the pixel heads: the first `n` are used (Atari's 18 actions fit).
pub const PIXEL_ACTIONS: usize = 32;

/// Actor-critic on pixels: one torso, an actor head (`PIXEL_ACTIONS` outputs, the first `n`
/// used) and a value head. The actor's outputs are logits, or, with a log-std row, the means
/// of a Gaussian over continuous actions (a learned adversary on frames: PA-AD's director,
/// the reachable π⁻).
#[derive(Debug, Clone)]
pub struct PixelActorCritic {
    pub(crate) torso: PixelTorso,
    pub(crate) actor: Linear<PIXEL_FEAT, PIXEL_ACTIONS, f32, Dev>,
    pub(crate) critic: Linear<PIXEL_FEAT, 1, f32, Dev>,
    /// The Gaussian head's state-independent log-std, `PIXEL_ACTIONS` long (`None`:
    /// categorical).
    pub(crate) log_std: Option<Tensor<(usize,), f32, Dev>>,
}

impl PixelActorCritic {
    /// CleanRL's Atari init: torso gain √2, actor 0.01, critic 1; a Gaussian head's log-std
    /// starts at 0 (CleanRL's continuous `actor_logstd`).
    pub(crate) fn new(dev: &Dev, gaussian: bool, rng: &mut ChaCha8Rng) -> Self {
        let torso = PixelTorso::new(dev, rng);
        let mut actor = BuildModule::build(dev);
        let mut critic = BuildModule::build(dev);
        init_linear(&mut actor, 0.01, rng);
        init_linear(&mut critic, 1.0, rng);
        Self {
            torso,
            actor,
            critic,
            log_std: gaussian
                .then(|| dev.tensor_from_vec(vec![0.0f32; PIXEL_ACTIONS], (PIXEL_ACTIONS,))),
        }
    }
}

/// Q-network on pixels: the torso and `PIXEL_ACTIONS` Q-values (the first `n` used).
#[derive(Debug, Clone)]
pub struct PixelQNet {
    pub(crate) torso: PixelTorso,
    pub(crate) q: Linear<PIXEL_FEAT, PIXEL_ACTIONS, f32, Dev>,
}

impl PixelQNet {
    /// Torso gain √2, Q head gain 1.
    pub(crate) fn new(dev: &Dev, rng: &mut ChaCha8Rng) -> Self {
        let torso = PixelTorso::new(dev, rng);
        let mut q = BuildModule::build(dev);
        init_linear(&mut q, 1.0, rng);
        Self { torso, q }
    }
}

/// A `Linear`'s weight and bias in module `module`, as dfdx names them.
fn linear_params<'a, const I: usize, const O: usize>(
    module: &'static str,
    l: &'a Linear<I, O, f32, Dev>,
) -> [(ParamName, &'a dyn Param); 2] {
    [
        (name(module, "weight"), &l.weight),
        (name(module, "bias"), &l.bias),
    ]
}

fn linear_params_mut<'a, const I: usize, const O: usize>(
    module: &'static str,
    l: &'a mut Linear<I, O, f32, Dev>,
) -> [(ParamName, &'a mut dyn Param); 2] {
    [
        (name(module, "weight"), &mut l.weight),
        (name(module, "bias"), &mut l.bias),
    ]
}

const fn name(module: &'static str, field: &'static str) -> ParamName {
    ParamName {
        module,
        index: None,
        field,
    }
}

impl PixelTorso {
    fn params(&self) -> Vec<(ParamName, &dyn Param)> {
        let mut out = Vec::with_capacity(6);
        out.extend(linear_params("torso.conv1", &self.conv1));
        out.extend(linear_params("torso.conv2", &self.conv2));
        out.extend(linear_params("torso.fc", &self.fc));
        out
    }
    fn params_mut(&mut self) -> Vec<(ParamName, &mut dyn Param)> {
        let mut out = Vec::with_capacity(6);
        out.extend(linear_params_mut("torso.conv1", &mut self.conv1));
        out.extend(linear_params_mut("torso.conv2", &mut self.conv2));
        out.extend(linear_params_mut("torso.fc", &mut self.fc));
        out
    }
}

impl Params for PixelActorCritic {
    fn params(&self) -> Vec<(ParamName, &dyn Param)> {
        let mut out = self.torso.params();
        out.extend(linear_params("actor", &self.actor));
        out.extend(linear_params("critic", &self.critic));
        if let Some(l) = &self.log_std {
            out.push((top("log_std"), l));
        }
        out
    }
    fn params_mut(&mut self) -> Vec<(ParamName, &mut dyn Param)> {
        let mut out = self.torso.params_mut();
        out.extend(linear_params_mut("actor", &mut self.actor));
        out.extend(linear_params_mut("critic", &mut self.critic));
        if let Some(l) = &mut self.log_std {
            out.push((top("log_std"), l));
        }
        out
    }
}

impl Params for PixelQNet {
    fn params(&self) -> Vec<(ParamName, &dyn Param)> {
        let mut out = self.torso.params();
        out.extend(linear_params("q", &self.q));
        out
    }
    fn params_mut(&mut self) -> Vec<(ParamName, &mut dyn Param)> {
        let mut out = self.torso.params_mut();
        out.extend(linear_params_mut("q", &mut self.q));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dfdx::nn::modules::Linear;
    use dfdx::prelude::*;
    use rand::{Rng, SeedableRng};

    // A small two-conv stack in f64 (CHW 2×7×7 → 3×3 k3 s2 → 3 filters → HWC 3×3×3 → 2×2
    // k2 s1 → 2 filters), with tanh so finite differences see a smooth function.
    const G1: Geom = Geom {
        c: 2,
        h: 7,
        w: 7,
        k: 3,
        s: 2,
        layout: Layout::Chw,
    };
    const G2: Geom = Geom {
        c: 3,
        h: 3,
        w: 3,
        k: 2,
        s: 1,
        layout: Layout::Hwc,
    };

    struct Small {
        c1: Linear<18, 3, f64, Dev>,
        c2: Linear<12, 2, f64, Dev>,
        out: Vec<f64>,
    }

    fn small(rng: &mut ChaCha8Rng, dev: &Dev) -> Small {
        let mut c1: Linear<18, 3, f64, Dev> = BuildModule::build(dev);
        let mut c2: Linear<12, 2, f64, Dev> = BuildModule::build(dev);
        let r = |n: usize, rng: &mut ChaCha8Rng| -> Vec<f64> {
            (0..n).map(|_| rng.gen_range(-0.6..0.6)).collect()
        };
        c1.weight.copy_from(&r(54, rng));
        c1.bias.copy_from(&r(3, rng));
        c2.weight.copy_from(&r(24, rng));
        c2.bias.copy_from(&r(2, rng));
        let out = r(2 * 4 * 2, rng);
        Small { c1, c2, out }
    }

    /// `Σ out ⊙ tanh(conv2(tanh(conv1(x))))` through dfdx and im2col.
    fn loss_dfdx<T: Tape<f64, Dev>>(
        m: &Small,
        x: Tensor<(usize, Const<98>), f64, Dev, T>,
        dev: &Dev,
    ) -> Tensor<(), f64, Dev, T> {
        let b = x.shape().0;
        let p1: Tensor<(usize, Const<18>), f64, Dev, T> = im2col(x, G1);
        let h1 = m.c1.forward(p1).tanh().reshape_like(&(b, Const::<27>));
        let p2: Tensor<(usize, Const<12>), f64, Dev, T> = im2col(h1, G2);
        let h2 = m.c2.forward(p2).tanh().reshape_like(&(b, Const::<8>));
        let w = dev.tensor_from_vec(m.out.clone(), (b, Const::<8>));
        (h2 * w).sum()
    }

    /// The same loss by direct convolution loops (no im2col), for the forward check.
    #[allow(clippy::needless_range_loop)]
    fn loss_direct(w1: &[f64], b1: &[f64], w2: &[f64], b2: &[f64], out: &[f64], x: &[f64]) -> f64 {
        let batch = x.len() / 98;
        let mut total = 0.0;
        for b in 0..batch {
            let xi = &x[b * 98..(b + 1) * 98];
            // conv1: CHW input [2,7,7], weight [3][c][ky][kx] → h1[oy][ox][f] (HWC).
            let mut h1 = [[[0.0f64; 3]; 3]; 3];
            for oy in 0..3 {
                for ox in 0..3 {
                    for f in 0..3 {
                        let mut s = b1[f];
                        for c in 0..2 {
                            for ky in 0..3 {
                                for kx in 0..3 {
                                    s += w1[f * 18 + c * 9 + ky * 3 + kx]
                                        * xi[c * 49 + (oy * 2 + ky) * 7 + ox * 2 + kx];
                                }
                            }
                        }
                        h1[oy][ox][f] = s.tanh();
                    }
                }
            }
            // conv2: HWC input, weight [2][ky][kx][c].
            for oy in 0..2 {
                for ox in 0..2 {
                    for f in 0..2 {
                        let mut s = b2[f];
                        for ky in 0..2 {
                            for kx in 0..2 {
                                for c in 0..3 {
                                    s += w2[f * 12 + ky * 6 + kx * 3 + c] * h1[oy + ky][ox + kx][c];
                                }
                            }
                        }
                        total += out[b * 8 + (oy * 2 + ox) * 2 + f] * s.tanh();
                    }
                }
            }
        }
        total
    }

    #[test]
    fn conv_forward_matches_direct_convolution() {
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let m = small(&mut rng, &dev);
        let x: Vec<f64> = (0..2 * 98).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let got = loss_dfdx(&m, dev.tensor_from_vec(x.clone(), (2, Const::<98>)), &dev).array();
        let want = loss_direct(
            &m.c1.weight.as_vec(),
            &m.c1.bias.as_vec(),
            &m.c2.weight.as_vec(),
            &m.c2.bias.as_vec(),
            &m.out,
            &x,
        );
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    }

    /// Gradients w.r.t. the input and both conv weights against f64 central differences.
    #[test]
    fn conv_gradients_match_f64_finite_differences() {
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let m = small(&mut rng, &dev);
        let x: Vec<f64> = (0..2 * 98).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let xt = dev.tensor_from_vec(x.clone(), (2, Const::<98>));
        let g = loss_dfdx(&m, xt.leaky_trace(), &dev).backward();
        let gx = g.get(&xt).as_vec();
        let gw1 = g.get(&m.c1.weight).as_vec();
        let gw2 = g.get(&m.c2.weight).as_vec();
        let (w1, b1, w2, b2) = (
            m.c1.weight.as_vec(),
            m.c1.bias.as_vec(),
            m.c2.weight.as_vec(),
            m.c2.bias.as_vec(),
        );
        let h = 1e-6;
        let fd = |f: &dyn Fn(f64) -> f64| (f(h) - f(-h)) / (2.0 * h);
        let close = |a: f64, b: f64, what: &str| {
            assert!(
                (a - b).abs() <= 1e-7 * b.abs().max(1.0),
                "{what}: {a} vs fd {b}"
            );
        };
        let mut nonzero = 0;
        for i in 0..x.len() {
            let want = fd(&|d| {
                let mut y = x.clone();
                y[i] += d;
                loss_direct(&w1, &b1, &w2, &b2, &m.out, &y)
            });
            close(gx[i], want, &format!("d/dx[{i}]"));
            nonzero += usize::from(want.abs() > 1e-9);
        }
        // Stride 2 with kernel 3 over 7 px touches every pixel; corners once, others more.
        assert!(nonzero > 150, "{nonzero}");
        for i in 0..w1.len() {
            let want = fd(&|d| {
                let mut w = w1.clone();
                w[i] += d;
                loss_direct(&w, &b1, &w2, &b2, &m.out, &x)
            });
            close(gw1[i], want, &format!("d/dw1[{i}]"));
        }
        for i in 0..w2.len() {
            let want = fd(&|d| {
                let mut w = w2.clone();
                w[i] += d;
                loss_direct(&w1, &b1, &w, &b2, &m.out, &x)
            });
            close(gw2[i], want, &format!("d/dw2[{i}]"));
        }
    }

    #[test]
    fn torso_shapes_and_batch_independence() {
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let t = PixelTorso::new(&dev, &mut rng);
        let x: Vec<f32> = (0..2 * PIXEL_IN).map(|_| rng.gen_range(0.0..1.0)).collect();
        let both = t
            .forward(dev.tensor_from_vec(x.clone(), (2, Const::<PIXEL_IN>)))
            .as_vec();
        let second = t
            .forward(dev.tensor_from_vec(x[PIXEL_IN..].to_vec(), (1, Const::<PIXEL_IN>)))
            .as_vec();
        assert_eq!(both.len(), 2 * PIXEL_FEAT);
        for (a, b) in both[PIXEL_FEAT..].iter().zip(&second) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        assert!(both.iter().any(|&v| v > 0.0), "ReLU features all dead");
    }
}
