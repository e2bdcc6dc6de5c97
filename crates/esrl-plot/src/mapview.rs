//! Map pictures and heat maps: a grid layout, optionally one value per region, selected
//! regions marked, a title and a colour bar. One list of drawing primitives is rendered to
//! both PNG and SVG, so the two files always show the same picture.

use crate::color;
use crate::draw::{wrap, Prim};
use esrl_env::{Cell, GridLayout};

/// Values to colour the regions by.
#[derive(Clone, Debug)]
pub struct HeatValues {
    /// One value per region (NaN: no value, drawn as a free cell).
    pub values: Vec<f64>,
    /// Value at the bottom of the colour scale.
    pub lo: f64,
    /// Value at the top of the colour scale.
    pub hi: f64,
    /// What the values are, with unit (e.g. "goal probability").
    pub label: String,
    /// A difference around zero: the blue–white–red scale (use `lo = −hi`); else the
    /// sequential purple–yellow one.
    pub diverging: bool,
}

impl HeatValues {
    /// The colour of `v` on this scale.
    fn colour(&self, v: f64) -> color::Rgb {
        let t = if self.hi > self.lo { (v - self.lo) / (self.hi - self.lo) } else { 0.5 };
        if self.diverging {
            color::diverging(t)
        } else {
            color::scale(t)
        }
    }

    /// The outline of selected regions: red on the sequential scale, black on the diverging
    /// one (whose top end is red).
    fn outline(&self) -> color::Rgb {
        if self.diverging {
            color::INK
        } else {
            color::OUTLINE
        }
    }
}

/// A picture of a grid map.
#[derive(Clone, Debug)]
pub struct MapPicture<'a> {
    /// The grid.
    pub layout: &'a GridLayout,
    /// The cell of each region.
    pub region_cells: &'a [(u16, u16)],
    /// Selected regions (filled yellow on a plain map, outlined on a heat map).
    pub selected: Option<&'a [bool]>,
    /// Per-region values; `None` draws the plain map.
    pub heat: Option<HeatValues>,
    /// Title line(s); lines longer than 64 characters are wrapped between words.
    pub title: Vec<String>,
}

/// Title lines longer than this are broken between words.
const TITLE_CHARS: usize = 64;

/// Where a picture's parts go: pixels per cell and the grid's top-left corner.
struct Geometry {
    cell: f64,
    margin: f64,
    grid_x: f64,
    grid_y: f64,
    /// Grid height and width in cells.
    h: f64,
    w: f64,
}

