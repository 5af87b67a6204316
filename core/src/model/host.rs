//! [`HostModel`]: the verdict on x86-64 and AArch64 from a decoded weight table, one state with the
//! channels in vector lanes (int8 and f32), many int8 states with the *states* in vector lanes
//! ([`ConstraintModel::is_feasible_batch`] decodes a table for each call and runs the latter); and the
//! f32 batch with the states in lanes (the weights read in place, each lane the one-state arithmetic).
//!
//! The `.pucl` layout is made for the Cortex-M4 (two int8 weights in one word for `smlal`); decoding
//! it costs the host more than the arithmetic. The table holds every hidden layer's weights as pairs
//! `[w(c, 2p), w(c, 2p+1)]` (two i16 in one u32; per vector of eight channels its input pairs in one
//! row, the eight channels of a pair side by side),
//! the activations are kept as the same pairs, and one 16-bit multiply-add (SSE2 `pmaddwd`, NEON
//! `smull` + pairwise add; AVX2 `vpmaddwd` in `host_avx2.rs`, and its 512-bit form in
//! `host_avx512.rs`, when the processor has them) forms two exact int8 MACs per lane. With AVX-512,
//! one state of the point robots' shape runs with each layer's sixteen channels in one vector
//! ([`avx512::Wide`], decoded by [`HostModel::new`]) and int8 batches with sixteen states per vector. Requantisation is [`kernel::requantise`] lane by lane ([`kernel::requantise_lanes`]), so every
//! verdict is the one of [`ConstraintModel::is_feasible`], bit for bit (`core/tests/batch.rs`).

use wide::{f32x8, i16x16, i32x8};

use super::eval::{dot_in_order, normalised_entry, quantised_entry};
use super::layer::pair_biases;
use super::{ConstraintModel, StateError};
use crate::format::{f32_at, i32_at, ModelKind, MAX_LAYERS, MAX_SCRATCH, MAX_WIDTH};
use crate::kernel;
use crate::verdict::is_feasible_logit;

#[cfg(target_arch = "x86_64")]
#[path = "host_avx2.rs"]
mod avx2;

#[cfg(target_arch = "x86_64")]
#[path = "host_avx512.rs"]
mod avx512;

#[cfg(target_arch = "aarch64")]
#[path = "host_neon.rs"]
mod neon;

/// Vector lanes per pass: eight channels of one state, or one channel of eight states.
const LANES: usize = 8;

/// Batches of fewer states go one by one through the single-state kernel when the table is decoded
/// for the call: decoding takes ≈ 2 µs (the bench's `HostModel::new`), which the lanes win back at
/// ≈ 160 − 55 ns per state after ≈ 19 states (x86-64, the shipped 2→16→16→1 models).
pub(super) const MIN_LANE_BATCH: usize = 24;

/// The f32 batch reads the weights in place (nothing to decode): one pass of eight lanes (≈ 400 ns)
/// beats the one-state path (≈ 135 ns each) from about three states on.
pub(super) const MIN_F32_LANE_BATCH: usize = 4;

/// Input pairs of a layer at most.
const MAX_PAIRS: usize = MAX_SCRATCH / 2;

/// Weight pairs of one layer at most: `⌈in⌉₂/2 · ⌈out⌉₈` under the loader's `⌈in⌉₄ + ⌈out⌉₄ ≤
/// MAX_SCRATCH`.
const MAX_LAYER_PAIRS: usize = max_layer_pairs();

/// [`MAX_LAYER_PAIRS`]: the largest `⌈in⌉₂/2 · ⌈out⌉₈` over the layer shapes the loader admits.
const fn max_layer_pairs() -> usize {
    let (mut best, mut a) = (0, 0);
    while a <= MAX_SCRATCH {
        let v = (a / 2) * (MAX_SCRATCH - a).next_multiple_of(LANES);
        if v > best {
            best = v;
        }
        a += 4;
    }
    best
}

/// A [`ConstraintModel`] with its network decoded for the host's vector lanes: the same verdicts, bit
/// for bit, faster (`cargo bench -p pucl-core --bench is_feasible`). Build it once, after loading
/// ([`HostModel::new`]); it is about 25 KiB. An f32 network of more than [`HOST_F32_CAPACITY`] weights
/// (channels rounded up to eight) is evaluated by the model itself.
#[derive(Clone, Debug)]
pub struct HostModel<'a> {
    model: ConstraintModel<'a>,
    decoded: Decoded,
    /// The lanes [`HostModel::new`] found (or the portable ones).
    lanes: Lanes,
}

/// The vector lanes the host kernels may use beyond the portable ones: AVX2 and AVX-512 where
/// [`Lanes::detect`] found them (x86-64). The one place that chooses between the AVX-512 kernels
/// (`host_avx512.rs`: int8 one state and batches), the AVX2 ones (`host_avx2.rs`) and the portable
/// ones, for `HostModel` (asked once, when built) and for [`ConstraintModel::is_feasible_batch`]
/// (asked per call).
#[derive(Clone, Copy, Debug)]
pub(super) struct Lanes {
    #[cfg(target_arch = "x86_64")]
    avx2: Option<pulp::x86::V3>,
    /// AVX-512 (F, BW, DQ, VL; never without `avx2`): the int8 batch's sixteen-state lanes.
    #[cfg(target_arch = "x86_64")]
    avx512: Option<pulp::x86::V4>,
    /// NEON through pulp (AArch64): the int8 one-state kernel of the point robots' shape.
    #[cfg(target_arch = "aarch64")]
    neon: Option<pulp::aarch64::Neon>,
}

impl Lanes {
    /// The widest lanes this processor has.
    pub(super) fn detect() -> Self {
        Lanes {
            #[cfg(target_arch = "x86_64")]
            avx2: pulp::x86::V3::try_new(),
            #[cfg(target_arch = "x86_64")]
            avx512: pulp::x86::V4::try_new(),
            #[cfg(target_arch = "aarch64")]
            neon: pulp::aarch64::Neon::try_new(),
        }
    }

    /// The lanes every processor of the architecture has (SSE2, NEON).
    fn portable() -> Self {
        Lanes {
            #[cfg(target_arch = "x86_64")]
            avx2: None,
            #[cfg(target_arch = "x86_64")]
            avx512: None,
            #[cfg(target_arch = "aarch64")]
            neon: None,
        }
    }

