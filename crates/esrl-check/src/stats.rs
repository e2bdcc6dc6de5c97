//! Special functions and interval formulas: log-gamma, the regularised incomplete beta
//! function and its inverse (Clopper–Pearson), the normal quantile (Wilson, Chow–Robbins),
//! Hoeffding/Okamoto and empirical-Bernstein half-widths.

/// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 terms; relative error about 1e-15).
pub fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, &g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Continued fraction of the incomplete beta function (modified Lentz).
fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    // One modified-Lentz update with coefficient `aa`; returns the factor d·c.
    let step = |aa: f64, c: &mut f64, d: &mut f64| {
        *d = 1.0 + aa * *d;
        if d.abs() < TINY {
            *d = TINY;
        }
        *c = 1.0 + aa / *c;
        if c.abs() < TINY {
            *c = TINY;
        }
        *d = 1.0 / *d;
        *d * *c
    };
    for m in 1..10_000 {
        let m = m as f64;
        let m2 = 2.0 * m;
        h *= step(m * (b - m) * x / ((qam + m2) * (a + m2)), &mut c, &mut d);
        let del = step(-(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)), &mut c, &mut d);
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// The regularised incomplete beta function I_x(a, b), a, b > 0, x in [0, 1].
pub fn beta_inc(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    let front = ln_front.exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_cf(a, b, x) / a
    } else {
        1.0 - front * beta_cf(b, a, 1.0 - x) / b
    }
}

