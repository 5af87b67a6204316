//! The heatmap's tests and the helpers of all plot tests: each PNG is decoded and checked for what
//! was drawn where (colours inside and outside known regions, contour lines in their pixel columns,
//! dots), so that a blank or misplaced picture fails. The curves' tests are in `curves.rs`.

use std::fs;
use std::path::Path;

use plotters::style::RGBColor;

use super::contour::grid_from_fn;
use super::error::PlotError;
use super::heatmap::{constraint_heatmap, heatmap_size, ConservativeOverlay, HeatmapSpec};
use super::heatmap::{plot_area, PANEL_W};
use super::style::{
    blend, zeta_color, BAND_COLOR, CONSERVATIVE_COLOR, DEMO_COLOR, MEMORY_COLOR, TRUE_COLOR,
};
use crate::env::GridAxis;

/// Width and height from a PNG file's IHDR chunk, after checking the signature.
pub(super) fn png_size(path: &Path) -> (u32, u32) {
    let bytes = fs::read(path).expect("png readable");
    assert!(bytes.len() > 33, "png too short");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |o: usize| u32::from_be_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
    (be(16), be(20))
}

pub(super) fn no_tmp_files(dir: &Path) {
    for entry in fs::read_dir(dir).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.contains(".tmp"), "temporary file left behind: {name}");
    }
}

/// Copies a plot into the directory `PUCL_PLOT_KEEP` names, if set, to look at it.
pub(super) fn keep(path: &Path) {
    if let Ok(dir) = std::env::var("PUCL_PLOT_KEEP") {
        fs::copy(path, Path::new(&dir).join(path.file_name().unwrap())).unwrap();
    }
}

/// A decoded PNG as 8-bit RGB (indexed pictures expanded).
pub(super) struct Image {
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) rgb: Vec<u8>,
}

impl Image {
    pub(super) fn read(path: &Path) -> Image {
        let mut decoder = png::Decoder::new(fs::File::open(path).unwrap());
        decoder.set_transformations(png::Transformations::EXPAND);
        let mut reader = decoder.read_info().unwrap();
        let mut rgb = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut rgb).unwrap();
        assert_eq!(
            (info.color_type, info.bit_depth),
            (png::ColorType::Rgb, png::BitDepth::Eight)
        );
        rgb.truncate(info.buffer_size());
        Image {
            width: info.width,
            height: info.height,
            rgb,
        }
    }

    pub(super) fn at(&self, x: i32, y: i32) -> RGBColor {
        assert!(x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height);
        let i = (y as usize * self.width as usize + x as usize) * 3;
        RGBColor(self.rgb[i], self.rgb[i + 1], self.rgb[i + 2])
    }
}

/// Whether two colours differ by at most `tol` in every channel (heatmaps are stored with 5 bits
/// per channel, so their colours are off by up to 7).
pub(super) fn near(a: RGBColor, b: RGBColor, tol: u8) -> bool {
    a.0.abs_diff(b.0) <= tol && a.1.abs_diff(b.1) <= tol && a.2.abs_diff(b.2) <= tol
}

/// The pixel of data point `(xv, yv)` in a heatmap over `x` × `y`.
fn heat_pixel(x: &GridAxis, y: &GridAxis, (xv, yv): (f32, f32)) -> (i32, i32) {
    let (left, top, w, h) = plot_area(x, y);
    let fx = (xv - x.start) / (x.end() - x.start);
    let fy = (y.end() - yv) / (y.end() - y.start);
    (left + (fx * w as f32) as i32, top + (fy * h as f32) as i32)
}

/// A heatmap with nothing but `zeta` on it (no mask, no points, no overlay).
fn bare<'a>(x: GridAxis, y: GridAxis, zeta: &'a [f32], threshold: f32) -> HeatmapSpec<'a> {
    HeatmapSpec {
        title: "test",
        x,
        y,
        zeta,
        true_infeasible: None,
        threshold,
        demos: &[],
        policy: &[],
        memory: &[],
        conservative: None,
    }
}