    /// Which these are.
    fn kind(self) -> HostLanes {
        #[cfg(target_arch = "x86_64")]
        if self.avx512.is_some() {
            return HostLanes::Avx512;
        }
        #[cfg(target_arch = "x86_64")]
        if self.avx2.is_some() {
            return HostLanes::Avx2;
        }
        #[cfg(target_arch = "aarch64")]
        if self.neon.is_some() {
            return HostLanes::Neon;
        }
        HostLanes::Portable
    }

    /// The lanes of `kind`, if this processor has them.
    fn of_kind(kind: HostLanes) -> Option<Self> {
        let found = Lanes::detect();
        #[cfg(target_arch = "x86_64")]
        let found = match kind {
            HostLanes::Portable => Lanes::portable(),
            HostLanes::Avx2 => Lanes {
                avx512: None,
                ..found
            },
            HostLanes::Avx512 | HostLanes::Neon => found,
        };
        #[cfg(target_arch = "aarch64")]
        let found = match kind {
            HostLanes::Portable => Lanes::portable(),
            _ => found,
        };
        (found.kind() == kind).then_some(found)
    }

    /// The output accumulator of the int8 table `t` of `m` for a (validated) state.
    #[inline(always)]
    fn int8_accumulator(self, t: &Table, m: &ConstraintModel<'_>, state: &[f32]) -> i32 {
        #[cfg(target_arch = "x86_64")]
        if let (Some(simd), Some(wide)) = (self.avx512, t.wide.as_ref()) {
            return simd.vectorize(avx512::OneState {
                simd,
                wide,
                table: t,
                state,
            });
        }
        #[cfg(target_arch = "x86_64")]
        if let Some(simd) = self.avx2 {
            return simd.vectorize(avx2::OneState {
                simd,
                table: t,
                model: m,
                state,
            });
        }
        #[cfg(target_arch = "aarch64")]
        if let (Some(simd), Some(net)) = (self.neon, t.neon.as_ref()) {
            return simd.vectorize(neon::OneState {
                simd,
                net,
                table: t,
                state,
            });
        }
        t.accumulator(m.input_pairs(state))
    }

    /// The logit of the f32 table `t` of `m` for a (validated) state.
    #[inline(always)]
    fn f32_logit(self, t: &F32Table, m: &ConstraintModel<'_>, state: &[f32]) -> f32 {
        #[cfg(target_arch = "x86_64")]
        if let Some(simd) = self.avx2 {
            let one = avx2::OneState {
                simd,
                table: t,
                model: m,
                state,
            };
            if let Some(l) = simd.vectorize(one) {
                return l;
            }
        }
        t.logit(m.f32_inputs(state))
    }

    /// The int8 verdicts of `states` (lengths checked) with the states in vector lanes.
    fn int8_batch(self, t: &Table, m: &ConstraintModel<'_>, states: &[f32], out: &mut [bool]) {
        #[cfg(target_arch = "x86_64")]
        if let Some(simd) = self.avx512 {
            let batch = avx512::Batch {
                simd,
                table: t,
                model: m,
                states,
                out,
            };
            return simd.vectorize(batch);
        }
        #[cfg(target_arch = "x86_64")]
        if let Some(simd) = self.avx2 {
            let batch = avx2::Batch {
                simd,
                table: t,
                model: m,
                states,
                out,
            };
            return simd.vectorize(batch);
        }
        // AArch64: the NEON one-state kernel state by state (4 MACs an instruction already; the
        // portable lanes' batch executes about twice its instructions per state).
        #[cfg(target_arch = "aarch64")]
        if self.neon.is_some() && t.neon.is_some() {
            let n = m.state_dim.max(1);
            for (o, state) in out.iter_mut().zip(states.chunks_exact(n)) {
                *o = state.iter().all(|&v| kernel::finite(v))
                    && self.int8_accumulator(t, m, state) >= t.threshold;
            }
            return;
        }
        m.lanes_batch(t, states, out);
    }

    /// The f32 verdicts of `states` (lengths checked) with the states in vector lanes.
    fn f32_batch(self, m: &ConstraintModel<'_>, states: &[f32], out: &mut [bool]) {
        #[cfg(target_arch = "x86_64")]
        if let Some(simd) = self.avx2 {
            let batch = avx2::Batch {
                simd,
                table: &avx2::F32InPlace,
                model: m,
                states,
                out,
            };
            return simd.vectorize(batch);
        }
        m.f32_batch_portable(states, out);
    }
}

/// The vector lanes a [`HostModel`] computes with ([`HostModel::lanes`]).
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HostLanes {
    /// Lanes every x86-64 (SSE2) or AArch64 (NEON) processor has.
    Portable,
    /// 256-bit AVX2 lanes, found at run time (x86-64).
    Avx2,
    /// AVX-512 (F, BW, DQ, VL), found at run time (x86-64): the int8 batch in 512-bit lanes,
    /// everything else in AVX2's.
    Avx512,
    /// NEON, found at run time (AArch64): the int8 one-state kernel of the point robots' shape
    /// (two hidden layers of ≤ 16 channels) in NEON lanes, for one state and state by state for a
    /// batch; everything else in the portable lanes.
    Neon,
}

impl HostLanes {
    /// Every kind, narrowest first: what [`HostModel::with_host_lanes`] takes to compare or time
    /// the kinds a processor has (the others give `None`).
    pub const ALL: [HostLanes; 4] = [
        HostLanes::Portable,
        HostLanes::Avx2,
        HostLanes::Avx512,
        HostLanes::Neon,
    ];
}

/// What [`HostModel::new`] decoded.
// The tables are inline on purpose (no allocator in this crate); a `HostModel` is built once and kept.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
enum Decoded {
    Int8(Table),
    F32(F32Table),
    /// An f32 network too large for [`F32Table`].
    None,
}

/// f32 weights a [`HostModel`] decodes at most (transposed, channels rounded up to eight).
pub const HOST_F32_CAPACITY: usize = MAX_LAYERS * MAX_LAYER_PAIRS;

/// A decoded f32 network: per layer the weights of eight channels side by side, input by input, the
/// biases, the slope.
#[derive(Clone, Debug)]
struct F32Table {
    layers: usize,
    /// `in_dim[l]`, and `out_dim` rounded up to eight.
    in_dim: [usize; MAX_LAYERS],
    out_pad: [usize; MAX_LAYERS],
    slope: [f32; MAX_LAYERS],
    /// Weight `(c, i)` of layer `l` at `weight_at[l] + ((c/8)·in_dim[l] + i)·8 + c % 8` (per vector of
    /// eight channels its inputs' weights in a row), bias `c` at `bias_at[l] + c`.
    weight_at: [usize; MAX_LAYERS],
    bias_at: [usize; MAX_LAYERS],
    weights: [f32; HOST_F32_CAPACITY],
    bias: [f32; MAX_LAYERS * MAX_WIDTH],
}

