//! Statistics that can separate variants: a variant against its baseline, paired by seed.
//!
//! Runs of one seed start from the same network initialisation and draw the same start
//! regions; a variant with stages and its own base algorithm run the same first P episodes
//! bit for bit. The per-seed difference removes what the runs of a seed have in common (for
//! comparisons across algorithms, such as against DQNPR, little: Welch's test on the same
//! values shows how much). For a measure of both runs of each seed this module gives the
//! mean difference with a 95 % Student-t interval and a percentile bootstrap interval, the
//! two-sided paired t-test, the two-sided Wilcoxon signed-rank p-value (exact for small
//! samples), Welch's test, Holm's correction over a family of comparisons, and the number of
//! seeds a paired t-test would need to detect a difference of the observed size with 80 %
//! power, with its range over the interval of the mean. Variances are compared by the log
//! of their ratio, which is symmetric and additive.

pub use esrl_check::stats::{t_quantile, t_two_sided_p};
use esrl_env::{Purpose, Rng};

/// Resamples of the bootstrap.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;
/// Largest sample for which the signed-rank p-value is computed exactly.
pub const WILCOXON_EXACT_MAX: usize = 50;

/// One paired comparison.
#[derive(Clone, Debug, PartialEq)]
pub struct Paired {
    /// Pairs (seeds).
    pub n: usize,
    /// Mean of the differences (variant − baseline).
    pub mean: f64,
    /// Standard deviation of the differences.
    pub sd: f64,
    /// 95 % Student-t interval of the mean difference.
    pub t_interval: (f64, f64),
    /// 95 % percentile bootstrap interval of the mean difference.
    pub bootstrap: (f64, f64),
    /// Two-sided paired t-test p-value.
    pub t_p: f64,
    /// Two-sided Wilcoxon signed-rank p-value.
    pub wilcoxon_p: f64,
    /// Seeds a paired t-test (two-sided, at the level given to [`paired`]) needs for 80 %
    /// power at the observed mean and standard deviation; None when the mean difference is
    /// zero or undefined. It rests on the observed effect, an estimate from `n` seeds.
    pub seeds_for_power: Option<usize>,
    /// The same at the ends of the t interval of the mean difference (the standard deviation
    /// held): (at the end farther from 0, at the end nearer 0); the second is None (∞) when
    /// the interval contains 0.
    pub seeds_for_power_range: (Option<usize>, Option<usize>),
    /// Welch's two-sided p-value on the same values taken as two independent samples: a
    /// sensitivity check on the pairing, never the verdict.
    pub welch_p: f64,
}

impl Paired {
    /// Whether the t-test has an answer: every difference finite and, unless all are zero,
    /// some spread between seeds. NaN p-values mark the others.
    pub fn defined(&self) -> bool {
        !self.t_p.is_nan()
    }
}

/// Mean and sample standard deviation.
fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd =
        if v.len() > 1 { (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() } else { f64::NAN };
    (mean, sd)
}

/// 95 % Student-t interval of the mean of `v` ([`esrl_check::stats::mean_interval`], the one
/// Student-t interval of esrl).
pub fn t_interval(v: &[f64]) -> (f64, f64) {
    let m = esrl_check::stats::mean_interval(v);
    (m.mean - m.half, m.mean + m.half)
}

