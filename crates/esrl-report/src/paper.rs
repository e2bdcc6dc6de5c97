//! The paper's experiments as data: the grid of runs (sections 5 and 6 of Gros et al.) and,
//! for each result figure (Figs. 5–21), what it shows and the claims its text makes, each a
//! paired comparison of a variant with a baseline on one measure and map, with the
//! direction the paper states. `esrl reproduce` runs the grid and tests every claim.

/// One block of the grid: every variant on every map of an environment.
#[derive(Clone, Copy, Debug)]
pub struct Block {
    /// `racetrack` or `minigrid`.
    pub env: &'static str,
    /// Maps (Racetrack) or layouts (MiniGrid).
    pub maps: &'static [&'static str],
    /// Variant names (`DQN`, `EID^R_DQN`, ...).
    pub variants: &'static [&'static str],
}

const DQN_FAMILY: &[&str] = &["DQN", "DQNPR", "EID^R_DQN", "EPR^R_DQN", "EID^G_DQN", "EPR^G_DQN"];
const DDQN_FAMILY: &[&str] = &["DDQN", "EID^R_DDQN", "EPR^R_DDQN", "EID^G_DDQN", "EPR^G_DDQN"];
const A2C_FAMILY: &[&str] = &["A2C", "EID^R_A2C", "EID^G_A2C"];
const RACETRACK_MAPS: &[&str] = &["maze", "river-deadend", "barto-big"];

/// The paper's grid: 32 Racetrack runs and 11 MiniGrid runs per seed.
pub const GRID: [Block; 5] = [
    Block { env: "racetrack", maps: RACETRACK_MAPS, variants: DQN_FAMILY },
    Block { env: "racetrack", maps: &["maze"], variants: DDQN_FAMILY },
    Block { env: "racetrack", maps: RACETRACK_MAPS, variants: A2C_FAMILY },
    Block { env: "minigrid", maps: &["zigzag"], variants: DQN_FAMILY },
    Block { env: "minigrid", maps: &["zigzag"], variants: DDQN_FAMILY },
];

/// The measure a claim is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Measure {
    /// Average per-region return over the map.
    ReturnMean,
    /// Variance of the per-region return over the map (compared as a log-ratio).
    ReturnVariance,
    /// Average return over the selected regions.
    ReturnMeanSelected,
    /// Average goal probability over the map.
    GoalMean,
    /// Average goal probability over the selected regions.
    GoalMeanSelected,
    /// Share of the states used for learning that lie in selected regions.
    TrainingShareSelected,
    /// Share of training episodes started in the quarter of start cells nearest the goal.
    StartsNearGoal,
    /// Share of the regions the policy solves: goal probability at least
    /// [`SOLVED_THRESHOLD`] (fixed before any run).
    SolvedShare,
    /// Average return over the selected regions minus that over the map: paired by seed,
    /// the gain in the selected regions minus the gain over the map (a difference in
    /// differences: where the gain lies).
    ReturnSelectedMinusMap,
    /// The same for the goal probability.
    GoalSelectedMinusMap,
    /// The share of the optimum reached, (G/G* + R/R*)/2 over the map's regions, the
    /// calibration's score (docs/decisions.md#baseline-calibration); NaN without an optimum.
    OptimumScore,
}

/// A region counts as solved from this goal probability on ("reaches the goal more often
/// than not"), for [`Measure::SolvedShare`].
pub const SOLVED_THRESHOLD: f64 = 0.5;

