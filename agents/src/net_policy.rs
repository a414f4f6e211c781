//! [`NetPolicy`]: a trained dfdx network behind the [`Policy`] trait, with its frozen
//! observation normaliser, so attacks see raw observations and gradients with respect to them.

use crate::input_grad::{AcGrad, HeadGrad, TapeFree};
use crate::nets::{AcNet, Layout, QFn};
use crate::nn::Dev;
use crate::normalize::ObsNormalizer;
use crate::policy::{DistBatch, Heads, OutputGrad, Policy, PolicyError, PolicyOutput};
use feint_envs::Space;

/// How the network's outputs map to an action distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ActKind {
    /// The first `n` outputs are logits.
    Categorical(usize),
    /// The first `dim` outputs are means; `log_std[..dim]` the log-stds.
    Gaussian(usize),
}

impl ActKind {
    pub(crate) fn of(space: &Space) -> Self {
        match space {
            Space::Discrete(n) => ActKind::Categorical(*n),
            Space::Box(b) => ActKind::Gaussian(b.len()),
        }
    }
    /// Number of used outputs.
    pub(crate) fn width(self) -> usize {
        match self {
            ActKind::Categorical(n) | ActKind::Gaussian(n) => n,
        }
    }
}

/// The network inside a [`NetPolicy`].
// One per policy and never stored in bulk, so the size gap between variants costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub(crate) enum Net {
    /// PPO / A2C.
    ActorCritic(AcNet),
    /// DQN.
    Q(QFn),
}

impl Net {
    /// Its shape.
    pub(crate) fn layout(&self) -> Layout {
        match self {
            Net::ActorCritic(n) => n.layout(),
            Net::Q(n) => n.layout(),
        }
    }

    /// Floats per prepared input row.
    pub(crate) fn input_width(&self) -> usize {
        match self {
            Net::ActorCritic(n) => n.input_width(),
            Net::Q(n) => n.input_width(),
        }
    }

    /// Head outputs per row.
    pub(crate) fn output_width(&self) -> usize {
        match self {
            Net::ActorCritic(n) => n.output_width(),
            Net::Q(n) => n.output_width(),
        }
    }
}

/// A dfdx policy: PPO or A2C actor-critic (distribution + `V`), or a DQN Q-network (the
/// distribution's logits are the Q-values, plus the `Q` head).
///
/// Frozen once made: its forwards and input gradients run on a tape-free copy of the
/// network's weights (module `input_grad`), bit-identical to dfdx's, taken at construction.
pub struct NetPolicy {
    pub(crate) name: String,
    pub(crate) obs_dim: usize,
    pub(crate) space: Space,
    pub(crate) kind: ActKind,
    pub(crate) norm: ObsNormalizer,
    pub(crate) net: Net,
    pub(crate) dev: Dev,
    tape_free: TapeFree,
}

impl std::fmt::Debug for NetPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NetPolicy")
            .field("name", &self.name)
            .field("obs_dim", &self.obs_dim)
            .field("space", &self.space)
            .finish()
    }
}

/// Normalises `batch` raw rows of width `obs_dim` and zero-pads them to `width` (a network's
/// input width; MLPs pad narrow observations, see [`crate::nn::MIN_WIDTH`]).
pub(crate) fn pad_rows_to(
    norm: &ObsNormalizer,
    obs: &[f32],
    obs_dim: usize,
    batch: usize,
    width: usize,
) -> Vec<f32> {
    if width == obs_dim && !norm.enabled {
        return obs[..batch * obs_dim].to_vec();
    }
    let mut out = vec![0.0f32; batch * width];
    for b in 0..batch {
        let row = &mut out[b * width..b * width + obs_dim];
        row.copy_from_slice(&obs[b * obs_dim..(b + 1) * obs_dim]);
        norm.normalize_into(row);
    }
    out
}

/// Keeps the first `w` of each of the `batch` equal rows of `x` (a network's output rows).
pub(crate) fn unpad(x: &[f32], batch: usize, w: usize) -> Vec<f32> {
    if batch == 0 {
        return Vec::new();
    }
    let row = x.len() / batch;
    if row == w {
        return x.to_vec();
    }
    let mut out = Vec::with_capacity(batch * w);
    for b in 0..batch {
        out.extend_from_slice(&x[b * row..b * row + w]);
    }
    out
}

