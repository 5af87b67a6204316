//! [`HostModel`](super::HostModel)'s kernels for x86-64 processors with AVX2, chosen at run time
//! (`pulp::x86::V3`: the CPU is asked once, when the `HostModel` is built, or per batch call of a
//! bare `ConstraintModel`; the safe intrinsics need no `unsafe` here): one state (int8 and f32; the
//! point robots' two-hidden-layer networks with their activations in registers) and batches with
//! eight states per vector (int8 and f32; with AVX-512, `host_avx512.rs` takes the int8 batch and the
//! int8 one-state call of the point robots' shape). Same table, same integer arithmetic as the portable lanes
//! in `host.rs`, 256-bit lanes instead of two 128-bit halves: the int8 verdicts are the model's bit
//! for bit (the requantisation is `kernel::requantise` written for eight lanes), and the f32 lanes
//! perform each channel's IEEE operations in `dot_in_order`'s order (no fused multiply-add);
//! `core/tests/batch.rs` and `host.rs`'s unit test compare every path with the model, logits bit for
//! bit.

use core::arch::x86_64::{__m256, __m256i};

use pulp::x86::V3;

use super::super::eval::normalised_entry;
use super::{ConstraintModel, F32Table, FixedLayer, Table, LANES, MAX_PAIRS};
use crate::format::{f32_at, MAX_WIDTH};
use crate::format::{ACT_MAX, ACT_MIN, MAX_LAYERS};

/// One state's computation on the decoded table `T` ([`Table`]: the int8 accumulator, [`F32Table`]:
/// the f32 logit) as the function [`V3::vectorize`] compiles for AVX2 (a struct, not a closure: its
/// `call` is inlined there, so every intrinsic below is one instruction).
pub(super) struct OneState<'t, 'm, T> {
    /// The processor's AVX2.
    pub simd: V3,
    /// The decoded network.
    pub table: &'t T,
    /// The model (its input quantisation or normalisation).
    pub model: &'t ConstraintModel<'m>,
    /// The state, validated.
    pub state: &'t [f32],
}

impl pulp::NullaryFnOnce for OneState<'_, '_, Table> {
    type Output = i32;

    #[inline(always)]
    fn call(self) -> i32 {
        self.table
            .accumulator_avx2(self.simd, self.model, self.state)
    }
}

impl pulp::NullaryFnOnce for OneState<'_, '_, F32Table> {
    type Output = Option<f32>;

    #[inline(always)]
    fn call(self) -> Option<f32> {
        self.table.logit_avx2(self.simd, self.model, self.state)
    }
}

/// `⌊(a·m + 2^31) / 2^32⌋` per 32-bit lane (the high words of the signed 64-bit products, rounded
/// half up): [`kernel::mul_hi_round`](crate::kernel::mul_hi_round) for eight lanes. `_mm256_mul_epi32`
/// multiplies the even lanes; the odd ones are shifted down first.
#[inline(always)]
fn mul_hi_round(simd: V3, a: __m256i, m: __m256i) -> __m256i {
    let half = simd.avx._mm256_set1_epi64x(1 << 31);
    let even = simd
        .avx2
        ._mm256_add_epi64(simd.avx2._mm256_mul_epi32(a, m), half);
    let odd = simd.avx2._mm256_add_epi64(
        simd.avx2._mm256_mul_epi32(
            simd.avx2._mm256_srli_epi64::<32>(a),
            simd.avx2._mm256_srli_epi64::<32>(m),
        ),
        half,
    );
    simd.avx2
        ._mm256_blend_epi32::<0b1010_1010>(simd.avx2._mm256_srli_epi64::<32>(even), odd)
}

/// [`kernel::requantise`](crate::kernel::requantise) of eight accumulators with their multipliers,
/// before the clamp (which [`pack_pairs`] applies in i16 lanes).
#[inline(always)]
fn requantise(simd: V3, acc: __m256i, m: __m256i, sigma: i32) -> __m256i {
    let t = mul_hi_round(simd, acc, m);
    let negative = mul_hi_round(
        simd,
        simd.avx2._mm256_slli_epi32::<1>(t),
        simd.avx._mm256_set1_epi32(sigma),
    );
    let below = simd
        .avx2
        ._mm256_cmpgt_epi32(simd.avx._mm256_setzero_si256(), acc);
    simd.avx2._mm256_blendv_epi8(t, negative, below)
}

/// [`pack_vector`] as eight u32 pairs.
#[inline(always)]
fn pack_pairs(simd: V3, lo: __m256i, hi: __m256i) -> [u32; LANES] {
    bytemuck::cast(pack_vector(simd, lo, hi))
}

/// The lane in which [`pack_unordered`] leaves pair `p` of sixteen channels (`packs` interleaves its
/// operands' 128-bit halves; the map is its own inverse).
pub(super) const PACKED: [usize; LANES] = [0, 1, 4, 5, 2, 3, 6, 7];

