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
//! The module takes plain data only (slices, numbers, strings) and has no dependency on the other
//! trainer modules. Contours are computed from the grid by marching squares
//! ([`marching_squares`], [`contour_lines`]).
//!
//! **Fonts.** Text is rendered with plotters' pure-Rust `ab_glyph` font support from DejaVu Sans,
//! embedded with `include_bytes!` (`trainer/assets/DejaVuSans.ttf`, licence next to it), so no
//! fontconfig/freetype system library is needed at build or run time.
//!
//! **Atomic output.** Every plot is rendered into a temporary file in the destination directory
//! (`<stem>.<pid>-<n>.tmp.png`), flushed to disk, then renamed onto the final path: a crash or an
//! error never leaves a partial PNG under the final name (the temporary file is removed on error).
//! The output is always PNG, whatever the extension of `path`. The destination directory must exist.
//!
//! **Empty or bad input.** A heatmap needs a non-empty grid whose value (and mask) lengths match the
//! axes, otherwise [`PlotError::InvalidInput`] is returned and nothing is written. Empty point sets
//! are fine. [`curves`] with no series, or with only empty series, writes a valid plot with empty
//! axes and a "no data" note; series whose `x`/`mean`/`std` lengths differ are rejected with
//! [`PlotError::InvalidInput`]. Non-finite values are skipped (curves) or drawn grey and left out of
//! the contours (heatmap). Nothing in this module panics on user data.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{register_font, FontStyle};

/// DejaVu Sans (Bitstream Vera licence, see `trainer/assets/DejaVuSans-LICENSE.txt`).
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Font family name under which the embedded font is registered (plotters' default family).
const FONT: &str = "sans-serif";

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

// ---------------------------------------------------------------------------------------------
// Grid
// ---------------------------------------------------------------------------------------------

/// A regular sampling axis: samples `start + i·step` for `i = 0, 1, …` while `< end`
/// (half-open range `[start, end)`, e.g. `x ∈ [−13, 13)` with step 0.1 gives 260 samples).
///
/// The plot's axis spans exactly `[start, end]`; each sample is drawn at its own coordinate
/// (bilinear interpolation in between).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridAxis {
    /// First sample (inclusive lower end of the range).
    pub start: f32,
    /// Exclusive upper end of the range.
    pub end: f32,
    /// Distance between samples (> 0).
    pub step: f32,
}

impl GridAxis {
    /// Axis with samples `start, start + step, …` below `end`.
    pub fn new(start: f32, end: f32, step: f32) -> Self {
        Self { start, end, step }
    }

    /// Axis of exactly `count` samples `start + i·step` (`end = start + count·step`), e.g. to mirror
    /// an axis given by start, step and count such as the environment's IoU grid.
    pub fn from_count(start: f32, step: f32, count: usize) -> Self {
        Self {
            start,
            end: (start as f64 + count as f64 * step as f64) as f32,
            step,
        }
    }

    /// Number of samples: the count of `i ≥ 0` with `start + i·step < end` (with a 1e-4·step
    /// tolerance so that `[−13, 13)` step 0.1 gives exactly 260). Zero for an empty or invalid axis.
    pub fn len(&self) -> usize {
        let (s, e, h) = (self.start as f64, self.end as f64, self.step as f64);
        if !(s.is_finite() && e.is_finite() && h.is_finite()) || h <= 0.0 || e <= s {
            return 0;
        }
        ((e - s) / h - 1e-4).ceil().max(0.0) as usize
    }

    /// Whether the axis has no sample.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Coordinate of sample `i` (`start + i·step`, computed in f64).
    pub fn value(&self, i: usize) -> f32 {
        (self.start as f64 + i as f64 * self.step as f64) as f32
    }

    /// Fractional sample index of coordinate `v` (`(v − start) / step`).
    fn index_of(&self, v: f64) -> f64 {
        (v - self.start as f64) / self.step as f64
    }

    fn check(&self, name: &str) -> Result<usize, PlotError> {
        let n = self.len();
        if n == 0 {
            return Err(PlotError::InvalidInput(format!(
                "{name} axis [{}, {}) with step {} has no samples",
                self.start, self.end, self.step
            )));
        }
        Ok(n)
    }
}

/// Index of grid sample `(ix, iy)` in the row-major grid layout used throughout this module:
/// **x outer, y inner**, i.e. `ix · ny + iy` where `ny = y.len()`.
pub fn grid_index(ix: usize, iy: usize, ny: usize) -> usize {
    ix * ny + iy
}