impl F32Table {
    /// Decodes the f32 network of `m`, or `None` when it has more than [`HOST_F32_CAPACITY`] weights.
    fn new(m: &ConstraintModel<'_>) -> Option<Self> {
        let mut t = F32Table {
            layers: m.layer_count.min(MAX_LAYERS),
            in_dim: [0; MAX_LAYERS],
            out_pad: [0; MAX_LAYERS],
            slope: [0.0; MAX_LAYERS],
            weight_at: [0; MAX_LAYERS],
            bias_at: [0; MAX_LAYERS],
            weights: [0.0; HOST_F32_CAPACITY],
            bias: [0.0; MAX_LAYERS * MAX_WIDTH],
        };
        let (mut w_at, mut b_at) = (0, 0);
        for (l, v) in m.layers.iter().take(t.layers).enumerate() {
            let (n, out) = (v.in_dim.clamp(1, MAX_WIDTH), v.out_dim.min(MAX_WIDTH));
            let pad = out.next_multiple_of(LANES);
            if w_at + n * pad > HOST_F32_CAPACITY {
                return None;
            }
            for o in 0..out {
                for i in 0..n {
                    // Channel vector `o / 8`: its `n` inputs' eight weights in a row.
                    let at = w_at + ((o / LANES) * n + i) * LANES + o % LANES;
                    if let Some(w) = t.weights.get_mut(at) {
                        *w = f32_at(v.weights, 4 * (o * n + i));
                    }
                }
                if let Some(b) = t.bias.get_mut(b_at + o) {
                    *b = f32_at(v.channels, 4 * o);
                }
            }
            (t.in_dim[l], t.out_pad[l], t.slope[l]) = (n, pad, v.activation.negative_slope());
            (t.weight_at[l], t.bias_at[l]) = (w_at, b_at);
            w_at += n * pad;
            b_at += pad;
        }
        Some(t)
    }

    /// The logit for the normalised inputs `x`: per layer eight channels per vector, each lane the
    /// IEEE operations of [`dot_in_order`] in its order, then the bias and the activation.
    #[inline(always)]
    fn logit(&self, inputs: [f32; MAX_WIDTH]) -> f32 {
        // Two activation vectors used in turn: a layer reads the first `in_dim` entries of one and
        // writes the first `⌈out_dim⌉₄` of the other.
        let (mut front, mut back) = (inputs, [0.0f32; MAX_WIDTH]);
        let (mut x, mut y) = (&mut front, &mut back);
        for l in 0..self.layers {
            let (n, pad) = (at(&self.in_dim, l), at(&self.out_pad, l));
            let (w_at, b_at, slope) = (
                at(&self.weight_at, l),
                at(&self.bias_at, l),
                at(&self.slope, l),
            );
            let x_in = x.split_at(n.min(MAX_WIDTH)).0;
            for (v, yv) in y
                .as_chunks_mut::<LANES>()
                .0
                .iter_mut()
                .enumerate()
                .take(pad / LANES)
            {
                // Channel vector `v`'s weights, input by input.
                let at = w_at + v * n * LANES;
                let wv = self.weights.get(at..at + n * LANES).unwrap_or(&[]);
                let (wv, _) = wv.as_chunks::<LANES>();
                let sum = dot_in_order(wv, x_in, |w, &xi| f32x8::from(*w) * f32x8::splat(xi));
                let z = sum + f32x8::from(eight(&self.bias, b_at + LANES * v));
                *yv = z
                    .simd_ge(f32x8::ZERO)
                    .select(z, z * f32x8::splat(slope))
                    .to_array();
            }
            core::mem::swap(&mut x, &mut y);
        }
        x[0]
    }
}

/// The decoded int8 network: per hidden layer and channel its bias, multiplier and weight pairs; the
/// output layer's weight pairs and bias.
#[derive(Clone, Debug)]
struct Table {
    /// `pairs[l]`: layer `l`'s input pairs `⌈in_dim/2⌉`; `channels[l]`: `⌈out_dim⌉₈`.
    pairs: [usize; MAX_LAYERS],
    channels: [usize; MAX_LAYERS],
    sigma: [i32; MAX_LAYERS],
    /// Where layer `l`'s channels start in `bias`/`mult` and its weight pairs in `weights`.
    channel_at: [usize; MAX_LAYERS],
    weight_at: [usize; MAX_LAYERS],
    bias: [i32; MAX_LAYERS * MAX_SCRATCH],
    mult: [i32; MAX_LAYERS * MAX_SCRATCH],
    /// Every hidden multiplier and slope in short form ([`kernel::Short`], as this crate's quantiser
    /// writes them) with a shift `s ≤ 22`, or `None` (a file of an earlier encoder): per channel
    /// `m8`, `2^s` and `s + 1` (beside `mult`), per layer the same of the doubled slope `2·σ8`. The
    /// AVX-512 batch then requantises with 32-bit multiplies ([`ShortTable`]).
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    short: Option<ShortTable>,
    /// Pair `p` of channel `c` of layer `l` at `weight_at[l] + ((c/8)·pairs[l] + p)·8 + c % 8`: per vector
    /// of eight channels its input pairs in a row.
    weights: [u32; MAX_LAYERS * MAX_LAYER_PAIRS],
    hidden: usize,
    out_pairs: usize,
    out_weights: [u32; MAX_PAIRS],
    /// The first eight output weight pairs in the lane order the AVX2 kernel packs activations in
    /// (x86-64: `out_packed[PACKED[p]] = out_weights[p]`).
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    out_packed: [u32; LANES],
    out_bias: i32,
    threshold: i32,
    /// Up to four inputs' quantisation, decoded: the state entry each reads and `(a, b)` of
    /// `t = s·a + b` (`inputs` is their count; more inputs leave these unused).
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    inputs: usize,
    input_index: [usize; 4],
    input_a: [f32; 4],
    input_b: [f32; 4],
    /// The network laid out for one state in AVX-512 lanes, where [`HostModel`] found AVX-512 and
    /// the shape fits (`None` in a table decoded for a batch).
    #[cfg(target_arch = "x86_64")]
    wide: Option<avx512::Wide>,
    /// The network laid out for one state in NEON lanes, where [`HostModel`] found NEON and the
    /// shape fits.
    #[cfg(target_arch = "aarch64")]
    neon: Option<neon::NeonNet>,
}

