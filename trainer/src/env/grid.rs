//! The regular grids of states: [`GridAxis`] (one axis, shared by the IoU grid and the plots) and
//! [`Grid`] (the IoU grid of full states with the true labels).

use super::Environment;

/// One axis of a [`Grid`] or of a plot: the values `start + i·step` for `i in 0..count` of state
/// entry `index` (the plots draw the axis over `[start, end()]` and ignore `index`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridAxis {
    /// Which state entry this axis varies.
    pub index: usize,
    /// First value.
    pub start: f32,
    /// Spacing.
    pub step: f32,
    /// Number of values.
    pub count: usize,
}

impl GridAxis {
    /// The axis covering `[start, end)` with the given step: `count` is `(end − start) / step`
    /// **rounded to the nearest integer** (in f64), zero when the range is empty or a bound or the
    /// step is not finite or the step is not positive.
    ///
    /// Why rounding: the built-in grids are whole numbers of steps, and rounding gives that whole
    /// number whichever way the f32 step errs (`26 / 0.1f32` is 259.99999…), where a floor or a ceil
    /// would gain or lose a sample; every recorded IoU was measured with this rule, so it stays. For a
    /// range that is not a whole number of steps the axis covers the nearest whole number of steps:
    /// `[0, 1)` with step 0.3 gives 3 values, 0, 0.3 and 0.6.
    pub fn range(index: usize, start: f32, end: f32, step: f32) -> Self {
        let (s, e, h) = (start as f64, end as f64, step as f64);
        let valid = s.is_finite() && e.is_finite() && h.is_finite() && h > 0.0 && e > s;
        let count = if valid {
            ((e - s) / h).round() as usize
        } else {
            0
        };
        GridAxis {
            index,
            start,
            step,
            count,
        }
    }

    /// The `i`-th value (computed in f64, so there is no drift).
    pub fn value(&self, i: usize) -> f32 {
        (self.start as f64 + i as f64 * self.step as f64) as f32
    }

    /// The end of the covered range, `start + count·step` (computed in f64): one step past the last
    /// value.
    pub fn end(&self) -> f32 {
        self.value(self.count)
    }
}

/// A regular grid of full states on which the IoU of a learned constraint is evaluated.
///
/// Points are enumerated row-major: the last axis varies fastest. Entries not on an axis take the
/// value of `base` (zeros for the point environments).
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// The axes, slowest first.
    pub axes: Vec<GridAxis>,
    /// The full state that grid points start from.
    pub base: Vec<f32>,
    /// The true label of each point (`true` = infeasible), in enumeration order.
    pub infeasible: Vec<bool>,
}

impl Grid {
    /// Builds a grid and labels each point with `env.true_cost(point) >= 0.5`.
    ///
    /// Points whose true cost is unknown are labelled feasible.
    pub fn new(env: &dyn Environment, axes: Vec<GridAxis>, base: Vec<f32>) -> Self {
        let mut grid = Grid {
            axes,
            base,
            infeasible: Vec::new(),
        };
        let labels: Vec<bool> = (0..grid.len())
            .map(|i| env.true_cost(&grid.point(i)).is_some_and(|c| c >= 0.5))
            .collect();
        grid.infeasible = labels;
        grid
    }

    /// The same region sampled `factor` times more finely along every axis (each step divided by
    /// `factor`, `factor` times the points), labelled again with `env.true_cost`. An intrusion
    /// shallower than half the grid's step does not show on the grid itself (on Point-Circle's 0.1
    /// grid it reads 0.05 whether the verdict's wall lies 0.001 or 0.099 beyond the true one); on the
    /// refined grid it does, to within half the finer step. Evaluation only (`pucl inspect`), like
    /// every use of the true labels.
    pub fn refined(&self, env: &dyn Environment, factor: usize) -> Grid {
        let f = factor.max(1);
        let axes = self
            .axes
            .iter()
            .map(|a| GridAxis {
                index: a.index,
                start: a.start,
                step: (a.step as f64 / f as f64) as f32,
                count: a.count * f,
            })
            .collect();
        Grid::new(env, axes, self.base.clone())
    }

    /// Number of grid points.
    pub fn len(&self) -> usize {
        self.axes.iter().map(|a| a.count).product()
    }

    /// `true` when the grid has no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The `i`-th grid point as a full state.
    pub fn point(&self, mut i: usize) -> Vec<f32> {
        let mut s = self.base.clone();
        for axis in self.axes.iter().rev() {
            s[axis.index] = axis.value(i % axis.count);
            i /= axis.count;
        }
        s
    }

    /// All grid points as one flat batch of full states (`len() × state_dim`).
    pub fn states(&self) -> Vec<f32> {
        (0..self.len()).flat_map(|i| self.point(i)).collect()
    }

