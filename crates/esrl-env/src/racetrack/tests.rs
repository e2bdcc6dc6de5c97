//! Hand-computed Racetrack cases (expected values worked out on paper from the rules in
//! `docs/decisions.md#racetrack-dynamics`), property tests, and the selected-region counts of
//! the paper maps (`docs/decisions.md#selected-regions`).

use super::*;
use crate::rng::Rng;
use proptest::prelude::{prop_assert, prop_assert_eq, proptest, Strategy};

fn track(text: &str, noise: f64) -> Racetrack {
    Racetrack::new("t", parse_track("t", text).unwrap(), noise).unwrap()
}

fn st(x: i16, y: i16, vx: i16, vy: i16) -> RtState {
    RtState { x, y, vx, vy }
}

/// An open 9x9 box with a goal in the bottom-right corner.
const OPEN: &str =
    "dim: 9 9\nxxxxxxxxx\nx.......x\nx.......x\nx.......x\nx.......x\nx.......x\nx.......x\nx......gx\nxxxxxxxxx\n";

fn action_for(ax: i32, ay: i32) -> usize {
    ((ay + 1) * 3 + (ax + 1)) as usize
}

#[test]
fn action_indices_follow_the_reference_table() {
    let table = [(-1, -1), (0, -1), (1, -1), (-1, 0), (0, 0), (1, 0), (-1, 1), (0, 1), (1, 1)];
    for (a, &acc) in table.iter().enumerate() {
        assert_eq!(acceleration(a), acc);
        assert_eq!(action_for(acc.0, acc.1), a);
    }
}

#[test]
fn straight_move_along_a_row() {
    let t = track(OPEN, 0.0);
    // v = (0, 1), accelerate ay = +1: v' = (0, 2), path (1,1) (1,2) (1,3).
    let r = t.apply(&st(1, 1, 0, 1), 0, 1);
    assert_eq!(r, Transition { state: st(1, 3, 0, 2), reward: 0.0, status: Status::Running });
    assert_eq!(path_cells(1, 1, 0, 2), vec![(1, 1), (1, 2), (1, 3)]);
    assert_eq!(path_cells(5, 5, -3, 0), vec![(5, 5), (4, 5), (3, 5), (2, 5)]);
}

#[test]
fn diagonal_and_steep_paths() {
    assert_eq!(path_cells(1, 1, 2, 2), vec![(1, 1), (2, 2), (3, 3)]);
    // |dx| < |dy|: m = 1/3; x = R(1 + i/3) = 1, 2, 2.
    assert_eq!(path_cells(1, 1, 1, 3), vec![(1, 1), (1, 2), (2, 3), (2, 4)]);
    // |dx| > |dy|: m = -1/4; y = R(5 - i/4) = 5, 5, 5, 4 (4.25 -> 4), 4.
    assert_eq!(path_cells(1, 5, 4, -1), vec![(1, 5), (2, 5), (3, 5), (4, 4), (5, 4)]);
    let t = track(OPEN, 0.0);
    assert_eq!(t.apply(&st(1, 1, 0, 2), 1, 1).state, st(2, 4, 1, 3));
}

#[test]
fn ties_at_one_half_round_up() {
    // m = 1/2: x = R(1.5) = 2 at i = 1.
    assert_eq!(path_cells(1, 1, 1, 2), vec![(1, 1), (2, 2), (2, 3)]);
    // m = -1/2: x = R(3 - 0.5) = R(2.5) = 3 (towards +inf, not away from zero), then 2.
    assert_eq!(path_cells(3, 1, -1, 2), vec![(3, 1), (3, 2), (2, 3)]);
    // Same along the minor column coordinate: y = R(4 - 0.5) = 4.
    assert_eq!(path_cells(1, 4, 2, -1), vec![(1, 4), (2, 4), (3, 3)]);
}

#[test]
fn car_cuts_between_diagonally_touching_walls() {
    // Walls at (1,2) and (2,1); the diagonal move (1,1) -> (2,2) passes between them.
    let t = track("dim: 4 4\nxxxx\nx.xx\nxx.g\nxxxx\n", 0.0);
    let r = t.apply(&st(1, 1, 0, 0), 1, 1);
    assert_eq!(r, Transition { state: st(2, 2, 1, 1), reward: 0.0, status: Status::Running });
}

