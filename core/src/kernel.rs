//! The int8 runtime arithmetic: what a device computes between the state and the output accumulator.
//!
//! [`quantise_input`], the group dot products and [`requantise`] are the whole int8 arithmetic: inputs
//! quantised to 11 bits, exact i32 accumulation of int8 × 11-bit products — two channels share one
//! 64-bit multiply-accumulate, their weights packed in one word `w₀ + w₁·2^24` (see [`split_word`]) — then
//! per channel a fixed-point multiplier `m·2^-32` with round-half-up (Cortex-M4: one `smmulr`) and the
//! activation (LeakyReLU: negative values are multiplied by the slope and rounded again), clamped to
//! 11 bits. On ARMv6-M (no 64-bit multiply) the same sums are formed with 32-bit multiplies and
//! [`mul_hi_round`] uses 16×16-bit products — or, for the *short* multipliers and slopes this crate's
//! quantiser writes (8 significant bits, [`Short`]), one 32-bit multiply and two shifts
//! ([`requantise_short`]); the results are bit-identical.
//!
//! Also here, because the loader and the encoder must compute them identically (`FORMAT.md`, "Exact
//! validation"): the input quantisation map [`input_map`] and the slope in fixed point [`sigma_of`].
//! Everything is `pub(crate)`: the public way to run these kernels is
//! [`ConstraintModel`](crate::ConstraintModel).

use crate::format::{ModelError, ACT_MAX, ACT_MIN};

/// Quantises one network input: `t = s·a + b` in f32, `q = clamp(trunc(t), 0, 2047) − 1024` (the
/// encoder puts `+1024.5` into `b`, so this is round-half-up of `(u − centre)/step`). The result lies in
/// `ACT_MIN ..= ACT_MAX`; NaN or infinite products saturate (states are checked to be finite first).
#[inline(always)]
pub(crate) fn quantise_input(s: f32, a: f32, b: f32) -> i16 {
    trunc_clamp(s * a + b) as i16 - 1024
}

/// `clamp(trunc(t), 0, 2047)` with `trunc` saturating and NaN ↦ 0 (Rust's `as`).
#[inline(always)]
fn trunc_clamp(t: f32) -> i32 {
    #[cfg(not(all(target_arch = "arm", not(target_has_atomic = "32"))))]
    {
        // `as` saturates (and maps NaN to 0), so this is total.
        (t as i32).clamp(0, 2047)
    }
    // ARMv6-M (soft float): the same from the bits, without the float conversion and compares.
    #[cfg(all(target_arch = "arm", not(target_has_atomic = "32")))]
    {
        trunc_clamp_bits(t)
    }
}

/// [`trunc_clamp`] from the bits of `t`: negative values and NaN give 0, `|t| < 1` gives 0, `t ≥ 2048`
/// (exponent ≥ 11, infinity included) gives 2047, otherwise the integer part of the significand.
#[inline(always)]
#[allow(dead_code)] // only ARMv6-M builds and the tests call it
fn trunc_clamp_bits(t: f32) -> i32 {
    let bits = t.to_bits();
    let e = ((bits >> 23) & 0xFF) as i32 - 127;
    let nan = bits & 0x7FFF_FFFF > 0x7F80_0000;
    if bits >> 31 != 0 || e < 0 || nan {
        0
    } else if e >= 11 {
        2047
    } else {
        (((bits & 0x7F_FFFF) | 0x80_0000) >> (23 - e)) as i32
    }
}

/// `v` is neither NaN nor infinite, from its bits (what `f32::is_finite` computes; on a soft-float
/// core without the float compares).
#[inline(always)]
pub(crate) fn finite(v: f32) -> bool {
    #[cfg(not(all(target_arch = "arm", not(target_has_atomic = "32"))))]
    {
        v.is_finite()
    }
    #[cfg(all(target_arch = "arm", not(target_has_atomic = "32")))]
    {
        finite_bits(v)
    }
}

/// [`finite`] from the bits: the exponent is not all ones.
#[inline(always)]
#[allow(dead_code)] // only ARMv6-M builds and the tests call it
fn finite_bits(v: f32) -> bool {
    v.to_bits() & 0x7F80_0000 != 0x7F80_0000
}

/// The two int8 weights `(w₀, w₁)` of a weight word `W = w₀ + w₁·2^24` (`w₀ ∈ [−2^23, 2^23)`).
#[inline(always)]
pub(crate) fn split_word(w: i32) -> (i32, i32) {
    let w0 = (w << 8) >> 8;
    (w0, (w >> 24) - (w0 >> 31))
}

/// `⌊(a·m + 2^31) / 2^32⌋`: the high word of the 64-bit product, rounded half up (Cortex-M4: `smmulr`),
/// for `|a| < 2^23` and `0 ≤ m < 2^31` — what [`requantise`] multiplies: the accumulator and twice
/// the rounded value (both below `2^23` by the load-time check) by a multiplier or the slope.
#[inline(always)]
pub(crate) fn mul_hi_round(a: i32, m: i32) -> i32 {
    #[cfg(not(all(target_arch = "arm", not(target_has_atomic = "32"))))]
    {
        ((i64::from(a) * i64::from(m) + (1 << 31)) >> 32) as i32
    }
    // ARMv6-M (no 32×32→64 multiply): four 16×16 products, exact.
    #[cfg(all(target_arch = "arm", not(target_has_atomic = "32")))]
    {
        mul_hi_round_16x16(a, m)
    }
}

/// [`mul_hi_round`] from 16×16-bit products (what an ARMv6-M core can multiply in one instruction)
/// with one carry chain: with `a = ah·2^16 + al` (`|ah| ≤ 2^7`) and `m = mh·2^16 + ml`,
/// `a·m + 2^31 = ah·mh·2^32 + (al·mh + ah·ml + 2^15)·2^16 + al·ml`, and the floors nest exactly, so
/// the result is `ah·mh + ⌊(al·mh + ah·ml + ⌊al·ml / 2^16⌋ + 2^15) / 2^16⌋`. That middle sum lies in
/// `(−2^23, 2^31 + 2^24)`: offset by `2^23` it fits a u32, and the shift loses exactly `2^7` to the
/// offset.
#[inline(always)]
#[allow(dead_code)] // only ARMv6-M builds and the tests call it
pub(crate) fn mul_hi_round_16x16(a: i32, m: i32) -> i32 {
    let (ah, al) = (a >> 16, (a & 0xFFFF) as u32);
    let (mh, ml) = ((m as u32) >> 16, (m as u32) & 0xFFFF);
    let mid = (al * mh)
        .wrapping_add(ah.wrapping_mul(ml as i32) as u32)
        .wrapping_add((al * ml) >> 16)
        .wrapping_add((1 << 23) + (1 << 15));
    ah.wrapping_mul(mh as i32) + (mid >> 16) as i32 - (1 << 7)
}