/// [`pack_vector`] without its lane permutation: pair `p` in lane [`PACKED`]`[p]`.
#[inline(always)]
fn pack_unordered(simd: V3, lo: __m256i, hi: __m256i) -> __m256i {
    let packed = simd.avx2._mm256_packs_epi32(lo, hi);
    simd.avx2._mm256_min_epi16(
        simd.avx2
            ._mm256_max_epi16(packed, simd.avx._mm256_set1_epi16(ACT_MIN as i16)),
        simd.avx._mm256_set1_epi16(ACT_MAX as i16),
    )
}

/// Sixteen requantised channels (`lo`: channels 0–7, `hi`: 8–15) as the eight next-layer input pairs
/// `[y(2p), y(2p+1)]` in order (one per 32-bit lane), clamped to `ACT_MIN ..= ACT_MAX` (saturating to
/// i16 first changes nothing: the clamp is monotone).
#[inline(always)]
fn pack_vector(simd: V3, lo: __m256i, hi: __m256i) -> __m256i {
    // 64-bit chunks: lo 0–3, hi 0–3, lo 4–7, hi 4–7; reordered to lo 0–7, hi 0–7.
    let packed = simd.avx2._mm256_packs_epi32(lo, hi);
    let ordered = simd.avx2._mm256_permute4x64_epi64::<0b11_01_10_00>(packed);
    simd.avx2._mm256_min_epi16(
        simd.avx2
            ._mm256_max_epi16(ordered, simd.avx._mm256_set1_epi16(ACT_MIN as i16)),
        simd.avx._mm256_set1_epi16(ACT_MAX as i16),
    )
}

/// Eight consecutive i32 of `v` from `i` as a vector (zeros past the end).
#[inline(always)]
fn eight(v: &[i32], i: usize) -> __m256i {
    bytemuck::cast(super::eight(v, i))
}

/// The sum of the eight i32 lanes (wrapping, like every accumulator here).
#[inline(always)]
pub(super) fn lane_sum(simd: V3, v: __m256i) -> i32 {
    let s = simd.sse2._mm_add_epi32(
        simd.avx._mm256_castsi256_si128(v),
        simd.avx2._mm256_extracti128_si256::<1>(v),
    );
    let s = simd
        .sse2
        ._mm_add_epi32(s, simd.sse2._mm_shuffle_epi32::<0b01_00_11_10>(s));
    let s = simd
        .sse2
        ._mm_add_epi32(s, simd.sse2._mm_shuffle_epi32::<0b10_11_00_01>(s));
    simd.sse2._mm_cvtsi128_si32(s)
}

impl Table {
    /// The accumulator of the eight channels of vector `v` of layer `l` (at `w_at`, `c_at`, with
    /// `pairs` input pairs) over the inputs `x`: one 16-bit multiply-add per input pair.
    #[inline(always)]
    fn vector_acc(
        &self,
        simd: V3,
        (pairs, c_at, w_at): (usize, usize, usize),
        v: usize,
        x: &[u32; MAX_PAIRS],
    ) -> __m256i {
        let mut acc = eight(&self.bias, c_at + LANES * v);
        for (w, &xp) in self.vector_row(w_at, LANES * v, pairs).iter().zip(x) {
            let w: __m256i = bytemuck::cast(*w);
            let xp = simd.avx._mm256_set1_epi32(xp as i32);
            acc = simd
                .avx2
                ._mm256_add_epi32(acc, simd.avx2._mm256_madd_epi16(w, xp));
        }
        acc
    }

    /// Vector `v` of layer `l` requantised (before the clamp).
    #[inline(always)]
    fn requantised(
        &self,
        simd: V3,
        place: (usize, usize, usize),
        v: usize,
        x: &[u32; MAX_PAIRS],
        sigma: i32,
    ) -> __m256i {
        let acc = self.vector_acc(simd, place, v, x);
        requantise(simd, acc, eight(&self.mult, place.1 + LANES * v), sigma)
    }

    /// The (up to four) inputs of `state`, quantised four at a time, as two pairs: each lane
    /// [`kernel::quantise_input`](crate::kernel::quantise_input), `trunc(clamp(s·a + b, 0, 2047)) −
    /// 1024` (clamping before the truncation gives the same integer, NaN ↦ 0 included); inputs past
    /// the model's read 0 and have `(a, b) = (0, 1024.5)`, so they quantise to 0.
    #[inline(always)]
    pub(super) fn quantised_inputs(&self, simd: V3, state: &[f32]) -> [u32; 2] {
        let mut s = [0.0f32; 4];
        for (sj, &idx) in s.iter_mut().zip(&self.input_index).take(self.inputs) {
            *sj = state.get(idx).copied().unwrap_or(0.0);
        }
        let t = simd.sse._mm_add_ps(
            simd.sse
                ._mm_mul_ps(bytemuck::cast(s), bytemuck::cast(self.input_a)),
            bytemuck::cast(self.input_b),
        );
        // `maxps` returns its second operand when the first is NaN.
        let t = simd.sse._mm_min_ps(
            simd.sse._mm_max_ps(t, simd.sse._mm_setzero_ps()),
            simd.sse._mm_set1_ps(2047.0),
        );
        let q = simd.sse2._mm_sub_epi32(
            simd.sse2._mm_cvttps_epi32(t),
            simd.sse2._mm_set1_epi32(1024),
        );
        let packed: [u32; 4] = bytemuck::cast(simd.sse2._mm_packs_epi32(q, q));
        [packed[0], packed[1]]
    }

