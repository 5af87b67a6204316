//! Evaluation: the verdict ([`ConstraintModel::is_feasible`], [`ConstraintModel::check`]), the logit and
//! the probability; the int8 path drives the kernels of `kernel.rs` over one scratch on the stack, the
//! f32 path is a forward pass over the weights in place.

use super::{ConstraintModel, StateError};
use crate::format::{
    f32_at, leaky, ModelKind, F32_CHANNEL_LEN, INT8_GROUP, MAX_LAYERS, MAX_SCRATCH, MAX_WIDTH,
};
use crate::kernel;
use crate::verdict::is_feasible_logit;

impl ConstraintModel<'_> {
    /// `true` when `state` is feasible: `ζθ(state) > d`.
    ///
    /// Fail-safe: a state of the wrong length or with a NaN/infinite entry is **infeasible**.
    /// For int8 models the verdict is an integer comparison of the output accumulator with the integer
    /// threshold; no floating point is used after the inputs are quantised.
    #[inline]
    pub fn is_feasible(&self, state: &[f32]) -> bool {
        // `check` without its verdict's `Result`: a state it rejects is infeasible.
        if self.validate_state(state).is_err() {
            return false;
        }
        match self.kind {
            ModelKind::Int8 => self.int8_feasible(state),
            ModelKind::F32 => self.f32_feasible(state),
        }
    }

    /// Like [`is_feasible`](Self::is_feasible) but reports why a state could not be evaluated.
    #[inline]
    pub fn check(&self, state: &[f32]) -> Result<bool, StateError> {
        self.validate_state(state)?;
        match self.kind {
            ModelKind::Int8 => Ok(self.int8_feasible(state)),
            ModelKind::F32 => self.f32_check(state),
        }
    }

    /// The verdicts of many states at once, e.g. the points of a trajectory or of a grid: `states` holds
    /// them row-major, [`state_dim`](Self::state_dim) entries each, and `out[k]` receives
    /// [`is_feasible`](Self::is_feasible) of state `k` — the same verdict, bit for bit (a state with a
    /// NaN/infinite entry, or whose f32 arithmetic overflows, is infeasible).
    ///
    /// Errors: [`StateError::WrongLength`] when `states.len() ≠ out.len() · state_dim` (`expected` is
    /// `out.len() · state_dim`, `found` is `states.len()`); `out` is then left as it was.
    pub fn is_feasible_batch(&self, states: &[f32], out: &mut [bool]) -> Result<(), StateError> {
        self.check_batch_lengths(states, out)?;
        // On the host, larger batches run with the states in vector lanes (`host.rs`).
        #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
        if self.lanes_batch_with(states, out, super::host::Lanes::detect()) {
            return Ok(());
        }
        // `n ≥ 1` (a model reads at least one state entry); `max(1)` only spares `chunks_exact` its panic.
        let states = states.chunks_exact(self.state_dim.max(1));
        match self.kind {
            ModelKind::Int8 => self.int8_batch(states, out),
            ModelKind::F32 => {
                for (o, s) in out.iter_mut().zip(states) {
                    *o = matches!(self.check(s), Ok(true));
                }
            }
        }
        Ok(())
    }

    /// `states` holds `out.len()` states: [`StateError::WrongLength`] (`expected` is
    /// `out.len() · state_dim`) otherwise.
    pub(super) fn check_batch_lengths(
        &self,
        states: &[f32],
        out: &[bool],
    ) -> Result<(), StateError> {
        let expected = out.len().saturating_mul(self.state_dim);
        if states.len() != expected {
            return Err(StateError::WrongLength {
                expected,
                found: states.len(),
            });
        }
        Ok(())
    }

    /// int8 verdicts of whole states (each of length `state_dim`), one after the other with the kernel
    /// inlined; a non-finite state is infeasible.
    #[inline(never)]
    fn int8_batch(&self, states: core::slice::ChunksExact<'_, f32>, out: &mut [bool]) {
        for (o, s) in out.iter_mut().zip(states) {
            *o = s.iter().all(|&v| kernel::finite(v)) && self.int8_kernel(s) >= self.threshold_int;
        }
    }

    /// The f32 verdict, out of line so that the int8 path of [`check`](Self::check) stays a tail call.
    #[inline(never)]
    fn f32_check(&self, state: &[f32]) -> Result<bool, StateError> {
        Ok(is_feasible_logit(
            self.finite_f32_logit(state)?,
            self.logit_threshold,
        ))
    }

    /// [`f32_check`](Self::f32_check) as a verdict (an overflow is infeasible), out of line so that
    /// [`is_feasible`](Self::is_feasible) needs no stack frame of its own.
    #[inline(never)]
    fn f32_feasible(&self, state: &[f32]) -> bool {
        matches!(self.f32_check(state), Ok(true))
    }

    /// The f32 logit, or [`StateError::Overflow`] when it is not finite. An overflow anywhere in the
    /// network makes the logit non-finite: every output of a layer is a dot product over all of its
    /// inputs, and an infinite input gives an infinite or NaN term (`∞·0` is NaN), so one finiteness
    /// test of the result covers every intermediate value.
    fn finite_f32_logit(&self, state: &[f32]) -> Result<f32, StateError> {
        let l = self.f32_logit(state);
        if l.is_finite() {
            Ok(l)
        } else {
            Err(StateError::Overflow)
        }
    }

    /// The feasibility probability `ζθ(state) = sigmoid(logit)`, in `[0, 1]` (never NaN).
    ///
    /// Informative only: it is computed in f32, so for states within rounding distance of the threshold
    /// it may compare with `d` differently from the verdict; decide with [`is_feasible`](Self::is_feasible)
    /// or [`check`](Self::check). f32 models whose arithmetic overflows return [`StateError::Overflow`].
    pub fn feasibility(&self, state: &[f32]) -> Result<f32, StateError> {
        let l = self.logit(state)?;
        Ok(1.0 / (1.0 + libm::expf(-l)))
    }

    /// The network's output logit for `state` (for int8 models: the output accumulator times
    /// [`logit_scale`](Self::logit_scale)).
    pub fn logit(&self, state: &[f32]) -> Result<f32, StateError> {
        self.validate_state(state)?;
        Ok(match self.kind {
            // Finite: |A| < 2^23 and ℓ·2^23 is finite (checked at load).
            ModelKind::Int8 => self.int8_accumulator(state) as f32 * self.logit_scale,
            ModelKind::F32 => self.finite_f32_logit(state)?,
        })
    }

    /// int8 models: the raw int32 output accumulator for `state` (`None` for f32 models). The state is
    /// feasible iff this is `≥` [`threshold_int`](Self::threshold_int).
    pub fn accumulator(&self, state: &[f32]) -> Result<Option<i32>, StateError> {
        self.validate_state(state)?;
        Ok(match self.kind {
            ModelKind::Int8 => Some(self.int8_accumulator(state)),
            ModelKind::F32 => None,
        })
    }

    /// The state has the model's length and only finite entries.
    pub(super) fn validate_state(&self, state: &[f32]) -> Result<(), StateError> {
        if state.len() != self.state_dim {
            return Err(StateError::WrongLength {
                expected: self.state_dim,
                found: state.len(),
            });
        }
        match state.iter().position(|&v| !kernel::finite(v)) {
            Some(index) => Err(StateError::NotFinite { index }),
            None => Ok(()),
        }
    }

    /// `int8_accumulator(state) >= threshold_int`, with the compare inside: the call from `is_feasible` is
    /// then a tail call (no stack frame of its own in the caller).
    #[inline(never)]
    fn int8_feasible(&self, state: &[f32]) -> bool {
        self.int8_kernel(state) >= self.threshold_int
    }

    #[inline(never)]
    fn int8_accumulator(&self, state: &[f32]) -> i32 {
        self.int8_kernel(state)
    }

    #[inline(always)]
    fn int8_kernel(&self, state: &[f32]) -> i32 {
        match &self.net_2x16 {
            Some(net) => kernel::net_2x16(net, state),
            None => self.int8_kernel_any(state),
        }
    }

    /// The int8 forward pass for any layout the loader admits (out of line: a device running a
    /// model of the fixed shape does not execute it).
    #[inline(never)]
    fn int8_kernel_any(&self, state: &[f32]) -> i32 {
        // One scratch of i16 activations, 16 groups of 4: a layer reads its inputs at one end and writes
        // its outputs, four at a time, at the other (`⌈in_dim⌉₄ + ⌈out_dim⌉₄ ≤ MAX_SCRATCH`, checked at
        // load). Every slot read is written first (inputs, then each layer's outputs), except an odd
        // layer input's padding slot, whose weights are zero: any value will do. `black_box` keeps LLVM
        // from turning this fill into a call of `memclr` (174 bytes of flash on Cortex-M4).
        //
        // Every step below is total: lengths come from the slices (`zip`), the split index is masked
        // into range and sub-slices are taken with clamped indices, so the kernel has no failure to
        // report (the loader makes the layout the intended one).
        let fill = core::hint::black_box([0i16; INT8_GROUP]);
        let mut scratch = [fill; MAX_SCRATCH / INT8_GROUP];
        let (coeffs, _) = self.input_quant.as_chunks::<8>();
        for (q, (&idx, ab)) in scratch
            .as_flattened_mut()
            .iter_mut()
            .zip(self.inputs.iter().zip(coeffs))
        {
            *q = quantised_entry(state, idx, ab);
        }
        let hidden = self.layer_count.saturating_sub(1);
        for l in self.layers.iter().take(hidden) {
            // `split & 15 < 16`: never out of range (the loader stores 1 ..= 15).
            let (lo, hi) = scratch.split_at_mut(l.split & (MAX_SCRATCH / INT8_GROUP - 1));
            let (x, y) = if l.out_front { (&*hi, lo) } else { (&*lo, hi) };
            let (pairs, _) = x.as_flattened().as_chunks::<2>();
            let x = head(tail(pairs, l.x_off), l.pairs);
            kernel::hidden_layer_i8(l.weights, l.channels, l.sigma, x, y);
        }
        let last = &self.layers[hidden.min(MAX_LAYERS - 1)];
        let x = head(tail(scratch.as_flattened(), last.x_off), last.in_dim);
        kernel::output_i8(last.weights, last.bias, x)
    }

    /// The f32 network's inputs for `state`: the entries it reads, normalised, `(s − mean)·scale`
    /// (zeros after the last).
    #[inline(always)]
    pub(super) fn f32_inputs(&self, state: &[f32]) -> [f32; MAX_WIDTH] {
        let mut x = [0.0f32; MAX_WIDTH];
        for (v, (&idx, ms)) in x
            .iter_mut()
            .zip(self.inputs.iter().zip(self.normalisation.chunks_exact(8)))
        {
            *v = normalised_entry(state, idx, ms);
        }
        x
    }

    /// The f32 forward pass: normalised inputs, then per layer `φ(W·x + b)` with the weights read in place
    /// from the file bytes ([`dot_f32`]); two `MAX_WIDTH` activation vectors on the stack.
    fn f32_logit(&self, state: &[f32]) -> f32 {
        let mut x = self.f32_inputs(state);
        // Two activation vectors used in turn (no per-layer zeroing or copy): a layer reads the first
        // `in_dim` entries of one and writes the first `out_dim` of the other.
        let mut y = [0.0f32; MAX_WIDTH];
        let (mut x, mut y) = (&mut x, &mut y);
        for layer in self.layers.iter().take(self.layer_count) {
            let n = layer.in_dim.clamp(1, MAX_WIDTH);
            f32_layer(
                layer.weights,
                layer.channels,
                head(&x[..], n),
                layer.activation.negative_slope(),
                &mut y[..],
            );
            core::mem::swap(&mut x, &mut y);
        }
        x[0]
    }
}

