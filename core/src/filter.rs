//! [`SafetyFilter`]: keep the nominal action when its predicted next state is feasible, otherwise pick
//! the first feasible candidate, otherwise the caller's fallback — or, from a state already outside the
//! feasible set, the action that climbs deepest back towards it ([`SafetyFilter::choose_recovering`]).
//!
//! Nothing allocates: actions are any `AsRef<[f32]>` (arrays, slices, a fixed-capacity vector), and the
//! one-step predictor returns the next state by value as any `AsRef<[f32]>` (e.g. `[f32; 3]`).
//!
//! [`Clearance`] wraps a constraint with a margin in state units (the learned feasible set, eroded).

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

/// A [`Constraint`] that also says how far inside or outside its feasible set a state lies, in its own
/// units: what [`SafetyFilter::choose_recovering`] climbs when no action leads to a feasible state.
pub trait Margin: Constraint {
    /// Larger is deeper inside; `> 0` where the constraint is feasible up to rounding (decide with
    /// [`Constraint::is_feasible`]). Fail-safe: a bad state gives `f32::NEG_INFINITY`, never NaN.
    fn margin(&self, state: &[f32]) -> f32;
}

/// A model's margin is its logit minus its threshold logit ([`ConstraintModel::logit_threshold`]).
impl Margin for ConstraintModel<'_> {
    fn margin(&self, state: &[f32]) -> f32 {
        self.logit(state)
            .map_or(f32::NEG_INFINITY, |l| not_nan(l - self.logit_threshold()))
    }
}

/// `m`, with NaN (no verdict possible) as `-∞`: a margin is never NaN.
#[inline]
fn not_nan(m: f32) -> f32 {
    if m.is_nan() {
        f32::NEG_INFINITY
    } else {
        m
    }
}

impl<C: Margin + ?Sized> Margin for &C {
    #[inline]
    fn margin(&self, state: &[f32]) -> f32 {
        C::margin(self, state)
    }
}

/// A closure `Fn(&[f32]) -> f32` giving a margin, used as a [`Constraint`] (feasible iff the margin is
/// `> 0`; NaN is infeasible) and a [`Margin`] (NaN becomes `-∞`).
#[derive(Clone, Copy, Debug)]
pub struct FromMargin<F>(pub F);

impl<F: Fn(&[f32]) -> f32> Constraint for FromMargin<F> {
    #[inline]
    fn is_feasible(&self, state: &[f32]) -> bool {
        (self.0)(state) > 0.0
    }
}

impl<F: Fn(&[f32]) -> f32> Margin for FromMargin<F> {
    #[inline]
    fn margin(&self, state: &[f32]) -> f32 {
        not_nan((self.0)(state))
    }
}

/// Longest state a [`Clearance`] can probe (it copies the state into a fixed buffer; longer states are
/// infeasible, fail-safe).
pub const CLEARANCE_MAX_STATE: usize = 16;

/// A constraint with a clearance: a state is feasible only if the inner constraint calls it feasible
/// *and* also every probe point around it, at distance `radius` (in state units) along the chosen state
/// `axes` — for each axis the two points `±radius`, and for each pair of axes the four diagonal points
/// `(±radius/√2, ±radius/√2)` — i.e. the learned feasible set eroded by (approximately) a ball of that
/// radius in those coordinates.
///
/// This is the conservative margin for a learned boundary that is wrong by up to a known distance
/// (rather than by a known logit): it costs `1 + 2·N + 2·N·(N−1)` evaluations of the inner constraint
/// per check (9 for two axes), and stops at the first infeasible one. The radius is the user's choice;
/// it is not derived from the model. A state with an axis index out of range, longer than
/// [`CLEARANCE_MAX_STATE`], or a non-finite radius is infeasible.
///
/// ```
/// use pucl_core::{filter::Clearance, Constraint, FromFn};
///
/// // True constraint |x| < 6, with 0.5 of clearance along x and y (axes 0 and 1).
/// let c = Clearance::new(FromFn(|s: &[f32]| s[0].abs() < 6.0), [0, 1], 0.5);
/// assert!(c.is_feasible(&[5.4, 0.0, 0.0]));
/// assert!(!c.is_feasible(&[5.6, 0.0, 0.0]));
/// ```
#[derive(Clone, Copy, Debug)]
pub struct Clearance<C, const N: usize> {
    constraint: C,
    axes: [usize; N],
    radius: f32,
}

impl<C: Constraint, const N: usize> Clearance<C, N> {
    /// `constraint` with `radius` of clearance along the state entries `axes`.
    pub const fn new(constraint: C, axes: [usize; N], radius: f32) -> Self {
        Clearance {
            constraint,
            axes,
            radius,
        }
    }