    /// Hidden layer `l` for `P` input pairs broadcast in `bx`, its `V ≤ 2` vectors of eight
    /// channels requantised (the second zero when `V = 1`), loops unrolled, everything in registers.
    #[inline(always)]
    fn register_layer<const P: usize, const V: usize>(
        &self,
        simd: V3,
        l: usize,
        bx: &[__m256i; P],
    ) -> [__m256i; 2] {
        let zero = simd.avx._mm256_setzero_si256();
        let mut r = [zero; 2];
        let Some(FixedLayer {
            rows,
            bias,
            mult,
            sigma,
            ..
        }) = self.fixed_layer::<P, V>(l)
        else {
            return r;
        };
        for (v, (slot, (b, m))) in r.iter_mut().zip(bias.iter().zip(mult)).enumerate() {
            let mut acc: __m256i = bytemuck::cast(*b);
            for (w, &xp) in rows.iter().skip(v * P).zip(bx) {
                let w: __m256i = bytemuck::cast(*w);
                acc = simd
                    .avx2
                    ._mm256_add_epi32(acc, simd.avx2._mm256_madd_epi16(w, xp));
            }
            *slot = requantise(simd, acc, bytemuck::cast(*m), sigma);
        }
        r
    }

    /// The accumulator of a network of two hidden layers (`P1` input pairs, `V1` and `V2` vectors
    /// of eight channels, `V1, V2 ≤ 2`), its activations never leaving the registers: each layer's
    /// ≤ 16 channels are one vector of eight pairs, broadcast pair by pair with `vpermd`.
    #[inline(always)]
    fn register_net<const P1: usize, const V1: usize, const P2: usize, const V2: usize>(
        &self,
        simd: V3,
        state: &[f32],
    ) -> i32 {
        let zero = simd.avx._mm256_setzero_si256();
        let mut bx = [zero; P1];
        // P1 ≤ 2: at most four inputs.
        let pairs = self.quantised_inputs(simd, state);
        for (b, &xp) in bx.iter_mut().zip(&pairs) {
            *b = simd.avx._mm256_set1_epi32(xp as i32);
        }
        let [lo, hi] = self.register_layer::<P1, V1>(simd, 0, &bx);
        // The pairs as `packs` leaves them (no lane permutation on the chain): pair `p` in lane
        // `PACKED[p]`, which is where it is broadcast from.
        let y = pack_unordered(simd, lo, hi);
        let mut by = [zero; P2];
        for (b, &lane) in by.iter_mut().zip(&PACKED) {
            *b = simd
                .avx2
                ._mm256_permutevar8x32_epi32(y, simd.avx._mm256_set1_epi32(lane as i32));
        }
        let [lo, hi] = self.register_layer::<P2, V2>(simd, 1, &by);
        // The output weights are stored in the same lane order (`out_packed`).
        let y = pack_unordered(simd, lo, hi);
        let acc = simd
            .avx2
            ._mm256_madd_epi16(y, bytemuck::cast(self.out_packed));
        self.out_bias.wrapping_add(lane_sum(simd, acc))
    }

    /// [`Table::accumulator`] with AVX2 lanes: eight channels per vector, two vectors per pass
    /// (the shapes of up to 16 inputs and 16 channels with their loops unrolled).
    #[inline(always)]
    pub(super) fn accumulator_avx2(
        &self,
        simd: V3,
        model: &ConstraintModel<'_>,
        state: &[f32],
    ) -> i32 {
        // Two hidden layers of ≤ 16 channels fed by ≤ 4 inputs (the point robots' networks): in
        // registers. The second layer's input pairs are the first layer's channel pairs.
        if self.hidden == 2 && self.out_pairs <= LANES {
            let (p1, c1, ..) = self.layer(0);
            let (p2, c2, ..) = self.layer(1);
            match (p1, c1 / LANES, p2, c2 / LANES) {
                (1, 1, 4, 1) => return self.register_net::<1, 1, 4, 1>(simd, state),
                (1, 1, 4, 2) => return self.register_net::<1, 1, 4, 2>(simd, state),
                (1, 2, 8, 1) => return self.register_net::<1, 2, 8, 1>(simd, state),
                (1, 2, 8, 2) => return self.register_net::<1, 2, 8, 2>(simd, state),
                (2, 1, 4, 1) => return self.register_net::<2, 1, 4, 1>(simd, state),
                (2, 1, 4, 2) => return self.register_net::<2, 1, 4, 2>(simd, state),
                (2, 2, 8, 1) => return self.register_net::<2, 2, 8, 1>(simd, state),
                (2, 2, 8, 2) => return self.register_net::<2, 2, 8, 2>(simd, state),
                _ => {}
            }
        }
        let mut x = model.input_pairs(state);
        for l in 0..self.hidden.min(MAX_LAYERS) {
            let (pairs, channels, c_at, w_at, sigma) = self.layer(l);
            let vectors = channels / LANES;
            let mut y = [0u32; MAX_PAIRS];
            for (k, yk) in y.as_chunks_mut::<LANES>().0.iter_mut().enumerate() {
                let v = 2 * k;
                if v >= vectors {
                    break;
                }
                let place = (pairs, c_at, w_at);
                let lo = self.requantised(simd, place, v, &x, sigma);
                let hi = if v + 1 < vectors {
                    self.requantised(simd, place, v + 1, &x, sigma)
                } else {
                    simd.avx._mm256_setzero_si256()
                };
                *yk = pack_pairs(simd, lo, hi);
            }
            x = y;
        }
        // The output layer: the pairs eight at a time, one multiply-add each (pairs past
        // `out_pairs` have weight 0).
        let mut acc = simd.avx._mm256_setzero_si256();
        let (xs, _) = x.as_chunks::<LANES>();
        let (ws, _) = self.out_weights.as_chunks::<LANES>();
        let n = self.out_pairs.min(MAX_PAIRS).div_ceil(LANES);
        for (xv, wv) in xs.iter().zip(ws).take(n) {
            let (xv, wv): (__m256i, __m256i) = (bytemuck::cast(*xv), bytemuck::cast(*wv));
            acc = simd
                .avx2
                ._mm256_add_epi32(acc, simd.avx2._mm256_madd_epi16(xv, wv));
        }
        self.out_bias.wrapping_add(lane_sum(simd, acc))
    }
}

