//! Confidence sequences by betting (Waudby-Smith & Ramdas, *Estimating means of bounded
//! random variables by betting*, JRSS-B 2024): the hedged capital process with predictable
//! plug-in empirical-Bernstein bets, exactly as the `confseq` package's `hedged_cs` defines it
//! (θ = 1/2, truncation 1/2, prior mean 1/2 and variance 1/4 with one fake observation).
//!
//! For a candidate mean m of values in [0, 1], a gambler bets λᵢ⁺ on "above m" and another
//! λᵢ⁻ on "below m", each bet chosen from the samples before it:
//!
//! K⁺ₜ(m) = Πᵢ (1 + λᵢ⁺(m)(xᵢ − m)),  K⁻ₜ(m) = Πᵢ (1 − λᵢ⁻(m)(xᵢ − m)),
//!
//! with λᵢ⁺(m) = min(λᵢ, c/m), λᵢ⁻(m) = min(λᵢ, c/(1 − m)) and λᵢ the plug-in bet
//! √(2 ln(1/(θα)) / (σ̂²ᵢ₋₁ · i · ln(1 + i))). Under m = the true mean, max(θK⁺, (1−θ)K⁻) is
//! at most a nonnegative martingale started at 1, so by Ville's inequality it ever reaches
//! 1/α with probability at most α: {m : max(θK⁺ₜ(m), (1−θ)K⁻ₜ(m)) < 1/α} covers the mean at
//! every time at once, and may be looked at after every sample. K⁺ falls and K⁻ rises with m
//! (every factor does), so the set is an interval; its ends are found by regula falsi.

/// θ: the weight of the "above m" gambler.
const THETA: f64 = 0.5;
/// The search for an end stops when its bracket is this narrow.
const TOLERANCE: f64 = 1e-10;

/// How each bet λᵢ is chosen from the samples before it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bets {
    /// confseq's `hedged_cs` default: √(2 ln(1/(θα)) / (σ̂²ᵢ₋₁ · i · ln(1 + i))), no capital
    /// share above 1/2. Tight over all times at once, so loose at any one of them.
    Anytime,
    /// Tuned to stopping at half-width ε: λᵢ = ε/σ̂²ᵢ₋₁, the bet that grows fastest against a
    /// mean ε away (Kelly's, to first order), risking at most `share` of the capital (< 1).
    Width {
        /// The half-width the sequence is meant to reach, in units of [0, 1].
        eps: f64,
        /// The largest share of the capital a bet may risk.
        share: f64,
    },
}

/// A hedged-capital confidence sequence for the mean of values in [0, 1].
#[derive(Clone, Debug)]
pub struct BettingCs {
    /// How bets are chosen.
    rule: Bets,
    /// c: no bet risks more than this share of the capital.
    truncation: f64,
    /// ln(1/(θα)): a candidate is rejected once a gambler's log-capital reaches it (its
    /// capital, weighted by θ = 1/2, reaching 1/α), and the anytime bets are sized by it.
    log_reject: f64,
    /// The samples, in order.
    xs: Vec<f64>,
    /// The bet λᵢ placed on each sample (before the m-dependent truncation).
    bets: Vec<f64>,
    /// Σ xᵢ so far.
    sum: f64,
    /// Σ (xᵢ − μ̂ᵢ)² so far.
    sq: f64,
    /// The running intersection of the intervals reported so far.
    lo: f64,
    hi: f64,
}

impl BettingCs {
    /// A sequence at error probability `alpha` (0 < α < 1) with confseq's default bets.
    pub fn new(alpha: f64) -> BettingCs {
        BettingCs::with_bets(alpha, Bets::Anytime)
    }

    /// A sequence at error probability `alpha` with the given bets.
    pub fn with_bets(alpha: f64, rule: Bets) -> BettingCs {
        assert!(alpha > 0.0 && alpha < 1.0, "alpha {alpha} outside (0, 1)");
        let truncation = match rule {
            Bets::Anytime => 0.5,
            Bets::Width { eps, share } => {
                assert!(eps > 0.0 && share > 0.0 && share < 1.0, "bets {rule:?}");
                share
            }
        };
        BettingCs {
            rule,
            truncation,
            log_reject: (1.0 / (THETA * alpha)).ln(),
            xs: Vec::new(),
            bets: Vec::new(),
            sum: 0.0,
            sq: 0.0,
            lo: 0.0,
            hi: 1.0,
        }
    }

    /// Samples so far.
    pub fn len(&self) -> usize {
        self.xs.len()
    }

    /// Whether no sample has come.
    pub fn is_empty(&self) -> bool {
        self.xs.is_empty()
    }

