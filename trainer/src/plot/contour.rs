//! The grid layout of the plots ([`grid_index`], [`grid_from_fn`]) and the contours of a grid:
//! marching squares ([`marching_squares`]) and its segments stitched into polylines ([`contour_lines`]).

use std::collections::HashMap;

use super::error::{samples, PlotError};
use crate::env::GridAxis;

/// Index of grid sample `(ix, iy)` in the row-major grid layout used throughout this module:
/// **x outer, y inner**, i.e. `ix · ny + iy` where `ny = y.count` (the
/// enumeration order of [`crate::env::Grid`] with the axes `[x, y]`: the last axis varies fastest).
pub fn grid_index(ix: usize, iy: usize, ny: usize) -> usize {
    ix * ny + iy
}

/// Samples `f(x, y)` on the grid in the layout of [`grid_index`] (x outer, y inner).
/// Convenience for callers that have a closure (e.g. a classifier) instead of a filled grid.
pub fn grid_from_fn(x: &GridAxis, y: &GridAxis, f: impl Fn(f32, f32) -> f32) -> Vec<f32> {
    let (nx, ny) = (x.count, y.count);
    let mut out = Vec::with_capacity(nx * ny);
    for ix in 0..nx {
        let xv = x.value(ix);
        for iy in 0..ny {
            out.push(f(xv, y.value(iy)));
        }
    }
    out
}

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
/// Errors with [`PlotError::InvalidInput`] if an axis is empty or `values.len() != x.count · y.count`.
pub fn contour_lines(
    values: &[f32],
    x: &GridAxis,
    y: &GridAxis,
    level: f32,
) -> Result<Vec<Vec<(f32, f32)>>, PlotError> {
    let nx = samples(x, "x")?;
    let ny = samples(y, "y")?;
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

#[cfg(test)]
mod tests {
    use super::*;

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
        let x = GridAxis::range(0, 0.0, 3.0, 1.0);
        let lines = contour_lines(&v, &x, &x, 0.5).unwrap();
        assert_eq!(lines.len(), 1);
        assert_eq!(lines[0].len(), 5, "closed loop repeats its first point");
        assert_eq!(lines[0].first(), lines[0].last());

        // A ramp in x (value = ix) crossed at 1.25: one straight open line at x = 1.25.
        let ramp = grid_from_fn(
            &GridAxis::range(0, 0.0, 4.0, 1.0),
            &GridAxis::range(0, 0.0, 3.0, 1.0),
            |x, _| x,
        );
        let axis_x = GridAxis::range(0, 0.0, 4.0, 1.0);
        let axis_y = GridAxis::range(0, 0.0, 3.0, 1.0);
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
        assert!(contour_lines(&v, &GridAxis::range(0, 0.0, 2.0, 1.0), &x, 0.5).is_err());
    }
}
