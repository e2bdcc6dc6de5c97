//! Racetrack (Barto et al.), exactly as the paper's authors' simulator; the choices are in
//! `docs/decisions.md` (#racetrack-dynamics, #racetrack-noise, #racetrack-rewards,
//! #racetrack-observation, #racetrack-initial-states-and-regions, #selected-regions),
//! summarised in each function's doc.
//!
//! Coordinates: `x` = row, `y` = column (the authors' convention), in states, files and CLI.

mod features;
mod maps;
mod parse;
mod selected;

pub use features::{cell_features, DIRECTIONS};
pub use maps::{builtin_map, BuiltinMap, BUILTIN_MAPS, MAP_SOURCES};
pub use parse::{parse_track, ParseError};
pub use selected::{backtrack_depths, SELECTED_MIN_DEPTH};

use crate::env::{
    Environment, FiniteEnvironment, Outcome, RewardStructure, StateCodec, Status, TaskDefaults, Transition,
};
use crate::grid::{parse_overlay, Cell, GridLayout, OverlayError};
use crate::rng::Rng;
use std::path::Path;

/// Reward for reaching the goal (paper eq. 17).
pub const REWARD_GOAL: f32 = 100.0;
/// Reward for a crash.
pub const REWARD_CRASH: f32 = -50.0;
/// Reward for a step that leaves the state unchanged under the zero acceleration.
pub const REWARD_STANDSTILL: f32 = -5.0;
/// Number of actions: accelerations in {-1,0,1}².
pub const N_ACTIONS: usize = 9;
/// Length of the observation `[x, y, vx, vy, d0..d7, gdx, gdy, gdist]`.
pub const OBS_LEN: usize = 15;
/// Largest speed component accepted in a state given from outside (CLI, files).
pub const MAX_SPEED: i32 = 10_000;

/// Acceleration `(ax, ay)` of action `a`: `a = (ay + 1)·3 + (ax + 1)`.
#[inline]
pub fn acceleration(a: usize) -> (i32, i32) {
    ((a % 3) as i32 - 1, (a / 3) as i32 - 1)
}

/// A Racetrack state: position (row `x`, column `y`) and velocity. No speed cap.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct RtState {
    /// Row.
    pub x: i16,
    /// Column.
    pub y: i16,
    /// Velocity along rows.
    pub vx: i16,
    /// Velocity along columns.
    pub vy: i16,
}

impl RtState {
    /// A state at rest on `(x, y)`.
    pub fn at_rest(x: i16, y: i16) -> Self {
        RtState { x, y, vx: 0, vy: 0 }
    }
}

impl StateCodec for RtState {
    const BYTES: usize = 8;
    fn encode(&self, out: &mut Vec<u8>) {
        for v in [self.x, self.y, self.vx, self.vy] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    fn decode(b: &[u8]) -> Self {
        let v = |i: usize| i16::from_le_bytes([b[2 * i], b[2 * i + 1]]);
        RtState { x: v(0), y: v(1), vx: v(2), vy: v(3) }
    }
}

/// Why a state given from outside is not a Racetrack state of this map.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StateError {
    /// Position off the grid.
    #[error("position ({x}, {y}) is off the {h}x{w} grid (x = row 0..{h}, y = column 0..{w})")]
    OffGrid {
        /// Row.
        x: i64,
        /// Column.
        y: i64,
        /// Height.
        h: usize,
        /// Width.
        w: usize,
    },
    /// Position on a wall.
    #[error("position ({x}, {y}) is a wall cell; a state must be on a drivable, non-goal cell")]
    Wall {
        /// Row.
        x: i64,
        /// Column.
        y: i64,
    },
    /// Position on a goal (terminal).
    #[error("position ({x}, {y}) is a goal cell, which is terminal; no step starts there")]
    Goal {
        /// Row.
        x: i64,
        /// Column.
        y: i64,
    },
    /// Speed too large.
    #[error("velocity ({vx}, {vy}) exceeds the accepted range -{MAX_SPEED}..={MAX_SPEED}")]
    Speed {
        /// Row velocity.
        vx: i64,
        /// Column velocity.
        vy: i64,
    },
}