/// Fixed-point requantisation of an accumulator to an activation: `t = ⌊(acc·m + 2^31) / 2^32⌋`
/// (round-half-up of `acc · m · 2^-32`); for `t < 0` the LeakyReLU slope is applied to the rounded
/// value, `t' = ⌊(2t·sigma + 2^31) / 2^32⌋` (round-half-up of `t · sigma · 2^-31`, `sigma ≈ slope·2^31`);
/// the result is clamped to `ACT_MIN ..= ACT_MAX`.
///
/// `m ≥ 0` and `|acc| < 2^23` are checked at load, so nothing overflows (`|t| < 2^22`).
///
/// ReLU needs no case of its own: with `sigma = 0` a negative `t` gives `⌊2^31 / 2^32⌋ = 0`; Identity
/// (`sigma = 2^31 − 1`) gives `t' = t` for every `|t| ≤ 2^29`.
#[inline(always)]
pub(crate) fn requantise(acc: i32, m: i32, sigma: i32) -> i16 {
    // [`activation`] spelled out: through it, LLVM schedules the Cortex-M4's group differently
    // (1,035 instead of 1,009 instructions per verdict, `firmware-example/run.sh`).
    let t = mul_hi_round(acc, m);
    let y = if acc < 0 {
        mul_hi_round(t.wrapping_shl(1), sigma)
    } else {
        t
    };
    y.clamp(ACT_MIN, ACT_MAX) as i16
}

/// The activation of `t`, the rounded value of accumulator `acc`: where `acc < 0`, LeakyReLU's
/// second rounding `slope(2t)`; then the clamp to 11 bits.
#[inline(always)]
fn activation(acc: i32, t: i32, slope: impl FnOnce(i32) -> i32) -> i16 {
    // `m ≥ 0`: `acc < 0` gives `t ≤ 0`, and `t = 0` maps to 0 either way, so testing `acc` is testing `t`.
    let y = if acc < 0 { slope(t.wrapping_shl(1)) } else { t };
    y.clamp(ACT_MIN, ACT_MAX) as i16
}

/// A fixed-point multiplier with at most 8 significant bits, `m = m8·2^(31−s)` (`m8 < 2^8`,
/// `s ≤ 31`), the form the quantiser gives every requantisation multiplier and slope (`FORMAT.md`,
/// "Exact validation"): then `mul_hi_round(a, m)` is `((a·m8 >> s) + 1) >> 1` — one 32-bit multiply
/// and two shifts instead of 64-bit arithmetic ([`mul_round_short`]; what ARMv6-M runs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Short {
    /// The significant bits, `m8 < 2^8`.
    pub m8: u8,
    /// `31 − k` for `m = m8·2^k`.
    pub s: u8,
}

impl Short {
    /// The short form of a multiplier `0 ≤ m < 2^31`, or `None` if it has more than 8 significant
    /// bits.
    pub(crate) fn of(m: i32) -> Option<Short> {
        if m == 0 {
            return Some(Short { m8: 0, s: 0 });
        }
        let k = m.trailing_zeros();
        let m8 = u8::try_from(m >> k).ok()?;
        let s = u8::try_from(31u32.checked_sub(k)?).ok()?;
        (m > 0).then_some(Short { m8, s })
    }

    /// The short form of a slope in fixed point (`sigma_of`): [`Short::of`], and for the identity
    /// (`σ = 2^31 − 1`, which leaves every `|t| ≤ 2^29` unchanged) `m8 = 1, s = 0`.
    pub(crate) fn of_sigma(sigma: i32) -> Option<Short> {
        if sigma == i32::MAX {
            Some(Short { m8: 1, s: 0 })
        } else {
            Short::of(sigma)
        }
    }
}

/// [`mul_hi_round`]`(a, m)` for a short `m = m8·2^(31−s)` and `|a·m8| < 2^31`: with `x = a·m8`,
/// `⌊(x·2^(31−s) + 2^31) / 2^32⌋ = ⌊(x + 2^s) / 2^(s+1)⌋ = ⌊(⌊x / 2^s⌋ + 1) / 2⌋` (floors nest).
/// The loader's lane limit (`|a| < 2^23`) and `m8 < 2^8` bound `|x|` for the accumulator, and
/// `|2t| < 2^23` for the slope's operand.
#[inline(always)]
pub(crate) fn mul_round_short(a: i32, q: Short) -> i32 {
    ((a.wrapping_mul(i32::from(q.m8)) >> q.s) + 1) >> 1
}

/// [`requantise`] with short multiplier `q` and short slope `neg` ([`Short::of_sigma`]), bit for bit.
#[inline(always)]
pub(crate) fn requantise_short(acc: i32, q: Short, neg: Short) -> i16 {
    activation(acc, mul_round_short(acc, q), |t2| mul_round_short(t2, neg))
}

/// [`mul_hi_round`] lane by lane, for multipliers `m ≥ 0` and `|a| < 2^30`: with `A = 2a`,
/// `⌊(a·m + 2^31) / 2^32⌋ = ⌊(⌊A·m / 2^32⌋ + 1) / 2⌋` (floors nest), and the signed high word
/// `⌊A·m / 2^32⌋` is the unsigned one of `A mod 2^32` less `m` where `A < 0` (SSE2 has only the
/// unsigned 32×32→64 multiply, `pmuludq`).
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
#[inline(always)]
fn mul_hi_round_lanes(a: wide::i32x8, m: wide::i32x8) -> wide::i32x8 {
    use wide::{i32x8, u32x8};
    let a2 = a << 1;
    let high: u32x8 = bytemuck::cast::<_, u32x8>(a2).mul_keep_high(bytemuck::cast(m));
    let q = bytemuck::cast::<_, i32x8>(high) - ((a2 >> 31) & m);
    (q + i32x8::splat(1)) >> 1
}

/// [`requantise`] of eight accumulators with their multipliers (eight channels of one state, or one
/// channel of eight states), bit for bit; the result is an activation per lane (clamped in i16 lanes: saturating to i16 first
/// changes nothing, the clamp is monotone).
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
#[inline(always)]
pub(crate) fn requantise_lanes(acc: wide::i32x8, m: wide::i32x8, sigma: i32) -> wide::i16x8 {
    use wide::{i16x8, i32x8};
    let t = mul_hi_round_lanes(acc, m);
    let negative = mul_hi_round_lanes(t << 1, i32x8::splat(sigma));
    let y = acc.simd_lt(i32x8::ZERO).select(negative, t);
    let (lo, hi) = (ACT_MIN as i16, ACT_MAX as i16);
    i16x8::from_i32x8_saturate(y)
        .max(i16x8::splat(lo))
        .min(i16x8::splat(hi))
}

