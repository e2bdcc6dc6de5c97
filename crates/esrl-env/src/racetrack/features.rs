//! The 11 per-cell map features of the Racetrack observation: 8 wall distances and the goal offset.

use crate::grid::{Cell, GridLayout};

/// Direction offsets (row, col) of the 8 wall-distance features, in order d0..d7.
pub const DIRECTIONS: [(i64, i64); 8] = [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)];

/// `[d0..d7, gdx, gdy, gdist]` for every cell, row-major (wall cells included).
pub fn cell_features(layout: &GridLayout) -> Vec<[f32; 11]> {
    let goals: Vec<(i64, i64)> = (0..layout.height * layout.width)
        .filter(|&i| layout.cells[i] == Cell::Goal)
        .map(|i| ((i / layout.width) as i64, (i % layout.width) as i64))
        .collect();
    let mut out = Vec::with_capacity(layout.cells.len());
    for r in 0..layout.height as i64 {
        for c in 0..layout.width as i64 {
            let mut f = [0f32; 11];
            for (k, &(dr, dc)) in DIRECTIONS.iter().enumerate() {
                let mut d = 1;
                while layout.get(r + d * dr, c + d * dc).is_some_and(Cell::is_passable) {
                    d += 1;
                }
                f[k] = d as f32;
            }
            // Nearest goal by Manhattan distance, ties to the first in row-major order.
            let mut best = (i64::MAX, 0, 0);
            for &(gr, gc) in &goals {
                let m = (gr - r).abs() + (gc - c).abs();
                if m < best.0 {
                    best = (m, gr - r, gc - c);
                }
            }
            f[8] = best.1 as f32;
            f[9] = best.2 as f32;
            f[10] = best.0 as f32;
            out.push(f);
        }
    }
    out
}