impl MapPicture<'_> {
    /// The whole picture: width, height and the drawing primitives in painting order
    /// (title, cells, selection outlines, then the colour bar or the legend).
    fn primitives(&self) -> (f64, f64, Vec<Prim>) {
        let title: Vec<String> = self.title.iter().flat_map(|t| wrap(t, TITLE_CHARS)).collect();
        let (h, w) = (self.layout.height as f64, self.layout.width as f64);
        // 6 to 44 px per cell up to 120 cells across; larger grids shrink to 1 px per cell.
        let cell = (720.0 / h.max(w)).clamp(1.0, 44.0).floor();
        let margin = 12.0;
        let text = 16.0;
        let title_h = title.len() as f64 * (text + 6.0) + 4.0;
        let bar_w = if self.heat.is_some() { 110.0 } else { 0.0 };
        let legend_h = if self.heat.is_none() { 30.0 } else { 0.0 };
        let g = Geometry { cell, margin, grid_x: margin, grid_y: margin + title_h, h, w };
        let width = (margin * 2.0 + w * cell + bar_w)
            .max(title.iter().map(|t| t.chars().count() as f64 * 8.0 * 2.0).fold(0.0, f64::max) + 2.0 * margin);
        let label_lines = self.heat.as_ref().map(|hv| hv.label.split_whitespace().count()).unwrap_or(0) as f64;
        let legend_top = g.grid_y + (h * cell).max(120.0) + 6.0 + label_lines * 10.0 + 6.0;
        let bar_bottom = legend_top + heat_legend_rows(self.selected.is_some()) * 16.0;
        let height =
            (g.grid_y + h * cell + legend_h + if self.heat.is_some() { 0.0 } else { 10.0 }).max(bar_bottom) + margin;
        let mut p = Vec::new();
        for (i, t) in title.iter().enumerate() {
            p.push(Prim::Text {
                x: margin,
                y: margin + i as f64 * (text + 6.0),
                size: text,
                anchor: "start",
                text: t.clone(),
            });
        }
        self.cells(&g, &mut p);
        match &self.heat {
            Some(hv) => {
                self.selection_outlines(&g, &mut p);
                color_bar(hv, &g, &mut p);
                heat_legend(hv, self.selected.is_some(), g.grid_x + g.w * g.cell + 20.0, legend_top, &mut p);
            }
            None => self.legend(&g, &mut p),
        }
        (width.max(margin * 2.0 + 400.0).ceil(), height.ceil(), p)
    }

    fn is_selected(&self, k: usize) -> bool {
        self.selected.is_some_and(|s| k != usize::MAX && s[k])
    }

    /// One rectangle per cell: its heat value, else selected, else its kind's colour.
    fn cells(&self, g: &Geometry, p: &mut Vec<Prim>) {
        let mut region_of = vec![usize::MAX; self.layout.cells.len()];
        for (k, &(r, c)) in self.region_cells.iter().enumerate() {
            region_of[r as usize * self.layout.width + c as usize] = k;
        }
        for r in 0..self.layout.height {
            for c in 0..self.layout.width {
                let idx = r * self.layout.width + c;
                let k = region_of[idx];
                let (x, y) = (g.grid_x + c as f64 * g.cell, g.grid_y + r as f64 * g.cell);
                let base = match self.layout.cells[idx] {
                    Cell::Wall => color::WALL,
                    Cell::Free => color::FREE,
                    Cell::Start => color::START,
                    Cell::Goal => color::GOAL,
                    Cell::Inner => color::INNER,
                };
                let (fill, tip) = match (&self.heat, k) {
                    (Some(hv), k) if k != usize::MAX && !hv.values[k].is_nan() => {
                        let v = hv.values[k];
                        (hv.colour(v), Some(format!("x={r} y={c}: {v:.4}")))
                    }
                    _ if self.heat.is_none() && self.is_selected(k) => {
                        (color::SELECTED, Some(format!("x={r} y={c} (selected)")))
                    }
                    // On a heat map a goal must not read as a value: a pattern no scale has.
                    (Some(_), _) if self.layout.cells[idx] == Cell::Goal => {
                        goal_pattern(x, y, g.cell, p);
                        continue;
                    }
                    _ => (base, None),
                };
                p.push(Prim::Rect { x, y, w: g.cell, h: g.cell, fill, tip });
            }
        }
    }

    /// On a heat map, selected regions are outlined.
    fn selection_outlines(&self, g: &Geometry, p: &mut Vec<Prim>) {
        let outline = self.heat.as_ref().map_or(color::OUTLINE, HeatValues::outline);
        for (k, &(r, c)) in self.region_cells.iter().enumerate() {
            if self.is_selected(k) {
                let (x, y) = (g.grid_x + c as f64 * g.cell, g.grid_y + r as f64 * g.cell);
                p.push(Prim::Outline {
                    x,
                    y,
                    w: g.cell,
                    h: g.cell,
                    color: outline,
                    width: (g.cell / 8.0).max(1.0).floor(),
                });
            }
        }
    }

    /// Without heat values: the colours' legend under the grid.
    fn legend(&self, g: &Geometry, p: &mut Vec<Prim>) {
        let ly = g.grid_y + g.h * g.cell + 12.0;
        let mut lx = g.margin;
        let mut items =
            vec![("wall", color::WALL), ("free", color::FREE), ("start", color::START), ("goal", color::GOAL)];
        if self.selected.is_some() {
            items.push(("selected", color::SELECTED));
        }
        for (name, c) in items {
            p.push(Prim::Rect { x: lx, y: ly, w: 12.0, h: 12.0, fill: c, tip: None });
            p.push(Prim::Outline { x: lx, y: ly, w: 12.0, h: 12.0, color: color::INK, width: 1.0 });
            p.push(Prim::Text { x: lx + 16.0, y: ly + 2.0, size: 8.0, anchor: "start", text: name.to_string() });
            lx += 16.0 + name.len() as f64 * 8.0 + 14.0;
        }
    }

    crate::draw::figure_outputs!();
}