    /// Adds a sample in [0, 1] (clamped: a value outside is a caller's error).
    pub fn push(&mut self, x: f64) {
        debug_assert!((0.0..=1.0).contains(&x), "sample {x} outside [0, 1]");
        let x = x.clamp(0.0, 1.0);
        let t = self.xs.len() as f64 + 1.0;
        // σ̂²ₜ₋₁ with one fake observation of variance 1/4.
        let var = (0.25 + self.sq) / t;
        let bet = match self.rule {
            Bets::Anytime => (2.0 * self.log_reject / (var * t * (1.0 + t).ln())).sqrt(),
            Bets::Width { eps, .. } => eps / var,
        };
        self.bets.push(if bet.is_nan() { 0.0 } else { bet });
        self.xs.push(x);
        self.sum += x;
        // μ̂ₜ with one fake observation at 1/2, capped at 1.
        let mean = ((0.5 + self.sum) / (t + 1.0)).min(1.0);
        self.sq += (x - mean) * (x - mean);
    }

    /// The log-factors of both gamblers on every sample so far, for candidate m: the
    /// "above m" gambler's ln(1 + λᵢ⁺(m)(xᵢ − m)) and the "below m" one's
    /// ln(1 − λᵢ⁻(m)(xᵢ − m)). Bets are finite (σ̂² ≥ 1/(4i) > 0), so no 0·∞ arises.
    fn log_factors(&self, m: f64) -> impl Iterator<Item = (f64, f64)> + '_ {
        let above = if m > 0.0 { self.truncation / m } else { f64::INFINITY };
        let below = if m < 1.0 { self.truncation / (1.0 - m) } else { f64::INFINITY };
        self.xs
            .iter()
            .zip(&self.bets)
            .map(move |(&x, &b)| ((b.min(above) * (x - m)).ln_1p(), (-b.min(below) * (x - m)).ln_1p()))
    }

    /// ln K⁺ₜ(m), the "above m" gambler's log-capital after every sample so far.
    pub fn log_capital_above(&self, m: f64) -> f64 {
        self.log_factors(m).map(|f| f.0).sum()
    }

    /// ln K⁻ₜ(m), the "below m" gambler's log-capital.
    pub fn log_capital_below(&self, m: f64) -> f64 {
        self.log_factors(m).map(|f| f.1).sum()
    }

    /// Whether m was ever rejected, at any time since the first sample: the event whose
    /// probability Ville's inequality bounds by α when m is the mean.
    pub fn ever_rejects(&self, m: f64) -> bool {
        let need = self.log_reject;
        let (mut up, mut down) = (0.0, 0.0);
        self.log_factors(m).any(|(a, b)| {
            up += a;
            down += b;
            up >= need || down >= need
        })
    }

    /// Whether m is still a candidate at this time: neither gambler has reached 1/α
    /// (weighted by θ and 1 − θ).
    pub fn admits(&self, m: f64) -> bool {
        let need = self.log_reject;
        self.log_capital_above(m) < need && self.log_capital_below(m) < need
    }

    /// The interval at this time, intersected with every interval reported before: the
    /// mean lies in all of them at once with probability at least 1 − α.
    pub fn interval(&mut self) -> (f64, f64) {
        let need = self.log_reject;
        // K⁺ falls with m: the lower end is where it crosses the threshold (reported on the
        // rejected side, so the interval holds every admitted mean).
        let f_lo = self.log_capital_above(self.lo) - need;
        if f_lo >= 0.0 {
            let f_hi = self.log_capital_above(self.hi) - need;
            self.lo = if f_hi >= 0.0 {
                // Every candidate rejected (possible only off the null): keep a point.
                self.hi
            } else {
                crossing(self.lo, self.hi, f_lo, f_hi, |m| self.log_capital_above(m) - need).0
            };
        }
        // K⁻ rises with m: the upper end is where it crosses.
        let g_hi = self.log_capital_below(self.hi) - need;
        if g_hi >= 0.0 {
            let g_lo = self.log_capital_below(self.lo) - need;
            self.hi = if g_lo >= 0.0 {
                self.lo
            } else {
                crossing(self.lo, self.hi, g_lo, g_hi, |m| self.log_capital_below(m) - need).1
            };
        }
        (self.lo, self.hi)
    }
}