#[inline(always)]
fn i32_le<const N: usize>(b: &[u8; N], at: usize) -> i32 {
    match b.get(at..at + 4) {
        Some(&[a, b, c, d]) => i32::from_le_bytes([a, b, c, d]),
        _ => 0,
    }
}

/// One input pair's four weight words of a channel group (`W₀₁(i), W₂₃(i), W₀₁(i+1), W₂₃(i+1)`):
/// the file's bytes at any address (`[u8; 16]`), or the same bytes read as words in place where the
/// file lies 4-aligned (`[u32; 4]`, format v5). Both give the same values.
pub(crate) trait Block {
    /// Word `k` (`0..4`).
    fn word(&self, k: usize) -> i32;
    /// The two int8 weights of word `k`, as [`split_word`] (for a validated file).
    fn weights(&self, k: usize) -> (i32, i32);
}

impl Block for [u8; 16] {
    #[inline(always)]
    fn word(&self, k: usize) -> i32 {
        i32_le(self, 4 * k)
    }

    /// `w₀` is byte 0 of the word, `w₁` byte 3 plus the borrow of `w₀`.
    #[inline(always)]
    fn weights(&self, k: usize) -> (i32, i32) {
        let byte = |j: usize| i32::from(self.get(4 * k + j).copied().unwrap_or(0) as i8);
        let w0 = byte(0);
        (w0, byte(3) - (w0 >> 31))
    }
}

impl Block for [u32; 4] {
    #[inline(always)]
    fn word(&self, k: usize) -> i32 {
        self.get(k).map_or(0, |&w| u32::from_le(w) as i32)
    }

    /// `w₀` is the word's low byte (`|w₀| ≤ 127`), `w₁ = (W − w₀) / 2^24` exactly.
    #[inline(always)]
    fn weights(&self, k: usize) -> (i32, i32) {
        let w = self.word(k);
        let w0 = i32::from(w as i8);
        (w0, w.wrapping_sub(w0) >> 24)
    }
}

/// A channel group's 32-byte record as eight words: the file's bytes, or words read in place (as
/// [`Block`]).
pub(crate) trait Record {
    /// Word `k` (`0..8`).
    fn word(&self, k: usize) -> i32;
}

impl Record for [u8; 32] {
    #[inline(always)]
    fn word(&self, k: usize) -> i32 {
        i32_le(self, 4 * k)
    }
}

impl Record for [u32; 8] {
    #[inline(always)]
    fn word(&self, k: usize) -> i32 {
        self.get(k).map_or(0, |&w| u32::from_le(w) as i32)
    }
}

/// The initial accumulator of channel pair `p` of a group record: `(b₀ + 2^23) + b₁·2^24` (i64 LE).
#[inline(always)]
fn pair_init(r: &impl Record, p: usize) -> i64 {
    i64::from(r.word(2 * p) as u32) | (i64::from(r.word(2 * p + 1)) << 32)
}

/// The two accumulators `(A₀, A₁)` packed in a 64-bit pair accumulator `(A₀ + 2^23) + A₁·2^24`.
#[inline(always)]
fn lanes(acc: i64) -> (i32, i32) {
    (((acc as i32) & 0xFF_FFFF) - (1 << 23), (acc >> 24) as i32)
}

/// The four accumulators of one channel group over the inputs `x` (two at a time); `w` holds per pair of
/// inputs the words `[W₀₁(i), W₂₃(i), W₀₁(i+1), W₂₃(i+1)]`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn dot_group(w: &[impl Block], r: &impl Record, x: &[[i16; 2]]) -> [i32; 4] {
    dot_group_host(w, r, x)
}

/// ARMv7-M, AArch64 and other targets: [`dot_group_64`] (on AArch64 one `smaddl` per two MACs runs
/// 30 % fewer instructions per verdict than `wide`'s NEON `smull` and pairwise adds: a count,
/// `scripts/instructions.sh`, not a time).
#[cfg(not(any(
    target_arch = "x86_64",
    all(target_arch = "arm", not(target_has_atomic = "32"))
)))]
#[inline(always)]
fn dot_group(w: &[impl Block], r: &impl Record, x: &[[i16; 2]]) -> [i32; 4] {
    dot_group_64(w, r, x)
}

/// [`dot_group`] with one 32×32→64 multiply-accumulate per two MACs (Cortex-M4: `smlal`).
#[inline(always)]
#[allow(dead_code)] // x86-64 builds run it in the tests only
fn dot_group_64(w: &[impl Block], r: &impl Record, x: &[[i16; 2]]) -> [i32; 4] {
    // One 32×32→64 multiply-accumulate is two exact int8 MACs: |lane| < 2^23 is checked at load.
    let (mut a, mut b) = (pair_init(r, 0), pair_init(r, 1));
    for (&[x0, x1], w) in x.iter().zip(w) {
        let (x0, x1) = (i64::from(x0), i64::from(x1));
        a = a.wrapping_add(i64::from(w.word(0)) * x0);
        b = b.wrapping_add(i64::from(w.word(1)) * x0);
        a = a.wrapping_add(i64::from(w.word(2)) * x1);
        b = b.wrapping_add(i64::from(w.word(3)) * x1);
    }
    let (a, b) = (lanes(a), lanes(b));
    [a.0, a.1, b.0, b.1]
}

/// The same sums on x86-64 with 16-bit multiply-add lanes (SSE2 `pmaddwd`, through the `wide` crate;
/// faster here than [`dot_group_64`]'s 64-bit multiplies, though it runs more instructions): per pair
/// of inputs the group's four words are one vector `v`. The low i16 half of `W_cd = w_c + w_d·2^24` is `w_c` exactly (`|w_c| ≤ 127`), so
/// `dot(v, [x, 0, …])` gives `w_c·x` per word; `v − sext16(v) = w_d·2^24`, whose high i16 half is
/// `w_d·2^8`, so `dot(that, [0, x, …])` gives `w_d·x·2^8` (`|.| < 2^31` summed: the lane limit).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn dot_group_host(w: &[impl Block], r: &impl Record, x: &[[i16; 2]]) -> [i32; 4] {
    use wide::{i16x8, i32x4};
    let (mut lo, mut hi) = (i32x4::ZERO, i32x4::ZERO);
    for (&[x0, x1], w) in x.iter().zip(w) {
        let v = i32x4::from([w.word(0), w.word(1), w.word(2), w.word(3)]);
        let t = v - ((v << 16) >> 16);
        // [x₀, 0, x₀, 0, x₁, 0, x₁, 0] and [0, x₀, 0, x₀, 0, x₁, 0, x₁] as i16 lanes.
        let (u0, u1) = (i32::from(x0 as u16), i32::from(x1 as u16));
        let xl = i32x4::from([u0, u0, u1, u1]);
        let xh: i16x8 = bytemuck::cast(xl << 16);
        let xl: i16x8 = bytemuck::cast(xl);
        let low: i16x8 = bytemuck::cast(v);
        let high: i16x8 = bytemuck::cast(t);
        lo += low.dot(xl);
        hi += high.dot(xh);
    }
    let ([l0, l1, l2, l3], [h0, h1, h2, h3]) = (lo.to_array(), hi.to_array());
    let ((b0, b1), (b2, b3)) = (lanes(pair_init(r, 0)), lanes(pair_init(r, 1)));
    [
        b0.wrapping_add(l0.wrapping_add(l2)),
        b1.wrapping_add(h0.wrapping_add(h2) >> 8),
        b2.wrapping_add(l1.wrapping_add(l3)),
        b3.wrapping_add(h1.wrapping_add(h3) >> 8),
    ]
}

