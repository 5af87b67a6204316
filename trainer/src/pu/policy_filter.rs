//! The policy filter: only trajectories that beat the demonstration from the same start pass,
//! `r(τ) ≥ (1 + α)·r_demo`.
//!
//! Sampled trajectories that earn no more than the expert are likely to be poorly learned rather than
//! constraint-violating; training ζθ on them would carve out spurious infeasible regions. Note that with
//! negative returns (Point-Obstacle) a positive α makes the bar lower, exactly as the formula says.

/// `true` when a trajectory with return `ret` passes against a demonstration with return `demo_ret`.
pub fn passes(ret: f32, demo_ret: f32, alpha: f32) -> bool {
    ret >= (1.0 + alpha) * demo_ret
}

/// Indices of the trajectories that pass. `returns[i]` was sampled from sampling start `demo_of[i]`,
/// whose reference return is `demo_returns[demo_of[i]]`: a demonstration's start and its return, or
/// (`starts_per_demo > 1`) a state along a demonstration and the return of the rest of it.
pub fn passing(returns: &[f32], demo_of: &[usize], demo_returns: &[f32], alpha: f32) -> Vec<usize> {
    returns
        .iter()
        .zip(demo_of)
        .enumerate()
        .filter(|&(_, (&r, &k))| passes(r, demo_returns[k], alpha))
        .map(|(i, _)| i)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positive_and_negative_returns() {
        assert!(passes(12.6, 12.0, 0.05));
        assert!(!passes(12.5, 12.0, 0.05));
        // Negative returns: α = 0 means "at least as good as the expert".
        assert!(passes(-3.0, -3.0, 0.0) && !passes(-3.1, -3.0, 0.0));
        assert_eq!(
            passing(&[13.0, 11.0, 20.0], &[0, 0, 1], &[12.0, 19.0], 0.05),
            vec![0, 2]
        );
    }
}
