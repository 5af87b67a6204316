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

use pucl_core::ConstraintModel;
use pucl_core::{
    encode_f32, encoded_len_bound, Activation, FloatLayer, FloatModelSpec, Metadata, VerdictInfo,
    WeightLayout,
};

use crate::atomic::write_atomic_group;
use crate::conservative::VerdictReport;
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
/// `verdict`: what the conservative verdict's construction measured, for the file's metadata (None:
/// a plain model).
pub fn encode(
    zeta: &FloatMlp,
    d: f32,
    verdict: Option<&VerdictReport>,
    env: &dyn Environment,
    calibration: &[Vec<f32>],
    seed: u64,
) -> Result<Exported, ExportError> {
    let grid = env.grid();
    // The trainer divides by the standard deviation; the file's `scale` multiplies.
    let scale: Vec<f32> = zeta.norm.std.iter().map(|s| 1.0 / s).collect();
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
        scale: &scale,
        layers: &layers,
        threshold: d,
    };
    let names = env.state_names();
    let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut meta = Metadata::new(env.name(), &name_refs, seed);
    if let Some(v) = verdict {
        meta.verdict = VerdictInfo {
            members: v.members.min(u16::MAX as usize) as u16,
            calibration: v.calibration,
            held_out_feasible: v.held_out_feasible,
            spread: v.spread,
        };
    }

    let grid_points: Vec<Vec<f32>> = grid
        .as_ref()
        .map(|g| (0..g.len()).map(|i| g.point(i)).collect())
        .unwrap_or_default();
    let calib = || {
        calibration
            .iter()
            .chain(grid_points.iter())
            .map(|s| s.as_slice())
    };

    // First pass: encode without figures, measure, then encode again with them.
    let int8 = encode_int8(&spec, calib(), &meta)?;
    let report = {
        let model = ConstraintModel::from_bytes(&int8).map_err(ExportError::Encode)?;
        measure(zeta, d, grid.as_ref(), &grid_points, &model)
    };
    // Agreement compares two models on grid points (no truth involved); the IoUs stay out of the file.
    meta.agreement = report.agreement;
    let int8 = encode_int8(&spec, calib(), &meta)?;
    let mut buf = vec![0u8; encoded_len_bound(&spec, &meta)];
    let n = encode_f32(&spec, &meta, &mut buf).map_err(ExportError::Encode)?;
    buf.truncate(n);
    let report = ExportReport {
        int8_bytes: int8.len(),
        f32_bytes: buf.len(),
        ..report
    };
    Ok(Exported {
        int8,
        f32: buf,
        report,
    })
}

fn encode_int8<'s>(
    spec: &FloatModelSpec<'_>,
    calibration: impl Iterator<Item = &'s [f32]>,
    meta: &Metadata<'_>,
) -> Result<Vec<u8>, ExportError> {
    let mut buf = vec![0u8; encoded_len_bound(spec, meta)];
    let n =
        pucl_core::encode_int8(spec, calibration, meta, &mut buf).map_err(ExportError::Encode)?;
    buf.truncate(n);
    Ok(buf)
}