/// [`Table::short`]: the short forms of a table's multipliers (at the indices of `Table::mult`) and
/// slopes, each as `(m8, 2^s, s + 1)`: [`kernel::mul_round_short`]`(a, q)` is then
/// `(a·m8 + 2^s) >> (s + 1)` (the floors of `((a·m8 >> s) + 1) >> 1` merged), which does not wrap for
/// `s ≤ 22`: `|a·m8| < 255·2^23 < 2^31 − 2^23` for an accumulator, `|t·2σ8| < 510·2^22` for the slope.
#[derive(Clone, Debug)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
struct ShortTable {
    m8: [i32; MAX_LAYERS * MAX_SCRATCH],
    half: [i32; MAX_LAYERS * MAX_SCRATCH],
    shift: [i32; MAX_LAYERS * MAX_SCRATCH],
    /// Per layer `(2·σ8, 2^s, s + 1)` of its slope's short form.
    neg: [(i32, i32, i32); MAX_LAYERS],
}

/// The largest shift [`ShortTable`] takes (see there).
const SHORT_SHIFT_MAX: u8 = 22;

impl ShortTable {
    /// The short forms of `t`'s multipliers and slopes, or `None` if one has more than 8 significant
    /// bits or a shift above [`SHORT_SHIFT_MAX`].
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    fn of(t: &Table) -> Option<ShortTable> {
        let mut short = ShortTable {
            m8: [0; MAX_LAYERS * MAX_SCRATCH],
            half: [0; MAX_LAYERS * MAX_SCRATCH],
            shift: [0; MAX_LAYERS * MAX_SCRATCH],
            neg: [(0, 0, 0); MAX_LAYERS],
        };
        let form = |q: kernel::Short, m8: i32| {
            (q.s <= SHORT_SHIFT_MAX).then_some((m8, 1 << q.s, i32::from(q.s) + 1))
        };
        let slots = short
            .m8
            .iter_mut()
            .zip(&mut short.half)
            .zip(&mut short.shift);
        // The hidden layers' channels, which lie back to back from 0 (the rest of `mult` is unused).
        let used: usize = t.channels.iter().take(t.hidden).sum();
        for (((m8, half), shift), &m) in slots.zip(&t.mult).take(used) {
            let q = kernel::Short::of(m)?;
            (*m8, *half, *shift) = form(q, i32::from(q.m8))?;
        }
        for (neg, &sigma) in short.neg.iter_mut().zip(&t.sigma).take(t.hidden) {
            let q = kernel::Short::of_sigma(sigma)?;
            *neg = form(q, 2 * i32::from(q.m8))?;
        }
        Some(short)
    }
}

/// Two i16 in one u32 lane: `lo` in the low half.
#[inline(always)]
fn pack(lo: i32, hi: i32) -> u32 {
    u32::from(lo as u16) | (u32::from(hi as u16) << 16)
}

/// `v[i]`, or the default past the end.
#[inline(always)]
fn at<T: Copy + Default>(v: &[T], i: usize) -> T {
    v.get(i).copied().unwrap_or_default()
}

/// Eight consecutive entries of `v` from `i` (zeros past the end).
#[inline(always)]
fn eight<T: Copy + Default>(v: &[T], i: usize) -> [T; LANES] {
    match v.get(i..i + LANES).and_then(|s| s.first_chunk::<LANES>()) {
        Some(&e) => e,
        None => [T::default(); LANES],
    }
}

impl Table {
    /// Decodes the int8 network of `m` (the layout of `FORMAT.md`, "Layer").
    fn new(m: &ConstraintModel<'_>) -> Self {
        let mut t = Table {
            pairs: [0; MAX_LAYERS],
            channels: [0; MAX_LAYERS],
            sigma: [0; MAX_LAYERS],
            channel_at: [0; MAX_LAYERS],
            weight_at: [0; MAX_LAYERS],
            bias: [0; MAX_LAYERS * MAX_SCRATCH],
            mult: [0; MAX_LAYERS * MAX_SCRATCH],
            short: None,
            weights: [0; MAX_LAYERS * MAX_LAYER_PAIRS],
            hidden: m.layer_count.saturating_sub(1),
            out_pairs: 0,
            out_weights: [0; MAX_PAIRS],
            out_packed: [0; LANES],
            out_bias: 0,
            threshold: m.threshold_int,
            inputs: m.inputs.len(),
            input_index: [0; 4],
            input_a: [0.0; 4],
            // Inputs past the model's: `t = 0·s + 1024.5` quantises to 0 (and their weights are 0).
            input_b: [1024.5; 4],
            #[cfg(target_arch = "x86_64")]
            wide: None,
            #[cfg(target_arch = "aarch64")]
            neon: None,
        };
        let (coeffs, _) = m.input_quant.as_chunks::<8>();
        for (j, (&idx, ab)) in m.inputs.iter().zip(coeffs).enumerate().take(4) {
            t.input_index[j] = usize::from(idx);
            (t.input_a[j], t.input_b[j]) = (f32_at(ab, 0), f32_at(ab, 4));
        }
        let (mut c_at, mut w_at) = (0, 0);
        for (l, v) in m.layers.iter().take(t.hidden).enumerate() {
            let pairs = v.in_dim.div_ceil(2).min(MAX_PAIRS);
            // Channels past `out_dim` (up to a multiple of 8) have no weights, bias or multiplier: 0.
            let channels = v.out_dim.next_multiple_of(LANES).min(MAX_SCRATCH);
            // Per group of four channels: `pairs` blocks of four words, and one 32-byte record.
            let (blocks, _) = v.weights.as_chunks::<16>();
            let (records, _) = v.channels.as_chunks::<32>();
            for c in 0..v.out_dim.min(channels) {
                let (g, k) = (c / 4, c % 4);
                let rec = records.get(g).map_or(&[0u8; 32][..], |r| &r[..]);
                let (b0, b1) = pair_biases(rec, k / 2);
                if let (Some(b), Some(mu)) = (t.bias.get_mut(c_at + c), t.mult.get_mut(c_at + c)) {
                    *b = if k % 2 == 0 { b0 } else { b1 } as i32;
                    *mu = i32_at(rec, 16 + 4 * k);
                }
                for p in 0..pairs {
                    // The words `W₀₁(i), W₂₃(i), W₀₁(i+1), W₂₃(i+1)`; the channel's weight is half `k % 2`.
                    let block = blocks.get(g * pairs + p).copied().unwrap_or([0; 16]);
                    let w = |j: usize| {
                        let (lo, hi) = kernel::split_word(i32_at(&block, 4 * (2 * j + k / 2)));
                        if k % 2 == 0 {
                            lo
                        } else {
                            hi
                        }
                    };
                    if let Some(slot) = t.weights.get_mut(w_at + slot_of(c, p, pairs)) {
                        *slot = pack(w(0), w(1));
                    }
                }
            }
            (t.pairs[l], t.channels[l], t.sigma[l]) = (pairs, channels, v.sigma);
            (t.channel_at[l], t.weight_at[l]) = (c_at, w_at);
            c_at += channels;
            w_at += channels * pairs;
        }
        let last = &m.layers[t.hidden.min(MAX_LAYERS - 1)];
        t.out_pairs = last.in_dim.div_ceil(2).min(MAX_PAIRS);
        let w = |i: usize| last.weights.get(i).map_or(0, |&b| i32::from(b as i8));
        for (p, slot) in t.out_weights.iter_mut().take(t.out_pairs).enumerate() {
            *slot = pack(w(2 * p), w(2 * p + 1));
        }
        t.out_bias = last.bias;
        #[cfg(target_arch = "x86_64")]
        for (p, &lane) in avx2::PACKED.iter().enumerate() {
            if let Some(slot) = t.out_packed.get_mut(lane) {
                *slot = at(&t.out_weights, p);
            }
        }
        // Only the AVX-512 batch (x86-64) requantises with the short forms.
        #[cfg(target_arch = "x86_64")]
        {
            t.short = ShortTable::of(&t);
        }
        t
    }

