//! Hand-built situations for each rule in `docs/decisions.md#minigrid-rules`, the distribution
//! of an obstacle's move, and the observation layout (`docs/decisions.md#minigrid-observation`).

use super::*;

fn grid(text: &str, n: usize) -> MiniGrid {
    MiniGrid::new("t", parse_track("t", text).unwrap(), n).unwrap()
}

/// A one-row corridor: free cells x = 1..4 on row 1, goal at x = 5.
const CORRIDOR: &str = "dim: 3 7\nxxxxxxx\nx....gx\nxxxxxxx\n";

fn state(x: u8, y: u8, dir: u8, obstacles: &[(u8, u8)]) -> MgState {
    let mut s = MgState { x, y, dir, n_obstacles: obstacles.len() as u8, ..Default::default() };
    s.obstacles[..obstacles.len()].copy_from_slice(obstacles);
    s
}

#[test]
fn wall_ahead_forward_is_a_crash_and_the_agent_stays() {
    let g = grid(CORRIDOR, 0);
    let t = g.step(&state(1, 1, 2, &[]), FORWARD, &mut Rng::seed_from_u64(1));
    assert_eq!(t.status, Status::Crash);
    assert_eq!(t.reward, -1.0);
    assert_eq!((t.state.x, t.state.y, t.state.steps), (1, 1, 1));
}

#[test]
fn obstacle_ahead_that_moves_away_is_still_a_crash() {
    // Obstacle at (2,1) right in front of the agent at (1,1) facing east; its only empty
    // neighbour is (3,1) (the agent blocks (1,1)), so it moves there; the agent steps into
    // (2,1), and the step is a crash all the same.
    let g = grid(CORRIDOR, 1);
    let t = g.step(&state(1, 1, 0, &[(2, 1)]), FORWARD, &mut Rng::seed_from_u64(2));
    assert_eq!(t.state.obstacles(), &[(3, 1)]);
    assert_eq!((t.state.x, t.state.y), (2, 1));
    assert_eq!((t.status, t.reward), (Status::Crash, -1.0));
}

#[test]
fn obstacle_moving_into_the_cell_ahead_stops_the_agent_without_a_crash() {
    // Obstacles at (3,1) and (4,1): the first can only move to (2,1), the cell ahead of the
    // agent; the second then only to (3,1), which the first just left.
    let g = grid(CORRIDOR, 2);
    let t = g.step(&state(1, 1, 0, &[(3, 1), (4, 1)]), FORWARD, &mut Rng::seed_from_u64(3));
    assert_eq!(t.state.obstacles(), &[(2, 1), (3, 1)]);
    assert_eq!((t.state.x, t.state.y), (1, 1));
    assert_eq!((t.status, t.reward), (Status::Running, 0.0));
}

#[test]
fn forward_onto_the_goal_wins() {
    let g = grid(CORRIDOR, 0);
    let t = g.step(&state(4, 1, 0, &[]), FORWARD, &mut Rng::seed_from_u64(4));
    assert_eq!((t.state.x, t.status, t.reward), (5, Status::Goal, 1.0));
}

#[test]
fn turning_changes_direction_only() {
    let g = grid(CORRIDOR, 0);
    let mut rng = Rng::seed_from_u64(5);
    let s = state(2, 1, 0, &[]);
    let l = g.step(&s, LEFT, &mut rng);
    assert_eq!((l.state.dir, l.state.x, l.status), (3, 2, Status::Running));
    let r = g.step(&s, RIGHT, &mut rng);
    assert_eq!(r.state.dir, 1);
    assert_eq!(g.step(&state(2, 1, 3, &[]), RIGHT, &mut rng).state.dir, 0);
    // Turning towards a wall is harmless; only moving into it crashes.
    assert_eq!(g.step(&state(1, 1, 0, &[]), LEFT, &mut rng).status, Status::Running);
}

#[test]
fn boxed_in_obstacles_stay() {
    // Obstacles fill the whole corridor but for the agent's cell: nobody can move.
    let g = grid(CORRIDOR, 3);
    let t = g.step(&state(1, 1, 2, &[(2, 1), (3, 1), (4, 1)]), LEFT, &mut Rng::seed_from_u64(6));
    assert_eq!(t.state.obstacles(), &[(2, 1), (3, 1), (4, 1)]);
    // The goal is not a cell an obstacle may enter.
    assert!(!t.state.obstacles().contains(&(5, 1)));
}

#[test]
fn an_obstacle_moves_uniformly_to_its_empty_neighbours() {
    let g = grid("dim: 5 5\nxxxxx\nx...x\nx...x\nx...x\nxxxxg\n", 1);
    let mut rng = Rng::seed_from_u64(7);
    // Agent in a corner (1,1), obstacle in the centre (2,2): 7 empty neighbours.
    let s = state(1, 1, 0, &[(2, 2)]);
    let mut counts = std::collections::HashMap::new();
    let n = 70_000;
    for _ in 0..n {
        *counts.entry(g.step(&s, LEFT, &mut rng).state.obstacles[0]).or_insert(0usize) += 1;
    }
    assert_eq!(counts.len(), 7, "{counts:?}");
    assert!(!counts.contains_key(&(1, 1)) && !counts.contains_key(&(2, 2)));
    // Chi-square with 6 degrees of freedom: 99.9% quantile 22.46.
    let e = n as f64 / 7.0;
    let chi2: f64 = counts.values().map(|&c| (c as f64 - e).powi(2) / e).sum();
    assert!(chi2 < 22.46, "chi2 {chi2}: {counts:?}");
}