#[test]
fn leaving_the_grid_is_a_crash_at_the_first_outside_cell() {
    // No outer wall: the grid edge itself.
    let t = track("dim: 3 3\n...\n...\n..g\n", 0.0);
    let r = t.apply(&st(0, 1, -1, 0), 0, 0);
    assert_eq!(r, Transition { state: st(-1, 1, -1, 0), reward: REWARD_CRASH, status: Status::Crash });
    let r = t.apply(&st(1, 0, 0, -2), 0, 0);
    assert_eq!(r.status, Status::Crash);
    assert_eq!((r.state.x, r.state.y), (1, -1));
}

#[test]
fn goal_and_wall_on_one_line_first_cell_decides() {
    // Row: start . goal wall: moving 3 to the right hits the goal first.
    let t = track("dim: 1 5\n..gx.\n", 0.0);
    let r = t.apply(&st(0, 0, 0, 3), 0, 0);
    assert_eq!(r, Transition { state: st(0, 2, 0, 3), reward: REWARD_GOAL, status: Status::Goal });
    // Wall before the goal: crash at the wall.
    let t = track("dim: 1 5\n..xg.\n", 0.0);
    let r = t.apply(&st(0, 0, 0, 4), 0, 0);
    assert_eq!(r, Transition { state: st(0, 2, 0, 4), reward: REWARD_CRASH, status: Status::Crash });
}

#[test]
fn high_speed_uses_f64_rounding_not_exact_rationals() {
    // dx = 22, dy = 15, i = 11: exact 0 + 11·15/22 = 7.5 rounds to 8, but in f64
    // 11·(15/22) = 7.4999999999999991 rounds to 7: the reference simulator's answer.
    let cells = path_cells(0, 0, 22, 15);
    assert_eq!(cells[11], (11, 7));
    // A wall on the exact-rational cell (11, 8) is therefore not hit.
    let mut rows = vec![".".repeat(17); 24];
    rows[11].replace_range(8..9, "x");
    rows[23].replace_range(16..17, "g");
    let t = track(&format!("dim: 24 17\n{}\n", rows.join("\n")), 0.0);
    let r = t.apply(&st(0, 0, 21, 14), 1, 1);
    assert_eq!(r, Transition { state: st(22, 15, 22, 15), reward: 0.0, status: Status::Running });
    // And a wall on (11, 7) is.
    rows[11] = ".".repeat(17);
    rows[11].replace_range(7..8, "x");
    let t = track(&format!("dim: 24 17\n{}\n", rows.join("\n")), 0.0);
    assert_eq!(t.apply(&st(0, 0, 21, 14), 1, 1).state, st(11, 7, 22, 15));
}

#[test]
fn standstill_penalty_only_for_unchanged_state_under_zero_acceleration() {
    let t = track(OPEN, 0.0);
    assert_eq!(t.apply(&st(2, 2, 0, 0), 0, 0).reward, REWARD_STANDSTILL);
    // Braking to zero changes the state (velocity): no penalty.
    assert_eq!(
        t.apply(&st(2, 2, 1, 0), -1, 0),
        Transition { state: st(2, 2, 0, 0), reward: 0.0, status: Status::Running }
    );
    // Moving: no penalty.
    assert_eq!(t.apply(&st(2, 2, 0, 0), 1, 0).reward, 0.0);
}

#[test]
fn noise_gives_two_outcomes_with_the_failed_action_keeping_velocity() {
    let t = track(OPEN, 0.1);
    let mut out = Vec::new();
    t.transitions(&st(2, 2, 1, 0), action_for(0, 1), &mut out);
    assert_eq!(out.len(), 2);
    assert_eq!(out[0], Outcome { prob: 0.9, state: st(3, 3, 1, 1), reward: 0.0, status: Status::Running });
    assert_eq!(out[1], Outcome { prob: 0.1, state: st(3, 2, 1, 0), reward: 0.0, status: Status::Running });
    // The zero action: both outcomes coincide and are merged.
    t.transitions(&st(2, 2, 0, 0), action_for(0, 0), &mut out);
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].prob, 1.0);
    assert_eq!(out[0].reward, REWARD_STANDSTILL);
}

#[test]
fn sampled_step_follows_noise_frequency() {
    let t = track(OPEN, 0.3);
    let mut rng = Rng::seed_from_u64(11);
    let n = 20_000;
    let fails = (0..n).filter(|_| t.step(&st(2, 2, 0, 0), action_for(1, 1), &mut rng).state == st(2, 2, 0, 0)).count();
    // 6,000 expected, sd 65.
    assert!((fails as i64 - 6000).abs() < 330, "{fails}");
}