/// ARMv6-M: the same sums with 32-bit multiplies, each word's two int8 weights taken apart first
/// (two bytes of the file's bytes, or the word read in place: [`Block::weights`]).
#[cfg(all(target_arch = "arm", not(target_has_atomic = "32")))]
#[inline(always)]
fn dot_group(w: &[impl Block], r: &impl Record, x: &[[i16; 2]]) -> [i32; 4] {
    dot_group_32(w, r, x)
}

/// [`dot_group`] with 32-bit arithmetic: each word's two int8 weights apart ([`Block::weights`]).
#[inline(always)]
#[allow(dead_code)]
fn dot_group_32(w: &[impl Block], r: &impl Record, x: &[[i16; 2]]) -> [i32; 4] {
    let ((mut a0, mut a1), (mut b0, mut b1)) = (lanes(pair_init(r, 0)), lanes(pair_init(r, 1)));
    for (&[x0, x1], w) in x.iter().zip(w) {
        for (x, k) in [(i32::from(x0), 0), (i32::from(x1), 2)] {
            let ((p0, p1), (q0, q1)) = (w.weights(k), w.weights(k + 1));
            a0 = a0.wrapping_add(p0 * x);
            a1 = a1.wrapping_add(p1 * x);
            b0 = b0.wrapping_add(q0 * x);
            b1 = b1.wrapping_add(q1 * x);
        }
    }
    [a0, a1, b0, b1]
}

/// One int8 hidden layer: `y[o] = requantise(b[o] + Σ_i w[o,i]·x[i])`, four channels (two 64-bit pair
/// accumulators) per pass over the inputs, two inputs per step.
///
/// `weights` holds, per group of four channels and per pair of inputs `(i, i+1)`, the four little-endian
/// words `W₀₁(i), W₂₃(i), W₀₁(i+1), W₂₃(i+1)` with `W_cd(i) = w[c,i] + w[d,i]·2^24` (an odd `in_dim` is
/// padded with a zero weight); `groups` one 32-byte record per group (two initial pair accumulators,
/// four multipliers); `x` the inputs in pairs, `⌈in_dim/2⌉` of them (the padding input's weights are
/// zero). `y` receives the outputs, four per group (the padding channels are empty).
///
/// Total: every length is taken from the slices themselves (`zip`), so there is no failure to signal.
#[inline(always)]
pub(crate) fn hidden_layer_i8(
    weights: &[u8],
    groups: &[u8],
    sigma: i32,
    x: &[[i16; 2]],
    y: &mut [[i16; 4]],
) {
    let (words, _) = weights.as_chunks::<16>();
    let (records, _) = groups.as_chunks::<32>();
    #[cfg(not(all(target_arch = "arm", not(target_has_atomic = "32"))))]
    {
        // `x` is never empty (in_dim ≥ 1); `max(1)` only spares `chunks_exact` its panic.
        let per_group = words.chunks_exact(x.len().max(1));
        for ((out, r), w) in y.iter_mut().zip(records).zip(per_group) {
            *out = group_i8(w, r, sigma, x);
        }
    }
    // ARMv6-M has no divide instruction: `chunks_exact` would call a software division per layer;
    // each group's weights are split off instead (the same slices for every valid layout).
    #[cfg(all(target_arch = "arm", not(target_has_atomic = "32")))]
    {
        let mut rest = words;
        for (out, r) in y.iter_mut().zip(records) {
            let (w, tail) = rest.split_at(x.len().min(rest.len()));
            rest = tail;
            *out = group_i8(w, r, sigma, x);
        }
    }
}

/// One group of four channels of an int8 hidden layer: its weights `w` (per input pair one block of
/// four words), its record `r`, the inputs `x` as pairs; the four requantised outputs.
#[inline(always)]
fn group_i8(w: &[impl Block], r: &impl Record, sigma: i32, x: &[[i16; 2]]) -> [i16; 4] {
    let [a0, a1, b0, b1] = dot_group(w, r, x);
    [
        requantise(a0, r.word(4), sigma),
        requantise(a1, r.word(5), sigma),
        requantise(b0, r.word(6), sigma),
        requantise(b1, r.word(7), sigma),
    ]
}

/// An int8 network of the point robots' shape (≤ 2 inputs → 16 → 16 → 1) as fixed-size views of
/// its file bytes, read as words in place (the file lies 4-aligned), found by the loader: what
/// [`net_2x16`] reads.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Net2x16<'a> {
    /// Per input: the state entry it reads and its quantisation map `(a, b)`.
    pub inputs: [(u8, f32, f32); 2],
    /// Each hidden layer's weight blocks, group records and LeakyReLU slope.
    pub l1: (&'a [[u32; 4]; 4], &'a [[u32; 8]; 4], i32),
    pub l2: (&'a [[u32; 4]; 32], &'a [[u32; 8]; 4], i32),
    /// The output layer's weights and bias.
    pub out: (&'a [u8; 16], i32),
    /// Both hidden layers' multipliers and slopes in short form, if every one has at most 8
    /// significant bits (files of this encoder; found at load): ARMv6-M then requantises with
    /// 32-bit multiplies ([`requantise_short`]).
    #[cfg_attr(
        not(all(target_arch = "arm", not(target_has_atomic = "32"))),
        allow(dead_code)
    )]
    pub short: Option<[ShortLayer; 2]>,
}

/// One hidden layer's requantisation in short form ([`Short`]), per group of four channels.
pub(crate) type ShortLayer = [ShortGroup; 4];

/// A channel group's four multipliers and its layer's slope in short form ([`Short`]; one group's
/// whole requantisation behind one pointer, so that [`group_short`] takes its arguments in registers).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct ShortGroup {
    pub m: [Short; 4],
    pub neg: Short,
}