/// `Σ p_i` in [`dot_in_order`](super::super::eval::dot_in_order)'s order, lane by lane: eight partial
/// sums over the blocks of eight, combined as there, then the rest one by one.
#[inline(always)]
fn sum_in_order<const N: usize>(simd: V3, p: &[__m256; N]) -> __m256 {
    let zero = simd.avx._mm256_setzero_ps();
    let mut s = [zero; 8];
    let blocks = N / 8;
    for chunk in p.chunks_exact(8).take(blocks) {
        for (sk, &pk) in s.iter_mut().zip(chunk) {
            *sk = simd.avx._mm256_add_ps(*sk, pk);
        }
    }
    let [s0, s1, s2, s3, s4, s5, s6, s7] = s;
    let mut sum = zero;
    sum = simd.avx._mm256_add_ps(sum, simd.avx._mm256_add_ps(s0, s4));
    sum = simd.avx._mm256_add_ps(sum, simd.avx._mm256_add_ps(s1, s5));
    sum = simd.avx._mm256_add_ps(sum, simd.avx._mm256_add_ps(s2, s6));
    sum = simd.avx._mm256_add_ps(sum, simd.avx._mm256_add_ps(s3, s7));
    for &pk in p.iter().skip(8 * blocks) {
        sum = simd.avx._mm256_add_ps(sum, pk);
    }
    sum
}

impl F32Table {
    /// Layer `l` (`N` inputs broadcast in `bx`, `V ≤ 2` vectors of eight channels): each lane the
    /// products `w·x`, summed in order, plus the bias, then the activation (`z ≥ 0 ? z : z·slope`);
    /// the second vector zero when `V = 1`.
    #[inline(always)]
    fn register_layer<const N: usize, const V: usize>(
        &self,
        simd: V3,
        l: usize,
        bx: &[__m256; N],
    ) -> [__m256; 2] {
        let zero = simd.avx._mm256_setzero_ps();
        let mut out = [zero; 2];
        let (w_at, b_at, slope) = (
            super::at(&self.weight_at, l),
            super::at(&self.bias_at, l),
            super::at(&self.slope, l),
        );
        let (Some(rows), Some(bias)) = (
            self.weights.get(w_at..w_at + V * N * LANES),
            self.bias.get(b_at..b_at + V * LANES),
        ) else {
            return out;
        };
        let (rows, _) = rows.as_chunks::<LANES>();
        let (bias, _) = bias.as_chunks::<LANES>();
        for (v, (o, b)) in out.iter_mut().zip(bias).enumerate() {
            let mut p = [zero; N];
            for ((pi, w), &xi) in p.iter_mut().zip(rows.iter().skip(v * N)).zip(bx) {
                *pi = simd.avx._mm256_mul_ps(bytemuck::cast(*w), xi);
            }
            let z = simd
                .avx
                ._mm256_add_ps(sum_in_order(simd, &p), bytemuck::cast(*b));
            let negative = simd.avx._mm256_mul_ps(z, simd.avx._mm256_set1_ps(slope));
            // `z ≥ 0` (ordered: NaN takes the negative side, as `simd_ge` does).
            let ge = simd.avx._mm256_cmp_ps::<13>(z, zero);
            *o = simd.avx._mm256_blendv_ps(negative, z, ge);
        }
        out
    }

