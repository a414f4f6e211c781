//! The policy networks without dfdx's tape: what every gradient-based attack asks for, FGSM
//! once per step and PGD ten times, on the MLPs of [`crate::nn`] and the pixel
//! networks of [`crate::conv`].
//!
//! Through dfdx's tape (`x.leaky_trace()`, then `backward`) a call also computes the gradient
//! of every weight and bias (a third of the multiply-adds, and buffers zeroed and copied for
//! each) and records every operation, which an attack throws away; for the small MLPs the
//! bookkeeping costs more than the arithmetic. Here a [`TapeFree`] copy of the weights, made
//! once per [`crate::NetPolicy`], runs the forward keeping the activations, and the backward
//! walks the same layers in reverse, for the input alone.
//!
//! It is **bit-identical** to the tape: each matrix product is the same `gemm` call dfdx's CPU
//! kernel makes (same operands, strides, accumulation flag and parallelism), every elementwise
//! backward accumulates into a fresh zero as dfdx's `+=` into a zeroed gradient does (`0 + x`,
//! which turns −0 into +0), and the two heads' gradients reach their shared input in the
//! tape's order (the critic's first: the tape runs its operations newest first). The module
//! tests compare both paths bit for bit, so no committed figure moved when the attacks
//! switched to this path.

use crate::conv::PIXEL_ACTIONS;
use crate::conv::{
    add_patches_back, patches, Geom, PixelActorCritic, PixelTorso, GEOM1, GEOM2, PIXEL_FEAT,
    PIXEL_IN,
};
use crate::nets::{AcNet, QFn};
use crate::nn::{Activation, Dev, Mlp};
use dfdx::nn::modules::Linear;

/// Maps `(heads, values)` rows to `(∂L/∂heads, ∂L/∂values)`.
pub(crate) type AcLossGrad<'a> = dyn FnMut(&[f32], &[f32]) -> (Vec<f32>, Vec<f32>) + 'a;

/// A `Linear`'s weight (`O × I`, row-major) and bias, copied out of its tensors.
pub(crate) struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    inputs: usize,
    outputs: usize,
}

impl Dense {
    fn of_layer(l: &crate::nn::Dense) -> Self {
        Self {
            w: l.weight.as_vec(),
            b: l.bias.as_vec(),
            inputs: l.inputs(),
            outputs: l.outputs(),
        }
    }

    fn of<const I: usize, const O: usize>(l: &Linear<I, O, f32, Dev>) -> Self {
        let (mut w, mut b) = (vec![0.0; O * I], vec![0.0; O]);
        l.weight.copy_into(&mut w);
        l.bias.copy_into(&mut b);
        Self {
            w,
            b,
            inputs: I,
            outputs: O,
        }
    }

    /// `rows × I` → `rows × O`: `x · Wᵀ`, then `+ b`, as dfdx's `Linear` (matmul, then a
    /// broadcast add).
    fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let (i, o) = (self.inputs, self.outputs);
        let mut out = vec![0.0; rows * o];
        // dfdx: lhs `x` strides [I, 1]; rhs `Wᵀ` (the weight permuted) strides [1, I].
        matmul(
            (rows, i, o),
            false,
            x,
            [i, 1],
            &self.w,
            [1, i],
            &mut out,
            [o, 1],
        );
        for row in out.chunks_exact_mut(o) {
            for (v, b) in row.iter_mut().zip(&self.b) {
                *v += *b;
            }
        }
        out
    }

    /// The input gradient `g_out · W` (`rows × I`), added onto `g_in` if `accum`, else written
    /// over it, as dfdx's matmul backward computes its left operand's. (dfdx accumulates
    /// into a zeroed buffer; writing differs from that only in the sign of an exact zero,
    /// which the next elementwise backward's `0 + x` erases — the tests check the bits.) The
    /// bias add before it passes `g_out` through as `0 + g_out`, the identity on every value
    /// but −0, which the product cannot tell from +0.
    fn backward_input(&self, g_out: &[f32], rows: usize, g_in: &mut [f32], accum: bool) {
        let (i, o) = (self.inputs, self.outputs);
        matmul(
            (rows, o, i),
            accum,
            g_out,
            [o, 1],
            &self.w,
            [i, 1],
            g_in,
            [i, 1],
        );
    }
}