impl Measure {
    /// Name in tables and file names.
    pub fn key(self) -> &'static str {
        match self {
            Measure::ReturnMean => "return_mean",
            Measure::ReturnVariance => "return_variance",
            Measure::ReturnMeanSelected => "return_mean_selected",
            Measure::GoalMean => "goal_mean",
            Measure::GoalMeanSelected => "goal_mean_selected",
            Measure::TrainingShareSelected => "training_share_selected",
            Measure::StartsNearGoal => "starts_near_goal",
            Measure::SolvedShare => "solved_share",
            Measure::ReturnSelectedMinusMap => "return_selected_minus_map",
            Measure::GoalSelectedMinusMap => "goal_selected_minus_map",
            Measure::OptimumScore => "optimum_score",
        }
    }

    /// Which way is better, for picking a best training: None for measures that describe
    /// training rather than judge a policy.
    pub fn better(self) -> Option<Direction> {
        match self {
            Measure::ReturnVariance => Some(Direction::Lower),
            Measure::TrainingShareSelected | Measure::StartsNearGoal => None,
            _ => Some(Direction::Higher),
        }
    }

    /// In words.
    pub fn title(self) -> &'static str {
        match self {
            Measure::ReturnMean => "average return over the map",
            Measure::ReturnVariance => "variance of the per-region return",
            Measure::ReturnMeanSelected => "average return, selected regions",
            Measure::GoalMean => "average goal probability",
            Measure::GoalMeanSelected => "average goal probability, selected regions",
            Measure::TrainingShareSelected => "share of training states in selected regions",
            Measure::StartsNearGoal => "share of episodes started nearest the goal",
            Measure::SolvedShare => "share of regions solved (goal probability ≥ 0.5)",
            Measure::ReturnSelectedMinusMap => "gain in the selected regions minus gain over the map, return",
            Measure::GoalSelectedMinusMap => "gain in the selected regions minus gain over the map, goal probability",
            Measure::OptimumScore => "share of the optimum, (G/G* + R/R*)/2",
        }
    }
}

/// The direction a claim states.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// The variant's value is higher.
    Higher,
    /// The variant's value is lower.
    Lower,
}

/// How a claim is tested.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    /// The variant against its baseline, paired by seed (two-sided paired t).
    Paired,
    /// The variant's per-seed value against the fixed value `v` (one-sample two-sided t; no
    /// baseline).
    AtLeast(f64),
    /// The share of the variant's seeds whose value is at least `v`, against one half
    /// (exact two-sided binomial test; no baseline).
    MostSeeds(f64),
}

/// One claim: `variant` against `baseline` on `measure` and `map`.
#[derive(Clone, Copy, Debug)]
pub struct Claim {
    /// The variant with stages.
    pub variant: &'static str,
    /// The baseline it is paired with by seed.
    pub baseline: &'static str,
    /// Map or layout.
    pub map: &'static str,
    /// The measure.
    pub measure: Measure,
    /// What the paper says.
    pub direction: Direction,
    /// How it is tested.
    pub kind: Kind,
}

/// What a figure draws.
#[derive(Clone, Copy, Debug)]
pub enum Panels {
    /// Per-region heat maps of one property on one map, one panel per variant.
    Heat {
        /// Map.
        map: &'static str,
        /// `return` or `goal`.
        property: &'static str,
    },
    /// Bar charts (mean and 95 % interval over seeds) of measures on maps.
    Bars {
        /// Maps.
        maps: &'static [&'static str],
        /// Measures.
        measures: &'static [Measure],
    },
    /// Training-intensity heat maps on one map, one panel per variant.
    Intensity {
        /// Map.
        map: &'static str,
        /// `states` (used for learning) or `starts` (episodes started).
        what: &'static str,
    },
}

/// One of the paper's result figures.
#[derive(Clone, Copy, Debug)]
pub struct Figure {
    /// Its number in the paper.
    pub number: u8,
    /// The paper's caption, shortened.
    pub caption: &'static str,
    /// The variants it shows.
    pub variants: &'static [&'static str],
    /// What it draws.
    pub panels: Panels,
    /// The paper's claim about it, in one sentence.
    pub claim: &'static str,
    /// The claim as paired comparisons (the family Holm's correction is applied to).
    pub tests: &'static [Claim],
}

