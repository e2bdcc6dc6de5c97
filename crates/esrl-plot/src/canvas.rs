//! A small RGB raster with rectangles, outlines and 8x8 bitmap text, encoded as PNG.

use crate::color::Rgb;
use font8x8::UnicodeFonts;

/// An RGB image in memory.
#[derive(Clone, Debug)]
pub struct Canvas {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    data: Vec<u8>,
}

impl Canvas {
    /// A canvas filled with `bg`.
    pub fn new(width: usize, height: usize, bg: Rgb) -> Self {
        let mut data = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            data.extend_from_slice(&[bg.0, bg.1, bg.2]);
        }
        Canvas { width, height, data }
    }

    /// The colour at `(x, y)`.
    pub fn pixel(&self, x: usize, y: usize) -> Rgb {
        let i = (y * self.width + x) * 3;
        Rgb(self.data[i], self.data[i + 1], self.data[i + 2])
    }

    /// Sets one pixel (ignored off the canvas).
    #[inline]
    pub fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = (y as usize * self.width + x as usize) * 3;
            self.data[i..i + 3].copy_from_slice(&[c.0, c.1, c.2]);
        }
    }

    /// Fills the rectangle with top-left `(x, y)` and size `w` x `h`.
    pub fn fill_rect(&mut self, x: i64, y: i64, w: i64, h: i64, c: Rgb) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.set(xx, yy, c);
            }
        }
    }

    /// Draws a rectangle outline of thickness `t` inside the given box.
    pub fn stroke_rect(&mut self, x: i64, y: i64, w: i64, h: i64, t: i64, c: Rgb) {
        self.fill_rect(x, y, w, t, c);
        self.fill_rect(x, y + h - t, w, t, c);
        self.fill_rect(x, y, t, h, c);
        self.fill_rect(x + w - t, y, t, h, c);
    }

    /// A straight line from `(x0, y0)` to `(x1, y1)`, one pixel wide (every pixel of the
    /// longer axis set once).
    pub fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: Rgb) {
        let steps = (x1 - x0).abs().max((y1 - y0).abs()).ceil().max(1.0) as i64;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            self.set((x0 + t * (x1 - x0)).round() as i64, (y0 + t * (y1 - y0)).round() as i64, c);
        }
    }

    /// Width in pixels of `text` at `scale`.
    pub fn text_width(text: &str, scale: i64) -> i64 {
        text.chars().count() as i64 * 8 * scale
    }

    /// Draws `text` with its top-left corner at `(x, y)`, each font pixel `scale` pixels wide.
    pub fn text(&mut self, x: i64, y: i64, text: &str, scale: i64, c: Rgb) {
        for (k, ch) in text.chars().enumerate() {
            // Typographic characters the 8x8 font lacks, drawn as their ASCII relatives.
            let ch = match ch {
                '–' | '—' | '−' => '-',
                '·' => '.',
                '×' => 'x',
                c => c,
            };
            let glyph = font8x8::BASIC_FONTS
                .get(ch)
                .or_else(|| font8x8::GREEK_FONTS.get(ch))
                .or_else(|| font8x8::BASIC_FONTS.get('?'))
                .unwrap_or([0; 8]);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        let px = x + (k as i64 * 8 + col) * scale;
                        let py = y + row as i64 * scale;
                        self.fill_rect(px, py, scale, scale, c);
                    }
                }
            }
        }
    }

    /// Encodes the canvas as a PNG file.
    pub fn to_png(&self) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().expect("PNG header to memory");
            w.write_image_data(&self.data).expect("PNG data to memory");
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips_through_the_decoder() {
        let mut c = Canvas::new(5, 4, Rgb(1, 2, 3));
        c.fill_rect(1, 1, 2, 2, Rgb(200, 100, 50));
        let bytes = c.to_png();
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (5, 4));
        assert_eq!(&buf[0..3], &[1, 2, 3]);
        let i = (5 + 1) * 3;
        assert_eq!(&buf[i..i + 3], &[200, 100, 50]);
    }

    #[test]
    fn text_sets_pixels_of_the_glyph() {
        let mut c = Canvas::new(16, 8, Rgb(255, 255, 255));
        c.text(0, 0, "|", 1, Rgb(0, 0, 0));
        let dark =
            (0..8).flat_map(|y| (0..16).map(move |x| (x, y))).filter(|&(x, y)| c.pixel(x, y) == Rgb(0, 0, 0)).count();
        assert!(dark >= 6, "a vertical bar has at least 6 pixels, got {dark}");
    }

    #[test]
    fn typographic_dashes_are_drawn_as_hyphens_not_question_marks() {
        let draw = |t: &str| {
            let mut c = Canvas::new(8, 8, Rgb(255, 255, 255));
            c.text(0, 0, t, 1, Rgb(0, 0, 0));
            (0..64).map(|i| c.pixel(i % 8, i / 8)).collect::<Vec<_>>()
        };
        assert_eq!(draw("–"), draw("-"));
        assert_ne!(draw("-"), draw("?"));
        assert_ne!(draw("κ"), draw("?"), "Greek letters have their own glyphs");
    }
}
