//! The inputs the host benchmarks time (`benches/lanes.rs`, `benches/is_feasible.rs`) and the
//! instruction counts run (`examples/count_calls.rs`, which includes this file by path), and the
//! shipped int8 models as a device holds them.
// Each includer uses a part of this file.
#![allow(dead_code)]

use pucl_core::Aligned;

// Held as a device holds them (`include_bytes!` alone promises no alignment, so a timing could
// otherwise measure either kernel).
/// The shipped Point-Circle int8 model, 4-aligned.
pub static CIRCLE: &Aligned<[u8]> = &Aligned(*include_bytes!("../../../models/point-circle.pucl"));
/// The shipped Point-Obstacle int8 model, 4-aligned.
pub static OBSTACLE: &Aligned<[u8]> =
    &Aligned(*include_bytes!("../../../models/point-obstacle.pucl"));

/// 1,024 states uniform in `[-10, 10]³` from a fixed linear congruential stream.
pub fn random_states() -> Vec<[f32; 3]> {
    let mut seed = 1u32;
    let mut uniform = || {
        seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (seed >> 8) as f32 / (1 << 24) as f32 * 20.0 - 10.0
    };
    (0..1024)
        .map(|_| [uniform(), uniform(), uniform()])
        .collect()
}

/// The 64 × 64 grid of `(x, y) ∈ [-12, 12]²` at heading 0.3, row-major (4,096 states).
pub fn grid() -> Vec<f32> {
    let at = |k: usize| -12.0 + 24.0 * k as f32 / 63.0;
    (0..64 * 64)
        .flat_map(|k| [at(k % 64), at(k / 64), 0.3])
        .collect()
}
