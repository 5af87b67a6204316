//! Statistics over seeds: mean, sample standard deviation and the 95 % Student-t confidence interval.

/// Mean and sample standard deviation (`n − 1` in the denominator; 0 for one value).
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() == 1 {
        return (m, 0.0);
    }
    (
        m,
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt(),
    )
}

/// Mean and the half-width of its two-sided 95 % Student-t confidence interval over the values
/// (`t₀.₉₇₅(n − 1) · s / √n`, sample standard deviation; NaN half-width for fewer than two values).
pub fn mean_ci95(v: &[f64]) -> (f64, f64) {
    let (m, s) = mean_std(v);
    if v.len() < 2 {
        return (m, f64::NAN);
    }
    (m, t975(v.len() - 1) * s / (v.len() as f64).sqrt())
}

/// The 97.5th percentile of Student's t with `df` degrees of freedom.
fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    if df == 0 {
        f64::NAN
    } else {
        T.get(df - 1).copied().unwrap_or(1.960)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_std_and_ci() {
        assert_eq!(mean_std(&[1.0, 3.0]), (2.0, 2f64.sqrt()));
        let (m, h) = mean_ci95(&[1.0, 3.0]);
        assert!(
            (m - 2.0).abs() < 1e-12 && (h - 12.706).abs() < 1e-9,
            "t(1) · √2 / √2"
        );
        assert!(mean_ci95(&[1.0]).1.is_nan());
    }
}
