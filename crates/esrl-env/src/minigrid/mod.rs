//! MiniGrid with randomly moving obstacles (the paper's second benchmark), following the
//! Farama MiniGrid `DynamicObstacles` rules (see `docs/decisions.md#minigrid-rules`):
//!
//! 1. `blocked_ahead` = the cell in front of the agent holds a wall or an obstacle, looked at
//!    before anything moves;
//! 2. each obstacle in turn moves to a uniformly random empty cell of its 3 × 3 neighbourhood
//!    (not a wall, the goal, the agent or another obstacle; a cell an earlier obstacle just
//!    left is empty); with no empty cell it stays;
//! 3. the agent turns, or moves forward if the front cell is now empty or the goal;
//! 4. the step counter increases;
//! 5. forward onto the goal: +1, terminal; forward while `blocked_ahead`: −1, terminal (crash),
//!    even if the obstacle has since moved away.
//!
//! Coordinates here are MiniGrid's: `x` = column, `y` = row. Directions: 0 east (+x),
//! 1 south (+y), 2 west (−x), 3 north (−y). Actions: 0 turn left, 1 turn right, 2 forward.
//! Farama places an obstacle by rejection sampling with 100 tries; we draw uniformly among
//! the empty cells directly (the two differ only when all 100 tries fail, probability at
//! most (8/9)^100 ≈ 8e-6 per move).

use crate::env::{Environment, RewardStructure, StateCodec, Status, TaskDefaults, Transition};
use crate::grid::{parse_overlay, Cell, GridLayout, OverlayError};
use crate::racetrack::{parse_track, ParseError};
use crate::rng::Rng;
use std::path::Path;

/// Most cells of a layout (the step keeps an occupancy bit set of this size on the stack).
pub const MAX_CELLS: usize = 4096;
/// Most obstacles a state can hold.
pub const MAX_OBSTACLES: usize = 12;

/// Moving obstacles when none are asked for (the paper's MiniGrid has 6).
pub const DEFAULT_OBSTACLES: usize = 6;
/// Number of actions.
pub const N_ACTIONS: usize = 3;
/// Turn left.
pub const LEFT: usize = 0;
/// Turn right.
pub const RIGHT: usize = 1;
/// Move forward.
pub const FORWARD: usize = 2;

/// The shipped default layout (16 × 8 zig-zag of 2-cell gaps, goal at (14, 6)).
pub const ZIGZAG: &str = include_str!("../../layouts/zigzag.track");
/// Its selected regions (cells next to the gaps, and the compartment farthest from the goal).
pub const ZIGZAG_SELECTED: &str = include_str!("../../layouts/zigzag.selected");

/// (dx, dy) of the four directions.
const DIR: [(i32, i32); 4] = [(1, 0), (0, 1), (-1, 0), (0, -1)];

/// A MiniGrid state: agent pose, obstacle positions, step counter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct MgState {
    /// Agent column.
    pub x: u8,
    /// Agent row.
    pub y: u8,
    /// Agent direction (0 east, 1 south, 2 west, 3 north).
    pub dir: u8,
    /// Number of obstacles in use.
    pub n_obstacles: u8,
    /// Steps taken (part of the observation).
    pub steps: u16,
    /// Obstacle positions (x, y); the first `n_obstacles` are used.
    pub obstacles: [(u8, u8); MAX_OBSTACLES],
}

impl MgState {
    /// The obstacles in use.
    pub fn obstacles(&self) -> &[(u8, u8)] {
        &self.obstacles[..self.n_obstacles as usize]
    }
}

impl StateCodec for MgState {
    const BYTES: usize = 6 + 2 * MAX_OBSTACLES;
    fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&[self.x, self.y, self.dir, self.n_obstacles]);
        out.extend_from_slice(&self.steps.to_le_bytes());
        for &(x, y) in &self.obstacles {
            out.extend_from_slice(&[x, y]);
        }
    }
    fn decode(b: &[u8]) -> Self {
        let mut obstacles = [(0, 0); MAX_OBSTACLES];
        for (k, o) in obstacles.iter_mut().enumerate() {
            *o = (b[6 + 2 * k], b[7 + 2 * k]);
        }
        MgState { x: b[0], y: b[1], dir: b[2], n_obstacles: b[3], steps: u16::from_le_bytes([b[4], b[5]]), obstacles }
    }
}

