#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
#![doc = include_str!("../README.md")]

pub mod encode;
pub mod filter;
pub mod format;
mod kernel;
pub mod model;
pub mod robot;
pub mod signed;
pub mod verdict;

pub use encode::{
    encode_f32, encode_int8, encoded_len_bound, FloatLayer, FloatModelSpec, Metadata, WeightLayout,
};
pub use filter::{
    Choice, Clearance, Constraint, Decision, FromFn, FromMargin, Margin, SafetyFilter,
};
pub use format::{
    Activation, Aligned, ModelError, ModelKind, FORMAT_VERSION, MAX_INPUTS, MAX_LAYERS,
    MAX_STATE_DIM, MAX_WIDTH,
};
pub use model::{Channel, ConstraintModel, Layer, StateError, StateNames};
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
pub use model::{HostLanes, HostModel, HOST_F32_CAPACITY};
pub use verdict::{is_feasible_logit, threshold_logit, VerdictInfo};