/// dfdx 0.13's CPU `MatMulImpl<f32>` call: `c (m × n) = [c +] a (m × k) · b (k × n)`, each
/// operand given by its `[row, column]` strides.
#[allow(clippy::too_many_arguments)]
fn matmul(
    (m, k, n): (usize, usize, usize),
    accum: bool,
    a: &[f32],
    astr: [usize; 2],
    b: &[f32],
    bstr: [usize; 2],
    c: &mut [f32],
    cstr: [usize; 2],
) {
    if m == 0 || n == 0 {
        return;
    }
    // The strides stay inside the slices: the last element of each operand is in bounds.
    assert!(
        a.len() > (m - 1) * astr[0] + (k - 1) * astr[1],
        "matmul lhs"
    );
    assert!(
        b.len() > (k - 1) * bstr[0] + (n - 1) * bstr[1],
        "matmul rhs"
    );
    assert!(
        c.len() > (m - 1) * cstr[0] + (n - 1) * cstr[1],
        "matmul out"
    );
    // SAFETY: the asserts above keep every element gemm reads or writes inside `a`, `b` and
    // `c`; `c` is borrowed mutably, so it aliases neither operand.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            cstr[1] as isize,
            cstr[0] as isize,
            accum,
            a.as_ptr(),
            astr[1] as isize,
            astr[0] as isize,
            b.as_ptr(),
            bstr[1] as isize,
            bstr[0] as isize,
            if accum { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::Rayon(rayon::current_num_threads()),
        );
    }
}

/// `max(x, 0)` in place, as dfdx's ReLU.
fn relu(x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v = v.max(0.0));
}

/// ReLU's backward given its output: `0 + 1[y > 0] · g`.
fn relu_backward(y: &[f32], g: &mut [f32]) {
    for (g, &y) in g.iter_mut().zip(y) {
        *g = 0.0 + if y > 0.0 { 1.0 } else { 0.0 } * *g;
    }
}

/// im2col's backward onto a zeroed image gradient.
fn col2im(rows: &[f32], batch: usize, g: Geom) -> Vec<f32> {
    let mut out = vec![0.0; batch * g.input_len()];
    add_patches_back(rows, batch, g, &mut out);
    out
}

/// The torso's layers as plain arrays, and the activations of one forward.
pub(crate) struct TorsoGrad {
    conv1: Dense,
    conv2: Dense,
    fc: Dense,
}

/// A forward's activations, kept for the backward.
struct Activations {
    batch: usize,
    h1: Vec<f32>,
    h2: Vec<f32>,
    features: Vec<f32>,
}

impl TorsoGrad {
    pub(crate) fn of(t: &PixelTorso) -> Self {
        Self {
            conv1: Dense::of(&t.conv1),
            conv2: Dense::of(&t.conv2),
            fc: Dense::of(&t.fc),
        }
    }

    /// `batch` frames → activations (the features are `batch × PIXEL_FEAT`).
    fn forward(&self, x: &[f32], batch: usize) -> Activations {
        assert_eq!(x.len(), batch * PIXEL_IN, "pixel batch");
        let mut h1 = self
            .conv1
            .forward(&patches(x, batch, GEOM1), batch * GEOM1.positions());
        relu(&mut h1);
        let mut h2 = self
            .conv2
            .forward(&patches(&h1, batch, GEOM2), batch * GEOM2.positions());
        relu(&mut h2);
        let mut features = self.fc.forward(&h2, batch);
        relu(&mut features);
        Activations {
            batch,
            h1,
            h2,
            features,
        }
    }