    /// Layer `l`'s shape and place: `(pairs, channels, channel_at, weight_at, sigma)`.
    #[inline(always)]
    fn layer(&self, l: usize) -> (usize, usize, usize, usize, i32) {
        (
            at(&self.pairs, l),
            at(&self.channels, l),
            at(&self.channel_at, l),
            at(&self.weight_at, l),
            at(&self.sigma, l),
        )
    }

    /// The output accumulator of one state whose quantised inputs are the pairs `x`.
    #[inline(always)]
    fn accumulator(&self, mut x: [u32; MAX_PAIRS]) -> i32 {
        for l in 0..self.hidden.min(MAX_LAYERS) {
            let (pairs, channels, c_at, w_at, sigma) = self.layer(l);
            let mut y = [0u32; MAX_PAIRS];
            // Eight channels per pass; their outputs are four pairs of the next layer's inputs.
            for (k, yk) in y.as_chunks_mut::<4>().0.iter_mut().enumerate() {
                let c = LANES * k;
                if c >= channels {
                    break;
                }
                let mut acc = i32x8::from(eight(&self.bias, c_at + c));
                // This vector's weights, pair by pair.
                let at = w_at + k * pairs * LANES;
                let row = self.weights.get(at..at + pairs * LANES).unwrap_or(&[]);
                for (w, &xp) in row.as_chunks::<LANES>().0.iter().zip(&x) {
                    let w: i16x16 = bytemuck::cast(*w);
                    acc += w.dot(bytemuck::cast(i32x8::splat(xp as i32)));
                }
                let m = i32x8::from(eight(&self.mult, c_at + c));
                *yk = bytemuck::cast(kernel::requantise_lanes(acc, m, sigma));
            }
            x = y;
        }
        let mut acc = self.out_bias;
        for (&xp, &w) in x.iter().zip(&self.out_weights).take(self.out_pairs) {
            let (x0, x1, w0, w1) = (xp as i16, (xp >> 16) as i16, w as i16, (w >> 16) as i16);
            acc = acc.wrapping_add(i32::from(x0) * i32::from(w0) + i32::from(x1) * i32::from(w1));
        }
        acc
    }

    /// The weight pairs of channel `c`'s vector of eight channels in the layer at `w_at` (with
    /// `pairs` input pairs), pair by pair: entry `c % 8` of each is `c`'s.
    #[inline(always)]
    fn vector_row(&self, w_at: usize, c: usize, pairs: usize) -> &[[u32; LANES]] {
        let at = w_at + (c / LANES) * pairs * LANES;
        let row = self.weights.get(at..at + pairs * LANES).unwrap_or(&[]);
        row.as_chunks::<LANES>().0
    }

    /// Hidden layer `l` for eight states: `x` and `y` hold per pair one lane per state.
    #[inline(always)]
    fn lanes_layer(&self, l: usize, x: &[i32x8; MAX_PAIRS], y: &mut [i32x8; MAX_PAIRS]) {
        let (pairs, channels, c_at, w_at, sigma) = self.layer(l);
        let x = x.split_at(pairs.min(MAX_PAIRS)).0;
        for (o, yo) in y.iter_mut().enumerate().take(channels / 2) {
            let (c0, c1) = (2 * o, 2 * o + 1);
            let (mut a0, mut a1) = (
                i32x8::splat(at(&self.bias, c_at + c0)),
                i32x8::splat(at(&self.bias, c_at + c1)),
            );
            let (j0, j1) = (c0 % LANES, c1 % LANES);
            for (w, xp) in self.vector_row(w_at, c0, pairs).iter().zip(x) {
                a0 += dot(*xp, w[j0]);
                a1 += dot(*xp, w[j1]);
            }
            let m = |c: usize| i32x8::splat(at(&self.mult, c_at + c));
            let y0 = kernel::requantise_lanes(a0, m(c0), sigma).to_array();
            let y1 = kernel::requantise_lanes(a1, m(c1), sigma).to_array();
            // Lane `s`: the pair `[y0[s], y1[s]]` (two unpacks).
            let pairs: [i16; 2 * LANES] =
                core::array::from_fn(|j| if j % 2 == 0 { y0[j / 2] } else { y1[j / 2] });
            *yo = bytemuck::cast(i16x16::from(pairs));
        }
    }
}

/// A [`FixedLayer`] of no channels (a placeholder).
#[cfg(target_arch = "x86_64")]
pub(super) const EMPTY_FIXED: FixedLayer<'static> = FixedLayer {
    rows: &[],
    bias: &[],
    mult: &[],
    sigma: 0,
    short: None,
};