/// An error building a MiniGrid environment.
#[derive(Debug, thiserror::Error)]
pub enum MiniGridError {
    /// Malformed layout text.
    #[error(transparent)]
    Parse(#[from] ParseError),
    /// Malformed overlay.
    #[error(transparent)]
    Overlay(#[from] OverlayError),
    /// Layout file unreadable.
    #[error("cannot read layout file {path}: {cause}")]
    Io {
        /// Path.
        path: String,
        /// Cause.
        cause: std::io::Error,
    },
    /// Something about the layout or the parameters cannot work.
    #[error("{0}")]
    Invalid(String),
}

/// The MiniGrid environment on one layout.
#[derive(Clone, Debug)]
pub struct MiniGrid {
    name: String,
    layout: GridLayout,
    n_obstacles: usize,
    /// Walls and goal (never enterable by an obstacle) as a bit set (bit y·W + x).
    static_mask: Vec<u64>,
    /// Per cell: its in-grid 3 × 3 neighbours (row-major order of the offsets) as
    /// (cell index, x, y), so a move needs no division, and how many there are.
    neighbours: Vec<([Neighbour; 8], u8)>,
    region_cells: Vec<(u16, u16)>,
    selected: Vec<bool>,
    /// Observation of the empty grid (walls, goal, empty cells), x-major, then the step
    /// counter at 0.
    base_obs: Vec<f32>,
}

/// Object encodings of the fully observable MiniGrid observation: (type, colour, state).
const EMPTY: [f32; 3] = [1.0, 0.0, 0.0];
const WALL: [f32; 3] = [2.0, 5.0, 0.0];
const GOAL: [f32; 3] = [8.0, 1.0, 0.0];
const OBSTACLE: [f32; 3] = [6.0, 2.0, 0.0];
const AGENT_TYPE: f32 = 10.0;

/// A neighbouring cell: index y·W + x, and its coordinates.
#[derive(Clone, Copy, Debug, Default)]
struct Neighbour {
    idx: u16,
    x: u8,
    y: u8,
}

impl MiniGrid {
    /// The entries where a state's observation departs from the base (the empty grid, step 0),
    /// each index once: the obstacles, the agent (over an obstacle on its cell), the counter.
    fn state_entries(&self, s: &MgState, mut put: impl FnMut(usize, f32)) {
        let h = self.layout.height;
        for &(x, y) in s.obstacles() {
            if (x, y) != (s.x, s.y) {
                let i = (x as usize * h + y as usize) * 3;
                OBSTACLE.iter().enumerate().for_each(|(k, &v)| put(i + k, v));
            }
        }
        let i = (s.x as usize * h + s.y as usize) * 3;
        [AGENT_TYPE, 0.0, s.dir as f32].iter().enumerate().for_each(|(k, &v)| put(i + k, v));
        put(self.base_obs.len() - 1, s.steps as f32);
    }

    /// Builds the environment from a layout (`x` wall, `.` free, `g` goal; `s` counts as free)
    /// with `n_obstacles` obstacles.
    pub fn new(name: &str, layout: GridLayout, n_obstacles: usize) -> Result<Self, MiniGridError> {
        if n_obstacles > MAX_OBSTACLES {
            return Err(MiniGridError::Invalid(format!(
                "{n_obstacles} obstacles: at most {MAX_OBSTACLES} are supported"
            )));
        }
        if layout.cells.contains(&Cell::Inner) {
            return Err(MiniGridError::Invalid(format!("{name}: `i` cells have no meaning in MiniGrid; use . or x")));
        }
        if layout.width > 255 || layout.height > 255 || layout.cells.len() > MAX_CELLS {
            return Err(MiniGridError::Invalid(format!(
                "{name}: layouts are limited to 255 x 255 and {MAX_CELLS} cells in all"
            )));
        }
        let free: Vec<usize> =
            (0..layout.cells.len()).filter(|&i| matches!(layout.cells[i], Cell::Free | Cell::Start)).collect();
        // The agent plus every obstacle must fit on the free cells.
        if free.len() < n_obstacles + 1 {
            return Err(MiniGridError::Invalid(format!(
                "{name}: {} free cells cannot hold the agent and {n_obstacles} obstacles; use fewer obstacles",
                free.len()
            )));
        }
        let static_blocked: Vec<bool> = layout.cells.iter().map(|c| matches!(c, Cell::Wall | Cell::Goal)).collect();
        let mut static_mask = vec![0u64; layout.cells.len().div_ceil(64)];
        for (i, &b) in static_blocked.iter().enumerate() {
            if b {
                static_mask[i / 64] |= 1 << (i % 64);
            }
        }
        let neighbours = (0..layout.cells.len())
            .map(|i| {
                let (x, y) = ((i % layout.width) as i64, (i / layout.width) as i64);
                let mut n = [Neighbour::default(); 8];
                let mut m = 0u8;
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let (cx, cy) = (x + dx, y + dy);
                        if (dx, dy) != (0, 0) && layout.get(cy, cx).is_some() {
                            let idx = (cy as usize * layout.width + cx as usize) as u16;
                            n[m as usize] = Neighbour { idx, x: cx as u8, y: cy as u8 };
                            m += 1;
                        }
                    }
                }
                (n, m)
            })
            .collect();
        let region_cells = free.iter().map(|&i| ((i / layout.width) as u16, (i % layout.width) as u16)).collect();
        let (w, h) = (layout.width, layout.height);
        let mut base_obs = vec![0.0; w * h * 3 + 1];
        for x in 0..w {
            for y in 0..h {
                let enc = match layout.cells[y * w + x] {
                    Cell::Wall => WALL,
                    Cell::Goal => GOAL,
                    _ => EMPTY,
                };
                base_obs[(x * h + y) * 3..(x * h + y) * 3 + 3].copy_from_slice(&enc);
            }
        }
        let n_regions = free.len();
        Ok(MiniGrid {
            name: name.to_string(),
            layout,
            n_obstacles,
            static_mask,
            neighbours,
            region_cells,
            selected: vec![false; n_regions],
            base_obs,
        })
    }