/// Samples `f(x, y)` on the grid in the layout of [`grid_index`] (x outer, y inner).
/// Convenience for callers that have a closure (e.g. a classifier) instead of a filled grid.
pub fn grid_from_fn(x: &GridAxis, y: &GridAxis, f: impl Fn(f32, f32) -> f32) -> Vec<f32> {
    let (nx, ny) = (x.len(), y.len());
    let mut out = Vec::with_capacity(nx * ny);
    for ix in 0..nx {
        let xv = x.value(ix);
        for iy in 0..ny {
            out.push(f(xv, y.value(iy)));
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Marching squares
// ---------------------------------------------------------------------------------------------

/// A grid edge on which a contour crosses: `H(ix, iy)` joins samples `(ix, iy)`–`(ix+1, iy)`,
/// `V(ix, iy)` joins `(ix, iy)`–`(ix, iy+1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Edge {
    H(usize, usize),
    V(usize, usize),
}

/// Crossing segments of one level, as pairs of grid edges; `None` if the lengths do not match.
fn crossing_edges(values: &[f32], nx: usize, ny: usize, level: f32) -> Option<Vec<[Edge; 2]>> {
    if values.len() != nx.checked_mul(ny)? {
        return None;
    }
    let mut segs = Vec::new();
    if nx < 2 || ny < 2 || !level.is_finite() {
        return Some(segs);
    }
    let v = |ix: usize, iy: usize| values[grid_index(ix, iy, ny)];
    for ix in 0..nx - 1 {
        for iy in 0..ny - 1 {
            // Corners counter-clockwise from bottom-left, edges bottom, right, top, left.
            let c = [v(ix, iy), v(ix + 1, iy), v(ix + 1, iy + 1), v(ix, iy + 1)];
            if c.iter().any(|z| !z.is_finite()) {
                continue;
            }
            let above = c.map(|z| z >= level);
            let edges = [
                Edge::H(ix, iy),
                Edge::V(ix + 1, iy),
                Edge::H(ix, iy + 1),
                Edge::V(ix, iy),
            ];
            let crossed: Vec<usize> = (0..4).filter(|&k| above[k] != above[(k + 1) % 4]).collect();
            match crossed.len() {
                2 => segs.push([edges[crossed[0]], edges[crossed[1]]]),
                4 => {
                    // Saddle: decide with the cell-centre average which diagonal is connected.
                    let centre_above = (c[0] + c[1] + c[2] + c[3]) / 4.0 >= level;
                    if centre_above == above[0] {
                        // Corners 0 and 2 connected: cut off corners 1 (edges 0,1) and 3 (edges 2,3).
                        segs.push([edges[0], edges[1]]);
                        segs.push([edges[2], edges[3]]);
                    } else {
                        // Corner 0 isolated (edges 3,0), corner 2 isolated (edges 1,2).
                        segs.push([edges[3], edges[0]]);
                        segs.push([edges[1], edges[2]]);
                    }
                }
                _ => {}
            }
        }
    }
    Some(segs)
}

/// Position of the level crossing on an edge, in fractional grid-index units `(ix, iy)`.
fn edge_point(values: &[f32], ny: usize, level: f32, e: Edge) -> (f32, f32) {
    let lerp = |a: f32, b: f32| {
        let d = b - a;
        if d == 0.0 {
            0.5
        } else {
            ((level - a) / d).clamp(0.0, 1.0)
        }
    };
    match e {
        Edge::H(ix, iy) => {
            let t = lerp(
                values[grid_index(ix, iy, ny)],
                values[grid_index(ix + 1, iy, ny)],
            );
            (ix as f32 + t, iy as f32)
        }
        Edge::V(ix, iy) => {
            let t = lerp(
                values[grid_index(ix, iy, ny)],
                values[grid_index(ix, iy + 1, ny)],
            );
            (ix as f32, iy as f32 + t)
        }
    }
}

/// Marching squares: the line segments where the piecewise-linear interpolation of `values`
/// crosses `level`, one or two per grid cell.
///
/// `values` is an `nx × ny` grid in the layout of [`grid_index`] (x outer, y inner). A sample
/// counts as "above" when `value ≥ level`; crossings are linearly interpolated along cell edges;
/// saddle cells are resolved with the cell-centre average. Cells with a non-finite corner are
/// skipped. Points are in **fractional grid-index units** `(ix, iy)`; see [`contour_lines`] for
/// stitched polylines in data coordinates. Returns an empty list when `values.len() != nx · ny`,
/// when the grid is smaller than 2 × 2, or when `level` is not finite.
pub fn marching_squares(values: &[f32], nx: usize, ny: usize, level: f32) -> Vec<[(f32, f32); 2]> {
    crossing_edges(values, nx, ny, level)
        .unwrap_or_default()
        .into_iter()
        .map(|[a, b]| {
            [
                edge_point(values, ny, level, a),
                edge_point(values, ny, level, b),
            ]
        })
        .collect()
}

/// The `level` contour of a grid as polylines in data coordinates: marching-squares segments
/// ([`marching_squares`]) stitched end to end. A closed contour is returned with its first point
/// repeated at the end.
///
/// `values` is laid out as in [`grid_index`] over the samples of `x` and `y`.
/// Errors with [`PlotError::InvalidInput`] if an axis is empty or `values.len() != x.len() · y.len()`.
pub fn contour_lines(
    values: &[f32],
    x: &GridAxis,
    y: &GridAxis,
    level: f32,
) -> Result<Vec<Vec<(f32, f32)>>, PlotError> {
    let nx = x.check("x")?;
    let ny = y.check("y")?;
    let segs = crossing_edges(values, nx, ny, level).ok_or_else(|| {
        PlotError::InvalidInput(format!(
            "grid has {} values but the axes have {nx} × {ny} = {} samples",
            values.len(),
            nx * ny
        ))
    })?;
    let chains = stitch(&segs);
    let to_data = |(gx, gy): (f32, f32)| {
        (
            (x.start as f64 + gx as f64 * x.step as f64) as f32,
            (y.start as f64 + gy as f64 * y.step as f64) as f32,
        )
    };
    Ok(chains
        .into_iter()
        .map(|chain| {
            chain
                .into_iter()
                .map(|e| to_data(edge_point(values, ny, level, e)))
                .collect()
        })
        .collect())
}

/// Joins segments that share an edge into chains of edges.
fn stitch(segs: &[[Edge; 2]]) -> Vec<Vec<Edge>> {
    let mut at: HashMap<Edge, Vec<usize>> = HashMap::with_capacity(segs.len() * 2);
    for (i, s) in segs.iter().enumerate() {
        at.entry(s[0]).or_default().push(i);
        at.entry(s[1]).or_default().push(i);
    }
    let mut used = vec![false; segs.len()];
    let mut chains = Vec::new();
    // Walks from edge `from` across unused segments, appending the far ends.
    let walk = |start: Edge, used: &mut Vec<bool>, out: &mut Vec<Edge>| {
        let mut cur = start;
        loop {
            let next = at
                .get(&cur)
                .and_then(|list| list.iter().copied().find(|&j| !used[j]));
            let Some(j) = next else { break };
            used[j] = true;
            let s = segs[j];
            cur = if s[0] == cur { s[1] } else { s[0] };
            out.push(cur);
        }
    };
    for i in 0..segs.len() {
        if used[i] {
            continue;
        }
        used[i] = true;
        let [a, b] = segs[i];
        let mut forward = vec![a, b];
        walk(b, &mut used, &mut forward);
        if forward.last() != Some(&a) {
            // Open chain: extend backwards from `a` too.
            let mut backward = Vec::new();
            walk(a, &mut used, &mut backward);
            backward.reverse();
            backward.extend(forward);
            forward = backward;
        }
        chains.push(forward);
    }
    chains
}

// ---------------------------------------------------------------------------------------------
// Colours and styling
// ---------------------------------------------------------------------------------------------

/// Colour of the true constraint (boundary line and hatching).
const TRUE_COLOR: RGBColor = RGBColor(120, 0, 15);
/// Demonstrations.
const DEMO_COLOR: RGBColor = RGBColor(20, 170, 40);
/// Policy samples.
const POLICY_COLOR: RGBColor = RGBColor(230, 20, 20);
/// Outline of the policy dots (dark red, so that dense policy samples stay red).
const POLICY_EDGE: RGBColor = RGBColor(100, 0, 0);
/// Memory-buffer states.
const MEMORY_COLOR: RGBColor = RGBColor(255, 225, 0);
/// The conservative verdict's boundary.
const CONSERVATIVE_COLOR: RGBColor = RGBColor(20, 60, 200);
/// The stipple of the members' disagreement band.
const BAND_COLOR: RGBColor = RGBColor(60, 60, 60);
/// Non-finite ζ values.
const NAN_COLOR: RGBColor = RGBColor(150, 150, 150);
/// Outline of the point markers.
const OUTLINE: RGBColor = RGBColor(30, 30, 30);

/// Line colours of the curves (matplotlib's tab10).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// ζ → colour: red (0, infeasible) → white (0.5) → light blue (1, feasible), like the paper.
fn zeta_color(z: f32) -> RGBColor {
    const STOPS: [(f32, [f32; 3]); 5] = [
        (0.0, [200.0, 35.0, 45.0]),
        (0.25, [240.0, 140.0, 110.0]),
        (0.5, [248.0, 246.0, 244.0]),
        (0.75, [180.0, 214.0, 234.0]),
        (1.0, [118.0, 172.0, 214.0]),
    ];
    if !z.is_finite() {
        return NAN_COLOR;
    }
    let z = z.clamp(0.0, 1.0);
    let mut k = 0;
    while k + 2 < STOPS.len() && z > STOPS[k + 1].0 {
        k += 1;
    }
    let (z0, c0) = STOPS[k];
    let (z1, c1) = STOPS[k + 1];
    let t = ((z - z0) / (z1 - z0)).clamp(0.0, 1.0);
    let ch = |i: usize| (c0[i] + (c1[i] - c0[i]) * t).round() as u8;
    RGBColor(ch(0), ch(1), ch(2))
}

fn blend(a: RGBColor, b: RGBColor, t: f32) -> RGBColor {
    let ch = |x: u8, y: u8| (x as f32 + (y as f32 - x as f32) * t).round() as u8;
    RGBColor(ch(a.0, b.0), ch(a.1, b.1), ch(a.2, b.2))
}

fn font(size: f64) -> TextStyle<'static> {
    (FONT, size).into_font().color(&BLACK)
}

/// Registers the embedded font with plotters once per process.
fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok());
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// Short number format for tick labels: 0, 250k, 1.5M, 0.25, …
fn short_number(v: f64) -> String {
    fn trim(s: String) -> String {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    }
    let a = v.abs();
    if a >= 1e9 {
        format!("{}G", trim(format!("{:.2}", v / 1e9)))
    } else if a >= 1e6 {
        format!("{}M", trim(format!("{:.2}", v / 1e6)))
    } else if a >= 1e3 {
        format!("{}k", trim(format!("{:.2}", v / 1e3)))
    } else if a == 0.0 {
        "0".to_string()
    } else if a >= 1.0 {
        trim(format!("{v:.2}"))
    } else {
        trim(format!("{v:.3}"))
    }
}

