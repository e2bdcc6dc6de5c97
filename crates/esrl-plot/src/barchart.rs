//! Bar charts with error bars (comparisons over seeds), as PNG and SVG.

use crate::color;
use crate::draw::{wrap, Prim};

/// One bar: a mean with an interval, and optionally the best seed's value.
#[derive(Clone, Debug)]
pub struct Bar {
    /// Label under the bar.
    pub label: String,
    /// Height (e.g. mean over seeds).
    pub value: f64,
    /// Lower end of the error bar.
    pub lo: f64,
    /// Upper end of the error bar.
    pub hi: f64,
    /// A marker (e.g. the best seed).
    pub marker: Option<f64>,
    /// Each seed's own value, by seed: drawn as dots, and a seed's dots on neighbouring bars
    /// joined by a line, so a paired comparison shows its pairs.
    pub seeds: Vec<(u64, f64)>,
}

/// A bar chart.
#[derive(Clone, Debug)]
pub struct BarChart {
    /// Title.
    pub title: String,
    /// What the bars measure.
    pub ylabel: String,
    /// The bars.
    pub bars: Vec<Bar>,
    /// A note under the chart.
    pub note: String,
}

impl BarChart {
    fn primitives(&self) -> (f64, f64, Vec<Prim>) {
        let (left, top, plot_h, bar_w, gap): (f64, f64, f64, f64, f64) = (70.0, 50.0, 260.0, 70.0, 30.0);
        let chars = |s: &str| s.chars().count() as f64;
        // Each bar's slot is wide enough for its label, so labels never run into each other.
        let label_w = self.bars.iter().map(|b| chars(&b.label) * 8.0 + 12.0).fold(0.0, f64::max);
        let slot = (bar_w + gap).max(label_w);
        // The bars decide the width; title, axis label and note wrap to it (no dead canvas).
        let width = (left + self.bars.len() as f64 * slot + gap).max(480.0);
        let title = wrap(&self.title, ((width - 24.0) / 16.0) as usize);
        let ylabel = wrap(&self.ylabel, ((width - 24.0) / 8.0) as usize);
        let note = wrap(&self.note, ((width - 24.0) / 8.0) as usize);
        let head = title.len() as f64 * 20.0 + ylabel.len() as f64 * 10.0;
        let top = top + head - 30.0;
        let height = top + plot_h + 70.0 + note.len() as f64 * 10.0;
        let seed_lo = |b: &Bar| b.seeds.iter().map(|s| s.1).filter(|v| v.is_finite()).fold(f64::INFINITY, f64::min);
        let seed_hi = |b: &Bar| b.seeds.iter().map(|s| s.1).filter(|v| v.is_finite()).fold(f64::NEG_INFINITY, f64::max);
        let lo = self
            .bars
            .iter()
            .map(|b| b.lo.min(b.value).min(b.marker.unwrap_or(b.value)).min(seed_lo(b)))
            .fold(0.0, f64::min);
        let hi = self
            .bars
            .iter()
            .map(|b| b.hi.max(b.value).max(b.marker.unwrap_or(b.value)).max(seed_hi(b)))
            .fold(0.0, f64::max);
        // The axis from 0 (or below, for negative bars) to the tick above the highest value.
        let ticks = crate::axis::nice_ticks(lo, hi, 6);
        let (lo, hi) = (ticks.lo, ticks.hi);
        let y_of = |v: f64| top + plot_h * (hi - v) / (hi - lo);
        let mut p = Vec::new();
        for (i, line) in title.iter().enumerate() {
            p.push(Prim::Text { x: 12.0, y: 12.0 + i as f64 * 20.0, size: 16.0, anchor: "start", text: line.clone() });
        }
        for (i, line) in ylabel.iter().enumerate() {
            let y = 12.0 + title.len() as f64 * 20.0 + i as f64 * 10.0;
            p.push(Prim::Text { x: 12.0, y, size: 8.0, anchor: "start", text: line.clone() });
        }
        for &v in &ticks.values {
            let y = y_of(v);
            // Grid lines in light grey; the zero line in ink.
            let fill = if v == 0.0 { color::INK } else { color::Rgb(225, 225, 225) };
            p.push(Prim::Rect { x: left - 4.0, y, w: width - left - 10.0, h: 1.0, fill, tip: None });
            let t = crate::axis::tick_label(v, ticks.step);
            p.push(Prim::Text { x: left - 8.0, y: y - 4.0, size: 8.0, anchor: "end", text: t });
        }
        let zero = y_of(0.0f64.clamp(lo, hi));
        for (i, b) in self.bars.iter().enumerate() {
            let x = left + gap + i as f64 * slot + (slot - bar_w - gap) / 2.0;
            let (y0, y1) = (y_of(b.value).min(zero), y_of(b.value).max(zero));
            p.push(Prim::Rect {
                x,
                y: y0,
                w: bar_w,
                h: (y1 - y0).max(1.0),
                fill: color::scale(0.35 + 0.5 * i as f64 / self.bars.len().max(1) as f64),
                tip: Some(format!("{}: {:.4} [{:.4}, {:.4}]", b.label, b.value, b.lo, b.hi)),
            });
            let cx = x + bar_w / 2.0;
            let (ylo, yhi) = (y_of(b.lo), y_of(b.hi));
            p.push(Prim::Rect { x: cx - 1.0, y: yhi, w: 2.0, h: (ylo - yhi).max(1.0), fill: color::INK, tip: None });
            p.push(Prim::Rect { x: cx - 8.0, y: yhi, w: 16.0, h: 2.0, fill: color::INK, tip: None });
            p.push(Prim::Rect { x: cx - 8.0, y: ylo - 1.0, w: 16.0, h: 2.0, fill: color::INK, tip: None });
            if let Some(m) = b.marker {
                let y = y_of(m);
                p.push(Prim::Rect {
                    x: cx - 5.0,
                    y: y - 5.0,
                    w: 10.0,
                    h: 10.0,
                    fill: color::OUTLINE,
                    tip: Some(format!("best seed: {m:.4}")),
                });
            }
            p.push(Prim::Text { x: cx, y: top + plot_h + 8.0, size: 8.0, anchor: "middle", text: b.label.clone() });
            p.push(Prim::Text {
                x: cx,
                y: top + plot_h + 20.0,
                size: 8.0,
                anchor: "middle",
                text: format!("{:.3}", b.value),
            });
        }
        // Every seed as a dot beside its bar's centre, and one seed's dots on neighbouring bars
        // joined: the pairs a paired test compares.
        let dot = |i: usize, v: f64| (left + gap + i as f64 * slot + (slot - gap) / 2.0 + bar_w / 2.0 - 10.0, y_of(v));
        for (i, b) in self.bars.iter().enumerate() {
            for &(seed, v) in b.seeds.iter().filter(|s| s.1.is_finite()) {
                let (x, y) = dot(i, v);
                if let Some(&(_, w)) =
                    self.bars.get(i + 1).and_then(|n| n.seeds.iter().find(|s| s.0 == seed && s.1.is_finite()))
                {
                    let (x1, y1) = dot(i + 1, w);
                    p.push(Prim::Line { x0: x, y0: y, x1, y1, color: color::Rgb(150, 150, 150) });
                }
                p.push(Prim::Rect {
                    x: x - 2.0,
                    y: y - 2.0,
                    w: 5.0,
                    h: 5.0,
                    fill: color::INK,
                    tip: Some(format!("seed {seed}: {v:.4}")),
                });
            }
        }
        for (i, line) in note.iter().enumerate() {
            let y = top + plot_h + 44.0 + i as f64 * 10.0;
            p.push(Prim::Text { x: 12.0, y, size: 8.0, anchor: "start", text: line.clone() });
        }
        (width, height, p)
    }