/// The letter of panel `i`: a, b, ..., z, then aa, ab, ...
fn panel_letter(i: usize) -> String {
    let letter = |k: usize| char::from(b'a' + (k % 26) as u8);
    if i < 26 {
        letter(i).to_string()
    } else {
        format!("{}{}", letter(i / 26 - 1), letter(i))
    }
}

/// Rows of [`heat_legend`].
fn heat_legend_rows(selected: bool) -> f64 {
    if selected {
        3.0
    } else {
        2.0
    }
}

/// On a heat map: what the marks that are not values mean, from `top` down at `x`: goal
/// cells, walls, and (with `selected`) the selected regions' outline.
fn heat_legend(hv: &HeatValues, selected: bool, x: f64, top: f64, p: &mut Vec<Prim>) {
    let mut y = top;
    let mut item = |p: &mut Vec<Prim>, name: &str, draw: &dyn Fn(&mut Vec<Prim>, f64)| {
        draw(p, y);
        p.push(Prim::Text { x: x + 16.0, y: y + 2.0, size: 8.0, anchor: "start", text: name.to_string() });
        y += 16.0;
    };
    item(p, "goal", &|p, y| goal_pattern(x, y, 12.0, p));
    item(p, "wall", &|p, y| p.push(Prim::Rect { x, y, w: 12.0, h: 12.0, fill: color::WALL, tip: None }));
    if selected {
        let outline = hv.outline();
        item(p, "selected", &|p, y| p.push(Prim::Outline { x, y, w: 12.0, h: 12.0, color: outline, width: 2.0 }));
    }
}

/// A goal cell on a heat map: ink and paper in a 2 × 2 check (ink alone below 4 px).
fn goal_pattern(x: f64, y: f64, size: f64, p: &mut Vec<Prim>) {
    if size < 4.0 {
        p.push(Prim::Rect { x, y, w: size, h: size, fill: color::INK, tip: None });
        return;
    }
    let half = (size / 2.0).floor();
    p.push(Prim::Rect { x, y, w: size, h: size, fill: color::PAPER, tip: Some("goal".into()) });
    p.push(Prim::Rect { x, y, w: half, h: half, fill: color::INK, tip: None });
    p.push(Prim::Rect { x: x + half, y: y + half, w: size - half, h: size - half, fill: color::INK, tip: None });
}

/// The colour bar right of the grid: the scale from `hi` (top) to `lo`, with three values
/// and the label under it, one word a line.
fn color_bar(hv: &HeatValues, g: &Geometry, p: &mut Vec<Prim>) {
    let bx = g.grid_x + g.w * g.cell + 20.0;
    let bh = (g.h * g.cell).max(120.0);
    let grid_y = g.grid_y;
    let steps = 64;
    for s in 0..steps {
        let t = 1.0 - (s as f64 + 0.5) / steps as f64;
        let y = grid_y + s as f64 * bh / steps as f64;
        let fill = hv.colour(hv.lo + t * (hv.hi - hv.lo));
        p.push(Prim::Rect { x: bx, y, w: 18.0, h: (bh / steps as f64).ceil(), fill, tip: None });
    }
    p.push(Prim::Outline { x: bx, y: grid_y, w: 18.0, h: bh, color: color::INK, width: 1.0 });
    // Labels at the 1-2-5 ticks inside the scale (the scale itself is the data's).
    let ticks = crate::axis::nice_ticks(hv.lo, hv.hi, 7);
    let span = hv.hi - hv.lo;
    for &v in &ticks.values {
        if span <= 0.0 || v < hv.lo - 1e-9 * span.abs() || v > hv.hi + 1e-9 * span.abs() {
            continue;
        }
        let y = grid_y + bh * (hv.hi - v) / span;
        p.push(Prim::Rect { x: bx + 18.0, y, w: 4.0, h: 1.0, fill: color::INK, tip: None });
        let text = crate::axis::tick_label(v, ticks.step);
        p.push(Prim::Text { x: bx + 24.0, y: y - 4.0, size: 8.0, anchor: "start", text });
    }
    if span <= 0.0 {
        let text = crate::axis::tick_label(hv.lo, ticks.step);
        p.push(Prim::Text { x: bx + 24.0, y: grid_y + bh / 2.0 - 4.0, size: 8.0, anchor: "start", text });
    }
    for (i, word) in hv.label.split_whitespace().enumerate() {
        p.push(Prim::Text {
            x: bx,
            y: grid_y + bh + 6.0 + i as f64 * 10.0,
            size: 8.0,
            anchor: "start",
            text: word.to_string(),
        });
    }
}