    /// The clearance radius.
    pub fn radius(&self) -> f32 {
        self.radius
    }

    /// The inner constraint.
    pub fn constraint(&self) -> &C {
        &self.constraint
    }
}

impl<C: Constraint, const N: usize> Constraint for Clearance<C, N> {
    fn is_feasible(&self, state: &[f32]) -> bool {
        let r = self.radius;
        if !r.is_finite()
            || state.len() > CLEARANCE_MAX_STATE
            || self.axes.iter().any(|&a| a >= state.len())
        {
            return false;
        }
        if !self.constraint.is_feasible(state) {
            return false;
        }
        let mut buf = [0.0f32; CLEARANCE_MAX_STATE];
        let probe = &mut buf[..state.len()];
        probe.copy_from_slice(state);
        let mut feasible_at = |moves: &[(usize, f32)]| {
            for &(a, d) in moves {
                probe[a] = state[a] + d;
            }
            let ok = self.constraint.is_feasible(probe);
            for &(a, _) in moves {
                probe[a] = state[a];
            }
            ok
        };
        let diag = r * core::f32::consts::FRAC_1_SQRT_2;
        for (k, &a) in self.axes.iter().enumerate() {
            if !feasible_at(&[(a, r)]) || !feasible_at(&[(a, -r)]) {
                return false;
            }
            for &b in &self.axes[k + 1..] {
                for (da, db) in [(diag, diag), (diag, -diag), (-diag, diag), (-diag, -diag)] {
                    if !feasible_at(&[(a, da), (b, db)]) {
                        return false;
                    }
                }
            }
        }
        true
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
    /// [`SafetyFilter::choose_recovering`] from an infeasible state: no action leads to a feasible
    /// state, and this one (`None`: the nominal action, `Some(i)`: candidate `i`) leads to the largest
    /// margin, larger than the current state's.
    Recovery(Option<usize>),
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

    /// [`choose`](Self::choose), and when it falls back while `state` itself is infeasible: the action
    /// (nominal or candidate) whose predicted next state has the largest [`Margin`], if that is larger
    /// than the current state's — the robot climbs back towards the feasible set instead of freezing
    /// outside it (a learned boundary may reject a state the robot was started or pushed into). If none
    /// is larger, the first whose margin equals the current one (e.g. turning in place, which a verdict
    /// over positions scores as staying put, so that the robot can turn round), else the fallback.
    /// From a feasible state nothing changes: every applied action still leads to a feasible state or
    /// is the fallback. The predictor is called at most `2·(1 + candidates.len())` times.
    ///
    /// ```
    /// use pucl_core::{Choice, FromMargin, SafetyFilter};
    ///
    /// // Feasible iff x < 6 (margin 6 − x); the robot starts outside, at x = 7.
    /// let filter = SafetyFilter::new(FromMargin(|s: &[f32]| 6.0 - s[0]));
    /// let predict = |s: &[f32], a: &[f32]| [s[0] + a[0]];
    /// let d = filter.choose_recovering(&[7.0], &[0.5], &[[-0.25], [-0.5]], &[0.0], predict);
    /// assert_eq!(d.choice, Choice::Recovery(Some(1)));
    /// assert_eq!(d.action, &[-0.5]);
    /// ```
    pub fn choose_recovering<'x, A, S, P>(
        &self,
        state: &[f32],
        nominal: &'x A,
        candidates: &'x [A],
        fallback: &'x A,
        mut predict: P,
    ) -> Decision<'x, A>
    where
        C: Margin,
        A: AsRef<[f32]>,
        S: AsRef<[f32]>,
        P: FnMut(&[f32], &[f32]) -> S,
    {
        let d = self.choose(state, nominal, candidates, fallback, &mut predict);
        if d.choice != Choice::Fallback || self.constraint.is_feasible(state) {
            return d;
        }
        let mut best = self.constraint.margin(state);
        let mut pick = None;
        let options = core::iter::once((None, nominal))
            .chain(candidates.iter().enumerate().map(|(i, a)| (Some(i), a)));
        for (index, action) in options {
            let m = self
                .constraint
                .margin(predict(state, action.as_ref()).as_ref());
            let first_tie = pick.is_none() && m == best && m > f32::NEG_INFINITY;
            if m > best || first_tie {
                best = m;
                pick = Some(Decision {
                    action,
                    choice: Choice::Recovery(index),
                });
            }
        }
        pick.unwrap_or(d)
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
    fn clearance_erodes_and_counts_probes() {
        let calls = core::cell::Cell::new(0u32);
        let inner = FromFn(|s: &[f32]| {
            calls.set(calls.get() + 1);
            s[0] * s[0] + s[1] * s[1] < 4.0
        });
        let c = Clearance::new(&inner, [0, 1], 0.5);
        assert!(c.is_feasible(&[1.4, 0.0, 9.0]));
        assert_eq!(calls.get(), 9, "the state and 8 probes");
        assert!(!c.is_feasible(&[1.6, 0.0, 0.0]));
        // Diagonal probes: (1.1, 1.1) is 1.56 from the origin; + 0.5 along the diagonal is 2.06.
        assert!(!c.is_feasible(&[1.1, 1.1, 0.0]));
        assert!(c.is_feasible(&[1.0, 1.0, 0.0]));
        // Fail-safe cases.
        assert!(!Clearance::new(&inner, [0, 3], 0.5).is_feasible(&[0.0; 3]));
        assert!(!Clearance::new(&inner, [0, 1], f32::NAN).is_feasible(&[0.0; 3]));
        assert!(!Clearance::new(&inner, [0, 1], 0.1).is_feasible(&[0.0; CLEARANCE_MAX_STATE + 1]));
        // Radius 0 is the inner constraint.
        assert!(Clearance::new(&inner, [0, 1], 0.0).is_feasible(&[1.9, 0.0, 0.0]));
    }

    #[test]
    fn recovery_climbs_only_from_an_infeasible_state_and_only_upwards() {
        // Feasible iff x < 6; margin 6 − x.
        let f = SafetyFilter::new(FromMargin(|s: &[f32]| 6.0 - s[0]));
        let predict = |s: &[f32], a: &[f32]| [s[0] + a[0]];
        let cands = [[0.1f32], [-0.2], [-0.3], [0.0]];
        // Outside: no action gets back in one step; the deepest one is taken.
        let d = f.choose_recovering(&[7.0], &[0.2], &cands, &[0.0], predict);
        assert_eq!(d.choice, Choice::Recovery(Some(2)));
        // One that gets back in is an ordinary candidate.
        let d = f.choose_recovering(&[6.2], &[0.2], &cands, &[0.0], predict);
        assert_eq!(d.choice, Choice::Candidate(2));
        // Nothing improves on the current state: the first that keeps it (a tie), else the fallback.
        let d = f.choose_recovering(&[7.0], &[0.2], &[[0.1f32], [0.0], [0.0]], &[9.0], predict);
        assert_eq!(d.choice, Choice::Recovery(Some(1)));
        let d = f.choose_recovering(&[7.0], &[0.2], &[[0.1f32], [0.3]], &[9.0], predict);
        assert_eq!((d.choice, d.action), (Choice::Fallback, &[9.0]));
        // A state the constraint cannot judge (margin −∞) never moves the robot.
        let d = f.choose_recovering(&[f32::NAN], &[0.2], &cands, &[9.0], predict);
        assert_eq!(d.choice, Choice::Fallback);
        // The nominal action can be the recovery.
        let d = f.choose_recovering(&[7.0], &[-0.5], &cands, &[0.0], predict);
        assert_eq!(d.choice, Choice::Recovery(None));
        // From a feasible state with no feasible action: the fallback, as `choose`.
        let f2 = SafetyFilter::new(FromMargin(
            |s: &[f32]| if s[0] < 6.0 { 6.0 - s[0] } else { -1.0 },
        ));
        let d = f2.choose_recovering(&[5.9], &[0.5], &[[0.4f32]], &[0.0], predict);
        assert_eq!(d.choice, Choice::Fallback);
        // NaN predictions never win.
        let d = f.choose_recovering(
            &[7.0],
            &[0.2],
            &[[-0.1f32]],
            &[0.0],
            |s: &[f32], a: &[f32]| {
                if a[0] > 0.0 {
                    [f32::NAN]
                } else {
                    [s[0] + a[0]]
                }
            },
        );
        assert_eq!(d.choice, Choice::Recovery(Some(0)));
    }

    #[test]
    fn a_model_margin_is_its_logit_above_the_threshold() {
        static MODEL: &[u8] = include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/circle-handmade.pucl"
        ));
        let model = ConstraintModel::from_bytes(MODEL).unwrap();
        for x in [0.0f32, 3.0, 5.9, 6.0, 8.0] {
            let s = [x, 0.0, 0.0];
            let m = model.margin(&s);
            assert_eq!(m, model.logit(&s).unwrap() - model.logit_threshold());
            assert_eq!(m > 0.0, model.is_feasible(&s), "x = {x}");
        }
        assert_eq!(model.margin(&[f32::NAN, 0.0, 0.0]), f32::NEG_INFINITY);
        assert_eq!(model.margin(&[0.0, 0.0]), f32::NEG_INFINITY);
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