/// A hidden layer's multipliers (words 4–7 of each group record) and slope `sigma` in short form, or
/// `None` if one has more than 8 significant bits (a file of an earlier encoder).
pub(crate) fn short_layer(records: &[[u32; 8]; 4], sigma: i32) -> Option<ShortLayer> {
    let mut layer = ShortLayer::default();
    for (group, r) in layer.iter_mut().zip(records) {
        group.neg = Short::of_sigma(sigma)?;
        for (q, &w) in group.m.iter_mut().zip(&r[4..]) {
            *q = Short::of(u32::from_le(w) as i32)?;
        }
    }
    Some(layer)
}

/// The output accumulator of `net` for a (validated) state: the inputs quantised as
/// [`quantise_input`], two int8 hidden layers of sixteen channels (four groups each; the first on one
/// input pair) through [`group_fixed`], then [`output_i8`] — the arithmetic of [`hidden_layer_i8`]
/// with every length fixed and no layer or scratch bookkeeping. On ARMv6-M a network with short
/// multipliers takes [`group_short`] instead (the same values, see [`net_2x16_short`]).
#[inline(always)]
pub(crate) fn net_2x16(net: &Net2x16<'_>, state: &[f32]) -> i32 {
    #[cfg(all(target_arch = "arm", not(target_has_atomic = "32")))]
    if let Some(short) = &net.short {
        return net_2x16_short(net, short, state);
    }
    let (s1, s2) = (net.l1.2, net.l2.2);
    net_2x16_with(net, state, |layer, _, w, r, x| {
        group_fixed(w, r, if layer == 0 { s1 } else { s2 }, x)
    })
}

/// [`net_2x16`] with the short requantisation of `short` ([`group_short`]); equal to the general one
/// for a network whose multipliers and slopes these are (a test compares them).
#[inline(always)]
#[allow(dead_code)] // ARMv6-M runs it; the tests compare it on every target
pub(crate) fn net_2x16_short(net: &Net2x16<'_>, short: &[ShortLayer; 2], state: &[f32]) -> i32 {
    net_2x16_with(net, state, |layer, g, w, r, x| {
        group_short(w, r, &short[layer & 1][g & 3], x)
    })
}

/// The body of [`net_2x16`], with `group(layer, g, weights, record, inputs)` the packed outputs of
/// group `g` of hidden layer `layer` (0 or 1).
#[inline(always)]
fn net_2x16_with(
    net: &Net2x16<'_>,
    state: &[f32],
    group: impl Fn(usize, usize, &[[u32; 4]], &[u32; 8], &[[i16; 2]; 8]) -> u64,
) -> i32 {
    let Net2x16 {
        inputs,
        l1,
        l2,
        out: (out_w, out_b),
        ..
    } = *net;
    let q = |(idx, a, b): (u8, f32, f32)| {
        quantise_input(state.get(usize::from(idx)).copied().unwrap_or(0.0), a, b)
    };
    let mut y1 = [0u64; 4];
    // The first layer's one pair, padded to the second layer's eight (only the first is read).
    let mut x1 = [[0i16; 2]; 8];
    x1[0] = inputs.map(q);
    for (g, (y, (w, r))) in y1
        .iter_mut()
        .zip(l1.0.as_chunks::<1>().0.iter().zip(l1.1))
        .enumerate()
    {
        *y = group(0, g, w, r, &x1);
    }
    // The packed outputs (`pack4`) are, on a little-endian target, the second layer's input pairs as
    // they lie in memory: two word stores per group instead of four halfword ones, and no copy
    // (Cortex-M4 1,009 → 989 instructions per verdict, 64 B less code).
    #[cfg(target_endian = "little")]
    let x2: &[[i16; 2]; 8] = bytemuck::cast_ref(&y1);
    #[cfg(target_endian = "big")]
    let x2: &[[i16; 2]; 8] = &bytemuck::cast(y1.map(unpack4));
    // The output layer's products summed as each group of the second layer is done.
    let mut acc = out_b;
    let (ow, _) = out_w.as_chunks::<4>();
    for (g, ((w, r), ow)) in l2.0.as_chunks::<8>().0.iter().zip(l2.1).zip(ow).enumerate() {
        let y = unpack4(group(1, g, w, r, x2));
        acc = output_i8(ow, acc, &y);
    }
    acc
}

/// [`group_i8`] out of line, so that the eight groups of both layers share one copy of its loop
/// (flash); its four outputs packed in a `u64` (returned in two registers, not through memory;
/// [`pack4`]).
#[inline(never)]
fn group_fixed(w: &[[u32; 4]], r: &[u32; 8], sigma: i32, x: &[[i16; 2]; 8]) -> u64 {
    pack4(group_i8(w, r, sigma, x))
}

/// [`group_fixed`] with short multipliers `q` and slope `neg` ([`requantise_short`]).
#[inline(never)]
#[allow(dead_code)] // ARMv6-M runs it; the tests compare it on every target
fn group_short(w: &[[u32; 4]], r: &[u32; 8], q: &ShortGroup, x: &[[i16; 2]; 8]) -> u64 {
    let [a0, a1, b0, b1] = dot_group(w, r, x);
    pack4([
        requantise_short(a0, q.m[0], q.neg),
        requantise_short(a1, q.m[1], q.neg),
        requantise_short(b0, q.m[2], q.neg),
        requantise_short(b1, q.m[3], q.neg),
    ])
}

/// Four i16 as one `u64`, the first in the low bits: on a little-endian target its memory layout
/// is the four in order, so an array of these *is* the activations ([`net_2x16`] reads the first
/// layer's that way). Shifts, not a byte cast: AArch64 runs 24 instructions fewer per verdict so.
#[inline(always)]
fn pack4(v: [i16; 4]) -> u64 {
    let [a, b, c, d] = v.map(|x| u64::from(x as u16));
    a | b << 16 | c << 32 | d << 48
}

/// The four i16 packed by [`pack4`].
#[inline(always)]
fn unpack4(v: u64) -> [i16; 4] {
    [
        v as i16,
        (v >> 16) as i16,
        (v >> 32) as i16,
        (v >> 48) as i16,
    ]
}

/// The int8 output layer (one channel): its accumulator `b + Σ_i w[i]·x[i]` (i8 weights, i32 bias),
/// compared with the integer threshold by the caller. `x` has at least `weights.len()` entries
/// (further entries are not read). Total: no failure value exists.
#[inline(always)]
pub(crate) fn output_i8(weights: &[u8], bias: i32, x: &[i16]) -> i32 {
    let mut a = bias;
    for (&x, &w) in x.iter().zip(weights) {
        a = a.wrapping_add(i32::from(w as i8) * i32::from(x));
    }
    a
}