/// One panel of a [`MapPanels`] figure: its caption and one value per region.
#[derive(Clone, Debug)]
pub struct Panel {
    /// Caption above the grid (e.g. "EID^G_DQN, mean of 8 seeds").
    pub caption: String,
    /// One value per region (NaN: no value).
    pub values: Vec<f64>,
}

/// Several heat maps of one grid side by side, up to three a row, on one colour scale with
/// one colour bar: a figure's panels, one per variant, as the paper draws them.
#[derive(Clone, Debug)]
pub struct MapPanels<'a> {
    /// The grid.
    pub layout: &'a GridLayout,
    /// The cell of each region.
    pub region_cells: &'a [(u16, u16)],
    /// Selected regions, outlined on every panel.
    pub selected: Option<&'a [bool]>,
    /// The panels, in reading order.
    pub panels: Vec<Panel>,
    /// The common scale (its `values` are ignored: each panel brings its own).
    pub scale: HeatValues,
    /// Title line(s) over all panels.
    pub title: Vec<String>,
}

/// Panels in a row of a [`MapPanels`] figure.
const PANELS_PER_ROW: usize = 3;

impl MapPanels<'_> {
    fn primitives(&self) -> (f64, f64, Vec<Prim>) {
        let title: Vec<String> = self.title.iter().flat_map(|t| wrap(t, TITLE_CHARS * 2)).collect();
        let (h, w) = (self.layout.height as f64, self.layout.width as f64);
        let cell = (300.0 / h.max(w)).clamp(1.0, 24.0).floor();
        let (margin, gap, caption_h) = (12.0, 18.0, 16.0);
        let title_h = title.len() as f64 * 22.0 + 4.0;
        let n = self.panels.len().max(1);
        let cols = n.min(PANELS_PER_ROW);
        let rows = n.div_ceil(cols);
        let (pw, ph) = (w * cell, h * cell);
        let grids_w = cols as f64 * (pw + gap) - gap;
        let mut p = Vec::new();
        for (i, t) in title.iter().enumerate() {
            p.push(Prim::Text { x: margin, y: margin + i as f64 * 22.0, size: 16.0, anchor: "start", text: t.clone() });
        }
        let grid_at = |i: usize| {
            let (row, col) = ((i / cols) as f64, (i % cols) as f64);
            Geometry {
                cell,
                margin,
                grid_x: margin + col * (pw + gap),
                grid_y: margin + title_h + row * (caption_h + ph + gap) + caption_h,
                h,
                w,
            }
        };
        // Each caption after its panel letter, (a), (b), ...; one caption size for all panels:
        // large where every caption fits its panel.
        let captions: Vec<String> =
            self.panels.iter().enumerate().map(|(i, q)| format!("({}) {}", panel_letter(i), q.caption)).collect();
        let size = if captions.iter().all(|c| c.chars().count() as f64 * 16.0 <= pw) { 16.0 } else { 8.0 };
        for (i, (panel, caption)) in self.panels.iter().zip(captions).enumerate() {
            let g = grid_at(i);
            p.push(Prim::Text {
                x: g.grid_x,
                y: g.grid_y - caption_h + if size < 16.0 { 4.0 } else { 0.0 },
                size,
                anchor: "start",
                text: caption,
            });
            let pic = MapPicture {
                layout: self.layout,
                region_cells: self.region_cells,
                selected: self.selected,
                heat: Some(HeatValues { values: panel.values.clone(), ..self.scale.clone() }),
                title: Vec::new(),
            };
            pic.cells(&g, &mut p);
            pic.selection_outlines(&g, &mut p);
        }
        // The colour bar right of the first row.
        let first = grid_at(0);
        let bar = Geometry { grid_x: margin + grids_w - w * cell, ..first };
        color_bar(&self.scale, &bar, &mut p);
        let label_lines = self.scale.label.split_whitespace().count() as f64;
        let legend_top = first.grid_y + ph.max(120.0) + 6.0 + label_lines * 10.0 + 6.0;
        heat_legend(&self.scale, self.selected.is_some(), bar.grid_x + bar.w * bar.cell + 20.0, legend_top, &mut p);
        let bar_bottom = legend_top + heat_legend_rows(self.selected.is_some()) * 16.0;
        let grids_bottom = grid_at((rows - 1) * cols).grid_y + ph;
        let width = (margin * 2.0 + grids_w + 110.0)
            .max(title.iter().map(|t| t.chars().count() as f64 * 16.0).fold(0.0, f64::max) + 2.0 * margin);
        (width.ceil(), (grids_bottom.max(bar_bottom) + margin).ceil(), p)
    }

    crate::draw::figure_outputs!();
}

