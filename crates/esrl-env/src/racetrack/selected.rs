//! Selected regions ("dead-end streets"): cells whose backtrack depth is at least 2.
//!
//! `M(c)` is the Manhattan distance to the nearest goal; the backtrack depth `B(c)` is the
//! smallest `t` such that a 4-neighbour path of passable cells leads from `c` to a goal with
//! `M(p) <= M(c) + t` on every cell. This is a bottleneck (minimax) path problem: the least
//! possible maximum of `M` along a path to a goal, minus `M(c)`. It is solved by a Dijkstra
//! search from the goal cells with the path's maximum as cost.

use crate::grid::{Cell, GridLayout};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Backtrack depth per cell, row-major; `None` for walls and cells that cannot reach a goal.
pub fn backtrack_depths(layout: &GridLayout) -> Vec<Option<u32>> {
    let (h, w) = (layout.height, layout.width);
    let goals: Vec<(i64, i64)> =
        (0..h * w).filter(|&i| layout.cells[i] == Cell::Goal).map(|i| ((i / w) as i64, (i % w) as i64)).collect();
    let manhattan: Vec<u32> = (0..h * w)
        .map(|i| {
            let (r, c) = ((i / w) as i64, (i % w) as i64);
            goals.iter().map(|&(gr, gc)| ((gr - r).abs() + (gc - c).abs()) as u32).min().unwrap_or(0)
        })
        .collect();
    let mut bottleneck = vec![u32::MAX; h * w];
    let mut heap = BinaryHeap::new();
    for &(gr, gc) in &goals {
        let i = gr as usize * w + gc as usize;
        bottleneck[i] = 0;
        heap.push(Reverse((0u32, i)));
    }
    while let Some(Reverse((b, i))) = heap.pop() {
        if b > bottleneck[i] {
            continue;
        }
        let (r, c) = ((i / w) as i64, (i % w) as i64);
        for (dr, dc) in [(-1, 0), (1, 0), (0, -1), (0, 1)] {
            let (nr, nc) = (r + dr, c + dc);
            if layout.get(nr, nc).is_some_and(Cell::is_passable) {
                let j = nr as usize * w + nc as usize;
                let nb = b.max(manhattan[j]);
                if nb < bottleneck[j] {
                    bottleneck[j] = nb;
                    heap.push(Reverse((nb, j)));
                }
            }
        }
    }
    (0..h * w)
        .map(|i| (layout.cells[i].is_passable() && bottleneck[i] != u32::MAX).then(|| bottleneck[i] - manhattan[i]))
        .collect()
}

/// Minimum backtrack depth of a selected cell.
pub const SELECTED_MIN_DEPTH: u32 = 2;