    /// The rows of linear head `head` on the features (`batch × PIXEL_ACTIONS`) and the frames'
    /// gradient of a loss of them alone (`loss_grad` maps the rows to their gradient).
    fn head_input_gradient(
        &self,
        head: &Dense,
        x: &[f32],
        batch: usize,
        loss_grad: &mut dyn FnMut(&[f32]) -> Vec<f32>,
    ) -> (Vec<f32>, Vec<f32>) {
        let a = self.forward(x, batch);
        let h = head.forward(&a.features, batch);
        let g = head_loss_grad(loss_grad, &h, batch, head.outputs);
        let mut g_feat = vec![0.0; batch * PIXEL_FEAT];
        head.backward_input(&g, batch, &mut g_feat, false);
        (h, self.backward(&a, g_feat))
    }

    /// The features alone (`batch × PIXEL_FEAT`).
    fn features(&self, x: &[f32], batch: usize) -> Vec<f32> {
        self.forward(x, batch).features
    }

    /// The input gradient (`batch × PIXEL_IN`) from the features' gradient `g_feat`.
    fn backward(&self, a: &Activations, mut g_feat: Vec<f32>) -> Vec<f32> {
        let batch = a.batch;
        relu_backward(&a.features, &mut g_feat);
        // The reshapes between the layers pass `0 + g` on (a fresh gradient buffer in dfdx),
        // which the ReLU backward after each repeats: nothing to do for them here.
        let mut g_h2 = vec![0.0; a.h2.len()];
        self.fc.backward_input(&g_feat, batch, &mut g_h2, false);
        relu_backward(&a.h2, &mut g_h2);
        let rows2 = batch * GEOM2.positions();
        let mut g_p2 = vec![0.0; rows2 * GEOM2.patch()];
        self.conv2.backward_input(&g_h2, rows2, &mut g_p2, false);
        let mut g_h1 = col2im(&g_p2, batch, GEOM2);
        relu_backward(&a.h1, &mut g_h1);
        let rows1 = batch * GEOM1.positions();
        let mut g_p1 = vec![0.0; rows1 * GEOM1.patch()];
        self.conv1.backward_input(&g_h1, rows1, &mut g_p1, false);
        col2im(&g_p1, batch, GEOM1)
    }
}

/// `tanh` in place, as dfdx's `Tanh` computes it (`f32::tanh`, glibc's `tanhf`), bit for bit
/// ([`crate::tanhf`]).
fn tanh(x: &mut [f32]) {
    crate::tanhf::tanh_in_place(x);
}

/// Tanh's backward given its output, as dfdx's (`df` from the output): `0 + (1 − y²) · g`.
fn tanh_backward(y: &[f32], g: &mut [f32]) {
    for (g, &y) in g.iter_mut().zip(y) {
        *g = 0.0 + (1.0 - y.powi(2)) * *g;
    }
}

/// An [`Mlp`] as plain arrays.
pub(crate) struct MlpGrad {
    layers: Vec<Dense>,
    activation: Activation,
}

/// An MLP forward's hidden activations (each hidden layer's output), kept for the backward.
struct MlpActs {
    batch: usize,
    hidden: Vec<Vec<f32>>,
}

impl MlpGrad {
    fn of(m: &Mlp) -> Self {
        Self {
            layers: m.layers.iter().map(Dense::of_layer).collect(),
            activation: m.activation,
        }
    }

    fn input_width(&self) -> usize {
        self.layers[0].inputs
    }

    fn output_width(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs
    }

    /// `batch` prepared rows → outputs (`batch × output width`) and the activations.
    fn forward(&self, x: &[f32], batch: usize) -> (Vec<f32>, MlpActs) {
        assert_eq!(x.len(), batch * self.input_width(), "MLP batch");
        let (last, rest) = self.layers.split_last().expect("an MLP has a layer");
        let mut hidden: Vec<Vec<f32>> = Vec::with_capacity(rest.len());
        for l in rest {
            let mut a = l.forward(hidden.last().map_or(x, Vec::as_slice), batch);
            match self.activation {
                Activation::Tanh => tanh(&mut a),
                Activation::Relu => relu(&mut a),
            }
            hidden.push(a);
        }
        let out = last.forward(hidden.last().map_or(x, Vec::as_slice), batch);
        (out, MlpActs { batch, hidden })
    }