/// Spreads `batch × w` values into `row`-wide rows (zeros elsewhere).
pub(crate) fn repad(x: &[f32], batch: usize, w: usize, row: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; batch * row];
    for b in 0..batch {
        out[b * row..b * row + w].copy_from_slice(&x[b * w..(b + 1) * w]);
    }
    out
}

impl NetPolicy {
    /// The policy of `net` (on observations of `obs_dim` floats, acting in `space`) named
    /// `name`, with `norm` frozen.
    pub(crate) fn new(
        name: String,
        obs_dim: usize,
        space: Space,
        mut norm: ObsNormalizer,
        net: Net,
        dev: Dev,
    ) -> Self {
        norm.frozen = true;
        let tape_free = match &net {
            Net::ActorCritic(ac) => TapeFree::ActorCritic(AcGrad::of(ac)),
            Net::Q(q) => TapeFree::Q(HeadGrad::q_of(q)),
        };
        Self {
            name,
            obs_dim,
            kind: ActKind::of(&space),
            space,
            norm,
            net,
            dev,
            tape_free,
        }
    }

    fn check(&self, obs: &[f32], batch: usize) -> Result<(), PolicyError> {
        if obs.len() != batch * self.obs_dim {
            return Err(PolicyError::BadBatch {
                policy: self.name.clone(),
                batch,
                obs_dim: self.obs_dim,
                found: obs.len(),
            });
        }
        Ok(())
    }

    /// The frozen observation normaliser.
    pub fn normalizer(&self) -> &ObsNormalizer {
        &self.norm
    }

    /// Normalises and pads raw rows for the network.
    fn prepare(&self, obs: &[f32], batch: usize) -> Vec<f32> {
        let width = self.net.input_width();
        pad_rows_to(&self.norm, obs, self.obs_dim, batch, width)
    }

    /// Outputs for already normalised, padded rows.
    pub(crate) fn forward_padded(&self, padded: Vec<f32>, batch: usize) -> PolicyOutput {
        let w = self.kind.width();
        match &self.tape_free {
            TapeFree::ActorCritic(ac) => {
                let (head, value) = ac.forward(&padded, batch);
                PolicyOutput {
                    dist: self.dist_of(unpad(&head, batch, w), batch),
                    value: Some(value),
                    q: None,
                }
            }
            TapeFree::Q(qn) => {
                let q = unpad(&qn.forward(&padded, batch), batch, w);
                PolicyOutput {
                    dist: DistBatch::Categorical {
                        logits: q.clone(),
                        n: w,
                    },
                    value: None,
                    q: Some(q),
                }
            }
        }
    }

    fn dist_of(&self, out: Vec<f32>, batch: usize) -> DistBatch {
        match self.kind {
            ActKind::Categorical(n) => DistBatch::Categorical { logits: out, n },
            ActKind::Gaussian(dim) => {
                let ls = match &self.net {
                    Net::ActorCritic(ac) => ac.log_std(),
                    Net::Q(_) => None,
                }
                .expect("gaussian policies are actor-critics with a log-std row")
                .as_vec();
                let log_std = (0..batch).flat_map(|_| ls[..dim].iter().copied()).collect();
                DistBatch::Gaussian {
                    mean: out,
                    log_std,
                    dim,
                }
            }
        }
    }
}

impl Policy for NetPolicy {
    fn name(&self) -> &str {
        &self.name
    }
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    fn action_space(&self) -> &Space {
        &self.space
    }
    fn heads(&self) -> Heads {
        match self.net {
            Net::ActorCritic(_) => Heads {
                value: true,
                q: false,
            },
            Net::Q(_) => Heads {
                value: false,
                q: true,
            },
        }
    }
    fn obs_scale(&self) -> Option<Vec<f32>> {
        self.norm.scale()
    }