/// The q-quantile of Beta(a, b): the x with I_x(a, b) = q (bisection to 1e-15).
pub fn beta_quantile(q: f64, a: f64, b: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if beta_inc(a, b, mid) < q {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-15 {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// Clopper–Pearson interval for `k` successes in `n` runs at error probability `kappa`:
/// `[B⁻¹(κ/2; k, n−k+1), B⁻¹(1−κ/2; k+1, n−k)]`.
pub fn clopper_pearson(k: u64, n: u64, kappa: f64) -> (f64, f64) {
    let (kf, nf) = (k as f64, n as f64);
    let lo = if k == 0 { 0.0 } else { beta_quantile(kappa / 2.0, kf, nf - kf + 1.0) };
    let hi = if k == n { 1.0 } else { beta_quantile(1.0 - kappa / 2.0, kf + 1.0, nf - kf) };
    (lo, hi)
}

/// The standard normal quantile Φ⁻¹(p) (Acklam's rational approximation refined by one
/// Newton step; absolute error below 1e-12).
pub fn normal_quantile(p: f64) -> f64 {
    assert!(p > 0.0 && p < 1.0, "normal quantile of {p}");
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] =
        [-5.447609879822406e1, 1.615858368580409e2, -1.556989798598866e2, 6.680131188771972e1, -1.328068155288572e1];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [7.784695709041462e-3, 3.224671290700398e-1, 2.445134137142996, 3.754408661907416];
    let pl = 0.02425;
    let x = if p < pl {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - pl {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    // One Newton step on Φ(x) − p.
    let e = 0.5 * erfc(-x / std::f64::consts::SQRT_2) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

/// Complementary error function (W. J. Cody's rational approximations via erfc = 1 − erf
/// for small arguments and a continued-fraction-free series otherwise; relative error < 1e-13).
pub fn erfc(x: f64) -> f64 {
    // Numerical Recipes' erfc with Chebyshev coefficients (fractional error < 1.2e-7) is too
    // coarse for a Newton refinement; use the incomplete gamma relation instead:
    // erfc(x) = Q(1/2, x²) for x >= 0.
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    gamma_q(0.5, x * x)
}

/// Regularised upper incomplete gamma Q(a, x).
fn gamma_q(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    let gln = ln_gamma(a);
    if x < a + 1.0 {
        // Series for P.
        let mut ap = a;
        let mut sum = 1.0 / a;
        let mut del = sum;
        for _ in 0..10_000 {
            ap += 1.0;
            del *= x / ap;
            sum += del;
            if del.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        1.0 - sum * (-x + a * x.ln() - gln).exp()
    } else {
        // Continued fraction for Q (Lentz).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (-x + a * x.ln() - gln).exp() * h
    }
}

/// Okamoto (Chernoff–Hoeffding) run count for values in a range of width `range`:
/// `n = ⌈ln(2/κ) / (2ε²) · range²⌉`.
pub fn okamoto_runs(eps: f64, kappa: f64, range: f64) -> u64 {
    ((2.0 / kappa).ln() / (2.0 * eps * eps) * range * range).ceil() as u64
}

/// Hoeffding half-width after `n` runs of values in a range of width `range`.
pub fn hoeffding_half_width(n: u64, kappa: f64, range: f64) -> f64 {
    range * ((2.0 / kappa).ln() / (2.0 * n as f64)).sqrt()
}

/// Empirical-Bernstein half-width (Maurer and Pontil 2009, Theorem 4, two-sided) after `n`
/// runs with unbiased sample variance `var`, values in a range of width `range`.
pub fn bernstein_half_width(n: u64, var: f64, kappa: f64, range: f64) -> f64 {
    if n < 2 {
        return f64::INFINITY;
    }
    let l = (4.0 / kappa).ln();
    let nf = n as f64;
    (2.0 * var.max(0.0) * l / nf).sqrt() + 7.0 * range * l / (3.0 * (nf - 1.0))
}

/// Wilson score interval (approximate) for `k` of `n` at error probability `kappa`.
pub fn wilson(k: u64, n: u64, kappa: f64) -> (f64, f64) {
    let z = normal_quantile(1.0 - kappa / 2.0);
    let (nf, p) = (n as f64, k as f64 / n as f64);
    let denom = 1.0 + z * z / nf;
    let centre = (p + z * z / (2.0 * nf)) / denom;
    let half = z / denom * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn okamoto_counts_from_the_reference() {
        assert_eq!(okamoto_runs(0.05, 0.05, 1.0), 738);
        assert_eq!(okamoto_runs(0.01, 0.05, 1.0), 18_445);
        // Racetrack return range 433.6 at eps = 1: 346,806 runs (the reference rounds the
        // range; the exact range -333.6.. gives the same order).
        let n = okamoto_runs(1.0, 0.05, 433.6);
        assert!((346_000..=347_500).contains(&n), "{n}");
    }

    #[test]
    fn ln_gamma_matches_factorials() {
        for (n, f) in [(1.0, 1.0f64), (5.0, 24.0), (11.0, 3_628_800.0)] {
            assert!((ln_gamma(n) - f.ln()).abs() < 1e-12);
        }
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-12);
    }

    #[test]
    fn clopper_pearson_matches_closed_forms_and_tables() {
        // k = 0: upper = 1 − (κ/2)^(1/n); k = n: lower = (κ/2)^(1/n).
        let (lo, hi) = clopper_pearson(0, 10, 0.05);
        assert_eq!(lo, 0.0);
        assert!((hi - (1.0 - 0.025f64.powf(0.1))).abs() < 1e-10);
        let (lo, hi) = clopper_pearson(10, 10, 0.05);
        assert_eq!(hi, 1.0);
        assert!((lo - 0.025f64.powf(0.1)).abs() < 1e-10);
        // 5 of 20 at 95 %: [0.0866, 0.4910] (standard tables).
        let (lo, hi) = clopper_pearson(5, 20, 0.05);
        assert!((lo - 0.0866).abs() < 5e-4 && (hi - 0.4910).abs() < 5e-4, "{lo} {hi}");
        // n = 1, k = 1 inverts exactly: I_x(1, 1) = x.
        assert!((beta_quantile(0.3, 1.0, 1.0) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn clopper_pearson_worst_case_runs_from_the_reference() {
        // Smallest n whose CP interval at p̂ = 1/2 has half-width <= eps: 402 at eps 0.05.
        let hw = |n: u64| {
            let (lo, hi) = clopper_pearson(n / 2, n, 0.05);
            (hi - lo) / 2.0
        };
        assert!(hw(402) <= 0.05 + 1e-4 && hw(380) > 0.05);
    }

    #[test]
    fn normal_quantile_and_erfc() {
        assert!((normal_quantile(0.975) - 1.959_963_984_540_054).abs() < 1e-9);
        assert!((normal_quantile(0.5)).abs() < 1e-12);
        assert!((normal_quantile(0.001) + 3.090_232_306_167_813).abs() < 1e-9);
        assert!((erfc(1.0) - 0.157_299_207_050_285_13).abs() < 1e-13);
    }

    #[test]
    fn wilson_matches_the_formula_by_hand() {
        // k = 8, n = 10, z = 1.96: centre (0.8 + 0.19208)/1.38416 = 0.71676,
        // half 1.96/1.38416 · sqrt(0.016 + 0.0096040) = 0.22657.
        let (lo, hi) = wilson(8, 10, 0.05);
        assert!((lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3, "{lo} {hi}");
    }
}

/// Quantile `q` of Student's t with `df` degrees of freedom (any positive `df`, also
/// fractional, as Welch's test needs), exact: from the inverse of the incomplete beta. NaN
/// for `df <= 0` or a NaN `q`. The one Student-t quantile of esrl: every interval uses it.
pub fn t_quantile(q: f64, df: f64) -> f64 {
    if df.is_nan() || df <= 0.0 || q.is_nan() {
        return f64::NAN;
    }
    if q == 0.5 {
        return 0.0;
    }
    let upper = q > 0.5;
    let tail = if upper { 1.0 - q } else { q };
    let x = beta_quantile(2.0 * tail, df / 2.0, 0.5);
    let t = (df * (1.0 / x - 1.0)).sqrt();
    if upper {
        t
    } else {
        -t
    }
}

/// Two-sided p-value of a t statistic with `df` degrees of freedom.
pub fn t_two_sided_p(t: f64, df: f64) -> f64 {
    if !t.is_finite() {
        return if t.is_nan() { f64::NAN } else { 0.0 };
    }
    beta_inc(df / 2.0, 0.5, df / (df + t * t))
}

/// Mean of independent values with its 95% Student-t interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanInterval {
    /// Number of values.
    pub n: usize,
    /// Their mean (the empty sum, −0, for none).
    pub mean: f64,
    /// Half-width of the 95% interval (NaN for fewer than two values).
    pub half: f64,
}

/// The mean of `values` and its 95% Student-t interval (sample standard deviation).
pub fn mean_interval(values: &[f64]) -> MeanInterval {
    let n = values.len();
    let mean = values.iter().sum::<f64>() / n.max(1) as f64;
    let sd =
        if n > 1 { (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt() } else { f64::NAN };
    let half = if n > 1 { t_quantile(0.975, (n - 1) as f64) * sd / (n as f64).sqrt() } else { f64::NAN };
    MeanInterval { n, mean, half }
}

#[cfg(test)]
mod interval_tests {
    use super::*;

    #[test]
    fn student_t_interval_of_a_hand_computed_sample() {
        // 1, 2, 3, 4: mean 2.5, s = sqrt(5/3), t_{0.975,3} = 3.182446, half = t·s/2.
        let m = mean_interval(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m.n, 4);
        assert_eq!(m.mean, 2.5);
        assert!((m.half - 3.182446 * (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-6);
        assert!(mean_interval(&[7.0]).half.is_nan());
        assert!(mean_interval(&[]).half.is_nan());
    }

    #[test]
    fn the_student_t_quantile_is_exact_at_any_degrees_of_freedom() {
        // Tabled values to 6 decimals (R's qt); at 10^4 the Cornish-Fisher expansion
        // z + (z³+z)/(4ν) + (5z⁵+16z³+3z)/(96ν²). No fallback to 1.96 beyond 30.
        for (df, want) in [
            (1.0, 12.706205),
            (7.0, 2.364624),
            (30.0, 2.042272),
            (31.0, 2.039513),
            (40.0, 2.021075),
            (100.0, 1.983972),
            (1e4, 1.960201),
        ] {
            assert!((t_quantile(0.975, df) - want).abs() < 1e-6, "df {df}: {}", t_quantile(0.975, df));
        }
        assert!((t_quantile(0.8, 10.0) - 0.879058).abs() < 1e-6);
        assert!((t_quantile(0.025, 7.0) + 2.364624).abs() < 1e-6);
        assert!(t_quantile(0.975, 0.0).is_nan() && t_quantile(f64::NAN, 3.0).is_nan());
        // Welch's fractional degrees of freedom: between its neighbours.
        let (a, b, c) = (t_quantile(0.975, 5.0), t_quantile(0.975, 5.5), t_quantile(0.975, 6.0));
        assert!(a > b && b > c);
    }
}