#[cfg(target_arch = "x86_64")]
/// A hidden layer of `P` input pairs and `V` vectors of eight channels, as slices of exactly its
/// lengths (so that unrolled reads need no index checks).
#[derive(Clone, Copy)]
pub(super) struct FixedLayer<'t> {
    /// `V · P` rows of eight weight pairs: vector `v`'s pair `p` at `v · P + p`.
    pub rows: &'t [[u32; LANES]],
    /// `V` vectors of biases and of multipliers.
    pub bias: &'t [[i32; LANES]],
    pub mult: &'t [[i32; LANES]],
    /// The LeakyReLU slope in fixed point.
    pub sigma: i32,
    /// The multipliers' and the slope's short forms ([`Table::short`]): `V` vectors of `m8` and of
    /// shifts, and `(2·σ8, s)`.
    pub short: Option<ShortFixed<'t>>,
}

/// A [`FixedLayer`]'s requantisation in short form ([`ShortTable`]: `(m8, 2^s, s + 1)` per channel
/// and for the doubled slope).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug)]
pub(super) struct ShortFixed<'t> {
    pub m8: &'t [[i32; LANES]],
    pub half: &'t [[i32; LANES]],
    pub shift: &'t [[i32; LANES]],
    pub neg: (i32, i32, i32),
}

#[cfg(target_arch = "x86_64")]
impl Table {
    /// Layer `l` as a [`FixedLayer`] of `P` pairs and `V` vectors (`None` if the table is shorter,
    /// which a layer of that shape never is).
    #[inline(always)]
    pub(super) fn fixed_layer<const P: usize, const V: usize>(
        &self,
        l: usize,
    ) -> Option<FixedLayer<'_>> {
        self.layer_slices(l, P, V)
    }

    /// Layer `l` as a [`FixedLayer`] of `pairs` input pairs and `vectors` vectors of eight channels
    /// (`None` if the table is shorter).
    #[inline(always)]
    pub(super) fn layer_slices(
        &self,
        l: usize,
        pairs: usize,
        vectors: usize,
    ) -> Option<FixedLayer<'_>> {
        let (_, _, c_at, w_at, sigma) = self.layer(l);
        let rows = self.weights.get(w_at..w_at + vectors * pairs * LANES)?;
        let bias = self.bias.get(c_at..c_at + vectors * LANES)?;
        let mult = self.mult.get(c_at..c_at + vectors * LANES)?;
        let short = self.short.as_ref().and_then(|t| {
            let range = c_at..c_at + vectors * LANES;
            Some(ShortFixed {
                m8: t.m8.get(range.clone())?.as_chunks::<LANES>().0,
                half: t.half.get(range.clone())?.as_chunks::<LANES>().0,
                shift: t.shift.get(range)?.as_chunks::<LANES>().0,
                neg: *t.neg.get(l)?,
            })
        });
        Some(FixedLayer {
            rows: rows.as_chunks::<LANES>().0,
            bias: bias.as_chunks::<LANES>().0,
            mult: mult.as_chunks::<LANES>().0,
            sigma,
            short,
        })
    }
}

/// Where a layer's table holds pair `p` of channel `c` ([`Table::weights`]).
#[inline(always)]
fn slot_of(c: usize, p: usize, pairs: usize) -> usize {
    ((c / LANES) * pairs + p) * LANES + c % LANES
}

/// Two exact int8 MACs per lane: `x` holds an i16 pair per lane, `w` the weight pair of every lane.
#[inline(always)]
fn dot(x: i32x8, w: u32) -> i32x8 {
    let x: i16x16 = bytemuck::cast(x);
    x.dot(bytemuck::cast(i32x8::splat(w as i32)))
}

impl<'a> HostModel<'a> {
    /// Decodes `model`'s network for the host (a copy of the model is kept: it borrows the same
    /// file bytes), with the widest lanes the processor has ([`HostModel::lanes`]).
    pub fn new(model: &ConstraintModel<'a>) -> Self {
        Self::with_lanes(model, Lanes::detect())
    }

    /// [`HostModel::new`] with the lanes every processor of the architecture has (SSE2, NEON): the
    /// same verdicts, for comparing the paths or timing them.
    pub fn portable(model: &ConstraintModel<'a>) -> Self {
        Self::with_lanes(model, Lanes::portable())
    }

    /// [`HostModel::new`] with the lanes `kind` (for comparing the paths or timing them), or `None`
    /// if this processor does not have them. `HostLanes::Portable` is [`HostModel::portable`].
    pub fn with_host_lanes(model: &ConstraintModel<'a>, kind: HostLanes) -> Option<Self> {
        Lanes::of_kind(kind).map(|lanes| Self::with_lanes(model, lanes))
    }

    fn with_lanes(model: &ConstraintModel<'a>, lanes: Lanes) -> Self {
        let decoded = match model.kind {
            ModelKind::Int8 => {
                #[allow(unused_mut)]
                let mut t = Table::new(model);
                #[cfg(target_arch = "x86_64")]
                if lanes.avx512.is_some() {
                    t.wide = avx512::Wide::new(&t);
                }
                #[cfg(target_arch = "aarch64")]
                if lanes.neon.is_some() {
                    t.neon = neon::NeonNet::new(&t);
                }
                Decoded::Int8(t)
            }
            ModelKind::F32 => F32Table::new(model).map_or(Decoded::None, Decoded::F32),
        };
        HostModel {
            decoded,
            model: model.clone(),
            lanes,
        }
    }

    /// The lanes this model computes with.
    pub fn lanes(&self) -> HostLanes {
        self.lanes.kind()
    }

