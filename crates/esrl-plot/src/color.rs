//! Colours: fixed map colours and a perceptual colour scale for heat maps.

/// An sRGB colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    /// `#rrggbb` for SVG.
    pub fn hex(self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }
}

/// Wall cells.
pub const WALL: Rgb = Rgb(110, 110, 110);
/// Free cells.
pub const FREE: Rgb = Rgb(245, 245, 240);
/// Start cells.
pub const START: Rgb = Rgb(150, 190, 240);
/// Goal cells.
pub const GOAL: Rgb = Rgb(60, 170, 80);
/// Drivable non-initial cells.
pub const INNER: Rgb = Rgb(215, 215, 205);
/// Selected-region marking.
pub const SELECTED: Rgb = Rgb(240, 200, 40);
/// Outline of selected regions on heat maps (contrasts with the whole colour scale).
pub const OUTLINE: Rgb = Rgb(235, 40, 40);
/// Text and outlines.
pub const INK: Rgb = Rgb(20, 20, 20);
/// Background.
pub const PAPER: Rgb = Rgb(255, 255, 255);

/// Viridis-like scale sampled at 9 points (from matplotlib's viridis), linearly interpolated.
const SCALE: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (71, 45, 123),
    (59, 82, 139),
    (44, 114, 142),
    (33, 145, 140),
    (40, 174, 128),
    (94, 201, 98),
    (170, 220, 50),
    (253, 231, 37),
];

/// Diverging blue–white–red scale sampled at 9 points (matplotlib's RdBu reversed), for
/// differences: blue below zero, white at zero, red above.
const DIVERGING: [(u8, u8, u8); 9] = [
    (33, 102, 172),
    (67, 147, 195),
    (146, 197, 222),
    (209, 229, 240),
    (247, 247, 247),
    (253, 219, 199),
    (244, 165, 130),
    (214, 96, 77),
    (178, 24, 43),
];

/// Colour of `t` in [0, 1] (clamped) on the heat-map scale: dark purple (low) to yellow (high).
pub fn scale(t: f64) -> Rgb {
    sample(&SCALE, t)
}

/// Colour of `t` in [0, 1] (clamped) on the diverging scale: blue (0), white (0.5), red (1).
pub fn diverging(t: f64) -> Rgb {
    sample(&DIVERGING, if t.is_nan() { 0.5 } else { t })
}

/// Linear interpolation between the samples of a scale.
fn sample(points: &[(u8, u8, u8)], t: f64) -> Rgb {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let pos = t * (points.len() - 1) as f64;
    let i = (pos.floor() as usize).min(points.len() - 2);
    let f = pos - i as f64;
    let lerp = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * f).round() as u8;
    let (a, b) = (points[i], points[i + 1]);
    Rgb(lerp(a.0, b.0), lerp(a.1, b.1), lerp(a.2, b.2))
}