#[test]
fn features_of_a_hand_checked_cell() {
    // tiny: row 2 is "s.xg.", start at (2,0); goal at (2,3).
    let t = Racetrack::load("tiny", None).unwrap();
    let mut obs = [0f32; OBS_LEN];
    t.observe(&st(2, 0, 1, -1), &mut obs);
    // Directions (dx,dy): (-1,-1) off grid at k=1; (0,-1) off at 1; (1,-1) off at 1;
    // (-1,0): (1,0) (0,0) free, (-1,0) off: 3; (1,0): (3,0) (4,0) free, (5,0) off: 3;
    // (-1,1): (1,1) free, (0,2) free, (-1,3) off: 3; (0,1): (2,1) free, (2,2) wall: 2;
    // (1,1): (3,1) free, (4,2) free, (5,3) off: 3. Goal (2,3): offset (0, 3), distance 3.
    assert_eq!(obs, [2., 0., 1., -1., 1., 1., 1., 3., 3., 3., 2., 3., 0., 3., 3.]);
}

#[test]
fn nearest_goal_ties_go_to_the_first_in_row_major_order() {
    // Goals at (0,0) and (0,4); car at (0,2): both at distance 2, the first is (0,0).
    let t = track("dim: 1 5\ng...g\n", 0.0);
    assert_eq!(&t.features(0, 2)[8..], &[0.0, -2.0, 2.0]);
}

#[test]
fn regions_are_free_and_start_cells_not_inner_or_goal() {
    let t = track("dim: 2 3\n.si\nxg.\n", 0.0);
    assert_eq!(t.region_cells(), &[(0, 0), (0, 1), (1, 2)]);
    assert_eq!(t.region_at(0, 2), None);
    assert_eq!(t.region_at(1, 2), Some(2));
}

#[test]
fn selected_regions_on_the_paper_maps() {
    let maze = Racetrack::load("maze", None).unwrap();
    assert_eq!(maze.n_regions(), 606);
    assert_eq!(maze.selected().iter().filter(|&&s| s).count(), 141);
    let river = Racetrack::load("river-deadend", None).unwrap();
    assert_eq!(river.n_regions(), 509);
    assert_eq!(river.selected().iter().filter(|&&s| s).count(), 24);
}

#[test]
fn backtrack_depth_of_a_hand_drawn_dead_end() {
    // Goal at (0,0). The branch (2,2)-(2,3) is reached from (1,3)? No: the only way to the
    // goal from (2,3) goes (2,2), (2,1) ... Here: row 2 ". . . ." under a wall row with a gap.
    //   g . . .      M: 0 1 2 3
    //   x x x .         - - - 4
    //   . . . .         2 3 4 5
    // From (2,0) (M = 2) the path must go via (2,3), (1,3) with M up to 5: depth 3.
    let t = track("dim: 3 4\ng...\nxxx.\n....\n", 0.0);
    let d = backtrack_depths(t.layout());
    assert_eq!(d[8], Some(3));
    assert_eq!(d[11], Some(0));
    assert_eq!(d[7], Some(0));
    assert_eq!(t.selected(), &[false, false, false, false, true, true, false, false]);
}

#[test]
fn overlay_replaces_selection() {
    let mut t = track("dim: 2 3\n..g\n...\n", 0.0);
    t.set_selected_overlay("o", "#..\n..#\n").unwrap();
    assert_eq!(t.selected(), &[true, false, false, false, true]);
    assert!(t.set_selected_overlay("o", "#..\n").unwrap_err().to_string().contains("has 1 rows"));
}

#[test]
fn every_shipped_map_loads() {
    for m in BUILTIN_MAPS {
        let t = Racetrack::load(m.name, None).unwrap();
        assert!(t.n_regions() > 0, "{}", m.name);
    }
}

#[test]
fn invalid_states_are_named() {
    let t = Racetrack::load("tiny", None).unwrap();
    assert!(matches!(t.validate(1, 2, 0, 0), Err(StateError::Wall { .. })));
    assert!(matches!(t.validate(2, 3, 0, 0), Err(StateError::Goal { .. })));
    assert!(matches!(t.validate(9, 0, 0, 0), Err(StateError::OffGrid { .. })));
    assert!(matches!(t.validate(0, 0, 20_000, 0), Err(StateError::Speed { .. })));
    assert!(t.validate(0, 0, 3, -2).is_ok());
}