    /// Adds (`accum`) or writes the input gradient (`batch × input width`) of the outputs'
    /// gradient `g_out` into `g_x`.
    fn backward(&self, a: &MlpActs, g_out: &[f32], g_x: &mut [f32], accum: bool) {
        let batch = a.batch;
        let mut g = g_out.to_vec();
        for k in (1..self.layers.len()).rev() {
            let l = &self.layers[k];
            let mut g_in = vec![0.0; batch * l.inputs];
            l.backward_input(&g, batch, &mut g_in, false);
            match self.activation {
                Activation::Tanh => tanh_backward(&a.hidden[k - 1], &mut g_in),
                Activation::Relu => relu_backward(&a.hidden[k - 1], &mut g_in),
            }
            g = g_in;
        }
        self.layers[0].backward_input(&g, batch, g_x, accum);
    }

    /// The outputs (`batch × output width`) and the input gradient of a loss of them alone
    /// (`loss_grad` maps the outputs to their gradient).
    fn head_input_gradient(
        &self,
        x: &[f32],
        batch: usize,
        loss_grad: &mut dyn FnMut(&[f32]) -> Vec<f32>,
    ) -> (Vec<f32>, Vec<f32>) {
        let (h, acts) = self.forward(x, batch);
        let g = head_loss_grad(loss_grad, &h, batch, self.output_width());
        let mut gx = vec![0.0; batch * self.input_width()];
        self.backward(&acts, &g, &mut gx, false);
        (h, gx)
    }
}

/// `loss_grad` at a `width`-wide head's rows, checked to be as wide.
fn head_loss_grad(
    loss_grad: &mut dyn FnMut(&[f32]) -> Vec<f32>,
    h: &[f32],
    batch: usize,
    width: usize,
) -> Vec<f32> {
    let g = loss_grad(h);
    assert_eq!(g.len(), batch * width, "loss gradient");
    g
}

/// An actor-critic's heads and value, as plain arrays.
// One per policy, never stored in bulk.
#[allow(clippy::large_enum_variant)]
pub(crate) enum AcGrad {
    /// Separate actor and critic MLPs on the padded vector.
    Mlp { actor: MlpGrad, critic: MlpGrad },
    /// Linear heads on the shared pixel torso.
    Pixel {
        torso: TorsoGrad,
        actor: Dense,
        critic: Dense,
    },
}

impl AcGrad {
    /// A copy of `net`'s weights.
    pub(crate) fn of(net: &AcNet) -> Self {
        match net {
            AcNet::Mlp(n) => AcGrad::Mlp {
                actor: MlpGrad::of(&n.actor),
                critic: MlpGrad::of(&n.critic),
            },
            AcNet::Pixel(n) => Self::of_pixel(n),
        }
    }

    fn of_pixel(n: &PixelActorCritic) -> Self {
        AcGrad::Pixel {
            torso: TorsoGrad::of(&n.torso),
            actor: Dense::of(&n.actor),
            critic: Dense::of(&n.critic),
        }
    }

    /// Heads (`batch × output width`) and values (`batch`) of prepared rows, as
    /// [`AcNet::forward`] gives them, bit for bit.
    pub(crate) fn forward(&self, x: &[f32], batch: usize) -> (Vec<f32>, Vec<f32>) {
        match self {
            AcGrad::Mlp { actor, critic } => {
                (actor.forward(x, batch).0, critic.forward(x, batch).0)
            }
            AcGrad::Pixel {
                torso,
                actor,
                critic,
            } => {
                let f = torso.features(x, batch);
                (actor.forward(&f, batch), critic.forward(&f, batch))
            }
        }
    }

