//! `tanh` on `f32` slices, bit for bit what glibc 2.36's `tanhf` returns, without a libm call
//! per element.
//!
//! The attacks' tape-free forwards spend a third of a locomotion cell in `tanhf` (the 64-64
//! tanh MLPs: 128 calls per row per forward, ≈ 13 forwards per attacked step). glibc's
//! `tanhf` is the fdlibm algorithm (Sun Microsystems, 1993), through its `expm1f`:
//! `tanh x = −t/(t + 2)` with `t = expm1(−2|x|)` below 1 and `1 − 2/(t + 2)` with
//! `t = expm1(2|x|)` from 1 to 22, `±1` beyond. Here the same operations run in the same
//! order on every element, so the results carry the same bits (checked against the
//! platform's `f32::tanh` over every `f32`: `cargo test --release -p feint-agents
//! tanh_matches_libm_on_every_f32 -- --ignored`); the committed figures were made with
//! glibc 2.36, and with this the attack path no longer depends on the platform's libm.
//!
//! The slice form has no branches (every case computed, the right one selected), so it
//! vectorises: 8 lanes where the CPU has AVX2 (detected at run time), 4 otherwise. Measured
//! (`tanh_speed` below, 64-float rows of U(−3, 3), same window): 7.5 ns per element through
//! libm, 8.7 for the scalar port, 2.6 for the AVX2 slice form.
//!
//! The two branches of `tanh` reach `expm1` with arguments in `[−2, 0)` and `[2, 44)` only,
//! so of fdlibm's `expm1f` cases this keeps `|a| ≤ ln2/2` (`k = 0`), `k = ±1`, `k ≤ −2` or
//! `k > 56`, `2 ≤ k < 23` and `23 ≤ k ≤ 56` (`k` the power of two split off `a`); its
//! overflow and `a < −27·ln2` returns are unreachable, and its `|a| < 2⁻²⁵` return gives what
//! the `k = 0` case gives (both checked by the exhaustive test).

// fdlibm's `expm1f` constants, by their bits: ln 2 split into a high part with trailing zero
// bits (so `k·LN2_HI` is exact) and the rest, 1/ln 2, and the scaled coefficients of its
// rational approximation.
const LN2_HI: f32 = f32::from_bits(0x3f31_7180);
const LN2_LO: f32 = f32::from_bits(0x3717_f7d1);
const INV_LN2: f32 = f32::from_bits(0x3fb8_aa3b);
const Q1: f32 = f32::from_bits(0xbd08_8889);
const Q2: f32 = f32::from_bits(0x3ad0_0d01);
const Q3: f32 = f32::from_bits(0xb8a6_70cd);
const Q4: f32 = f32::from_bits(0x3686_7e54);
const Q5: f32 = f32::from_bits(0xb457_edbb);

/// `tanh` of every element, in place (see the module docs): [`tanh_lane`] on every element,
/// a loop without branches that the compiler vectorises.
pub(crate) fn tanh_in_place(x: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { tanh_in_place_avx2(x) };
    }
    x.iter_mut().for_each(|v| *v = tanh_lane(*v));
}

/// [`tanh_in_place`] compiled for AVX2 (8 lanes and blends instead of SSE2's 4 and masks).
/// The same operations in the same order: no fused multiply-adds (Rust never contracts), so
/// the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn tanh_in_place_avx2(x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v = tanh_lane(*v));
}