// ---------------------------------------------------------------------------------------------
// Atomic PNG output
// ---------------------------------------------------------------------------------------------

type Root<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Temporary sibling of `path`: `<stem>.<pid>-<n>.tmp.png` in the same directory.
fn temp_path(path: &Path) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "plot".to_string());
    path.with_file_name(format!("{stem}.{}-{n}.tmp.png", std::process::id()))
}

/// Renders with `draw` into a temporary PNG next to `path`, syncs it and renames it onto `path`.
fn write_png_atomically(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Root<'_>) -> Result<(), String>,
) -> Result<(), PlotError> {
    ensure_font()?;
    if path.file_name().is_none() {
        return Err(PlotError::InvalidInput(format!(
            "{} is not a file path",
            path.display()
        )));
    }
    let tmp = temp_path(path);
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| PlotError::Io { path: p, source }
    };
    // Creating the file first turns an unwritable directory into a clear I/O error.
    let file = fs::File::create(&tmp).map_err(io(&tmp))?;
    let mut pixels = vec![0u8; size.0 as usize * size.1 as usize * 3];
    let rendered = {
        let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        let r = draw(&root).and_then(|()| root.present().map_err(|e| e.to_string()));
        drop(root); // the backend is gone before its buffer is read below
        r
    }
    .and_then(|()| encode_png(file, size, &pixels).map_err(|e| format!("PNG encoding: {e}")));
    let finished = rendered
        .map_err(|message| PlotError::Backend {
            path: path.to_path_buf(),
            message,
        })
        .and_then(|()| {
            fs::File::open(&tmp)
                .and_then(|f| f.sync_all())
                .map_err(io(&tmp))
        })
        .and_then(|()| fs::rename(&tmp, path).map_err(io(path)));
    if finished.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    finished
}

/// Writes RGB pixels as a PNG: indexed colour where the picture has at most 256 colours (curves),
/// else RGB; best compression with adaptive filtering either way (heatmaps are several times smaller
/// than plotters' own encoding).
fn encode_png(file: fs::File, size: (u32, u32), rgb: &[u8]) -> Result<(), png::EncodingError> {
    let mut palette: Vec<[u8; 3]> = Vec::new();
    let mut index = std::collections::HashMap::new();
    let mut indexed = Vec::with_capacity(rgb.len() / 3);
    for px in rgb.chunks_exact(3) {
        let c = [px[0], px[1], px[2]];
        let next = palette.len();
        let i = *index.entry(c).or_insert(next);
        if i == next {
            if next == 256 {
                break;
            }
            palette.push(c);
        }
        indexed.push(i as u8);
    }
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), size.0, size.1);
    encoder.set_compression(png::Compression::Best);
    encoder.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
    let fits = indexed.len() * 3 == rgb.len();
    if fits {
        encoder.set_color(png::ColorType::Indexed);
        encoder.set_palette(palette.concat());
    } else {
        encoder.set_color(png::ColorType::Rgb);
    }
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    if fits {
        writer.write_image_data(&indexed)?;
    } else {
        // Smooth gradients (heatmaps): 5 bits per channel, invisible on a colour scale but half the
        // bytes after compression.
        let posterised: Vec<u8> = rgb.iter().map(|&v| (v & 0xF8) | (v >> 5)).collect();
        writer.write_image_data(&posterised)?;
    }
    writer.finish()
}

// ---------------------------------------------------------------------------------------------
// Heatmap
// ---------------------------------------------------------------------------------------------

/// Everything a constraint heatmap shows. All slices are borrowed; grids use the layout of
/// [`grid_index`] (x outer, y inner) over the samples of `x` and `y`.
#[derive(Debug, Clone, Copy)]
pub struct HeatmapSpec<'a> {
    /// Title drawn above the plot (e.g. `"point-circle, iteration 12, IoU 0.87"`).
    pub title: &'a str,
    /// Horizontal axis (the robot's x coordinate).
    pub x: GridAxis,
    /// Vertical axis (the robot's y coordinate).
    pub y: GridAxis,
    /// Learned ζθ on the grid, `x.len() · y.len()` values (see [`grid_from_fn`] for a closure).
    pub zeta: &'a [f32],
    /// True infeasible mask on the same grid (`true` = infeasible), hatched and outlined in dark
    /// red; `None` when the true constraint is unknown (user-supplied demonstrations).
    pub true_infeasible: Option<&'a [bool]>,
    /// Decision threshold d: states with ζθ ≤ d are infeasible; drawn as the solid black contour.
    /// (The ζθ = 0.5 contour is always drawn dashed.)
    pub threshold: f32,
    /// Demonstration states `(x, y)`, green.
    pub demos: &'a [(f32, f32)],
    /// Policy states `(x, y)`, small red dots.
    pub policy: &'a [(f32, f32)],
    /// Memory-buffer states `(x, y)`, yellow.
    pub memory: &'a [(f32, f32)],
    /// The exported conservative verdict, if any: its boundary (solid blue) and the band where its
    /// ensemble members disagree (grey stipple).
    pub conservative: Option<ConservativeOverlay<'a>>,
}

/// The conservative verdict drawn over a heatmap ([`HeatmapSpec::conservative`]).
#[derive(Clone, Copy, Debug)]
pub struct ConservativeOverlay<'a> {
    /// The distilled network's logit on the grid (feasible where > 0), same layout as `zeta`.
    pub margin: &'a [f32],
    /// `true` where the members disagree, same layout.
    pub disagreement: &'a [bool],
    /// Number of members (for the legend).
    pub members: usize,
}

/// Pixel layout of a heatmap image.
#[derive(Debug, Clone, Copy)]
struct HeatLayout {
    size: (u32, u32),
    /// Top-left corner of the chart area (axis labels + plot).
    chart_origin: (i32, i32),
    /// Size of the plotting area proper.
    plot: (u32, u32),
    /// Left edge of the side panel (legend + colour bar).
    panel_x: i32,
}

const TITLE_H: u32 = 46;
const Y_LABEL_W: u32 = 62;
const X_LABEL_H: u32 = 54;
const PANEL_GAP: u32 = 28;
const PANEL_W: u32 = 250;
const PLOT_LONG_SIDE: f64 = 620.0;
const PLOT_SHORT_MIN: f64 = 260.0;
const PANEL_MIN_H: u32 = 420;

fn heat_layout(x: &GridAxis, y: &GridAxis) -> HeatLayout {
    let w = (x.end - x.start).abs().max(f32::MIN_POSITIVE) as f64;
    let h = (y.end - y.start).abs().max(f32::MIN_POSITIVE) as f64;
    // Equal scale on both axes, longest side PLOT_LONG_SIDE pixels.
    let (pw, ph) = if w >= h {
        (PLOT_LONG_SIDE, (PLOT_LONG_SIDE * h / w).max(PLOT_SHORT_MIN))
    } else {
        ((PLOT_LONG_SIDE * w / h).max(PLOT_SHORT_MIN), PLOT_LONG_SIDE)
    };
    let (pw, ph) = (pw.round() as u32, ph.round() as u32);
    let body_h = (ph + X_LABEL_H).max(PANEL_MIN_H);
    let width = 12 + Y_LABEL_W + pw + PANEL_GAP + PANEL_W + 8;
    let height = TITLE_H + body_h + 10;
    HeatLayout {
        size: (width, height),
        chart_origin: (12, (TITLE_H + (body_h - ph - X_LABEL_H) / 2) as i32),
        plot: (pw, ph),
        panel_x: (12 + Y_LABEL_W + pw + PANEL_GAP) as i32,
    }
}

