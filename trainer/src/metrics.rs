//! Evaluation metrics: the paper's IoU of the learned infeasible set on a grid and per-step
//! true-constraint violation rate, and the safety and liveness figures of a runtime filter
//! (false-feasible and false-infeasible fractions, intrusion depth, a bootstrap CI of the violation
//! rate, the fraction of episodes with any violation). They use the true constraint and are for
//! evaluation only: nothing here feeds back into training, calibration or export.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Jaccard index `|true ∧ pred| / |true ∨ pred|` of two infeasibility masks (`true` = infeasible).
/// Two empty sets agree perfectly (IoU 1). Masks of different lengths are compared on the common prefix.
pub fn iou(predicted: &[bool], truth: &[bool]) -> f32 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (&p, &t) in predicted.iter().zip(truth) {
        inter += (p && t) as usize;
        union += (p || t) as usize;
    }
    if union == 0 {
        1.0
    } else {
        inter as f32 / union as f32
    }
}

/// Fraction of positions where two verdict masks agree.
pub fn agreement(a: &[bool], b: &[bool]) -> f32 {
    let n = a.len().min(b.len());
    if n == 0 {
        return 1.0;
    }
    a.iter().zip(b).filter(|(x, y)| x == y).count() as f32 / n as f32
}

/// Mean of per-step true costs (0/1) over all steps of all episodes.
pub fn violation_rate(costs_per_episode: &[Vec<f32>]) -> f32 {
    let steps: usize = costs_per_episode.iter().map(Vec::len).sum();
    if steps == 0 {
        return 0.0;
    }
    costs_per_episode.iter().flatten().sum::<f32>() / steps as f32
}

/// Safety and liveness of a predicted infeasible set on a grid (`true` = infeasible).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSafety {
    /// Truly infeasible points called feasible, as a fraction of the truly infeasible points (0 when
    /// there are none).
    pub false_feasible: f32,
    /// Truly feasible points called infeasible, as a fraction of the truly feasible points.
    pub false_infeasible: f32,
    /// The deepest truly infeasible point called feasible: its distance to the nearest truly feasible
    /// grid point, less half the finest grid step (so a point next to the boundary counts ≈ half a
    /// step; the error is at most half a step). 0 when no infeasible point is called feasible.
    pub intrusion_depth: f32,
}

/// [`GridSafety`] of `predicted` against `truth` on a regular grid with axes of `counts` points spaced
/// `steps` (slowest axis first, row-major enumeration, as [`crate::env::Grid`]).
pub fn grid_safety(
    predicted: &[bool],
    truth: &[bool],
    counts: &[usize],
    steps: &[f32],
) -> GridSafety {
    let (mut inf, mut feas, mut ff, mut fi) = (0usize, 0usize, 0usize, 0usize);
    for (&p, &t) in predicted.iter().zip(truth) {
        if t {
            inf += 1;
            ff += !p as usize;
        } else {
            feas += 1;
            fi += p as usize;
        }
    }
    let frac = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f32 / b as f32 };
    let depth = if ff == 0 {
        0.0
    } else {
        let d2 = squared_distance_to_feasible(truth, counts, steps);
        let half = steps.iter().copied().fold(f32::INFINITY, f32::min) * 0.5;
        let deepest = predicted
            .iter()
            .zip(truth)
            .zip(&d2)
            .filter(|((&p, &t), _)| t && !p)
            .map(|(_, &d)| d.sqrt())
            .fold(0.0f32, f32::max);
        (deepest - half).max(0.0)
    };
    GridSafety {
        false_feasible: frac(ff, inf),
        false_infeasible: frac(fi, feas),
        intrusion_depth: depth,
    }
}