/// Largest quantised activation magnitude the quantiser lets a value reach inside the calibrated box
/// (one step of headroom below `ACT_MAX`, so that rounding never clamps there).
pub(crate) const Q_TARGET: f64 = 1022.0;

/// The quantisation map of one network input, derived from its normalisation and calibrated range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct InputMap {
    /// The calibrated interval in normalised units, `lo ≤ hi`.
    pub lo: f64,
    pub hi: f64,
    /// Its centre and the quantisation step `Δ = half-width / 1022` (`1/1022` for an empty interval).
    pub centre: f64,
    pub step: f64,
    /// The runtime's affine map `t = s·a + b`.
    pub a: f32,
    pub b: f32,
}

/// Computes an input's quantisation map from `mean`, `scale` and its calibrated range `[r_lo, r_hi]`
/// (state units) exactly as FORMAT.md specifies; the loader recomputes it and requires equality with
/// the stored `(a, b)`. Errors: `InvalidCalibration` (the normalised range is not finite),
/// `LimitsExceeded` (`a` or `b` not finite, `a = 0`, or the step `scale / a` not finite in f32).
pub(crate) fn input_map(
    mean: f32,
    scale: f32,
    r_lo: f32,
    r_hi: f32,
) -> Result<InputMap, ModelError> {
    let u0 = ((r_lo - mean) * scale) as f64;
    let u1 = ((r_hi - mean) * scale) as f64;
    if !u0.is_finite() || !u1.is_finite() {
        return Err(ModelError::InvalidCalibration);
    }
    let (lo, hi) = (u0.min(u1), u0.max(u1));
    let centre = 0.5 * (lo + hi);
    let half = 0.5 * (hi - lo);
    let step = if half > 0.0 {
        half / Q_TARGET
    } else {
        1.0 / Q_TARGET
    };
    let a = (scale as f64 / step) as f32;
    let b = ((-(mean as f64) * scale as f64 - centre) / step + 1024.5) as f32;
    if !(a.is_finite() && b.is_finite() && a != 0.0 && (scale / a).is_finite()) {
        return Err(ModelError::LimitsExceeded);
    }
    Ok(InputMap {
        lo,
        hi,
        centre,
        step,
        a,
        b,
    })
}

/// The slope an int8 file stores for a LeakyReLU of slope `slope ∈ [0, 1]`: the largest value
/// `≤ slope` whose fixed-point form [`sigma_of`] has at most 8 significant bits ([`Short::of_sigma`];
/// e.g. 0.01 → 163·2^-14 ≈ 0.0099487), so that ARMv6-M applies it with a 32-bit multiply. Rounded
/// down, so that no negative activation reaches further than the float slope's; 0, 1 and every
/// slope `k·2^-e` with `k < 2^8` are kept.
pub(crate) fn short_slope(slope: f32) -> f32 {
    if slope.is_nan() || slope <= 0.0 || slope >= 1.0 {
        return slope;
    }
    (floor_short(f64::from(slope) * 2147483648.0) * libm::ldexp(1.0, -31)) as f32
}

/// The largest `m8·2^k ≤ x` with `m8 < 2^8` and `k ≥ 0` (for `x ≥ 0`): `x` in fixed-point units
/// rounded down to a [`Short`] form — what the quantiser does to every multiplier and slope.
pub(crate) fn floor_short(x: f64) -> f64 {
    // The exponent k that leaves 8 significant bits: x / 2^k < 2^8 (exact: powers of two).
    let mut k = 0;
    while k < 64 && libm::ldexp(x, -k) >= 256.0 {
        k += 1;
    }
    libm::floor(libm::ldexp(x, -k)) * libm::ldexp(1.0, k)
}

/// `slope · 2^31`, rounded, at most `2^31 − 1` (what the loader computes from the stored f32 slope).
pub(crate) fn sigma_of(slope: f32) -> i32 {
    // slope is an f32 in [0, 1]; `as` saturates slope = 1 to 2^31 − 1 (and maps NaN to 0).
    libm::round(slope as f64 * 2147483648.0) as i32
}

#[cfg(test)]
mod tests {
    use super::*;

