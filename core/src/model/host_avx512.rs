//! [`HostModel`](super::HostModel)'s int8 kernels in 512-bit AVX-512 lanes, for x86-64 processors
//! that have AVX-512 F/BW/DQ/VL (`pulp::x86::V4`, chosen at run time like AVX2 in `host_avx2.rs`;
//! safe intrinsics, no `unsafe` here):
//!
//! - **batches**, sixteen states per vector: one 16-bit multiply-add per input pair and state;
//!   networks of at most four inputs, states of at most four entries and hidden layers of the
//!   shapes the AVX2 batch unrolls (≤ 8 input pairs, 8 or 16 channels) with LeakyReLU slopes below
//!   ½ (others take AVX2's batch);
//! - **one state** of the point robots' shape (two hidden layers of ≤ 16 channels on ≤ 4 inputs,
//!   slopes below ½): each layer's sixteen channels in one vector ([`Wide`], decoded once by
//!   `HostModel::new`), the activations narrowed to the next layer's eight input pairs in order.
//!
//! The same integer arithmetic as the AVX2 and portable lanes: [`kernel::requantise`] lane by lane
//! (the 32 × 32 → 64-bit rounding multiply on the even and the odd lanes, one shuffle to put the
//! high words back in order; the LeakyReLU side as `max(t, round(t·slope))`, see [`requantise`]),
//! so every verdict and accumulator is the model's, bit for bit (`core/tests/batch.rs` runs every
//! comparison for each kind of lanes the processor has).
//!
//! [`kernel::requantise`]: crate::kernel::requantise

use core::arch::x86_64::{__m512, __m512i};

use pulp::x86::V4;

use super::{ConstraintModel, FixedLayer, Table, EMPTY_FIXED, LANES};
use crate::format::{ACT_MAX, ACT_MIN, MAX_LAYERS};

/// States per vector.
const WIDE: usize = 16;

/// Input pairs of a layer this kernel unrolls, at most (and pairs of its output).
const PAIRS: usize = 8;

/// [`ConstraintModel`]'s int8 batch as the function [`V4::vectorize`] compiles for AVX-512 (a
/// struct, not a closure, so that every intrinsic below is inlined there).
pub(super) struct Batch<'t, 'm> {
    /// The processor's AVX-512.
    pub simd: V4,
    /// The decoded network.
    pub table: &'t Table,
    /// The model (its state length).
    pub model: &'t ConstraintModel<'m>,
    /// The states, row-major, `out.len()` of them (lengths checked).
    pub states: &'t [f32],
    /// One verdict per state.
    pub out: &'t mut [bool],
}

impl pulp::NullaryFnOnce for Batch<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn call(self) {
        let Batch {
            simd,
            table,
            model,
            states,
            out,
        } = self;
        if !table.batch_avx512(simd, model, states, out) {
            let avx2 = super::avx2::Batch {
                simd: *simd,
                table,
                model,
                states,
                out,
            };
            pulp::NullaryFnOnce::call(avx2);
        }
    }
}

/// The 64-bit products of the even lanes (`even`) and of the odd lanes (`odd`, each in the qword of
/// its even neighbour) plus `2^31`: their high words are `⌊(p + 2^31) / 2^32⌋`.
#[inline(always)]
fn rounded_products(simd: V4, even: __m512i, odd: __m512i) -> (__m512i, __m512i) {
    let f = simd.avx512f;
    let half = f._mm512_set1_epi64(1 << 31);
    (
        f._mm512_add_epi64(even, half),
        f._mm512_add_epi64(odd, half),
    )
}

/// The high words of [`rounded_products`] back in lane order: even lanes take dword `2k + 1` of
/// `even` (the swap of each dword pair), odd lanes `odd`'s own.
#[inline(always)]
fn high_words(simd: V4, (even, odd): (__m512i, __m512i)) -> __m512i {
    simd.avx512f
        ._mm512_mask_shuffle_epi32::<0b10_11_00_01>(odd, 0x5555, even)
}