/// The map as terminal text: `#` wall, `.` free, `S` start, `G` goal, `i` drivable
/// non-initial, `*` selected. With `ansi`, cells are coloured.
pub fn map_text(layout: &GridLayout, region_cells: &[(u16, u16)], selected: Option<&[bool]>, ansi: bool) -> String {
    let mut sel = vec![false; layout.cells.len()];
    if let Some(s) = selected {
        for (k, &(r, c)) in region_cells.iter().enumerate() {
            sel[r as usize * layout.width + c as usize] = s[k];
        }
    }
    let mut out = String::new();
    for r in 0..layout.height {
        for c in 0..layout.width {
            let i = r * layout.width + c;
            let (ch, code) = match layout.cells[i] {
                _ if sel[i] => ('*', "30;43"),
                Cell::Wall => ('#', "90"),
                Cell::Free => ('.', "37"),
                Cell::Start => ('S', "1;34"),
                Cell::Goal => ('G', "1;32"),
                Cell::Inner => ('i', "33"),
            };
            if ansi {
                out.push_str(&format!("\x1b[{code}m{ch}\x1b[0m"));
            } else {
                out.push(ch);
            }
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> GridLayout {
        GridLayout {
            height: 2,
            width: 3,
            cells: vec![Cell::Wall, Cell::Free, Cell::Goal, Cell::Start, Cell::Free, Cell::Inner],
        }
    }

    #[test]
    fn long_title_lines_wrap_between_words() {
        assert_eq!(wrap("aa bb cc", 5), vec!["aa bb", "cc"]);
        assert_eq!(wrap("short", 64), vec!["short"]);
        let long = "word ".repeat(40);
        assert!(wrap(&long, TITLE_CHARS).iter().all(|l| l.chars().count() <= TITLE_CHARS));
        assert_eq!(wrap(&long, TITLE_CHARS).join(" "), long.trim());
    }

    #[test]
    fn text_map_uses_one_symbol_per_cell() {
        let l = layout();
        let cells = [(0u16, 1u16), (1, 0), (1, 1)];
        assert_eq!(map_text(&l, &cells, Some(&[false, false, true]), false), "#.G\nS*i\n");
    }

    #[test]
    fn heat_map_colours_regions_by_value_in_both_formats() {
        let l = layout();
        let cells = [(0u16, 1u16), (1, 0), (1, 1)];
        let pic = MapPicture {
            layout: &l,
            region_cells: &cells,
            selected: Some(&[true, false, false]),
            heat: Some(HeatValues {
                values: vec![0.0, 1.0, f64::NAN],
                lo: 0.0,
                hi: 1.0,
                label: "goal probability".into(),
                diverging: false,
            }),
            title: vec!["test".into()],
        };
        let svg = pic.to_svg();
        assert!(svg.contains(&color::scale(0.0).hex()));
        assert!(svg.contains(&color::scale(1.0).hex()));
        assert!(svg.contains("x=0 y=1: 0.0000"));
        assert!(svg.contains(&format!("stroke=\"{}\"", color::OUTLINE.hex())));
        let png = pic.to_png();
        assert_eq!(&png[1..4], b"PNG");
    }

    #[test]
    fn the_diverging_scale_is_white_at_zero_and_blue_below_red_above() {
        assert_eq!(color::diverging(0.5), color::Rgb(247, 247, 247));
        let (lo, hi) = (color::diverging(0.0), color::diverging(1.0));
        assert!(lo.2 > lo.0 && hi.0 > hi.2, "{lo:?} {hi:?}");
        let hv = HeatValues { values: vec![], lo: -2.0, hi: 2.0, label: "d".into(), diverging: true };
        assert_eq!(hv.colour(0.0), color::diverging(0.5));
        assert_eq!(hv.colour(-2.0), lo);
        assert_eq!(hv.colour(5.0), hi, "values beyond the scale take its end");
    }

    #[test]
    fn panels_share_one_scale_and_one_colour_bar() {
        let l = layout();
        let cells = [(0u16, 1u16), (1, 0), (1, 1)];
        let panel = |caption: &str, values: Vec<f64>| Panel { caption: caption.into(), values };
        let figure = MapPanels {
            layout: &l,
            region_cells: &cells,
            selected: Some(&[true, false, false]),
            panels: (0..4).map(|i| panel(&format!("variant {i}"), vec![-1.0, 0.0, i as f64 / 3.0])).collect(),
            scale: HeatValues { values: vec![], lo: -1.0, hi: 1.0, label: "difference".into(), diverging: true },
            title: vec!["Fig. 5".into()],
        };
        let svg = figure.to_svg();
        for (i, letter) in ["a", "b", "c", "d"].iter().enumerate() {
            assert!(svg.contains(&format!("({letter}) variant {i}")), "every caption is drawn after its letter");
        }
        assert_eq!(
            (panel_letter(25).as_str(), panel_letter(26).as_str(), panel_letter(27).as_str()),
            ("z", "aa", "ab")
        );
        // −1 and 0 on one scale in every panel; the third region of panel 3 is +1, the top.
        assert!(svg.matches(&format!("fill=\"{}\"", color::diverging(0.5).hex())).count() >= 4);
        assert!(svg.contains("x=1 y=1: 1.0000") && svg.contains(&color::diverging(1.0).hex()));
        // One colour bar: its 64 steps once, not once per panel.
        let steps = svg.matches("height=\"").count();
        let one_bar = MapPanels { panels: figure.panels[..1].to_vec(), ..figure.clone() }.to_svg();
        // Three more panels: each its cells (a goal cell as its check of three rectangles) and
        // one selection outline, no further bar.
        let goals = l.cells.iter().filter(|c| **c == Cell::Goal).count();
        assert!(goals > 0);
        assert_eq!(steps - one_bar.matches("height=\"").count(), 3 * (l.cells.len() + 2 * goals + 1));
        // The goal is no colour of the scale, and the legend names it, the walls and the outline.
        assert!(svg.contains("<title>goal</title>"), "{svg}");
        for name in [">goal<", ">wall<", ">selected<"] {
            assert!(svg.contains(name), "{name} missing from the legend");
        }
        // Seven panels take three rows of at most three (this tiny grid's first two rows fit
        // beside the colour bar).
        let seven = MapPanels { panels: figure.panels.iter().cycle().take(7).cloned().collect(), ..figure.clone() };
        let (w7, h7, _) = seven.primitives();
        let three = MapPanels { panels: figure.panels[..3].to_vec(), ..figure.clone() };
        let (w3, h3, _) = three.primitives();
        assert!(w7 == w3 && h7 > h3, "{w7}x{h7} vs {w3}x{h3}");
        assert_eq!(&figure.to_png()[1..4], b"PNG");
    }
}
