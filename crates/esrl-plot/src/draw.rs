//! Drawing primitives shared by every picture, rendered to PNG (raster) and SVG alike.

use crate::canvas::Canvas;
use crate::color::{self, Rgb};
use crate::svg::Svg;

/// A drawing primitive, rendered by both backends.
#[derive(Clone, Debug)]
pub(crate) enum Prim {
    Rect {
        x: f64,
        y: f64,
        w: f64,
        h: f64,
        fill: Rgb,
        tip: Option<String>,
    },
    Outline {
        x: f64,
        y: f64,
        w: f64,
        h: f64,
        color: Rgb,
        width: f64,
    },
    /// A line one pixel wide.
    Line {
        x0: f64,
        y0: f64,
        x1: f64,
        y1: f64,
        color: Rgb,
    },
    /// Text with top-left at (x, y) for `start`, top-centre for `middle`, top-right for `end`.
    Text {
        x: f64,
        y: f64,
        size: f64,
        anchor: &'static str,
        text: String,
    },
}

/// Breaks `text` into lines of at most `max` characters between words (a longer word stands
/// alone on its line).
pub(crate) fn wrap(text: &str, max: usize) -> Vec<String> {
    let mut lines = vec![String::new()];
    for word in text.split_whitespace() {
        let line = lines.last_mut().expect("a line");
        if !line.is_empty() && line.chars().count() + 1 + word.chars().count() > max {
            lines.push(word.to_string());
        } else {
            if !line.is_empty() {
                line.push(' ');
            }
            line.push_str(word);
        }
    }
    lines
}

/// The outputs every figure type has, from its `primitives()` (width, height and the
/// drawing primitives): `to_png`, `to_svg` and `layout_problems`. Used inside each figure's
/// `impl` block.
macro_rules! figure_outputs {
    () => {
        /// The figure as PNG bytes.
        pub fn to_png(&self) -> Vec<u8> {
            let (w, h, prims) = self.primitives();
            crate::draw::render_png(w, h, &prims)
        }

        /// The figure as an SVG document.
        pub fn to_svg(&self) -> String {
            let (w, h, prims) = self.primitives();
            crate::draw::render_svg(w, h, &prims)
        }

        /// The labels that leave the canvas or overlap another
        /// ([`crate::draw::layout_problems`]); empty for a figure whose text all reads.
        pub fn layout_problems(&self) -> Vec<String> {
            let (w, h, prims) = self.primitives();
            crate::draw::layout_problems(w, h, &prims)
        }
    };
}
pub(crate) use figure_outputs;

/// Renders primitives on a `w` x `h` PNG.
pub(crate) fn render_png(w: f64, h: f64, prims: &[Prim]) -> Vec<u8> {
    let mut c = Canvas::new(w as usize, h as usize, color::PAPER);
    for p in prims {
        match p {
            Prim::Rect { x, y, w, h, fill, .. } => c.fill_rect(*x as i64, *y as i64, *w as i64, *h as i64, *fill),
            Prim::Outline { x, y, w, h, color, width } => {
                c.stroke_rect(*x as i64, *y as i64, *w as i64, *h as i64, *width as i64, *color)
            }
            Prim::Line { x0, y0, x1, y1, color } => c.line(*x0, *y0, *x1, *y1, *color),
            Prim::Text { x, y, size, anchor, text } => {
                let scale = (size / 8.0).round().max(1.0) as i64;
                let tw = Canvas::text_width(text, scale) as f64;
                let x0 = match *anchor {
                    "middle" => x - tw / 2.0,
                    "end" => x - tw,
                    _ => *x,
                };
                c.text(x0 as i64, *y as i64, text, scale, color::INK);
            }
        }
    }
    c.to_png()
}

/// Renders primitives as a `w` x `h` SVG document.
pub(crate) fn render_svg(w: f64, h: f64, prims: &[Prim]) -> String {
    let mut s = Svg::new(w, h);
    for p in prims {
        match p {
            Prim::Rect { x, y, w, h, fill, tip: Some(t) } => s.rect_titled(*x, *y, *w, *h, *fill, t),
            Prim::Rect { x, y, w, h, fill, tip: None } => s.rect(*x, *y, *w, *h, *fill),
            Prim::Outline { x, y, w, h, color, width } => {
                s.stroke_rect(x + width / 2.0, y + width / 2.0, w - width, h - width, *color, *width)
            }
            Prim::Line { x0, y0, x1, y1, color } => s.line(*x0, *y0, *x1, *y1, *color),
            Prim::Text { x, y, size, anchor, text } => {
                s.text(*x, y + size * 0.85, size * 1.1, anchor, color::INK, text)
            }
        }
    }
    s.finish()
}

/// Where a picture's text would not read: a label that leaves the `w` × `h` canvas, or one
/// that overlaps another label, with boxes as the PNG renderer lays the text out (the SVG
/// keeps the same anchors). Empty texts take no room.
pub(crate) fn layout_problems(w: f64, h: f64, prims: &[Prim]) -> Vec<String> {
    let boxes: Vec<(f64, f64, f64, f64, &str)> = prims
        .iter()
        .filter_map(|p| match p {
            Prim::Text { x, y, size, anchor, text } if !text.is_empty() => {
                let scale = (size / 8.0).round().max(1.0);
                let tw = Canvas::text_width(text, scale as i64) as f64;
                let x0 = match *anchor {
                    "middle" => x - tw / 2.0,
                    "end" => x - tw,
                    _ => *x,
                };
                Some((x0, *y, x0 + tw, y + 8.0 * scale, text.as_str()))
            }
            _ => None,
        })
        .collect();
    let mut out = Vec::new();
    for b in &boxes {
        if b.0 < 0.0 || b.1 < 0.0 || b.2 > w || b.3 > h {
            out.push(format!(
                "`{}` ({:.0}..{:.0} × {:.0}..{:.0}) leaves the {w} × {h} canvas",
                b.4, b.0, b.2, b.1, b.3
            ));
        }
    }
    for (i, a) in boxes.iter().enumerate() {
        for b in &boxes[i + 1..] {
            if a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3 {
                out.push(format!("`{}` overlaps `{}`", a.4, b.4));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_check_finds_text_off_the_canvas_and_text_on_text() {
        let t = |x: f64, y: f64, anchor: &'static str, text: &str| Prim::Text {
            x,
            y,
            size: 8.0,
            anchor,
            text: text.into(),
        };
        // 5 characters are 40 px wide and 8 high.
        assert!(
            layout_problems(100.0, 20.0, &[t(10.0, 2.0, "start", "abcde"), t(60.0, 2.0, "start", "fghij")]).is_empty()
        );
        let off = layout_problems(100.0, 20.0, &[t(70.0, 2.0, "start", "abcde")]);
        assert!(off.len() == 1 && off[0].contains("leaves"), "{off:?}");
        assert_eq!(layout_problems(100.0, 20.0, &[t(30.0, 2.0, "end", "abcde")]).len(), 1);
        let on = layout_problems(100.0, 30.0, &[t(10.0, 2.0, "start", "abcde"), t(45.0, 6.0, "start", "fg")]);
        assert!(on.len() == 1 && on[0].contains("overlaps"), "{on:?}");
        assert!(
            layout_problems(100.0, 30.0, &[t(10.0, 2.0, "start", "abcde"), t(10.0, 10.0, "start", "fg")]).is_empty()
        );
    }
}