/// Float and int8 verdicts on the grid: both IoUs, agreement and bound violations.
fn measure(
    zeta: &FloatMlp,
    d: f32,
    grid: Option<&Grid>,
    points: &[Vec<f32>],
    model: &ConstraintModel<'_>,
) -> ExportReport {
    let bound = model.logit_error_bound().unwrap_or(f32::NAN);
    let logit_d = pucl_core::threshold_logit(d);
    let float_pred: Vec<bool> = points
        .iter()
        .map(|s| threshold::is_infeasible(zeta.zeta(s), d))
        .collect();
    let quant_pred: Vec<bool> = points.iter().map(|s| !model.is_feasible(s)).collect();
    let outside = points
        .iter()
        .zip(float_pred.iter().zip(&quant_pred))
        .filter(|(s, (a, b))| a != b && (zeta.logit(s) - logit_d).abs() > bound)
        .count();
    let (float_iou, quant_iou, agreement) = match grid {
        Some(g) => (
            g.iou(&float_pred),
            g.iou(&quant_pred),
            metrics::agreement(&float_pred, &quant_pred),
        ),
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

/// Writes the int8 model to `path`, the f32 model beside it (`<stem>-f32.pucl`) and the export manifest
/// (`<stem>.manifest.json`, see [`Manifest`]) so that a reader never sees a mixed pair.
///
/// "Never a mixed pair" means: [`read_pair`] returns an int8 and an f32 file of the *same* export (the
/// same call of `write`), never the int8 file of one export with the f32 file of another, even while
/// another process exports to the same path. How: all three files are written to temporaries and
/// flushed first (if one cannot be written, nothing is replaced); then they are renamed in the order
/// f32, int8, manifest, and the directory is flushed. The manifest names the export's generation and
/// each file's length and CRC-32 (its last four bytes); [`read_pair`] reads manifest, files, manifest
/// again and accepts only when both manifests are equal and both files match them, else it retries.
/// A reader that opens the two `.pucl` files directly, without the manifest, can still see a new int8
/// with an old f32 between the renames; the firmware build and `pucl inspect` read one file each.
pub fn write(exported: &Exported, path: &Path) -> Result<(), ExportError> {
    let f32p = f32_path(path);
    let manifest_p = manifest_path(path);
    let generation = std::fs::read(&manifest_p)
        .ok()
        .and_then(|b| serde_json::from_slice::<Manifest>(&b).ok())
        .map_or(1, |m| m.generation + 1);
    let name = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let manifest = Manifest {
        format: MANIFEST_FORMAT.into(),
        generation,
        int8: FileEntry::of(&name(path), &exported.int8),
        f32: FileEntry::of(&name(&f32p), &exported.f32),
    };
    let text = serde_json::to_string_pretty(&manifest).expect("a manifest serialises") + "\n";
    write_atomic_group(&[
        (&f32p, &exported.f32),
        (path, &exported.int8),
        (&manifest_p, text.as_bytes()),
    ])
    .map_err(|e| ExportError::Write(e.to_string()))
}

/// The manifest's `format` value.
pub const MANIFEST_FORMAT: &str = "pucl-export-manifest v1";

/// `<stem>.manifest.json`: which int8 and f32 files form one export.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`].
    pub format: String,
    /// 1 for the first export to this path, then one more per export.
    pub generation: u64,
    /// The int8 file.
    pub int8: FileEntry,
    /// The f32 file.
    pub f32: FileEntry,
}

/// One file of an export: its name (beside the manifest), length and CRC-32 (the `.pucl` file's own
/// last four bytes, little-endian).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FileEntry {
    /// File name, in the manifest's directory.
    pub file: String,
    /// Length in bytes.
    pub bytes: usize,
    /// The stored CRC-32 of the `.pucl` file.
    pub crc32: u32,
}

impl FileEntry {
    fn of(file: &str, bytes: &[u8]) -> Self {
        FileEntry {
            file: file.into(),
            bytes: bytes.len(),
            crc32: stored_crc(bytes),
        }
    }

    fn matches(&self, bytes: &[u8]) -> bool {
        bytes.len() == self.bytes && stored_crc(bytes) == self.crc32
    }
}

fn stored_crc(bytes: &[u8]) -> u32 {
    match bytes.len().checked_sub(4).and_then(|n| bytes.get(n..)) {
        Some(&[a, b, c, d]) => u32::from_le_bytes([a, b, c, d]),
        _ => 0,
    }
}