/// One f32 layer over the inputs `x`: `y[o] = φ(dot_f32(w_o, x) + b_o)` for every stored row `o`
/// (`weights` row-major, `x.len()` little-endian f32 per row; `biases` one [`F32_CHANNEL_LEN`] record
/// per row; `φ` the LeakyReLU of `slope`, `slope = 1` the identity), as many rows as `weights`,
/// `biases` and `y` all hold. On the host four rows at a time in vector lanes ([`rows4`]); every
/// row's sum is formed in [`dot_f32`]'s order either way, so the bits do not depend on the path.
#[inline]
fn f32_layer(weights: &[u8], biases: &[u8], x: &[f32], slope: f32, y: &mut [f32]) {
    let n = x.len();
    let (mut w, _) = weights.as_chunks::<4>();
    let (mut b, _) = biases.as_chunks::<F32_CHANNEL_LEN>();
    let mut o = 0;
    // Four rows at a time in vector lanes where the rows are whole blocks of eight, or shorter than
    // one (a hidden layer of width 8k, a first layer of fewer than eight inputs).
    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
    if n.is_multiple_of(8) || n < 8 {
        while let (Some((quad, w_rest)), Some((bq, b_rest)), Some(yq)) = (
            w.split_at_checked(4 * n),
            b.split_first_chunk::<4>(),
            y.get_mut(o..o + 4),
        ) {
            let out = rows4(quad, x, bq.map(f32::from_le_bytes), slope);
            for (d, v) in yq.iter_mut().zip(out) {
                *d = v;
            }
            (w, b, o) = (w_rest, b_rest, o + 4);
        }
    }
    while let (Some((row, w_rest)), Some((bias, b_rest)), Some(out)) =
        (w.split_at_checked(n), b.split_first(), y.get_mut(o))
    {
        *out = leaky(
            dot_f32(row.as_flattened(), x) + f32::from_le_bytes(*bias),
            slope,
        );
        (w, b, o) = (w_rest, b_rest, o + 1);
    }
}