    /// Heads, values and the gradient with respect to the prepared rows of a loss of them,
    /// as dfdx's tape gives them, bit for bit: `loss_grad` maps `(heads, values)` to
    /// `(∂L/∂heads, ∂L/∂values)`.
    pub(crate) fn input_gradient(
        &self,
        x: &[f32],
        batch: usize,
        loss_grad: &mut AcLossGrad<'_>,
    ) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let width = match self {
            AcGrad::Mlp { actor, .. } => actor.output_width(),
            AcGrad::Pixel { .. } => PIXEL_ACTIONS,
        };
        let checked = |(gh, gv): (Vec<f32>, Vec<f32>)| {
            assert_eq!(
                (gh.len(), gv.len()),
                (batch * width, batch),
                "loss gradient"
            );
            (gh, gv)
        };
        // `sum(head ⊙ gh) + sum(v ⊙ gv)`: each head's gradient is `0 + g · 1`, i.e. `g` up to
        // the sign of a zero (see `Dense::backward_input`). The critic's reaches the shared
        // input first.
        match self {
            AcGrad::Mlp { actor, critic } => {
                let (head, acts_a) = actor.forward(x, batch);
                let (value, acts_c) = critic.forward(x, batch);
                let (gh, gv) = checked(loss_grad(&head, &value));
                let mut gx = vec![0.0; batch * actor.input_width()];
                critic.backward(&acts_c, &gv, &mut gx, false);
                actor.backward(&acts_a, &gh, &mut gx, true);
                (head, value, gx)
            }
            AcGrad::Pixel {
                torso,
                actor,
                critic,
            } => {
                let a = torso.forward(x, batch);
                let head = actor.forward(&a.features, batch);
                let value = critic.forward(&a.features, batch);
                let (gh, gv) = checked(loss_grad(&head, &value));
                let mut g_feat = vec![0.0; batch * PIXEL_FEAT];
                critic.backward_input(&gv, batch, &mut g_feat, false);
                actor.backward_input(&gh, batch, &mut g_feat, true);
                (head, value, torso.backward(&a, g_feat))
            }
        }
    }
}

impl AcGrad {
    /// Heads and the gradient with respect to the prepared rows of a loss of the heads alone,
    /// skipping the critic: `loss_grad` maps the heads to `∂L/∂heads`. Equal to
    /// [`AcGrad::input_gradient`] with a zero value gradient up to the sign of zero entries
    /// (the critic's zero contribution is what turns a −0 into +0 there).
    pub(crate) fn actor_input_gradient(
        &self,
        x: &[f32],
        batch: usize,
        loss_grad: &mut dyn FnMut(&[f32]) -> Vec<f32>,
    ) -> (Vec<f32>, Vec<f32>) {
        match self {
            AcGrad::Mlp { actor, .. } => actor.head_input_gradient(x, batch, loss_grad),
            AcGrad::Pixel { torso, actor, .. } => {
                torso.head_input_gradient(actor, x, batch, loss_grad)
            }
        }
    }
}

/// One head as plain arrays: an MLP on the (padded) vector, or a linear head on
/// the pixel torso (the Q head of [`QFn`], or the actor of [`AcNet`] alone).
// One per policy, never stored in bulk.
#[allow(clippy::large_enum_variant)]
pub(crate) enum HeadGrad {
    /// An MLP on the padded vector.
    Mlp(MlpGrad),
    /// A linear head on the pixel torso.
    Pixel { torso: TorsoGrad, head: Dense },
}

impl HeadGrad {
    /// The Q head of `net`.
    pub(crate) fn q_of(net: &QFn) -> Self {
        match net {
            QFn::Mlp(n) => HeadGrad::Mlp(MlpGrad::of(&n.q)),
            QFn::Pixel(n) => Self::on_torso(&n.torso, &n.q),
        }
    }

