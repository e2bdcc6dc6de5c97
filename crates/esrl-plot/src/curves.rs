//! Learning curves: per series (a variant) and point (a stage), the median over seeds as a
//! square and the interquartile range as a band, as PNG and SVG.

use crate::color;
use crate::draw::Prim;

/// One series: a label and, per x, (median, first quartile, third quartile).
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// (x, median, q1, q3) per point.
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// A chart of series over a common x axis.
#[derive(Clone, Debug)]
pub struct CurveChart {
    /// Title.
    pub title: String,
    /// What x is.
    pub xlabel: String,
    /// What y is.
    pub ylabel: String,
    /// The series.
    pub series: Vec<Series>,
}

impl CurveChart {
    fn primitives(&self) -> (f64, f64, Vec<Prim>) {
        let (left, top, w, h) = (70.0, 50.0, 520.0, 260.0);
        let width = left + w + 260.0;
        let height = top + h + 60.0;
        let pts = || self.series.iter().flat_map(|s| s.points.iter());
        let (mut x0, mut x1) =
            (pts().map(|p| p.0).fold(f64::INFINITY, f64::min), pts().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max));
        let (mut y0, mut y1) = (
            pts().map(|p| p.2.min(p.1)).fold(f64::INFINITY, f64::min),
            pts().map(|p| p.3.max(p.1)).fold(f64::NEG_INFINITY, f64::max),
        );
        if x1.partial_cmp(&x0) != Some(std::cmp::Ordering::Greater) {
            x0 -= 1.0;
            x1 += 1.0;
        }
        if y1.partial_cmp(&y0) != Some(std::cmp::Ordering::Greater) || !y0.is_finite() {
            y0 = if y0.is_finite() { y0 - 0.5 } else { 0.0 };
            y1 = y0 + 1.0;
        }
        let (xt, yt) = (crate::axis::nice_ticks(x0, x1, 6), crate::axis::nice_ticks(y0, y1, 6));
        let (x0, x1, y0, y1) = (xt.lo, xt.hi, yt.lo, yt.hi);
        let xp = |x: f64| left + 20.0 + (w - 40.0) * (x - x0) / (x1 - x0);
        let yp = |y: f64| top + h * (y1 - y) / (y1 - y0);
        let mut p = vec![
            Prim::Text { x: 12.0, y: 12.0, size: 16.0, anchor: "start", text: self.title.clone() },
            Prim::Text { x: 12.0, y: 32.0, size: 8.0, anchor: "start", text: self.ylabel.clone() },
            Prim::Text { x: left + w / 2.0, y: top + h + 30.0, size: 8.0, anchor: "middle", text: self.xlabel.clone() },
        ];
        for &v in &yt.values {
            let fill = if v == 0.0 { color::INK } else { color::Rgb(225, 225, 225) };
            p.push(Prim::Rect { x: left, y: yp(v), w, h: 1.0, fill, tip: None });
            let text = crate::axis::tick_label(v, yt.step);
            p.push(Prim::Text { x: left - 6.0, y: yp(v) - 4.0, size: 8.0, anchor: "end", text });
        }
        let n = self.series.len().max(1) as f64;
        for (i, s) in self.series.iter().enumerate() {
            let c = color::scale(0.1 + 0.8 * i as f64 / n);
            let off = (i as f64 - (n - 1.0) / 2.0) * 6.0;
            for &(x, med, q1, q3) in &s.points {
                let cx = xp(x) + off;
                p.push(Prim::Rect {
                    x: cx - 2.0,
                    y: yp(q3),
                    w: 4.0,
                    h: (yp(q1) - yp(q3)).max(1.0),
                    fill: c,
                    tip: None,
                });
                p.push(Prim::Rect {
                    x: cx - 4.0,
                    y: yp(med) - 4.0,
                    w: 8.0,
                    h: 8.0,
                    fill: c,
                    tip: Some(format!("{}: x {x}, median {med:.4} [{q1:.4}, {q3:.4}]", s.label)),
                });
            }
            p.push(Prim::Rect { x: left + w + 20.0, y: top + 14.0 * i as f64, w: 10.0, h: 10.0, fill: c, tip: None });
            p.push(Prim::Text {
                x: left + w + 36.0,
                y: top + 14.0 * i as f64,
                size: 8.0,
                anchor: "start",
                text: s.label.clone(),
            });
        }
        for &x in &xt.values {
            let text = crate::axis::tick_label(x, xt.step);
            p.push(Prim::Rect { x: xp(x), y: top + h, w: 1.0, h: 4.0, fill: color::INK, tip: None });
            p.push(Prim::Text { x: xp(x), y: top + h + 10.0, size: 8.0, anchor: "middle", text });
        }
        (width, height, p)
    }

    crate::draw::figure_outputs!();
}
