//! The encoder: a float MLP ([`FloatModelSpec`]) written as a `.pucl` file, f32 ([`encode_f32`]) or
//! quantised to int8 ([`encode_int8`]). For std or no_std callers: nothing allocates.
//!
//! Describe a float MLP with [`FloatModelSpec`] (borrowed `f32` slices), then call [`encode_f32`] or
//! [`encode_int8`] with an output buffer ([`encoded_len_bound`] gives a sufficient size). Load the result
//! with [`ConstraintModel::from_bytes`](crate::ConstraintModel::from_bytes) to evaluate it, e.g. to
//! measure agreement between the two files; re-encode with the measured figures in [`Metadata`]
//! (encoding is deterministic).
//!
//! The int8 quantiser: per-input centred 11-bit input grids, per-output-channel weight scales
//! `u[o] = max_i |W'[o,i]| / 127` (`W'` with the input scales folded in), per-channel 11-bit activation
//! scales chosen from the calibration box so that no activation can saturate inside it, integer biases,
//! and the rigorous logit error bound described in `FORMAT.md`.
//!
//! Files: `spec.rs` the encoder's input (float model, metadata) and its validation; `body.rs` the body
//! both encoders write around the layers (head, tail), the size bound and the f32 encoder; `ranges.rs`
//! the interval propagation that bounds every pre-activation over the calibrated box; `int8.rs` the
//! quantiser, step by step.

mod body;
mod int8;
mod ranges;
mod spec;

pub use body::{encode_f32, encoded_len_bound};
pub use int8::encode_int8;
pub use spec::{FloatLayer, FloatModelSpec, Metadata, WeightLayout};
