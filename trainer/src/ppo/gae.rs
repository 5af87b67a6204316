//! Generalised advantage estimation, a pure function.

/// GAE(γ, λ) over one environment's sequence of steps.
///
/// - `rewards[t]`, `values[t]`: the reward of step `t` and the value estimate of the state before it;
/// - `dones[t]`: step `t` ended its episode (nothing is bootstrapped across it; fold a truncated
///   episode's bootstrap value into its last reward before calling);
/// - `last_value`: the value of the state after the last step (used unless the last step is done).
///
/// Returns `(advantages, returns)` with `returns[t] = advantages[t] + values[t]`:
///
/// ```text
/// δ_t = r_t + γ·(1 − done_t)·V_{t+1} − V_t
/// A_t = δ_t + γλ·(1 − done_t)·A_{t+1}
/// ```
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_value: f32,
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    assert!(
        values.len() == n && dones.len() == n,
        "rewards, values and dones have one entry per step"
    );
    let mut advantages = vec![0.0; n];
    let mut last_gae = 0.0;
    for t in (0..n).rev() {
        let next_value = if t + 1 == n {
            last_value
        } else {
            values[t + 1]
        };
        let not_done = if dones[t] { 0.0 } else { 1.0 };
        let delta = rewards[t] + gamma * next_value * not_done - values[t];
        last_gae = delta + gamma * lambda * not_done * last_gae;
        advantages[t] = last_gae;
    }
    let returns = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, returns)
}

#[cfg(test)]
mod tests {
    use super::gae;

    #[test]
    fn hand_computed_case() {
        // γ = 0.5, λ = 0.5, an episode boundary after step 1.
        let (adv, ret) = gae(
            &[1.0, 2.0, 3.0],
            &[0.5, 1.0, 2.0],
            &[false, true, false],
            4.0,
            0.5,
            0.5,
        );
        // t=2: δ = 3 + 0.5·4 − 2 = 3;            A = 3
        // t=1: δ = 2 − 1 = 1 (done);             A = 1
        // t=0: δ = 1 + 0.5·1 − 0.5 = 1;          A = 1 + 0.25·1 = 1.25
        assert_eq!(adv, vec![1.25, 1.0, 3.0]);
        assert_eq!(ret, vec![1.75, 2.0, 5.0]);
    }

    #[test]
    fn lambda_one_gives_discounted_returns() {
        let (_, ret) = gae(
            &[1.0, 1.0, 1.0],
            &[0.3, -2.0, 7.0],
            &[false, false, false],
            10.0,
            0.9,
            1.0,
        );
        let expect = [
            1.0 + 0.9 + 0.81 + 0.729 * 10.0,
            1.0 + 0.9 + 0.81 * 10.0,
            1.0 + 0.9 * 10.0,
        ];
        for (r, e) in ret.iter().zip(expect) {
            assert!((r - e).abs() < 1e-5, "{r} vs {e}");
        }
    }

    #[test]
    fn lambda_zero_is_one_step_td() {
        let (adv, _) = gae(&[1.0, 2.0], &[0.5, 0.25], &[false, false], 2.0, 0.5, 0.0);
        assert_eq!(adv, vec![1.0 + 0.5 * 0.25 - 0.5, 2.0 + 0.5 * 2.0 - 0.25]);
    }
}
