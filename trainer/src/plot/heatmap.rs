//! The constraint heatmap: ζθ as a colour map with the true region hatched, the contours of d, 0.5
//! and the conservative verdict, and the states as dots ([`constraint_heatmap`]).

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::contour::{contour_lines, grid_index};
use super::error::{samples, PlotError};
use super::legend::{draw_colour_bar, draw_legend, LegendBox, Mark};
use super::output::{write_png_atomically, Root};
use super::style::{
    blend, zeta_color, BAND_COLOR, CONSERVATIVE_COLOR, DEMO_COLOR, MEMORY_COLOR, OUTLINE,
    POLICY_COLOR, POLICY_EDGE, TRUE_COLOR,
};
use super::text::{font, short_number};
use crate::env::GridAxis;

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
    /// Learned ζθ on the grid, `x.count · y.count` values (see [`super::grid_from_fn`] for a
    /// closure).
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
pub(super) const PANEL_W: u32 = 250;
const PLOT_LONG_SIDE: f64 = 620.0;
const PLOT_SHORT_MIN: f64 = 260.0;
const PANEL_MIN_H: u32 = 420;

fn heat_layout(x: &GridAxis, y: &GridAxis) -> HeatLayout {
    let w = (x.end() - x.start).abs().max(f32::MIN_POSITIVE) as f64;
    let h = (y.end() - y.start).abs().max(f32::MIN_POSITIVE) as f64;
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

/// The plotting area of a heatmap for these axes in pixels: left, top, width, height (the chart's
/// label areas take `Y_LABEL_W` to its left and `X_LABEL_H` below it).
#[cfg(test)]
pub(super) fn plot_area(x: &GridAxis, y: &GridAxis) -> (i32, i32, u32, u32) {
    let l = heat_layout(x, y);
    let (ox, oy) = l.chart_origin;
    (ox + Y_LABEL_W as i32, oy, l.plot.0, l.plot.1)
}

/// Writes the constraint heatmap described by `spec` as a PNG to `path` (atomically; see the
/// module docs). The image size is [`heatmap_size`]`(&spec.x, &spec.y)`.
///
/// Errors: [`PlotError::InvalidInput`] if an axis has no sample, `spec.zeta` or
/// `spec.true_infeasible` does not have `x.count · y.count` entries, or the threshold is not
/// finite; [`PlotError::Io`] / [`PlotError::Backend`] if writing fails. Points outside the axes'
/// range are not drawn; empty point sets are allowed.
pub fn constraint_heatmap(path: &Path, spec: &HeatmapSpec<'_>) -> Result<(), PlotError> {
    let nx = samples(&spec.x, "x")?;
    let ny = samples(&spec.y, "y")?;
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

/// Fractional sample index of coordinate `v` on `axis` (`(v − start) / step`).
fn index_of(axis: &GridAxis, v: f64) -> f64 {
    (v - axis.start as f64) / axis.step as f64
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
    let (nx, ny) = (spec.x.count, spec.y.count);
    let (x0, x1) = (spec.x.start as f64, spec.x.end() as f64);
    let (y0, y1) = (spec.y.start as f64, spec.y.end() as f64);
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
            let fy = index_of(&spec.y, yv);
            for px in 0..(xr.end - xr.start) {
                let xv = x0 + (px as f64 + 0.5) / w_px * (x1 - x0);
                let fx = index_of(&spec.x, xv);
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
    let at = LegendBox {
        x: layout.panel_x,
        y: plot_y.0 + 4,
        width: PANEL_W as i32 - 6,
        marks: (10, 44),
        label_x: 54,
    };
    let legend_h = draw_legend(root, &at, &entries)?;
    draw_colour_bar(root, at.x, at.y + legend_h + 34, plot_y.1, spec.threshold)
}