    /// The logit of a network of two hidden layers of 16 channels (`N0 ≤ 4` inputs, `N1 = N2 = 16`)
    /// and one output, in registers.
    #[inline(always)]
    fn register_net<const N0: usize, const N1: usize, const N2: usize>(
        &self,
        simd: V3,
        model: &ConstraintModel<'_>,
        state: &[f32],
    ) -> f32 {
        let zero = simd.avx._mm256_setzero_ps();
        let mut bx = [zero; N0];
        let (norm, _) = model.normalisation.as_chunks::<8>();
        for ((b, &idx), ms) in bx.iter_mut().zip(model.inputs).zip(norm) {
            *b = simd.avx._mm256_set1_ps(normalised_entry(state, idx, ms));
        }
        let [lo, hi] = self.register_layer::<N0, 2>(simd, 0, &bx);
        let mut by = [zero; N1];
        for (k, b) in by.iter_mut().enumerate() {
            let v = if k < LANES { lo } else { hi };
            let idx = simd.avx._mm256_set1_epi32((k % LANES) as i32);
            *b = simd.avx2._mm256_permutevar8x32_ps(v, idx);
        }
        let [lo, hi] = self.register_layer::<N1, 2>(simd, 1, &by);
        // The output channel: lane `k` of `S` is the partial sum `s_k`, then
        // `((((0 + (s₀ + s₄)) + (s₁ + s₅)) + (s₂ + s₆)) + (s₃ + s₇))` and the bias.
        let w_at = super::at(&self.weight_at, 2);
        let w = |k: usize| super::at(&self.weights, w_at + k * LANES);
        let w0: [f32; LANES] = core::array::from_fn(w);
        let w1: [f32; LANES] = core::array::from_fn(|k| w(k + LANES));
        let mut s = simd
            .avx
            ._mm256_add_ps(zero, simd.avx._mm256_mul_ps(bytemuck::cast(w0), lo));
        if N2 > LANES {
            s = simd
                .avx
                ._mm256_add_ps(s, simd.avx._mm256_mul_ps(bytemuck::cast(w1), hi));
        }
        let h = simd.sse._mm_add_ps(
            simd.avx._mm256_castps256_ps128(s),
            simd.avx._mm256_extractf128_ps::<1>(s),
        );
        let h: [f32; 4] = bytemuck::cast(h);
        let sum = (((0.0 + h[0]) + h[1]) + h[2]) + h[3];
        let z = sum + super::at(&self.bias, super::at(&self.bias_at, 2));
        if z >= 0.0 {
            z
        } else {
            z * super::at(&self.slope, 2)
        }
    }

    /// [`F32Table::logit`] with AVX2 lanes for the networks [`F32Table::register_net`] takes; `None`
    /// for other shapes.
    #[inline(always)]
    pub(super) fn logit_avx2(
        &self,
        simd: V3,
        model: &ConstraintModel<'_>,
        state: &[f32],
    ) -> Option<f32> {
        if self.layers != 3 || super::at(&self.out_pad, 2) != LANES {
            return None;
        }
        let dims = (
            super::at(&self.in_dim, 0),
            super::at(&self.in_dim, 1),
            super::at(&self.in_dim, 2),
            super::at(&self.out_pad, 0),
            super::at(&self.out_pad, 1),
        );
        Some(match dims {
            (1, 16, 16, 16, 16) => self.register_net::<1, 16, 16>(simd, model, state),
            (2, 16, 16, 16, 16) => self.register_net::<2, 16, 16>(simd, model, state),
            (3, 16, 16, 16, 16) => self.register_net::<3, 16, 16>(simd, model, state),
            (4, 16, 16, 16, 16) => self.register_net::<4, 16, 16>(simd, model, state),
            _ => return None,
        })
    }
}

/// A batch as the function [`V3::vectorize`] compiles for AVX2 ([`Table::batch_avx2`] for int8).
pub(super) struct Batch<'t, 'm, T> {
    /// The processor's AVX2.
    pub simd: V3,
    /// The decoded network ([`Table`]), or [`F32InPlace`] for the f32 batch.
    pub table: &'t T,
    /// The model (its state length, input maps and f32 weights).
    pub model: &'t ConstraintModel<'m>,
    /// The states, row-major, `out.len()` of them (lengths checked).
    pub states: &'t [f32],
    /// One verdict per state.
    pub out: &'t mut [bool],
}

/// The f32 batch's "table": it reads the model's weights where they lie.
pub(super) struct F32InPlace;

impl pulp::NullaryFnOnce for Batch<'_, '_, Table> {
    type Output = ();

    #[inline(always)]
    fn call(self) {
        self.table
            .batch_avx2(self.simd, self.model, self.states, self.out)
    }
}

/// `y` clamped to `ACT_MIN ..= ACT_MAX` lane by lane.
#[inline(always)]
fn clamp_lanes(simd: V3, y: __m256i) -> __m256i {
    simd.avx2._mm256_min_epi32(
        simd.avx2
            ._mm256_max_epi32(y, simd.avx._mm256_set1_epi32(ACT_MIN)),
        simd.avx._mm256_set1_epi32(ACT_MAX),
    )
}

