//! Writes the hand-made Point-Circle models `tests/data/circle-handmade.pucl` (int8) and
//! `tests/data/circle-handmade-f32.pucl` (f32), so that firmware and integration tests can embed a real
//! model before trained ones exist.
//!
//! `cargo run -p pucl-core --example make_test_models`

#[path = "../tests/common/circle.rs"]
mod circle;

use pucl_core::ConstraintModel;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    for (path, bytes) in [
        (circle::INT8_PATH, circle::encode_int8()),
        (circle::F32_PATH, circle::encode_f32()),
    ] {
        let model = ConstraintModel::from_bytes(&bytes)?;
        std::fs::write(path, &bytes)?;
        println!(
            "{path}: {} bytes, {:?}, d = {}, logit error bound = {:?}, feasible at x = 5.9: {}, at x = 6.1: {}",
            bytes.len(),
            model.kind(),
            model.threshold(),
            model.logit_error_bound(),
            model.is_feasible(&[5.9, 0.0, 0.0]),
            model.is_feasible(&[6.1, 0.0, 0.0]),
        );
    }
    Ok(())
}