    /// The default zig-zag layout with its selected regions, or a layout file by path.
    pub fn load(layout: Option<&str>, n_obstacles: usize) -> Result<Self, MiniGridError> {
        match layout {
            None | Some("zigzag") => {
                let l = parse_track("<builtin:zigzag>", ZIGZAG)?;
                let mut env = MiniGrid::new("zigzag", l, n_obstacles)?;
                env.set_selected_overlay("<builtin:zigzag.selected>", ZIGZAG_SELECTED)?;
                Ok(env)
            }
            Some(path) => {
                let text = crate::files::read_text_limited(Path::new(path), crate::files::MAX_MAP_BYTES, "layout file")
                    .map_err(|cause| MiniGridError::Io { path: path.to_string(), cause })?;
                let l = parse_track(path, &text)?;
                let stem = Path::new(path).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                MiniGrid::new(&stem, l, n_obstacles)
            }
        }
    }

    /// Replaces the selected regions by an overlay (`#` = selected).
    pub fn set_selected_overlay(&mut self, file: &str, text: &str) -> Result<(), OverlayError> {
        self.selected = parse_overlay(file, text, &self.layout, &self.region_cells)?;
        Ok(())
    }

    /// Number of obstacles.
    pub fn n_obstacles(&self) -> usize {
        self.n_obstacles
    }

    /// The layout's name.
    pub fn layout_name(&self) -> &str {
        &self.name
    }

    #[inline]
    fn idx(&self, x: i32, y: i32) -> Option<usize> {
        (x >= 0 && y >= 0 && (x as usize) < self.layout.width && (y as usize) < self.layout.height)
            .then(|| y as usize * self.layout.width + x as usize)
    }

