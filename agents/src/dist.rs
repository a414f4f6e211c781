//! The two action distributions of the actor-critics: categorical over a padded head (one
//! logit per action, surplus outputs masked) and diagonal Gaussian with a state-independent
//! log-std. Sampling for rollouts and taped log-probabilities and entropies for updates.

use crate::net_policy::ActKind;
use crate::nets::{Col, Head};
use crate::nn::{Dev, Tp};
use dfdx::prelude::*;
use feint_envs::{Action, Space};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Log-probabilities of `actions` and entropies under the heads `head` (a taped batch).
///
/// `actions` holds rows as wide as the heads: one-hot for categorical, the sampled vector
/// for Gaussian. Surplus outputs are masked out. `log_std` is
/// needed (and used) only by Gaussian policies.
pub(crate) fn logp_entropy(
    dev: &Dev,
    kind: ActKind,
    head: Head,
    log_std: Option<&Tensor<(usize,), f32, Dev>>,
    actions: Vec<f32>,
    batch: usize,
) -> (Col, Col) {
    let row = head.shape().1;
    let shape = (batch, row);
    match kind {
        ActKind::Categorical(n) => {
            let mut bias = vec![0.0f32; batch * row];
            for b in 0..batch {
                bias[b * row + n..(b + 1) * row].fill(-1e9);
            }
            let lp = (head + dev.tensor_from_vec(bias, shape)).log_softmax::<Axis<1>>();
            let onehot = dev.tensor_from_vec(actions, shape);
            let logp = (lp.retaped::<Tp>() * onehot).sum::<(usize,), Axis<1>>();
            let ent = (lp.retaped::<Tp>().exp() * lp)
                .sum::<(usize,), Axis<1>>()
                .negate();
            (logp, ent)
        }
        ActKind::Gaussian(dim) => {
            let log_std = log_std.expect("Gaussian policies have a log-std");
            let half_ln_2pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
            let mut mask = vec![0.0f32; batch * row];
            for b in 0..batch {
                mask[b * row..b * row + dim].fill(1.0);
            }
            let ls = || {
                log_std
                    .retaped::<Tp>()
                    .broadcast_like::<(usize, usize), Axis<0>>(&shape)
            };
            let a = dev.tensor_from_vec(actions, shape);
            let z = (head - a) * ls().negate().exp();
            let elem = z.square() * -0.5 - ls() - half_ln_2pi;
            let m = dev.tensor_from_vec(mask, shape);
            let logp = (elem * m.clone()).sum::<(usize,), Axis<1>>();
            let ent = ((ls() + (0.5 + half_ln_2pi)) * m).sum::<(usize,), Axis<1>>();
            (logp, ent)
        }
    }
}

/// Samples one action per row from the (unpadded) heads; returns the env actions, the
/// stored actions (one-hot or raw sample) in rows of the network's output width `out_w`, and
/// log-probabilities.
pub(crate) fn sample_actions(
    kind: ActKind,
    heads: &[f32],
    log_std: &[f32],
    space: &Space,
    out_w: usize,
    rng: &mut ChaCha8Rng,
) -> (Vec<Action>, Vec<f32>, Vec<f64>) {
    let w = kind.width();
    let batch = heads.len() / w;
    let mut acts = Vec::with_capacity(batch);
    let mut stored = vec![0.0f32; batch * out_w];
    let mut logps = Vec::with_capacity(batch);
    for b in 0..batch {
        let row = &heads[b * w..(b + 1) * w];
        match kind {
            ActKind::Categorical(_) => {
                let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let lse = m as f64
                    + row
                        .iter()
                        .map(|&v| ((v - m) as f64).exp())
                        .sum::<f64>()
                        .ln();
                let u: f64 = rng.gen();
                let mut acc = 0.0;
                let mut a = w - 1;
                for (i, &v) in row.iter().enumerate() {
                    acc += (v as f64 - lse).exp();
                    if u < acc {
                        a = i;
                        break;
                    }
                }
                stored[b * out_w + a] = 1.0;
                logps.push(row[a] as f64 - lse);
                acts.push(Action::Discrete(a));
            }
            ActKind::Gaussian(dim) => {
                let mut v = Vec::with_capacity(dim);
                let mut lp = 0.0;
                for j in 0..dim {
                    let z: f64 = rng.sample(StandardNormal);
                    let s = f64::from(log_std[j]);
                    let x = f64::from(row[j]) + s.exp() * z;
                    lp += -0.5 * z * z - s - 0.5 * (2.0 * std::f64::consts::PI).ln();
                    v.push(x as f32);
                }
                stored[b * out_w..b * out_w + dim].copy_from_slice(&v);
                logps.push(lp);
                // The env sees the action clipped into its box (CleanRL `ClipAction`).
                if let Space::Box(bx) = space {
                    bx.clip(&mut v);
                }
                acts.push(Action::Continuous(v));
            }
        }
    }
    (acts, stored, logps)
}