/// Two requantised channels of eight states, clamped, as the states' input pairs `[y₀, y₁]` of the
/// next layer (one pair per 32-bit lane).
#[inline(always)]
fn pair_lanes(simd: V3, y0: __m256i, y1: __m256i) -> __m256i {
    let (y0, y1) = (clamp_lanes(simd, y0), clamp_lanes(simd, y1));
    simd.avx2._mm256_or_si256(
        simd.avx2
            ._mm256_and_si256(y0, simd.avx._mm256_set1_epi32(0xFFFF)),
        simd.avx2._mm256_slli_epi32::<16>(y1),
    )
}

/// The accumulators of two channels (entries `j0`, `j1` of each row of eight weight pairs) of eight
/// states, from their biases and the states' input pairs `x`: one 16-bit multiply-add per pair.
#[inline(always)]
fn pair_macs(
    simd: V3,
    (b0, b1): (i32, i32),
    row: &[[u32; LANES]],
    x: &[__m256i],
    (j0, j1): (usize, usize),
) -> (__m256i, __m256i) {
    let (mut a0, mut a1) = (
        simd.avx._mm256_set1_epi32(b0),
        simd.avx._mm256_set1_epi32(b1),
    );
    for (w, &xp) in row.iter().zip(x) {
        let at = |j: usize| w.get(j).copied().unwrap_or(0) as i32;
        let (w0, w1) = (
            simd.avx._mm256_set1_epi32(at(j0)),
            simd.avx._mm256_set1_epi32(at(j1)),
        );
        a0 = simd
            .avx2
            ._mm256_add_epi32(a0, simd.avx2._mm256_madd_epi16(xp, w0));
        a1 = simd
            .avx2
            ._mm256_add_epi32(a1, simd.avx2._mm256_madd_epi16(xp, w1));
    }
    (a0, a1)
}

impl Table {
    /// The verdicts of `states` with the *states* in the eight lanes ([`ConstraintModel`]'s
    /// `lanes_batch` with 256-bit lanes; networks of at most four inputs, else that one runs).
    #[inline(always)]
    pub(super) fn batch_avx2(
        &self,
        simd: V3,
        model: &ConstraintModel<'_>,
        states: &[f32],
        out: &mut [bool],
    ) {
        if self.inputs > 4 {
            return model.lanes_batch(self, states, out);
        }
        let n = model.state_dim.max(1);
        let zero = simd.avx._mm256_setzero_si256();
        let (mut front, mut back) = ([zero; MAX_PAIRS], [zero; MAX_PAIRS]);
        for (outs, chunk) in out.chunks_mut(LANES).zip(states.chunks(LANES * n)) {
            // The inputs, quantised, as pairs: lane `s` of `x[p]` holds inputs `2p, 2p+1` of state `s`.
            let mut q = [zero; 4];
            let maps = self
                .input_index
                .iter()
                .zip(self.input_a.iter().zip(&self.input_b));
            for (qj, (&idx, (&a, &b))) in q.iter_mut().zip(maps).take(self.inputs) {
                let mut s = [0.0f32; LANES];
                for (sv, state) in s.iter_mut().zip(chunk.chunks_exact(n)) {
                    *sv = state.get(idx).copied().unwrap_or(0.0);
                }
                let t = simd.avx._mm256_add_ps(
                    simd.avx
                        ._mm256_mul_ps(bytemuck::cast(s), simd.avx._mm256_set1_ps(a)),
                    simd.avx._mm256_set1_ps(b),
                );
                // As `quantised_inputs`: clamp, truncate, centre (`maxps` maps NaN to 0).
                let t = simd.avx._mm256_min_ps(
                    simd.avx._mm256_max_ps(t, simd.avx._mm256_setzero_ps()),
                    simd.avx._mm256_set1_ps(2047.0),
                );
                *qj = simd.avx2._mm256_sub_epi32(
                    simd.avx._mm256_cvttps_epi32(t),
                    simd.avx._mm256_set1_epi32(1024),
                );
            }
            let (mut x, mut y) = (&mut front, &mut back);
            let mask = simd.avx._mm256_set1_epi32(0xFFFF);
            for (p, xp) in x.iter_mut().enumerate().take(2) {
                let (lo, hi) = (q[2 * p], q[2 * p + 1]);
                *xp = simd.avx2._mm256_or_si256(
                    simd.avx2._mm256_and_si256(lo, mask),
                    simd.avx2._mm256_slli_epi32::<16>(hi),
                );
            }
            for l in 0..self.hidden.min(MAX_LAYERS) {
                let (pairs, channels, ..) = self.layer(l);
                let unrolled = match (pairs, channels / LANES) {
                    (1, 1) => self.fixed_lanes_layer::<1, 1>(simd, l, x, y),
                    (1, 2) => self.fixed_lanes_layer::<1, 2>(simd, l, x, y),
                    (2, 1) => self.fixed_lanes_layer::<2, 1>(simd, l, x, y),
                    (2, 2) => self.fixed_lanes_layer::<2, 2>(simd, l, x, y),
                    (4, 1) => self.fixed_lanes_layer::<4, 1>(simd, l, x, y),
                    (4, 2) => self.fixed_lanes_layer::<4, 2>(simd, l, x, y),
                    (8, 1) => self.fixed_lanes_layer::<8, 1>(simd, l, x, y),
                    (8, 2) => self.fixed_lanes_layer::<8, 2>(simd, l, x, y),
                    _ => false,
                };
                if !unrolled {
                    self.lanes_layer_avx2(simd, l, x, y);
                }
                core::mem::swap(&mut x, &mut y);
            }
            let mut acc = simd.avx._mm256_set1_epi32(self.out_bias);
            for (xp, &w) in x.iter().zip(&self.out_weights).take(self.out_pairs) {
                let w = simd.avx._mm256_set1_epi32(w as i32);
                acc = simd
                    .avx2
                    ._mm256_add_epi32(acc, simd.avx2._mm256_madd_epi16(*xp, w));
            }
            // Feasible where not `threshold > acc`.
            let below = simd
                .avx2
                ._mm256_cmpgt_epi32(simd.avx._mm256_set1_epi32(self.threshold), acc);
            let below: [i32; LANES] = bytemuck::cast(below);
            for ((o, &b), state) in outs.iter_mut().zip(&below).zip(chunk.chunks_exact(n)) {
                *o = b == 0 && state.iter().all(|&v| crate::kernel::finite(v));
            }
        }
    }