/// An error loading a map.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// Malformed `.track` text.
    #[error(transparent)]
    Parse(#[from] ParseError),
    /// Malformed selected-region overlay.
    #[error(transparent)]
    Overlay(#[from] OverlayError),
    /// File could not be read.
    #[error("cannot read map file {path}: {cause}")]
    Io {
        /// The path.
        path: String,
        /// The cause.
        cause: std::io::Error,
    },
    /// Neither a shipped map nor a file.
    #[error("no shipped map named `{0}` and no such file; `esrl maps` lists the shipped maps, or give a path to a .track file")]
    Unknown(String),
    /// Noise outside [0, 1].
    #[error("noise {0} is not a probability; give a value in [0, 1] (probability that an action fails)")]
    Noise(f64),
}

/// A Racetrack map with its dynamics, features and regions.
#[derive(Clone, Debug)]
pub struct Racetrack {
    map_name: String,
    layout: GridLayout,
    noise: f64,
    features: Vec<[f32; 11]>,
    region_cells: Vec<(u16, u16)>,
    region_of_cell: Vec<u32>,
    selected: Vec<bool>,
}

/// No region on this cell.
const NO_REGION: u32 = u32::MAX;

impl Racetrack {
    /// Builds the environment from a parsed layout.
    pub fn new(map_name: &str, layout: GridLayout, noise: f64) -> Result<Self, MapError> {
        if !(0.0..=1.0).contains(&noise) {
            return Err(MapError::Noise(noise));
        }
        let features = cell_features(&layout);
        let mut region_cells = Vec::new();
        let mut region_of_cell = vec![NO_REGION; layout.cells.len()];
        for (i, cell) in layout.cells.iter().enumerate() {
            if matches!(cell, Cell::Free | Cell::Start) {
                region_of_cell[i] = region_cells.len() as u32;
                region_cells.push(((i / layout.width) as u16, (i % layout.width) as u16));
            }
        }
        let depths = backtrack_depths(&layout);
        let selected = region_cells
            .iter()
            .map(|&(r, c)| depths[r as usize * layout.width + c as usize].is_some_and(|d| d >= SELECTED_MIN_DEPTH))
            .collect();
        Ok(Racetrack {
            map_name: map_name.to_string(),
            layout,
            noise,
            features,
            region_cells,
            region_of_cell,
            selected,
        })
    }

    /// A shipped map by name, or a `.track` file by path. `noise: None` takes the map's
    /// default (0.1 for user files).
    pub fn load(name_or_path: &str, noise: Option<f64>) -> Result<Self, MapError> {
        if let Some(m) = builtin_map(name_or_path) {
            let layout = parse_track(&format!("<builtin:{}>", m.name), m.text)?;
            return Racetrack::new(m.name, layout, noise.unwrap_or(m.default_noise));
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(MapError::Unknown(name_or_path.to_string()));
        }
        let text = crate::files::read_text_limited(path, crate::files::MAX_MAP_BYTES, "map file")
            .map_err(|cause| MapError::Io { path: name_or_path.to_string(), cause })?;
        let layout = parse_track(name_or_path, &text)?;
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        Racetrack::new(&stem, layout, noise.unwrap_or(0.1))
    }

    /// Replaces the selected regions by an overlay file's (`#` = selected).
    pub fn set_selected_overlay(&mut self, file: &str, text: &str) -> Result<(), OverlayError> {
        self.selected = parse_overlay(file, text, &self.layout, &self.region_cells)?;
        Ok(())
    }

    /// The map's name (shipped name or file stem).
    pub fn map_name(&self) -> &str {
        &self.map_name
    }

    /// Probability that an action fails (acceleration becomes (0, 0)).
    pub fn noise(&self) -> f64 {
        self.noise
    }

    /// The region whose initial cell is `(x, y)`, if any.
    pub fn region_at(&self, x: i64, y: i64) -> Option<usize> {
        self.layout.get(x, y)?;
        let r = self.region_of_cell[x as usize * self.layout.width + y as usize];
        (r != NO_REGION).then_some(r as usize)
    }

    /// The 11 precomputed map features of cell `(x, y)` (must be on the grid).
    pub fn features(&self, x: usize, y: usize) -> &[f32; 11] {
        &self.features[x * self.layout.width + y]
    }

    /// The distance from cell `(x, y)` to the nearest goal cell (the observation's `gdist`).
    pub fn goal_distance(&self, x: usize, y: usize) -> f32 {
        self.features(x, y)[10]
    }

    /// Checks that a state given from outside is a state of this map.
    pub fn validate(&self, x: i64, y: i64, vx: i64, vy: i64) -> Result<RtState, StateError> {
        let (h, w) = (self.layout.height, self.layout.width);
        match self.layout.get(x, y) {
            None => return Err(StateError::OffGrid { x, y, h, w }),
            Some(Cell::Wall) => return Err(StateError::Wall { x, y }),
            Some(Cell::Goal) => return Err(StateError::Goal { x, y }),
            Some(_) => {}
        }
        // unsigned_abs: i64::MIN has no positive counterpart (its abs() wraps to itself).
        if vx.unsigned_abs() > MAX_SPEED as u64 || vy.unsigned_abs() > MAX_SPEED as u64 {
            return Err(StateError::Speed { vx, vy });
        }
        Ok(RtState { x: x as i16, y: y as i16, vx: vx as i16, vy: vy as i16 })
    }

    /// The deterministic step under the *effective* acceleration `(ax, ay)` (after noise).
    ///
    /// `v' = v + a`, `pos' = pos + v'`; the car moves along the straight path from `pos` to
    /// `pos'` ([`path_cells`]); the first goal cell on it wins, the first wall (or off-grid)
    /// cell crashes, whichever comes first. Standstill (`v' = 0`, `a = 0`) costs
    /// [`REWARD_STANDSTILL`].
    #[inline]
    pub fn apply(&self, s: &RtState, ax: i32, ay: i32) -> Transition<RtState> {
        let (x, y) = (s.x as i32, s.y as i32);
        let (dx, dy) = (s.vx as i32 + ax, s.vy as i32 + ay);
        if dx == 0 && dy == 0 {
            let reward = if ax == 0 && ay == 0 { REWARD_STANDSTILL } else { 0.0 };
            return Transition { state: RtState { x: s.x, y: s.y, vx: 0, vy: 0 }, reward, status: Status::Running };
        }
        let hit = |cx: i32, cy: i32| -> Option<Transition<RtState>> {
            let status = match self.layout.get(cx as i64, cy as i64) {
                None | Some(Cell::Wall) => Status::Crash,
                Some(Cell::Goal) => Status::Goal,
                Some(_) => return None,
            };
            let reward = if status == Status::Goal { REWARD_GOAL } else { REWARD_CRASH };
            Some(Transition {
                state: RtState { x: cx as i16, y: cy as i16, vx: dx as i16, vy: dy as i16 },
                reward,
                status,
            })
        };
        // The start cell (i = 0) is drivable and not a goal for every valid state.
        if dx.abs() >= dy.abs() {
            let n = dx.abs();
            let m = dy as f64 / n as f64;
            let sx = dx.signum();
            for i in 1..=n {
                let cy = (y as f64 + i as f64 * m + 0.5).floor() as i32;
                if let Some(t) = hit(x + i * sx, cy) {
                    return t;
                }
            }
        } else {
            let n = dy.abs();
            let m = dx as f64 / n as f64;
            let sy = dy.signum();
            for i in 1..=n {
                let cx = (x as f64 + i as f64 * m + 0.5).floor() as i32;
                if let Some(t) = hit(cx, y + i * sy) {
                    return t;
                }
            }
        }
        Transition {
            state: RtState { x: (x + dx) as i16, y: (y + dy) as i16, vx: dx as i16, vy: dy as i16 },
            reward: 0.0,
            status: Status::Running,
        }
    }
}

/// The cells visited by the straight path from `(x, y)` with displacement `(dx, dy)`, start
/// included, with `R(t) = floor(t + 0.5)` and the fraction computed in f64 in the reference
/// order (`m = d / n`, then `y + i·m`, then `+ 0.5`, then floor).
pub fn path_cells(x: i64, y: i64, dx: i64, dy: i64) -> Vec<(i64, i64)> {
    if dx == 0 && dy == 0 {
        return vec![(x, y)];
    }
    if dx.abs() >= dy.abs() {
        let n = dx.abs();
        let m = dy as f64 / n as f64;
        (0..=n).map(|i| (x + i * dx.signum(), (y as f64 + i as f64 * m + 0.5).floor() as i64)).collect()
    } else {
        let n = dy.abs();
        let m = dx as f64 / n as f64;
        (0..=n).map(|i| ((x as f64 + i as f64 * m + 0.5).floor() as i64, y + i * dy.signum())).collect()
    }
}

impl Environment for Racetrack {
    type State = RtState;

    fn name(&self) -> String {
        format!("racetrack:{}", self.map_name)
    }

    fn n_actions(&self) -> usize {
        N_ACTIONS
    }

    fn obs_len(&self) -> usize {
        OBS_LEN
    }

    #[inline]
    fn observe(&self, s: &RtState, obs: &mut [f32]) {
        obs[0] = s.x as f32;
        obs[1] = s.y as f32;
        obs[2] = s.vx as f32;
        obs[3] = s.vy as f32;
        obs[4..15].copy_from_slice(&self.features[s.x as usize * self.layout.width + s.y as usize]);
    }

    /// One random number decides the noise (drawn on every step, whatever the noise level).
    #[inline]
    fn step(&self, s: &RtState, action: usize, rng: &mut Rng) -> Transition<RtState> {
        let fails = rng.uniform() < self.noise;
        let (ax, ay) = if fails { (0, 0) } else { acceleration(action) };
        self.apply(s, ax, ay)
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

    fn sample_initial(&self, region: usize, _rng: &mut Rng) -> RtState {
        let (x, y) = self.region_cells[region];
        RtState::at_rest(x as i16, y as i16)
    }

    fn rewards(&self) -> RewardStructure {
        RewardStructure {
            step_min: REWARD_STANDSTILL as f64,
            step_max: 0.0,
            terminal_min: REWARD_CRASH as f64,
            terminal_max: REWARD_GOAL as f64,
        }
    }

    fn task_defaults(&self) -> TaskDefaults {
        crate::EnvKind::Racetrack.task_defaults()
    }

    fn obs_layout(&self) -> String {
        "x,y,vx,vy,d0,d1,d2,d3,d4,d5,d6,d7,gdx,gdy,gdist".into()
    }

    fn cell_index(&self, s: &RtState) -> usize {
        s.x as usize * self.layout.width + s.y as usize
    }

    fn is_state(&self, s: &RtState) -> bool {
        self.validate(s.x as i64, s.y as i64, s.vx as i64, s.vy as i64).is_ok()
    }
}

impl FiniteEnvironment for Racetrack {
    fn transitions(&self, s: &RtState, action: usize, out: &mut Vec<Outcome<RtState>>) {
        out.clear();
        let (ax, ay) = acceleration(action);
        let mut push = |prob: f64, t: Transition<RtState>| {
            if prob <= 0.0 {
                return;
            }
            if let Some(o) = out.iter_mut().find(|o| o.state == t.state && o.status == t.status && o.reward == t.reward)
            {
                o.prob += prob;
            } else {
                out.push(Outcome { prob, state: t.state, reward: t.reward, status: t.status });
            }
        };
        push(1.0 - self.noise, self.apply(s, ax, ay));
        push(self.noise, self.apply(s, 0, 0));
    }

    fn initial_states(&self, region: usize) -> Vec<(f64, RtState)> {
        let (x, y) = self.region_cells[region];
        vec![(1.0, RtState::at_rest(x as i16, y as i16))]
    }

    fn state_var_names(&self) -> Vec<&'static str> {
        vec!["x", "y", "vx", "vy"]
    }

    fn state_values(&self, s: &RtState) -> Vec<i64> {
        vec![s.x as i64, s.y as i64, s.vx as i64, s.vy as i64]
    }
}

#[cfg(test)]
mod tests;