/// [`tanh`] without branches: every case is computed and the right one selected, so a loop
/// over it vectorises. The argument reduction is fdlibm's general one with `k` forced to
/// `±1` on `(ln2/2, 1.5·ln2)` and to 0 below (where it leaves the argument unchanged and the
/// correction `c` zero, exactly as fdlibm's special cases).
#[inline(always)]
fn tanh_lane(v: f32) -> f32 {
    let bits = v.to_bits();
    let ix = bits & 0x7fff_ffff;
    let ax = f32::from_bits(ix);
    let big = ix >= 0x3f80_0000;
    // expm1's argument: −2|v| below 1, 2|v| from 1 (22 and beyond are selected away).
    let a = if big { 2.0 * ax } else { -2.0 * ax };
    let ha = ix + 0x0080_0000; // |a|'s bits (doubling adds one to the exponent)
    let k_general = (INV_LN2 * a + if big { 0.5 } else { -0.5 }) as i32;
    let one = if big { 1 } else { -1 };
    let k = if ha <= 0x3eb1_7218 {
        0
    } else if ha < 0x3f85_1592 {
        one
    } else {
        k_general
    };
    let t = k as f32;
    let hi = a - t * LN2_HI;
    let lo = t * LN2_LO;
    let x = hi - lo;
    let c = (hi - x) - lo;
    let hfx = 0.5 * x;
    let hxs = x * hfx;
    let r1 = 1.0 + hxs * (Q1 + hxs * (Q2 + hxs * (Q3 + hxs * (Q4 + hxs * Q5))));
    let t3 = 3.0 - r1 * hfx;
    let e = hxs * ((r1 - t3) / (6.0 - x * t3));
    let e2 = (x * (e - c) - c) - hxs;
    let scale = |y: f32| f32::from_bits(y.to_bits().wrapping_add(k.wrapping_shl(23) as u32));
    let small_k = f32::from_bits(0x3f80_0000u32.wrapping_sub(0x0100_0000u32 >> (k & 31)));
    let large_k = f32::from_bits(0x7fi32.wrapping_sub(k).wrapping_shl(23) as u32);
    let em1 = if k == 0 {
        x - (x * e - hxs)
    } else if k == -1 {
        0.5 * (x - e2) - 0.5
    } else if k == 1 {
        if x < -0.25 {
            -2.0 * (e2 - (x + 0.5))
        } else {
            1.0 + 2.0 * (x - e2)
        }
    } else if k <= -2 || k > 56 {
        scale(1.0 - (e2 - x)) - 1.0
    } else if k < 23 {
        scale(small_k - (e2 - x))
    } else {
        scale((x - (e2 + large_k)) + 1.0)
    };
    let z = if big {
        1.0 - 2.0 / (em1 + 2.0)
    } else {
        -em1 / (em1 + 2.0)
    };
    let z = if ix >= 0x41b0_0000 { 1.0 } else { z };
    let z = f32::from_bits(z.to_bits() | (bits & 0x8000_0000));
    if ix < 0x2400_0000 {
        // |v| < 2⁻⁵⁵ (and ±0): fdlibm's `v·(1 + v)`, which is `v` for ±0.
        v * (1.0 + v)
    } else if ix >= 0x7f80_0000 {
        // NaN stays NaN, ±∞ → ±1.
        if ix > 0x7f80_0000 {
            v + v
        } else {
            z
        }
    } else {
        z
    }
}

/// `tanh(x)` with glibc 2.36's `tanhf` bits: fdlibm's algorithm with its branches, as it
/// reads in C, the reference the branch-free [`tanh_lane`] selects among (tests only).
#[cfg(test)]
fn tanh(x: f32) -> f32 {
    let bits = x.to_bits();
    let ix = bits & 0x7fff_ffff;
    let z = if ix >= 0x7f80_0000 {
        // ±∞ → ±1, NaN → NaN: fdlibm's `1/x ± 1`.
        return if bits >> 31 == 0 {
            1.0 / x + 1.0
        } else {
            1.0 / x - 1.0
        };
    } else if ix >= 0x41b0_0000 {
        // |x| ≥ 22.
        1.0
    } else if ix == 0 {
        return x;
    } else if ix < 0x2400_0000 {
        // |x| < 2⁻⁵⁵.
        return x * (1.0 + x);
    } else if ix >= 0x3f80_0000 {
        // 1 ≤ |x| < 22.
        let t = expm1(2.0 * x.abs());
        1.0 - 2.0 / (t + 2.0)
    } else {
        let t = expm1(-2.0 * x.abs());
        -t / (t + 2.0)
    };
    if bits >> 31 == 0 {
        z
    } else {
        -z
    }
}