    /// [`Table::lanes_layer_avx2`] for a layer of `P` input pairs and `V` vectors of eight channels,
    /// its loops unrolled without index checks; `false` (nothing written) if the table is shorter.
    #[inline(always)]
    fn fixed_lanes_layer<const P: usize, const V: usize>(
        &self,
        simd: V3,
        l: usize,
        x: &[__m256i; MAX_PAIRS],
        y: &mut [__m256i; MAX_PAIRS],
    ) -> bool {
        let Some(FixedLayer {
            rows,
            bias,
            mult,
            sigma,
            ..
        }) = self.fixed_layer::<P, V>(l)
        else {
            return false;
        };
        let Some((x, _)) = x.split_first_chunk::<P>() else {
            return false;
        };
        for (v, (b, m)) in bias.iter().zip(mult).enumerate().take(V) {
            let row = rows.get(v * P..v * P + P).unwrap_or(&[]);
            for k in 0..LANES / 2 {
                let (j0, j1) = (2 * k, 2 * k + 1);
                let (a0, a1) = pair_macs(simd, (b[j0], b[j1]), row, x, (j0, j1));
                let y0 = requantise(simd, a0, simd.avx._mm256_set1_epi32(m[j0]), sigma);
                let y1 = requantise(simd, a1, simd.avx._mm256_set1_epi32(m[j1]), sigma);
                if let Some(yo) = y.get_mut(v * LANES / 2 + k) {
                    *yo = pair_lanes(simd, y0, y1);
                }
            }
        }
        true
    }

    /// Hidden layer `l` for eight states: `x` and `y` hold per pair one lane per state (the
    /// portable `lanes_layer` in 256-bit lanes).
    #[inline(always)]
    fn lanes_layer_avx2(
        &self,
        simd: V3,
        l: usize,
        x: &[__m256i; MAX_PAIRS],
        y: &mut [__m256i; MAX_PAIRS],
    ) {
        let (pairs, channels, c_at, w_at, sigma) = self.layer(l);
        let x = x.split_at(pairs.min(MAX_PAIRS)).0;
        for (o, yo) in y.iter_mut().enumerate().take(channels / 2) {
            let (c0, c1) = (2 * o, 2 * o + 1);
            let bias = (
                super::at(&self.bias, c_at + c0),
                super::at(&self.bias, c_at + c1),
            );
            let row = self.vector_row(w_at, c0, pairs);
            let (a0, a1) = pair_macs(simd, bias, row, x, (c0 % LANES, c1 % LANES));
            let (m0, m1) = (
                simd.avx._mm256_set1_epi32(super::at(&self.mult, c_at + c0)),
                simd.avx._mm256_set1_epi32(super::at(&self.mult, c_at + c1)),
            );
            let y0 = requantise(simd, a0, m0, sigma);
            let y1 = requantise(simd, a1, m1, sigma);
            *yo = pair_lanes(simd, y0, y1);
        }
    }
}

/// [`ConstraintModel`]'s f32 batch (`lanes_batch_with`) in AVX2 lanes.
impl pulp::NullaryFnOnce for Batch<'_, '_, F32InPlace> {
    type Output = ();

    #[inline(always)]
    fn call(self) {
        let (m, states, out) = (self.model, self.states, self.out);
        f32_batch_logits(self.simd, m, states, out.len(), |k, l| {
            if let Some(o) = out.get_mut(k) {
                *o = m.f32_batch_verdict(states, k, l);
            }
        })
    }
}

/// The f32 logits of `count` states for the unit tests (`host.rs`), bit for bit what the batch decides on.
#[cfg(test)]
pub(super) struct F32BatchLogits<'t, 'm> {
    /// The processor's AVX2.
    pub simd: V3,
    /// The model.
    pub model: &'t ConstraintModel<'m>,
    /// The states, row-major.
    pub states: &'t [f32],
    /// One logit per state.
    pub out: &'t mut [f32],
}

