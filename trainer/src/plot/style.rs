//! The plots' colours: the marks of the heatmap, the curves' palette and the ζ colour map.

use plotters::style::RGBColor;

/// Colour of the true constraint (boundary line and hatching).
pub(super) const TRUE_COLOR: RGBColor = RGBColor(120, 0, 15);
/// Demonstrations.
pub(super) const DEMO_COLOR: RGBColor = RGBColor(20, 170, 40);
/// Policy samples.
pub(super) const POLICY_COLOR: RGBColor = RGBColor(230, 20, 20);
/// Outline of the policy dots (dark red, so that dense policy samples stay red).
pub(super) const POLICY_EDGE: RGBColor = RGBColor(100, 0, 0);
/// Memory-buffer states.
pub(super) const MEMORY_COLOR: RGBColor = RGBColor(255, 225, 0);
/// The conservative verdict's boundary.
pub(super) const CONSERVATIVE_COLOR: RGBColor = RGBColor(20, 60, 200);
/// The stipple of the members' disagreement band.
pub(super) const BAND_COLOR: RGBColor = RGBColor(60, 60, 60);
/// Non-finite ζ values.
pub(super) const NAN_COLOR: RGBColor = RGBColor(150, 150, 150);
/// Outline of the point markers.
pub(super) const OUTLINE: RGBColor = RGBColor(30, 30, 30);

/// Line colours of the curves (matplotlib's tab10).
pub(super) const PALETTE: [RGBColor; 10] = [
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
pub(super) fn zeta_color(z: f32) -> RGBColor {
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

/// `a` moved the fraction `t` of the way towards `b`, per channel.
pub(super) fn blend(a: RGBColor, b: RGBColor, t: f32) -> RGBColor {
    let ch = |x: u8, y: u8| (x as f32 + (y as f32 - x as f32) * t).round() as u8;
    RGBColor(ch(a.0, b.0), ch(a.1, b.1), ch(a.2, b.2))
}