/// 95 % percentile bootstrap interval of the mean of `v` (`resamples` resamples from the
/// random stream `seed`, so it is reproducible).
pub fn bootstrap_interval(v: &[f64], resamples: usize, seed: u64) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mut rng = Rng::stream(seed, Purpose::Other, 0xB007, v.len() as u64);
    let n = v.len();
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| (0..n).map(|_| v[((rng.uniform() * n as f64) as usize).min(n - 1)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| means[((q * resamples as f64) as usize).min(resamples - 1)];
    (at(0.025), at(0.975))
}

/// Two-sided Wilcoxon signed-rank p-value of the differences `d` (zeros dropped, ties given
/// their average rank): exact by counting sign assignments for up to
/// [`WILCOXON_EXACT_MAX`] non-zero differences, else the normal approximation with the tie
/// correction. 1 when every difference is zero.
pub fn wilcoxon_signed_rank(d: &[f64]) -> f64 {
    let mut nz: Vec<f64> = d.iter().copied().filter(|x| *x != 0.0 && !x.is_nan()).collect();
    let n = nz.len();
    if n == 0 {
        return 1.0;
    }
    nz.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
    // Doubled ranks (integers even with half ranks from ties).
    let mut rank2 = vec![0usize; n];
    let mut i = 0;
    let mut ties = Vec::new();
    while i < n {
        let mut j = i;
        while j + 1 < n && nz[j + 1].abs() == nz[i].abs() {
            j += 1;
        }
        for r in rank2.iter_mut().take(j + 1).skip(i) {
            *r = i + j + 2; // 2 × the average of ranks i+1..=j+1
        }
        ties.push(j - i + 1);
        i = j + 1;
    }
    let w_plus2: usize = nz.iter().zip(&rank2).filter(|(x, _)| **x > 0.0).map(|(_, r)| r).sum();
    let total2: usize = rank2.iter().sum();
    if n <= WILCOXON_EXACT_MAX {
        // counts[s] = sign assignments whose doubled positive rank sum is s.
        let mut counts = vec![0f64; total2 + 1];
        counts[0] = 1.0;
        let mut reach = 0;
        for &r in &rank2 {
            for s in (0..=reach).rev() {
                if counts[s] != 0.0 {
                    counts[s + r] += counts[s];
                }
            }
            reach += r;
        }
        let all = 2f64.powi(n as i32);
        let low = w_plus2.min(total2 - w_plus2);
        let tail: f64 = counts[..=low].iter().sum::<f64>() / all;
        return (2.0 * tail).min(1.0);
    }
    let nf = n as f64;
    let mean = nf * (nf + 1.0) / 4.0;
    let tie: f64 = ties.iter().map(|&t| (t * t * t - t) as f64).sum::<f64>() / 48.0;
    let var = nf * (nf + 1.0) * (2.0 * nf + 1.0) / 24.0 - tie;
    let w = w_plus2 as f64 / 2.0;
    // Continuity correction towards the mean.
    let z = ((w - mean).abs() - 0.5).max(0.0) / var.sqrt();
    (2.0 * (1.0 - phi(z))).min(1.0)
}

/// Standard normal distribution function.
fn phi(z: f64) -> f64 {
    0.5 * esrl_check::stats::erfc(-z / std::f64::consts::SQRT_2)
}

/// Holm's step-down adjusted p-values (same order as `p`): controls the family-wise error
/// rate of the whole family.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut adjusted = vec![0.0; m];
    let mut running = 0.0f64;
    for (k, &i) in order.iter().enumerate() {
        running = running.max(((m - k) as f64 * p[i]).min(1.0));
        adjusted[i] = running;
    }
    adjusted
}

/// Seeds a two-sided paired t-test at level `alpha` needs for 80 % power against a mean
/// difference `mean` with standard deviation `sd`: the smallest n with
/// n ≥ ((t_{1−α/2,n−1} + t_{0.8,n−1}) · sd / |mean|)².
pub fn seeds_for_power(mean: f64, sd: f64, alpha: f64) -> Option<usize> {
    if !(mean.is_finite() && sd.is_finite()) || mean == 0.0 {
        return None;
    }
    let ratio = (sd / mean).powi(2);
    let need = |n: usize| {
        let df = (n - 1) as f64;
        (t_quantile(1.0 - alpha / 2.0, df) + t_quantile(0.8, df)).powi(2) * ratio
    };
    // n ≥ need(n) holds from some n on (need falls as n grows): the first such n by
    // bisection, as a scan from 2 would find it.
    let ok = |n: usize| n as f64 >= need(n);
    let (mut lo, mut hi) = (2usize, MAX_POWER_SEEDS);
    if !ok(hi) {
        return None;
    }
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if ok(mid) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    Some(lo)
}

/// The most seeds [`seeds_for_power`] looks for (beyond: None).
pub const MAX_POWER_SEEDS: usize = 1_000_000;

