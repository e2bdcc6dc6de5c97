//! How many runs, and what they guarantee: one stopping rule per property and region.
//!
//! Sequential rules look at the data at a fixed geometric schedule of at most [`LOOKS`]
//! run counts and pay for the repeated looks by a union bound: the last look gets error
//! probability κ/2 and each earlier look κ/(2·(LOOKS−1)), so the probability that *any*
//! reported interval misses is at most κ. The last look is placed where the interval is
//! narrow enough whatever the data, so every sound rule ends with half-width ≤ ε; early
//! looks stop the rule where the outcome is nearly certain (probabilities near 0 or 1, or
//! returns of low variance).

use crate::betting::{Bets, BettingCs};
use crate::stats::{
    bernstein_half_width, clopper_pearson, hoeffding_half_width, normal_quantile, okamoto_runs, wilson,
};
use serde::{Deserialize, Serialize};

/// Number of looks of the sequential sound rules.
pub const LOOKS: u32 = 10;
/// Batch between looks of the approximate rules.
const APPROX_BATCH: u64 = 32;
/// The largest share of its capital a bet of [`Method::Betting`] risks (chosen on synthetic
/// Bernoulli streams, docs/decisions.md#betting).
const BET_SHARE: f64 = 0.8;

/// A statistical method (or `exact`, which needs no runs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Fixed n = ⌈ln(2/κ)/(2ε²)·range²⌉ (the paper's DSMC); sound.
    Okamoto,
    /// Sequential Clopper–Pearson for probabilities; sound.
    ClopperPearson,
    /// Sequential empirical Bernstein (with a Hoeffding fallback) for bounded values; sound.
    Bernstein,
    /// Wilson score (probabilities) or normal interval (returns), stopped when narrow enough;
    /// approximate.
    Wilson,
    /// Chow–Robbins sequential rule with normal intervals; asymptotically valid only.
    ChowRobbins,
    /// A confidence sequence by betting (hedged capital, bets tuned to ε), valid at every
    /// look; sound, at most Okamoto's run count.
    Betting,
    /// Exact analysis of the induced Markov chain (finite environments).
    Exact,
}

impl Method {
    /// Name as on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Okamoto => "okamoto",
            Method::ClopperPearson => "clopper-pearson",
            Method::Bernstein => "bernstein",
            Method::Wilson => "wilson",
            Method::ChowRobbins => "chow-robbins",
            Method::Betting => "betting",
            Method::Exact => "exact",
        }
    }

    /// Parses a command-line name.
    pub fn parse(s: &str) -> Option<Method> {
        [
            Method::Okamoto,
            Method::ClopperPearson,
            Method::Bernstein,
            Method::Wilson,
            Method::ChowRobbins,
            Method::Betting,
            Method::Exact,
        ]
        .into_iter()
        .find(|m| m.as_str() == s)
    }

    /// Whether the guarantee is only approximate.
    pub fn is_approximate(self) -> bool {
        matches!(self, Method::Wilson | Method::ChowRobbins)
    }
}

/// What is estimated per region.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Property {
    /// Probability of reaching a goal within T steps without a crash.
    Goal,
    /// Expected discounted return within T steps.
    Return,
}

impl Property {
    /// `goal` or `return`.
    pub fn as_str(self) -> &'static str {
        match self {
            Property::Goal => "goal",
            Property::Return => "return",
        }
    }
}

/// Running sums of one property's samples (and, for [`Method::Betting`], the samples
/// themselves, in order).
#[derive(Clone, Debug, Default)]
pub struct Acc {
    /// Samples.
    pub n: u64,
    /// Their mean.
    pub mean: f64,
    m2: f64,
    /// Number of samples equal to 1 (goal property).
    pub successes: u64,
    /// The betting sequence, over the samples scaled to [0, 1] by `range` (lower end, width).
    bets: Option<(BettingCs, f64, f64)>,
}

