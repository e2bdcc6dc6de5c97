//! The 11 per-cell map features of the Racetrack observation: 8 wall distances and the goal offset.

use crate::grid::{Cell, GridLayout};

/// Direction offsets (row, col) of the 8 wall-distance features, in order d0..d7.
pub const DIRECTIONS: [(i64, i64); 8] = [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)];

/// `[d0..d7, gdx, gdy, gdist]` for every cell, row-major (wall cells included).
///
/// Linear in the number of cells (a 4096 × 4096 map takes well under a second): a wall
/// distance is 1 plus the neighbour's in the same direction when that neighbour is passable,
/// so each direction is one sweep; the nearest goal (Manhattan distance, ties to the first goal
/// in row-major order) is a separable distance transform, first along each row, then along each
/// column, comparing (distance, goal index) pairs. Both give the same numbers as walking every
/// ray and comparing every goal ([`cell_features_naive`], kept as the test reference).
pub fn cell_features(layout: &GridLayout) -> Vec<[f32; 11]> {
    let (h, w) = (layout.height, layout.width);
    let mut out = vec![[0f32; 11]; h * w];
    let passable = |r: i64, c: i64| layout.get(r, c).is_some_and(Cell::is_passable);
    for (k, &(dr, dc)) in DIRECTIONS.iter().enumerate() {
        // Visit cells so that the neighbour (r + dr, c + dc) is always done first.
        let rows: Vec<i64> = if dr > 0 { (0..h as i64).rev().collect() } else { (0..h as i64).collect() };
        let cols: Vec<i64> = if dc > 0 { (0..w as i64).rev().collect() } else { (0..w as i64).collect() };
        for &r in &rows {
            for &c in &cols {
                let (nr, nc) = (r + dr, c + dc);
                let d = if passable(nr, nc) { out[nr as usize * w + nc as usize][k] + 1.0 } else { 1.0 };
                out[r as usize * w + c as usize][k] = d;
            }
        }
    }
    // Per cell: (distance, goal index) of the nearest goal, u64::MAX when there is none.
    const NONE: (u64, u64) = (u64::MAX, u64::MAX);
    let step = |(d, g): (u64, u64)| if d == u64::MAX { NONE } else { (d + 1, g) };
    // Along each row: the nearest goal of that row.
    let mut row_best = vec![NONE; h * w];
    for r in 0..h {
        let line = &mut row_best[r * w..(r + 1) * w];
        for (c, v) in line.iter_mut().enumerate() {
            if layout.cells[r * w + c] == Cell::Goal {
                *v = (0, (r * w + c) as u64);
            }
        }
        for c in 1..w {
            line[c] = line[c].min(step(line[c - 1]));
        }
        for c in (0..w.saturating_sub(1)).rev() {
            line[c] = line[c].min(step(line[c + 1]));
        }
    }
    // Along each column, over the rows' nearest goals.
    let mut best = row_best.clone();
    for c in 0..w {
        for r in 1..h {
            best[r * w + c] = best[r * w + c].min(step(best[(r - 1) * w + c]));
        }
        for r in (0..h.saturating_sub(1)).rev() {
            best[r * w + c] = best[r * w + c].min(step(best[(r + 1) * w + c]));
        }
    }
    for (i, f) in out.iter_mut().enumerate() {
        let (d, g) = best[i];
        if d == u64::MAX {
            f[8] = 0.0;
            f[9] = 0.0;
            f[10] = i64::MAX as f32;
        } else {
            let (r, c) = ((i / w) as i64, (i % w) as i64);
            let (gr, gc) = ((g as usize / w) as i64, (g as usize % w) as i64);
            f[8] = (gr - r) as f32;
            f[9] = (gc - c) as f32;
            f[10] = d as f32;
        }
    }
    out
}

/// The features computed the direct way: walk every ray, compare every goal (quadratic; the
/// reference [`cell_features`] is tested against).
#[cfg(test)]
fn cell_features_naive(layout: &GridLayout) -> Vec<[f32; 11]> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn linear_features_equal_the_direct_computation(
            h in 1usize..14, w in 1usize..14, cells in proptest::collection::vec(0u8..10, 196)
        ) {
            let cells: Vec<Cell> = (0..h * w)
                .map(|i| match cells[i] {
                    0..=2 => Cell::Wall,
                    3 => Cell::Goal,
                    4 => Cell::Start,
                    5 => Cell::Inner,
                    _ => Cell::Free,
                })
                .collect();
            let layout = GridLayout { height: h, width: w, cells };
            prop_assert_eq!(cell_features(&layout), cell_features_naive(&layout));
        }
    }

    #[test]
    fn shipped_maps_get_the_same_features_both_ways() {
        for m in crate::racetrack::maps::BUILTIN_MAPS {
            let t = crate::racetrack::Racetrack::load(m.name, None).unwrap();
            assert_eq!(cell_features(&t.layout), cell_features_naive(&t.layout), "{}", m.name);
        }
    }
}