/// Reads the int8 model at `path` and its f32 variant as one export (see [`write`]): both files match
/// the manifest, which did not change while they were read. Retries (up to 200 times, 10 ms apart)
/// while an export is in progress. Without a manifest (files exported before it existed) the two
/// files are read as they are.
pub fn read_pair(path: &Path) -> Result<(Vec<u8>, Vec<u8>), String> {
    let read =
        |p: &Path| std::fs::read(p).map_err(|e| format!("cannot read '{}': {e}", p.display()));
    let manifest_p = manifest_path(path);
    let manifest = |p: &Path| -> Result<Option<Manifest>, String> {
        match std::fs::read(p) {
            Ok(b) => serde_json::from_slice(&b)
                .map(Some)
                .map_err(|e| format!("'{}': {e}", p.display())),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(format!("cannot read '{}': {e}", p.display())),
        }
    };
    for _ in 0..200 {
        let Some(before) = manifest(&manifest_p)? else {
            return Ok((read(path)?, read(&f32_path(path))?));
        };
        let int8 = read(path)?;
        let f32 = read(&f32_path(path))?;
        if manifest(&manifest_p)?.as_ref() == Some(&before)
            && before.int8.matches(&int8)
            && before.f32.matches(&f32)
        {
            return Ok((int8, f32));
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    Err(format!(
        "'{}': the int8/f32 pair kept changing while it was read (an export in progress?)",
        path.display()
    ))
}

/// The path of the f32 variant beside an int8 model path.
pub fn f32_path(path: &Path) -> std::path::PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!("{stem}-f32.pucl"))
}

/// The path of the export manifest beside an int8 model path (`<stem>.manifest.json`).
pub fn manifest_path(path: &Path) -> std::path::PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!("{stem}.manifest.json"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exported(int8: &[u8], f32: &[u8]) -> Exported {
        let report = ExportReport {
            float_iou: f32::NAN,
            quant_iou: f32::NAN,
            agreement: f32::NAN,
            disagreements_outside_bound: 0,
            logit_error_bound: 0.0,
            int8_bytes: int8.len(),
            f32_bytes: f32.len(),
        };
        Exported {
            int8: int8.to_vec(),
            f32: f32.to_vec(),
            report,
        }
    }

    /// Two exports alternate on one path from a writer thread while readers read: `read_pair` never
    /// returns a mixed pair (direct reads of the two files, for comparison, can).
    #[test]
    fn readers_never_see_a_mixed_pair() {
        let a = exported(
            include_bytes!("../../core/tests/data/circle-handmade.pucl"),
            include_bytes!("../../core/tests/data/circle-handmade-f32.pucl"),
        );
        let b = exported(
            include_bytes!("../../models/point-circle.pucl"),
            include_bytes!("../../models/point-circle-f32.pucl"),
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.pucl");
        write(&a, &path).unwrap();
        let stop = std::sync::atomic::AtomicBool::new(false);
        let (mut pairs, mut direct_mixed) = (0usize, 0usize);
        std::thread::scope(|s| {
            s.spawn(|| {
                for k in 0..400 {
                    write(if k % 2 == 0 { &b } else { &a }, &path).unwrap();
                }
                stop.store(true, std::sync::atomic::Ordering::SeqCst);
            });
            while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                let (i, f) = read_pair(&path).unwrap();
                assert!(
                    (i == a.int8 && f == a.f32) || (i == b.int8 && f == b.f32),
                    "mixed pair returned"
                );
                pairs += 1;
                let (i, f) = (
                    std::fs::read(&path).unwrap(),
                    std::fs::read(f32_path(&path)).unwrap(),
                );
                direct_mixed += usize::from((i == a.int8) != (f == a.f32));
            }
        });
        eprintln!("read_pair: {pairs} consistent pairs; direct reads of the two files: {direct_mixed} mixed");
        assert!(pairs > 0);
        let m: Manifest =
            serde_json::from_slice(&std::fs::read(manifest_path(&path)).unwrap()).unwrap();
        assert_eq!(m.generation, 401);
        assert_eq!(read_pair(&path).unwrap(), (a.int8.clone(), a.f32.clone()));
        // Only the three files remain (no temporaries).
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 3);
    }
}
