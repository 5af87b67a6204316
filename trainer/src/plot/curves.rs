//! The metric curves (`iou.png`, `violation.png`, the experiments' comparisons): one line per
//! [`Series`] over timesteps, with an optional mean ± std band ([`curves`]).

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::error::PlotError;
use super::legend::{draw_legend, LegendBox, Mark};
use super::output::{write_png_atomically, Root};
use super::style::PALETTE;
use super::text::{font, short_number};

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
        let entries: Vec<(Mark, String)> = series
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let color = PALETTE[k % PALETTE.len()];
                match s.std {
                    Some(_) => (Mark::Band(color), format!("{} (± std)", s.label)),
                    None => (Mark::Line(color, 2, false), s.label.clone()),
                }
            })
            .collect();
        let at = LegendBox {
            x: (CURVES_SIZE.0 - legend_w) as i32,
            y: yr.start + 4,
            width: legend_w as i32 - 10,
            marks: (8, 40),
            label_x: 48,
        };
        draw_legend(root, &at, &entries)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::fs;
    use std::path::Path;

    use plotters::style::{RGBColor, WHITE};

    use super::super::style::blend;
    use super::super::tests::{keep, near, no_tmp_files, png_size, Image};
    use super::*;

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

    /// The pixels of colour `c` (up to the 5-bit storage of a picture with many colours) left of the
    /// legend: `(column, row)`.
    fn pixels_of(img: &Image, c: RGBColor) -> Vec<(i32, i32)> {
        let mut out = Vec::new();
        for py in 0..img.height as i32 {
            for px in 0..(CURVES_SIZE.0 - 210) as i32 {
                if near(img.at(px, py), c, 8) {
                    out.push((px, py));
                }
            }
        }
        out
    }

    #[test]
    fn curves_draw_each_series_where_its_values_are() {
        let dir = tempfile::tempdir().unwrap();
        let steps: Vec<f64> = (0..=50).map(|i| i as f64 * 2.0e4).collect();
        let series = [
            Series {
                label: "rising".into(),
                x: steps.clone(),
                mean: steps.iter().map(|t| t / 1e6).collect(),
                std: None,
            },
            Series {
                label: "falling".into(),
                x: steps.clone(),
                mean: steps.iter().map(|t| 1.0 - t / 1e6).collect(),
                std: Some(vec![0.1; steps.len()]),
            },
        ];
        let path = dir.path().join("lines.png");
        curves(&path, "lines", "value", &series).unwrap();
        keep(&path);
        let img = Image::read(&path);
        assert_eq!((img.width, img.height), CURVES_SIZE);
        for (k, rising) in [(0, true), (1, false)] {
            let px = pixels_of(&img, PALETTE[k]);
            assert!(px.len() > 400, "series {k}: only {} line pixels", px.len());
            let (left, right) = (
                px.iter().min_by_key(|p| p.0).unwrap(),
                px.iter().max_by_key(|p| p.0).unwrap(),
            );
            assert!(right.0 - left.0 > 500, "series {k} spans the x axis");
            // Image rows grow downwards: a rising line ends higher (a smaller row) than it starts.
            assert_eq!(
                right.1 < left.1 - 200,
                rising,
                "series {k}: {left:?} → {right:?}"
            );
        }
        // The band of the second series, and none for the first.
        let band = |k: usize| {
            let b = blend(WHITE, PALETTE[k], 0.18);
            (0..img.height as i32)
                .flat_map(|py| (0..(CURVES_SIZE.0 - 210) as i32).map(move |px| (px, py)))
                .filter(|&(px, py)| near(img.at(px, py), b, 8))
                .count()
        };
        // (Without a band, only the anti-aliased edge of a line comes close to its band's colour.)
        let (with, without) = (band(1), band(0));
        assert!(
            with > 5000 && without < with / 20,
            "bands: {with} with std, {without} without"
        );

        // A plot without data has no line pixels at all.
        let empty = dir.path().join("blank.png");
        curves(&empty, "nothing", "value", &[]).unwrap();
        let img = Image::read(&empty);
        assert!(PALETTE[..2].iter().all(|&c| pixels_of(&img, c).is_empty()));
    }
}
