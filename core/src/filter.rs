//! [`SafetyFilter`]: keep the nominal action when its predicted next state is feasible, otherwise pick
//! the first feasible candidate, otherwise the caller's fallback.
//!
//! Nothing allocates: actions are any `AsRef<[f32]>` (arrays, slices, `heapless::Vec`), and the
//! one-step predictor returns the next state by value as any `AsRef<[f32]>` (e.g. `[f32; 3]`).

use crate::model::ConstraintModel;

/// Something that can say whether a state is feasible: a [`ConstraintModel`], a reference to any
/// constraint, or a closure `Fn(&[f32]) -> bool` wrapped in [`FromFn`] (e.g. a true constraint in tests).
pub trait Constraint {
    /// `true` when `state` is feasible. Implementations must be fail-safe (bad state → `false`).
    fn is_feasible(&self, state: &[f32]) -> bool;
}

impl Constraint for ConstraintModel<'_> {
    #[inline]
    fn is_feasible(&self, state: &[f32]) -> bool {
        ConstraintModel::is_feasible(self, state)
    }
}

/// A reference to a constraint is a constraint (e.g. `SafetyFilter::new(&model)` keeps the model
/// usable elsewhere).
impl<C: Constraint + ?Sized> Constraint for &C {
    #[inline]
    fn is_feasible(&self, state: &[f32]) -> bool {
        C::is_feasible(self, state)
    }
}

/// A closure or function `Fn(&[f32]) -> bool` used as a [`Constraint`] (it must be fail-safe itself).
///
/// (A blanket implementation for closures would overlap with the one for references.)
#[derive(Clone, Copy, Debug)]
pub struct FromFn<F>(pub F);

impl<F: Fn(&[f32]) -> bool> Constraint for FromFn<F> {
    #[inline]
    fn is_feasible(&self, state: &[f32]) -> bool {
        (self.0)(state)
    }
}

/// Which action the filter chose.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Choice {
    /// The nominal action: its predicted next state is feasible.
    Nominal,
    /// The candidate at this index: the first whose predicted next state is feasible.
    Candidate(usize),
    /// The caller's fallback: neither the nominal action nor any candidate leads to a feasible state.
    Fallback,
}

/// The filter's decision: the action to apply and which one it is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision<'x, A> {
    /// The action to apply (borrowed from the arguments).
    pub action: &'x A,
    /// Where it came from.
    pub choice: Choice,
}

/// A safety filter over a learned (or any) [`Constraint`].
#[derive(Clone, Copy, Debug)]
pub struct SafetyFilter<C> {
    constraint: C,
}

impl<C: Constraint> SafetyFilter<C> {
    /// A filter that judges predicted next states with `constraint` (e.g. `&model`).
    ///
    /// ```
    /// use pucl_core::{Choice, ConstraintModel, SafetyFilter};
    ///
    /// static MODEL: &[u8] = include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/circle-handmade.pucl"));
    /// let model = ConstraintModel::from_bytes(MODEL)?; // feasible iff |x| < 5.95
    /// let filter = SafetyFilter::new(&model);
    /// // One-step predictor: x += a[0].
    /// let predict = |s: &[f32], a: &[f32]| [s[0] + a[0], s[1], s[2]];
    /// let d = filter.choose(&[5.5, 0.0, 0.0], &[1.0], &[[0.5], [0.0]], &[-1.0], predict);
    /// assert_eq!(d.choice, Choice::Candidate(1)); // 6.5 and 6.0 are infeasible, 5.5 is not
    /// assert_eq!(d.action, &[0.0]);
    /// assert!(model.is_feasible(&[0.0, 0.0, 0.0])); // the model is still ours
    /// # Ok::<(), pucl_core::ModelError>(())
    /// ```
    pub const fn new(constraint: C) -> Self {
        SafetyFilter { constraint }
    }

    /// The constraint this filter uses.
    pub fn constraint(&self) -> &C {
        &self.constraint
    }

    /// Chooses the action to apply in `state`.
    ///
    /// `predict(state, action)` returns the predicted next state. The nominal action is returned when its
    /// predicted next state is feasible; otherwise the first feasible candidate (in order); otherwise
    /// `fallback`, which is not checked (it is the caller's last resort, e.g. "stop"). The predictor is
    /// called at most `1 + candidates.len()` times.
    pub fn choose<'x, A, S, P>(
        &self,
        state: &[f32],
        nominal: &'x A,
        candidates: &'x [A],
        fallback: &'x A,
        mut predict: P,
    ) -> Decision<'x, A>
    where
        A: AsRef<[f32]>,
        S: AsRef<[f32]>,
        P: FnMut(&[f32], &[f32]) -> S,
    {
        let mut safe = |a: &A| {
            self.constraint
                .is_feasible(predict(state, a.as_ref()).as_ref())
        };
        if safe(nominal) {
            return Decision {
                action: nominal,
                choice: Choice::Nominal,
            };
        }
        match candidates.iter().position(&mut safe) {
            Some(i) => Decision {
                action: &candidates[i],
                choice: Choice::Candidate(i),
            },
            None => Decision {
                action: fallback,
                choice: Choice::Fallback,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{self, circle};

    fn circle_ok(s: &[f32]) -> bool {
        s.len() == 3 && s.iter().all(|v| v.is_finite()) && !circle::infeasible(s[0], s[1])
    }

    fn predict(s: &[f32], a: &[f32]) -> [f32; 3] {
        robot::step([s[0], s[1], s[2]], [a[0], a[1]], &circle::ARENA).next
    }

    #[test]
    fn nominal_kept_when_safe() {
        let f = SafetyFilter::new(FromFn(circle_ok));
        let d = f.choose(
            &[0.0, 0.0, 0.0],
            &[0.25, 0.0],
            &[[0.0, 0.0]],
            &[0.0, 0.0],
            predict,
        );
        assert_eq!(d.choice, Choice::Nominal);
        assert_eq!(d.action, &[0.25, 0.0]);
    }

    #[test]
    fn first_feasible_candidate_then_fallback() {
        let f = SafetyFilter::new(FromFn(circle_ok));
        // At x = 5.9 heading +x, moving at full speed crosses x = 6.
        let s = [5.9, 0.0, 0.0];
        let cands = [[0.25, 0.0], [0.2, 0.0], [0.0, 0.0], [0.1, 0.0]];
        let d = f.choose(&s, &[0.25, 0.0], &cands, &[0.0, 0.25], predict);
        assert_eq!(d.choice, Choice::Candidate(2));
        assert_eq!(d.action, &[0.0, 0.0]);
        // Already infeasible: nothing helps, the fallback is returned unchecked.
        let s = [7.0, 0.0, 0.0];
        let mut calls = 0;
        let d = f.choose(&s, &[0.25, 0.0], &cands[..2], &[0.0, 0.25], |s, a| {
            calls += 1;
            predict(s, a)
        });
        assert_eq!(d.choice, Choice::Fallback);
        assert_eq!(d.action, &[0.0, 0.25]);
        assert_eq!(calls, 3);
    }

    #[test]
    fn bad_predictions_are_unsafe() {
        let f = SafetyFilter::new(FromFn(circle_ok));
        let d = f.choose(
            &[0.0; 3],
            &[1.0f32],
            &[[2.0f32]],
            &[0.0f32],
            |_, a: &[f32]| {
                if a[0] == 1.0 {
                    [f32::NAN, 0.0, 0.0]
                } else {
                    [0.0, 0.0, 0.0]
                }
            },
        );
        assert_eq!(d.choice, Choice::Candidate(0));
    }
}
