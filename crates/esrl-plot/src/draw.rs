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
    /// Text with top-left at (x, y) for `start`, top-centre for `middle`, top-right for `end`.
    Text {
        x: f64,
        y: f64,
        size: f64,
        anchor: &'static str,
        text: String,
    },
}

/// Renders primitives on a `w` x `h` PNG.
pub(crate) fn render_png(w: f64, h: f64, prims: &[Prim]) -> Vec<u8> {
    let mut c = Canvas::new(w as usize, h as usize, color::PAPER);
    for p in prims {
        match p {
            Prim::Rect { x, y, w, h, fill, .. } => c.fill_rect(*x as i64, *y as i64, *w as i64, *h as i64, *fill),
            Prim::Outline { x, y, w, h, color, width } => {
                c.stroke_rect(*x as i64, *y as i64, *w as i64, *h as i64, *width as i64, *color)
            }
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
            Prim::Text { x, y, size, anchor, text } => {
                s.text(*x, y + size * 0.85, size * 1.1, anchor, color::INK, text)
            }
        }
    }
    s.finish()
}
