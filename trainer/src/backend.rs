//! The one place that chooses burn's backend.
//!
//! burn 0.22 has no backend type parameter: the backend is a property of the [`Device`]. Everything
//! in the trainer creates its tensors on [`device`] (inference) or [`autodiff_device`] (training).
//!
//! Default: `flex` (pure Rust). The `backend-ndarray` feature switches to `ndarray` so that the
//! measurement in the trainer's README can be repeated; flex was faster on this workload.

pub use burn::tensor::Device;

/// The global allocator of the `pucl` binary and the benchmarks (`#[global_allocator] static A:
/// Allocator = Allocator;`; the library itself sets none). burn's autodiff allocates and frees
/// several buffers per graph op, and a PPO update on small networks is mostly per-op overhead:
/// with mimalloc instead of glibc's malloc the Point-Circle PPO benchmark runs ≈ 25 % more steps per
/// second, with bit-identical results (the allocator does not touch any float).
pub use mimalloc::MiMalloc as Allocator;

/// Name of the backend in use (for logs and benchmarks).
#[cfg(not(feature = "backend-ndarray"))]
pub const NAME: &str = "flex";
/// Name of the backend in use (for logs and benchmarks).
#[cfg(feature = "backend-ndarray")]
pub const NAME: &str = "ndarray";

/// The inference device (no gradients).
#[cfg(not(feature = "backend-ndarray"))]
pub fn device() -> Device {
    Device::flex()
}

/// The inference device (no gradients).
#[cfg(feature = "backend-ndarray")]
pub fn device() -> Device {
    Device::ndarray()
}

/// The training device: [`device`] with automatic differentiation.
pub fn autodiff_device() -> Device {
    device().autodiff()
}
