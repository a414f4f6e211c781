//! Input gradients of the pixel networks without dfdx's tape: what every gradient-based attack
//! on an arcade victim asks for, FGSM once per step and PGD ten times.
//!
//! Through the tape ([`crate::nets::AcNet::input_gradient`]) a call also computes the gradient
//! of every weight and bias (a third of the multiply-adds, and buffers zeroed and copied for
//! each), which an attack throws away. Here the forward keeps the activations and the backward
//! walks the same layers in reverse, for the input alone. It is **bit-identical** to the tape:
//! each matrix product is the same `gemm` call dfdx's CPU kernel makes (same operands, strides,
//! accumulation flag and parallelism), every elementwise backward accumulates into a fresh
//! zero as dfdx's `+=` into a zeroed gradient does (`0 + x`, which turns −0 into +0), and the
//! two heads' gradients reach the torso in the tape's order (the critic's first: the tape runs
//! its operations newest first). The module tests compare both paths bit for bit, so the
//! committed arcade figures did not move when the attacks switched to this path.

use crate::conv::{
    add_patches_back, patches, Geom, PixelActorCritic, PixelTorso, GEOM1, GEOM2, PIXEL_FEAT,
    PIXEL_IN,
};
use crate::nets::AcLossGrad;
use crate::nn::{Dev, ACT_MAX};
use dfdx::nn::modules::Linear;

/// A `Linear`'s weight (`O × I`, row-major) and bias, copied out of its tensors.
struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    inputs: usize,
    outputs: usize,
}