impl Acc {
    /// The sums `rule` looks at.
    pub fn for_rule(rule: &Rule) -> Acc {
        let bets = (rule.method == Method::Betting).then(|| {
            let range = rule.hi - rule.lo;
            let eps = (rule.eps / range).min(0.5);
            (BettingCs::with_bets(rule.kappa, Bets::Width { eps, share: BET_SHARE }), rule.lo, range)
        });
        Acc { bets, ..Acc::default() }
    }

    /// Adds a sample (Welford's update).
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
        if x == 1.0 {
            self.successes += 1;
        }
        if let Some((cs, lo, range)) = &mut self.bets {
            cs.push(((x - *lo) / *range).clamp(0.0, 1.0));
        }
    }

    /// Unbiased sample variance.
    pub fn var(&self) -> f64 {
        if self.n < 2 {
            0.0
        } else {
            self.m2 / (self.n - 1) as f64
        }
    }
}

/// One property's estimate in one region.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// Point estimate.
    #[serde(deserialize_with = "crate::f64_or_null")]
    pub value: f64,
    /// Lower end of the interval.
    #[serde(deserialize_with = "crate::f64_or_null")]
    pub lo: f64,
    /// Upper end of the interval.
    #[serde(deserialize_with = "crate::f64_or_null")]
    pub hi: f64,
    /// Runs used (0 for exact).
    pub runs: u64,
}

/// A stopping rule for one property: its look schedule and interval.
#[derive(Clone, Debug)]
pub struct Rule {
    method: Method,
    property: Property,
    eps: f64,
    kappa: f64,
    lo: f64,
    hi: f64,
    looks: Vec<u64>,
    /// Approximate rules look every `batch` runs (0: at `looks`); kept as a step, not a
    /// list, so a tiny ε costs no memory before the work bound refuses it.
    batch: u64,
    max_runs: u64,
}

/// Error probability of an early look (the last look gets κ/2).
fn early_kappa(kappa: f64) -> f64 {
    kappa / (2.0 * (LOOKS - 1) as f64)
}

fn geometric_looks(first: u64, last: u64, k: u32) -> Vec<u64> {
    let first = first.min(last).max(2);
    let ratio = (last as f64 / first as f64).powf(1.0 / (k - 1).max(1) as f64);
    let mut v: Vec<u64> = (0..k).map(|i| (first as f64 * ratio.powi(i as i32)).ceil() as u64).collect();
    *v.last_mut().expect("k >= 1") = last;
    v.dedup();
    v
}

impl Rule {
    /// The rule for `property` with values in `[lo, hi]`, half-width `eps`, error
    /// probability `kappa` (per region). `method` must not be [`Method::Exact`].
    pub fn new(method: Method, property: Property, eps: f64, kappa: f64, lo: f64, hi: f64) -> Rule {
        let range = hi - lo;
        let mut batch = 0;
        let (looks, max_runs) = match method {
            Method::Okamoto => {
                let n = okamoto_runs(eps, kappa, range);
                (vec![n], n)
            }
            Method::ClopperPearson => {
                let k = kappa / 2.0;
                // Smallest n whose worst-case (p̂ near 1/2) CP interval at κ/2 is within ε of p̂.
                let hw = |n: u64| -> f64 {
                    (n / 2..=n.div_ceil(2))
                        .map(|s| {
                            let (l, u) = clopper_pearson(s, n, k);
                            let p = s as f64 / n as f64;
                            (u - p).max(p - l)
                        })
                        .fold(0.0, f64::max)
                };
                let (mut a, mut b) = (1u64, okamoto_runs(eps, k, 1.0).max(2));
                while a < b {
                    let m = (a + b) / 2;
                    if hw(m) <= eps {
                        b = m;
                    } else {
                        a = m + 1;
                    }
                }
                // The earliest look at which an all-success sample could stop.
                let first = ((early_kappa(kappa) / 2.0).ln() / (1.0 - eps).ln()).ceil() as u64;
                (geometric_looks(first.max(8), a, LOOKS), a)
            }
            Method::Bernstein => {
                let n = okamoto_runs(eps, kappa / 2.0, range);
                let first = ((4.0 / early_kappa(kappa)).ln() * 7.0 * range / (3.0 * eps)).ceil() as u64;
                (geometric_looks(first.max(8), n, LOOKS), n)
            }
            Method::Wilson | Method::ChowRobbins => {
                batch = APPROX_BATCH;
                (Vec::new(), okamoto_runs(eps, kappa, range).saturating_mul(4))
            }
            Method::Betting => {
                // Valid at every look: every 4 runs up to 64, then 5 % more each time, up to
                // Okamoto's n.
                let n = okamoto_runs(eps, kappa, range);
                let mut looks: Vec<u64> = (1..=16).map(|i| 4 * i).take_while(|&l| l < n).collect();
                let mut l = 64u64;
                while l < n {
                    l = (l + 4).max((l as f64 * 1.05).ceil() as u64);
                    looks.push(l.min(n));
                }
                looks.push(n);
                looks.dedup();
                (looks, n)
            }
            Method::Exact => panic!("exact analysis has no stopping rule"),
        };
        Rule { method, property, eps, kappa, lo, hi, looks, batch, max_runs }
    }