    /// The actor head of `net`.
    pub(crate) fn actor_of(net: &AcNet) -> Self {
        match net {
            AcNet::Mlp(n) => HeadGrad::Mlp(MlpGrad::of(&n.actor)),
            AcNet::Pixel(n) => Self::on_torso(&n.torso, &n.actor),
        }
    }

    fn on_torso(torso: &PixelTorso, head: &Linear<PIXEL_FEAT, PIXEL_ACTIONS, f32, Dev>) -> Self {
        HeadGrad::Pixel {
            torso: TorsoGrad::of(torso),
            head: Dense::of(head),
        }
    }

    /// The head's rows on prepared rows, as dfdx's forward, bit for bit.
    pub(crate) fn forward(&self, x: &[f32], batch: usize) -> Vec<f32> {
        match self {
            HeadGrad::Mlp(m) => m.forward(x, batch).0,
            HeadGrad::Pixel { torso, head } => head.forward(&torso.features(x, batch), batch),
        }
    }

    /// The head's rows and the gradient with respect to the prepared rows of a loss of them
    /// alone, as the tape gives them, bit for bit; `loss_grad` maps the rows to `∂L/∂head`.
    pub(crate) fn input_gradient(
        &self,
        x: &[f32],
        batch: usize,
        loss_grad: &mut dyn FnMut(&[f32]) -> Vec<f32>,
    ) -> (Vec<f32>, Vec<f32>) {
        match self {
            HeadGrad::Mlp(m) => m.head_input_gradient(x, batch, loss_grad),
            HeadGrad::Pixel { torso, head } => torso.head_input_gradient(head, x, batch, loss_grad),
        }
    }
}