/// The bracket `[a, b]` of a sign change of the monotone `f` (`f(a)` and `f(b)` of opposite
/// sign, or one of them 0), narrowed to at most [`TOLERANCE`] by the Illinois variant of
/// regula falsi (superlinear; both ends move). The ends keep their signs.
fn crossing(mut a: f64, mut b: f64, mut fa: f64, mut fb: f64, f: impl Fn(f64) -> f64) -> (f64, f64) {
    let mut side = 0i8;
    while b - a > TOLERANCE {
        let mut m = (a * fb - b * fa) / (fb - fa);
        if !(m > a && m < b) {
            m = 0.5 * (a + b);
        }
        let fm = f(m);
        if (fm >= 0.0) == (fa >= 0.0) {
            (a, fa) = (m, fm);
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        } else {
            (b, fb) = (m, fm);
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        }
    }
    (a, b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use esrl_env::{Purpose, Rng};

    /// The capital by hand for two samples: the bets from the formulas of the module.
    #[test]
    fn capital_matches_a_hand_computation() {
        let alpha = 0.05;
        let mut cs = BettingCs::new(alpha);
        cs.push(1.0);
        cs.push(0.0);
        let lb = (1.0 / (0.5f64 * alpha)).ln();
        // Bet 1: σ̂²₀ = 1/4, t = 1.
        let b1 = (2.0 * lb / (0.25 * 1.0 * 2f64.ln())).sqrt();
        // After x₁ = 1: μ̂₁ = (0.5 + 1)/2 = 0.75, σ̂²₁ = (0.25 + 0.0625)/2.
        let b2 = (2.0 * lb / ((0.3125 / 2.0) * 2.0 * 3f64.ln())).sqrt();
        let m = 0.3;
        let want = (1.0 + b1.min(0.5 / m) * (1.0 - m)).ln() + (1.0 + b2.min(0.5 / m) * (0.0 - m)).ln();
        assert!((cs.log_capital_above(m) - want).abs() < 1e-12);
        let want = (1.0 - b1.min(0.5 / (1.0 - m)) * (1.0 - m)).ln() + (1.0 - b2.min(0.5 / (1.0 - m)) * (0.0 - m)).ln();
        assert!((cs.log_capital_below(m) - want).abs() < 1e-12);
    }

    /// The interval's ends are where the capitals cross the threshold, and it holds
    /// exactly the admitted candidates.
    #[test]
    fn interval_is_the_set_of_admitted_means() {
        let mut rng = Rng::stream(3, Purpose::Other, 0, 0);
        let mut cs = BettingCs::new(0.05);
        let mut before = (0.0, 1.0);
        for t in 0..400 {
            cs.push(if rng.uniform() < 0.3 { 1.0 } else { 0.0 });
            if t % 50 == 49 {
                let (lo, hi) = cs.interval();
                assert!(lo < hi && lo > 0.0 && hi < 1.0, "{lo} {hi}");
                assert!(lo >= before.0 && hi <= before.1, "the running intersection only narrows");
                assert!(cs.admits(lo + 1e-9) && cs.admits(hi - 1e-9));
                // An end that moved at this look is where this look's capital crosses.
                if lo > before.0 {
                    assert!(!cs.admits(lo - 1e-6));
                }
                if hi < before.1 {
                    assert!(!cs.admits(hi + 1e-6));
                }
                assert!(cs.admits(0.5 * (lo + hi)));
                before = (lo, hi);
            }
        }
        let (lo, hi) = cs.interval();
        assert!(lo < 0.3 && 0.3 < hi && hi - lo < 0.2, "{lo} {hi}");
    }

    /// Over 20,500 sequences of 1,000 samples (Bernoulli at p = 0, 1, near the edges, inside,
    /// and at random p; and three bounded non-Bernoulli laws with known means), the share
    /// whose true mean is rejected at *any* time is at most α, for both kinds of bets: the
    /// observed share's Clopper–Pearson lower bound at 10⁻⁶ stays below α.
    #[test]
    fn the_mean_is_rejected_at_any_time_with_probability_at_most_alpha() {
        type Law = (f64, fn(f64, f64) -> f64);
        let bernoulli: fn(f64, f64) -> f64 = |p, u| if u < p { 1.0 } else { 0.0 };
        let mut laws: Vec<Law> = [0.0, 1.0, 1e-3, 0.999, 0.01, 0.99, 0.05, 0.2, 0.35, 0.5, 0.65, 0.8, 0.95]
            .into_iter()
            .map(|p| (p, bernoulli))
            .collect();
        let mut rng = Rng::stream(11, Purpose::Other, 0, 0);
        laws.extend((0..27).map(|_| (rng.uniform(), bernoulli)));
        // u², mean 1/3; 0.5 + 0.1 (u − 0.5), mean 1/2 (low variance); 1 with probability
        // 1/10, else u/5, mean 0.19 (skewed).
        let square: fn(f64, f64) -> f64 = |_, u| u * u;
        let narrow: fn(f64, f64) -> f64 = |_, u| 0.5 + 0.1 * (u - 0.5);
        let skewed: fn(f64, f64) -> f64 = |_, u| if u < 0.1 { 1.0 } else { (u - 0.1) / 0.9 * 0.2 };
        let others: [Law; 3] = [(1.0 / 3.0, square), (0.5, narrow), (0.19, skewed)];
        for (alpha, bets) in [(0.05, Bets::Width { eps: 0.05, share: 0.8 }), (0.2, Bets::Anytime)] {
            let (mut misses, mut sequences) = (0u64, 0u64);
            let mut run = |mean: f64, draw: fn(f64, f64) -> f64, n: u64, seed: u64| {
                for s in 0..n {
                    let mut rng = Rng::stream(seed, Purpose::Evaluation, s, 0);
                    let mut cs = BettingCs::with_bets(alpha, bets);
                    for _ in 0..1000 {
                        cs.push(draw(mean, rng.uniform()));
                    }
                    misses += cs.ever_rejects(mean) as u64;
                    sequences += 1;
                }
            };
            for (k, &(p, draw)) in laws.iter().enumerate() {
                run(p, draw, 400, k as u64);
            }
            for (k, &(mean, draw)) in others.iter().enumerate() {
                run(mean, draw, 1500, 100 + k as u64);
            }
            assert_eq!(sequences, 20_500);
            let (lo, _) = crate::stats::clopper_pearson(misses, sequences, 2e-6);
            eprintln!("α {alpha}: {misses} of {sequences} sequences rejected their mean");
            assert!(lo <= alpha, "α {alpha}: {misses} of {sequences} sequences rejected their mean");
        }
    }

    /// Looked at after every sample, the interval contains the mean exactly when the mean
    /// was never rejected up to then (the running intersection is the set of never-rejected
    /// means).
    #[test]
    fn the_interval_misses_the_mean_exactly_when_the_mean_was_rejected() {
        for s in 0..100u64 {
            let mut rng = Rng::stream(5, Purpose::Other, s, 0);
            let p = rng.uniform();
            let mut cs = BettingCs::with_bets(0.3, Bets::Width { eps: 0.05, share: 0.8 });
            for t in 1..=300 {
                cs.push(if rng.uniform() < p { 1.0 } else { 0.0 });
                {
                    let (lo, hi) = cs.interval();
                    let inside = lo <= p && p <= hi;
                    // Exactly at an end the searched bracket (1e-10) decides: skip those.
                    if (p - lo).abs() > 1e-9 && (p - hi).abs() > 1e-9 {
                        assert_eq!(inside, !cs.ever_rejects(p), "p {p} t {t} [{lo}, {hi}]");
                    }
                }
            }
        }
    }

    /// All ones: the lower end rises like (2α)^(1/n) would for a fixed-n bound, only
    /// truncated at half the capital per bet: 1 − lo after n samples is small.
    #[test]
    fn all_successes_close_in_on_one() {
        let mut cs = BettingCs::new(0.05);
        for _ in 0..200 {
            cs.push(1.0);
        }
        let (lo, hi) = cs.interval();
        assert_eq!(hi, 1.0);
        assert!(1.0 - lo < 0.05 && 1.0 - lo > 0.005, "{lo}");
    }
}
/// How the share a bet may risk was chosen (docs/decisions.md#betting): runs to half-width
/// 0.05 at κ = 0.05 on synthetic Bernoulli streams, for confseq's bets and the width-tuned ones
/// at four shares, beside the oracle's fixed n. `cargo test --release -p esrl-check --lib
/// explore -- --ignored --nocapture` prints the table.
#[cfg(test)]
mod explore {
    use super::*;
    use esrl_env::{Purpose, Rng};
    #[test]
    #[ignore]
    fn runs_needed() {
        for &p in &[0.0, 0.01, 0.03, 0.05, 0.1, 0.2, 0.3, 0.5, 0.8, 0.95, 1.0] {
            for bets in [
                Bets::Anytime,
                Bets::Width { eps: 0.05, share: 0.5 },
                Bets::Width { eps: 0.05, share: 0.8 },
                Bets::Width { eps: 0.05, share: 0.9 },
                Bets::Width { eps: 0.05, share: 0.97 },
            ] {
                let mut tot = 0;
                for s in 0..20 {
                    let mut rng = Rng::stream(s, Purpose::Other, 0, 0);
                    let mut cs = BettingCs::with_bets(0.05, bets);
                    let mut next = 16usize;
                    loop {
                        while cs.len() < next {
                            cs.push(if rng.uniform() < p { 1.0 } else { 0.0 });
                        }
                        let (lo, hi) = cs.interval();
                        if hi - lo <= 0.1 || cs.len() > 20000 {
                            break;
                        }
                        next = (next + 16).max((next as f64 * 1.05) as usize);
                    }
                    tot += cs.len();
                }
                // oracle
                let mut n = 1u64;
                loop {
                    let k = (n as f64 * p).round() as u64;
                    let (l, u) = crate::stats::clopper_pearson(k, n, 0.05);
                    if (u - l) / 2.0 <= 0.05 {
                        break;
                    }
                    n += 1;
                }
                println!("p {p} {bets:?}: betting {} oracle {n}", tot / 20);
            }
        }
    }
}
