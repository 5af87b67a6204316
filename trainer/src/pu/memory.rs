//! Constraint memory replay: each iteration keeps the lowest-ζ `1/N_m` of that iteration's infeasible
//! states, and every later constraint update trains on them as negatives, so that infeasible regions the
//! policy no longer visits are not forgotten.

use serde::{Deserialize, Serialize};

use super::threshold::is_infeasible;

/// The memory buffer of representative infeasible states.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Memory {
    /// Stored states (full environment states, oldest first).
    states: Vec<Vec<f32>>,
    /// Iteration at which each state was stored.
    iteration: Vec<usize>,
}

impl Memory {
    /// An empty memory.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of stored states.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// `true` when nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// The stored states, oldest first.
    pub fn states(&self) -> &[Vec<f32>] {
        &self.states
    }

    /// The iteration at which each stored state was added.
    pub fn iterations(&self) -> &[usize] {
        &self.iteration
    }

    /// Adds the representatives of one iteration: among `states` whose `zetas` are infeasible (`ζ ≤ d`),
    /// the `⌈n / N_m⌉` with the lowest ζ (ties broken by order, so the result is deterministic).
    /// Returns how many were added. `n_m` below 1 is treated as 1 (keep all infeasible states).
    pub fn add_iteration(
        &mut self,
        iteration: usize,
        states: &[Vec<f32>],
        zetas: &[f32],
        d: f32,
        n_m: f32,
    ) -> usize {
        let chosen = select_representatives(zetas, d, n_m);
        for &i in &chosen {
            self.states.push(states[i].clone());
            self.iteration.push(iteration);
        }
        chosen.len()
    }
}

/// Indices of the lowest-ζ `⌈n / N_m⌉` of the `n` infeasible entries of `zetas`, lowest first.
pub fn select_representatives(zetas: &[f32], d: f32, n_m: f32) -> Vec<usize> {
    let mut infeasible: Vec<usize> = (0..zetas.len())
        .filter(|&i| is_infeasible(zetas[i], d))
        .collect();
    // NaN sorts as most infeasible: ζ is replaced by −∞ for ordering.
    let key = |i: usize| {
        if zetas[i].is_nan() {
            f32::NEG_INFINITY
        } else {
            zetas[i]
        }
    };
    infeasible.sort_by(|&a, &b| key(a).total_cmp(&key(b)).then(a.cmp(&b)));
    let keep = (infeasible.len() as f32 / n_m.max(1.0)).ceil() as usize;
    infeasible.truncate(keep);
    infeasible
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_lowest_fraction_of_infeasible_states() {
        let zetas = [0.9, 0.1, 0.15, 0.05, 0.3, 0.19, 0.0];
        // Infeasible at d = 0.2: indices 1, 2, 3, 5, 6 (5 states); N_m = 2 keeps ⌈5/2⌉ = 3 lowest.
        assert_eq!(select_representatives(&zetas, 0.2, 2.0), vec![6, 3, 1]);
        assert_eq!(select_representatives(&zetas, 0.2, 1.0).len(), 5);
        assert!(select_representatives(&[0.5, 0.6], 0.2, 2.0).is_empty());
    }

    #[test]
    fn memory_accumulates_across_iterations() {
        let mut m = Memory::new();
        let s: Vec<Vec<f32>> = (0..4).map(|i| vec![i as f32, 0.0]).collect();
        assert_eq!(m.add_iteration(0, &s, &[0.0, 0.1, 0.9, 0.9], 0.2, 2.0), 1);
        assert_eq!(m.add_iteration(1, &s, &[0.9, 0.9, 0.1, 0.05], 0.2, 2.0), 1);
        assert_eq!(m.states(), &[vec![0.0, 0.0], vec![3.0, 0.0]]);
        assert_eq!(m.iterations(), &[0, 1]);
    }
}
