//! The calibrated members and their agreement: a state is feasible only where every member, at every
//! point of a small stencil around it (the state-space margin), calls it feasible.

use crate::pu::FloatMlp;
use crate::vote::majority_margin;

/// One calibrated member: feasible iff `logit > threshold`.
#[derive(Clone, Debug)]
pub struct Member {
    /// The member's classifier.
    pub zeta: FloatMlp,
    /// Its calibrated logit threshold.
    pub threshold: f32,
    /// Its held-out (out-of-bag) demonstration states.
    pub held_out: usize,
}

/// The calibrated members and the state-space margin of their agreement.
#[derive(Clone, Debug)]
pub struct Ensemble {
    /// The members: first the `voters` (the run's own ζθ, and with `vote = K` its peers'), then the
    /// bootstrap members.
    pub members: Vec<Member>,
    /// How many leading members are independent runs that decide by majority
    /// ([`crate::vote::majority_margin`]; 1: the run's own ζθ alone). The bootstrap members after them
    /// must each agree.
    pub voters: usize,
    /// Which state entries the margin erodes along (the classifier's inputs).
    pub inputs: Vec<usize>,
    /// The margin in state units: a state is feasible only if every member calls every point of the
    /// stencil around it (offsets `−margin, 0, +margin` along each input) feasible. With [`Cells`],
    /// the margin of the cells that hold too few held-out states for their own.
    pub margin: f32,
    /// Margins calibrated cell by cell (`None`: [`Ensemble::margin`] everywhere).
    pub cells: Option<Cells>,
}

/// A regular partition of the box along the classifier's inputs, with one margin per cell.
#[derive(Clone, Debug, PartialEq)]
pub struct Cells {
    /// Lower bounds of the box, one per input.
    pub lo: Vec<f32>,
    /// Upper bounds of the box, one per input.
    pub hi: Vec<f32>,
    /// Cells per input.
    pub per_axis: usize,
    /// The margin of each cell (row-major over the inputs, the first input slowest).
    pub margins: Vec<f32>,
}

impl Cells {
    /// The cell of `s` (states outside the box belong to the nearest cell).
    pub fn index(&self, s: &[f32], inputs: &[usize]) -> usize {
        let k = self.per_axis;
        inputs.iter().enumerate().fold(0, |acc, (j, &i)| {
            let w = self.hi[j] - self.lo[j];
            let c = if w > 0.0 && s[i].is_finite() {
                (((s[i] - self.lo[j]) / w * k as f32).floor().max(0.0) as usize).min(k - 1)
            } else {
                0
            };
            acc * k + c
        })
    }
}

impl Ensemble {
    /// The score at `s` alone: the voters' majority margin and every bootstrap member's
    /// `logit_k(s) − t_k`, the smallest of them; positive iff the majority of the voters and every
    /// bootstrap member call `s` feasible.
    pub fn score_at(&self, s: &[f32]) -> f32 {
        self.score_shifted(s, 0.0)
    }

    /// [`Ensemble::score_at`] with every bootstrap member's threshold lowered by `delta` (the voters'
    /// stay: calibration never makes the verdict more permissive than the learner's own vote).
    pub fn score_shifted(&self, s: &[f32], delta: f32) -> f32 {
        self.bootstrap()
            .iter()
            .map(|m| m.zeta.logit(s) - m.threshold + delta)
            .fold(self.vote_margin(s), f32::min)
    }

    /// The voters (at least the first member) and the bootstrap members after them.
    fn split(&self) -> (&[Member], &[Member]) {
        self.members
            .split_at(self.voters.clamp(1, self.members.len()))
    }

    /// The bootstrap members (after the voters).
    pub fn bootstrap(&self) -> &[Member] {
        self.split().1
    }

    /// The voters' majority margin at `s` ([`majority_margin`]).
    fn vote_margin(&self, s: &[f32]) -> f32 {
        majority_margin(self.split().0.iter().map(|m| m.zeta.logit(s) - m.threshold))
    }

    /// `true` where the voters' majority calls `s` feasible (the learner's plain verdict: no
    /// bootstrap member, no margin).
    pub fn vote_feasible(&self, s: &[f32]) -> bool {
        self.vote_margin(s) > 0.0
    }

    /// The margin that applies at `s` (its cell's, or the one margin).
    pub fn margin_at(&self, s: &[f32]) -> f32 {
        self.cells
            .as_ref()
            .map_or(self.margin, |c| c.margins[c.index(s, &self.inputs)])
    }

    /// The score eroded by the margin: the smallest [`Ensemble::score_at`] over the stencil around `s`.
    pub fn score(&self, s: &[f32]) -> f32 {
        eroded(s, &self.inputs, self.margin_at(s), |p| self.score_at(p))
    }

    /// The ensemble's verdict (with the margin).
    pub fn is_feasible(&self, s: &[f32]) -> bool {
        self.score(s) > 0.0
    }

    /// `true` where some members call `s` feasible and others do not (no margin).
    pub fn disagree(&self, s: &[f32]) -> bool {
        let feasible = self
            .members
            .iter()
            .filter(|m| m.zeta.logit(s) > m.threshold)
            .count();
        feasible > 0 && feasible < self.members.len()
    }
}

/// The smallest `score` over the stencil around `s`: every combination of offsets `−r, 0, +r` along
/// the `axes` (3^n points) for up to three axes, the `2n + 1` axis points beyond.
pub fn eroded(s: &[f32], axes: &[usize], r: f32, score: impl Fn(&[f32]) -> f32) -> f32 {
    if r <= 0.0 || axes.is_empty() {
        return score(s);
    }
    let mut p = s.to_vec();
    let mut worst = f32::INFINITY;
    if axes.len() <= 3 {
        let n = axes.len() as u32;
        for code in 0..3usize.pow(n) {
            let mut c = code;
            for &a in axes {
                p[a] = s[a] + r * ((c % 3) as f32 - 1.0);
                c /= 3;
            }
            worst = worst.min(score(&p));
        }
    } else {
        worst = score(s);
        for &a in axes {
            for sign in [-1.0f32, 1.0] {
                p[a] = s[a] + sign * r;
                worst = worst.min(score(&p));
                p[a] = s[a];
            }
        }
    }
    worst
}