/// Pixel size `(width, height)` of the PNG that [`constraint_heatmap`] writes for these axes.
/// The plotting area keeps the data's aspect ratio (longest side 620 px, shortest at least 260 px),
/// with a 250 px side panel for the legend and colour bar.
pub fn heatmap_size(x: &GridAxis, y: &GridAxis) -> (u32, u32) {
    heat_layout(x, y).size
}

/// Writes the constraint heatmap described by `spec` as a PNG to `path` (atomically; see the
/// module docs). The image size is [`heatmap_size`]`(&spec.x, &spec.y)`.
///
/// Errors: [`PlotError::InvalidInput`] if an axis has no sample, `spec.zeta` or
/// `spec.true_infeasible` does not have `x.len() · y.len()` entries, or the threshold is not
/// finite; [`PlotError::Io`] / [`PlotError::Backend`] if writing fails. Points outside the axes'
/// range are not drawn; empty point sets are allowed.
pub fn constraint_heatmap(path: &Path, spec: &HeatmapSpec<'_>) -> Result<(), PlotError> {
    let nx = spec.x.check("x")?;
    let ny = spec.y.check("y")?;
    let n = nx * ny;
    if spec.zeta.len() != n {
        return Err(PlotError::InvalidInput(format!(
            "zeta grid has {} values but the axes have {nx} × {ny} = {n} samples",
            spec.zeta.len()
        )));
    }
    if let Some(mask) = spec.true_infeasible {
        if mask.len() != n {
            return Err(PlotError::InvalidInput(format!(
                "true-constraint mask has {} values but the axes have {nx} × {ny} = {n} samples",
                mask.len()
            )));
        }
    }
    if let Some(c) = &spec.conservative {
        if c.margin.len() != n || c.disagreement.len() != n {
            return Err(PlotError::InvalidInput(format!(
                "conservative overlay has {} / {} values but the axes have {nx} × {ny} = {n} samples",
                c.margin.len(),
                c.disagreement.len()
            )));
        }
    }
    if !spec.threshold.is_finite() {
        return Err(PlotError::InvalidInput(format!(
            "threshold d = {} is not finite",
            spec.threshold
        )));
    }
    let layout = heat_layout(&spec.x, &spec.y);
    write_png_atomically(path, layout.size, |root| draw_heatmap(root, spec, &layout))
}

/// Bilinear interpolation of a grid at fractional index `(fx, fy)` (clamped to the grid); falls
/// back to the nearest sample when a neighbour is not finite.
fn sample_bilinear(values: &[f32], nx: usize, ny: usize, fx: f64, fy: f64) -> f32 {
    let fx = fx.clamp(0.0, (nx - 1) as f64);
    let fy = fy.clamp(0.0, (ny - 1) as f64);
    let (ix0, iy0) = (fx.floor() as usize, fy.floor() as usize);
    let (ix1, iy1) = ((ix0 + 1).min(nx - 1), (iy0 + 1).min(ny - 1));
    let (tx, ty) = ((fx - ix0 as f64) as f32, (fy - iy0 as f64) as f32);
    let g = |ix, iy| values[grid_index(ix, iy, ny)];
    let (a, b, c, d) = (g(ix0, iy0), g(ix1, iy0), g(ix0, iy1), g(ix1, iy1));
    if [a, b, c, d].iter().all(|v| v.is_finite()) {
        let bottom = a + (b - a) * tx;
        let top = c + (d - c) * tx;
        bottom + (top - bottom) * ty
    } else {
        g(fx.round() as usize, fy.round() as usize)
    }
}

type HeatChart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn draw_heatmap(
    root: &Root<'_>,
    spec: &HeatmapSpec<'_>,
    layout: &HeatLayout,
) -> Result<(), String> {
    let e = |err: DrawingAreaErrorKind<_>| err.to_string();
    let (nx, ny) = (spec.x.len(), spec.y.len());
    let (x0, x1) = (spec.x.start as f64, spec.x.end as f64);
    let (y0, y1) = (spec.y.start as f64, spec.y.end as f64);
    root.fill(&WHITE).map_err(e)?;
    root.draw(&Text::new(
        spec.title.to_string(),
        ((layout.size.0 / 2) as i32, (TITLE_H / 2) as i32 + 2),
        font(22.0).pos(Pos::new(HPos::Center, VPos::Center)),
    ))
    .map_err(e)?;

    let (ox, oy) = layout.chart_origin;
    let chart_area = root.clone().shrink(
        (ox as u32, oy as u32),
        (Y_LABEL_W + layout.plot.0, layout.plot.1 + X_LABEL_H),
    );
    let mut chart: HeatChart<'_, '_> = ChartBuilder::on(&chart_area)
        .x_label_area_size(X_LABEL_H)
        .y_label_area_size(Y_LABEL_W)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x")
        .y_desc("y")
        .x_labels(9)
        .y_labels(9)
        .x_label_formatter(&|v| short_number(*v))
        .y_label_formatter(&|v| short_number(*v))
        .label_style(font(15.0))
        .axis_desc_style(font(18.0))
        .draw()
        .map_err(e)?;

    // Colour map (bilinear ζ) and hatching of the true infeasible region, pixel by pixel.
    let mask_f: Option<Vec<f32>> = spec
        .true_infeasible
        .map(|m| m.iter().map(|&b| if b { 1.0 } else { 0.0 }).collect());
    let band_f: Option<Vec<f32>> = spec.conservative.map(|c| {
        c.disagreement
            .iter()
            .map(|&b| if b { 1.0 } else { 0.0 })
            .collect()
    });
    let (xr, yr) = chart.plotting_area().get_pixel_range();
    let (w_px, h_px) = (
        (xr.end - xr.start).max(1) as f64,
        (yr.end - yr.start).max(1) as f64,
    );
    {
        let plot = chart.plotting_area().strip_coord_spec();
        for py in 0..(yr.end - yr.start) {
            let yv = y1 - (py as f64 + 0.5) / h_px * (y1 - y0);
            let fy = spec.y.index_of(yv);
            for px in 0..(xr.end - xr.start) {
                let xv = x0 + (px as f64 + 0.5) / w_px * (x1 - x0);
                let fx = spec.x.index_of(xv);
                let z = sample_bilinear(spec.zeta, nx, ny, fx, fy);
                let mut c = zeta_color(z);
                if let Some(m) = &mask_f {
                    if sample_bilinear(m, nx, ny, fx, fy) >= 0.5 && (px + py).rem_euclid(10) < 2 {
                        c = blend(c, TRUE_COLOR, 0.8);
                    }
                }
                if let Some(b) = &band_f {
                    if sample_bilinear(b, nx, ny, fx, fy) >= 0.5 && px % 4 < 2 && py % 4 < 2 {
                        c = blend(c, BAND_COLOR, 0.7);
                    }
                }
                plot.draw_pixel((px, py), &c).map_err(e)?;
            }
        }
    }

    // Contours: ζ = 0.5 dashed, ζ = d solid, then the true boundary (white halo + dark red).
    let to64 = |line: &Vec<(f32, f32)>| -> Vec<(f64, f64)> {
        line.iter().map(|&(a, b)| (a as f64, b as f64)).collect()
    };
    let contour = |values: &[f32], level: f32| {
        contour_lines(values, &spec.x, &spec.y, level).map_err(|err| err.to_string())
    };
    for line in contour(spec.zeta, 0.5)? {
        chart
            .draw_series(DashedLineSeries::new(
                to64(&line),
                7,
                5,
                BLACK.stroke_width(2),
            ))
            .map_err(e)?;
    }
    for line in contour(spec.zeta, spec.threshold)? {
        chart
            .draw_series(std::iter::once(PathElement::new(
                to64(&line),
                BLACK.stroke_width(3),
            )))
            .map_err(e)?;
    }
    if let Some(c) = &spec.conservative {
        for line in contour(c.margin, 0.0)? {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    to64(&line),
                    CONSERVATIVE_COLOR.stroke_width(3),
                )))
                .map_err(e)?;
        }
    }
    if let Some(m) = &mask_f {
        let lines = contour(m, 0.5)?;
        for line in &lines {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    to64(line),
                    WHITE.stroke_width(8),
                )))
                .map_err(e)?;
        }
        for line in &lines {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    to64(line),
                    TRUE_COLOR.stroke_width(4),
                )))
                .map_err(e)?;
        }
    }

    // Points: policy (small red), demonstrations (green), memory (yellow) on top.
    let inside = |&&(a, b): &&(f32, f32)| {
        let (a, b) = (a as f64, b as f64);
        a.is_finite() && b.is_finite() && a >= x0 && a <= x1 && b >= y0 && b <= y1
    };
    let draw_points = |chart: &mut HeatChart<'_, '_>,
                       pts: &[(f32, f32)],
                       color: RGBColor,
                       r: i32,
                       edge: RGBColor| {
        chart
            .draw_series(pts.iter().filter(inside).map(|&(a, b)| {
                EmptyElement::at((a as f64, b as f64))
                    + Circle::new((0, 0), r, color.filled())
                    + Circle::new((0, 0), r, edge.stroke_width(1))
            }))
            .map(|_| ())
            .map_err(|err| err.to_string())
    };
    draw_points(&mut chart, spec.policy, POLICY_COLOR, 2, POLICY_EDGE)?;
    draw_points(&mut chart, spec.demos, DEMO_COLOR, 3, OUTLINE)?;
    draw_points(&mut chart, spec.memory, MEMORY_COLOR, 3, OUTLINE)?;

    // Frame around the plotting area.
    root.draw(&Rectangle::new(
        [(xr.start, yr.start), (xr.end, yr.end)],
        BLACK.stroke_width(1),
    ))
    .map_err(e)?;

    draw_heat_panel(root, spec, layout, (yr.start, yr.end))
}