/// Four consecutive rows of [`f32_layer`] (`quad`: `4·n` weights, `n = x.len()` a multiple of
/// eight or less than eight) in `f32x4` lanes. Per row the eight partial sums of [`dot_f32`] are two
/// vectors (products `8j … 8j+3` and `8j+4 … 8j+7`); their sum is transposed so that lane `r` holds
/// row `r`, and the combination, the products after the last block, the bias and the activation are
/// then one vector operation for the four rows — each lane the same IEEE operations in the same order
/// as the row-by-row path.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
#[inline(always)]
fn rows4(quad: &[[u8; 4]], x: &[f32], bias: [f32; 4], slope: f32) -> [f32; 4] {
    use wide::f32x4;
    let f = |b: &[u8; 4]| f32::from_le_bytes(*b);
    let n = x.len();
    let (x8, x_rest) = x.as_chunks::<8>();
    let nb = x8.len();
    let mut sum = f32x4::ZERO;
    if nb > 0 {
        // `n = 8·nb`: row r's block j is block `r·nb + j` of the quad.
        let (blocks, _) = quad.as_chunks::<8>();
        let mut lo = [f32x4::ZERO; 4];
        let mut hi = [f32x4::ZERO; 4];
        for (j, xb) in x8.iter().enumerate() {
            let xl = f32x4::from([xb[0], xb[1], xb[2], xb[3]]);
            let xh = f32x4::from([xb[4], xb[5], xb[6], xb[7]]);
            for r in 0..4 {
                if let Some(wb) = blocks.get(r * nb + j) {
                    lo[r] += f32x4::from([f(&wb[0]), f(&wb[1]), f(&wb[2]), f(&wb[3])]) * xl;
                    hi[r] += f32x4::from([f(&wb[4]), f(&wb[5]), f(&wb[6]), f(&wb[7])]) * xh;
                }
            }
        }
        // a[r] lane k = s_k + s_{k+4} of row r; transposed, lane r of term k is the same number.
        let [a0, a1, a2, a3] = core::array::from_fn(|r| (lo[r] + hi[r]).to_array());
        for (((p, q), u), v) in a0.into_iter().zip(a1).zip(a2).zip(a3) {
            sum += f32x4::from([p, q, u, v]);
        }
    }
    // The products after the last whole block (all of them when `x` is shorter than eight).
    for (i, &xi) in x_rest.iter().enumerate() {
        let wi = core::array::from_fn::<f32, 4, _>(|r| quad.get(r * n + 8 * nb + i).map_or(0.0, f));
        sum += f32x4::from(wi) * f32x4::splat(xi);
    }
    let z = sum + f32x4::from(bias);
    let negative = z * f32x4::splat(slope);
    z.simd_ge(f32x4::ZERO).select(z, negative).to_array()
}

