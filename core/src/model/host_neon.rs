//! [`HostModel`](super::HostModel)'s int8 one-state kernel in NEON lanes, for AArch64
//! (`pulp::aarch64::Neon`, found at run time; safe intrinsics, no `unsafe` here), for the point
//! robots' shape: two hidden layers of ≤ 16 channels on ≤ 4 inputs ([`NeonNet`], decoded once by
//! `HostModel::new`; `HostModel::is_feasible_batch` runs it state by state). Each layer's sixteen accumulators are four `int32x4` vectors; every input adds
//! its sixteen channels' weights times the input (`smlal` by lane, four exact MACs an instruction).
//!
//! The same integers as [`kernel::requantise`], lane by lane, from NEON's own fixed-point multiplies:
//! for `m ≥ 0` and `|A| < 2^23`, `⌊(A·m + 2^31) / 2^32⌋ = ⌊(⌊2A·m / 2^32⌋ + 1) / 2⌋` (floors nest) is
//! `vqdmulh` (the doubled product's high word, which cannot saturate for `m ≥ 0`) and a rounding
//! shift by one (`vrshr`); the LeakyReLU side `⌊(2t·σ + 2^31) / 2^32⌋` is `vqrdmulh(t, σ)` itself;
//! the side is chosen by the accumulator's sign, as the kernel does. `core/tests/batch.rs` compares
//! every verdict and accumulator with the portable lanes' (on an x86-64 machine `scripts/test.sh`
//! runs it for AArch64 under QEMU).
//!
//! [`kernel::requantise`]: crate::kernel::requantise

use core::arch::aarch64::{int16x4_t, int16x8_t, int32x4_t};

use pulp::aarch64::Neon;

use super::Table;
use crate::format::{ACT_MAX, ACT_MIN};
use crate::kernel::quantise_input;

/// Channels of a layer, at most.
const WIDE: usize = 16;

/// The network of [`Table`] laid out for one state in NEON lanes: two hidden layers of at most
/// sixteen channels (channels past the layer's zero), at most four inputs, an output layer of at
/// most sixteen inputs; built by [`HostModel`](super::HostModel) on AArch64 when the network has
/// that shape.
#[derive(Clone, Debug)]
pub(super) struct NeonNet {
    /// Per input of the first layer and of the second, its sixteen channels' weights.
    cols1: [[i16; WIDE]; 4],
    cols2: [[i16; WIDE]; WIDE],
    /// Per layer the sixteen biases and multipliers, and the LeakyReLU `σ`.
    bias: [[i32; WIDE]; 2],
    mult: [[i32; WIDE]; 2],
    sigma: [i32; 2],
    /// The output layer's sixteen weights.
    out: [i16; WIDE],
}

impl NeonNet {
    /// `t`'s network in this layout, or `None` if it has another shape.
    pub(super) fn new(t: &Table) -> Option<Self> {
        let (p1, c1, ..) = t.layer(0);
        let (p2, c2, ..) = t.layer(1);
        let fits = t.hidden == 2 && t.inputs <= 4 && p1 <= 2 && 2 * p2 <= WIDE;
        if !fits || c1 > WIDE || c2 > WIDE || 2 * t.out_pairs > WIDE {
            return None;
        }
        let mut n = NeonNet {
            cols1: [[0; WIDE]; 4],
            cols2: [[0; WIDE]; WIDE],
            bias: [[0; WIDE]; 2],
            mult: [[0; WIDE]; 2],
            sigma: [0; 2],
            out: [0; WIDE],
        };
        for l in 0..2 {
            let (pairs, channels, c_at, w_at, sigma) = t.layer(l);
            let cols: &mut [[i16; WIDE]] = if l == 0 { &mut n.cols1 } else { &mut n.cols2 };
            for (p, [even, odd]) in cols
                .as_chunks_mut::<2>()
                .0
                .iter_mut()
                .enumerate()
                .take(pairs)
            {
                for (c, (a, b)) in even.iter_mut().zip(odd).enumerate().take(channels) {
                    let w = super::at(&t.weights, w_at + super::slot_of(c, p, pairs));
                    (*a, *b) = (w as i16, (w >> 16) as i16);
                }
            }
            let (bias, mult) = (&mut n.bias[l], &mut n.mult[l]);
            for (c, (b, m)) in bias.iter_mut().zip(mult).enumerate().take(channels) {
                (*b, *m) = (super::at(&t.bias, c_at + c), super::at(&t.mult, c_at + c));
            }
            n.sigma[l] = sigma;
        }
        for (two, &w) in n.out.as_chunks_mut::<2>().0.iter_mut().zip(&t.out_weights) {
            *two = [w as i16, (w >> 16) as i16];
        }
        Some(n)
    }
}

/// Four accumulator vectors: sixteen channels.
type Acc = (int32x4_t, int32x4_t, int32x4_t, int32x4_t);