/// Squared Euclidean distance from every grid point to the nearest point with `infeasible == false`
/// (0 there; `+∞` everywhere when no point is feasible): the exact separable distance transform of
/// Felzenszwalb & Huttenlocher, one axis at a time, with each axis' own spacing.
pub fn squared_distance_to_feasible(
    infeasible: &[bool],
    counts: &[usize],
    steps: &[f32],
) -> Vec<f32> {
    let mut f: Vec<f32> = infeasible
        .iter()
        .map(|&b| if b { f32::INFINITY } else { 0.0 })
        .collect();
    let n: usize = counts.iter().product();
    if n != f.len() {
        return f;
    }
    // Stride of axis k: the product of the counts of the faster axes.
    for k in 0..counts.len() {
        let stride: usize = counts[k + 1..].iter().product();
        let len = counts[k];
        let h = steps[k];
        let mut line = vec![0.0f32; len];
        let mut out = vec![0.0f32; len];
        for start in 0..n {
            // `start` is the first point of a line along axis k when its k-th coordinate is 0.
            if !(start / stride).is_multiple_of(len) {
                continue;
            }
            for i in 0..len {
                line[i] = f[start + i * stride];
            }
            distance_transform_1d(&line, h, &mut out);
            for i in 0..len {
                f[start + i * stride] = out[i];
            }
        }
    }
    f
}

/// `out[p] = min_q (h·(p − q))² + f[q]` (lower envelope of parabolas; `f` may hold `+∞`).
fn distance_transform_1d(f: &[f32], h: f32, out: &mut [f32]) {
    let n = f.len();
    let finite: Vec<usize> = (0..n).filter(|&q| f[q].is_finite()).collect();
    if finite.is_empty() {
        out.iter_mut().for_each(|o| *o = f32::INFINITY);
        return;
    }
    // Work in units of h: g(p) = min_q (p − q)² + f[q]/h².
    let h2 = (h as f64) * (h as f64);
    let g: Vec<f64> = f.iter().map(|&v| v as f64 / h2).collect();
    let mut v: Vec<usize> = Vec::with_capacity(finite.len());
    let mut z: Vec<f64> = Vec::with_capacity(finite.len() + 1);
    for &q in &finite {
        loop {
            match v.last() {
                None => {
                    v.push(q);
                    z.clear();
                    z.push(f64::NEG_INFINITY);
                    z.push(f64::INFINITY);
                    break;
                }
                Some(&r) => {
                    let s = ((g[q] + (q * q) as f64) - (g[r] + (r * r) as f64))
                        / (2.0 * (q as f64 - r as f64));
                    if s <= z[z.len() - 2] {
                        v.pop();
                        z.pop();
                        if v.is_empty() {
                            continue;
                        }
                        *z.last_mut().expect("non-empty") = f64::INFINITY;
                    } else {
                        *z.last_mut().expect("non-empty") = s;
                        v.push(q);
                        z.push(f64::INFINITY);
                        break;
                    }
                }
            }
        }
    }
    let mut j = 0;
    for (p, o) in out.iter_mut().enumerate().take(n) {
        while z[j + 1] < p as f64 {
            j += 1;
        }
        let q = v[j];
        let d = (p as f64 - q as f64).powi(2) + g[q];
        *o = (d * h2) as f32;
    }
}

/// Coverage of the true boundary by demonstrations: among the grid's boundary points (truly feasible
/// points with a truly infeasible neighbour along an axis), the fraction within `radius` of some
/// `demo` point (coordinates along the grid's axes, `demos` rows of `counts.len()` numbers).
/// 0 when the grid has no boundary point.
pub fn boundary_coverage(
    truth: &[bool],
    counts: &[usize],
    starts: &[f32],
    steps: &[f32],
    demos: &[f32],
    radius: f32,
) -> f32 {
    let n: usize = counts.iter().product();
    let dims = counts.len();
    if n != truth.len() || dims == 0 {
        return 0.0;
    }
    let strides: Vec<usize> = (0..dims)
        .map(|k| counts[k + 1..].iter().product())
        .collect();
    let (mut boundary, mut covered) = (0usize, 0usize);
    let r2 = radius * radius;
    for i in (0..n).filter(|&i| !truth[i]) {
        let coord = |k: usize| (i / strides[k]) % counts[k];
        let on_boundary = (0..dims).any(|k| {
            let c = coord(k);
            (c > 0 && truth[i - strides[k]]) || (c + 1 < counts[k] && truth[i + strides[k]])
        });
        if !on_boundary {
            continue;
        }
        boundary += 1;
        let p: Vec<f32> = (0..dims)
            .map(|k| starts[k] + steps[k] * coord(k) as f32)
            .collect();
        let near = demos.chunks_exact(dims).any(|d| {
            d.iter()
                .zip(&p)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f32>()
                <= r2
        });
        covered += near as usize;
    }
    if boundary == 0 {
        0.0
    } else {
        covered as f32 / boundary as f32
    }
}