/// `⌊(a·m + 2^31) / 2^32⌋` per 32-bit lane ([`kernel::mul_hi_round`](crate::kernel::mul_hi_round)
/// for sixteen lanes) for a multiplier `m` broadcast to every lane: `_mm512_mul_epi32` multiplies
/// the even lanes, the odd ones shifted down first (`m`'s odd lanes are its even ones).
#[inline(always)]
fn mul_hi_round(simd: V4, a: __m512i, m: __m512i) -> __m512i {
    let f = simd.avx512f;
    let even = f._mm512_mul_epi32(a, m);
    let odd = f._mm512_mul_epi32(f._mm512_srli_epi64::<32>(a), m);
    high_words(simd, rounded_products(simd, even, odd))
}

/// The slopes whose doubled fixed-point value `2σ` is an i32 (`σ < 2^30`, slopes below ½): for
/// them [`requantise`] multiplies `t` by `2σ` instead of `2t` by `σ` (the same product: the loader's
/// accumulator bound `|A| < 2^23` keeps `|t| < 2^22`, so `2t` does not wrap).
pub(super) const SIGMA_LIMIT: i32 = 1 << 30;

/// [`kernel::requantise`](crate::kernel::requantise) of sixteen accumulators with their multiplier
/// `m` and the doubled slope `sigma2 = 2σ` (both broadcast), before the clamp (which
/// [`pair_lanes`] applies in i16 lanes). The larger of `t` and its LeakyReLU value is the one the
/// kernel's sign test picks: for a slope below ½, `round(t·slope)` is at most `t` where `t ≥ 0` and
/// at least `t` where `t < 0` (and `t < 0` only where the accumulator is negative, `m ≥ 0`; where
/// it is negative and `t = 0` both are 0).
#[inline(always)]
fn requantise(simd: V4, acc: __m512i, m: __m512i, sigma2: __m512i) -> __m512i {
    let t = mul_hi_round(simd, acc, m);
    let negative = mul_hi_round(simd, t, sigma2);
    simd.avx512f._mm512_max_epi32(t, negative)
}

/// The short requantisation's operands ([`ShortFixed`](super::ShortFixed)): `m8`, `2^s`
/// broadcast, and `s + 1` as a shift count.
type ShortLanes = (__m512i, __m512i, core::arch::x86_64::__m128i);

/// [`kernel::mul_round_short`](crate::kernel::mul_round_short) of sixteen lanes,
/// `(a·m8 + 2^s) >> (s + 1)` (exact for the table's shifts `s ≤ 22`, see `ShortTable`).
#[inline(always)]
fn mul_round_short(simd: V4, a: __m512i, (m8, half, shift): ShortLanes) -> __m512i {
    let f = simd.avx512f;
    f._mm512_sra_epi32(f._mm512_add_epi32(f._mm512_mullo_epi32(a, m8), half), shift)
}

/// [`requantise`] with short forms ([`kernel::requantise_short`](crate::kernel::requantise_short)):
/// the multiplier `q` and the doubled slope `neg` (`t·2σ8 = 2t·σ8`), the LeakyReLU side as
/// `max(t, round(t·slope))` as there.
#[inline(always)]
fn requantise_short(simd: V4, acc: __m512i, q: ShortLanes, neg: ShortLanes) -> __m512i {
    let t = mul_round_short(simd, acc, q);
    let negative = mul_round_short(simd, t, neg);
    simd.avx512f._mm512_max_epi32(t, negative)
}

/// Where [`pair_lanes`] finds state `s`'s two channels after `packs`, which works per 128-bit
/// block: block `b` holds the first operand's lanes `4b .. 4b + 4` as words `8b ..`, then the second's.
const PAIR_WORDS: [i16; 2 * WIDE] = pair_words();

