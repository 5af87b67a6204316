//! int8 verdicts of many states at once, eight states per pass in vector lanes (x86-64 and AArch64):
//! what [`ConstraintModel::is_feasible_batch`] runs on the host.
//!
//! The single-state kernel (`kernel.rs`) puts the *channels* of one state in vector lanes and decodes
//! the weights from the file's layout on every call. Here each lane is one *state*: the weights are
//! decoded once per batch into a table of weight pairs `[w(c, 2p), w(c, 2p+1)]` (two i16 in one u32),
//! the activations of eight states are kept as the same pairs, one u32 lane per state, and one 16-bit
//! multiply-add (SSE2 `pmaddwd`, NEON `smull` + pairwise add, AVX2 `vpmaddwd` when the build enables
//! it) forms two exact int8 MACs for every state at once. Requantisation is the same integer map as
//! [`kernel::requantise`], lane by lane ([`kernel::requantise_lanes`]), so every verdict is the one of
//! [`ConstraintModel::is_feasible`], bit for bit (`core/tests/batch.rs`).

use wide::{i16x16, i32x8};

use super::layer::pair_biases;
use super::ConstraintModel;
use crate::format::{f32_at, i32_at, MAX_LAYERS, MAX_SCRATCH};
use crate::kernel;

/// States per pass: one lane each.
const LANES: usize = 8;

/// Batches of fewer states go one by one through the single-state kernel, because every call decodes
/// the table first (the value is a round guess, not tuned).
pub(super) const MIN_LANE_BATCH: usize = 16;

/// Weight pairs of one layer at most: `⌈in⌉₄ + ⌈out⌉₄ ≤ MAX_SCRATCH` allows at most 32 channels of
/// 16 input pairs (or 60 channels of 2 pairs, …).
const MAX_LAYER_PAIRS: usize = (MAX_SCRATCH / 2) * (MAX_SCRATCH / 4);

/// Input pairs of a layer at most.
const MAX_PAIRS: usize = MAX_SCRATCH / 2;

/// The decoded network: per hidden layer and channel its bias, multiplier and weight pairs; the
/// output layer's weight pairs, bias and threshold.
struct Table {
    /// `pairs[l]`: the layer's input pairs `⌈in_dim/2⌉`; `channels[l]`: `2·⌈out_dim/2⌉`.
    pairs: [usize; MAX_LAYERS],
    channels: [usize; MAX_LAYERS],
    sigma: [i32; MAX_LAYERS],
    /// Where layer `l`'s channels start in `bias`/`mult` and its weight pairs in `weights`.
    channel_at: [usize; MAX_LAYERS],
    weight_at: [usize; MAX_LAYERS],
    bias: [i32; MAX_LAYERS * MAX_SCRATCH],
    mult: [i32; MAX_LAYERS * MAX_SCRATCH],
    /// Channel `c`'s pair `p` of layer `l` at `weight_at[l] + c·pairs[l] + p`.
    weights: [u32; MAX_LAYERS * MAX_LAYER_PAIRS],
    hidden: usize,
    out_pairs: usize,
    out_weights: [u32; MAX_PAIRS],
    out_bias: i32,
    threshold: i32,
}

/// Two i16 in one u32 lane: `lo` in the low half.
#[inline(always)]
fn pack(lo: i32, hi: i32) -> u32 {
    u32::from(lo as u16) | (u32::from(hi as u16) << 16)
}