/// fdlibm's `expm1f` on the arguments `tanh` passes it (`[−2, −2⁻⁵⁴]` and `[2, 44)`).
#[cfg(test)]
fn expm1(a: f32) -> f32 {
    let bits = a.to_bits();
    let negative = bits >> 31 != 0;
    let hx = bits & 0x7fff_ffff;
    // Argument reduction: a = k·ln2 + x, with x's rounding error in c.
    let (k, x, c) = if hx > 0x3eb1_7218 {
        // |a| > ln2/2.
        let (hi, lo, k) = if hx < 0x3f85_1592 {
            // and |a| < 1.5·ln2.
            if negative {
                (a + LN2_HI, -LN2_LO, -1)
            } else {
                (a - LN2_HI, LN2_LO, 1)
            }
        } else {
            let k = (INV_LN2 * a + if negative { -0.5 } else { 0.5 }) as i32;
            let t = k as f32;
            (a - t * LN2_HI, t * LN2_LO, k)
        };
        let x = hi - lo;
        (k, x, (hi - x) - lo)
    } else {
        (0, a, 0.0)
    };
    let hfx = 0.5 * x;
    let hxs = x * hfx;
    let r1 = 1.0 + hxs * (Q1 + hxs * (Q2 + hxs * (Q3 + hxs * (Q4 + hxs * Q5))));
    let t = 3.0 - r1 * hfx;
    let e = hxs * ((r1 - t) / (6.0 - x * t));
    if k == 0 {
        return x - (x * e - hxs);
    }
    let e = (x * (e - c) - c) - hxs;
    match k {
        -1 => 0.5 * (x - e) - 0.5,
        1 if x < -0.25 => -2.0 * (e - (x + 0.5)),
        1 => 1.0 + 2.0 * (x - e),
        k if k <= -2 || k > 56 => {
            let y = 1.0 - (e - x);
            f32::from_bits(y.to_bits().wrapping_add((k << 23) as u32)) - 1.0
        }
        k if k < 23 => {
            let t = f32::from_bits(0x3f80_0000 - (0x0100_0000 >> k));
            let y = t - (e - x);
            f32::from_bits(y.to_bits().wrapping_add((k << 23) as u32))
        }
        k => {
            let t = f32::from_bits(((0x7f - k) << 23) as u32);
            let y = (x - (e + t)) + 1.0;
            f32::from_bits(y.to_bits().wrapping_add((k << 23) as u32))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The inputs among every `stride`-th bit pattern in `range` where the platform's
    /// `f32::tanh` and ours differ, for the slice path ([`tanh_in_place`], AVX2 where the CPU
    /// has it), the scalar form and the lane form alone (as SSE2 runs it): their count, and
    /// the first few (x, libm, ours).
    fn mismatches(range: std::ops::Range<u64>, stride: u64) -> (u64, Vec<(f32, f32, f32)>) {
        let (mut n, mut first) = (0, Vec::new());
        let mut chunk = Vec::with_capacity(4096);
        let mut b = range.start;
        while b < range.end {
            chunk.clear();
            while b < range.end && chunk.len() < 4096 {
                chunk.push(f32::from_bits(b as u32));
                b += stride;
            }
            let mut ours = chunk.clone();
            tanh_in_place(&mut ours);
            for (&x, &got) in chunk.iter().zip(&ours) {
                let want = x.tanh();
                for got in [got, tanh(x), tanh_lane(x)] {
                    if want.to_bits() != got.to_bits() && !(want.is_nan() && got.is_nan()) {
                        n += 1;
                        if first.len() < 5 {
                            first.push((x, want, got));
                        }
                    }
                }
            }
        }
        (n, first)
    }

    /// Every 61st bit pattern (70M floats: every exponent and branch, both signs), the edges of
    /// each branch and the specials give the libm's bits, in the slice path and the scalar
    /// form.
    #[test]
    fn tanh_matches_libm_on_a_dense_sample_and_the_branch_edges() {
        let (n, first) = mismatches(0..1 << 32, 61);
        assert_eq!(n, 0, "first mismatches (x, libm, ours): {first:?}");
        let edges: [u32; 8] = [
            0x2400_0000,
            0x3f80_0000,
            0x41b0_0000,
            0x3e31_7218,
            0x3f05_1592,
            0x7f80_0000,
            0,
            0x0000_0001,
        ];
        for e in edges {
            for s in [0, 0x8000_0000u32] {
                let lo = u64::from((e | s).saturating_sub(64));
                let (n, first) = mismatches(lo..lo + 128, 1);
                assert_eq!(n, 0, "near {e:#x}: {first:?}");
            }
        }
        assert!(tanh(f32::NAN).is_nan());
        assert_eq!(tanh(f32::INFINITY), 1.0);
        assert_eq!(tanh(f32::NEG_INFINITY), -1.0);
        assert_eq!(tanh(-0.0).to_bits(), (-0.0f32).to_bits());
    }

    /// ns per element of the platform's `f32::tanh`, the scalar port and the lane form over
    /// 64-float rows of N(0, 1) values (`cargo test --release -p feint-agents
    /// tanh_speed -- --ignored --nocapture`). A measurement, not a test.
    #[test]
    #[ignore = "a benchmark; run in release"]
    fn tanh_speed() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let xs: Vec<f32> = (0..64 * 32).map(|_| rng.gen_range(-3.0f32..3.0)).collect();
        let time = |f: &dyn Fn(&mut [f32])| {
            let mut buf = xs.clone();
            let t = std::time::Instant::now();
            for _ in 0..2000 {
                buf.copy_from_slice(&xs);
                f(std::hint::black_box(&mut buf));
            }
            t.elapsed().as_secs_f64() * 1e9 / (2000 * xs.len()) as f64
        };
        let libm = time(&|b| b.iter_mut().for_each(|v| *v = v.tanh()));
        let scalar = time(&|b| b.iter_mut().for_each(|v| *v = tanh(*v)));
        let lane = time(&|b| tanh_in_place(b));
        eprintln!("ns/element: libm {libm:.2}, scalar port {scalar:.2}, lane form {lane:.2}");
    }

    /// All 2³² inputs (≈ 1 min in release): `cargo test --release -p feint-agents
    /// tanh_matches_libm_on_every_f32 -- --ignored`.
    #[test]
    #[ignore = "exhaustive: run in release"]
    fn tanh_matches_libm_on_every_f32() {
        let (n, first) = mismatches(0..1 << 32, 1);
        assert_eq!(n, 0, "first mismatches (x, libm, ours): {first:?}");
    }
}