    /// The model this was built from.
    pub fn model(&self) -> &ConstraintModel<'a> {
        &self.model
    }

    /// [`ConstraintModel::is_feasible`]: the same verdict.
    #[inline]
    pub fn is_feasible(&self, state: &[f32]) -> bool {
        matches!(self.check(state), Ok(true))
    }

    /// [`ConstraintModel::check`]: the same result.
    #[inline]
    pub fn check(&self, state: &[f32]) -> Result<bool, StateError> {
        match &self.decoded {
            Decoded::Int8(t) => {
                self.model.validate_state(state)?;
                Ok(self.lanes.int8_accumulator(t, &self.model, state) >= t.threshold)
            }
            Decoded::F32(t) => self
                .f32_table_logit(t, state)
                .map(|l| is_feasible_logit(l, self.model.logit_threshold)),
            Decoded::None => self.model.check(state),
        }
    }

    /// [`ConstraintModel::logit`]: the same value, bit for bit (int8: the output accumulator times
    /// the logit scale).
    pub fn logit(&self, state: &[f32]) -> Result<f32, StateError> {
        match &self.decoded {
            Decoded::Int8(t) => {
                self.model.validate_state(state)?;
                let acc = self.lanes.int8_accumulator(t, &self.model, state);
                Ok(acc as f32 * self.model.logit_scale)
            }
            Decoded::F32(t) => self.f32_table_logit(t, state),
            Decoded::None => self.model.logit(state),
        }
    }

    /// The logit of the decoded f32 network `t` ([`HostModel::logit`]'s f32 case).
    #[inline(always)]
    fn f32_table_logit(&self, t: &F32Table, state: &[f32]) -> Result<f32, StateError> {
        self.model.validate_state(state)?;
        let l = self.lanes.f32_logit(t, &self.model, state);
        if l.is_finite() {
            Ok(l)
        } else {
            Err(StateError::Overflow)
        }
    }

    /// [`ConstraintModel::is_feasible_batch`]: the same verdicts and errors, eight states per pass.
    pub fn is_feasible_batch(&self, states: &[f32], out: &mut [bool]) -> Result<(), StateError> {
        self.model.check_batch_lengths(states, out)?;
        match &self.decoded {
            Decoded::Int8(t) => self.lanes.int8_batch(t, &self.model, states, out),
            Decoded::F32(_) | Decoded::None => {
                if !self.model.lanes_batch_with(states, out, self.lanes) {
                    return self.model.is_feasible_batch(states, out);
                }
            }
        }
        Ok(())
    }
}

impl ConstraintModel<'_> {
    /// The verdicts of `states` (`out.len()` states of `state_dim` entries, row-major, lengths
    /// checked) with the states in `lanes`' vector lanes, eight at a time; `false`, nothing written,
    /// for batches too small to gain from it. int8: a table decoded for the call
    /// ([`MIN_LANE_BATCH`] states or more). f32 ([`MIN_F32_LANE_BATCH`] or more): the weights read in
    /// place, one broadcast per weight and pass, every lane [`dot_in_order`]'s IEEE operations in
    /// its order (eight partial sums over the blocks of eight products, combined as there, then the
    /// remaining products), then the bias and the activation, so each verdict is the one-state
    /// verdict, bit for bit; a state whose logit is not finite, or with a non-finite entry, is
    /// infeasible.
    pub(super) fn lanes_batch_with(&self, states: &[f32], out: &mut [bool], lanes: Lanes) -> bool {
        match self.kind {
            ModelKind::Int8 if out.len() >= MIN_LANE_BATCH => {
                lanes.int8_batch(&Table::new(self), self, states, out)
            }
            ModelKind::F32 if out.len() >= MIN_F32_LANE_BATCH => lanes.f32_batch(self, states, out),
            _ => return false,
        }
        true
    }

    /// Verdict `k` of an f32 batch from its logit `l`: finite, feasible at the threshold, and the
    /// state's entries finite.
    #[inline(always)]
    pub(super) fn f32_batch_verdict(&self, states: &[f32], k: usize, l: f32) -> bool {
        let n = self.state_dim.max(1);
        let state = states.get(k * n..k * n + n).unwrap_or(&[]);
        l.is_finite()
            && is_feasible_logit(l, self.logit_threshold)
            && state.iter().all(|&v| kernel::finite(v))
    }

    /// The f32 batch in the lanes every processor of the architecture has.
    pub(super) fn f32_batch_portable(&self, states: &[f32], out: &mut [bool]) {
        self.f32_portable_logits(states, out.len(), |k, l| {
            if let Some(o) = out.get_mut(k) {
                *o = self.f32_batch_verdict(states, k, l);
            }
        });
    }

    /// The f32 logits of the first `count` of `states`, eight states per pass, handed to
    /// `each(k, logit)` (see [`ConstraintModel::lanes_batch_with`]).
    fn f32_portable_logits(&self, states: &[f32], count: usize, mut each: impl FnMut(usize, f32)) {
        let n = self.state_dim.max(1);
        let (norm, _) = self.normalisation.as_chunks::<8>();
        let (mut front, mut back) = ([f32x8::ZERO; MAX_WIDTH], [f32x8::ZERO; MAX_WIDTH]);
        for (c, chunk) in states
            .chunks(LANES * n)
            .enumerate()
            .take(count.div_ceil(LANES))
        {
            let (mut x, mut y) = (&mut front, &mut back);
            for (xj, (&idx, ms)) in x.iter_mut().zip(self.inputs.iter().zip(norm)) {
                let lane = |s: usize| normalised_entry(chunk.get(s * n..).unwrap_or(&[]), idx, ms);
                *xj = f32x8::from(core::array::from_fn::<f32, LANES, _>(lane));
            }
            for layer in self.layers.iter().take(self.layer_count) {
                let k = layer.in_dim.clamp(1, MAX_WIDTH);
                let slope = layer.activation.negative_slope();
                let (rows, _) = layer.weights.as_chunks::<4>();
                let (biases, _) = layer.channels.as_chunks::<4>();
                for (o, (yo, bias)) in y.iter_mut().zip(biases).enumerate() {
                    let row = rows.get(o * k..o * k + k).unwrap_or(&[]);
                    let dot = dot_in_order(row, x.split_at(k).0, |w, x| {
                        f32x8::splat(f32::from_le_bytes(*w)) * *x
                    });
                    let z = dot + f32x8::splat(f32::from_le_bytes(*bias));
                    *yo = z.simd_ge(f32x8::ZERO).select(z, z * f32x8::splat(slope));
                }
                core::mem::swap(&mut x, &mut y);
            }
            for (s, &l) in x[0].to_array().iter().enumerate() {
                let k = c * LANES + s;
                if k < count {
                    each(k, l);
                }
            }
        }
    }
}