/// The paired comparison of `variant` against `baseline` (same length, one value per seed,
/// in the same seed order); `seed` names the bootstrap's random stream, `power_alpha` the
/// level of the power calculation.
///
/// Undefined cases get NaN statistics rather than a verdict: a non-finite difference (the
/// log of a zero variance, a share of nothing), fewer than two pairs, or identical non-zero
/// differences (no spread between seeds: the t statistic is infinite, and one value carries
/// no evidence about the spread it divides by). All-zero differences have p = 1.
pub fn paired(variant: &[f64], baseline: &[f64], seed: u64, power_alpha: f64) -> Paired {
    assert_eq!(variant.len(), baseline.len(), "paired values per seed");
    let d: Vec<f64> = variant.iter().zip(baseline).map(|(a, b)| a - b).collect();
    let n = d.len();
    let nan2 = (f64::NAN, f64::NAN);
    if n < 2 || d.iter().any(|x| !x.is_finite()) {
        return Paired {
            n,
            mean: f64::NAN,
            sd: f64::NAN,
            t_interval: nan2,
            bootstrap: nan2,
            t_p: f64::NAN,
            wilcoxon_p: f64::NAN,
            seeds_for_power: None,
            seeds_for_power_range: (None, None),
            welch_p: f64::NAN,
        };
    }
    let (mean, sd) = mean_sd(&d);
    let t_p = if sd > 0.0 {
        t_two_sided_p(mean / (sd / (n as f64).sqrt()), (n - 1) as f64)
    } else if mean == 0.0 {
        1.0
    } else {
        f64::NAN
    };
    Paired {
        n,
        mean,
        sd,
        t_interval: t_interval(&d),
        bootstrap: bootstrap_interval(&d, BOOTSTRAP_RESAMPLES, seed),
        t_p,
        wilcoxon_p: wilcoxon_signed_rank(&d),
        seeds_for_power: seeds_for_power(mean, sd, power_alpha),
        seeds_for_power_range: seeds_for_power_range(t_interval(&d), sd, power_alpha),
        welch_p: welch(variant, baseline).p,
    }
}

/// [`seeds_for_power`] over the interval `(lo, hi)` of the mean difference, the standard
/// deviation held at `sd`: at the end farther from 0 (fewest seeds) and at the end nearer 0
/// (None, unbounded, when the interval contains 0).
pub fn seeds_for_power_range(interval: (f64, f64), sd: f64, alpha: f64) -> (Option<usize>, Option<usize>) {
    let (lo, hi) = interval;
    if !(lo.is_finite() && hi.is_finite()) {
        return (None, None);
    }
    let far = seeds_for_power(lo.abs().max(hi.abs()), sd, alpha);
    let near = if lo <= 0.0 && hi >= 0.0 { None } else { seeds_for_power(lo.abs().min(hi.abs()), sd, alpha) };
    (far, near)
}

/// Welch's unequal-variance t-test of two independent samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Welch {
    /// t = (mean a − mean b) / √(s_a²/n_a + s_b²/n_b).
    pub t: f64,
    /// The Welch–Satterthwaite degrees of freedom (fractional).
    pub df: f64,
    /// Two-sided p-value.
    pub p: f64,
    /// 95 % interval of the difference of the means.
    pub interval: (f64, f64),
}

/// Welch's test of `a` against `b` (NaN for fewer than two values in either, or a value
/// that is not finite; with no spread at all, p = 1 for equal means, else NaN).
pub fn welch(a: &[f64], b: &[f64]) -> Welch {
    let nan = Welch { t: f64::NAN, df: f64::NAN, p: f64::NAN, interval: (f64::NAN, f64::NAN) };
    if a.len() < 2 || b.len() < 2 || a.iter().chain(b).any(|x| !x.is_finite()) {
        return nan;
    }
    let ((ma, sa), (mb, sb)) = (mean_sd(a), mean_sd(b));
    let (va, vb) = (sa * sa / a.len() as f64, sb * sb / b.len() as f64);
    let se = (va + vb).sqrt();
    if se == 0.0 {
        return if ma == mb { Welch { t: 0.0, df: f64::NAN, p: 1.0, interval: (0.0, 0.0) } } else { nan };
    }
    let t = (ma - mb) / se;
    let df = (va + vb).powi(2) / (va * va / (a.len() - 1) as f64 + vb * vb / (b.len() - 1) as f64);
    let half = t_quantile(0.975, df) * se;
    Welch { t, df, p: t_two_sided_p(t, df), interval: (ma - mb - half, ma - mb + half) }
}