    /// Most runs this rule can ask for.
    pub fn max_runs(&self) -> u64 {
        self.max_runs
    }

    /// The method.
    pub fn method(&self) -> Method {
        self.method
    }

    /// The next run count at which the rule looks, after `done` runs.
    pub fn next_look(&self, done: u64) -> u64 {
        if let Some(k) = done.checked_div(self.batch) {
            return (k + 1).saturating_mul(self.batch).min(self.max_runs);
        }
        self.looks.iter().copied().find(|&n| n > done).unwrap_or(self.max_runs)
    }

    /// Looks at the data after `acc.n` runs (a look point): the estimate if the rule stops.
    pub fn check(&self, acc: &mut Acc) -> Option<Estimate> {
        let n = acc.n;
        let last = n >= self.max_runs;
        let clamp = |v: f64| v.clamp(self.lo, self.hi);
        let mean = acc.mean;
        let range = self.hi - self.lo;
        let (lo, hi) = match (self.method, self.property) {
            (Method::Okamoto, _) => (mean - self.eps, mean + self.eps),
            (Method::ClopperPearson, _) => {
                clopper_pearson(acc.successes, n, if last { self.kappa / 2.0 } else { early_kappa(self.kappa) })
            }
            (Method::Bernstein, _) => {
                // Early looks: empirical Bernstein; the last: Hoeffding, sized to be narrow enough.
                let h = if last {
                    hoeffding_half_width(n, self.kappa / 2.0, range)
                } else {
                    bernstein_half_width(n, acc.var(), early_kappa(self.kappa), range)
                };
                (mean - h, mean + h)
            }
            (Method::Wilson, Property::Goal) => wilson(acc.successes, n, self.kappa),
            (Method::Wilson, Property::Return) | (Method::ChowRobbins, _) => {
                let z = normal_quantile(1.0 - self.kappa / 2.0);
                let h = z * (acc.var() / n as f64).sqrt();
                (mean - h, mean + h)
            }
            (Method::Betting, _) => {
                let (cs, lo, range) = acc.bets.as_mut().expect("a betting rule's sums carry its sequence");
                let (l, u) = cs.interval();
                (*lo + l * *range, *lo + u * *range)
            }
            (Method::Exact, _) => unreachable!("exact analysis has no stopping rule"),
        };
        let narrow = match self.method {
            // The interval's own half-width (the mean need not be its centre).
            Method::Betting => (hi - lo) / 2.0 <= self.eps,
            Method::ChowRobbins => {
                let z = normal_quantile(1.0 - self.kappa / 2.0);
                n >= 30 && n as f64 >= z * z / (self.eps * self.eps) * (acc.var() + 1.0 / n as f64)
            }
            Method::Okamoto => true,
            _ => (hi - mean).max(mean - lo) <= self.eps && (self.method != Method::Wilson || n >= 30),
        };
        (narrow || last).then(|| Estimate { value: mean, lo: clamp(lo), hi: clamp(hi), runs: n })
    }