impl ConstraintModel<'_> {
    /// The quantised inputs of one state as pairs (the second of an odd count is 0).
    #[inline(always)]
    fn input_pairs(&self, state: &[f32]) -> [u32; MAX_PAIRS] {
        let mut x = [0u32; MAX_PAIRS];
        for (p, xp) in x.iter_mut().enumerate().take(self.inputs.len().div_ceil(2)) {
            *xp = self.input_pair(state, p);
        }
        x
    }

    /// Pair `p` of the quantised inputs of one state (0 for inputs past the model's).
    #[inline(always)]
    fn input_pair(&self, state: &[f32], p: usize) -> u32 {
        let (coeffs, _) = self.input_quant.as_chunks::<8>();
        let q = |j: usize| match (self.inputs.get(j), coeffs.get(j)) {
            (Some(&idx), Some(ab)) => i32::from(quantised_entry(state, idx, ab)),
            _ => 0,
        };
        pack(q(2 * p), q(2 * p + 1))
    }

    /// The verdicts of `states` (`out.len()` states of `state_dim` entries, row-major), eight at a
    /// time; the last pass is padded with lanes whose verdicts are dropped.
    fn lanes_batch(&self, t: &Table, states: &[f32], out: &mut [bool]) {
        let n = self.state_dim.max(1);
        let (coeffs, _) = self.input_quant.as_chunks::<8>();
        // Reused from pass to pass: a lane of the last, padded pass keeps an earlier state's values,
        // whose verdict is dropped; inputs past the model's are never written (their weights are 0).
        let mut q = [[0i32; LANES]; MAX_SCRATCH];
        let (mut front, mut back) = ([i32x8::ZERO; MAX_PAIRS], [i32x8::ZERO; MAX_PAIRS]);
        for (outs, chunk) in out.chunks_mut(LANES).zip(states.chunks(LANES * n)) {
            // The inputs, quantised, as pairs: lane `s` of `x[p]` holds inputs `2p, 2p+1` of state `s`.
            for (s, state) in chunk.chunks_exact(n).enumerate() {
                for (j, (&idx, ab)) in self.inputs.iter().zip(coeffs).enumerate() {
                    if let Some(slot) = q.get_mut(j).and_then(|r| r.get_mut(s)) {
                        *slot = i32::from(quantised_entry(state, idx, ab));
                    }
                }
            }
            let (mut x, mut y) = (&mut front, &mut back);
            for (p, xp) in x.iter_mut().enumerate().take(self.inputs.len().div_ceil(2)) {
                let [lo, hi] = [2 * p, 2 * p + 1].map(|j| at(&q, j));
                *xp = i32x8::from(core::array::from_fn::<i32, LANES, _>(|s| {
                    pack(lo[s], hi[s]) as i32
                }));
            }
            for l in 0..t.hidden.min(MAX_LAYERS) {
                t.lanes_layer(l, x, y);
                core::mem::swap(&mut x, &mut y);
            }
            let mut acc = i32x8::splat(t.out_bias);
            for (xp, &w) in x.iter().zip(&t.out_weights).take(t.out_pairs) {
                acc += dot(*xp, w);
            }
            let feasible = acc.simd_ge(i32x8::splat(t.threshold)).to_array();
            for (s, (o, state)) in outs.iter_mut().zip(chunk.chunks_exact(n)).enumerate() {
                *o = feasible[s] != 0 && state.iter().all(|&v| kernel::finite(v));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::vec::Vec;

    use crate::WeightLayout;
    use crate::{encode_f32, Activation, ConstraintModel, FloatLayer, FloatModelSpec, Metadata};

    /// A deterministic 3 → 16 → 16 → 1 f32 network (LeakyReLU 0.01) reading state entries 0 and 2.
    fn network(seed: u64) -> Vec<u8> {
        let mut r = seed;
        let mut next = move || {
            r = r
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((r >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        };
        let w: [Vec<f32>; 3] = [
            (0..32).map(|_| next()).collect(),
            (0..256).map(|_| next() * 0.5).collect(),
            (0..16).map(|_| next()).collect(),
        ];
        let b: [Vec<f32>; 3] = [
            (0..16).map(|_| next() * 0.3).collect(),
            (0..16).map(|_| next() * 0.3).collect(),
            (0..1).map(|_| next() * 0.1).collect(),
        ];
        let leaky = Activation::LeakyRelu { slope: 0.01 };
        let dims = [
            (2, 16, leaky),
            (16, 16, leaky),
            (16, 1, Activation::Identity),
        ];
        let layers: Vec<FloatLayer<'_>> = dims
            .iter()
            .zip(w.iter().zip(&b))
            .map(|(&(in_dim, out_dim, activation), (w, b))| FloatLayer {
                in_dim,
                out_dim,
                weights: w,
                layout: WeightLayout::OutIn,
                bias: b,
                activation,
            })
            .collect();
        let spec = FloatModelSpec {
            state_dim: 3,
            inputs: &[0, 2],
            mean: &[0.5, -1.0],
            scale: &[0.3, 0.2],
            layers: &layers,
            threshold: 0.5,
        };
        let mut buf = std::vec![0u8; 8192];
        let n = encode_f32(&spec, &Metadata::new("test", &[], 1), &mut buf).expect("encodes");
        buf.truncate(n);
        buf
    }

    /// Both f32 batch kernels give every state's logit bit for bit as the one-state pass does (a
    /// verdict test alone would miss a summation order that differs only in the last bit).
    #[test]
    fn f32_batch_logits_equal_one_state_logits_bit_for_bit() {
        for seed in [1u64, 2, 3] {
            let bytes = network(seed);
            let m = ConstraintModel::from_bytes(&bytes).expect("loads");
            let mut r = seed;
            let states: Vec<f32> = (0..3 * 203)
                .map(|_| {
                    r = r.wrapping_mul(6364136223846793005).wrapping_add(1);
                    ((r >> 40) as f32 / (1u64 << 24) as f32) * 40.0 - 20.0
                })
                .collect();
            let count = states.len() / 3;
            let mut portable = std::vec![f32::NAN; count];
            m.f32_portable_logits(&states, count, |k, l| portable[k] = l);
            #[allow(unused_mut)]
            let mut lanes: Vec<(&str, Vec<f32>)> = std::vec![("portable", portable)];
            #[cfg(target_arch = "x86_64")]
            if let Some(simd) = pulp::x86::V3::try_new() {
                let mut avx2 = std::vec![f32::NAN; count];
                simd.vectorize(super::avx2::F32BatchLogits {
                    simd,
                    model: &m,
                    states: &states,
                    out: &mut avx2,
                });
                lanes.push(("avx2", avx2));
            }
            for (name, logits) in &lanes {
                for (k, s) in states.chunks_exact(3).enumerate() {
                    let one = m.logit(s).expect("finite");
                    assert_eq!(
                        logits[k].to_bits(),
                        one.to_bits(),
                        "{name}, seed {seed}, state {k}"
                    );
                }
            }
        }
    }
}