impl ConstraintModel<'_> {
    /// Decodes the int8 network into a [`Table`] (the layout of `FORMAT.md`, "Layer").
    fn lane_table(&self) -> Table {
        let mut t = Table {
            pairs: [0; MAX_LAYERS],
            channels: [0; MAX_LAYERS],
            sigma: [0; MAX_LAYERS],
            channel_at: [0; MAX_LAYERS],
            weight_at: [0; MAX_LAYERS],
            bias: [0; MAX_LAYERS * MAX_SCRATCH],
            mult: [0; MAX_LAYERS * MAX_SCRATCH],
            weights: [0; MAX_LAYERS * MAX_LAYER_PAIRS],
            hidden: self.layer_count.saturating_sub(1),
            out_pairs: 0,
            out_weights: [0; MAX_PAIRS],
            out_bias: 0,
            threshold: self.threshold_int,
        };
        let (mut c_at, mut w_at) = (0, 0);
        for (l, v) in self.layers.iter().take(t.hidden).enumerate() {
            let pairs = v.in_dim.div_ceil(2).min(MAX_PAIRS);
            let channels = (2 * v.out_dim.div_ceil(2)).min(MAX_SCRATCH);
            // Per group of four channels: `pairs` blocks of four words, then its 32-byte record.
            let (blocks, _) = v.weights.as_chunks::<16>();
            let (records, _) = v.channels.as_chunks::<32>();
            for c in 0..channels {
                let (g, k) = (c / 4, c % 4);
                let rec = records.get(g).map_or(&[0u8; 32][..], |r| &r[..]);
                let (b0, b1) = pair_biases(rec, k / 2);
                if let (Some(b), Some(m)) = (t.bias.get_mut(c_at + c), t.mult.get_mut(c_at + c)) {
                    *b = if k % 2 == 0 { b0 } else { b1 } as i32;
                    *m = i32_at(rec, 16 + 4 * k);
                }
                for p in 0..pairs {
                    // Words `W₀₁(i), W₂₃(i), W₀₁(i+1), W₂₃(i+1)`; the channel's weight is half `k % 2`.
                    let block = blocks.get(g * pairs + p).copied().unwrap_or([0; 16]);
                    let w = |j: usize| {
                        let (lo, hi) = kernel::split_word(i32_at(&block, 4 * (2 * j + k / 2)));
                        if k % 2 == 0 {
                            lo
                        } else {
                            hi
                        }
                    };
                    if let Some(slot) = t.weights.get_mut(w_at + c * pairs + p) {
                        *slot = pack(w(0), w(1));
                    }
                }
            }
            (t.pairs[l], t.channels[l], t.sigma[l]) = (pairs, channels, v.sigma);
            (t.channel_at[l], t.weight_at[l]) = (c_at, w_at);
            c_at += channels;
            w_at += channels * pairs;
        }
        let last = &self.layers[t.hidden.min(MAX_LAYERS - 1)];
        t.out_pairs = last.in_dim.div_ceil(2).min(MAX_PAIRS);
        let w = |i: usize| last.weights.get(i).map_or(0, |&b| i32::from(b as i8));
        for (p, slot) in t.out_weights.iter_mut().take(t.out_pairs).enumerate() {
            *slot = pack(w(2 * p), w(2 * p + 1));
        }
        t.out_bias = last.bias;
        t
    }

    /// The verdicts of `states` (`out.len()` states of `state_dim` entries, row-major), eight at a
    /// time; the last pass is padded with zero states whose verdicts are dropped.
    pub(super) fn int8_batch_lanes(&self, states: &[f32], out: &mut [bool]) {
        let t = self.lane_table();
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
                    let v = state.get(idx as usize).copied().unwrap_or(0.0);
                    if let Some(slot) = q.get_mut(j).and_then(|r| r.get_mut(s)) {
                        *slot = i32::from(kernel::quantise_input(v, f32_at(ab, 0), f32_at(ab, 4)));
                    }
                }
            }
            let (mut x, mut y) = (&mut front, &mut back);
            for (p, xp) in x.iter_mut().enumerate().take(self.inputs.len().div_ceil(2)) {
                let [lo, hi] = [2 * p, 2 * p + 1].map(|j| q.get(j).copied().unwrap_or_default());
                *xp = i32x8::from(core::array::from_fn::<i32, LANES, _>(|s| {
                    pack(lo[s], hi[s]) as i32
                }));
            }
            for l in 0..t.hidden.min(MAX_LAYERS) {
                t.hidden_layer(l, x, y);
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

/// Two exact int8 MACs per lane: `x` holds an i16 pair per lane, `w` the weight pair of every lane.
#[inline(always)]
fn dot(x: i32x8, w: u32) -> i32x8 {
    let x: i16x16 = bytemuck::cast(x);
    x.dot(bytemuck::cast(i32x8::splat(w as i32)))
}

impl Table {
    /// Hidden layer `l` over the input pairs `x`, written as output pairs into `y`.
    #[inline(always)]
    fn hidden_layer(&self, l: usize, x: &[i32x8; MAX_PAIRS], y: &mut [i32x8; MAX_PAIRS]) {
        let at = |v: &[usize; MAX_LAYERS]| v.get(l).copied().unwrap_or(0);
        let (pairs, channels) = (at(&self.pairs), at(&self.channels));
        let (c_at, w_at) = (at(&self.channel_at), at(&self.weight_at));
        let sigma = self.sigma.get(l).copied().unwrap_or(0);
        let x = x.split_at(pairs.min(MAX_PAIRS)).0;
        for (o, yo) in y.iter_mut().enumerate().take(channels / 2) {
            let (c0, c1) = (2 * o, 2 * o + 1);
            let w0 = self.weights.get(w_at + c0 * pairs..).unwrap_or(&[]);
            let w1 = self.weights.get(w_at + c1 * pairs..).unwrap_or(&[]);
            let bias = |c: usize| self.bias.get(c_at + c).copied().unwrap_or(0);
            let mult = |c: usize| self.mult.get(c_at + c).copied().unwrap_or(0);
            let (mut a0, mut a1) = (i32x8::splat(bias(c0)), i32x8::splat(bias(c1)));
            for ((xp, &u0), &u1) in x.iter().zip(w0).zip(w1) {
                a0 += dot(*xp, u0);
                a1 += dot(*xp, u1);
            }
            let y0 = kernel::requantise_lanes(a0, mult(c0), sigma).to_array();
            let y1 = kernel::requantise_lanes(a1, mult(c1), sigma).to_array();
            // Lane `s`: the pair `[y0[s], y1[s]]` (two unpacks).
            let pairs: [i16; 2 * LANES] =
                core::array::from_fn(|j| if j % 2 == 0 { y0[j / 2] } else { y1[j / 2] });
            *yo = bytemuck::cast(i16x16::from(pairs));
        }
    }
}
