//! Axis ticks: "nice" steps of 1, 2 or 5 times a power of ten, an axis range that starts and
//! ends on a tick, and labels with just the decimals the step needs (−100, −50, 0, 50, 100
//! rather than −95.67, −46.92, 1.83).

/// Ticks of an axis: its range (a whole number of steps) and the values to label.
#[derive(Debug, Clone, PartialEq)]
pub struct Ticks {
    /// The axis's lower end (the first tick).
    pub lo: f64,
    /// The axis's upper end (the last tick).
    pub hi: f64,
    /// The distance between two ticks.
    pub step: f64,
    /// Every tick, from `lo` to `hi`.
    pub values: Vec<f64>,
}

/// The smallest 1-2-5 step that covers `[lo, hi]` with at most `max_ticks` ticks (at least
/// 2), the range widened to the ticks around it. An empty or non-finite range gets ticks
/// around its value (or around 0).
pub fn nice_ticks(lo: f64, hi: f64, max_ticks: usize) -> Ticks {
    let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() { (lo.min(hi), lo.max(hi)) } else { (0.0, 1.0) };
    if hi - lo <= f64::EPSILON * hi.abs().max(lo.abs()).max(1.0) {
        let half = if lo == 0.0 { 0.5 } else { 0.5 * lo.abs() };
        (lo, hi) = (lo - half, hi + half);
    }
    let intervals = max_ticks.max(2) as f64 - 1.0;
    let raw = (hi - lo) / intervals;
    let magnitude = 10f64.powf(raw.log10().floor());
    let mut step = 10.0 * magnitude;
    for m in [1.0, 2.0, 5.0, 10.0] {
        let s = m * magnitude;
        // The step must fit the widened range in `intervals` steps too.
        if ((hi / s).ceil() - (lo / s).floor()) <= intervals + 1e-9 {
            step = s;
            break;
        }
    }
    let (first, last) = ((lo / step).floor() as i64, (hi / step).ceil() as i64);
    let values: Vec<f64> = (first..=last).map(|k| if k == 0 { 0.0 } else { k as f64 * step }).collect();
    Ticks { lo: first as f64 * step, hi: last as f64 * step, step, values }
}

/// A tick's label: as many decimals as the step has, and "0" for zero (never "-0").
pub fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step > 0.0 && step.is_finite() { (-step.log10().floor()).max(0.0) as usize } else { 3 };
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        "0".into()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_one_two_five_steps_that_cover_the_data() {
        // The values of the drafts: a return map from −95.67 to 99.33, goal
        // probabilities up to 0.81, and run lengths from 3512 to 4683.
        let t = nice_ticks(-95.67, 99.33, 6);
        assert_eq!((t.lo, t.hi, t.step), (-100.0, 100.0, 50.0));
        assert_eq!(t.values, [-100.0, -50.0, 0.0, 50.0, 100.0]);
        let t = nice_ticks(0.0, 0.8116, 6);
        assert_eq!(t.step, 0.2);
        assert_eq!(
            t.values.iter().map(|&v| tick_label(v, t.step)).collect::<Vec<_>>(),
            ["0", "0.2", "0.4", "0.6", "0.8", "1.0"]
        );
        let t = nice_ticks(3512.0, 4683.0, 6);
        assert_eq!((t.lo, t.hi, t.step), (3500.0, 5000.0, 500.0));
        assert_eq!(tick_label(4500.0, t.step), "4500");
        // A 2 step where 1 would need too many ticks, a 5 where 2 would.
        assert_eq!(nice_ticks(0.0, 9.0, 6).step, 2.0);
        assert_eq!(nice_ticks(0.0, 19.0, 6).step, 5.0);
        // Widening to whole steps can need the next step up: −0.9..0.9 in at most 3 ticks.
        let t = nice_ticks(-0.9, 0.9, 3);
        assert_eq!((t.lo, t.hi, t.step), (-1.0, 1.0, 1.0));
        // Every tick lies in the range, the range covers the data, at most max_ticks ticks.
        for (lo, hi, n) in [(-3.3, 7.1, 5), (0.001, 0.0042, 6), (-1e5, -2e4, 4), (12.0, 12.0, 5), (0.0, 110000.0, 6)] {
            let t = nice_ticks(lo, hi, n);
            assert!(t.lo <= lo && t.hi >= hi && t.values.len() <= n && t.values.len() >= 2, "{lo} {hi}: {t:?}");
            assert!(t.values.windows(2).all(|w| ((w[1] - w[0]) - t.step).abs() < 1e-9 * t.step.max(1.0)));
        }
    }

    #[test]
    fn labels_carry_the_steps_decimals_and_no_negative_zero() {
        assert_eq!(tick_label(-0.0000001, 0.05), "0");
        assert_eq!(tick_label(0.15, 0.05), "0.15");
        assert_eq!(tick_label(-50.0, 50.0), "-50");
        assert_eq!(tick_label(2.5e-3, 5e-4), "0.0025");
    }
}