    /// Rule 2: each obstacle of `next` in turn moves to a uniformly random empty cell of its
    /// 3 × 3 neighbourhood. Occupancy (walls and goal, the agent of `s`, the obstacles as they
    /// move) is a bit set of `W` words on the stack.
    #[inline]
    fn move_obstacles<const W: usize>(&self, s: &MgState, next: &mut MgState, rng: &mut Rng) {
        let w = self.layout.width;
        let mut occ = [0u64; W];
        occ[..self.static_mask.len()].copy_from_slice(&self.static_mask);
        let at = |i: usize| (i / 64, 1u64 << (i % 64));
        let (k, b) = at(s.y as usize * w + s.x as usize);
        occ[k] |= b;
        for &(ox, oy) in s.obstacles() {
            let (k, b) = at(oy as usize * w + ox as usize);
            occ[k] |= b;
        }
        for o in next.obstacles[..s.n_obstacles as usize].iter_mut() {
            let here = o.1 as usize * w + o.0 as usize;
            let (nb, m) = &self.neighbours[here];
            // Branch-free collection of the empty neighbours (the test is unpredictable).
            let mut cand = [0u8; 8];
            let mut c = 0;
            for (q, n) in nb[..*m as usize].iter().enumerate() {
                let (k, b) = at(n.idx as usize);
                cand[c] = q as u8;
                c += (occ[k] & b == 0) as usize;
            }
            if c > 0 {
                let to = nb[cand[rng.index(c)] as usize];
                let (k, b) = at(here);
                occ[k] &= !b;
                let (k, b) = at(to.idx as usize);
                occ[k] |= b;
                *o = (to.x, to.y);
            }
        }
    }

    /// Checks a state given from outside; returns a reason if it is not a state of this layout.
    pub fn validate(&self, s: &MgState) -> Result<(), String> {
        let cell = |x: u8, y: u8| self.idx(x as i32, y as i32).map(|i| self.layout.cells[i]);
        match cell(s.x, s.y) {
            None => {
                return Err(format!(
                    "agent ({}, {}) is off the {}x{} grid (x = column)",
                    s.x, s.y, self.layout.width, self.layout.height
                ))
            }
            Some(Cell::Wall) => return Err(format!("agent ({}, {}) is on a wall", s.x, s.y)),
            Some(Cell::Goal) => return Err(format!("agent ({}, {}) is on the goal, which is terminal", s.x, s.y)),
            _ => {}
        }
        if s.dir > 3 {
            return Err(format!("direction {} is not 0 (east), 1 (south), 2 (west) or 3 (north)", s.dir));
        }
        for (k, &(x, y)) in s.obstacles().iter().enumerate() {
            match cell(x, y) {
                Some(Cell::Free | Cell::Start) => {}
                _ => return Err(format!("obstacle {k} at ({x}, {y}) is not on a free cell")),
            }
            if (x, y) == (s.x, s.y) || s.obstacles()[..k].contains(&(x, y)) {
                return Err(format!("obstacle {k} at ({x}, {y}) shares its cell with the agent or another obstacle"));
            }
        }
        Ok(())
    }
}

impl Environment for MiniGrid {
    type State = MgState;

    fn name(&self) -> String {
        format!("minigrid:{}:{}", self.name, self.n_obstacles)
    }

    fn n_actions(&self) -> usize {
        N_ACTIONS
    }

    fn obs_len(&self) -> usize {
        self.base_obs.len()
    }

    fn observe(&self, s: &MgState, obs: &mut [f32]) {
        obs[..self.base_obs.len()].copy_from_slice(&self.base_obs);
        self.state_entries(s, |i, v| obs[i] = v);
    }

    fn obs_base(&self) -> Option<&[f32]> {
        Some(&self.base_obs)
    }

    fn observe_changes(&self, s: &MgState, idx: &mut Vec<u32>, val: &mut Vec<f32>) {
        let base = &self.base_obs;
        self.state_entries(s, |i, v| {
            if v != base[i] {
                idx.push(i as u32);
                val.push(v - base[i]);
            }
        });
    }