/// `acc` plus input lane `L` of `x` times its sixteen channels' weights `col`.
#[inline(always)]
fn input<const L: i32>(simd: Neon, acc: Acc, col: &[i16; WIDE], x: int16x8_t) -> Acc {
    let n = simd.neon;
    let [lo, hi]: [int16x8_t; 2] = bytemuck::cast(*col);
    (
        n.vmlal_laneq_s16::<L>(acc.0, n.vget_low_s16(lo), x),
        n.vmlal_high_laneq_s16::<L>(acc.1, lo, x),
        n.vmlal_laneq_s16::<L>(acc.2, n.vget_low_s16(hi), x),
        n.vmlal_high_laneq_s16::<L>(acc.3, hi, x),
    )
}

/// Four channels' accumulators requantised (see the module's text) and clamped to activations.
#[inline(always)]
fn requantise(simd: Neon, acc: int32x4_t, m: int32x4_t, sigma: int32x4_t) -> int16x4_t {
    let n = simd.neon;
    let t = n.vrshrq_n_s32::<1>(n.vqdmulhq_s32(acc, m));
    let negative = n.vqrdmulhq_s32(t, sigma);
    let y = n.vbslq_s32(n.vcltzq_s32(acc), negative, t);
    let y = n.vmaxq_s32(y, n.vdupq_n_s32(ACT_MIN));
    n.vmovn_s32(n.vminq_s32(y, n.vdupq_n_s32(ACT_MAX)))
}

/// One state's output accumulator through [`NeonNet`], as the function [`Neon::vectorize`] compiles.
pub(super) struct OneState<'t> {
    /// The processor's NEON.
    pub simd: Neon,
    /// The network in these lanes.
    pub net: &'t NeonNet,
    /// Its table (the input quantisation and the output bias).
    pub table: &'t Table,
    /// The state, validated.
    pub state: &'t [f32],
}

impl pulp::NullaryFnOnce for OneState<'_> {
    type Output = i32;

    #[inline(always)]
    fn call(self) -> i32 {
        let OneState {
            simd,
            net: w,
            table: t,
            state,
        } = self;
        let n = simd.neon;
        // The inputs, quantised as the portable lanes do (lanes past the model's inputs are 0).
        let mut q = [0i16; 8];
        for (j, qj) in q.iter_mut().enumerate().take(t.inputs.min(4)) {
            let s = state.get(t.input_index[j]).copied().unwrap_or(0.0);
            *qj = quantise_input(s, t.input_a[j], t.input_b[j]);
        }
        let x: int16x8_t = bytemuck::cast(q);
        let c = &w.cols1;
        let acc = input::<0>(simd, vectors(w.bias[0]), &c[0], x);
        let acc = input::<1>(simd, acc, &c[1], x);
        let acc = input::<2>(simd, acc, &c[2], x);
        let acc = input::<3>(simd, acc, &c[3], x);
        let (y0, y1) = layer_output(simd, w, 0, acc);
        let c = &w.cols2;
        let acc = input::<0>(simd, vectors(w.bias[1]), &c[0], y0);
        let acc = input::<1>(simd, acc, &c[1], y0);
        let acc = input::<2>(simd, acc, &c[2], y0);
        let acc = input::<3>(simd, acc, &c[3], y0);
        let acc = input::<4>(simd, acc, &c[4], y0);
        let acc = input::<5>(simd, acc, &c[5], y0);
        let acc = input::<6>(simd, acc, &c[6], y0);
        let acc = input::<7>(simd, acc, &c[7], y0);
        let acc = input::<0>(simd, acc, &c[8], y1);
        let acc = input::<1>(simd, acc, &c[9], y1);
        let acc = input::<2>(simd, acc, &c[10], y1);
        let acc = input::<3>(simd, acc, &c[11], y1);
        let acc = input::<4>(simd, acc, &c[12], y1);
        let acc = input::<5>(simd, acc, &c[13], y1);
        let acc = input::<6>(simd, acc, &c[14], y1);
        let acc = input::<7>(simd, acc, &c[15], y1);
        let (y0, y1) = layer_output(simd, w, 1, acc);
        let [o0, o1]: [int16x8_t; 2] = bytemuck::cast(w.out);
        let p = n.vmull_s16(n.vget_low_s16(y0), n.vget_low_s16(o0));
        let p = n.vmlal_high_s16(p, y0, o0);
        let p = n.vmlal_s16(p, n.vget_low_s16(y1), n.vget_low_s16(o1));
        let p = n.vmlal_high_s16(p, y1, o1);
        t.out_bias.wrapping_add(n.vaddvq_s32(p))
    }
}

/// Layer `l`'s sixteen accumulators as activations: channels 0–7 and 8–15.
#[inline(always)]
fn layer_output(simd: Neon, w: &NeonNet, l: usize, acc: Acc) -> (int16x8_t, int16x8_t) {
    let n = simd.neon;
    let (m0, m1, m2, m3) = vectors(w.mult[l]);
    let s = n.vdupq_n_s32(w.sigma[l]);
    (
        n.vcombine_s16(
            requantise(simd, acc.0, m0, s),
            requantise(simd, acc.1, m1, s),
        ),
        n.vcombine_s16(
            requantise(simd, acc.2, m2, s),
            requantise(simd, acc.3, m3, s),
        ),
    )
}

/// Sixteen `i32` as four vectors.
#[inline(always)]
fn vectors(v: [i32; WIDE]) -> Acc {
    let [a, b, c, d]: [int32x4_t; 4] = bytemuck::cast(v);
    (a, b, c, d)
}
