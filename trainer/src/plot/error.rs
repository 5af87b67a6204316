//! The plots' error type and the check that an axis can be plotted.

use std::path::PathBuf;

use crate::env::GridAxis;

/// Errors of the plotting functions.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The input data cannot be plotted (empty grid, length mismatch, bad axis, ...). Nothing was
    /// written.
    #[error("invalid plot input: {0}")]
    InvalidInput(String),
    /// The plotters backend failed while drawing or encoding the PNG. The final file was not touched.
    #[error("plotting failed for {path}: {message}")]
    Backend {
        /// Final output path of the plot.
        path: PathBuf,
        /// The backend's error message.
        message: String,
    },
    /// Creating, syncing or renaming the output file failed. The final file was not touched.
    #[error("cannot write plot {path}: {source}")]
    Io {
        /// The file that could not be written (the temporary file or the final path).
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The embedded font could not be registered with plotters (a corrupt build).
    #[error("the embedded plot font could not be loaded")]
    Font,
}

/// The number of samples of a plot axis, or [`PlotError::InvalidInput`] when it has none or its start
/// or step cannot place a sample (not finite, step not positive).
pub(super) fn samples(axis: &GridAxis, name: &str) -> Result<usize, PlotError> {
    let placeable = axis.start.is_finite() && axis.step.is_finite() && axis.step > 0.0;
    if axis.count == 0 || !placeable {
        return Err(PlotError::InvalidInput(format!(
            "{name} axis from {} with step {} has {} samples",
            axis.start, axis.step, axis.count
        )));
    }
    Ok(axis.count)
}
