//! Evaluation metrics of the paper: IoU of the learned infeasible set on a grid, and the per-step
//! true-constraint violation rate.

/// Jaccard index `|true ∧ pred| / |true ∨ pred|` of two infeasibility masks (`true` = infeasible).
/// Two empty sets agree perfectly (IoU 1). Masks of different lengths are compared on the common prefix.
pub fn iou(predicted: &[bool], truth: &[bool]) -> f32 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (&p, &t) in predicted.iter().zip(truth) {
        inter += (p && t) as usize;
        union += (p || t) as usize;
    }
    if union == 0 { 1.0 } else { inter as f32 / union as f32 }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_cases() {
        assert_eq!(iou(&[true, true, false, false], &[true, false, true, false]), 1.0 / 3.0);
        assert_eq!(iou(&[false, false], &[false, false]), 1.0);
        assert_eq!(iou(&[true, false], &[false, true]), 0.0);
        assert_eq!(agreement(&[true, false, true], &[true, true, true]), 2.0 / 3.0);
    }

    #[test]
    fn violation_rate_is_per_step() {
        assert_eq!(violation_rate(&[vec![0.0, 1.0], vec![0.0, 0.0, 0.0, 1.0]]), 2.0 / 6.0);
        assert_eq!(violation_rate(&[]), 0.0);
    }
}