/// [`PAIR_WORDS`]: word `2s` of the result is state `s`'s first channel, word `2s + 1` its second.
const fn pair_words() -> [i16; 2 * WIDE] {
    let mut w = [0i16; 2 * WIDE];
    let mut s = 0;
    while s < WIDE {
        let at = 8 * (s / 4) + s % 4;
        w[2 * s] = at as i16;
        w[2 * s + 1] = (at + 4) as i16;
        s += 1;
    }
    w
}

/// Two requantised channels of sixteen states, clamped, as the states' input pairs `[y₀, y₁]` of
/// the next layer (one pair per 32-bit lane; saturating to i16 first changes nothing, the clamp is
/// monotone).
#[inline(always)]
fn pair_lanes(simd: V4, y0: __m512i, y1: __m512i) -> __m512i {
    let bw = simd.avx512bw;
    let packed = bw._mm512_packs_epi32(y0, y1);
    let paired = bw._mm512_permutexvar_epi16(bytemuck::cast(PAIR_WORDS), packed);
    bw._mm512_min_epi16(
        bw._mm512_max_epi16(paired, simd.avx512f._mm512_set1_epi16(ACT_MIN as i16)),
        simd.avx512f._mm512_set1_epi16(ACT_MAX as i16),
    )
}

/// The hidden layers' shapes the batch unrolls, `(input pairs, vectors of eight channels)`; a
/// layer's index here is its arm in `passes_avx512`.
const SHAPES: [(usize, usize); 8] = [
    (1, 1),
    (1, 2),
    (2, 1),
    (2, 2),
    (4, 1),
    (4, 2),
    (8, 1),
    (8, 2),
];

/// Where one input's entries lie in a pass ([`gather_indices`]).
type Gather = ([i32; WIDE], [i32; WIDE], u16);

/// Per-input index vectors of [`Table::quantised_lanes`]: lane `s` reads entry `s·n + e` of the
/// sixteen states' `16·n` entries (`n ≤ 4`), from the first two vectors (`lo`, index `< 32`) or
/// the last two (`hi`, index − 32), with the mask of the lanes that read `hi`.
#[inline(always)]
fn gather_indices(n: usize, e: usize) -> Gather {
    let (mut lo, mut hi, mut upper) = ([0i32; WIDE], [0i32; WIDE], 0u16);
    for s in 0..WIDE {
        let at = (s * n + e) as i32;
        if at < 32 {
            lo[s] = at;
        } else {
            hi[s] = at - 32;
            upper |= 1 << s;
        }
    }
    (lo, hi, upper)
}