    extern crate std;
    use std::vec::Vec;

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> i32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 32) as i32
        }
    }

    /// The batch kernel's lane requantisation is [`requantise`], bit for bit, over the whole range the
    /// loader admits (`|acc| < 2^23`, `0 ≤ m < 2^31`, slopes from ReLU to the identity).
    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
    #[test]
    fn requantise_lanes_is_requantise_in_every_lane() {
        let mut g = Lcg(17);
        let limit = crate::format::LANE_LIMIT;
        let edges = [
            0,
            1,
            -1,
            2,
            -2,
            limit - 1,
            -(limit - 1),
            1 << 22,
            -(1 << 22),
            12,
            -12,
        ];
        for round in 0..20_000 {
            let m = match round % 4 {
                0 => g.next() & i32::MAX,
                1 => (g.next() & i32::MAX) >> 8,
                2 => [0, 1, i32::MAX, 1 << 29, 1 << 30][round / 4 % 5],
                _ => (g.next() & i32::MAX) >> 20,
            };
            let sigma = [
                0,
                sigma_of(0.01),
                sigma_of(0.2),
                sigma_of(1.0),
                g.next() & i32::MAX,
            ][round % 5];
            let acc: [i32; 8] = core::array::from_fn(|k| match (round + k) % 3 {
                0 => edges[(round * 8 + k) % edges.len()],
                1 => g.next() % limit,
                _ => g.next() % 4096,
            });
            // Every lane its own multiplier (the one-state kernel) or all the same (the batch).
            let ms: [i32; 8] = core::array::from_fn(|k| if round % 2 == 0 { m } else { m >> k });
            let got = requantise_lanes(acc.into(), ms.into(), sigma).to_array();
            for (k, (&a, &m)) in acc.iter().zip(&ms).enumerate() {
                assert_eq!(
                    got[k],
                    requantise(a, m, sigma),
                    "acc {a} m {m} sigma {sigma}"
                );
            }
        }
    }

    #[test]
    fn requantise_rounds_half_up_clamps_and_applies_the_slope() {
        // m · 2^-32 = 2^29 · 2^-32 = 1/8.
        let m = 1 << 29;
        assert_eq!(requantise(12, m, 0), 2); // 1.5 -> 2
        assert_eq!(requantise(20, m, 0), 3); // 2.5 -> 3
        assert_eq!(requantise(19, m, 0), 2); // 2.375 -> 2
        assert_eq!(requantise(-12, m, 0), 0); // ReLU
        assert_eq!(requantise(-3, m, 0), 0); // ReLU, t = 0
        assert_eq!(requantise(100_000, m, 0), 1023); // clamp
        let identity = sigma_of(1.0);
        assert_eq!(identity, i32::MAX);
        assert_eq!(requantise(-12, m, identity), -1); // -1.5 -> -1 (round half up)
        assert_eq!(requantise(-20, m, identity), -2); // -2.5 -> -2
        assert_eq!(requantise(-100_000, m, identity), -1024);
        // LeakyReLU 0.25: the slope is applied to the rounded t, rounding again.
        let quarter = sigma_of(0.25);
        assert_eq!(quarter, 1 << 29);
        assert_eq!(requantise(-48, m, quarter), -1); // t = -6 -> -1.5 -> -1
        assert_eq!(requantise(-56, m, quarter), -2); // t = -7 -> -1.75 -> -2
        assert_eq!(requantise(-2, m, quarter), 0); // t = 0
        assert_eq!(requantise(56, m, quarter), 7);
        assert_eq!(requantise(7, 0, 0), 0);
    }

    #[test]
    fn requantise_matches_exact_rational_rounding() {
        let mut g = Lcg(7);
        let round = |p: i64| (p + (1i64 << 31)) >> 32; // round half up of p · 2^-32
        for _ in 0..20_000 {
            let acc = g.next() >> 9; // |acc| < 2^23
            let m = g.next() & i32::MAX;
            let sigma = g.next() & i32::MAX;
            let t = round(i64::from(acc) * i64::from(m));
            let relu = t.clamp(0, 1023) as i16;
            assert_eq!(requantise(acc, m, 0), relu, "{acc} {m}");
            let leaky = if t < 0 {
                round(2 * t * i64::from(sigma))
            } else {
                t
            };
            let leaky = leaky.clamp(-1024, 1023) as i16;
            assert_eq!(requantise(acc, m, sigma), leaky, "{acc} {m} {sigma}");
            let identity = t.clamp(-1024, 1023) as i16;
            assert_eq!(requantise(acc, m, sigma_of(1.0)), identity, "{acc} {m}");
        }
    }

    #[test]
    fn mul_hi_round_16x16_is_exact() {
        // Its range, |a| < 2^23 and 0 ≤ m < 2^31: random pairs, the range's corners, and every a
        // near a rounding tie of a few multipliers.
        let mut g = Lcg(3);
        let mut cases: Vec<(i32, i32)> = (0..200_000)
            .map(|_| (g.next() >> 9, (g.next() as u32 >> 1) as i32))
            .collect();
        let (a_max, m_max) = ((1 << 23) - 1, i32::MAX);
        for a in [
            -a_max,
            -a_max + 1,
            -65_537,
            -65_536,
            -65_535,
            -1,
            0,
            1,
            65_535,
            65_536,
            a_max,
        ] {
            for m in [0, 1, 65_535, 65_536, 1 << 30, m_max - 65_536, m_max] {
                cases.push((a, m));
            }
        }
        for m in [1 << 29, 3 << 28, 0x4000_0001, m_max] {
            for a in -4096..4096 {
                cases.push((a, m));
            }
        }
        for (a, m) in cases {
            let want = ((i64::from(a) * i64::from(m) + (1i64 << 31)) >> 32) as i32;
            assert_eq!(mul_hi_round_16x16(a, m), want, "{a} {m}");
            assert_eq!(mul_hi_round(a, m), want, "{a} {m}");
        }
    }

    #[test]
    fn weight_words_split_into_two_int8() {
        for w0 in -127..=127i32 {
            for w1 in -127..=127i32 {
                let word = w0.wrapping_add(w1.wrapping_shl(24));
                assert_eq!(split_word(word), (w0, w1));
                let mut bytes = [0u8; 16];
                bytes[4..8].copy_from_slice(&word.to_le_bytes());
                let words: [u32; 4] = bytemuck::cast(bytes);
                assert_eq!(Block::weights(&bytes, 1), (w0, w1));
                assert_eq!(Block::weights(&words, 1), (w0, w1));
                assert_eq!((bytes.word(1), words.word(1)), (word, word));
            }
        }
    }

    #[test]
    fn group_dot_products_agree_with_plain_sums() {
        let mut g = Lcg(11);
        for n2 in [2usize, 4, 16, 64] {
            let w: Vec<[i32; 4]> = (0..n2)
                .map(|_| core::array::from_fn(|_| g.next() % 128))
                .collect();
            let x: Vec<i16> = (0..n2).map(|_| (g.next() % 1025) as i16).collect();
            let bias: [i32; 4] = core::array::from_fn(|_| g.next() % 4096);
            let mut words = Vec::new();
            for i in (0..n2).step_by(2) {
                let mut chunk = [0u8; 16];
                for (k, c) in chunk.chunks_exact_mut(4).enumerate() {
                    let (ii, pair) = (i + k / 2, k % 2);
                    let v = w[ii][2 * pair].wrapping_add(w[ii][2 * pair + 1].wrapping_shl(24));
                    c.copy_from_slice(&v.to_le_bytes());
                }
                words.push(chunk);
            }
            let mut rec = [0u8; 32];
            for p in 0..2 {
                let init =
                    (i64::from(bias[2 * p]) + (1 << 23)) + (i64::from(bias[2 * p + 1]) << 24);
                rec[8 * p..8 * p + 8].copy_from_slice(&init.to_le_bytes());
            }
            let (xs, _) = x.as_chunks::<2>();
            let want: [i32; 4] = core::array::from_fn(|c| {
                bias[c] + (0..n2).map(|i| w[i][c] * i32::from(x[i])).sum::<i32>()
            });
            // The same bytes as words in place (format v5's aligned sections).
            let blocks: Vec<[u32; 4]> = words.iter().map(|&c| bytemuck::cast(c)).collect();
            let rec_words: [u32; 8] = bytemuck::cast(rec);
            assert_eq!(dot_group(&words, &rec, xs), want);
            assert_eq!(dot_group_32(&words, &rec, xs), want);
            assert_eq!(dot_group_64(&words, &rec, xs), want);
            assert_eq!(dot_group(&blocks, &rec_words, xs), want);
            assert_eq!(dot_group_32(&blocks, &rec_words, xs), want);
            assert_eq!(dot_group_64(&blocks, &rec_words, xs), want);
        }
    }

    /// Every short multiplier (`m8 < 2^8`, any power of two, `m < 2^31`) and short slope requantises
    /// as the general path, bit for bit, over the loader's whole accumulator range.
    #[test]
    fn short_requantisation_is_requantise() {
        let mut g = Lcg(23);
        let limit = crate::format::LANE_LIMIT;
        let shorts: Vec<i32> = (0..256i64)
            .flat_map(|m8| (0..32).map(move |k| m8 << k))
            .filter(|&m| m < 1 << 31)
            .map(|m| m as i32)
            .collect();
        let sigmas = [
            0,
            sigma_of(1.0),
            sigma_of(short_slope(0.01)),
            sigma_of(0.25),
            163 << 17,
            255 << 23,
            1,
        ];
        for &sigma in &sigmas {
            let neg = Short::of_sigma(sigma).expect("short slope");
            for &m in &shorts {
                let q = Short::of(m).expect("short multiplier");
                assert_eq!(i64::from(q.m8) << (31 - q.s), i64::from(m));
                for k in 0..40 {
                    let acc = match k {
                        0 => limit - 1,
                        1 => -(limit - 1),
                        2 => 0,
                        3 => -1,
                        _ => g.next() % limit,
                    };
                    assert_eq!(
                        requantise_short(acc, q, neg),
                        requantise(acc, m, sigma),
                        "acc {acc} m {m} sigma {sigma}"
                    );
                }
            }
        }
        // Multipliers with more than 8 significant bits have no short form.
        assert_eq!(Short::of(257), None);
        assert_eq!(Short::of(0x1FF << 20), None);
        assert_eq!(Short::of(-1), None);
        assert_eq!(Short::of_sigma(sigma_of(0.01)), None);
        assert_eq!(Short::of(255 << 23), Some(Short { m8: 255, s: 8 }));
    }

    /// A slope rounded to a short fixed-point slope: the nearest, and exactly what the loader computes.
    #[test]
    fn short_slopes_are_short_and_near() {
        for slope in [
            0.0f32, 0.01, 0.02, 0.1, 0.2, 0.3, 0.5, 0.999, 0.9999, 1.0, 1e-9, 3e-7,
        ] {
            let s = short_slope(slope);
            assert!((0.0..=1.0).contains(&s), "{slope} -> {s}");
            assert!(Short::of_sigma(sigma_of(s)).is_some(), "{slope} -> {s}");
            assert!(
                s <= slope && slope - s <= slope / 128.0 + 2f32.powi(-31),
                "{slope} -> {s}"
            );
        }
        assert_eq!(short_slope(0.01), 163.0 / 16384.0);
        assert_eq!(short_slope(0.25), 0.25);
        assert_eq!(short_slope(1.0), 1.0);
    }

    /// The fixed network with the short requantisation (ARMv6-M) gives the general kernel's output
    /// accumulator for random networks with short multipliers and random states.
    #[test]
    fn fixed_network_short_is_the_general_one() {
        let mut g = Lcg(31);
        for round in 0..200 {
            let weight = |g: &mut Lcg| -> u32 {
                let (a, b) = (g.next() % 128, g.next() % 128);
                a.wrapping_add(b.wrapping_shl(24)) as u32
            };
            let short_m = |g: &mut Lcg| -> i32 {
                let (m8, k) = ((g.next() & 0xFF) as i64, (g.next() & 31) as i64);
                let mut m = (m8 << k) >> (round % 3);
                while m >= 1 << 31 {
                    m >>= 1;
                }
                m as i32
            };
            let record = |g: &mut Lcg| -> [u32; 8] {
                let bias: [i64; 4] = core::array::from_fn(|_| i64::from(g.next() % 2048));
                let mut r = [0u32; 8];
                for p in 0..2 {
                    let init = (bias[2 * p] + (1 << 23)) + (bias[2 * p + 1] << 24);
                    r[2 * p] = init as u32;
                    r[2 * p + 1] = (init >> 32) as u32;
                }
                for m in &mut r[4..] {
                    *m = short_m(g) as u32;
                }
                r
            };
            let w1: [[u32; 4]; 4] =
                core::array::from_fn(|_| core::array::from_fn(|_| weight(&mut g)));
            let w2: [[u32; 4]; 32] =
                core::array::from_fn(|_| core::array::from_fn(|_| weight(&mut g)));
            let r1: [[u32; 8]; 4] = core::array::from_fn(|_| record(&mut g));
            let r2: [[u32; 8]; 4] = core::array::from_fn(|_| record(&mut g));
            let out: [u8; 16] = core::array::from_fn(|_| (g.next() % 128) as i8 as u8);
            let slope = [0.0, 0.01, 0.25, 1.0][round % 4];
            let sigma = sigma_of(short_slope(slope));
            let layer = |r| short_layer(r, sigma).expect("short");
            let short = [layer(&r1), layer(&r2)];
            let net = Net2x16 {
                inputs: [(0, 40.0, 1024.5), (1, 37.0, 1000.0)],
                l1: (&w1, &r1, sigma),
                l2: (&w2, &r2, sigma),
                out: (&out, g.next() % 1000),
                short: Some(short),
            };
            for _ in 0..50 {
                let state = [
                    (g.next() % 3000) as f32 / 100.0,
                    (g.next() % 3000) as f32 / 100.0,
                ];
                let general =
                    net_2x16_with(&net, &state, |_, _, w, r, x| group_fixed(w, r, sigma, x));
                assert_eq!(
                    net_2x16_short(&net, &short, &state),
                    general,
                    "round {round}"
                );
            }
        }
    }

    #[test]
    fn bit_level_truncation_and_finiteness_match_the_float_ones() {
        let mut g = Lcg(5);
        let mut cases: Vec<f32> = (0..200_000)
            .map(|_| f32::from_bits(g.next() as u32))
            .collect();
        cases.extend((0..5000).map(|k| (k as f32 - 1000.0) * 0.6125));
        cases.extend([
            0.0,
            -0.0,
            0.999_999_94,
            1.0,
            2_046.999_9,
            2047.0,
            2047.5,
            2048.0,
            1e30,
            -1e30,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
            f32::MIN_POSITIVE,
            f32::MAX,
        ]);
        for t in cases {
            assert_eq!(trunc_clamp_bits(t), (t as i32).clamp(0, 2047), "{t:e}");
            assert_eq!(finite_bits(t), t.is_finite(), "{t:e}");
        }
    }

    #[test]
    fn input_quantisation_rounds_and_saturates() {
        // t = s·a + b with b = 1024.5: q = round_half_up(s·a).
        let q = |s: f32| quantise_input(s, 1.0, 1024.5);
        assert_eq!(q(0.0), 0);
        assert_eq!(q(0.49), 0);
        assert_eq!(q(0.5), 1);
        assert_eq!(q(-0.5), 0);
        assert_eq!(q(-0.51), -1);
        assert_eq!(q(1022.6), 1023);
        assert_eq!(q(1e9), 1023);
        assert_eq!(q(-1e9), -1024);
        assert_eq!(q(f32::INFINITY), 1023);
        assert_eq!(q(f32::NEG_INFINITY), -1024);
    }
}