/// `s[from ..]`, total (empty when `from` is past the end).
#[inline(always)]
fn tail<T>(s: &[T], from: usize) -> &[T] {
    s.split_at(from.min(s.len())).1
}

/// `s[.. n]`, total (all of `s` when it is shorter).
#[inline(always)]
fn head<T>(s: &[T], n: usize) -> &[T] {
    s.split_at(n.min(s.len())).0
}

/// Entry `idx` of `state` as the int8 network sees it: quantised with the input's stored coefficients
/// `ab` (`a`, `b`, f32 LE; [`kernel::quantise_input`]). An index past the state reads 0 (the loader
/// rules that out).
#[inline(always)]
pub(super) fn quantised_entry(state: &[f32], idx: u8, ab: &[u8]) -> i16 {
    let s = state.get(idx as usize).copied().unwrap_or(0.0);
    kernel::quantise_input(s, f32_at(ab, 0), f32_at(ab, 4))
}

/// Entry `idx` of `state` as the f32 network sees it: `(s − mean)·scale` with the input's stored
/// `ms` (`mean`, `scale`, f32 LE). An index past the state reads 0.
#[inline(always)]
pub(super) fn normalised_entry(state: &[f32], idx: u8, ms: &[u8]) -> f32 {
    let s = state.get(idx as usize).copied().unwrap_or(0.0);
    (s - f32_at(ms, 0)) * f32_at(ms, 4)
}