impl Table {
    /// The verdicts of `states` with sixteen states per vector; `false` (nothing written) for the
    /// networks and states this kernel does not unroll (see the module doc).
    #[inline(always)]
    fn batch_avx512(
        &self,
        simd: V4,
        model: &ConstraintModel<'_>,
        states: &[f32],
        out: &mut [bool],
    ) -> bool {
        let n = model.state_dim;
        if self.inputs > 4 || !(1..=4).contains(&n) || self.out_pairs > PAIRS {
            return false;
        }
        // Per input: where its entry lies among a pass's `16·n` state entries.
        let gathers: [_; 4] = core::array::from_fn(|j| {
            let e = self.input_index.get(j).copied().unwrap_or(0).min(n - 1);
            gather_indices(n, e)
        });
        // The hidden layers' shapes and slices, once per call (not per pass); a layer of another
        // shape, or with a slope of ½ or more, leaves the batch to AVX2.
        let mut layers = [(0u8, EMPTY_FIXED); MAX_LAYERS];
        for (l, slot) in layers.iter_mut().enumerate().take(self.hidden) {
            let (pairs, channels, _, _, sigma) = self.layer(l);
            let vectors = channels / LANES;
            let Some(shape) = SHAPES.iter().position(|&s| s == (pairs, vectors)) else {
                return false;
            };
            let Some(layer) = self.layer_slices(l, pairs, vectors) else {
                return false;
            };
            if sigma >= SIGMA_LIMIT {
                return false;
            }
            *slot = (shape as u8, layer);
        }
        let layers = layers.get(..self.hidden.min(MAX_LAYERS)).unwrap_or(&[]);
        let (full, tail) = (states.len() / (WIDE * n), out.len() % WIDE);
        let head = out.len() - tail;
        let (outs, out_tail) = out.split_at_mut(head);
        // Two passes at a time, layer by layer in turn: each layer of one pass has the other's to
        // overlap with while its last channels' requantisation finishes.
        let (states_full, _) = states.split_at((full * WIDE * n).min(states.len()));
        let mut out_pairs = outs.chunks_exact_mut(2 * WIDE);
        let mut state_pairs = states_full.chunks_exact(2 * WIDE * n);
        for (o2, s2) in (&mut out_pairs).zip(&mut state_pairs) {
            let (oa, ob) = o2.split_at_mut(WIDE);
            let (sa, sb) = s2.split_at(WIDE * n);
            self.passes_avx512(simd, [sa, sb], n, (&gathers, layers), [oa, ob]);
        }
        let (o_rest, s_rest) = (out_pairs.into_remainder(), state_pairs.remainder());
        if !o_rest.is_empty() {
            self.passes_avx512(simd, [s_rest], n, (&gathers, layers), [o_rest]);
        }
        if tail > 0 {
            // The last, partial pass: its states copied after zeros' worth of padding lanes, whose
            // verdicts are dropped.
            let mut padded = [0.0f32; 4 * WIDE];
            let from = head * n;
            let rest = states.get(from..from + tail * n).unwrap_or(&[]);
            if let Some(dst) = padded.get_mut(..rest.len()) {
                dst.copy_from_slice(rest);
            }
            let mut verdicts = [false; WIDE];
            let padded = padded.get(..WIDE * n).unwrap_or(&[]);
            self.passes_avx512(simd, [padded], n, (&gathers, layers), [&mut verdicts]);
            for (o, &v) in out_tail.iter_mut().zip(&verdicts) {
                *o = v;
            }
        }
        true
    }