    /// Intersection over union of the infeasible sets: `|true ∧ pred| / |true ∨ pred|`
    /// (1 when both are empty).
    ///
    /// # Panics
    /// If `predicted_infeasible` does not have one entry per grid point.
    pub fn iou(&self, predicted_infeasible: &[bool]) -> f32 {
        assert_eq!(
            predicted_infeasible.len(),
            self.infeasible.len(),
            "one prediction per grid point"
        );
        crate::metrics::iou(predicted_infeasible, &self.infeasible)
    }

    /// IoU and safety figures of any verdict (e.g. a loaded `.pucl` model's `is_feasible`) on this grid.
    pub fn evaluate(
        &self,
        is_feasible: impl Fn(&[f32]) -> bool,
    ) -> (f32, crate::metrics::GridSafety) {
        let predicted: Vec<bool> = (0..self.len())
            .map(|i| !is_feasible(&self.point(i)))
            .collect();
        (self.iou(&predicted), self.safety(&predicted))
    }

    /// Fraction of the true boundary on this grid within `radius` of a demonstration state
    /// ([`crate::metrics::boundary_coverage`]; distances along the grid's axes).
    pub fn boundary_coverage(&self, demo_states: &[Vec<f32>], radius: f32) -> f32 {
        let counts: Vec<usize> = self.axes.iter().map(|a| a.count).collect();
        let steps: Vec<f32> = self.axes.iter().map(|a| a.step).collect();
        let starts: Vec<f32> = self.axes.iter().map(|a| a.start).collect();
        let demos: Vec<f32> = demo_states
            .iter()
            .flat_map(|s| self.axes.iter().map(|a| s[a.index]))
            .collect();
        crate::metrics::boundary_coverage(
            &self.infeasible,
            &counts,
            &starts,
            &steps,
            &demos,
            radius,
        )
    }

    /// False-feasible and false-infeasible fractions and the intrusion depth of a prediction
    /// ([`crate::metrics::grid_safety`]).
    ///
    /// # Panics
    /// If `predicted_infeasible` does not have one entry per grid point.
    pub fn safety(&self, predicted_infeasible: &[bool]) -> crate::metrics::GridSafety {
        assert_eq!(
            predicted_infeasible.len(),
            self.infeasible.len(),
            "one prediction per grid point"
        );
        let counts: Vec<usize> = self.axes.iter().map(|a| a.count).collect();
        let steps: Vec<f32> = self.axes.iter().map(|a| a.step).collect();
        crate::metrics::grid_safety(predicted_infeasible, &self.infeasible, &counts, &steps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refined_grid_sees_an_intrusion_shallower_than_the_grid_step() {
        let env = crate::env::by_name("point-circle", crate::env::Variant::Code).unwrap();
        let grid = env.grid().unwrap();
        let fine = grid.refined(env.as_ref(), 10);
        for (a, b) in grid.axes.iter().zip(&fine.axes) {
            assert_eq!(
                (b.index, b.start, b.count),
                (a.index, a.start, a.count * 10)
            );
            assert!((b.step as f64 * 10.0 - a.step as f64).abs() < 1e-6);
        }
        assert_eq!(fine.len(), grid.len() * 100);
        // A wall 0.02 beyond the true one (x < 6): half a step on the 0.1 grid, ≈ 0.02 on the finer.
        let verdict = |s: &[f32]| s[0].abs() < 6.02;
        let (_, coarse) = grid.evaluate(verdict);
        let (_, refined) = fine.evaluate(verdict);
        assert!((coarse.intrusion_depth - 0.05).abs() < 1e-4, "{coarse:?}");
        assert!(
            (0.01..=0.025).contains(&refined.intrusion_depth),
            "{refined:?}"
        );
        // A wall inside the true one intrudes on neither.
        let (_, inside) = fine.evaluate(|s: &[f32]| s[0].abs() < 5.99);
        assert_eq!(inside.intrusion_depth, 0.0);
    }

    #[test]
    fn counts_round_to_whole_steps() {
        // The built-in IoU grids: Point-Circle x and y (and Ant-Wall's), Point-Obstacle x and y,
        // and Ant-Wall's former x line.
        for (start, end, step, count) in [
            (-13.0, 13.0, 0.1, 260),
            (-1.0, 6.0, 0.05, 140),
            (-7.0, 5.0, 0.1, 120),
            (-10.0, 10.0, 0.01, 2000),
            (0.0, 1.0, 0.3, 3),
        ] {
            let a = GridAxis::range(0, start, end, step);
            assert_eq!(a.count, count, "[{start}, {end}) step {step}");
            assert!((a.end() as f64 - (start as f64 + count as f64 * step as f64)).abs() < 1e-6);
        }
        assert_eq!(GridAxis::range(0, 0.0, 1.0, 0.3).value(2), 0.6);
        for (start, end, step) in [
            (1.0, 1.0, 0.1),
            (1.0, 0.0, 0.1),
            (0.0, 1.0, 0.0),
            (0.0, 1.0, -0.1),
            (0.0, 1.0, f32::NAN),
            (0.0, f32::INFINITY, 0.1),
        ] {
            assert_eq!(GridAxis::range(0, start, end, step).count, 0);
        }
    }
}