/// `Σ_i w_i·x_i` over the little-endian f32 weights `w` (4 bytes each, decoded where they lie: no copy)
/// and `x`, up to the shorter of the two, in [`dot_in_order`]'s order.
#[inline]
fn dot_f32(w: &[u8], x: &[f32]) -> f32 {
    let (w, _) = w.as_chunks::<4>();
    dot_in_order(w, x, |w, x| f32::from_le_bytes(*w) * *x)
}

/// `Σ_i mul(w_i, x_i)` up to the shorter of `w` and `x`, in the one summation order every f32 path
/// uses (the one-state pass here, and the host's lanes in `host.rs`, where `V` is a vector and each
/// lane sums in this order): eight partial sums `s₀ … s₇` over the blocks of eight products (`s_k`
/// takes the products `8j + k`), combined as `(((0 + (s₀ + s₄)) + (s₁ + s₅)) + (s₂ + s₆)) + (s₃ +
/// s₇)`, then the remaining products added one by one. It is the order of `nalgebra`'s `dot`, which the
/// f32 path used before, so f32 models give the same bits as then.
#[inline(always)]
pub(super) fn dot_in_order<W, X, V>(w: &[W], x: &[X], mul: impl Fn(&W, &X) -> V) -> V
where
    V: Copy + Default + core::ops::Add<Output = V> + core::ops::AddAssign,
{
    let n = w.len().min(x.len());
    let (w8, w_rest) = head(w, n).as_chunks::<8>();
    let (x8, x_rest) = head(x, n).as_chunks::<8>();
    let mut s = [V::default(); 8];
    for (wb, xb) in w8.iter().zip(x8) {
        for ((s, w), x) in s.iter_mut().zip(wb).zip(xb) {
            *s += mul(w, x);
        }
    }
    let [s0, s1, s2, s3, s4, s5, s6, s7] = s;
    let mut sum = V::default();
    sum += s0 + s4;
    sum += s1 + s5;
    sum += s2 + s6;
    sum += s3 + s7;
    for (w, x) in w_rest.iter().zip(x_rest) {
        sum += mul(w, x);
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::dot_f32;

    extern crate std;
    use std::vec::Vec;

    /// What the f32 path computed with nalgebra (0.35, `rows(0, n).dot(..)`), written out.
    fn nalgebra_order(w: &[f32], x: &[f32]) -> f32 {
        let n = w.len();
        let mut acc = [0.0f32; 8];
        let mut i = 0;
        while n - i >= 8 {
            for k in 0..8 {
                acc[k] += w[i + k] * x[i + k];
            }
            i += 8;
        }
        let mut res = 0.0f32;
        res += acc[0] + acc[4];
        res += acc[1] + acc[5];
        res += acc[2] + acc[6];
        res += acc[3] + acc[7];
        for k in i..n {
            res += w[k] * x[k];
        }
        res
    }

    /// A xorshift stream of f32 values with exponents `low .. low + span` (both signs): mixed
    /// magnitudes, so that a different summation order would show in the bits.
    fn mixed_floats(mut seed: u64, low: u32, span: u32) -> impl FnMut() -> f32 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            f32::from_bits((seed as u32 & 0x807F_FFFF) | ((low + (seed >> 40) as u32 % span) << 23))
        }
    }

    #[test]
    fn f32_layer_gives_the_bits_of_the_row_by_row_pass() {
        let mut next = mixed_floats(0x9E37_79B9_7F4A_7C15, 110, 36);
        for n in [1usize, 2, 3, 7, 8, 9, 16, 17, 24, 64] {
            for rows in [1usize, 3, 4, 5, 8, 9, 16] {
                for slope in [0.01f32, 1.0, 0.0] {
                    let w: Vec<f32> = (0..n * rows).map(|_| next()).collect();
                    let b: Vec<f32> = (0..rows).map(|_| next()).collect();
                    let x: Vec<f32> = (0..n).map(|_| next()).collect();
                    let wb: Vec<u8> = w.iter().flat_map(|v| v.to_le_bytes()).collect();
                    let bb: Vec<u8> = b.iter().flat_map(|v| v.to_le_bytes()).collect();
                    let mut y = [f32::NAN; 20];
                    super::f32_layer(&wb, &bb, &x, slope, &mut y);
                    for o in 0..rows {
                        let z = nalgebra_order(&w[o * n..(o + 1) * n], &x) + b[o];
                        let want = if z >= 0.0 { z } else { z * slope };
                        assert_eq!(y[o].to_bits(), want.to_bits(), "n {n} rows {rows} row {o}");
                    }
                    assert!(
                        y[rows..].iter().all(|v| v.is_nan()),
                        "only the stored rows are written"
                    );
                }
            }
        }
    }

    #[test]
    fn dot_f32_sums_in_nalgebras_order() {
        let mut next = mixed_floats(0x2545_F491_4F6C_DD1D, 100, 56);
        for n in [1usize, 2, 3, 7, 8, 9, 15, 16, 17, 33, 63, 64] {
            for _ in 0..200 {
                let w: Vec<f32> = (0..n).map(|_| next()).collect();
                let x: Vec<f32> = (0..n).map(|_| next()).collect();
                let bytes: Vec<u8> = w.iter().flat_map(|v| v.to_le_bytes()).collect();
                let want = nalgebra_order(&w, &x);
                assert_eq!(dot_f32(&bytes, &x).to_bits(), want.to_bits(), "n = {n}");
            }
        }
        assert_eq!(dot_f32(&[], &[1.0]), 0.0);
        assert_eq!(dot_f32(&1.5f32.to_le_bytes(), &[2.0, 7.0]), 3.0);
    }
}