const fn c(
    variant: &'static str,
    baseline: &'static str,
    map: &'static str,
    measure: Measure,
    direction: Direction,
) -> Claim {
    Claim { variant, baseline, map, measure, direction, kind: Kind::Paired }
}

/// A claim about the variant alone: its per-seed values against `v` (one-sample t).
const fn at_least(variant: &'static str, map: &'static str, measure: Measure, v: f64) -> Claim {
    Claim { variant, baseline: "", map, measure, direction: Direction::Higher, kind: Kind::AtLeast(v) }
}

/// A claim about the variant alone: most of its seeds reach `v` (binomial test).
const fn most(variant: &'static str, map: &'static str, measure: Measure, v: f64) -> Claim {
    Claim { variant, baseline: "", map, measure, direction: Direction::Higher, kind: Kind::MostSeeds(v) }
}

/// What "near-optimal" means in the tests of the paper's text: at least this share of the
/// optimum ([`Measure::OptimumScore`]). Chosen after the first 8-seed Maze results were seen
/// (the report says so): no DQN seed there reached 0.75, so any threshold from 0.75 up gives
/// the same verdict on those runs.
pub const NEAR_OPTIMAL: f64 = 0.9;

/// Tests added to a figure after the first 8-seed Maze results were seen: their own Holm
/// family within the figure, so the pre-declared families keep their size.
#[derive(Clone, Copy, Debug)]
pub struct AddedTests {
    /// The figure.
    pub figure: u8,
    /// Why they were added.
    pub why: &'static str,
    /// The comparisons.
    pub tests: &'static [Claim],
}

/// Where the paper says a gain lies ("in specific areas", "most in the selected regions"):
/// tested as differences in differences, the selected-region gain minus the map gain, paired
/// by seed.
pub const ADDED: &[AddedTests] = &[
    AddedTests {
        figure: 5,
        why: "the paper places the gain \"in specific areas\": the gain in the selected regions minus the gain over the map",
        tests: &[
            c("EID^R_DQN", "DQN", "maze", ReturnSelectedMinusMap, Higher),
            c("EPR^R_DQN", "DQN", "maze", ReturnSelectedMinusMap, Higher),
            c("EID^R_DQN", "DQNPR", "maze", ReturnSelectedMinusMap, Higher),
            c("EPR^R_DQN", "DQNPR", "maze", ReturnSelectedMinusMap, Higher),
        ],
    },
    AddedTests {
        figure: 16,
        why: "the paper says the gain is \"mostly higher in critical areas\": the gain in the selected regions minus the gain over the map",
        tests: &[
            c("EID^G_DQN", "DQN", "maze", GoalSelectedMinusMap, Higher),
            c("EPR^G_DQN", "DQN", "maze", GoalSelectedMinusMap, Higher),
            c("EID^G_DQN", "DQNPR", "maze", GoalSelectedMinusMap, Higher),
            c("EPR^G_DQN", "DQNPR", "maze", GoalSelectedMinusMap, Higher),
            c("EID^G_DQN", "DQN", "river-deadend", GoalSelectedMinusMap, Higher),
            c("EPR^G_DQN", "DQN", "river-deadend", GoalSelectedMinusMap, Higher),
            c("EID^G_DQN", "DQNPR", "river-deadend", GoalSelectedMinusMap, Higher),
            c("EPR^G_DQN", "DQNPR", "river-deadend", GoalSelectedMinusMap, Higher),
        ],
    },
];

/// A claim of the paper's text that no figure's table holds.
#[derive(Clone, Copy, Debug)]
pub struct TextClaim {
    /// Its anchor in the report.
    pub id: &'static str,
    /// Where the paper says it.
    pub section: &'static str,
    /// The paper's words.
    pub quote: &'static str,
    /// Our reading, with any threshold.
    pub claim: &'static str,
    /// Its tests (one Holm family).
    pub tests: &'static [Claim],
}

