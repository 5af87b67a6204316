#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
#![doc = include_str!("../README.md")]

pub mod filter;
pub mod format;
pub mod model;
pub mod quant;
pub mod robot;
pub mod signed;

pub use filter::{Choice, Clearance, Constraint, Decision, FromFn, SafetyFilter};
pub use format::{
    ModelError, ModelKind, FORMAT_VERSION, MAX_INPUTS, MAX_LAYERS, MAX_STATE_DIM, MAX_WIDTH,
};
pub use model::{Activation, Channel, ConstraintModel, Layer, StateError, StateNames};
pub use quant::{
    encode_f32, encode_int8, encoded_len_bound, FloatLayer, FloatModelSpec, Metadata, VerdictInfo,
    WeightLayout,
};
