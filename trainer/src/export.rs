//! Export: quantise ζθ to int8 with `pucl-core`'s quantiser, measure float/int8 agreement and both IoUs
//! on the grid, record the agreement in the metadata, and write the `.pucl` files atomically.
//!
//! The IoUs use the true constraint, so they are reported (CLI, logs) but *not* written into the file:
//! a model's bytes depend only on the demonstrations, the configuration and the seed (the no-peeking
//! test trains with and without the true constraint and compares the files). The files' `float_iou`
//! and `quant_iou` fields are NaN ("unknown"); `pucl inspect` evaluates a model against a built-in
//! environment's true constraint when asked.
//!
//! Calibration (the input box in which the int8 model's error bound holds) uses the demonstration
//! states, the policy's states and the IoU grid: the region where the model is queried.

use std::path::Path;

use pucl_core::model::Activation;
use pucl_core::quant::{self, FloatLayer, FloatModelSpec, Metadata, WeightLayout};
use pucl_core::ConstraintModel;

use crate::atomic::write_atomic;
use crate::env::{Environment, Grid};
use crate::metrics;
use crate::pu::{threshold, FloatMlp};

/// What an export measured.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportReport {
    /// IoU of the float classifier at `d` on the grid (NaN without a grid).
    pub float_iou: f32,
    /// IoU of the int8 model loaded by `pucl-core` (NaN without a grid).
    pub quant_iou: f32,
    /// Fraction of grid points where the float and int8 verdicts agree (NaN without a grid).
    pub agreement: f32,
    /// Grid points where they disagree although `|logit − logit(d)|` exceeds the documented bound
    /// (must be 0).
    pub disagreements_outside_bound: usize,
    /// The int8 model's logit error bound.
    pub logit_error_bound: f32,
    /// Size of the int8 file.
    pub int8_bytes: usize,
    /// Size of the f32 file.
    pub f32_bytes: usize,
}

/// Export errors.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The quantiser or the loader rejected the model.
    #[error("cannot encode the model: {0}")]
    Encode(pucl_core::ModelError),
    /// Writing failed.
    #[error("{0}")]
    Write(String),
}

/// The encoded models and what was measured.
pub struct Exported {
    /// The int8 `.pucl` bytes.
    pub int8: Vec<u8>,
    /// The f32 `.pucl` bytes.
    pub f32: Vec<u8>,
    /// The measurements (also stored in both files' metadata).
    pub report: ExportReport,
}

/// Encodes ζθ (with threshold `d`) as int8 and f32 `.pucl` models and measures them on the grid.
pub fn encode(
    zeta: &FloatMlp,
    d: f32,
    env: &dyn Environment,
    calibration: &[Vec<f32>],
    seed: u64,
) -> Result<Exported, ExportError> {
    let grid = env.grid();
    let inv_scale: Vec<f32> = zeta.norm.scale.iter().map(|s| 1.0 / s).collect();
    let layers: Vec<FloatLayer<'_>> = zeta
        .layers
        .iter()
        .enumerate()
        .map(|(k, l)| FloatLayer {
            in_dim: l.inputs,
            out_dim: l.outputs,
            weights: &l.weights,
            layout: WeightLayout::InOut,
            bias: &l.bias,
            activation: if k + 1 == zeta.layers.len() {
                Activation::Identity
            } else {
                Activation::LeakyRelu { slope: zeta.slope }
            },
        })
        .collect();
    let spec = FloatModelSpec {
        state_dim: env.state_dim(),
        inputs: &zeta.inputs,
        mean: &zeta.norm.mean,
        scale: &inv_scale,
        layers: &layers,
        threshold: d,
    };
    let names = env.state_names();
    let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut meta = Metadata::new(env.name(), &name_refs, seed);

    let grid_points: Vec<Vec<f32>> = grid.as_ref().map(|g| (0..g.len()).map(|i| g.point(i)).collect()).unwrap_or_default();
    let calib = || calibration.iter().chain(grid_points.iter()).map(|s| s.as_slice());

    // First pass: encode without figures, measure, then encode again with them.
    let int8 = encode_int8(&spec, calib(), &meta)?;
    let report = {
        let model = ConstraintModel::from_bytes(&int8).map_err(ExportError::Encode)?;
        measure(zeta, d, grid.as_ref(), &grid_points, &model)
    };
    // Agreement compares two models on grid points (no truth involved); the IoUs stay out of the file.
    meta.agreement = report.agreement;
    let int8 = encode_int8(&spec, calib(), &meta)?;
    let mut buf = vec![0u8; quant::encoded_len_bound(&spec, &meta)];
    let n = quant::encode_f32(&spec, &meta, &mut buf).map_err(ExportError::Encode)?;
    buf.truncate(n);
    let report = ExportReport { int8_bytes: int8.len(), f32_bytes: buf.len(), ..report };
    Ok(Exported { int8, f32: buf, report })
}

fn encode_int8<'s>(
    spec: &FloatModelSpec<'_>,
    calibration: impl Iterator<Item = &'s [f32]>,
    meta: &Metadata<'_>,
) -> Result<Vec<u8>, ExportError> {
    let mut buf = vec![0u8; quant::encoded_len_bound(spec, meta)];
    let n = quant::encode_int8(spec, calibration, meta, &mut buf).map_err(ExportError::Encode)?;
    buf.truncate(n);
    Ok(buf)
}

/// Float and int8 verdicts on the grid: both IoUs, agreement and bound violations.
fn measure(zeta: &FloatMlp, d: f32, grid: Option<&Grid>, points: &[Vec<f32>], model: &ConstraintModel<'_>) -> ExportReport {
    let bound = model.logit_error_bound().unwrap_or(f32::NAN);
    let logit_d = (d / (1.0 - d)).ln();
    let float_pred: Vec<bool> = points.iter().map(|s| threshold::is_infeasible(zeta.zeta(s), d)).collect();
    let quant_pred: Vec<bool> = points.iter().map(|s| !model.is_feasible(s)).collect();
    let outside = points
        .iter()
        .zip(float_pred.iter().zip(&quant_pred))
        .filter(|(s, (a, b))| a != b && (zeta.logit(s) - logit_d).abs() > bound)
        .count();
    let (float_iou, quant_iou, agreement) = match grid {
        Some(g) => (g.iou(&float_pred), g.iou(&quant_pred), metrics::agreement(&float_pred, &quant_pred)),
        None => (f32::NAN, f32::NAN, f32::NAN),
    };
    ExportReport {
        float_iou,
        quant_iou,
        agreement,
        disagreements_outside_bound: outside,
        logit_error_bound: bound,
        int8_bytes: 0,
        f32_bytes: 0,
    }
}

/// Writes the int8 model to `path` and the f32 model beside it (`<stem>-f32.pucl`), atomically.
pub fn write(exported: &Exported, path: &Path) -> Result<(), ExportError> {
    write_atomic(path, &exported.int8).map_err(|e| ExportError::Write(e.to_string()))?;
    write_atomic(&f32_path(path), &exported.f32).map_err(|e| ExportError::Write(e.to_string()))
}

/// The path of the f32 variant beside an int8 model path.
pub fn f32_path(path: &Path) -> std::path::PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!("{stem}-f32.pucl"))
}
