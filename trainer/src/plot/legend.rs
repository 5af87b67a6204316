//! Legends and the colour bar: a framed box of marks with labels (the heatmap's side panel, the
//! curves' legend) and the heatmap's ζ colour bar with d and 0.5 marked.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::output::Root;
use super::style::{blend, zeta_color, BAND_COLOR, TRUE_COLOR};
use super::text::{font, short_number};

/// Height of one legend row in pixels.
const ROW_H: i32 = 24;

/// The mark in front of a legend label.
pub(super) enum Mark {
    /// A line of a colour and width, dashed or solid.
    Line(RGBColor, u32, bool),
    /// A curve's line over its translucent ± std band.
    Band(RGBColor),
    /// The hatched swatch of the true infeasible region.
    TrueLine,
    /// The stipple of the members' disagreement band.
    Stipple,
    /// A dot: fill colour, radius, outline colour.
    Dot(RGBColor, i32, RGBColor),
}

/// Where a legend box goes: its top-left corner and width, and (as offsets from its left edge) the
/// horizontal span of the marks and the start of the labels.
pub(super) struct LegendBox {
    pub(super) x: i32,
    pub(super) y: i32,
    pub(super) width: i32,
    pub(super) marks: (i32, i32),
    pub(super) label_x: i32,
}

/// Draws a white, grey-framed legend box with one row per entry; returns its height in pixels.
pub(super) fn draw_legend(
    root: &Root<'_>,
    at: &LegendBox,
    entries: &[(Mark, String)],
) -> Result<i32, String> {
    let e = |err: DrawingAreaErrorKind<_>| err.to_string();
    let (x, y) = (at.x, at.y);
    let h = entries.len() as i32 * ROW_H + 12;
    root.draw(&Rectangle::new(
        [(x, y), (x + at.width, y + h)],
        WHITE.filled(),
    ))
    .map_err(e)?;
    root.draw(&Rectangle::new(
        [(x, y), (x + at.width, y + h)],
        RGBColor(120, 120, 120).stroke_width(1),
    ))
    .map_err(e)?;
    let mut ry = y + 6 + ROW_H / 2;
    for (mark, label) in entries {
        draw_mark(root, mark, (x + at.marks.0, x + at.marks.1), ry)?;
        root.draw(&Text::new(
            label.clone(),
            (x + at.label_x, ry),
            font(15.0).pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(e)?;
        ry += ROW_H;
    }
    Ok(h)
}

/// Draws `mark` from column `mx0` to `mx1` centred on row `ry`.
fn draw_mark(root: &Root<'_>, mark: &Mark, (mx0, mx1): (i32, i32), ry: i32) -> Result<(), String> {
    let e = |err: DrawingAreaErrorKind<_>| err.to_string();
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
        Mark::Band(c) => {
            root.draw(&Rectangle::new(
                [(mx0, ry - 7), (mx1, ry + 7)],
                c.mix(0.18).filled(),
            ))
            .map_err(e)?;
            root.draw(&PathElement::new(
                vec![(mx0, ry), (mx1, ry)],
                c.stroke_width(2),
            ))
            .map_err(e)?;
        }
        Mark::Dot(c, r, edge) => {
            let centre = ((mx0 + mx1) / 2, ry);
            root.draw(&Circle::new(centre, *r, c.filled())).map_err(e)?;
            root.draw(&Circle::new(centre, *r, edge.stroke_width(1)))
                .map_err(e)?;
        }
    }
    Ok(())
}

/// The ζ colour bar from 0 (at `bottom`, at least 120 px below `y`) to 1 (at `y`), with the label
/// ζθ(s) above it, ticks at 0, 0.25, …, 1, the 0.5 mark dashed and the threshold `d` solid.
pub(super) fn draw_colour_bar(
    root: &Root<'_>,
    x: i32,
    y: i32,
    bottom: i32,
    threshold: f32,
) -> Result<(), String> {
    let e = |err: DrawingAreaErrorKind<_>| err.to_string();
    root.draw(&Text::new(
        "ζθ(s)".to_string(),
        (x + 8, y - 12),
        font(16.0).pos(Pos::new(HPos::Left, VPos::Center)),
    ))
    .map_err(e)?;
    let bar_top = y;
    let bar_bottom = bottom.max(bar_top + 120);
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
    if threshold.is_finite() {
        let py = zy(threshold);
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