/// Legend and colour bar to the right of the heatmap.
fn draw_heat_panel(
    root: &Root<'_>,
    spec: &HeatmapSpec<'_>,
    layout: &HeatLayout,
    plot_y: (i32, i32),
) -> Result<(), String> {
    let e = |err: DrawingAreaErrorKind<_>| err.to_string();
    let x = layout.panel_x;
    let row_h = 24;
    let mut y = plot_y.0 + 4;

    // Legend entries.
    enum Mark {
        Line(RGBColor, u32, bool),
        TrueLine,
        Stipple,
        Dot(RGBColor, i32, RGBColor),
    }
    let mut entries: Vec<(Mark, String)> = Vec::new();
    if spec.true_infeasible.is_some() {
        entries.push((Mark::TrueLine, "true infeasible region".to_string()));
    }
    entries.push((
        Mark::Line(BLACK, 3, false),
        format!("learned: ζθ = d = {:.3}", spec.threshold),
    ));
    entries.push((Mark::Line(BLACK, 2, true), "naive: ζθ = 0.5".to_string()));
    if let Some(c) = &spec.conservative {
        entries.push((
            Mark::Line(CONSERVATIVE_COLOR, 3, false),
            "exported: conservative verdict".to_string(),
        ));
        entries.push((Mark::Stipple, format!("{} members disagree", c.members)));
    }
    for (pts, color, r, edge, name) in [
        (spec.demos, DEMO_COLOR, 4, OUTLINE, "demonstrations"),
        (spec.policy, POLICY_COLOR, 3, POLICY_EDGE, "policy"),
        (spec.memory, MEMORY_COLOR, 4, OUTLINE, "memory"),
    ] {
        if !pts.is_empty() {
            entries.push((Mark::Dot(color, r, edge), format!("{name} ({})", pts.len())));
        }
    }
    let legend_h = entries.len() as i32 * row_h + 12;
    let box_w = PANEL_W as i32 - 6;
    root.draw(&Rectangle::new(
        [(x, y), (x + box_w, y + legend_h)],
        WHITE.filled(),
    ))
    .map_err(e)?;
    root.draw(&Rectangle::new(
        [(x, y), (x + box_w, y + legend_h)],
        RGBColor(120, 120, 120).stroke_width(1),
    ))
    .map_err(e)?;
    let mut ry = y + 6 + row_h / 2;
    for (mark, label) in &entries {
        let (mx0, mx1) = (x + 10, x + 44);
        match mark {
            Mark::Line(c, w, dashed) => {
                if *dashed {
                    for k in 0..3 {
                        let s = mx0 + k * 13;
                        root.draw(&PathElement::new(
                            vec![(s, ry), ((s + 8).min(mx1), ry)],
                            c.stroke_width(*w),
                        ))
                        .map_err(e)?;
                    }
                } else {
                    root.draw(&PathElement::new(
                        vec![(mx0, ry), (mx1, ry)],
                        c.stroke_width(*w),
                    ))
                    .map_err(e)?;
                }
            }
            Mark::TrueLine => {
                // Hatched swatch with the outline colour.
                for px in mx0..=mx1 {
                    for py in (ry - 7)..=(ry + 7) {
                        let c = if (px + py).rem_euclid(10) < 2 {
                            TRUE_COLOR
                        } else {
                            RGBColor(250, 235, 235)
                        };
                        root.draw_pixel((px, py), &c).map_err(e)?;
                    }
                }
                root.draw(&Rectangle::new(
                    [(mx0, ry - 7), (mx1, ry + 7)],
                    TRUE_COLOR.stroke_width(2),
                ))
                .map_err(e)?;
            }
            Mark::Stipple => {
                for px in mx0..=mx1 {
                    for py in (ry - 7)..=(ry + 7) {
                        let c = if px % 4 < 2 && py % 4 < 2 {
                            blend(WHITE, BAND_COLOR, 0.7)
                        } else {
                            WHITE
                        };
                        root.draw_pixel((px, py), &c).map_err(e)?;
                    }
                }
            }
            Mark::Dot(c, r, edge) => {
                let centre = ((mx0 + mx1) / 2, ry);
                root.draw(&Circle::new(centre, *r, c.filled())).map_err(e)?;
                root.draw(&Circle::new(centre, *r, edge.stroke_width(1)))
                    .map_err(e)?;
            }
        }
        root.draw(&Text::new(
            label.clone(),
            (x + 54, ry),
            font(15.0).pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(e)?;
        ry += row_h;
    }
    y += legend_h + 34;

    // Colour bar: ζ from 0 (bottom) to 1 (top).
    root.draw(&Text::new(
        "ζθ(s)".to_string(),
        (x + 8, y - 12),
        font(16.0).pos(Pos::new(HPos::Left, VPos::Center)),
    ))
    .map_err(e)?;
    let bar_top = y;
    let bar_bottom = (plot_y.1).max(bar_top + 120);
    let (bx0, bx1) = (x + 30, x + 54);
    let bar_h = (bar_bottom - bar_top).max(1) as f32;
    for py in bar_top..=bar_bottom {
        let z = 1.0 - (py - bar_top) as f32 / bar_h;
        root.draw(&PathElement::new(
            vec![(bx0, py), (bx1, py)],
            zeta_color(z).stroke_width(1),
        ))
        .map_err(e)?;
    }
    root.draw(&Rectangle::new(
        [(bx0, bar_top), (bx1, bar_bottom)],
        BLACK.stroke_width(1),
    ))
    .map_err(e)?;
    let zy = |z: f32| bar_bottom - ((z.clamp(0.0, 1.0) * bar_h).round() as i32);
    for k in 0..=4 {
        let z = k as f32 / 4.0;
        let py = zy(z);
        root.draw(&PathElement::new(
            vec![(bx1, py), (bx1 + 5, py)],
            BLACK.stroke_width(1),
        ))
        .map_err(e)?;
        root.draw(&Text::new(
            short_number(z as f64),
            (bx1 + 9, py),
            font(14.0).pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(e)?;
    }
    // d (solid) and 0.5 (dashed) marks across the bar.
    let py = zy(0.5);
    for k in 0..3 {
        let s = bx0 - 6 + k * 13;
        root.draw(&PathElement::new(
            vec![(s, py), ((s + 8).min(bx1 + 6), py)],
            BLACK.stroke_width(2),
        ))
        .map_err(e)?;
    }
    if spec.threshold.is_finite() {
        let py = zy(spec.threshold);
        root.draw(&PathElement::new(
            vec![(bx0 - 6, py), (bx1 + 6, py)],
            BLACK.stroke_width(3),
        ))
        .map_err(e)?;
        root.draw(&Text::new(
            "d".to_string(),
            (bx0 - 10, py),
            font(15.0).pos(Pos::new(HPos::Right, VPos::Center)),
        ))
        .map_err(e)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Curves
// ---------------------------------------------------------------------------------------------

/// One curve of [`curves`]: a metric over timesteps, optionally with a ± std band.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    /// Legend label (e.g. the method name).
    pub label: String,
    /// Timesteps (x values).
    pub x: Vec<f64>,
    /// Metric value at each timestep (the mean over seeds, or a single run's value).
    pub mean: Vec<f64>,
    /// Standard deviation at each timestep, drawn as a shaded mean ± std band; `None` for a single run.
    pub std: Option<Vec<f64>>,
}

/// Pixel size `(width, height)` of the PNG written by [`curves`].
pub const CURVES_SIZE: (u32, u32) = (940, 520);

/// Writes a line plot of `series` over timesteps as a PNG to `path` (atomically; see the module
/// docs), of size [`CURVES_SIZE`]: one coloured line per series (markers when a series has at
/// most 40 points), a translucent mean ± std band where `std` is given, x axis "timesteps" with
/// short tick labels (250k, 1.5M), y axis `y_label`, and a legend to the right.
///
/// The y range starts at 0 when every value is ≥ 0. Non-finite points are skipped. No series, or
/// only empty ones, give a valid plot with empty axes and a "no data" note.
/// Errors: [`PlotError::InvalidInput`] if a series' `x`, `mean` and `std` lengths differ;
/// [`PlotError::Io`] / [`PlotError::Backend`] if writing fails.
pub fn curves(path: &Path, title: &str, y_label: &str, series: &[Series]) -> Result<(), PlotError> {
    for s in series {
        if s.x.len() != s.mean.len() || s.std.as_ref().is_some_and(|sd| sd.len() != s.x.len()) {
            return Err(PlotError::InvalidInput(format!(
                "series {:?}: x has {} values, mean {}, std {}",
                s.label,
                s.x.len(),
                s.mean.len(),
                s.std
                    .as_ref()
                    .map_or("none".to_string(), |sd| sd.len().to_string())
            )));
        }
    }
    write_png_atomically(path, CURVES_SIZE, |root| {
        draw_curves(root, title, y_label, series)
    })
}

/// Finite `(x, mean, std)` triples of a series (std 0 when absent or not finite).
fn finite_points(s: &Series) -> Vec<(f64, f64, f64)> {
    (0..s.x.len())
        .filter_map(|i| {
            let (x, m) = (s.x[i], s.mean[i]);
            let sd = s.std.as_ref().map_or(0.0, |v| v[i]).abs();
            let sd = if sd.is_finite() { sd } else { 0.0 };
            (x.is_finite() && m.is_finite()).then_some((x, m, sd))
        })
        .collect()
}

fn draw_curves(
    root: &Root<'_>,
    title: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), String> {
    let e = |err: DrawingAreaErrorKind<_>| err.to_string();
    root.fill(&WHITE).map_err(e)?;
    let pts: Vec<Vec<(f64, f64, f64)>> = series.iter().map(finite_points).collect();
    let all = || pts.iter().flatten();
    let has_data = all().next().is_some();

    // Ranges.
    let (mut xmin, mut xmax) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
        (a.min(p.0), b.max(p.0))
    });
    let (mut ymin, mut ymax) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
        (a.min(p.1 - p.2), b.max(p.1 + p.2))
    });
    if !has_data {
        (xmin, xmax, ymin, ymax) = (0.0, 1.0, 0.0, 1.0);
    }
    if xmax <= xmin {
        let pad = if xmin == 0.0 { 1.0 } else { xmin.abs() * 0.1 };
        (xmin, xmax) = (xmin - pad, xmax + pad);
    }
    if has_data && xmin > 0.0 {
        xmin = 0.0; // timesteps: start the axis at 0
    }
    let nonneg = all().all(|p| p.1 >= 0.0);
    if nonneg {
        ymin = 0.0;
    }
    if ymax <= ymin {
        ymax = ymin + if ymin == 0.0 { 1.0 } else { ymin.abs() * 0.1 };
    }
    let span = ymax - ymin;
    ymax += 0.06 * span;
    if !nonneg {
        ymin -= 0.06 * span;
    }

    root.draw(&Text::new(
        title.to_string(),
        ((CURVES_SIZE.0 / 2) as i32, 24),
        font(22.0).pos(Pos::new(HPos::Center, VPos::Center)),
    ))
    .map_err(e)?;
    let legend_w = 210;
    let chart_area = root.clone().shrink(
        (10, 46),
        (CURVES_SIZE.0 - 10 - legend_w, CURVES_SIZE.1 - 46 - 6),
    );
    let mut chart = ChartBuilder::on(&chart_area)
        .margin_right(16)
        .x_label_area_size(52)
        .y_label_area_size(70)
        .build_cartesian_2d(xmin..xmax, ymin..ymax)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("timesteps")
        .y_desc(y_label)
        .x_labels(8)
        .y_labels(8)
        .x_label_formatter(&|v| short_number(*v))
        .y_label_formatter(&|v| short_number(*v))
        .label_style(font(15.0))
        .axis_desc_style(font(18.0))
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()
        .map_err(e)?;

    for (k, (s, p)) in series.iter().zip(&pts).enumerate() {
        if p.is_empty() || s.std.is_none() {
            continue;
        }
        let color = PALETTE[k % PALETTE.len()];
        let mut band: Vec<(f64, f64)> = p.iter().map(|&(x, m, sd)| (x, m + sd)).collect();
        band.extend(p.iter().rev().map(|&(x, m, sd)| (x, m - sd)));
        chart
            .draw_series(std::iter::once(Polygon::new(
                band,
                color.mix(0.18).filled(),
            )))
            .map_err(e)?;
    }
    for (k, p) in pts.iter().enumerate() {
        let color = PALETTE[k % PALETTE.len()];
        chart
            .draw_series(std::iter::once(PathElement::new(
                p.iter().map(|&(x, m, _)| (x, m)).collect::<Vec<_>>(),
                color.stroke_width(2),
            )))
            .map_err(e)?;
        if p.len() <= 40 {
            chart
                .draw_series(
                    p.iter()
                        .map(|&(x, m, _)| Circle::new((x, m), 3, color.filled())),
                )
                .map_err(e)?;
        }
    }
    if !has_data {
        let (xr, yr) = chart.plotting_area().get_pixel_range();
        root.draw(&Text::new(
            "no data".to_string(),
            ((xr.start + xr.end) / 2, (yr.start + yr.end) / 2),
            font(20.0)
                .color(&RGBColor(120, 120, 120))
                .pos(Pos::new(HPos::Center, VPos::Center)),
        ))
        .map_err(e)?;
    }

    // Legend to the right of the chart.
    if !series.is_empty() {
        let (_, yr) = chart.plotting_area().get_pixel_range();
        let x = (CURVES_SIZE.0 - legend_w) as i32;
        let row_h = 24;
        let y = yr.start + 4;
        let h = series.len() as i32 * row_h + 12;
        root.draw(&Rectangle::new(
            [(x, y), (x + legend_w as i32 - 10, y + h)],
            RGBColor(120, 120, 120).stroke_width(1),
        ))
        .map_err(e)?;
        for (k, s) in series.iter().enumerate() {
            let color = PALETTE[k % PALETTE.len()];
            let ry = y + 6 + row_h / 2 + k as i32 * row_h;
            if s.std.is_some() {
                root.draw(&Rectangle::new(
                    [(x + 8, ry - 7), (x + 40, ry + 7)],
                    color.mix(0.18).filled(),
                ))
                .map_err(e)?;
            }
            root.draw(&PathElement::new(
                vec![(x + 8, ry), (x + 40, ry)],
                color.stroke_width(2),
            ))
            .map_err(e)?;
            let label = if s.std.is_some() {
                format!("{} (± std)", s.label)
            } else {
                s.label.clone()
            };
            root.draw(&Text::new(
                label,
                (x + 48, ry),
                font(15.0).pos(Pos::new(HPos::Left, VPos::Center)),
            ))
            .map_err(e)?;
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;

    /// Width and height from a PNG file's IHDR chunk, after checking the signature.
    fn png_size(path: &Path) -> (u32, u32) {
        let bytes = fs::read(path).expect("png readable");
        assert!(bytes.len() > 33, "png too short");
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
        assert_eq!(&bytes[12..16], b"IHDR");
        let be =
            |o: usize| u32::from_be_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        (be(16), be(20))
    }

    fn no_tmp_files(dir: &Path) {
        for entry in fs::read_dir(dir).unwrap() {
            let name = entry.unwrap().file_name().to_string_lossy().into_owned();
            assert!(!name.contains(".tmp"), "temporary file left behind: {name}");
        }
    }

    #[test]
    fn axis_lengths_match_the_env_grids() {
        assert_eq!(GridAxis::new(-13.0, 13.0, 0.1).len(), 260);
        assert_eq!(GridAxis::new(-1.0, 6.0, 0.05).len(), 140);
        assert_eq!(GridAxis::new(-7.0, 5.0, 0.1).len(), 120);
        assert_eq!(GridAxis::new(0.0, 1.0, 0.3).len(), 4);
        assert!(GridAxis::new(1.0, 1.0, 0.1).is_empty());
        assert!(GridAxis::new(0.0, 1.0, 0.0).is_empty());
        assert!(GridAxis::new(0.0, 1.0, f32::NAN).is_empty());
        for (start, step, count) in [
            (-13.0, 0.1, 260),
            (-1.0, 0.05, 140),
            (0.0, 0.3, 3),
            (-7.0, 0.1, 120),
        ] {
            assert_eq!(GridAxis::from_count(start, step, count).len(), count);
        }
    }

    #[test]
    fn marching_squares_on_a_tiny_grid() {
        // 3 × 3 grid, a single high sample in the middle: a closed diamond through the edge midpoints.
        let mut v = vec![0.0f32; 9];
        v[grid_index(1, 1, 3)] = 1.0;
        let segs = marching_squares(&v, 3, 3, 0.5);
        assert_eq!(segs.len(), 4);
        for [a, b] in &segs {
            for p in [a, b] {
                let d = (p.0 - 1.0).abs() + (p.1 - 1.0).abs();
                assert!((d - 0.5).abs() < 1e-6, "point {p:?} not on the diamond");
            }
        }
        let x = GridAxis::new(0.0, 3.0, 1.0);
        let lines = contour_lines(&v, &x, &x, 0.5).unwrap();
        assert_eq!(lines.len(), 1);
        assert_eq!(lines[0].len(), 5, "closed loop repeats its first point");
        assert_eq!(lines[0].first(), lines[0].last());

        // A ramp in x (value = ix) crossed at 1.25: one straight open line at x = 1.25.
        let ramp = grid_from_fn(
            &GridAxis::new(0.0, 4.0, 1.0),
            &GridAxis::new(0.0, 3.0, 1.0),
            |x, _| x,
        );
        let axis_x = GridAxis::new(0.0, 4.0, 1.0);
        let axis_y = GridAxis::new(0.0, 3.0, 1.0);
        let lines = contour_lines(&ramp, &axis_x, &axis_y, 1.25).unwrap();
        assert_eq!(lines.len(), 1);
        assert_eq!(lines[0].len(), 3);
        assert!(lines[0].iter().all(|&(px, _)| (px - 1.25).abs() < 1e-6));
        let mut ys: Vec<f32> = lines[0].iter().map(|p| p.1).collect();
        ys.sort_by(f32::total_cmp);
        assert_eq!(ys, vec![0.0, 1.0, 2.0]);

        // Saddle: diagonal highs; the centre (0.5 ≥ 0.5) joins them, cutting off the two lows.
        let saddle = vec![1.0, 0.0, 0.0, 1.0]; // (0,0)=1, (0,1)=0, (1,0)=0, (1,1)=1
        let segs = marching_squares(&saddle, 2, 2, 0.5);
        assert_eq!(segs.len(), 2);

        // Level outside the data, wrong length, NaN: nothing, no panic.
        assert!(marching_squares(&v, 3, 3, 2.0).is_empty());
        assert!(marching_squares(&v, 2, 3, 0.5).is_empty());
        assert!(marching_squares(&[f32::NAN; 4], 2, 2, 0.5).is_empty());
        assert!(contour_lines(&v, &GridAxis::new(0.0, 2.0, 1.0), &x, 0.5).is_err());
    }

    /// A circle-shaped ζ (feasible inside radius 8) on a 60 × 60 grid, true constraint |x| ≥ 6.
    fn circle_case() -> (GridAxis, GridAxis, Vec<f32>, Vec<bool>) {
        let x = GridAxis::new(-13.0, 13.0, 26.0 / 60.0);
        let y = x;
        assert_eq!(x.len(), 60);
        let zeta = grid_from_fn(&x, &y, |a, b| {
            1.0 / (1.0 + ((a * a + b * b).sqrt() - 8.0).exp())
        });
        let mask: Vec<bool> = grid_from_fn(&x, &y, |a, _| if a.abs() >= 6.0 { 1.0 } else { 0.0 })
            .iter()
            .map(|&v| v > 0.5)
            .collect();
        (x, y, zeta, mask)
    }

    #[test]
    fn heatmap_png_has_the_expected_size() {
        let dir = tempfile::tempdir().unwrap();
        let (x, y, zeta, mask) = circle_case();
        let demos: Vec<(f32, f32)> = (0..120)
            .map(|i| (i as f32 * 0.0524).sin_cos())
            .map(|(s, c)| (5.0 * c, 5.0 * s))
            .collect();
        let policy: Vec<(f32, f32)> = (0..200)
            .map(|i| (i as f32 * 0.0314).sin_cos())
            .map(|(s, c)| (6.5 * c, 6.5 * s))
            .collect();
        let memory = vec![
            (9.0, 0.0),
            (-9.5, 1.0),
            (0.5, 10.0),
            (-0.5, -10.5),
            (50.0, 50.0),
        ];
        let spec = HeatmapSpec {
            title: "point-circle: learned constraint",
            x,
            y,
            zeta: &zeta,
            true_infeasible: Some(&mask),
            threshold: 0.2,
            demos: &demos,
            policy: &policy,
            memory: &memory,
            conservative: None,
        };
        let path = dir.path().join("heatmap.png");
        constraint_heatmap(&path, &spec).unwrap();
        assert_eq!(png_size(&path), heatmap_size(&x, &y));
        no_tmp_files(dir.path());
        if let Ok(keep) = std::env::var("PUCL_PLOT_KEEP") {
            fs::copy(&path, Path::new(&keep).join("heatmap.png")).unwrap();
        }

        // A tall, learned-only (no true mask, no points) heatmap also renders, with its own size.
        let (x2, y2) = (
            GridAxis::new(-1.0, 6.0, 0.05),
            GridAxis::new(-7.0, 5.0, 0.1),
        );
        let z2 = grid_from_fn(
            &x2,
            &y2,
            |a, b| if a > 1.0 && b.abs() < 2.0 { 0.05 } else { 0.9 },
        );
        let spec2 = HeatmapSpec {
            title: "point-obstacle",
            x: x2,
            y: y2,
            zeta: &z2,
            true_infeasible: None,
            threshold: 0.4,
            demos: &[],
            policy: &[],
            memory: &[],
            conservative: None,
        };
        let path2 = dir.path().join("obstacle.png");
        constraint_heatmap(&path2, &spec2).unwrap();
        let (w2, h2) = png_size(&path2);
        assert_eq!((w2, h2), heatmap_size(&x2, &y2));
        assert!(h2 > w2 - PANEL_W - 100, "tall domain keeps a tall plot");
        if let Ok(keep) = std::env::var("PUCL_PLOT_KEEP") {
            fs::copy(&path2, Path::new(&keep).join("obstacle.png")).unwrap();
        }
    }

    #[test]
    fn heatmap_rejects_bad_input_without_writing() {
        let dir = tempfile::tempdir().unwrap();
        let (x, y, zeta, mask) = circle_case();
        let path = dir.path().join("bad.png");
        let base = HeatmapSpec {
            title: "bad",
            x,
            y,
            zeta: &zeta,
            true_infeasible: Some(&mask),
            threshold: 0.3,
            demos: &[],
            policy: &[],
            memory: &[],
            conservative: None,
        };
        let cases = [
            HeatmapSpec {
                zeta: &zeta[..10],
                ..base
            },
            HeatmapSpec {
                true_infeasible: Some(&mask[..3]),
                ..base
            },
            HeatmapSpec {
                x: GridAxis::new(0.0, 0.0, 0.1),
                ..base
            },
            HeatmapSpec {
                zeta: &[],
                x: GridAxis::new(0.0, 0.0, 0.1),
                y: GridAxis::new(0.0, 0.0, 0.1),
                ..base
            },
            HeatmapSpec {
                threshold: f32::NAN,
                ..base
            },
        ];
        for spec in &cases {
            assert!(matches!(
                constraint_heatmap(&path, spec),
                Err(PlotError::InvalidInput(_))
            ));
        }
        // Unwritable destination: an I/O error, no file.
        let missing = dir.path().join("no-such-dir").join("x.png");
        assert!(matches!(
            constraint_heatmap(&missing, &base),
            Err(PlotError::Io { .. })
        ));
        assert!(
            fs::read_dir(dir.path()).unwrap().next().is_none(),
            "nothing written"
        );
    }

    #[test]
    fn heatmap_replaces_an_existing_file_and_tolerates_nan() {
        let dir = tempfile::tempdir().unwrap();
        let (x, y, mut zeta, _) = circle_case();
        zeta[100] = f32::NAN;
        zeta[200] = f32::INFINITY;
        let path = dir.path().join("h.png");
        fs::write(&path, b"old").unwrap();
        let spec = HeatmapSpec {
            title: "nan",
            x,
            y,
            zeta: &zeta,
            true_infeasible: None,
            threshold: 0.5,
            demos: &[(f32::NAN, 0.0)],
            policy: &[],
            memory: &[],
            conservative: None,
        };
        constraint_heatmap(&path, &spec).unwrap();
        assert_eq!(png_size(&path), heatmap_size(&x, &y));
        no_tmp_files(dir.path());
    }

    #[test]
    fn curves_png_has_the_expected_size() {
        let dir = tempfile::tempdir().unwrap();
        let steps: Vec<f64> = (1..=30).map(|i| i as f64 * 2.0e5).collect();
        let iou = |a: f64, k: f64| {
            steps
                .iter()
                .map(|&t| a * (1.0 - (-t / k).exp()))
                .collect::<Vec<_>>()
        };
        let series = vec![
            Series {
                label: "pu".into(),
                x: steps.clone(),
                mean: iou(0.9, 1.5e6),
                std: Some(vec![0.04; steps.len()]),
            },
            Series {
                label: "pu-no-memory".into(),
                x: steps.clone(),
                mean: iou(0.7, 2.0e6),
                std: Some(steps.iter().map(|t| 0.02 + t / 6e7).collect()),
            },
            Series {
                label: "mecl".into(),
                x: steps.clone(),
                mean: iou(0.5, 1.0e6),
                std: None,
            },
        ];
        let path = dir.path().join("iou.png");
        curves(
            &path,
            "point-obstacle: IoU of the learned constraint",
            "IoU",
            &series,
        )
        .unwrap();
        assert_eq!(png_size(&path), CURVES_SIZE);
        if let Ok(keep) = std::env::var("PUCL_PLOT_KEEP") {
            fs::copy(&path, Path::new(&keep).join("iou.png")).unwrap();
        }

        // Empty inputs give a valid, empty plot; length mismatches are rejected.
        let empty = dir.path().join("empty.png");
        curves(&empty, "nothing yet", "violation rate", &[]).unwrap();
        assert_eq!(png_size(&empty), CURVES_SIZE);
        if let Ok(keep) = std::env::var("PUCL_PLOT_KEEP") {
            fs::copy(&empty, Path::new(&keep).join("empty.png")).unwrap();
        }
        let one_empty = [Series {
            label: "pu".into(),
            ..Default::default()
        }];
        curves(&empty, "nothing yet", "violation rate", &one_empty).unwrap();
        let single = [Series {
            label: "pu".into(),
            x: vec![1e5],
            mean: vec![0.02],
            std: None,
        }];
        curves(&empty, "single point", "violation rate", &single).unwrap();
        if let Ok(keep) = std::env::var("PUCL_PLOT_KEEP") {
            fs::copy(&empty, Path::new(&keep).join("single.png")).unwrap();
        }
        let bad = [Series {
            label: "pu".into(),
            x: vec![1.0, 2.0],
            mean: vec![0.5],
            std: None,
        }];
        assert!(matches!(
            curves(&empty, "bad", "IoU", &bad),
            Err(PlotError::InvalidInput(_))
        ));
        let bad_std = [Series {
            label: "pu".into(),
            x: vec![1.0],
            mean: vec![0.5],
            std: Some(vec![]),
        }];
        assert!(matches!(
            curves(&empty, "bad", "IoU", &bad_std),
            Err(PlotError::InvalidInput(_))
        ));
        no_tmp_files(dir.path());
    }
}