    crate::draw::figure_outputs!();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bars_show_values_intervals_and_best_markers() {
        let c = BarChart {
            title: "t".into(),
            ylabel: "goal probability".into(),
            bars: vec![
                Bar {
                    label: "DQN".into(),
                    value: 0.5,
                    lo: 0.4,
                    hi: 0.6,
                    marker: Some(0.62),
                    seeds: vec![(1, 0.45), (2, 0.55), (3, 0.9)],
                },
                Bar {
                    label: "EID^G_DQN".into(),
                    value: 0.7,
                    lo: 0.65,
                    hi: 0.75,
                    marker: None,
                    seeds: vec![(1, 0.65), (3, 0.75), (4, f64::NAN)],
                },
            ],
            note: "mean ± 95% CI over seeds".into(),
        };
        let svg = c.to_svg();
        assert!(svg.contains("DQN: 0.5000 [0.4000, 0.6000]"));
        assert!(svg.contains("best seed: 0.6200"));
        assert!(svg.contains("EID^G_DQN"));
        // Five seed dots (NaN is left out); the seeds on both bars, 1 and 3, joined by a line.
        assert_eq!(svg.matches("<title>seed ").count(), 5);
        assert!(svg.contains("seed 3: 0.9000") && !svg.contains("seed 4"));
        assert_eq!(svg.matches("<line ").count(), 2);
        // The axis reaches the highest seed, above every bar and interval.
        let (_, _, prims) = c.primitives();
        let top_tick = prims.iter().any(|p| matches!(p, Prim::Text { text, .. } if text == "1.0"));
        assert!(top_tick, "the axis reaches 0.9: {svg}");
        // Long texts wrap to the bars' width instead of widening the canvas, and still read.
        let long = BarChart {
            title: "average goal probability over the selected regions on river-deadend, all variants".into(),
            note: "bar: mean over seeds; whiskers: 95% interval; dots: each seed, grey lines join one seed's runs; red square: each measure's best seed".into(),
            ..c.clone()
        };
        let (w, h, _) = long.primitives();
        let (_, h0, _) = c.primitives();
        assert!(w == 480.0 && h > h0, "{w} x {h}");
        assert_eq!(long.layout_problems(), Vec::<String>::new());
        assert_eq!(&c.to_png()[1..4], b"PNG");
    }
}