#[cfg(test)]
impl pulp::NullaryFnOnce for F32BatchLogits<'_, '_> {
    type Output = ();

    fn call(self) {
        let out = self.out;
        f32_batch_logits(self.simd, self.model, self.states, out.len(), |k, l| {
            if let Some(o) = out.get_mut(k) {
                *o = l;
            }
        })
    }
}

/// `Σ_i w_i·x_i` of one channel for eight states (`w`: the channel's f32 LE weights, broadcast;
/// `x`: the inputs, one lane per state), each lane in
/// [`dot_in_order`](super::super::eval::dot_in_order)'s order.
#[inline(always)]
fn dot_lanes(simd: V3, w: &[[u8; 4]], x: &[__m256]) -> __m256 {
    let n = w.len().min(x.len());
    let (w, x) = (w.split_at(n).0, x.split_at(n).0);
    let (w8, w_rest) = w.as_chunks::<8>();
    let (x8, x_rest) = x.as_chunks::<8>();
    let zero = simd.avx._mm256_setzero_ps();
    let mut s = [zero; 8];
    for (wb, xb) in w8.iter().zip(x8) {
        for ((sk, wk), &xk) in s.iter_mut().zip(wb).zip(xb) {
            let p = simd
                .avx
                ._mm256_mul_ps(simd.avx._mm256_set1_ps(f32::from_le_bytes(*wk)), xk);
            *sk = simd.avx._mm256_add_ps(*sk, p);
        }
    }
    let [s0, s1, s2, s3, s4, s5, s6, s7] = s;
    let mut sum = zero;
    sum = simd.avx._mm256_add_ps(sum, simd.avx._mm256_add_ps(s0, s4));
    sum = simd.avx._mm256_add_ps(sum, simd.avx._mm256_add_ps(s1, s5));
    sum = simd.avx._mm256_add_ps(sum, simd.avx._mm256_add_ps(s2, s6));
    sum = simd.avx._mm256_add_ps(sum, simd.avx._mm256_add_ps(s3, s7));
    for (wk, &xk) in w_rest.iter().zip(x_rest) {
        let p = simd
            .avx
            ._mm256_mul_ps(simd.avx._mm256_set1_ps(f32::from_le_bytes(*wk)), xk);
        sum = simd.avx._mm256_add_ps(sum, p);
    }
    sum
}

/// The f32 logits of the first `count` of `states` (row-major), eight states per vector, handed to
/// `each(k, logit)`: every lane the one-state arithmetic in its order (the portable
/// `f32_batch_portable` in 256-bit lanes). `each` is scalar code: no intrinsics in a closure.
#[inline(always)]
fn f32_batch_logits(
    simd: V3,
    m: &ConstraintModel<'_>,
    states: &[f32],
    count: usize,
    mut each: impl FnMut(usize, f32),
) {
    let n = m.state_dim.max(1);
    let (norm, _) = m.normalisation.as_chunks::<8>();
    let zero = simd.avx._mm256_setzero_ps();
    let (mut front, mut back) = ([zero; MAX_WIDTH], [zero; MAX_WIDTH]);
    for (c, chunk) in states
        .chunks(LANES * n)
        .enumerate()
        .take(count.div_ceil(LANES))
    {
        let (mut x, mut y) = (&mut front, &mut back);
        for (xj, (&idx, ms)) in x.iter_mut().zip(m.inputs.iter().zip(norm)) {
            let mut lanes = [0.0f32; LANES];
            for (s, v) in lanes.iter_mut().enumerate() {
                *v = normalised_entry(chunk.get(s * n..).unwrap_or(&[]), idx, ms);
            }
            *xj = bytemuck::cast(lanes);
        }
        for layer in m.layers.iter().take(m.layer_count) {
            let k = layer.in_dim.clamp(1, MAX_WIDTH);
            let slope = simd.avx._mm256_set1_ps(layer.activation.negative_slope());
            let (rows, _) = layer.weights.as_chunks::<4>();
            let (biases, _) = layer.channels.as_chunks::<4>();
            for (o, (yo, bias)) in y.iter_mut().zip(biases).enumerate() {
                let row = rows.get(o * k..o * k + k).unwrap_or(&[]);
                let dot = dot_lanes(simd, row, x.split_at(k).0);
                let z = simd
                    .avx
                    ._mm256_add_ps(dot, simd.avx._mm256_set1_ps(f32_at(bias, 0)));
                let negative = simd.avx._mm256_mul_ps(z, slope);
                // `z ≥ 0` (ordered: NaN takes the negative side, as `simd_ge` does).
                let ge = simd.avx._mm256_cmp_ps::<13>(z, zero);
                *yo = simd.avx._mm256_blendv_ps(negative, z, ge);
            }
            core::mem::swap(&mut x, &mut y);
        }
        let logits: [f32; LANES] = bytemuck::cast(x[0]);
        for (s, &l) in logits.iter().enumerate() {
            let k = c * LANES + s;
            if k < count {
                each(k, l);
            }
        }
    }
}