impl Dense {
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

/// Input gradient of a loss of the pixel actor-critic's heads: the heads (`batch × ACT_MAX`),
/// the values (`batch`) and the gradient with respect to the frames, as
/// [`crate::nets::AcNet::input_gradient`] gives them, bit for bit.
pub(crate) fn actor_critic_input_gradient(
    n: &PixelActorCritic,
    x: &[f32],
    batch: usize,
    loss_grad: &mut AcLossGrad<'_>,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let torso = TorsoGrad::of(&n.torso);
    let (actor, critic) = (Dense::of(&n.actor), Dense::of(&n.critic));
    let a = torso.forward(x, batch);
    let head = actor.forward(&a.features, batch);
    let value = critic.forward(&a.features, batch);
    let (gh, gv) = loss_grad(&head, &value);
    assert_eq!(
        (gh.len(), gv.len()),
        (batch * ACT_MAX, batch),
        "loss gradient"
    );
    // `sum(head ⊙ gh) + sum(v ⊙ gv)`: each head's gradient is `0 + g · 1`, i.e. `g` up to the
    // sign of a zero (see `backward_input`). The critic's reaches the features first.
    let mut g_feat = vec![0.0; batch * PIXEL_FEAT];
    critic.backward_input(&gv, batch, &mut g_feat, false);
    actor.backward_input(&gh, batch, &mut g_feat, true);
    (head, value, torso.backward(&a, g_feat))
}

/// Input gradient of a loss of one linear head on the torso (the Q head, or the actor alone):
/// the head and the frames' gradient, as [`crate::nets::HeadOf::input_gradient`], bit for bit.
pub(crate) fn head_input_gradient(
    torso: &PixelTorso,
    head: &Linear<PIXEL_FEAT, ACT_MAX, f32, Dev>,
    x: &[f32],
    batch: usize,
    loss_grad: &mut dyn FnMut(&[f32]) -> Vec<f32>,
) -> (Vec<f32>, Vec<f32>) {
    let (t, lin) = (TorsoGrad::of(torso), Dense::of(head));
    let a = t.forward(x, batch);
    let h = lin.forward(&a.features, batch);
    let g = loss_grad(&h);
    assert_eq!(g.len(), batch * ACT_MAX, "loss gradient");
    let mut g_feat = vec![0.0; batch * PIXEL_FEAT];
    lin.backward_input(&g, batch, &mut g_feat, false);
    (h, t.backward(&a, g_feat))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conv::PixelQNet;
    use dfdx::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    type Tp = OwnedTape<f32, Dev>;

    /// Frames in [0, 1] and a loss gradient with zeros of both signs among its entries.
    fn inputs(batch: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let x = (0..batch * PIXEL_IN).map(|_| rng.gen::<f32>()).collect();
        let mut gh: Vec<f32> = (0..batch * ACT_MAX)
            .map(|_| rng.gen_range(-1.0..1.0))
            .collect();
        gh[0] = -0.0;
        gh[1] = 0.0;
        let gv = (0..batch).map(|_| rng.gen_range(-1.0..1.0)).collect();
        (x, gh, gv)
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// The actor-critic's input gradient off the tape equals dfdx's taped one bit for bit (the
    /// path the attacks took before this module), at several batch sizes.
    #[test]
    fn actor_critic_gradient_is_the_tapes_bit_for_bit() {
        let dev = Dev::default();
        let net = PixelActorCritic::new(&dev, &mut ChaCha8Rng::seed_from_u64(7));
        for (batch, seed) in [(1, 1), (3, 2), (10, 3)] {
            let (x, gh, gv) = inputs(batch, seed);
            let taped = {
                let xt = dev.tensor_from_vec(x.clone(), (batch, Const::<PIXEL_IN>));
                let f = net.torso.forward(xt.leaky_trace());
                let head = net.actor.forward(f.retaped::<Tp>());
                let v = net.critic.forward(f);
                let (h, vv) = (head.as_vec(), v.as_vec());
                let ght = dev.tensor_from_vec(gh.clone(), (batch, Const::<ACT_MAX>));
                let gvt = dev.tensor_from_vec(gv.clone(), (batch, Const::<1>));
                let g = ((head * ght).sum::<(), _>() + (v * gvt).sum::<(), _>()).backward();
                (h, vv, g.get(&xt).as_vec())
            };
            let mut seen = None;
            let ours = actor_critic_input_gradient(&net, &x, batch, &mut |h, v| {
                seen = Some((h.to_vec(), v.to_vec()));
                (gh.clone(), gv.clone())
            });
            assert_eq!(bits(&ours.0), bits(&taped.0), "heads, batch {batch}");
            assert_eq!(bits(&ours.1), bits(&taped.1), "values, batch {batch}");
            assert_eq!(
                bits(&ours.2),
                bits(&taped.2),
                "input gradient, batch {batch}"
            );
            assert_eq!(seen, Some((taped.0.clone(), taped.1.clone())));
            // The gradient is not trivially zero: most pixels feel the loss.
            let moved = ours.2.iter().filter(|g| **g != 0.0).count();
            assert!(
                moved > batch * PIXEL_IN / 2,
                "{moved} nonzero of {}",
                batch * PIXEL_IN
            );
        }
    }

    /// The Q head's input gradient off the tape equals dfdx's taped one bit for bit.
    #[test]
    fn q_head_gradient_is_the_tapes_bit_for_bit() {
        let dev = Dev::default();
        let net = PixelQNet::new(&dev, &mut ChaCha8Rng::seed_from_u64(8));
        for (batch, seed) in [(1, 4), (5, 5)] {
            let (x, gq, _) = inputs(batch, seed);
            let xt = dev.tensor_from_vec(x.clone(), (batch, Const::<PIXEL_IN>));
            let head = net.q.forward(net.torso.forward(xt.leaky_trace()));
            let h = head.as_vec();
            let gqt = dev.tensor_from_vec(gq.clone(), (batch, Const::<ACT_MAX>));
            let g = (head * gqt).sum::<(), _>().backward();
            let ours = head_input_gradient(&net.torso, &net.q, &x, batch, &mut |_| gq.clone());
            assert_eq!(bits(&ours.0), bits(&h), "Q values, batch {batch}");
            assert_eq!(
                bits(&ours.1),
                bits(&g.get(&xt).as_vec()),
                "gradient, batch {batch}"
            );
        }
    }
}