    /// The guarantee in words.
    pub fn guarantee(&self, simultaneous_over: Option<usize>) -> String {
        let scope = match simultaneous_over {
            Some(k) => format!("simultaneously for all {k} regions (κ split over regions)"),
            None => "per region".into(),
        };
        let total = simultaneous_over.map(|k| self.kappa * k as f64).unwrap_or(self.kappa);
        match self.method {
            Method::Okamoto => format!("P(|estimate − true| > {}) <= {total}, {scope} (Okamoto/Hoeffding, fixed n)", self.eps),
            Method::ClopperPearson => format!(
                "true value in [lo, hi] with probability >= {}, {scope} (sequential Clopper–Pearson, {LOOKS} looks, union bound); half-width <= {}",
                1.0 - total,
                self.eps
            ),
            Method::Bernstein => format!(
                "true value in [lo, hi] with probability >= {}, {scope} (sequential empirical Bernstein, Hoeffding at the last of {LOOKS} looks, union bound); half-width <= {}",
                1.0 - total,
                self.eps
            ),
            Method::Wilson => format!("APPROXIMATE: nominal {}% interval (normal approximation), {scope}", 100.0 * (1.0 - total)),
            Method::ChowRobbins => format!("APPROXIMATE: Chow–Robbins, asymptotically {}% coverage, {scope}", 100.0 * (1.0 - total)),
            Method::Betting => format!(
                "true value in [lo, hi] with probability >= {}, {scope} (confidence sequence by betting: hedged capital, bets tuned to the width, valid at every look); half-width (hi − lo)/2 <= {} unless Okamoto's n ({}) came first",
                1.0 - total,
                self.eps,
                self.max_runs
            ),
            Method::Exact => "exact".into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Feeds `sample(i)` for the i-th run to `rule`, look by look, until it stops.
    fn run_rule(rule: &Rule, sample: impl Fn(u64) -> f64) -> Estimate {
        let mut acc = Acc::for_rule(rule);
        loop {
            let look = rule.next_look(acc.n);
            while acc.n < look {
                acc.push(sample(acc.n));
            }
            if let Some(e) = rule.check(&mut acc) {
                return e;
            }
        }
    }

    #[test]
    fn okamoto_rule_uses_exactly_the_paper_run_count() {
        let r = Rule::new(Method::Okamoto, Property::Goal, 0.05, 0.05, 0.0, 1.0);
        assert_eq!(r.max_runs(), 738);
        assert_eq!(r.next_look(0), 738);
    }

    #[test]
    fn sequential_cp_stops_early_at_extreme_probabilities() {
        let r = Rule::new(Method::ClopperPearson, Property::Goal, 0.05, 0.05, 0.0, 1.0);
        let e = run_rule(&r, |_| 1.0);
        // All successes: p̂ − lo = 1 − (κ/36)^(1/n) <= 0.05 at an early look needs n >= 129.
        assert!(e.runs >= 129 && e.runs < 300, "{e:?}");
        // The worst case ends below Okamoto's fixed n.
        assert!(r.max_runs() < 738, "{}", r.max_runs());
        assert_eq!(e.hi, 1.0);
        assert!(1.0 - e.lo <= 0.05);
        // Worst case (p = 1/2) still ends with a narrow interval at the cap.
        let e = run_rule(&r, |i| (i % 2) as f64);
        assert!((e.hi - e.value).max(e.value - e.lo) <= 0.05 + 1e-9, "{e:?}");
        assert!(e.runs <= r.max_runs());
    }

    #[test]
    fn bernstein_stops_far_earlier_than_okamoto_for_low_variance_returns() {
        let (lo, hi) = (-333.6, 100.0);
        let okamoto = Rule::new(Method::Okamoto, Property::Return, 1.0, 0.05, lo, hi).max_runs();
        let r = Rule::new(Method::Bernstein, Property::Return, 1.0, 0.05, lo, hi);
        // Returns 90 or 80 (standard deviation 5).
        let e = run_rule(&r, |i| if i.is_multiple_of(2) { 90.0 } else { 80.0 });
        assert!((e.hi - e.value) <= 1.0 + 1e-9);
        assert!(e.runs * 10 < okamoto, "{} runs vs okamoto {okamoto}", e.runs);
    }
}