/// The claims of the paper's text, added after the first 8-seed Maze results were seen.
pub const TEXT_CLAIMS: &[TextClaim] = &[
    TextClaim {
        id: "near-optimal",
        section: "§5.1.1",
        quote: "Note that most of the policies achieved through the DQN algorithm act near-optimal, which makes even slight improvements hard to achieve.",
        claim: "On each Racetrack map, more than half of the DQN seeds reach at least 0.9 of the optimum ((G/G* + R/R*)/2, exact values against value iteration on the MDP).",
        tests: &[
            most("DQN", "maze", OptimumScore, NEAR_OPTIMAL),
            most("DQN", "river-deadend", OptimumScore, NEAR_OPTIMAL),
            most("DQN", "barto-big", OptimumScore, NEAR_OPTIMAL),
        ],
    },
    TextClaim {
        id: "dqn-well-elsewhere",
        section: "§5.1.2",
        quote: "We restrict ourselves to the Maze map, as we have seen in Section 5.1.1 that the DQN already performs quite well for the other maps and, thus, there is only limited potential for further improvement.",
        claim: "On Barto-big and River, DQN's mean share of the optimum is at least 0.9 (one-sample t against 0.9).",
        tests: &[
            at_least("DQN", "river-deadend", OptimumScore, NEAR_OPTIMAL),
            at_least("DQN", "barto-big", OptimumScore, NEAR_OPTIMAL),
        ],
    },
    TextClaim {
        id: "a2c-worse",
        section: "§5.1.3, §6.1.3",
        quote: "…which explains the decreased performance compared to the value-based approaches. … all of the A2C-based algorithms can once again not compete with the value-based approaches.",
        claim: "A2C and its stage variants have a lower average return (objective R) and a lower average goal probability (objective G) than DQN on every Racetrack map, and A2C than DDQN on Maze.",
        tests: &[
            c("A2C", "DQN", "maze", ReturnMean, Lower),
            c("A2C", "DQN", "river-deadend", ReturnMean, Lower),
            c("A2C", "DQN", "barto-big", ReturnMean, Lower),
            c("EID^R_A2C", "DQN", "maze", ReturnMean, Lower),
            c("EID^R_A2C", "DQN", "river-deadend", ReturnMean, Lower),
            c("EID^R_A2C", "DQN", "barto-big", ReturnMean, Lower),
            c("A2C", "DDQN", "maze", ReturnMean, Lower),
            c("A2C", "DQN", "maze", GoalMean, Lower),
            c("A2C", "DQN", "river-deadend", GoalMean, Lower),
            c("A2C", "DQN", "barto-big", GoalMean, Lower),
            c("EID^G_A2C", "DQN", "maze", GoalMean, Lower),
            c("EID^G_A2C", "DQN", "river-deadend", GoalMean, Lower),
            c("EID^G_A2C", "DQN", "barto-big", GoalMean, Lower),
            c("A2C", "DDQN", "maze", GoalMean, Lower),
        ],
    },
];

use Direction::{Higher, Lower};
use Measure::*;

const DQN_R: &[&str] = &["DQN", "DQNPR", "EID^R_DQN", "EPR^R_DQN"];
const DQN_G: &[&str] = &["DQN", "DQNPR", "EID^G_DQN", "EPR^G_DQN"];
const DDQN_R: &[&str] = &["DDQN", "EID^R_DDQN", "EPR^R_DDQN"];
const DDQN_G: &[&str] = &["DDQN", "EID^G_DDQN", "EPR^G_DDQN"];

