//! Grid layouts shared by the grid benchmarks: cell kinds, dimensions, selected-region overlays.

use std::fmt;

/// What a grid cell is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Cell {
    /// Blocked.
    Wall,
    /// Drivable / walkable.
    Free,
    /// A start cell (also free).
    Start,
    /// A goal cell (terminal, won).
    Goal,
    /// Drivable but neither terminal nor an initial cell (Racetrack `i`).
    Inner,
}

impl Cell {
    /// Anything but a wall.
    pub fn is_passable(self) -> bool {
        self != Cell::Wall
    }
}

/// A rectangular grid of cells, row-major, row 0 at the top.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GridLayout {
    /// Number of rows.
    pub height: usize,
    /// Number of columns.
    pub width: usize,
    /// `height * width` cells, row-major.
    pub cells: Vec<Cell>,
}

impl GridLayout {
    /// The cell at `(row, col)`; `None` off the grid.
    #[inline]
    pub fn get(&self, row: i64, col: i64) -> Option<Cell> {
        if row < 0 || col < 0 || row as usize >= self.height || col as usize >= self.width {
            None
        } else {
            Some(self.cells[row as usize * self.width + col as usize])
        }
    }
}

/// An error in a selected-region overlay file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OverlayError {
    /// The file (or source name).
    pub file: String,
    /// 1-based line, 0 if the whole file.
    pub line: usize,
    /// What is wrong and how to fix it.
    pub message: String,
}

impl fmt::Display for OverlayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line > 0 {
            write!(f, "{}:{}: {}", self.file, self.line, self.message)
        } else {
            write!(f, "{}: {}", self.file, self.message)
        }
    }
}

impl std::error::Error for OverlayError {}

/// Parses a selected-region overlay: the map's shape, one character per cell, `#` for a
/// selected cell, anything else for not selected. An optional first line `dim: H W` is
/// skipped. Returns, per region cell, whether it is selected.
pub fn parse_overlay(
    file: &str,
    text: &str,
    layout: &GridLayout,
    region_cells: &[(u16, u16)],
) -> Result<Vec<bool>, OverlayError> {
    let mut lines: Vec<&str> = text.lines().map(|l| l.trim_end()).collect();
    if lines.first().is_some_and(|l| l.starts_with("dim:")) {
        lines.remove(0);
    }
    while lines.last().is_some_and(|l| l.is_empty()) {
        lines.pop();
    }
    let err = |line: usize, message: String| OverlayError { file: file.to_string(), line, message };
    if lines.len() != layout.height {
        return Err(err(
            0,
            format!(
                "has {} rows but the map has {} rows; draw the map's {}x{} shape with '#' on selected cells",
                lines.len(),
                layout.height,
                layout.height,
                layout.width
            ),
        ));
    }
    let mut grid = vec![false; layout.height * layout.width];
    for (r, l) in lines.iter().enumerate() {
        let n = l.chars().count();
        if n > layout.width {
            return Err(err(r + 1, format!("row has {n} characters, the map is {} wide", layout.width)));
        }
        for (c, ch) in l.chars().enumerate() {
            grid[r * layout.width + c] = ch == '#';
        }
    }
    Ok(region_cells.iter().map(|&(r, c)| grid[r as usize * layout.width + c as usize]).collect())
}