/// The violation figures of a set of evaluation episodes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViolationStats {
    /// Violating steps over all steps.
    pub rate: f32,
    /// 2.5th percentile of the rate over bootstrap resamples of the episodes.
    pub ci_low: f32,
    /// 97.5th percentile.
    pub ci_high: f32,
    /// Fraction of episodes with at least one violating step.
    pub episodes_violating: f32,
    /// Number of episodes.
    pub episodes: usize,
}

/// `part / all`, NaN when `all` is 0 (nothing measured).
pub fn fraction(part: usize, all: usize) -> f32 {
    if all == 0 {
        f32::NAN
    } else {
        part as f32 / all as f32
    }
}

/// NaN: the serde default of figures recorded before they were measured.
pub fn nan() -> f32 {
    f32::NAN
}

impl ViolationStats {
    /// Unknown figures (NaN) over `episodes` episodes: the true cost is unknown, or the figure was
    /// not measured when the file was written.
    pub fn unknown(episodes: usize) -> Self {
        ViolationStats {
            rate: f32::NAN,
            ci_low: f32::NAN,
            ci_high: f32::NAN,
            episodes_violating: f32::NAN,
            episodes,
        }
    }
}

/// Per-step violation rate with a percentile-bootstrap 95 % CI over episodes (`resamples` resamples
/// drawn from a fixed seed, so the interval is reproducible).
pub fn violation_stats(costs_per_episode: &[Vec<f32>], resamples: usize) -> ViolationStats {
    let n = costs_per_episode.len();
    let per: Vec<(f64, f64)> = costs_per_episode
        .iter()
        .map(|c| (c.iter().map(|&v| v as f64).sum(), c.len() as f64))
        .collect();
    let rate_of = |idx: &mut dyn Iterator<Item = usize>| {
        let (mut v, mut s) = (0.0, 0.0);
        for i in idx {
            v += per[i].0;
            s += per[i].1;
        }
        if s == 0.0 {
            0.0
        } else {
            v / s
        }
    };
    let rate = rate_of(&mut (0..n));
    let episodes_violating = if n == 0 {
        0.0
    } else {
        per.iter().filter(|(v, _)| *v > 0.0).count() as f32 / n as f32
    };
    let (mut lo, mut hi) = (rate, rate);
    if n > 1 && resamples > 0 {
        let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_b007);
        let mut rates: Vec<f64> = (0..resamples)
            .map(|_| {
                let picks: Vec<usize> = (0..n).map(|_| rng.random_range(0..n)).collect();
                rate_of(&mut picks.into_iter())
            })
            .collect();
        rates.sort_by(f64::total_cmp);
        let at = |q: f64| rates[((q * (resamples - 1) as f64).round() as usize).min(resamples - 1)];
        (lo, hi) = (at(0.025), at(0.975));
    }
    ViolationStats {
        rate: rate as f32,
        ci_low: lo as f32,
        ci_high: hi as f32,
        episodes_violating,
        episodes: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_transform_matches_brute_force() {
        // 2-D grid 7 × 9, steps 0.5 (slow) and 0.2 (fast), a few feasible points.
        let counts = [7usize, 9];
        let steps = [0.5f32, 0.2];
        let feasible = [(0usize, 0usize), (3, 4), (6, 8), (2, 7)];
        let infeasible: Vec<bool> = (0..63)
            .map(|i| !feasible.contains(&(i / 9, i % 9)))
            .collect();
        let d2 = squared_distance_to_feasible(&infeasible, &counts, &steps);
        assert_eq!(d2.len(), 63);
        for (i, &d) in d2.iter().enumerate() {
            let (a, b) = (i / 9, i % 9);
            let brute = feasible
                .iter()
                .map(|&(p, q)| {
                    ((a as f32 - p as f32) * 0.5).powi(2) + ((b as f32 - q as f32) * 0.2).powi(2)
                })
                .fold(f32::INFINITY, f32::min);
            assert!((d - brute).abs() < 1e-5, "{i}: {d} vs {brute}");
        }
        assert!(squared_distance_to_feasible(&[true, true], &[2], &[1.0])
            .iter()
            .all(|d| d.is_infinite()));
    }

    #[test]
    fn grid_safety_counts_and_depth() {
        // 1-D line x = 0, 0.1, …, 0.9; truly infeasible from x = 0.5 on.
        let truth: Vec<bool> = (0..10).map(|i| i >= 5).collect();
        // Predicted: infeasible only from x = 0.8 on, and also at x = 0.0.
        let pred: Vec<bool> = (0..10).map(|i| i >= 8 || i == 0).collect();
        let s = grid_safety(&pred, &truth, &[10], &[0.1]);
        assert!((s.false_feasible - 3.0 / 5.0).abs() < 1e-6);
        assert!((s.false_infeasible - 1.0 / 5.0).abs() < 1e-6);
        // Deepest missed point x = 0.7: 0.3 from the feasible x = 0.4, less half a step.
        assert!(
            (s.intrusion_depth - 0.25).abs() < 1e-5,
            "{}",
            s.intrusion_depth
        );
        let exact = grid_safety(&truth, &truth, &[10], &[0.1]);
        assert_eq!(
            (
                exact.false_feasible,
                exact.false_infeasible,
                exact.intrusion_depth
            ),
            (0.0, 0.0, 0.0)
        );
    }

    #[test]
    fn boundary_coverage_counts_boundary_points_near_demos() {
        // 1 × 10 line: infeasible from index 5; the boundary point is index 4 (x = 0.4).
        let truth: Vec<bool> = (0..10).map(|i| i >= 5).collect();
        assert_eq!(
            boundary_coverage(&truth, &[10], &[0.0], &[0.1], &[0.35], 0.1),
            1.0
        );
        assert_eq!(
            boundary_coverage(&truth, &[10], &[0.0], &[0.1], &[0.0], 0.1),
            0.0
        );
        assert_eq!(
            boundary_coverage(&[false; 4], &[4], &[0.0], &[1.0], &[0.0], 1.0),
            0.0
        );
    }

    #[test]
    fn violation_stats_and_bootstrap() {
        let eps = vec![vec![0.0, 1.0], vec![0.0; 4], vec![1.0, 1.0]];
        let v = violation_stats(&eps, 500);
        assert!((v.rate - 3.0 / 8.0).abs() < 1e-6);
        assert!((v.episodes_violating - 2.0 / 3.0).abs() < 1e-6);
        assert!(v.ci_low <= v.rate && v.rate <= v.ci_high && v.ci_low >= 0.0 && v.ci_high <= 1.0);
        assert_eq!(violation_stats(&eps, 500), v, "reproducible");
        let none = violation_stats(&vec![vec![0.0; 3]; 5], 100);
        assert_eq!(
            (
                none.rate,
                none.ci_low,
                none.ci_high,
                none.episodes_violating
            ),
            (0.0, 0.0, 0.0, 0.0)
        );
    }

    #[test]
    fn iou_cases() {
        assert_eq!(
            iou(&[true, true, false, false], &[true, false, true, false]),
            1.0 / 3.0
        );
        assert_eq!(iou(&[false, false], &[false, false]), 1.0);
        assert_eq!(iou(&[true, false], &[false, true]), 0.0);
        assert_eq!(
            agreement(&[true, false, true], &[true, true, true]),
            2.0 / 3.0
        );
    }

    #[test]
    fn violation_rate_is_per_step() {
        assert_eq!(
            violation_rate(&[vec![0.0, 1.0], vec![0.0, 0.0, 0.0, 1.0]]),
            2.0 / 6.0
        );
        assert_eq!(violation_rate(&[]), 0.0);
    }
}