/// Figs. 5–21 of the paper.
pub const FIGURES: &[Figure] = &[
    Figure {
        number: 5,
        caption: "Return per map cell on Maze (DQN family, objective R)",
        variants: DQN_R,
        panels: Panels::Heat { map: "maze", property: "return" },
        claim: "EID^R_DQN and EPR^R_DQN have a much better return than DQN and DQNPR in specific areas of Maze: the far corners and the dead ends (the selected regions).",
        tests: &[
            c("EID^R_DQN", "DQN", "maze", ReturnMeanSelected, Higher),
            c("EPR^R_DQN", "DQN", "maze", ReturnMeanSelected, Higher),
            c("EID^R_DQN", "DQNPR", "maze", ReturnMeanSelected, Higher),
            c("EPR^R_DQN", "DQNPR", "maze", ReturnMeanSelected, Higher),
        ],
    },
    Figure {
        number: 6,
        caption: "Variance and average of return (DQN family, objective R, all maps)",
        variants: DQN_R,
        panels: Panels::Bars { maps: RACETRACK_MAPS, measures: &[ReturnVariance, ReturnMean] },
        claim: "Evaluation stages mostly reduce the variance of the per-cell return (by up to about 40 %, most clearly on Maze) and slightly raise the average return.",
        tests: &[
            c("EID^R_DQN", "DQN", "maze", ReturnVariance, Lower),
            c("EPR^R_DQN", "DQN", "maze", ReturnVariance, Lower),
            c("EID^R_DQN", "DQNPR", "maze", ReturnVariance, Lower),
            c("EPR^R_DQN", "DQNPR", "maze", ReturnVariance, Lower),
            c("EID^R_DQN", "DQN", "river-deadend", ReturnVariance, Lower),
            c("EPR^R_DQN", "DQN", "river-deadend", ReturnVariance, Lower),
            c("EID^R_DQN", "DQNPR", "river-deadend", ReturnVariance, Lower),
            c("EPR^R_DQN", "DQNPR", "river-deadend", ReturnVariance, Lower),
            c("EID^R_DQN", "DQN", "barto-big", ReturnVariance, Lower),
            c("EPR^R_DQN", "DQN", "barto-big", ReturnVariance, Lower),
            c("EID^R_DQN", "DQNPR", "barto-big", ReturnVariance, Lower),
            c("EPR^R_DQN", "DQNPR", "barto-big", ReturnVariance, Lower),
            c("EID^R_DQN", "DQN", "maze", ReturnMean, Higher),
            c("EPR^R_DQN", "DQN", "maze", ReturnMean, Higher),
            c("EID^R_DQN", "DQNPR", "maze", ReturnMean, Higher),
            c("EPR^R_DQN", "DQNPR", "maze", ReturnMean, Higher),
            c("EID^R_DQN", "DQN", "river-deadend", ReturnMean, Higher),
            c("EPR^R_DQN", "DQN", "river-deadend", ReturnMean, Higher),
            c("EID^R_DQN", "DQNPR", "river-deadend", ReturnMean, Higher),
            c("EPR^R_DQN", "DQNPR", "river-deadend", ReturnMean, Higher),
            c("EID^R_DQN", "DQN", "barto-big", ReturnMean, Higher),
            c("EPR^R_DQN", "DQN", "barto-big", ReturnMean, Higher),
            c("EID^R_DQN", "DQNPR", "barto-big", ReturnMean, Higher),
            c("EPR^R_DQN", "DQNPR", "barto-big", ReturnMean, Higher),
        ],
    },
    Figure {
        number: 7,
        caption: "Number of times each cell was encountered during training on River",
        variants: &["DQN", "EID^R_DQN", "EPR^R_DQN"],
        panels: Panels::Intensity { map: "river-deadend", what: "states" },
        claim: "EID and EPR focus training on the critical parts of River, where DQN's training is spread fairly evenly.",
        tests: &[
            c("EID^R_DQN", "DQN", "river-deadend", TrainingShareSelected, Higher),
            c("EPR^R_DQN", "DQN", "river-deadend", TrainingShareSelected, Higher),
        ],
    },
    Figure {
        number: 8,
        caption: "Return per map cell on Maze (DDQN family, objective R)",
        variants: DDQN_R,
        panels: Panels::Heat { map: "maze", property: "return" },
        claim: "EID^R_DDQN and EPR^R_DDQN improve on DDQN in the selected regions of Maze, the dead ends and the top right corner.",
        tests: &[
            c("EID^R_DDQN", "DDQN", "maze", ReturnMeanSelected, Higher),
            c("EPR^R_DDQN", "DDQN", "maze", ReturnMeanSelected, Higher),
        ],
    },
    Figure {
        number: 9,
        caption: "Average of return on Maze (DDQN family, objective R): whole map and selected regions",
        variants: DDQN_R,
        panels: Panels::Bars { maps: &["maze"], measures: &[ReturnMean, ReturnMeanSelected] },
        claim: "Over the whole map the three perform roughly equally; over the selected regions the average return is clearly increased by both stage variants.",
        tests: &[
            c("EID^R_DDQN", "DDQN", "maze", ReturnMeanSelected, Higher),
            c("EPR^R_DDQN", "DDQN", "maze", ReturnMeanSelected, Higher),
        ],
    },
    Figure {
        number: 10,
        caption: "Return per map cell on Maze (A2C, objective R)",
        variants: &["A2C", "EID^R_A2C"],
        panels: Panels::Heat { map: "maze", property: "return" },
        claim: "EID^R_A2C solves a larger part of Maze than plain A2C.",
        tests: &[c("EID^R_A2C", "A2C", "maze", SolvedShare, Higher)],
    },
    Figure {
        number: 11,
        caption: "Average of return across the entire map (A2C, objective R)",
        variants: &["A2C", "EID^R_A2C"],
        panels: Panels::Bars { maps: RACETRACK_MAPS, measures: &[ReturnMean] },
        claim: "EID^R_A2C has a slightly increased average return compared to A2C.",
        tests: &[
            c("EID^R_A2C", "A2C", "maze", ReturnMean, Higher),
            c("EID^R_A2C", "A2C", "river-deadend", ReturnMean, Higher),
            c("EID^R_A2C", "A2C", "barto-big", ReturnMean, Higher),
        ],
    },
    Figure {
        number: 12,
        caption: "Return per cell on MiniGrid (DQN family, objective R)",
        variants: DQN_R,
        panels: Panels::Heat { map: "zigzag", property: "return" },
        claim: "EID^R_DQN and EPR^R_DQN perform better than DQN especially at the top of the grid, far from the goal (the selected regions).",
        tests: &[
            c("EID^R_DQN", "DQN", "zigzag", ReturnMeanSelected, Higher),
            c("EPR^R_DQN", "DQN", "zigzag", ReturnMeanSelected, Higher),
        ],
    },
    Figure {
        number: 13,
        caption: "Return on MiniGrid (DQN family, objective R): whole grid and selected regions",
        variants: DQN_R,
        panels: Panels::Bars { maps: &["zigzag"], measures: &[ReturnMean, ReturnMeanSelected] },
        claim: "Both stage variants outperform DQN and DQNPR over the whole grid and in particular over the selected regions.",
        tests: &[
            c("EID^R_DQN", "DQN", "zigzag", ReturnMean, Higher),
            c("EPR^R_DQN", "DQN", "zigzag", ReturnMean, Higher),
            c("EID^R_DQN", "DQNPR", "zigzag", ReturnMean, Higher),
            c("EPR^R_DQN", "DQNPR", "zigzag", ReturnMean, Higher),
            c("EID^R_DQN", "DQN", "zigzag", ReturnMeanSelected, Higher),
            c("EPR^R_DQN", "DQN", "zigzag", ReturnMeanSelected, Higher),
            c("EID^R_DQN", "DQNPR", "zigzag", ReturnMeanSelected, Higher),
            c("EPR^R_DQN", "DQNPR", "zigzag", ReturnMeanSelected, Higher),
        ],
    },
    Figure {
        number: 14,
        caption: "Return per cell on MiniGrid (DDQN family, objective R)",
        variants: DDQN_R,
        panels: Panels::Heat { map: "zigzag", property: "return" },
        claim: "All perform similarly (EID^R_DDQN seems slightly better, EPR^R_DDQN slightly worse than DDQN, an impression the paper's next paragraph revises with Fig. 15). A claim of similarity is not a difference a paired test can support; Fig. 15 tests these variants on the same measures.",
        tests: &[],
    },
    Figure {
        number: 15,
        caption: "Return on MiniGrid (DDQN family, objective R): whole grid and selected regions",
        variants: DDQN_R,
        panels: Panels::Bars { maps: &["zigzag"], measures: &[ReturnMean, ReturnMeanSelected] },
        claim: "Both stage variants slightly improve the average return, and significantly increase it over the selected regions, especially EPR^R_DDQN.",
        tests: &[
            c("EID^R_DDQN", "DDQN", "zigzag", ReturnMean, Higher),
            c("EPR^R_DDQN", "DDQN", "zigzag", ReturnMean, Higher),
            c("EID^R_DDQN", "DDQN", "zigzag", ReturnMeanSelected, Higher),
            c("EPR^R_DDQN", "DDQN", "zigzag", ReturnMeanSelected, Higher),
        ],
    },
    Figure {
        number: 16,
        caption: "Average goal probability, DQN family with objective G: all maps; selected regions of Maze and River",
        variants: DQN_G,
        panels: Panels::Bars { maps: RACETRACK_MAPS, measures: &[GoalMean, GoalMeanSelected] },
        claim: "On Maze and River the stage variants raise the average goal probability, most in the selected regions; on Barto-big they do not.",
        tests: &[
            c("EID^G_DQN", "DQN", "maze", GoalMean, Higher),
            c("EPR^G_DQN", "DQN", "maze", GoalMean, Higher),
            c("EID^G_DQN", "DQNPR", "maze", GoalMean, Higher),
            c("EPR^G_DQN", "DQNPR", "maze", GoalMean, Higher),
            c("EID^G_DQN", "DQN", "river-deadend", GoalMean, Higher),
            c("EPR^G_DQN", "DQN", "river-deadend", GoalMean, Higher),
            c("EID^G_DQN", "DQNPR", "river-deadend", GoalMean, Higher),
            c("EPR^G_DQN", "DQNPR", "river-deadend", GoalMean, Higher),
            c("EID^G_DQN", "DQN", "maze", GoalMeanSelected, Higher),
            c("EPR^G_DQN", "DQN", "maze", GoalMeanSelected, Higher),
            c("EID^G_DQN", "DQNPR", "maze", GoalMeanSelected, Higher),
            c("EPR^G_DQN", "DQNPR", "maze", GoalMeanSelected, Higher),
            c("EID^G_DQN", "DQN", "river-deadend", GoalMeanSelected, Higher),
            c("EPR^G_DQN", "DQN", "river-deadend", GoalMeanSelected, Higher),
            c("EID^G_DQN", "DQNPR", "river-deadend", GoalMeanSelected, Higher),
            c("EPR^G_DQN", "DQNPR", "river-deadend", GoalMeanSelected, Higher),
        ],
    },
    Figure {
        number: 17,
        caption: "Average goal probability on Maze, DDQN family with objective G: whole map and selected regions",
        variants: DDQN_G,
        panels: Panels::Bars { maps: &["maze"], measures: &[GoalMean, GoalMeanSelected] },
        claim: "All three perform similarly across the map; EID^G_DDQN and EPR^G_DDQN clearly improve the goal probability in the selected regions.",
        tests: &[
            c("EID^G_DDQN", "DDQN", "maze", GoalMeanSelected, Higher),
            c("EPR^G_DDQN", "DDQN", "maze", GoalMeanSelected, Higher),
        ],
    },
    Figure {
        number: 18,
        caption: "Average goal probability, A2C with objective G, all maps",
        variants: &["A2C", "EID^G_A2C"],
        panels: Panels::Bars { maps: RACETRACK_MAPS, measures: &[GoalMean] },
        claim: "On Barto-big EID^G_A2C significantly increases the goal probability; on River both perform roughly equally.",
        tests: &[c("EID^G_A2C", "A2C", "barto-big", GoalMean, Higher)],
    },
    Figure {
        number: 19,
        caption: "Number of episodes started in each cell, A2C vs EID^G_A2C (Barto-big)",
        variants: &["A2C", "EID^G_A2C"],
        panels: Panels::Intensity { map: "barto-big", what: "starts" },
        claim: "A2C starts uniformly over the map, EID^G_A2C significantly less where the task is already learned: close to the goal line.",
        tests: &[c("EID^G_A2C", "A2C", "barto-big", StartsNearGoal, Lower)],
    },
    Figure {
        number: 20,
        caption: "Average goal probability on MiniGrid, DQN family with objective G: whole grid and selected regions",
        variants: DQN_G,
        panels: Panels::Bars { maps: &["zigzag"], measures: &[GoalMean, GoalMeanSelected] },
        claim: "Evaluation stages improve the goal probability over the whole grid and especially in the selected regions.",
        tests: &[
            c("EID^G_DQN", "DQN", "zigzag", GoalMean, Higher),
            c("EPR^G_DQN", "DQN", "zigzag", GoalMean, Higher),
            c("EID^G_DQN", "DQNPR", "zigzag", GoalMean, Higher),
            c("EPR^G_DQN", "DQNPR", "zigzag", GoalMean, Higher),
            c("EID^G_DQN", "DQN", "zigzag", GoalMeanSelected, Higher),
            c("EPR^G_DQN", "DQN", "zigzag", GoalMeanSelected, Higher),
            c("EID^G_DQN", "DQNPR", "zigzag", GoalMeanSelected, Higher),
            c("EPR^G_DQN", "DQNPR", "zigzag", GoalMeanSelected, Higher),
        ],
    },
    Figure {
        number: 21,
        caption: "Average goal probability on MiniGrid, DDQN family with objective G: whole grid and selected regions",
        variants: DDQN_G,
        panels: Panels::Bars { maps: &["zigzag"], measures: &[GoalMean, GoalMeanSelected] },
        claim: "Over the grid EID^G_DDQN is roughly equal or slightly worse and EPR^G_DDQN significantly better than DDQN; in the selected regions both improve, especially EPR^G_DDQN.",
        tests: &[
            c("EPR^G_DDQN", "DDQN", "zigzag", GoalMean, Higher),
            c("EID^G_DDQN", "DDQN", "zigzag", GoalMeanSelected, Higher),
            c("EPR^G_DDQN", "DDQN", "zigzag", GoalMeanSelected, Higher),
        ],
    },
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_has_the_papers_43_runs_per_seed() {
        let count =
            |env: &str| GRID.iter().filter(|b| b.env == env).map(|b| b.maps.len() * b.variants.len()).sum::<usize>();
        assert_eq!(count("racetrack"), 32);
        assert_eq!(count("minigrid"), 11);
    }

    #[test]
    fn every_figure_tests_variants_the_grid_runs() {
        let added = ADDED.iter().map(|a| (a.figure, a.tests));
        let text = TEXT_CLAIMS.iter().map(|t| (0, t.tests));
        for (number, tests) in FIGURES.iter().map(|f| (f.number, f.tests)).chain(added).chain(text) {
            for t in tests {
                for v in [t.variant, t.baseline].into_iter().filter(|v| !v.is_empty()) {
                    assert!(
                        GRID.iter().any(|b| b.maps.contains(&t.map) && b.variants.contains(&v)),
                        "Fig. {number}: {v} on {} is not in the grid",
                        t.map
                    );
                }
            }
        }
        assert_eq!(FIGURES.iter().map(|f| f.number).collect::<Vec<_>>(), (5..=21).collect::<Vec<_>>());
        assert!(ADDED.iter().all(|a| FIGURES.iter().any(|f| f.number == a.figure)));
    }
}
