//! PNG plots in the style of the paper's figures, drawn with `plotters`.
//!
//! * [`constraint_heatmap`]: the learned constraint ζθ(x, y) as a red (ζ = 0, infeasible) → white
//!   (ζ = 0.5) → light blue (ζ = 1, feasible) colour map, with the *true* infeasible region hatched in
//!   dark red and outlined by a dark-red line (with a white halo so it stays visible on red), the
//!   learned boundary ζθ = d as a solid black line, the naive boundary ζθ = 0.5 dashed, demonstrations
//!   in green, policy samples in (small) red and memory-buffer states in yellow; axes "x"/"y", a
//!   colour bar (with d and 0.5 marked) and a legend.
//! * [`curves`]: metric-over-timesteps curves (IoU, violation rate), one line per [`Series`], an
//!   optional mean ± std band, and a legend.
//!
//! The module takes plain data (slices, numbers, strings) and the grid's axis type
//! [`GridAxis`] (the one [`crate::env::Grid`] uses, so a plot samples exactly the IoU grid); it
//! writes through [`crate::atomic`] and depends on no other trainer module. Contours are computed
//! from the grid by marching squares ([`marching_squares`], [`contour_lines`]).
//!
//! Files: `error.rs` ([`PlotError`], the axis check), `contour.rs` (grid layout, marching
//! squares), `style.rs` (colours), `text.rs` (font, tick labels), `output.rs` (rendering into a PNG
//! written atomically), `heatmap.rs` (the constraint heatmap), `legend.rs` (legend boxes and the ζ
//! colour bar), `curves.rs` (the metric curves and their tests), `tests.rs` (the heatmap's tests and
//! the PNG-decoding helpers of all plot tests). No file imports from this one.
//!
//! **Fonts.** Text is rendered with plotters' pure-Rust `ab_glyph` font support from DejaVu Sans,
//! embedded with `include_bytes!` (`trainer/assets/DejaVuSans.ttf`, licence next to it), so no
//! fontconfig/freetype system library is needed at build or run time.
//!
//! **Atomic output.** Every plot is rendered and encoded in memory, then written with
//! [`crate::atomic::write_atomic`] (a temporary sibling, flushed, renamed onto the final path): a
//! crash or an error never leaves a partial PNG under the final name. The output is always PNG,
//! whatever the extension of `path`. The destination directory must exist.
//!
//! **Empty or bad input.** A heatmap needs a non-empty grid whose value (and mask) lengths match the
//! axes, otherwise [`PlotError::InvalidInput`] is returned and nothing is written. Empty point sets
//! are fine. [`curves`] with no series, or with only empty series, writes a valid plot with empty
//! axes and a "no data" note; series whose `x`/`mean`/`std` lengths differ are rejected with
//! [`PlotError::InvalidInput`]. Non-finite values are skipped (curves) or drawn grey and left out of
//! the contours (heatmap). Nothing in this module panics on user data.

mod contour;
mod curves;
mod error;
mod heatmap;
mod legend;
mod output;
mod style;
#[cfg(test)]
mod tests;
mod text;

pub use crate::env::GridAxis;
pub use contour::{contour_lines, grid_from_fn, grid_index, marching_squares};
pub use curves::{curves, Series, CURVES_SIZE};
pub use error::PlotError;
pub use heatmap::{constraint_heatmap, heatmap_size, ConservativeOverlay, HeatmapSpec};