/// The tape-free copy a [`crate::NetPolicy`] keeps beside its dfdx network.
pub(crate) enum TapeFree {
    /// PPO / A2C.
    ActorCritic(AcGrad),
    /// DQN.
    Q(HeadGrad),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conv::PixelQNet;
    use crate::nn::{ActorCriticNet, MlpSpec, QNet, Tp};
    use dfdx::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Input rows of `width` floats (in [0, 1] for frames; in [−3, 3], the normaliser's range,
    /// for vectors) and a loss gradient with zeros of both signs among its entries.
    fn inputs(batch: usize, width: usize, out: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let hi = if width == PIXEL_IN { 1.0 } else { 3.0 };
        let lo = if width == PIXEL_IN { 0.0 } else { -3.0 };
        let x = (0..batch * width).map(|_| rng.gen_range(lo..hi)).collect();
        let mut gh: Vec<f32> = (0..batch * out).map(|_| rng.gen_range(-1.0..1.0)).collect();
        gh[0] = -0.0;
        gh[1] = 0.0;
        let gv = (0..batch).map(|_| rng.gen_range(-1.0..1.0)).collect();
        (x, gh, gv)
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// dfdx's taped heads, values and input gradient of `Σ head ⊙ gh + Σ v ⊙ gv`: the path the
    /// attacks took before this module.
    fn taped_actor_critic(
        dev: &Dev,
        net: &AcNet,
        x: &[f32],
        batch: usize,
        gh: &[f32],
        gv: &[f32],
    ) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        match net {
            AcNet::Mlp(n) => {
                let ght = dev.tensor_from_vec(gh.to_vec(), (batch, n.actor.output()));
                let gvt = dev.tensor_from_vec(gv.to_vec(), (batch, 1));
                let xt = dev.tensor_from_vec(x.to_vec(), (batch, n.actor.input()));
                let head = n.actor.forward(xt.leaky_trace());
                let v = n.critic.forward(xt.leaky_trace());
                let (h, vv) = (head.as_vec(), v.as_vec());
                let g = ((head * ght).sum::<(), _>() + (v * gvt).sum::<(), _>()).backward();
                (h, vv, g.get(&xt).as_vec())
            }
            AcNet::Pixel(n) => {
                let ght = dev.tensor_from_vec(gh.to_vec(), (batch, Const::<PIXEL_ACTIONS>));
                let gvt = dev.tensor_from_vec(gv.to_vec(), (batch, Const::<1>));
                let xt = dev.tensor_from_vec(x.to_vec(), (batch, Const::<PIXEL_IN>));
                let f = n.torso.forward(xt.leaky_trace());
                let head = n.actor.forward(f.retaped::<Tp>());
                let v = n.critic.forward(f);
                let (h, vv) = (head.as_vec(), v.as_vec());
                let g = ((head * ght).sum::<(), _>() + (v * gvt).sum::<(), _>()).backward();
                (h, vv, g.get(&xt).as_vec())
            }
        }
    }

    /// dfdx's taped rows and input gradient of `Σ head ⊙ g` of a Q network.
    fn taped_q(dev: &Dev, net: &QFn, x: &[f32], batch: usize, g: &[f32]) -> (Vec<f32>, Vec<f32>) {
        match net {
            QFn::Mlp(n) => {
                let gt = dev.tensor_from_vec(g.to_vec(), (batch, n.q.output()));
                let xt = dev.tensor_from_vec(x.to_vec(), (batch, n.q.input()));
                let head = n.q.forward(xt.leaky_trace());
                let h = head.as_vec();
                (h, (head * gt).sum::<(), _>().backward().get(&xt).as_vec())
            }
            QFn::Pixel(n) => {
                let gt = dev.tensor_from_vec(g.to_vec(), (batch, Const::<PIXEL_ACTIONS>));
                let xt = dev.tensor_from_vec(x.to_vec(), (batch, Const::<PIXEL_IN>));
                let head = n.q.forward(n.torso.forward(xt.leaky_trace()));
                let h = head.as_vec();
                (h, (head * gt).sum::<(), _>().backward().get(&xt).as_vec())
            }
        }
    }

    /// Both actor-critic families off the tape equal dfdx's taped path bit for bit (heads,
    /// values, input gradient; also with a zero value gradient, the attacks' usual case), and
    /// so does the untaped forward; at several batch sizes.
    #[test]
    fn actor_critic_gradient_is_the_tapes_bit_for_bit() {
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // The padded 64-64 tanh MLP, a wide ReLU one sized at run time, and the pixel net.
        let wide = MlpSpec {
            hidden: vec![256, 128, 256],
            activation: Activation::Relu,
        };
        let nets = [
            AcNet::Mlp(ActorCriticNet::padded(&dev, &mut rng)),
            AcNet::Mlp(ActorCriticNet::new(&dev, 100, &wide, 7, &mut rng)),
            AcNet::Pixel(PixelActorCritic::new(&dev, false, &mut rng)),
        ];
        for net in &nets {
            let (width, out) = (net.input_width(), net.output_width());
            let ours_net = AcGrad::of(net);
            for (batch, seed) in [(1, 1), (3, 2), (10, 3)] {
                let (x, gh, gv) = inputs(batch, width, out, seed);
                for gv in [gv.clone(), vec![0.0; batch]] {
                    let taped = taped_actor_critic(&dev, net, &x, batch, &gh, &gv);
                    let mut seen = None;
                    let ours = ours_net.input_gradient(&x, batch, &mut |h, v| {
                        seen = Some((h.to_vec(), v.to_vec()));
                        (gh.clone(), gv.clone())
                    });
                    let what = format!("{:?} batch {batch}", net.layout());
                    assert_eq!(bits(&ours.0), bits(&taped.0), "heads, {what}");
                    assert_eq!(bits(&ours.1), bits(&taped.1), "values, {what}");
                    assert_eq!(bits(&ours.2), bits(&taped.2), "input gradient, {what}");
                    assert_eq!(seen, Some((taped.0.clone(), taped.1.clone())));
                    // The gradient is not trivially zero: most inputs feel the loss.
                    let moved = ours.2.iter().filter(|g| **g != 0.0).count();
                    assert!(
                        moved > batch * width / 2,
                        "{moved} nonzero of {}",
                        batch * width
                    );
                }
                let (h, v) = net.forward(&dev, x.clone(), batch);
                let (oh, ov) = ours_net.forward(&x, batch);
                assert_eq!((bits(&oh), bits(&ov)), (bits(&h), bits(&v)), "forward");
            }
        }
    }

    /// The pixel net's input gradient has the same bits whether `gemm` splits its products
    /// across a pool of four threads or runs them on one (what the binaries pin, see
    /// `feint::pin_matmul_threads`): at batch 8 conv1's products are far above gemm's
    /// threading threshold, so the four-thread run does split them.
    #[test]
    fn matmul_thread_count_does_not_change_bits() {
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let net = AcNet::Pixel(PixelActorCritic::new(&dev, false, &mut rng));
        let ours = AcGrad::of(&net);
        let batch = 8;
        let (x, gh, gv) = inputs(batch, PIXEL_IN, PIXEL_ACTIONS, 10);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("a rayon pool");
            pool.install(|| {
                assert_eq!(rayon::current_num_threads(), threads);
                ours.input_gradient(&x, batch, &mut |_, _| (gh.clone(), gv.clone()))
            })
        };
        let (one, four) = (run(1), run(4));
        assert!(batch * GEOM1.positions() * GEOM1.patch() * crate::conv::CONV1_F > 48 * 48 * 256);
        assert_eq!(bits(&one.0), bits(&four.0), "heads");
        assert_eq!(bits(&one.1), bits(&four.1), "values");
        assert_eq!(bits(&one.2), bits(&four.2), "input gradient");
        assert!(one.2.iter().any(|g| *g != 0.0));
    }