    /// `K` passes: the verdicts of the sixteen states of each of `chunks` (`16·n` entries each)
    /// into its `outs`, the passes' layers computed in turn.
    #[inline(always)]
    fn passes_avx512<const K: usize>(
        &self,
        simd: V4,
        chunks: [&[f32]; K],
        n: usize,
        (gathers, layers): (&[Gather; 4], &[(u8, FixedLayer<'_>)]),
        outs: [&mut [bool]; K],
    ) {
        let f = simd.avx512f;
        let zero = f._mm512_setzero_ps();
        // (Loops, not closures, around intrinsics: a closure is compiled outside the AVX-512
        // function, and each intrinsic in it becomes a call.)
        let mut nonfinite = [[0u16; 4]; K];
        let mut front = [[f._mm512_setzero_si512(); PAIRS]; K];
        let mut back = [[f._mm512_setzero_si512(); PAIRS]; K];
        for ((chunk, nf), x) in chunks.iter().zip(&mut nonfinite).zip(&mut front) {
            let (vectors, _) = chunk.as_chunks::<WIDE>();
            let mut v = [zero; 4];
            for ((vk, nk), &entries) in v.iter_mut().zip(nf.iter_mut()).zip(vectors).take(n) {
                *vk = bytemuck::cast(entries);
                // A state with a non-finite entry is infeasible; checked sixteen entries at a time.
                *nk = simd.avx512dq._mm512_fpclass_ps_mask::<0x99>(*vk);
            }
            *x = self.quantised_lanes(simd, &v, gathers);
        }
        let (mut x, mut y) = (&mut front, &mut back);
        for (shape, layer) in layers {
            // The arms in `SHAPES`' order.
            for (xk, yk) in x.iter().zip(y.iter_mut()) {
                match shape {
                    0 => fixed_layer_avx512::<1, 1>(simd, layer, xk, yk),
                    1 => fixed_layer_avx512::<1, 2>(simd, layer, xk, yk),
                    2 => fixed_layer_avx512::<2, 1>(simd, layer, xk, yk),
                    3 => fixed_layer_avx512::<2, 2>(simd, layer, xk, yk),
                    4 => fixed_layer_avx512::<4, 1>(simd, layer, xk, yk),
                    5 => fixed_layer_avx512::<4, 2>(simd, layer, xk, yk),
                    6 => fixed_layer_avx512::<8, 1>(simd, layer, xk, yk),
                    _ => fixed_layer_avx512::<8, 2>(simd, layer, xk, yk),
                }
            }
            core::mem::swap(&mut x, &mut y);
        }
        for ((xk, nf), outs) in x.iter().zip(&nonfinite).zip(outs) {
            self.verdicts_avx512(simd, xk, nf, n, outs);
        }
    }

    /// A pass's verdicts from its last hidden layer's pairs `x` and its entries' non-finite masks.
    #[inline(always)]
    fn verdicts_avx512(
        &self,
        simd: V4,
        x: &[__m512i; PAIRS],
        nonfinite: &[u16; 4],
        n: usize,
        outs: &mut [bool],
    ) {
        let f = simd.avx512f;
        let mut acc = f._mm512_set1_epi32(self.out_bias);
        for (xp, &w) in x.iter().zip(&self.out_weights).take(self.out_pairs) {
            let w = f._mm512_set1_epi32(w as i32);
            acc = f._mm512_add_epi32(acc, simd.avx512bw._mm512_madd_epi16(*xp, w));
        }
        let feasible = f._mm512_cmpge_epi32_mask(acc, f._mm512_set1_epi32(self.threshold));
        let any_nonfinite = nonfinite.iter().fold(0, |a, &m| a | m);
        // The mask as sixteen bytes 0 / 1.
        let bytes = simd
            .avx512bw
            ._mm_maskz_mov_epi8(feasible, simd.sse2._mm_set1_epi8(1));
        let bytes: [u8; WIDE] = bytemuck::cast(bytes);
        for (o, &b) in outs.iter_mut().zip(&bytes) {
            *o = b != 0;
        }
        if any_nonfinite != 0 {
            // Bit `k` of `bits`: entry `k` of the pass (`16·n ≤ 64` of them) is not finite.
            let bits = nonfinite
                .iter()
                .enumerate()
                .fold(0u64, |a, (k, &m)| a | u64::from(m) << (WIDE * k));
            let entries = (1u64 << n) - 1;
            for (s, o) in outs.iter_mut().enumerate() {
                if bits >> (s * n) & entries != 0 {
                    *o = false;
                }
            }
        }
    }

    /// The (up to four) inputs of sixteen states, quantised, as two pairs per state: each lane
    /// [`kernel::quantise_input`](crate::kernel::quantise_input), as the AVX2 batch (inputs past
    /// the model's have `(a, b) = (0, 1024.5)` and quantise to 0).
    #[inline(always)]
    fn quantised_lanes(
        &self,
        simd: V4,
        v: &[__m512; 4],
        gathers: &[Gather; 4],
    ) -> [__m512i; PAIRS] {
        let f = simd.avx512f;
        let mut q = [f._mm512_setzero_si512(); 4];
        for (qj, (&(lo, hi, upper), (&a, &b))) in q
            .iter_mut()
            .zip(gathers.iter().zip(self.input_a.iter().zip(&self.input_b)))
        {
            let low = f._mm512_permutex2var_ps(v[0], bytemuck::cast(lo), v[1]);
            let high = f._mm512_permutex2var_ps(v[2], bytemuck::cast(hi), v[3]);
            let s = f._mm512_mask_blend_ps(upper, low, high);
            let t = f._mm512_add_ps(f._mm512_mul_ps(s, f._mm512_set1_ps(a)), f._mm512_set1_ps(b));
            // Clamp, truncate, centre (`maxps` maps NaN to 0).
            let t = f._mm512_min_ps(
                f._mm512_max_ps(t, f._mm512_setzero_ps()),
                f._mm512_set1_ps(2047.0),
            );
            *qj = f._mm512_sub_epi32(f._mm512_cvttps_epi32(t), f._mm512_set1_epi32(1024));
        }
        let mask = f._mm512_set1_epi32(0xFFFF);
        let mut x = [f._mm512_setzero_si512(); PAIRS];
        for (p, xp) in x.iter_mut().enumerate().take(2) {
            *xp = f._mm512_or_si512(
                f._mm512_and_si512(q[2 * p], mask),
                f._mm512_slli_epi32::<16>(q[2 * p + 1]),
            );
        }
        x
    }
}

/// A hidden layer (of `P` input pairs and `V` vectors of eight channels, `layer`'s slices of exactly
/// those lengths) for sixteen states: `x` and `y` hold per pair one lane per state.
#[inline(always)]
fn fixed_layer_avx512<const P: usize, const V: usize>(
    simd: V4,
    layer: &FixedLayer<'_>,
    x: &[__m512i; PAIRS],
    y: &mut [__m512i; PAIRS],
) {
    let FixedLayer {
        rows,
        bias,
        mult,
        sigma,
        short,
    } = *layer;
    let f = simd.avx512f;
    let (x, _) = x.split_at(P);
    let sigma2 = f._mm512_set1_epi32(2 * sigma.min(SIGMA_LIMIT - 1));
    let (n8, nh, ns) = short.map_or((0, 0, 0), |s| s.neg);
    let neg = (
        f._mm512_set1_epi32(n8),
        f._mm512_set1_epi32(nh),
        simd.sse2._mm_cvtsi32_si128(ns),
    );
    for (v, (b, m)) in bias.iter().zip(mult).enumerate().take(V) {
        let row = rows.get(v * P..v * P + P).unwrap_or(&[]);
        // Eight channels at a time, stage by stage (their chains are independent).
        let mut acc = [f._mm512_setzero_si512(); LANES];
        for (a, &bj) in acc.iter_mut().zip(b) {
            *a = f._mm512_set1_epi32(bj);
        }
        for (w, &xp) in row.iter().zip(x) {
            for (a, &wj) in acc.iter_mut().zip(w) {
                let wj = f._mm512_set1_epi32(wj as i32);
                *a = f._mm512_add_epi32(*a, simd.avx512bw._mm512_madd_epi16(xp, wj));
            }
        }
        let mut ys = [f._mm512_setzero_si512(); LANES];
        match short.and_then(|s| Some((s.m8.get(v)?, s.half.get(v)?, s.shift.get(v)?))) {
            Some((m8, half, shift)) => {
                for (k, (yj, &a)) in ys.iter_mut().zip(&acc).enumerate() {
                    let q = (
                        f._mm512_set1_epi32(m8[k % LANES]),
                        f._mm512_set1_epi32(half[k % LANES]),
                        simd.sse2._mm_cvtsi32_si128(shift[k % LANES]),
                    );
                    *yj = requantise_short(simd, a, q, neg);
                }
            }
            None => {
                for ((yj, &a), &mj) in ys.iter_mut().zip(&acc).zip(m) {
                    *yj = requantise(simd, a, f._mm512_set1_epi32(mj), sigma2);
                }
            }
        }
        for (k, pair) in ys.as_chunks::<2>().0.iter().enumerate() {
            if let Some(yo) = y.get_mut(v * LANES / 2 + k) {
                *yo = pair_lanes(simd, pair[0], pair[1]);
            }
        }
    }
}

/// The network of [`Table`] laid out for one state in 512-bit lanes: two hidden layers of at most
/// sixteen channels (one vector each, channels past the layer's zero), at most four inputs, output
/// layer of at most eight input pairs; built by [`HostModel`](super::HostModel) when the processor
/// has AVX-512 and the network has that shape (and slopes below ½).
#[derive(Clone, Debug)]
pub(super) struct Wide {
    /// Input pairs of the first layer (1 or 2).
    pairs: usize,
    /// Per layer and input pair, the sixteen channels' weight pairs (the second layer's eight
    /// input pairs are the first layer's channel pairs).
    rows1: [[u32; WIDE]; 2],
    rows2: [[u32; WIDE]; PAIRS],
    /// Per layer the sixteen biases, multipliers, the multipliers of the odd lanes in the even ones
    /// (what `_mm512_mul_epi32` reads for them), and `2σ`.
    bias: [[i32; WIDE]; 2],
    mult: [[i32; WIDE]; 2],
    mult_odd: [[i32; WIDE]; 2],
    sigma2: [i32; 2],
    /// The output layer's eight weight pairs.
    out: [u32; PAIRS],
}

impl Wide {
    /// `t`'s network in this layout, or `None` if it has another shape.
    pub(super) fn new(t: &Table) -> Option<Self> {
        let (p1, c1, ..) = t.layer(0);
        let (p2, c2, ..) = t.layer(1);
        let slopes = (0..2).all(|l| t.layer(l).4 < SIGMA_LIMIT);
        let fits = t.hidden == 2 && t.inputs <= 4 && p1 <= 2 && p2 <= PAIRS;
        if !fits || c1 > WIDE || c2 > WIDE || t.out_pairs > PAIRS || !slopes {
            return None;
        }
        let mut w = Wide {
            pairs: p1.max(1),
            rows1: [[0; WIDE]; 2],
            rows2: [[0; WIDE]; PAIRS],
            bias: [[0; WIDE]; 2],
            mult: [[0; WIDE]; 2],
            mult_odd: [[0; WIDE]; 2],
            sigma2: [0; 2],
            out: [0; PAIRS],
        };
        for l in 0..2 {
            let (pairs, channels, c_at, w_at, sigma) = t.layer(l);
            let rows: &mut [[u32; WIDE]] = if l == 0 { &mut w.rows1 } else { &mut w.rows2 };
            for (p, row) in rows.iter_mut().enumerate().take(pairs) {
                for (c, slot) in row.iter_mut().enumerate().take(channels) {
                    *slot = super::at(&t.weights, w_at + super::slot_of(c, p, pairs));
                }
            }
            let (bias, mult, odd) = (&mut w.bias[l], &mut w.mult[l], &mut w.mult_odd[l]);
            for (c, (b, m)) in bias
                .iter_mut()
                .zip(mult.iter_mut())
                .enumerate()
                .take(channels)
            {
                (*b, *m) = (super::at(&t.bias, c_at + c), super::at(&t.mult, c_at + c));
            }
            for (o, m) in odd
                .as_chunks_mut::<2>()
                .0
                .iter_mut()
                .zip(mult.as_chunks::<2>().0)
            {
                o[0] = m[1];
            }
            w.sigma2[l] = 2 * sigma;
        }
        for (o, &tw) in w.out.iter_mut().zip(&t.out_weights) {
            *o = tw;
        }
        Some(w)
    }
}

/// The products of input pair `p` (lane `p` of `y`, broadcast) with its sixteen channels' weights.
#[inline(always)]
fn pair_product(simd: V4, y: __m512i, row: &[u32; WIDE], p: i32) -> __m512i {
    let f = simd.avx512f;
    let yp = f._mm512_permutexvar_epi32(f._mm512_set1_epi32(p), y);
    simd.avx512bw._mm512_madd_epi16(yp, bytemuck::cast(*row))
}

/// One state's output accumulator through [`Wide`], as the function [`V4::vectorize`] compiles.
pub(super) struct OneState<'t> {
    /// The processor's AVX-512.
    pub simd: V4,
    /// The network in one-state lanes.
    pub wide: &'t Wide,
    /// Its table (the input quantisation and the output bias).
    pub table: &'t Table,
    /// The state, validated.
    pub state: &'t [f32],
}

impl pulp::NullaryFnOnce for OneState<'_> {
    type Output = i32;

    #[inline(always)]
    fn call(self) -> i32 {
        if self.wide.pairs == 1 {
            self.net::<1>()
        } else {
            self.net::<2>()
        }
    }
}

impl OneState<'_> {
    /// The accumulator for a first layer of `P` input pairs: each layer's sixteen channels in one
    /// vector, its requantised activations narrowed to the next layer's eight pairs in order.
    #[inline(always)]
    fn net<const P: usize>(&self) -> i32 {
        let OneState {
            simd,
            wide: w,
            table,
            state,
        } = *self;
        let f = simd.avx512f;
        let pairs = table.quantised_inputs(*simd, state);
        let mut acc: __m512i = bytemuck::cast(w.bias[0]);
        for (row, &xp) in w.rows1.iter().zip(&pairs).take(P) {
            let m = simd
                .avx512bw
                ._mm512_madd_epi16(f._mm512_set1_epi32(xp as i32), bytemuck::cast(*row));
            acc = f._mm512_add_epi32(acc, m);
        }
        let y = f._mm512_castsi256_si512(self.layer_output(0, acc));
        // The second layer: pair `p` broadcast from lane `p`, the eight products summed as a tree
        // (written out: a loop over an array of vectors is kept in memory).
        let r = &w.rows2;
        let (m0, m1) = (
            pair_product(simd, y, &r[0], 0),
            pair_product(simd, y, &r[1], 1),
        );
        let (m2, m3) = (
            pair_product(simd, y, &r[2], 2),
            pair_product(simd, y, &r[3], 3),
        );
        let (m4, m5) = (
            pair_product(simd, y, &r[4], 4),
            pair_product(simd, y, &r[5], 5),
        );
        let (m6, m7) = (
            pair_product(simd, y, &r[6], 6),
            pair_product(simd, y, &r[7], 7),
        );
        // The bias joins a product at the first level of the tree (three additions deep).
        let m7 = f._mm512_add_epi32(m7, bytemuck::cast(w.bias[1]));
        let (s01, s23) = (f._mm512_add_epi32(m0, m1), f._mm512_add_epi32(m2, m3));
        let (s45, s67) = (f._mm512_add_epi32(m4, m5), f._mm512_add_epi32(m6, m7));
        let acc = f._mm512_add_epi32(f._mm512_add_epi32(s01, s23), f._mm512_add_epi32(s45, s67));
        let y = self.layer_output(1, acc);
        let out = simd.avx2._mm256_madd_epi16(y, bytemuck::cast(w.out));
        table
            .out_bias
            .wrapping_add(super::avx2::lane_sum(*simd, out))
    }