#[test]
fn heatmap_colours_the_infeasible_region_and_draws_the_points() {
    // ζ is 0.05 (infeasible) for |x| ≥ 6 and 0.95 inside; the true constraint is the same |x| ≥ 6.
    let dir = tempfile::tempdir().unwrap();
    let x = GridAxis::range(0, -13.0, 13.0, 0.5);
    let y = GridAxis::range(1, -13.0, 13.0, 0.5);
    let zeta = grid_from_fn(&x, &y, |a, _| if a.abs() >= 6.0 { 0.05 } else { 0.95 });
    let mask: Vec<bool> = zeta.iter().map(|&z| z < 0.5).collect();
    let demos = [(0.0, 8.0)];
    let memory = [(-10.0, -10.0)];
    let spec = HeatmapSpec {
        true_infeasible: Some(&mask),
        demos: &demos,
        memory: &memory,
        ..bare(x, y, &zeta, 0.3)
    };
    let path = dir.path().join("regions.png");
    constraint_heatmap(&path, &spec).unwrap();
    keep(&path);
    let img = Image::read(&path);
    assert_eq!((img.width, img.height), heatmap_size(&x, &y));

    let (red, blue) = (zeta_color(0.05), zeta_color(0.95));
    let hatched = blend(red, TRUE_COLOR, 0.8);
    let (mut inside, mut hatches, mut outside) = (0, 0, 0);
    // Data points on a 0.25 lattice, away from the boundary at |x| = 6 and from the two dots.
    for i in -48..=48 {
        for j in -48..=48 {
            let (a, b) = (i as f32 * 0.25, j as f32 * 0.25);
            let near_dot = demos
                .iter()
                .chain(&memory)
                .any(|&(u, v)| (a - u).abs() < 1.0 && (b - v).abs() < 1.0);
            if near_dot || (a.abs() - 6.0).abs() < 1.0 {
                continue;
            }
            let (px, py) = heat_pixel(&x, &y, (a, b));
            let c = img.at(px, py);
            if a.abs() > 6.0 {
                assert!(
                    near(c, red, 8) || near(c, hatched, 8),
                    "({a}, {b}) is infeasible but drawn {c:?}"
                );
                inside += 1;
                hatches += near(c, hatched, 8) as usize;
            } else {
                assert!(near(c, blue, 8), "({a}, {b}) is feasible but drawn {c:?}");
                outside += 1;
            }
        }
    }
    assert!(inside > 1000 && outside > 1000);
    // The hatching covers 2 of every 10 diagonals.
    let share = hatches as f64 / inside as f64;
    assert!((0.1..0.3).contains(&share), "hatched share {share}");
    // The true boundary is drawn dark red where the mask's interpolation crosses 0.5, between the
    // samples 5.5 and 6; the dots have their colours.
    let (bx, by) = heat_pixel(&x, &y, (5.75, -4.0));
    assert!(
        (bx - 3..=bx + 3).any(|px| near(img.at(px, by), TRUE_COLOR, 8)),
        "no true boundary near column {bx}"
    );
    let (dx, dy) = heat_pixel(&x, &y, demos[0]);
    assert!(near(img.at(dx, dy), DEMO_COLOR, 8));
    let (mx, my) = heat_pixel(&x, &y, memory[0]);
    assert!(near(img.at(mx, my), MEMORY_COLOR, 8));
}