    /// # Panics
    /// If `obs.len() != batch * obs_dim()` (use [`Policy::gradient`] for a checked call).
    fn forward(&self, obs: &[f32], batch: usize) -> PolicyOutput {
        if let Err(e) = self.check(obs, batch) {
            panic!("{e}");
        }
        self.forward_padded(self.prepare(obs, batch), batch)
    }

    fn gradient(
        &self,
        obs: &[f32],
        batch: usize,
        loss_grad: &mut dyn FnMut(&PolicyOutput) -> OutputGrad,
    ) -> Result<(PolicyOutput, Vec<f32>), PolicyError> {
        self.gradient_of(obs, batch, true, loss_grad)
    }

    /// An actor-critic skips its critic (half an MLP policy's work).
    fn dist_gradient(
        &self,
        obs: &[f32],
        batch: usize,
        loss_grad: &mut dyn FnMut(&PolicyOutput) -> OutputGrad,
    ) -> Result<(PolicyOutput, Vec<f32>), PolicyError> {
        self.gradient_of(obs, batch, false, loss_grad)
    }
}

impl NetPolicy {
    /// [`Policy::gradient`], or [`Policy::dist_gradient`] without `with_value`.
    fn gradient_of(
        &self,
        obs: &[f32],
        batch: usize,
        with_value: bool,
        loss_grad: &mut dyn FnMut(&PolicyOutput) -> OutputGrad,
    ) -> Result<(PolicyOutput, Vec<f32>), PolicyError> {
        self.check(obs, batch)?;
        let x = self.prepare(obs, batch);
        let width = self.net.input_width();
        let w = self.kind.width();
        let row = self.net.output_width();
        let mut out = None;
        let gx = match &self.tape_free {
            TapeFree::ActorCritic(ac) => {
                let mut call = |head: &[f32], value: Option<&[f32]>| {
                    let o = PolicyOutput {
                        dist: self.dist_of(unpad(head, batch, w), batch),
                        value: value.map(<[f32]>::to_vec),
                        q: None,
                    };
                    let g = loss_grad(&o);
                    out = Some(o);
                    let gd = match &g.dist {
                        Some(DistBatch::Categorical { logits, .. }) => repad(logits, batch, w, row),
                        // log-std is state-independent: its gradient does not reach the obs.
                        Some(DistBatch::Gaussian { mean, .. }) => repad(mean, batch, w, row),
                        None => vec![0.0; batch * row],
                    };
                    (gd, g.value)
                };
                if with_value {
                    let (_, _, gx) = ac.input_gradient(&x, batch, &mut |head, value| {
                        let (gd, gv) = call(head, Some(value));
                        (gd, gv.unwrap_or_else(|| vec![0.0; batch]))
                    });
                    gx
                } else {
                    let (_, gx) =
                        ac.actor_input_gradient(&x, batch, &mut |head| call(head, None).0);
                    gx
                }
            }
            TapeFree::Q(qn) => {
                let (_, gx) = qn.input_gradient(&x, batch, &mut |qrows| {
                    let q = unpad(qrows, batch, w);
                    let o = PolicyOutput {
                        dist: DistBatch::Categorical {
                            logits: q.clone(),
                            n: w,
                        },
                        value: None,
                        q: Some(q),
                    };
                    let g = loss_grad(&o);
                    out = Some(o);
                    let mut gq = vec![0.0f32; batch * w];
                    if let Some(DistBatch::Categorical { logits, .. }) = &g.dist {
                        gq.iter_mut().zip(logits).for_each(|(a, b)| *a += b);
                    }
                    if let Some(gqv) = &g.q {
                        gq.iter_mut().zip(gqv).for_each(|(a, b)| *a += b);
                    }
                    repad(&gq, batch, w, row)
                });
                gx
            }
        };
        let out = out.expect("the loss-gradient callback ran");
        let mut gobs = Vec::with_capacity(batch * self.obs_dim);
        for b in 0..batch {
            let mut row = gx[b * width..b * width + self.obs_dim].to_vec();
            self.norm
                .backward(&obs[b * self.obs_dim..(b + 1) * self.obs_dim], &mut row);
            gobs.extend(row);
        }
        Ok((out, gobs))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::mlp_layers;
    use feint_envs::BoxSpace;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// An f64 reference forward of one MLP on raw `obs` (normalised and padded as the policy
    /// does, but in f64 with no clipping inside the tested region).
    fn mlp64(layers: &[crate::nn::Layer64], norm: &ObsNormalizer, obs: &[f64]) -> Vec<f64> {
        let mut x = vec![0.0f64; layers[0].1];
        for (j, &v) in obs.iter().enumerate() {
            let z = (v - norm.rms.mean[j]) / (norm.rms.var[j] + 1e-8).sqrt();
            x[j] = z.clamp(-f64::from(norm.clip), f64::from(norm.clip));
        }
        crate::nn::mlp64(layers, x)
    }

    fn policy(space: Space, obs_dim: usize, q: bool) -> NetPolicy {
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut norm = ObsNormalizer::new(obs_dim, true);
        let rows: Vec<Vec<f32>> = (0..50)
            .map(|_| {
                (0..obs_dim)
                    .map(|j| rng.gen_range(-1.0..1.0) * (j + 1) as f32 + j as f32)
                    .collect()
            })
            .collect();
        norm.observe(&rows);
        norm.frozen = true;
        let net = if q {
            Net::Q(QFn::Mlp(crate::nn::QNet::padded(&dev, &mut rng)))
        } else {
            let mut ac = crate::nn::ActorCriticNet::padded(&dev, &mut rng);
            // Larger head weights than the 0.01-gain init, so the test exercises real slopes.
            let w: Vec<f32> = ac.actor.layers[2]
                .weight
                .as_vec()
                .iter()
                .map(|v| v * 100.0)
                .collect();
            ac.actor.layers[2].weight.copy_from(&w);
            Net::ActorCritic(AcNet::Mlp(ac))
        };
        NetPolicy::new("test".into(), obs_dim, space, norm, net, dev)
    }

    /// `Policy::gradient` against central differences of an f64 reference forward. The dfdx
    /// pass is f32, so the tolerance is f32 round-off through three layers (≈1e-6 relative,
    /// checked at 1e-4 absolute-or-relative); the f64 differences (h = 1e-6) are exact to ~1e-9.
    #[test]
    fn gradient_matches_f64_finite_differences() {
        let cases = [
            (
                Space::Box(BoxSpace::uniform(-1.0, 1.0, &[3])),
                5usize,
                false,
            ),
            (Space::Discrete(4), 4, false),
            (Space::Discrete(3), 6, true),
        ];
        for (space, obs_dim, q) in cases {
            let p = policy(space, obs_dim, q);
            let w = p.kind.width();
            let batch = 2;
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let mut obs: Vec<f32> = (0..batch * obs_dim)
                .map(|i| rng.gen_range(-1.0..1.0) + (i % obs_dim) as f32)
                .collect();
            obs[1] = 1e4; // far outside ±10σ: clipped, so its gradient must be exactly 0
            let cd: Vec<f32> = (0..batch * w).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let cv: Vec<f32> = (0..batch).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let (out, g) = p
                .gradient(&obs, batch, &mut |o: &PolicyOutput| OutputGrad {
                    dist: Some(match &o.dist {
                        DistBatch::Categorical { n, .. } => DistBatch::Categorical {
                            logits: cd.clone(),
                            n: *n,
                        },
                        DistBatch::Gaussian { dim, .. } => DistBatch::Gaussian {
                            mean: cd.clone(),
                            log_std: vec![0.0; cd.len()],
                            dim: *dim,
                        },
                    }),
                    value: o.value.as_ref().map(|_| cv.clone()),
                    q: None,
                })
                .unwrap();
            assert_eq!(out, p.forward(&obs, batch));
            let (head_layers, critic_layers) = match &p.net {
                Net::ActorCritic(AcNet::Mlp(ac)) => {
                    (mlp_layers(&ac.actor), Some(mlp_layers(&ac.critic)))
                }
                Net::Q(QFn::Mlp(qn)) => (mlp_layers(&qn.q), None),
                _ => unreachable!("vector policies"),
            };
            let loss = |o: &[f64], b: usize| -> f64 {
                let h = mlp64(&head_layers, &p.norm, o);
                let mut l: f64 = (0..w).map(|k| f64::from(cd[b * w + k]) * h[k]).sum::<f64>();
                if let Some(cl) = &critic_layers {
                    l += f64::from(cv[b]) * mlp64(cl, &p.norm, o)[0];
                }
                l
            };
            for b in 0..batch {
                let row: Vec<f64> = obs[b * obs_dim..(b + 1) * obs_dim]
                    .iter()
                    .map(|&v| f64::from(v))
                    .collect();
                for j in 0..obs_dim {
                    let h = 1e-6;
                    let (mut up, mut dn) = (row.clone(), row.clone());
                    up[j] += h;
                    dn[j] -= h;
                    let fd = (loss(&up, b) - loss(&dn, b)) / (2.0 * h);
                    let got = f64::from(g[b * obs_dim + j]);
                    assert!(
                        (got - fd).abs() <= 1e-4 * fd.abs().max(1.0),
                        "q={q} row {b} elem {j}: gradient {got} vs finite difference {fd}"
                    );
                    if b == 0 && j == 1 {
                        assert_eq!(got, 0.0, "clipped element");
                    }
                }
            }
        }
    }

    /// Pixel policies: the batched input gradient equals the per-frame ones, and agrees with a
    /// directional finite difference of the forward (f32, so a loose tolerance; the conv op
    /// itself is checked in f64 in `conv`).
    #[test]
    fn pixel_gradient_is_batched_and_matches_directional_differences() {
        use crate::conv::{PixelActorCritic, PixelQNet, PIXEL_IN};
        let dev = Dev::default();
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let nets = [
            Net::ActorCritic(AcNet::Pixel(PixelActorCritic::new(&dev, false, &mut rng))),
            Net::Q(QFn::Pixel(PixelQNet::new(&dev, &mut rng))),
        ];
        for net in nets {
            let p = NetPolicy::new(
                "pixel".into(),
                PIXEL_IN,
                Space::Discrete(6),
                ObsNormalizer::new(PIXEL_IN, false),
                net,
                dev.clone(),
            );
            assert_eq!(p.obs_scale(), None, "pixels are not normalised");
            let batch = 3;
            let obs: Vec<f32> = (0..batch * PIXEL_IN)
                .map(|_| rng.gen_range(0.0..1.0))
                .collect();
            let cd: Vec<f32> = (0..batch * 6).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let cv: Vec<f32> = (0..batch).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let grad_of = |o: &[f32], rows: std::ops::Range<usize>| {
                let b = rows.len();
                let (cd, cv) = (cd[rows.start * 6..rows.end * 6].to_vec(), cv[rows].to_vec());
                p.gradient(o, b, &mut |out: &PolicyOutput| OutputGrad {
                    dist: Some(DistBatch::Categorical {
                        logits: cd.clone(),
                        n: 6,
                    }),
                    value: out.value.as_ref().map(|_| cv.clone()),
                    q: None,
                })
                .unwrap()
            };
            let loss = |o: &[f32], rows: std::ops::Range<usize>| -> f64 {
                let out = p.forward(o, rows.len());
                let DistBatch::Categorical { logits, .. } = &out.dist else {
                    unreachable!()
                };
                let mut l: f64 = logits
                    .iter()
                    .zip(&cd[rows.start * 6..rows.end * 6])
                    .map(|(a, b)| f64::from(a * b))
                    .sum();
                if let Some(v) = &out.value {
                    l += v
                        .iter()
                        .zip(&cv[rows])
                        .map(|(a, b)| f64::from(a * b))
                        .sum::<f64>();
                }
                l
            };
            let (out, g) = grad_of(&obs, 0..batch);
            assert_eq!(out, p.forward(&obs, batch));
            assert!(g.iter().any(|&v| v != 0.0));
            for b in 0..batch {
                let row = &obs[b * PIXEL_IN..(b + 1) * PIXEL_IN];
                let (_, gb) = grad_of(row, b..b + 1);
                for (x, y) in gb.iter().zip(&g[b * PIXEL_IN..(b + 1) * PIXEL_IN]) {
                    assert!((x - y).abs() <= 1e-5 * y.abs().max(1e-2), "{x} vs {y}");
                }
                // Directional derivative along the gradient itself (largest signal).
                let gr = &g[b * PIXEL_IN..(b + 1) * PIXEL_IN];
                let norm = gr.iter().map(|v| f64::from(v * v)).sum::<f64>().sqrt();
                let h = 1e-2 / norm;
                let shifted = |sign: f64| -> Vec<f32> {
                    row.iter()
                        .zip(gr)
                        .map(|(x, d)| (f64::from(*x) + sign * h * f64::from(*d)) as f32)
                        .collect()
                };
                let fd =
                    (loss(&shifted(1.0), b..b + 1) - loss(&shifted(-1.0), b..b + 1)) / (2.0 * h);
                assert!(
                    (fd - norm * norm).abs() <= 2e-2 * norm * norm,
                    "row {b}: directional fd {fd} vs |g|² {}",
                    norm * norm
                );
            }
        }
    }

    /// `dist_gradient` (critic skipped) gives the same distribution and the same input
    /// gradient as `gradient` with no value gradient, up to the sign of exact zeros, for
    /// Gaussian and categorical MLP actor-critics, a Q-network and the pixel actor-critic; it
    /// hands the loss no value.
    #[test]
    fn dist_gradient_is_gradient_without_the_critic() {
        use crate::conv::{PixelActorCritic, PIXEL_IN};
        let dev = Dev::default();
        let pixel = NetPolicy::new(
            "pixel".into(),
            PIXEL_IN,
            Space::Discrete(6),
            ObsNormalizer::new(PIXEL_IN, false),
            Net::ActorCritic(AcNet::Pixel(PixelActorCritic::new(
                &dev,
                false,
                &mut ChaCha8Rng::seed_from_u64(3),
            ))),
            dev,
        );
        let policies = [
            policy(Space::Box(BoxSpace::uniform(-1.0, 1.0, &[3])), 5, false),
            policy(Space::Discrete(4), 4, false),
            policy(Space::Discrete(3), 6, true),
            pixel,
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for p in &policies {
            let batch = 3;
            let obs: Vec<f32> = (0..batch * p.obs_dim)
                .map(|_| rng.gen_range(0.0..1.0))
                .collect();
            let loss = |o: &PolicyOutput| {
                let dist = match &o.dist {
                    DistBatch::Categorical { logits, n } => DistBatch::Categorical {
                        logits: logits.iter().map(|l| l.sin()).collect(),
                        n: *n,
                    },
                    DistBatch::Gaussian { mean, log_std, dim } => DistBatch::Gaussian {
                        mean: mean.iter().map(|m| 1.0 + m).collect(),
                        log_std: log_std.clone(),
                        dim: *dim,
                    },
                };
                OutputGrad {
                    dist: Some(dist),
                    value: None,
                    q: None,
                }
            };
            let (full_out, full) = p.gradient(&obs, batch, &mut |o| loss(o)).unwrap();
            let mut seen_value = None;
            let (out, g) = p
                .dist_gradient(&obs, batch, &mut |o| {
                    seen_value = Some(o.value.clone());
                    loss(o)
                })
                .unwrap();
            assert_eq!(out.dist, full_out.dist, "{}", p.name);
            assert_eq!(
                g, full,
                "{}: input gradients (== ignores zero signs)",
                p.name
            );
            assert!(g.iter().any(|v| *v != 0.0), "{}: a zero gradient", p.name);
            if p.heads().value {
                assert_eq!(seen_value, Some(None), "{}: the critic ran", p.name);
            }
        }
    }

    #[test]
    fn bad_batch_is_an_error() {
        let p = policy(Space::Discrete(2), 4, false);
        let e = p
            .gradient(&[0.0; 7], 2, &mut |_| OutputGrad::default())
            .unwrap_err();
        assert!(matches!(e, PolicyError::BadBatch { found: 7, .. }), "{e}");
    }
}