#[test]
fn observation_layout_is_the_fully_observable_encoding_plus_counter() {
    let g = MiniGrid::load(None, 6).unwrap();
    assert_eq!(g.obs_len(), 16 * 8 * 3 + 1);
    let mut s = g.sample_initial(0, &mut Rng::seed_from_u64(8));
    s.steps = 17;
    let mut obs = vec![0.0; g.obs_len()];
    g.observe(&s, &mut obs);
    let at = |x: usize, y: usize| &obs[(x * 8 + y) * 3..(x * 8 + y) * 3 + 3];
    assert_eq!(at(0, 0), &[2.0, 5.0, 0.0]);
    assert_eq!(at(14, 6), &[8.0, 1.0, 0.0]);
    assert_eq!(at(s.x as usize, s.y as usize), &[10.0, 0.0, s.dir as f32]);
    for &(x, y) in s.obstacles() {
        assert_eq!(at(x as usize, y as usize), &[6.0, 2.0, 0.0]);
    }

    assert_eq!(obs[384], 17.0);
}

#[test]
fn the_changes_from_the_base_rebuild_every_observation() {
    // States along random episodes, and an agent on an obstacle's cell (a collision): the
    // base plus the entries is `observe`, bit for bit, with each index once and none equal
    // to the base.
    let g = MiniGrid::load(None, 6).unwrap();
    let base = g.obs_base().unwrap().to_vec();
    let mut rng = Rng::seed_from_u64(3);
    let mut states = vec![];
    for region in 0..g.n_regions() {
        let mut s = g.sample_initial(region, &mut rng);
        for _ in 0..20 {
            states.push(s);
            let t = g.step(&s, rng.index(N_ACTIONS), &mut rng);
            if t.status.is_terminal() {
                break;
            }
            s = t.state;
        }
    }
    let mut collided = states[0];
    collided.obstacles[0] = (collided.x, collided.y);
    states.push(collided);
    let (mut obs, mut idx, mut val) = (vec![0.0; g.obs_len()], vec![], vec![]);
    for s in &states {
        g.observe(s, &mut obs);
        idx.clear();
        val.clear();
        g.observe_changes(s, &mut idx, &mut val);
        let mut rebuilt = base.clone();
        for (&i, &d) in idx.iter().zip(&val) {
            assert_ne!(d, 0.0);
            rebuilt[i as usize] += d;
        }
        let mut seen = idx.clone();
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), idx.len(), "an index twice");
        assert_eq!(
            rebuilt.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            obs.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }
    assert!(states.len() > 500);
}

#[test]
fn zigzag_layout_regions_and_selection() {
    let g = MiniGrid::load(None, 6).unwrap();
    let l = g.layout();
    assert_eq!((l.width, l.height), (16, 8));
    let wall = |x: usize, y: usize| l.cells[y * 16 + x] == Cell::Wall;
    assert!((1..=4).all(|y| wall(4, y)) && !wall(4, 5) && !wall(4, 6));
    assert!((3..=6).all(|y| wall(8, y)) && !wall(8, 1) && !wall(8, 2));
    assert!((1..=4).all(|y| wall(12, y)) && !wall(12, 5));
    assert_eq!(l.cells[6 * 16 + 14], Cell::Goal);
    // 14·6 inner cells minus 12 internal wall cells minus the goal.
    assert_eq!(g.n_regions(), 14 * 6 - 12 - 1);
    assert_eq!(g.selected().iter().filter(|&&s| s).count(), 34);
}

#[test]
fn initial_states_respect_the_rules() {
    let g = MiniGrid::load(None, 6).unwrap();
    let mut rng = Rng::seed_from_u64(9);
    for region in 0..g.n_regions() {
        for _ in 0..20 {
            let s = g.sample_initial(region, &mut rng);
            let (row, col) = g.region_cells()[region];
            assert_eq!((s.x as u16, s.y as u16), (col, row));
            assert_eq!(s.steps, 0);
            g.validate(&s).unwrap();
        }
    }
}

#[test]
fn impossible_layouts_and_counts_are_refused() {
    let e = MiniGrid::new("t", parse_track("t", CORRIDOR).unwrap(), 4).unwrap_err();
    assert!(e.to_string().contains("cannot hold the agent and 4 obstacles"), "{e}");
    let e = MiniGrid::new("t", parse_track("t", CORRIDOR).unwrap(), 20).unwrap_err();
    assert!(e.to_string().contains("at most 12"), "{e}");
    let e = MiniGrid::new("t", parse_track("t", "dim: 1 3\n.ig\n").unwrap(), 0).unwrap_err();
    assert!(e.to_string().contains("`i` cells"), "{e}");
    let g = grid(CORRIDOR, 1);
    assert!(g.validate(&state(1, 1, 0, &[(1, 1)])).unwrap_err().contains("shares its cell"));
    assert!(g.validate(&state(0, 1, 0, &[])).unwrap_err().contains("wall"));
    assert!(g.validate(&state(1, 1, 7, &[])).unwrap_err().contains("direction 7"));
}

#[test]
fn state_codec_round_trips() {
    let s = state(3, 2, 1, &[(1, 1), (4, 5)]);
    let mut b = Vec::new();
    s.encode(&mut b);
    assert_eq!(b.len(), MgState::BYTES);
    assert_eq!(MgState::decode(&b), s);
}