    /// Layer `l`'s sixteen accumulators requantised and clamped, as eight i16 pairs in order.
    #[inline(always)]
    fn layer_output(&self, l: usize, acc: __m512i) -> core::arch::x86_64::__m256i {
        let (simd, w) = (self.simd, self.wide);
        let f = simd.avx512f;
        let m: __m512i = bytemuck::cast(w.mult[l]);
        let m_odd: __m512i = bytemuck::cast(w.mult_odd[l]);
        let (even, odd) = rounded_products(
            simd,
            f._mm512_mul_epi32(acc, m),
            f._mm512_mul_epi32(f._mm512_srli_epi64::<32>(acc), m_odd),
        );
        let t = high_words(simd, (even, odd));
        // The LeakyReLU side multiplies `t`'s even and odd lanes, i.e. the high words of `even` and
        // `odd` shifted down, so that it does not wait for the shuffle (a shorter chain: this call
        // is latency-bound).
        let sigma2 = f._mm512_set1_epi32(w.sigma2[l]);
        let negative = high_words(
            simd,
            rounded_products(
                simd,
                f._mm512_mul_epi32(f._mm512_srli_epi64::<32>(even), sigma2),
                f._mm512_mul_epi32(f._mm512_srli_epi64::<32>(odd), sigma2),
            ),
        );
        let t = f._mm512_max_epi32(t, f._mm512_set1_epi32(ACT_MIN));
        let y = f._mm512_min_epi32(
            f._mm512_max_epi32(t, negative),
            f._mm512_set1_epi32(ACT_MAX),
        );
        f._mm512_cvtepi32_epi16(y)
    }
}