/// Exact two-sided binomial p-value of `k` successes in `n` trials against probability one
/// half: min(1, 2·min(P(X ≤ k), P(X ≥ k))).
pub fn binomial_two_sided(k: usize, n: usize) -> f64 {
    if k > n {
        return f64::NAN;
    }
    // C(n, i) / 2^n, built up in floating point (n is a number of seeds).
    let mut term = 0.5f64.powi(n as i32);
    let mut pmf = Vec::with_capacity(n + 1);
    for i in 0..=n {
        pmf.push(term);
        term = term * (n - i) as f64 / (i + 1) as f64;
    }
    let below: f64 = pmf[..=k].iter().sum();
    let above: f64 = pmf[k..].iter().sum();
    (2.0 * below.min(above)).min(1.0)
}

/// log(variance of the variant / variance of the baseline) per seed: below 0 where the
/// variant's per-region spread is smaller.
pub fn log_ratios(variant: &[f64], baseline: &[f64]) -> Vec<f64> {
    variant.iter().zip(baseline).map(|(a, b)| (a / b).ln()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binomial_p_values_by_hand() {
        // 8 seeds: 0 or 8 of 8: 2/256; 1 or 7: 2·9/256; 4: 1.
        assert!((binomial_two_sided(0, 8) - 2.0 / 256.0).abs() < 1e-15);
        assert!((binomial_two_sided(8, 8) - 2.0 / 256.0).abs() < 1e-15);
        assert!((binomial_two_sided(1, 8) - 18.0 / 256.0).abs() < 1e-15);
        assert!((binomial_two_sided(7, 8) - 18.0 / 256.0).abs() < 1e-15);
        assert_eq!(binomial_two_sided(4, 8), 1.0);
        assert!(binomial_two_sided(9, 8).is_nan());
    }

    #[test]
    fn welch_matches_hand_computed_and_r_values() {
        // R: t.test(c(1,2,3,4), c(2,4,6,8,10)): t = -2.2514, df = 5.5208, p = 0.06913.
        let w = welch(&[1.0, 2.0, 3.0, 4.0], &[2.0, 4.0, 6.0, 8.0, 10.0]);
        assert!((w.t + 2.251436).abs() < 1e-5 && (w.df - 5.520788).abs() < 1e-5, "{w:?}");
        assert!((w.p - 0.069134).abs() < 1e-5, "{w:?}");
        // Equal sizes: t = 1.897367, df = 5.882353, p = 0.107531, where the paired test on the
        // same values gives p = 0.013236: the pairing matters.
        let (a, b) = ([2.0, 4.0, 6.0, 8.0, 10.0], [1.0, 2.0, 3.0, 4.0, 5.0]);
        let w = welch(&a, &b);
        assert!((w.t - 1.897367).abs() < 1e-5 && (w.df - 5.882353).abs() < 1e-5 && (w.p - 0.107531).abs() < 1e-5);
        let p = paired(&a, &b, 1, 0.05);
        assert!((p.t_p - 0.013236).abs() < 1e-5 && p.welch_p == w.p);
        assert!(welch(&[1.0], &[2.0, 3.0]).p.is_nan() && welch(&[1.0, 1.0], &[1.0, 1.0]).p == 1.0);
    }

    #[test]
    fn the_power_range_spans_the_interval_of_the_mean() {
        // d = 1..5: mean 3, sd 1.581139, 95 % t interval [1.036757, 4.963243]. At α = 0.05
        // the observed effect needs 5 seeds; the interval's far end 3 and its near end 21
        // (n = 21: (t.975,20 + t.8,20)²·(sd/1.036757)² = 20.19 ≤ 21; n = 20 gives 20.30 > 20).
        let p = paired(&[1.0, 2.0, 3.0, 4.0, 5.0], &[0.0; 5], 1, 0.05);
        assert_eq!(p.seeds_for_power, Some(5));
        assert_eq!(p.seeds_for_power_range, (Some(3), Some(21)));
        // An interval that contains 0: no upper end.
        let q = paired(&[1.0, -2.0, 3.0, 0.5], &[0.0; 4], 1, 0.05);
        assert!(matches!(q.seeds_for_power_range, (Some(_), None)), "{:?}", q.seeds_for_power_range);
    }

    #[test]
    fn t_quantiles_and_p_values_match_the_table() {
        // Textbook table values.
        for (df, want) in [(1.0, 12.706), (4.0, 2.776), (9.0, 2.262), (30.0, 2.042)] {
            assert!((t_quantile(0.975, df) - want).abs() < 1e-3, "df {df}: {}", t_quantile(0.975, df));
        }
        assert!((t_quantile(0.8, 10.0) - 0.8791).abs() < 1e-3);
        assert!((t_quantile(0.025, 4.0) + 2.776).abs() < 1e-3);
        assert!((t_two_sided_p(2.776, 4.0) - 0.05).abs() < 1e-3);
        assert!((t_two_sided_p(0.0, 7.0) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_hand_computed_paired_t_interval() {
        // Differences 1..5: mean 3, s = sqrt(2.5), se = s/sqrt(5), t_{0.975,4} = 2.7764.
        let p = paired(&[2.0, 4.0, 6.0, 8.0, 10.0], &[1.0, 2.0, 3.0, 4.0, 5.0], 1, 0.05);
        assert_eq!(p.n, 5);
        assert!((p.mean - 3.0).abs() < 1e-12);
        let half = 2.776_445 * (2.5f64).sqrt() / 5f64.sqrt();
        assert!((p.t_interval.0 - (3.0 - half)).abs() < 1e-4 && (p.t_interval.1 - (3.0 + half)).abs() < 1e-4);
        // t = 3 / (sqrt(2.5)/sqrt(5)) = 4.2426, df 4: p = 0.01324 (table).
        assert!((p.t_p - 0.013_24).abs() < 1e-4, "{}", p.t_p);
        assert!(p.defined());
    }

    #[test]
    fn undefined_comparisons_get_no_p_value() {
        // ln(0) of a zero variance, a NaN share: no statistics at all.
        for bad in [f64::NEG_INFINITY, f64::NAN, f64::INFINITY] {
            let p = paired(&[1.0, bad, 2.0], &[0.0, 0.0, 0.0], 1, 0.05);
            assert!(!p.defined() && p.mean.is_nan() && p.wilcoxon_p.is_nan(), "{bad}: {p:?}");
        }
        // Identical non-zero differences: the t statistic is infinite, not evidence.
        assert!(!paired(&[3.0, 4.0], &[1.0, 2.0], 1, 0.05).defined());
        // All differences zero: no difference, p = 1.
        let p = paired(&[1.0, 2.0], &[1.0, 2.0], 1, 0.05);
        assert!(p.defined() && p.t_p == 1.0);
        assert!(!paired(&[1.0], &[0.0], 1, 0.05).defined(), "one pair");
    }

    #[test]
    fn wilcoxon_exact_p_values_by_hand() {
        // All five positive: W- = 0, one assignment of 32 in each tail: p = 2/32.
        assert!((wilcoxon_signed_rank(&[1.0, 2.0, 3.0, 4.0, 5.0]) - 0.0625).abs() < 1e-12);
        // 1, -2, 3, 4, 5: W- = 2; subsets of {1..5} with sum <= 2: {}, {1}, {2}: p = 6/32.
        assert!((wilcoxon_signed_rank(&[1.0, -2.0, 3.0, 4.0, 5.0]) - 0.1875).abs() < 1e-12);
        // Six positive: 2/64.
        assert!((wilcoxon_signed_rank(&[0.5, 1.0, 2.0, 3.0, 4.0, 5.0]) - 0.03125).abs() < 1e-12);
        // Zeros are dropped; ties get half ranks: |1, -1| ranks 1.5, 1.5: W- = 1.5 of 3;
        // assignments {}, {a}, {b}, {a,b} have sums 0, 1.5, 1.5, 3: P(W- <= 1.5) = 3/4, p = 1.
        assert_eq!(wilcoxon_signed_rank(&[0.0, 1.0, -1.0]), 1.0);
        assert_eq!(wilcoxon_signed_rank(&[0.0, 0.0]), 1.0);
        // Large samples, the normal approximation by hand: 1..60 with the multiples of 3
        // negative: W+ = 1830 − 630 = 1200, mean 915, variance 60·61·121/24 = 18452.5,
        // z = (1200 − 915 − 0.5)/135.84 = 2.0944, p = 2(1 − Φ(z)) = 0.03623.
        let d: Vec<f64> = (1..=60).map(|i| if i % 3 == 0 { -(i as f64) } else { i as f64 }).collect();
        let p = wilcoxon_signed_rank(&d);
        assert!((p - 0.036_23).abs() < 2e-4, "{p}");
        // At n = 50 the exact count and the approximation nearly agree.
        let d: Vec<f64> = (1..=50).map(|i| if i % 3 == 0 { -(i as f64) } else { i as f64 }).collect();
        let (w_plus, mean, var) = (1275.0 - 408.0, 637.5, 50.0 * 51.0 * 101.0 / 24.0);
        let approx = 2.0 * (1.0 - phi((w_plus - mean - 0.5) / f64::sqrt(var)));
        assert!((wilcoxon_signed_rank(&d) - approx).abs() < 0.003, "{} {approx}", wilcoxon_signed_rank(&d));
    }

    #[test]
    fn holm_adjusts_step_down_and_stays_monotone() {
        let a = holm(&[0.01, 0.04, 0.03]);
        // Sorted 0.01·3 = 0.03, 0.03·2 = 0.06, 0.04·1 = 0.04 -> max so far 0.06.
        assert_eq!(a, vec![0.03, 0.06, 0.06]);
        assert_eq!(holm(&[0.5, 0.9]), vec![1.0, 1.0]);
        assert!(holm(&[]).is_empty());
    }

    #[test]
    fn seeds_for_80_percent_power() {
        // G*Power, paired t-test, dz = 0.5, α = 0.05 two-sided, power 0.8: n = 34.
        assert_eq!(seeds_for_power(0.5, 1.0, 0.05), Some(34));
        // dz = 1: n = 10; dz = 0.2: n = 199.
        assert_eq!(seeds_for_power(1.0, 1.0, 0.05), Some(10));
        assert_eq!(seeds_for_power(0.2, 1.0, 0.05), Some(199));
        assert_eq!(seeds_for_power(0.0, 1.0, 0.05), None);
        // A stricter level needs more: at α = 0.01, at least the normal approximation
        // ((z_0.995 + z_0.8) / dz)² = ((2.5758 + 0.8416) / 0.5)² = 46.7, and a few more for t.
        let n = seeds_for_power(0.5, 1.0, 0.01).unwrap();
        assert!((47..=52).contains(&n), "{n}");
    }

    #[test]
    fn the_bootstrap_is_reproducible_and_brackets_the_mean() {
        let v = [0.3, -0.1, 0.4, 0.2, 0.05, 0.25, 0.1, 0.35];
        let a = bootstrap_interval(&v, 10_000, 7);
        assert_eq!(a, bootstrap_interval(&v, 10_000, 7));
        let mean = v.iter().sum::<f64>() / 8.0;
        let t = t_interval(&v);
        assert!(a.0 < mean && mean < a.1);
        // The percentile interval is a little narrower than Student's for 8 values.
        assert!(a.0 > t.0 - 0.02 && a.1 < t.1 + 0.02, "{a:?} {t:?}");
        assert_eq!(bootstrap_interval(&[2.0, 2.0, 2.0], 100, 1), (2.0, 2.0));
    }
}