    fn step(&self, s: &MgState, action: usize, rng: &mut Rng) -> Transition<MgState> {
        let mut next = *s;
        let (dx, dy) = DIR[s.dir as usize];
        let (fx, fy) = (s.x as i32 + dx, s.y as i32 + dy);
        let front = self.idx(fx, fy);
        let obstacle_at =
            |obs: &[(u8, u8)], x: i32, y: i32| obs.iter().any(|&(ox, oy)| (ox as i32, oy as i32) == (x, y));
        // 1. Blocked ahead, before anything moves: a wall (or the grid edge) or an obstacle.
        let blocked_ahead = match front {
            None => true,
            Some(i) => self.layout.cells[i] == Cell::Wall || obstacle_at(s.obstacles(), fx, fy),
        };
        // 2. Obstacles move in turn to a uniformly random empty 3x3 neighbour.
        if self.static_mask.len() <= 4 {
            self.move_obstacles::<4>(s, &mut next, rng);
        } else {
            self.move_obstacles::<{ MAX_CELLS / 64 }>(s, &mut next, rng);
        }
        // 3. The agent turns or moves.
        let mut status = Status::Running;
        let mut reward = 0.0;
        match action {
            LEFT => next.dir = (s.dir + 3) % 4,
            RIGHT => next.dir = (s.dir + 1) % 4,
            _ => {
                if let Some(i) = front {
                    let cell = self.layout.cells[i];
                    let free_now = cell != Cell::Wall && !obstacle_at(next.obstacles(), fx, fy);
                    if free_now {
                        next.x = fx as u8;
                        next.y = fy as u8;
                        if cell == Cell::Goal {
                            status = Status::Goal;
                            reward = 1.0;
                        }
                    }
                }
                // 5. Forward while blocked ahead: a crash, even if the way has cleared.
                if blocked_ahead {
                    status = Status::Crash;
                    reward = -1.0;
                }
            }
        }
        // 4. The step counter.
        next.steps = s.steps.saturating_add(1);
        Transition { state: next, reward, status }
    }

    fn layout(&self) -> &GridLayout {
        &self.layout
    }

    fn region_cells(&self) -> &[(u16, u16)] {
        &self.region_cells
    }

    fn selected(&self) -> &[bool] {
        &self.selected
    }

    /// The agent on the region's cell facing a uniformly random direction, then each obstacle
    /// on a uniformly random empty cell (not wall, goal, agent or another obstacle).
    fn sample_initial(&self, region: usize, rng: &mut Rng) -> MgState {
        let (row, col) = self.region_cells[region];
        let mut s = MgState {
            x: col as u8,
            y: row as u8,
            dir: rng.index(4) as u8,
            n_obstacles: self.n_obstacles as u8,
            ..Default::default()
        };
        for k in 0..self.n_obstacles {
            loop {
                let c = self.region_cells[rng.index(self.region_cells.len())];
                let (x, y) = (c.1 as u8, c.0 as u8);
                if (x, y) != (s.x, s.y) && !s.obstacles[..k].contains(&(x, y)) {
                    s.obstacles[k] = (x, y);
                    break;
                }
            }
        }
        s
    }

    fn rewards(&self) -> RewardStructure {
        RewardStructure { step_min: 0.0, step_max: 0.0, terminal_min: -1.0, terminal_max: 1.0 }
    }

    fn task_defaults(&self) -> TaskDefaults {
        crate::EnvKind::Minigrid.task_defaults()
    }

    fn obs_layout(&self) -> String {
        format!(
            "minigrid fully observable: (type,colour,state) per cell, x-major ((x*{}+y)*3+c), {} cells, then step counter",
            self.layout.height,
            self.layout.cells.len()
        )
    }

    fn cell_index(&self, s: &MgState) -> usize {
        s.y as usize * self.layout.width + s.x as usize
    }

    fn is_state(&self, s: &MgState) -> bool {
        let on_grid = |x: u8, y: u8| self.layout.get(y as i64, x as i64).is_some_and(|c| c != Cell::Wall);
        on_grid(s.x, s.y)
            && self.layout.get(s.y as i64, s.x as i64) != Some(Cell::Goal)
            && s.dir < 4
            && s.n_obstacles as usize == self.n_obstacles
            && s.obstacles[..self.n_obstacles].iter().all(|&(x, y)| on_grid(x, y))
    }
}

#[cfg(test)]
mod tests;