    /// Q heads (MLP and pixel) and an actor head alone, off the tape, equal dfdx's taped path
    /// and untaped forward bit for bit.
    #[test]
    fn head_gradient_is_the_tapes_bit_for_bit() {
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let wide = MlpSpec {
            hidden: vec![48],
            activation: Activation::Relu,
        };
        let nets = [
            QFn::Mlp(QNet::padded(&dev, &mut rng)),
            QFn::Mlp(QNet::new(&dev, 40, &wide, 33, &mut rng)),
            QFn::Pixel(PixelQNet::new(&dev, &mut rng)),
        ];
        for net in &nets {
            let (width, out) = (net.input_width(), net.output_width());
            let ours_net = HeadGrad::q_of(net);
            for (batch, seed) in [(1, 4), (5, 5)] {
                let (x, gq, _) = inputs(batch, width, out, seed);
                let (h, g) = taped_q(&dev, net, &x, batch, &gq);
                let ours = ours_net.input_gradient(&x, batch, &mut |_| gq.clone());
                let what = format!("{:?} batch {batch}", net.layout());
                assert_eq!(bits(&ours.0), bits(&h), "Q values, {what}");
                assert_eq!(bits(&ours.1), bits(&g), "gradient, {what}");
                let fwd = net.forward(&dev, x.clone(), batch);
                assert_eq!(
                    bits(&ours_net.forward(&x, batch)),
                    bits(&fwd),
                    "forward, {what}"
                );
            }
        }
        // The actor head alone (SA-PPO's inner max) against its own taped gradient.
        let ac = AcNet::Mlp(ActorCriticNet::padded(&dev, &mut rng));
        let (x, gh, _) = inputs(4, ac.input_width(), ac.output_width(), 6);
        let (_, g) = HeadGrad::actor_of(&ac).input_gradient(&x, 4, &mut |_| gh.clone());
        let AcNet::Mlp(n) = &ac else { unreachable!() };
        let xt = dev.tensor_from_vec(x.clone(), (4, n.actor.input()));
        let head = n.actor.forward(xt.leaky_trace());
        let ght = dev.tensor_from_vec(gh.clone(), (4, n.actor.output()));
        let taped = (head * ght).sum::<(), _>().backward().get(&xt).as_vec();
        assert_eq!(bits(&g), bits(&taped), "actor head");
    }
}