#[test]
fn heatmap_contours_cross_at_the_expected_columns() {
    // ζ = x / 10 on [0, 10) × [0, 5): the d = 0.3 contour (solid black) is the column x = 3, the 0.5
    // contour (dashed) x = 5; the verdict's margin x − 7 puts its boundary (blue) at x = 7, and the
    // members disagree from x = 8.5 on (stippled).
    let dir = tempfile::tempdir().unwrap();
    let x = GridAxis::range(0, 0.0, 10.0, 0.25);
    let y = GridAxis::range(1, 0.0, 5.0, 0.25);
    let zeta = grid_from_fn(&x, &y, |a, _| a / 10.0);
    let margin = grid_from_fn(&x, &y, |a, _| a - 7.0);
    let band: Vec<bool> = grid_from_fn(&x, &y, |a, _| a - 8.5)
        .iter()
        .map(|&v| v >= 0.0)
        .collect();
    let spec = HeatmapSpec {
        conservative: Some(ConservativeOverlay {
            margin: &margin,
            disagreement: &band,
            members: 8,
        }),
        ..bare(x, y, &zeta, 0.3)
    };
    let path = dir.path().join("contours.png");
    constraint_heatmap(&path, &spec).unwrap();
    keep(&path);
    let img = Image::read(&path);

    let black = RGBColor(0, 0, 0);
    let column = |xv: f32| heat_pixel(&x, &y, (xv, 0.0)).0;
    // Rows of y in [0.25, 4.5]: the contours end at the last sample row (y = 4.75).
    let rows: Vec<i32> =
        (heat_pixel(&x, &y, (0.0, 4.5)).1..=heat_pixel(&x, &y, (0.0, 0.25)).1).collect();
    let hits = |c: RGBColor, xv: f32| {
        let px = column(xv);
        rows.iter()
            .filter(|&&py| (px - 3..=px + 3).any(|q| near(img.at(q, py), c, 8)))
            .count()
    };
    let all = rows.len();
    assert_eq!(hits(black, 3.0), all, "solid d contour at x = 3");
    let dashed = hits(black, 5.0);
    assert!(
        dashed > all / 3 && dashed < all,
        "dashed 0.5 contour at x = 5: {dashed} of {all}"
    );
    assert_eq!(
        hits(CONSERVATIVE_COLOR, 7.0),
        all,
        "verdict boundary at x = 7"
    );
    // Nothing black or blue elsewhere in the plot.
    for xv in [1.5, 4.0, 6.0, 8.0, 9.5] {
        assert_eq!(
            hits(black, xv) + hits(CONSERVATIVE_COLOR, xv),
            0,
            "a line at x = {xv}"
        );
    }
    // The stipple: dark dots right of x = 8.5, none left of it.
    let stippled = |xv: f32| {
        let px = column(xv);
        let under = zeta_color(xv / 10.0);
        rows.iter()
            .flat_map(|&py| (px - 2..=px + 2).map(move |q| (q, py)))
            .filter(|&(q, py)| near(img.at(q, py), blend(under, BAND_COLOR, 0.7), 12))
            .count()
    };
    assert!(stippled(9.3) > 0, "no stipple where the members disagree");
    assert_eq!(stippled(6.0), 0, "stipple where the members agree");
    // The colour map runs from red (x = 0.5) to blue (x = 9.5, under the stipple's gaps).
    let (lx, ly) = heat_pixel(&x, &y, (0.5, 2.5));
    assert!(near(img.at(lx, ly), zeta_color(0.05), 8));
    let (rx, ry) = heat_pixel(&x, &y, (6.0, 2.5));
    assert!(near(img.at(rx, ry), zeta_color(0.6), 8));
}

/// A circle-shaped ζ (feasible inside radius 8) on a 60 × 60 grid, true constraint |x| ≥ 6.
fn circle_case() -> (GridAxis, GridAxis, Vec<f32>, Vec<bool>) {
    let x = GridAxis::range(0, -13.0, 13.0, 26.0 / 60.0);
    let y = x;
    assert_eq!(x.count, 60);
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
        GridAxis::range(0, -1.0, 6.0, 0.05),
        GridAxis::range(1, -7.0, 5.0, 0.1),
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
            x: GridAxis::range(0, 0.0, 0.0, 0.1),
            ..base
        },
        HeatmapSpec {
            zeta: &[],
            x: GridAxis::range(0, 0.0, 0.0, 0.1),
            y: GridAxis::range(0, 0.0, 0.0, 0.1),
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