fn arb_state(t: &Racetrack) -> impl Strategy<Value = RtState> + '_ {
    let cells: Vec<(u16, u16)> = t.region_cells().to_vec();
    (0..cells.len(), -30i16..30, -30i16..30)
        .prop_map(move |(i, vx, vy)| st(cells[i].0 as i16, cells[i].1 as i16, vx, vy))
}

proptest! {
    #[test]
    fn path_starts_at_old_and_ends_at_new_position(x in -50i64..50, y in -50i64..50, dx in -40i64..40, dy in -40i64..40) {
        let p = path_cells(x, y, dx, dy);
        prop_assert_eq!(p[0], (x, y));
        prop_assert_eq!(*p.last().unwrap(), (x + dx, y + dy));
        prop_assert_eq!(p.len() as i64, dx.abs().max(dy.abs()) + 1);
        for w in p.windows(2) {
            prop_assert!((w[1].0 - w[0].0).abs() <= 1 && (w[1].1 - w[0].1).abs() <= 1);
        }
    }
}

#[test]
fn transition_properties_on_maze() {
    let t = Racetrack::load("maze", None).unwrap();
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    runner
        .run(&(arb_state(&t), 0usize..9), |(s, a)| {
            let mut out = Vec::new();
            t.transitions(&s, a, &mut out);
            let total: f64 = out.iter().map(|o| o.prob).sum();
            prop_assert!((total - 1.0).abs() < 1e-12);
            // The outcome of a sampled step is one of the listed outcomes.
            let mut rng = Rng::seed_from_u64(s.x as u64 * 1000 + a as u64);
            let step = t.step(&s, a, &mut rng);
            prop_assert!(out
                .iter()
                .any(|o| o.state == step.state && o.status == step.status && o.reward == step.reward));
            // The path walk agrees with path_cells: terminal cells lie on the path, and a
            // running successor sits at pos + v'.
            for o in &out {
                let path = path_cells(s.x as i64, s.y as i64, o.state.vx as i64, o.state.vy as i64);
                prop_assert!(path.contains(&(o.state.x as i64, o.state.y as i64)));
                if o.status == Status::Running {
                    prop_assert_eq!(*path.last().unwrap(), (o.state.x as i64, o.state.y as i64));
                    let on_path_ok = path.iter().all(|&(px, py)| {
                        matches!(t.layout().get(px, py), Some(Cell::Free | Cell::Start | Cell::Inner))
                    });
                    prop_assert!(on_path_ok);
                }
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn observation_equals_recomputation_from_scratch() {
    let t = Racetrack::load("barto-big", None).unwrap();
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    runner
        .run(&arb_state(&t), |s| {
            let mut obs = [0f32; OBS_LEN];
            t.observe(&s, &mut obs);
            let (x, y) = (s.x as i64, s.y as i64);
            let mut expect = vec![s.x as f32, s.y as f32, s.vx as f32, s.vy as f32];
            for &(dx, dy) in &DIRECTIONS {
                let k = (1..).find(|k| !t.layout().get(x + k * dx, y + k * dy).is_some_and(Cell::is_passable)).unwrap();
                expect.push(k as f32);
            }
            let mut best: Option<(i64, i64, i64)> = None;
            for gx in 0..t.layout().height as i64 {
                for gy in 0..t.layout().width as i64 {
                    if t.layout().get(gx, gy) == Some(Cell::Goal) {
                        let d = (gx - x).abs() + (gy - y).abs();
                        if best.is_none_or(|b| d < b.0) {
                            best = Some((d, gx - x, gy - y));
                        }
                    }
                }
            }
            let b = best.unwrap();
            expect.extend([b.1 as f32, b.2 as f32, b.0 as f32]);
            prop_assert_eq!(obs.to_vec(), expect);
            Ok(())
        })
        .unwrap();
}

#[test]
fn the_goal_distance_of_a_region_is_its_start_observations_gdist() {
    let t = Racetrack::load("maze", None).unwrap();
    let mut rng = Rng::seed_from_u64(2);
    for (r, &(x, y)) in t.region_cells().iter().enumerate() {
        let s = t.sample_initial(r, &mut rng);
        let mut o = vec![0.0; t.obs_len()];
        t.observe(&s, &mut o);
        assert_eq!(t.goal_distance(x as usize, y as usize), o[14], "region {r}");
    }
}
