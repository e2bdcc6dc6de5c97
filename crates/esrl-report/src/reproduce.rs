//! The report of `esrl reproduce`: for each of the paper's result figures (Figs. 5–21, see
//! [`crate::paper`]) the same kind of figure made from our runs, the paper's claim, our
//! paired measurement and a verdict; learning curves of the stage evaluations.
//!
//! The verdict rule is fixed in advance and printed in the report: each claim is a paired
//! comparison by seed; its p-value is the two-sided paired t-test's, Holm-adjusted over the
//! figure's comparisons that were tested (the figure's verdict says how many of all). A
//! comparison *supports* the claim when the adjusted p < 0.05 and the mean difference has the
//! claimed sign, *contradicts* it when p < 0.05 and the sign is the other, and is
//! *inconclusive* otherwise; *undefined* when the t-test has no answer (non-finite values, no
//! spread), *missing* with fewer than two paired seeds. The Wilcoxon signed-rank p-value
//! (exact) and its Holm adjustment are reported beside it as a check that needs no normality.

use crate::compare::share;
use crate::paired::{binomial_two_sided, holm, paired, Paired};
use crate::paper::{Claim, Direction, Figure, Kind, Measure, Panels, ADDED, FIGURES, SOLVED_THRESHOLD, TEXT_CLAIMS};
use crate::write_atomic;
use esrl_env::GridLayout;
use esrl_plot::barchart::{Bar, BarChart};
use esrl_plot::mapview::{HeatValues, MapPanels, Panel};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// What the report needs of one finished run.
#[derive(Clone, Debug)]
pub struct RunData {
    /// Variant name (`DQN`, `EID^R_DQN`, ...).
    pub variant: String,
    /// Map or layout name.
    pub map: String,
    /// Seed.
    pub seed: u64,
    /// Goal probability per region.
    pub goal: Vec<f64>,
    /// Discounted return per region.
    pub ret: Vec<f64>,
    /// Episodes started per region.
    pub starts: Vec<f64>,
    /// States used for learning per region's cell.
    pub states: Vec<f64>,
    /// Per stage: (episode, mean E, mean E over the selected regions).
    pub stages: Vec<(u64, f64, f64)>,
    /// A baseline's (a run without stages) policy snapshots evaluated at its variants' stage
    /// points, for both objectives; empty for a run with stages.
    pub baseline_curve: Vec<CurvePoint>,
}

/// A baseline's policy snapshot evaluated: mean E over all regions and over the selected
/// ones, for the goal objective (the goal probability) and the return objective (the
/// normalised return), as a stage evaluates its variant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurvePoint {
    /// The snapshot's episode.
    pub episode: u64,
    /// Mean E for the goal objective.
    pub goal: f64,
    /// The same over the selected regions.
    pub goal_selected: f64,
    /// Mean E for the return objective.
    pub ret: f64,
    /// The same over the selected regions.
    pub ret_selected: f64,
}

/// A map's picture data.
#[derive(Clone, Debug)]
pub struct MapInfo {
    /// The grid.
    pub layout: GridLayout,
    /// Each region's cell.
    pub region_cells: Vec<(u16, u16)>,
    /// Selected regions.
    pub selected: Vec<bool>,
    /// Regions in the quarter nearest the goal.
    pub near_goal: Vec<bool>,
    /// The optimum over all policies per region (goal probability, discounted return), in
    /// `region_cells` order, where the map is finite (`esrl optimal`).
    pub optimum: Option<(Vec<f64>, Vec<f64>)>,
}

fn mean_of(values: &[f64], mask: Option<&[bool]>) -> f64 {
    let (s, n) = values
        .iter()
        .enumerate()
        .filter(|(i, _)| mask.is_none_or(|m| m[*i]))
        .fold((0.0, 0usize), |(s, n), (_, v)| (s + v, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

impl MapInfo {
    /// A figure of panels on this map, with no panels yet.
    fn panels(&self) -> MapPanels<'_> {
        MapPanels {
            layout: &self.layout,
            region_cells: &self.region_cells,
            selected: Some(&self.selected),
            panels: Vec::new(),
            scale: HeatValues { values: Vec::new(), lo: 0.0, hi: 1.0, label: String::new(), diverging: false },
            title: Vec::new(),
        }
    }
}

impl RunData {
    /// The run's value of `m` (for a variance: the variance itself; tests take its log).
    pub fn measure(&self, m: Measure, map: &MapInfo) -> f64 {
        let sel = Some(map.selected.as_slice());
        match m {
            Measure::ReturnMean => mean_of(&self.ret, None),
            Measure::ReturnVariance => {
                let mu = mean_of(&self.ret, None);
                self.ret.iter().map(|v| (v - mu).powi(2)).sum::<f64>() / self.ret.len().max(1) as f64
            }
            Measure::ReturnMeanSelected => mean_of(&self.ret, sel),
            Measure::GoalMean => mean_of(&self.goal, None),
            Measure::GoalMeanSelected => mean_of(&self.goal, sel),
            Measure::TrainingShareSelected => {
                let total: f64 = self.states.iter().sum();
                let s: f64 = self.states.iter().zip(&map.selected).filter(|(_, &s)| s).map(|(v, _)| v).sum();
                s / total
            }
            Measure::StartsNearGoal => {
                let total: f64 = self.starts.iter().sum();
                let s: f64 = self.starts.iter().zip(&map.near_goal).filter(|(_, &s)| s).map(|(v, _)| v).sum();
                s / total
            }
            Measure::SolvedShare => {
                let solved = self.goal.iter().filter(|&&g| g >= SOLVED_THRESHOLD).count();
                if self.goal.is_empty() {
                    f64::NAN
                } else {
                    solved as f64 / self.goal.len() as f64
                }
            }
            Measure::ReturnSelectedMinusMap => mean_of(&self.ret, sel) - mean_of(&self.ret, None),
            Measure::GoalSelectedMinusMap => mean_of(&self.goal, sel) - mean_of(&self.goal, None),
            Measure::OptimumScore => match &map.optimum {
                Some((g, r)) if g.len() == self.goal.len() && r.len() == self.ret.len() => {
                    let (gs, rs) = (
                        share(mean_of(&self.goal, None), mean_of(g, None)),
                        share(mean_of(&self.ret, None), mean_of(r, None)),
                    );
                    (gs + rs) / 2.0
                }
                _ => f64::NAN,
            },
        }
    }
}

/// The paper's best-of-N reading: the seed of `variant` on `map` whose value of `m` is best
/// (the largest; the smallest for the variance; the lowest seed on ties; NaN never wins).
/// None where `m` has no better direction.
fn best_run<'r>(runs: &'r [RunData], variant: &str, map: &str, info: &MapInfo, m: Measure) -> Option<&'r RunData> {
    let dir = m.better()?;
    let mut best: Option<(&RunData, f64)> = None;
    for r in runs.iter().filter(|r| r.variant == variant && r.map == map) {
        let v = r.measure(m, info);
        if v.is_nan() {
            continue;
        }
        let better = match best {
            None => true,
            Some((b, bv)) => match dir {
                Direction::Higher => v > bv || (v == bv && r.seed < b.seed),
                Direction::Lower => v < bv || (v == bv && r.seed < b.seed),
            },
        };
        if better {
            best = Some((r, v));
        }
    }
    best.map(|(r, _)| r)
}

/// One tested comparison with its statistics.
#[derive(Clone, Debug)]
pub struct Tested {
    /// The claim.
    pub claim: Claim,
    /// Paired statistics (of ln values for variances; against the fixed value for a
    /// one-sample claim); None with fewer than two pairs.
    pub stats: Option<Paired>,
    /// A claim about most seeds: (seeds at the value, seeds, exact two-sided binomial p).
    pub binomial: Option<(usize, usize, f64)>,
    /// Seeds run for both the variant and the baseline.
    pub pairs: usize,
    /// The best-of-N reading: the variant's best training's value minus the baseline's
    /// (ln values for variances), each picked by the measure compared.
    pub best_difference: f64,
    /// Holm-adjusted p-value of the verdict's test, over the figure's (or text claim's) family.
    pub holm_t: f64,
    /// Holm-adjusted Wilcoxon p-value (same family).
    pub holm_wilcoxon: f64,
    /// Holm-adjusted Welch p-value (same family).
    pub holm_welch: f64,
    /// Holm-adjusted p-value over every distinct comparison the report tested.
    pub holm_report: f64,
    /// Tested comparisons in this family.
    pub family: usize,
    /// The verdict with the family's Holm.
    pub verdict: Verdict,
    /// The same with the report-wide Holm.
    pub verdict_report: Verdict,
}

/// What a comparison's test says of its claim.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Adjusted p < 0.05 with the claimed sign.
    Supports,
    /// Adjusted p < 0.05 with the other sign.
    Contradicts,
    /// Adjusted p ≥ 0.05.
    Inconclusive,
    /// The comparison has no answer (values not finite, too few seeds).
    Undefined,
    /// The runs it needs were not found.
    Missing,
}

impl Verdict {
    /// The word the report prints.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Supports => "supports",
            Verdict::Contradicts => "contradicts",
            Verdict::Inconclusive => "inconclusive",
            Verdict::Undefined => "undefined",
            Verdict::Missing => "missing",
        }
    }
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Tested {
    /// The raw p-value the verdict reads: the paired (or one-sample) t-test's, or the
    /// binomial test's for a claim about most seeds; NaN when undefined.
    pub fn p(&self) -> f64 {
        match (&self.binomial, &self.stats) {
            (Some(b), _) => b.2,
            (None, Some(s)) => s.t_p,
            _ => f64::NAN,
        }
    }

    /// Whether the comparison has an answer.
    pub fn defined(&self) -> bool {
        !self.p().is_nan()
    }

    /// Whether the result has the claimed sign.
    fn agrees(&self) -> bool {
        let higher = match (&self.binomial, &self.stats) {
            (Some((k, n, _)), _) => 2 * k > *n,
            (None, Some(s)) => s.mean > 0.0,
            _ => return false,
        };
        let lower = match (&self.binomial, &self.stats) {
            (Some((k, n, _)), _) => 2 * k < *n,
            (None, Some(s)) => s.mean < 0.0,
            _ => return false,
        };
        match self.claim.direction {
            Direction::Higher => higher,
            Direction::Lower => lower,
        }
    }
}

/// The verdict of a two-sided test: *supports* at adjusted p < 0.05 with the claimed sign,
/// *contradicts* at adjusted p < 0.05 with the other sign, else *inconclusive*.
pub fn verdict(defined: bool, adjusted_p: f64, agrees: bool) -> Verdict {
    if !defined {
        Verdict::Undefined
    } else if adjusted_p < 0.05 && agrees {
        Verdict::Supports
    } else if adjusted_p < 0.05 {
        Verdict::Contradicts
    } else {
        Verdict::Inconclusive
    }
}

/// How a claim's measure is compared: variances as their logarithm.
fn compared(c: &Claim, x: f64) -> f64 {
    if c.measure == Measure::ReturnVariance {
        x.ln()
    } else {
        x
    }
}

/// The per-seed values of a claim, in seed order: (variant, baseline) for seeds that ran
/// both; for a claim about the variant alone, the baseline is the claim's fixed value.
fn pairs(runs: &[RunData], maps: &BTreeMap<String, MapInfo>, c: &Claim) -> (Vec<f64>, Vec<f64>) {
    let Some(map) = maps.get(c.map) else { return (Vec::new(), Vec::new()) };
    let of = |v: &str| -> BTreeMap<u64, f64> {
        runs.iter().filter(|r| r.variant == v && r.map == c.map).map(|r| (r.seed, r.measure(c.measure, map))).collect()
    };
    let a = of(c.variant);
    match c.kind {
        Kind::AtLeast(v) | Kind::MostSeeds(v) => {
            let a: Vec<f64> = a.values().map(|&x| compared(c, x)).collect();
            let n = a.len();
            (a, vec![v; n])
        }
        Kind::Paired => {
            let b = of(c.baseline);
            let seeds: Vec<u64> = a.keys().filter(|s| b.contains_key(s)).copied().collect();
            (seeds.iter().map(|s| compared(c, a[s])).collect(), seeds.iter().map(|s| compared(c, b[s])).collect())
        }
    }
}

/// The level at which a comparison of a family of `m` tested comparisons needs its raw
/// p-value for Holm's first step: the power calculation's α (conservative for the later
/// steps).
fn family_alpha(m: usize) -> f64 {
    0.05 / m.max(1) as f64
}

/// Tests a figure's claims: Holm over the comparisons that were tested (at least two paired
/// seeds with a defined t-test); the report-wide Holm is filled in by [`test_report`].
pub fn test_figure(f: &Figure, runs: &[RunData], maps: &BTreeMap<String, MapInfo>) -> Vec<Tested> {
    test_family(f.number as u64 * 100, f.tests, runs, maps)
}

/// Tests one family of claims; `seed_base + k` names the bootstrap stream of claim `k`.
pub fn test_family(
    seed_base: u64,
    claims: &[Claim],
    runs: &[RunData],
    maps: &BTreeMap<String, MapInfo>,
) -> Vec<Tested> {
    let paired_sets: Vec<(Vec<f64>, Vec<f64>)> = claims.iter().map(|c| pairs(runs, maps, c)).collect();
    let stats_at = |alpha: f64| -> Vec<Option<Paired>> {
        paired_sets
            .iter()
            .enumerate()
            .map(|(k, (a, b))| (a.len() >= 2).then(|| paired(a, b, seed_base + k as u64, alpha)))
            .collect()
    };
    let binomials: Vec<Option<(usize, usize, f64)>> = claims
        .iter()
        .zip(&paired_sets)
        .map(|(c, (a, _))| match c.kind {
            Kind::MostSeeds(v) if a.len() >= 2 && a.iter().all(|x| x.is_finite()) => {
                let k = a.iter().filter(|&&x| x >= v).count();
                Some((k, a.len(), binomial_two_sided(k, a.len())))
            }
            _ => None,
        })
        .collect();
    let p_of = |i: usize, s: &Option<Paired>| -> f64 {
        match (&binomials[i], s) {
            (Some(b), _) => b.2,
            (None, Some(s)) => s.t_p,
            _ => f64::NAN,
        }
    };
    // The family is known once the statistics are: then the power at its level.
    let first = stats_at(0.05);
    let tested = (0..claims.len()).filter(|&i| !p_of(i, &first[i]).is_nan()).count();
    let stats = stats_at(family_alpha(tested));
    let present: Vec<usize> = (0..claims.len()).filter(|&i| !p_of(i, &stats[i]).is_nan()).collect();
    let adjust = |p: &dyn Fn(usize) -> f64| {
        let adjusted = holm(&present.iter().map(|&i| p(i)).collect::<Vec<_>>());
        let mut all = vec![f64::NAN; claims.len()];
        for (k, &i) in present.iter().enumerate() {
            all[i] = adjusted[k];
        }
        all
    };
    let ht = adjust(&|i| p_of(i, &stats[i]));
    let stats_ref = &stats;
    let side = |get: fn(&Paired) -> f64| move |i: usize| stats_ref[i].as_ref().map_or(f64::NAN, get);
    let hw = adjust(&side(|s| s.wilcoxon_p));
    let hwe = adjust(&side(|s| s.welch_p));
    claims
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let best_difference = maps
                .get(c.map)
                .and_then(|info| {
                    let v = best_run(runs, c.variant, c.map, info, c.measure)?.measure(c.measure, info);
                    let b = match c.kind {
                        Kind::Paired => {
                            compared(c, best_run(runs, c.baseline, c.map, info, c.measure)?.measure(c.measure, info))
                        }
                        Kind::AtLeast(x) | Kind::MostSeeds(x) => x,
                    };
                    Some(compared(c, v) - b)
                })
                .unwrap_or(f64::NAN);
            let pairs = paired_sets[i].0.len();
            let mut t = Tested {
                claim: *c,
                stats: stats[i].clone(),
                binomial: binomials[i],
                pairs,
                best_difference,
                holm_t: ht[i],
                holm_wilcoxon: hw[i],
                holm_welch: hwe[i],
                holm_report: f64::NAN,
                family: present.len(),
                verdict: Verdict::Missing,
                verdict_report: Verdict::Missing,
            };
            if t.stats.is_some() {
                t.verdict = verdict(t.defined(), ht[i], t.agrees());
                t.verdict_report = t.verdict;
            }
            t
        })
        .collect()
}

/// Per figure its tests and the tests added later; per text claim its tests.
pub type ReportTests = (Vec<(Vec<Tested>, Vec<Tested>)>, Vec<Vec<Tested>>);

/// Every family of the report: per figure its pre-declared comparisons and, after them, the
/// comparisons added later ([`ADDED`], their own family); then the text claims
/// ([`TEXT_CLAIMS`], a family each). Then Holm once over every distinct comparison that was
/// tested (a comparison in two figures counts once), written into each.
pub fn test_report(runs: &[RunData], maps: &BTreeMap<String, MapInfo>) -> ReportTests {
    let figures: Vec<(Vec<Tested>, Vec<Tested>)> = FIGURES
        .iter()
        .map(|f| {
            let added: Vec<Claim> =
                ADDED.iter().filter(|a| a.figure == f.number).flat_map(|a| a.tests.iter().copied()).collect();
            (test_figure(f, runs, maps), test_family(f.number as u64 * 100 + 50, &added, runs, maps))
        })
        .collect();
    let text: Vec<Vec<Tested>> = TEXT_CLAIMS
        .iter()
        .enumerate()
        .map(|(i, t)| test_family(10_000 + 100 * i as u64, t.tests, runs, maps))
        .collect();
    // The distinct tested hypotheses, by claim.
    let mut distinct: BTreeMap<String, f64> = BTreeMap::new();
    let all = figures.iter().flat_map(|(a, b)| a.iter().chain(b)).chain(text.iter().flatten());
    for t in all.filter(|t| t.defined()) {
        distinct.insert(format!("{:?}", t.claim), t.p());
    }
    let keys: Vec<String> = distinct.keys().cloned().collect();
    let adjusted = holm(&distinct.values().copied().collect::<Vec<_>>());
    let report: BTreeMap<String, f64> = keys.into_iter().zip(adjusted).collect();
    let fill = |ts: Vec<Tested>| -> Vec<Tested> {
        ts.into_iter()
            .map(|mut t| {
                if let Some(&p) = report.get(&format!("{:?}", t.claim)).filter(|_| t.defined()) {
                    t.holm_report = p;
                    t.verdict_report = verdict(true, p, t.agrees());
                }
                t
            })
            .collect()
    };
    let figures = figures.into_iter().map(|(a, b)| (fill(a), fill(b))).collect();
    let text = text.into_iter().map(fill).collect();
    (figures, text)
}

/// A figure's verdict from its comparisons; when some were not run (or undefined), how many
/// of the figure's comparisons it rests on.
pub fn figure_verdict(tests: &[Tested]) -> String {
    let n = |v: Verdict| tests.iter().filter(|t| t.verdict == v).count();
    let (sup, con) = (n(Verdict::Supports), n(Verdict::Contradicts));
    let tested = tests.len() - n(Verdict::Missing) - n(Verdict::Undefined);
    if tests.is_empty() {
        return "not tested (no difference claimed)".into();
    }
    if tested == 0 {
        return if n(Verdict::Undefined) > 0 { "undefined".into() } else { "not run".into() };
    }
    let word = if sup > 0 && con > 0 {
        "mixed"
    } else if con > 0 {
        "contradicted"
    } else if sup == tests.len() {
        "supported"
    } else if sup > 0 {
        "partly supported"
    } else {
        "inconclusive"
    };
    if tested < tests.len() {
        format!("{word} ({tested} of {} comparisons tested)", tests.len())
    } else {
        word.into()
    }
}

fn fmt(v: f64) -> String {
    if v.is_nan() {
        "–".into()
    } else if v.abs() >= 100.0 {
        format!("{v:.1}")
    } else if v.abs() >= 1.0 {
        format!("{v:.3}")
    } else {
        format!("{v:.4}")
    }
}

fn fmt_p(p: f64) -> String {
    if p.is_nan() {
        "–".into()
    } else if p < 0.001 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

/// Writes a picture as PNG and SVG.
fn write_picture(out: &Path, stem: &str, png: Vec<u8>, svg: String) -> std::io::Result<()> {
    write_atomic(&out.join(format!("{stem}.png")), &png)?;
    write_atomic(&out.join(format!("{stem}.svg")), svg.as_bytes())
}

/// Mean over seeds of per-region vectors.
fn mean_vec(per_seed: &[&[f64]]) -> Vec<f64> {
    let n = per_seed.len().max(1) as f64;
    let len = per_seed.first().map(|v| v.len()).unwrap_or(0);
    (0..len).map(|i| per_seed.iter().map(|v| v[i]).sum::<f64>() / n).collect()
}

fn slug(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_lowercase() } else { '-' }).collect()
}

/// Per map with an optimum: each variant's share of it (mean over seeds of G/G*, R/R* and
/// the score), and the regret per region (optimum − the variant's mean over seeds) of the
/// return and the goal probability, one panel per variant on one scale.
fn optimum_section(runs: &[RunData], maps: &BTreeMap<String, MapInfo>, out: &Path) -> std::io::Result<String> {
    let mut md = String::new();
    for (name, info) in maps {
        let Some((g_opt, r_opt)) = &info.optimum else { continue };
        let mut variants: Vec<&str> = runs.iter().filter(|r| &r.map == name).map(|r| r.variant.as_str()).collect();
        variants.sort();
        variants.dedup();
        let (gm, rm) = (mean_of(g_opt, None), mean_of(r_opt, None));
        let sel = Some(info.selected.as_slice());
        let (gs, rs) = (mean_of(g_opt, sel), mean_of(r_opt, sel));
        let _ = writeln!(
            md,
            "\n### {name}\n\nOptimum: goal probability {} (selected regions {}), discounted return {} (selected {}).\n\n| variant | seeds | R/R* | R/R*, selected | G/G* | G/G*, selected | score (G/G* + R/R*)/2 |\n|---|---|---|---|---|---|---|",
            fmt(gm),
            fmt(gs),
            fmt(rm),
            fmt(rs)
        );
        for v in &variants {
            let of: Vec<&RunData> = runs.iter().filter(|r| &r.map == name && r.variant == *v).collect();
            let mean = |f: &dyn Fn(&RunData) -> f64| of.iter().map(|r| f(r)).sum::<f64>() / of.len() as f64;
            let _ = writeln!(
                md,
                "| {v} | {} | {} | {} | {} | {} | {} |",
                of.len(),
                fmt(mean(&|r| share(mean_of(&r.ret, None), rm))),
                fmt(mean(&|r| share(mean_of(&r.ret, sel), rs))),
                fmt(mean(&|r| share(mean_of(&r.goal, None), gm))),
                fmt(mean(&|r| share(mean_of(&r.goal, sel), gs))),
                fmt(mean(&|r| r.measure(Measure::OptimumScore, info)))
            );
        }
        for (what, opt, label) in [("return", r_opt, "discounted return"), ("goal", g_opt, "goal probability")] {
            let panels: Vec<Panel> = variants
                .iter()
                .map(|v| {
                    let per: Vec<&[f64]> = runs
                        .iter()
                        .filter(|r| &r.map == name && r.variant == *v)
                        .map(|r| if what == "return" { r.ret.as_slice() } else { r.goal.as_slice() })
                        .collect();
                    let mean = mean_vec(&per);
                    Panel {
                        caption: format!("{v} ({} seeds)", per.len()),
                        values: opt.iter().zip(&mean).map(|(o, m)| o - m).collect(),
                    }
                })
                .collect();
            let hi = panels.iter().flat_map(|p| p.values.iter().copied()).filter(|v| v.is_finite()).fold(0.0, f64::max);
            let stem = format!("regret-{}-{what}", slug(name));
            let figure = MapPanels {
                panels,
                scale: HeatValues {
                    values: Vec::new(),
                    lo: 0.0,
                    hi: if hi > 0.0 { hi } else { 1.0 },
                    label: format!("regret: optimal - mean {label}"),
                    diverging: false,
                },
                title: vec![format!(
                    "Regret of the {label} per region on {name}: the optimum minus the mean over seeds"
                )],
                ..info.panels()
            };
            write_picture(out, &stem, figure.to_png(), figure.to_svg())?;
            let _ = writeln!(md, "\n![regret of the {label} on {name}]({stem}.png)");
        }
    }
    Ok(md)
}

/// Heat-map panels of one figure: per variant the mean over seeds, one colour scale; per
/// stage variant the paired mean difference to the figure's first variant, a symmetric
/// scale. Returns the Markdown of the panels.
fn heat_panels(
    f: &Figure,
    map_name: &str,
    what: &str,
    runs: &[RunData],
    map: &MapInfo,
    out: &Path,
) -> std::io::Result<String> {
    fn get<'r>(r: &'r RunData, what: &str) -> &'r [f64] {
        match what {
            "return" => &r.ret,
            "goal" => &r.goal,
            "starts" => &r.starts,
            _ => &r.states,
        }
    }
    let label = match what {
        "return" => "discounted return",
        "goal" => "goal probability",
        "starts" => "episodes started",
        _ => "states used for learning",
    };
    let per_variant: Vec<(String, Vec<f64>, usize)> = f
        .variants
        .iter()
        .map(|v| {
            let rs: Vec<&[f64]> =
                runs.iter().filter(|r| r.variant == *v && r.map == map_name).map(|r| get(r, what)).collect();
            (v.to_string(), mean_vec(&rs), rs.len())
        })
        .filter(|(_, v, _)| !v.is_empty())
        .collect();
    if per_variant.is_empty() {
        return Ok("(no runs)\n".into());
    }
    let all: Vec<f64> = per_variant.iter().flat_map(|(_, v, _)| v.iter().copied()).filter(|v| v.is_finite()).collect();
    let (lo, hi) =
        (all.iter().copied().fold(f64::INFINITY, f64::min), all.iter().copied().fold(f64::NEG_INFINITY, f64::max));
    let stem = format!("fig{:02}-{}-{}", f.number, slug(map_name), slug(what));
    let seeds: Vec<String> = per_variant.iter().map(|(v, _, n)| format!("{v} {n}")).collect();
    let figure = MapPanels {
        panels: per_variant
            .iter()
            .map(|(v, values, n)| Panel { caption: format!("{v} ({n} seeds)"), values: values.clone() })
            .collect(),
        scale: HeatValues {
            values: Vec::new(),
            lo,
            hi: if hi > lo { hi } else { lo + 1.0 },
            label: format!("{label}, mean over seeds"),
            diverging: false,
        },
        title: vec![format!("Fig. {}: {label} per region on {map_name}, mean over seeds; one scale", f.number)],
        ..map.panels()
    };
    write_picture(out, &stem, figure.to_png(), figure.to_svg())?;
    let mut md = format!("![Fig. {} panels]({stem}.png)\n\nSeeds per panel: {}.\n", f.number, seeds.join(", "));
    // Paired differences to the first variant (the baseline), per region, mean over seeds.
    let base = f.variants[0];
    let mut diffs = Vec::new();
    for v in &f.variants[1..] {
        let mut per_seed: Vec<Vec<f64>> = Vec::new();
        for r in runs.iter().filter(|r| r.variant == *v && r.map == map_name) {
            if let Some(b) = runs.iter().find(|b| b.variant == base && b.map == map_name && b.seed == r.seed) {
                per_seed.push(get(r, what).iter().zip(get(b, what)).map(|(x, y)| x - y).collect());
            }
        }
        if per_seed.is_empty() {
            continue;
        }
        let rows: Vec<&[f64]> = per_seed.iter().map(Vec::as_slice).collect();
        diffs.push((v.to_string(), mean_vec(&rows), per_seed.len()));
    }
    if !diffs.is_empty() {
        let m =
            diffs.iter().flat_map(|(_, d, _)| d.iter()).filter(|x| x.is_finite()).fold(0.0f64, |a, b| a.max(b.abs()));
        let m = if m > 0.0 { m } else { 1.0 };
        let stem = format!("fig{:02}-{}-{}-minus-{}", f.number, slug(map_name), slug(what), slug(base));
        let figure = MapPanels {
            panels: diffs
                .iter()
                .map(|(v, d, n)| Panel { caption: format!("{v} − {base} ({n} seeds)"), values: d.clone() })
                .collect(),
            scale: HeatValues {
                values: Vec::new(),
                lo: -m,
                hi: m,
                label: format!("{label}: variant − {base}"),
                diverging: true,
            },
            title: vec![format!(
                "Fig. {}: paired difference to {base} per region on {map_name} (same seed; mean over seeds); red: variant higher",
                f.number
            )],
            ..map.panels()
        };
        write_picture(out, &stem, figure.to_png(), figure.to_svg())?;
        md.push_str(&format!(
            "\nPaired difference to {base} per region (variant − {base}, same seed; mean over seeds; red where the variant is higher, blue where lower):\n\n![Fig. {} differences]({stem}.png)\n",
            f.number
        ));
    }
    Ok(md)
}

/// Bar charts of one figure: per map and measure, mean and 95 % interval over seeds.
fn bar_panels(
    f: &Figure,
    maps_of: &[&str],
    measures: &[Measure],
    runs: &[RunData],
    maps: &BTreeMap<String, MapInfo>,
    out: &Path,
) -> std::io::Result<String> {
    let mut md = String::new();
    for m in measures {
        for map_name in maps_of {
            let Some(map) = maps.get(*map_name) else { continue };
            let mut bars = Vec::new();
            for v in f.variants {
                let seeds: Vec<(u64, f64)> = runs
                    .iter()
                    .filter(|r| r.variant == *v && r.map == *map_name)
                    .map(|r| (r.seed, r.measure(*m, map)))
                    .collect();
                let vals: Vec<f64> = seeds.iter().map(|s| s.1).collect();
                if vals.is_empty() {
                    continue;
                }
                let iv = esrl_check::stats::mean_interval(&vals);
                let half = if iv.half.is_finite() { iv.half } else { 0.0 };
                bars.push(Bar {
                    label: v.to_string(),
                    value: iv.mean,
                    lo: iv.mean - half,
                    hi: iv.mean + half,
                    marker: None,
                    seeds,
                });
            }
            if bars.is_empty() {
                continue;
            }
            let stem = format!("fig{:02}-{}-{}", f.number, slug(map_name), m.key());
            let chart = BarChart {
                title: format!("Fig. {}: {} on {map_name}", f.number, m.title()),
                ylabel: m.title().into(),
                bars,
                note: "bar: mean over seeds, 95% Student-t interval; dots: each seed, grey lines join one seed's runs"
                    .into(),
            };
            write_picture(out, &stem, chart.to_png(), chart.to_svg())?;
            let _ = writeln!(md, "![{} on {map_name}]({stem}.png)", m.title());
        }
    }
    Ok(md)
}

/// The trainings the best-of-N column picked: per comparison's variant, map and measure,
/// the best seed by that measure.
fn best_trainings(tests: &[Tested], runs: &[RunData], maps: &BTreeMap<String, MapInfo>) -> String {
    let mut seen = std::collections::BTreeSet::new();
    let mut rows = String::new();
    for c in tests.iter().map(|t| t.claim) {
        let Some(info) = maps.get(c.map) else { continue };
        for v in [c.variant, c.baseline].into_iter().filter(|v| !v.is_empty()) {
            if !seen.insert((v, c.map, c.measure.key())) {
                continue;
            }
            let n = runs.iter().filter(|r| r.variant == v && r.map == c.map).count();
            if let Some(b) = best_run(runs, v, c.map, info, c.measure) {
                let _ = writeln!(
                    rows,
                    "| {v} | {} | {} | {n} | {} | {} |",
                    c.map,
                    c.measure.title(),
                    b.seed,
                    fmt(b.measure(c.measure, info))
                );
            }
        }
    }
    if rows.is_empty() {
        return String::new();
    }
    format!("\nBest of N, the trainings it picked (each by the measure compared):\n\n| variant | map | measure | seeds | best seed | value |\n|---|---|---|---|---|---|\n{rows}")
}

/// The rows of a family's comparisons (`declared` claims in it, `report` in the report's
/// family).
fn claims_table(tests: &[Tested], declared: usize, report: usize) -> String {
    if tests.is_empty() {
        return String::new();
    }
    let family = tests.first().map_or(0, |t| t.family);
    let mut body = format!(
        "Holm's families: this table, m = {family} tested of {declared}; the report, M = {report}.\n\n\
| comparison | map | measure | seeds | mean difference | 95% t interval | 95% bootstrap | two-sided p | Holm (m) | Holm (M) | Wilcoxon p (Holm) | Welch p (Holm) | seeds for 80% power at the observed effect [over its interval] | best of N | verdict (M) | verdict |\n\
|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for t in tests {
        let c = t.claim;
        let dir = if c.direction == Direction::Higher { ">" } else { "<" };
        let comparison = match c.kind {
            Kind::Paired => format!("{} {dir} {}", c.variant, c.baseline),
            Kind::AtLeast(v) => format!("{} ≥ {v} (mean over seeds)", c.variant),
            Kind::MostSeeds(v) => format!("most {} seeds ≥ {v}", c.variant),
        };
        let measure = if c.measure == Measure::ReturnVariance {
            "ln variance".to_string()
        } else {
            c.measure.title().to_string()
        };
        let Some(s) = &t.stats else {
            let _ = writeln!(
                body,
                "| {comparison} | {} | {measure} | {} | – | – | – | – | – | – | – | – | – | {} | missing | missing |",
                c.map,
                t.pairs,
                fmt(t.best_difference)
            );
            continue;
        };
        let boot = if s.n >= 5 { format!("[{}, {}]", fmt(s.bootstrap.0), fmt(s.bootstrap.1)) } else { "–".into() };
        // No number: ∞ where the interval contains 0, else more than the search goes.
        let contains_zero = s.t_interval.0 <= 0.0 && s.t_interval.1 >= 0.0;
        let seeds = |n: Option<usize>| match n {
            Some(n) => n.to_string(),
            None if contains_zero => "∞".to_string(),
            None => format!("> {}", crate::paired::MAX_POWER_SEEDS),
        };
        let power = match s.seeds_for_power.filter(|_| t.binomial.is_none()) {
            None => "–".to_string(),
            Some(n) => {
                let (far, near) = s.seeds_for_power_range;
                format!("{n} [{}, {}]", seeds(far), seeds(near))
            }
        };
        let (mean, interval, wil, welch) = match t.binomial {
            Some((k, n, _)) => (format!("{k} of {n} seeds"), "–".to_string(), "–".to_string(), "–".to_string()),
            None => (
                fmt(s.mean),
                format!("[{}, {}]", fmt(s.t_interval.0), fmt(s.t_interval.1)),
                format!("{} ({})", fmt_p(s.wilcoxon_p), fmt_p(t.holm_wilcoxon)),
                format!("{} ({})", fmt_p(s.welch_p), fmt_p(t.holm_welch)),
            ),
        };
        let boot = if t.binomial.is_some() { "–".to_string() } else { boot };
        let _ = writeln!(
            body,
            "| {comparison} | {} | {measure} | {} | {mean} | {interval} | {boot} | {} | {} | {} | {wil} | {welch} | {power} | {} | {} | {} |",
            c.map,
            s.n,
            fmt_p(t.p()),
            fmt_p(t.holm_t),
            fmt_p(t.holm_report),
            fmt(t.best_difference),
            t.verdict_report,
            t.verdict
        );
    }
    body.push('\n');
    if tests.iter().any(|t| t.claim.kind == Kind::Paired && !t.claim.variant.ends_with(t.claim.baseline)) {
        body.push_str("(Across algorithms, for example against DQNPR, the paired runs share the initialisation and the start regions only.)\n");
    }
    body
}

/// Median and quartiles of the finite values of a sample (NaN for none), interpolated
/// linearly between order statistics (Hyndman and Fan's type 7, R's and NumPy's default).
fn quartiles(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.retain(|x| x.is_finite());
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let at = |p: f64| {
        let h = p * (v.len() - 1) as f64;
        let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
        v[lo] + (h - lo as f64) * (v[hi] - v[lo])
    };
    (at(0.5), at(0.25), at(0.75))
}

/// Learning curves: per map and variant with stages, the median and interquartile range of
/// each stage's mean E over seeds, and beside them every baseline of the map evaluated at the
/// same episodes (its snapshots, for the chart's objective): one chart per map and objective
/// (PNG, SVG), and the numbers behind it.
fn learning_curves(runs: &[RunData], out: &Path) -> std::io::Result<String> {
    let mut groups: BTreeMap<(String, String), Vec<&RunData>> = BTreeMap::new();
    for r in runs.iter().filter(|r| !r.stages.is_empty()) {
        groups.entry((r.map.clone(), r.variant.clone())).or_default().push(r);
    }
    let mut md = String::new();
    // Charts: per map and objective (R or G), every variant with stages.
    let mut charts: BTreeMap<(String, char), Vec<esrl_plot::curves::Series>> = BTreeMap::new();
    for ((map, variant), rs) in &groups {
        let obj = if variant.contains("^G") { 'G' } else { 'R' };
        let stages = rs.iter().map(|r| r.stages.len()).min().unwrap_or(0);
        let points = (0..stages)
            .map(|s| {
                let (m, q1, q3) = quartiles(rs.iter().map(|r| r.stages[s].1).collect());
                (rs[0].stages[s].0 as f64, m, q1, q3)
            })
            .collect();
        charts
            .entry((map.clone(), obj))
            .or_default()
            .push(esrl_plot::curves::Series { label: format!("{variant} ({} seeds)", rs.len()), points });
    }
    // The baselines of each map, on each objective's scale.
    let mut baselines: BTreeMap<(String, String), Vec<&RunData>> = BTreeMap::new();
    for r in runs.iter().filter(|r| r.stages.is_empty() && !r.baseline_curve.is_empty()) {
        baselines.entry((r.map.clone(), r.variant.clone())).or_default().push(r);
    }
    let baseline_points = |rs: &[&RunData], obj: char, selected: bool| -> Vec<(f64, f64, f64, f64)> {
        // The episodes every seed has a point at, each seed's value at that episode.
        let mut episodes: Vec<u64> = rs[0].baseline_curve.iter().map(|p| p.episode).collect();
        episodes.retain(|e| rs.iter().all(|r| r.baseline_curve.iter().any(|p| p.episode == *e)));
        episodes
            .into_iter()
            .map(|e| {
                let value = |p: &CurvePoint| match (obj, selected) {
                    ('G', false) => p.goal,
                    ('G', true) => p.goal_selected,
                    (_, false) => p.ret,
                    (_, true) => p.ret_selected,
                };
                let at = |r: &RunData| r.baseline_curve.iter().find(|p| p.episode == e).map_or(f64::NAN, value);
                let (m, q1, q3) = quartiles(rs.iter().map(|r| at(r)).collect());
                (e as f64, m, q1, q3)
            })
            .collect()
    };
    for ((map, obj), series) in charts.iter_mut() {
        for ((bmap, variant), rs) in &baselines {
            if bmap == map {
                series.push(esrl_plot::curves::Series {
                    label: format!("{variant} ({} seeds, snapshots)", rs.len()),
                    points: baseline_points(rs, *obj, false),
                });
            }
        }
    }
    for ((map, obj), series) in charts {
        let stem = format!("curves-{}-{}", slug(&map), obj.to_ascii_lowercase());
        let chart = esrl_plot::curves::CurveChart {
            title: format!("Stage evaluations on {map}, objective {obj}"),
            xlabel: "episode of the stage".into(),
            ylabel: "mean E over all regions: median and interquartile range over seeds".into(),
            series,
        };
        write_picture(out, &stem, chart.to_png(), chart.to_svg())?;
        let _ = writeln!(md, "\n![learning curves on {map}, objective {obj}]({stem}.png)");
    }
    for ((map, variant), rs) in groups {
        let stages = rs.iter().map(|r| r.stages.len()).min().unwrap_or(0);
        let _ = writeln!(md, "\n**{variant} on {map}** ({} seeds): mean E per stage, median [IQR]\n", rs.len());
        md.push_str("| stage | episode | mean E | mean E, selected |\n|---|---|---|---|\n");
        for s in 0..stages {
            let q = |get: &dyn Fn(&(u64, f64, f64)) -> f64| {
                let (m, q1, q3) = quartiles(rs.iter().map(|r| get(&r.stages[s])).collect());
                if m.is_nan() {
                    return "–".to_string();
                }
                format!("{m:.3} [{q1:.3}, {q3:.3}]")
            };
            let _ = writeln!(md, "| {} | {} | {} | {} |", s + 1, rs[0].stages[s].0, q(&|x| x.1), q(&|x| x.2));
        }
    }
    for ((map, variant), rs) in &baselines {
        let _ = writeln!(
            md,
            "\n**{variant} on {map}** ({} seeds, no stages): its policy snapshots at the same episodes, mean E for each objective, median [IQR]\n",
            rs.len()
        );
        md.push_str("| episode | mean E, goal | mean E, goal, selected | mean E, return | mean E, return, selected |\n|---|---|---|---|---|\n");
        let cols: Vec<Vec<(f64, f64, f64, f64)>> = [('G', false), ('G', true), ('R', false), ('R', true)]
            .iter()
            .map(|&(o, sel)| baseline_points(rs, o, sel))
            .collect();
        for s in 0..cols[0].len() {
            let cell = |c: &Vec<(f64, f64, f64, f64)>| format!("{:.3} [{:.3}, {:.3}]", c[s].1, c[s].2, c[s].3);
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} |",
                cols[0][s].0,
                cell(&cols[0]),
                cell(&cols[1]),
                cell(&cols[2]),
                cell(&cols[3])
            );
        }
    }
    Ok(md)
}

/// Everything the report says about how it was made.
#[derive(Clone, Debug)]
pub struct ReportHeader {
    /// The command that made it.
    pub command: String,
    /// esrl version.
    pub version: String,
    /// How the final policies were checked.
    pub checking: String,
    /// Seeds per variant asked for.
    pub seeds: usize,
    /// Budget scale.
    pub scale: f64,
    /// Settings overridden for every run (`--set`).
    pub overrides: Vec<String>,
    /// Finished runs left out because they could not be read, each with why.
    pub skipped: Vec<String>,
    /// What was changed or added after a result was seen, each in a sentence.
    pub disclosures: Vec<String>,
}

/// Writes `report.md` and every figure into `out`; returns the report's text.
pub fn write_report(
    header: &ReportHeader,
    runs: &[RunData],
    maps: &BTreeMap<String, MapInfo>,
    out: &Path,
) -> std::io::Result<String> {
    std::fs::create_dir_all(out)?;
    let mut md = String::new();
    let _ = writeln!(md, "# Reproducing Gros et al., DSMC Evaluation Stages (Figs. 5–21)\n");
    let _ = writeln!(
        md,
        "Made by `{}` (esrl {}), {} seeds per variant asked for, budget scale {} of the paper's. {} runs found. Final policies checked {}.\n",
        header.command,
        header.version,
        header.seeds,
        header.scale,
        runs.len(),
        header.checking
    );
    if !header.skipped.is_empty() {
        let _ = writeln!(
            md,
            "**Left out:** {} finished runs could not be read:\n\n{}\n",
            header.skipped.len(),
            header.skipped.iter().map(|s| format!("* {s}")).collect::<Vec<_>>().join("\n")
        );
    }
    if !header.overrides.is_empty() {
        let _ = writeln!(md, "Settings changed from the paper's for every run: `{}`.\n", header.overrides.join("`, `"));
    }
    md.push_str(
        "**Verdict rule (fixed before any result):** each claim is a comparison of a variant with its baseline, paired by seed. \
Runs of one seed start from the same network initialisation and draw the same start regions; a variant with stages and its \
own base algorithm (EID/EPR on DQN with DQN, on DDQN with DDQN) run bit-identical first P episodes and then go their own \
ways. DQNPR shares with DQN only the initialisation, the start regions and the episodes before its first prioritised replay \
draw (on Maze it diverges within the first 30 episodes), and A2C shares the start regions: comparisons across algorithms pair \
runs that have little in common, and Welch's column shows what the pairing removes. The p-value is the paired t-test's, \
**two-sided** (H0: mean difference 0, against a difference of either sign), Holm-adjusted over the figure's comparisons; \
the verdict then checks the sign. A comparison *supports* the claim when the adjusted p < 0.05 **and** the mean difference \
has the claimed sign (so it is a one-sided test at 0.025), *contradicts* it when p < 0.05 with the other sign, and is \
*inconclusive* otherwise; it is *undefined* when the t-test has no answer (a non-finite value such as the log of a zero \
variance, or identical differences for every seed) and *missing* with fewer than two seeds run for both. Holm's family is \
the figure's comparisons that were tested (those are the hypotheses whose family-wise error it controls). **The families \
grow as more of the grid is run**: an adjusted p-value can only grow with its family, so a claim supported on part of the \
grid can become inconclusive when the rest is run, and each verdict speaks for the comparisons tested so far. Beside the \
figure's column, the report-wide column adjusts over every distinct comparison this report tested at once (a comparison \
shown in two figures counts once), with its own verdict. A figure is *supported* when every \
comparison supports, *partly supported* when some do and none contradicts, *contradicted* when some contradict and none \
supports, *mixed* when both happen; when some were not tested it says on how many of its comparisons the verdict rests. \
Variances are compared as log-ratios. The exact Wilcoxon signed-rank p-value and its Holm adjustment are shown as a check \
without the normality assumption (with n seeds its smallest two-sided value is 2/2^n, so 8 seeds cannot pass Holm over a \
large family). Welch's test takes the same values as two independent samples, a sensitivity check on the pairing and never \
the verdict: where its p is smaller than the paired one, the runs of a seed were not positively correlated. The percentile \
bootstrap interval is shown from 5 seeds on; below about 10 it is too narrow (it undercovers), so the t interval is the one \
to read. \"Seeds for 80 % power\" is what a paired t-test at level 0.05/m (m comparisons tested in the family: the strictest \
step of Holm, so conservative) would need for a difference of the **observed** mean and spread: it rests on estimates from \
these seeds and is not the power of this test (an effect that passed tends to be overestimated, so the number tends to be \
too small); in brackets the same at the two ends of the 95 % t interval of the mean (∞ when it contains 0). \"Best of N\" is \
the paper's reading, secondary: the difference between the variant's best training and the baseline's, each picked on the \
measure compared (the largest; for the variance the smallest), so each row may pick other trainings.\n\n",
    );
    if !header.disclosures.is_empty() {
        let _ = writeln!(
            md,
            "**Changed or added after a result was seen:**\n\n{}\n",
            header.disclosures.iter().map(|s| format!("* {s}")).collect::<Vec<_>>().join("\n")
        );
    }
    let (figure_tests, text_tests) = test_report(runs, maps);
    let families: usize = {
        let mut keys = std::collections::BTreeSet::new();
        for t in figure_tests.iter().flat_map(|(a, b)| a.iter().chain(b)).chain(text_tests.iter().flatten()) {
            if t.defined() {
                keys.insert(format!("{:?}", t.claim));
            }
        }
        keys.len()
    };
    let _ = writeln!(md, "The report-wide Holm family holds **{families}** distinct tested comparisons.\n");
    let mut summary = String::from("| figure | claim | verdict | verdict, report-wide Holm |\n|---|---|---|---|\n");
    let mut body = String::new();
    for (f, (tests, added)) in FIGURES.iter().zip(figure_tests) {
        let verdict = figure_verdict(&tests);
        let report_view: Vec<Tested> = tests
            .iter()
            .cloned()
            .map(|mut t| {
                t.verdict = t.verdict_report;
                t
            })
            .collect();
        let verdict_report = figure_verdict(&report_view);
        let _ =
            writeln!(summary, "| [{}](#fig-{}) | {} | **{verdict}** | {verdict_report} |", f.number, f.number, f.claim);
        let _ = writeln!(body, "\n## Fig. {}: {} <a id=\"fig-{}\"></a>\n", f.number, f.caption, f.number);
        let _ = writeln!(
            body,
            "*The paper:* {}\n\n*Verdict:* **{verdict}** (report-wide Holm: {verdict_report})\n",
            f.claim
        );
        body.push_str(&claims_table(&tests, f.tests.len(), families));
        if !added.is_empty() {
            let why: Vec<&str> = ADDED.iter().filter(|a| a.figure == f.number).map(|a| a.why).collect();
            let _ = writeln!(
                body,
                "\n*Added after the first results were seen* ({}); a Holm family of its own, not part of the figure's verdict:\n",
                why.join("; ")
            );
            body.push_str(&claims_table(&added, added.len(), families));
        }
        let mut all = tests.clone();
        all.extend(added);
        body.push('\n');
        let panels = match f.panels {
            Panels::Heat { map, property } => match maps.get(map) {
                Some(info) => heat_panels(f, map, property, runs, info, out)?,
                None => "(map not run)\n".into(),
            },
            Panels::Intensity { map, what } => match maps.get(map) {
                Some(info) => heat_panels(f, map, what, runs, info, out)?,
                None => "(map not run)\n".into(),
            },
            Panels::Bars { maps: ms, measures } => bar_panels(f, ms, measures, runs, maps, out)?,
        };
        body.push_str(&panels);
        // The best trainings of the figure's variants (the best-of-N column's choices).
        body.push_str(&best_trainings(&all, runs, maps));
    }
    md.push_str("## Verdicts\n\n");
    md.push_str(&summary);
    md.push_str(&body);
    md.push_str("\n## Claims of the text\n\nClaims the paper makes in its text rather than its figures, each a Holm family of its own (added after the first results were seen). \"Share of the optimum\" is (G/G* + R/R*)/2 over the map's regions, G and R the exact goal probability and discounted return, G* and R* those of the optimal policy (value iteration on the MDP, `esrl optimal`); MiniGrid has no computable optimum, so its \"DQN already performs quite well\" is not tested.\n");
    for (t, tests) in TEXT_CLAIMS.iter().zip(&text_tests) {
        let _ = writeln!(
            md,
            "\n### {} ({}) <a id=\"{}\"></a>\n\n*The paper:* \"{}\"\n\n*Tested:* {}\n",
            t.id, t.section, t.id, t.quote, t.claim
        );
        md.push_str(&claims_table(tests, t.tests.len(), families));
    }
    let optimum = optimum_section(runs, maps, out)?;
    if !optimum.is_empty() {
        md.push_str("\n## The optimum\n\nWhat every variant reaches of the best any policy can do (value iteration on the full MDP, `esrl optimal`, for the same T and γ), and where it falls short: the regret per region.\n");
        md.push_str(&optimum);
    }
    md.push_str("\n## Learning curves\n\nThe evaluation of every stage (mean E over all regions and over the selected ones), per variant: median and interquartile range over seeds. Beside them, each baseline of the map (a run without stages) at the same episodes: the policy snapshot its training wrote there, checked as a stage checks its variant (the stages' method, ε and κ, each run's return clamped to the normalisation interval), so a variant and its baseline are one estimator on one scale. Up to the first stage a variant and its base algorithm train the same episodes, so their first points evaluate the same policy. A curve still rising at the last stage means the budget was too short for the variant to settle.\n");
    md.push_str(&learning_curves(runs, out)?);
    write_atomic(&out.join("report.md"), md.as_bytes())?;
    write_atomic(&out.join("report.html"), to_html(&md, out).as_bytes())?;
    Ok(md)
}

/// Base64 (standard alphabet, padded).
fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16 | (*c.get(1).unwrap_or(&0) as u32) << 8 | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            if k <= c.len() {
                out.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// Inline Markdown of the report: images (embedded as data URIs), bold, italics, code.
fn inline(text: &str, dir: &Path) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(i) = rest.find("![") {
        out.push_str(&inline_marks(&rest[..i]));
        let after = &rest[i + 2..];
        let Some(close) = after.find("](") else {
            out.push_str(&escape(&rest[i..]));
            return out;
        };
        let Some(len) = after[close + 2..].find(')') else {
            out.push_str(&escape(&rest[i..]));
            return out;
        };
        let open = close + 2 + len;
        let alt = &after[..close];
        let file = &after[close + 2..open];
        match std::fs::read(dir.join(file)) {
            Ok(bytes) => {
                let _ = write!(
                    out,
                    "<img alt=\"{}\" src=\"data:image/png;base64,{}\" style=\"max-width:100%\">",
                    escape(alt),
                    base64(&bytes)
                );
            }
            Err(_) => out.push_str(&escape(alt)),
        }
        rest = &after[open + 1..];
    }
    out.push_str(&inline_marks(rest));
    out
}

fn inline_marks(text: &str) -> String {
    let mut s = escape(text);
    for (mark, open, close) in [("**", "<b>", "</b>"), ("`", "<code>", "</code>"), ("*", "<i>", "</i>")] {
        let mut parts = s.split(mark).collect::<Vec<_>>();
        if parts.len() >= 3 && parts.len() % 2 == 1 {
            let mut t = String::new();
            for (k, p) in parts.drain(..).enumerate() {
                if k > 0 {
                    t.push_str(if k % 2 == 1 { open } else { close });
                }
                t.push_str(p);
            }
            s = t;
        }
    }
    s
}

/// The report as one self-contained HTML page (pictures embedded).
fn to_html(md: &str, dir: &Path) -> String {
    let mut h = String::from("<!doctype html><html><head><meta charset=\"utf-8\"><title>esrl reproduce</title><style>body{font-family:sans-serif;max-width:1400px;margin:auto;padding:1em}table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%}</style></head><body>\n");
    let mut in_table = false;
    for line in md.lines() {
        let t = line.trim();
        if t.starts_with('|') {
            if t.chars().all(|c| "|-: ".contains(c)) {
                continue;
            }
            if !in_table {
                h.push_str("<table>\n");
                in_table = true;
            }
            let cells: Vec<&str> = t.trim_matches('|').split('|').collect();
            h.push_str("<tr>");
            for c in cells {
                let _ = write!(h, "<td>{}</td>", inline(c.trim(), dir));
            }
            h.push_str("</tr>\n");
            continue;
        }
        if in_table {
            h.push_str("</table>\n");
            in_table = false;
        }
        if let Some(x) = t.strip_prefix("## ") {
            let id = x.split("<a id=\"").nth(1).and_then(|r| r.split('"').next()).unwrap_or("");
            let title = x.split(" <a id=").next().unwrap_or(x);
            let _ = writeln!(h, "<h2 id=\"{id}\">{}</h2>", inline(title, dir));
        } else if let Some(x) = t.strip_prefix("# ") {
            let _ = writeln!(h, "<h1>{}</h1>", inline(x, dir));
        } else if !t.is_empty() {
            let _ = writeln!(h, "<p>{}</p>", inline(t, dir));
        }
    }
    if in_table {
        h.push_str("</table>\n");
    }
    h.push_str("</body></html>\n");
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper::Claim;

    #[test]
    fn base64_of_known_strings() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foo"), "Zm9v");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    }

    #[test]
    fn the_html_page_embeds_pictures_and_keeps_tables() {
        let dir = std::env::temp_dir().join(format!("esrl-html-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("a.png"), b"foo").unwrap();
        let h = to_html(
            "# T\n\n| a | **b** |\n|---|---|\n| ![x](a.png) | 1 < 2 |\n\n## S <a id=\"fig-5\"></a>\ntext *it*\n",
            &dir,
        );
        assert!(h.contains("<h1>T</h1>"));
        assert!(h.contains("<td><b>b</b></td>"));
        assert!(h.contains("src=\"data:image/png;base64,Zm9v\""));
        assert!(h.contains("<td>1 &lt; 2</td>"));
        assert!(h.contains("<h2 id=\"fig-5\">S</h2>"));
        assert!(h.contains("<p>text <i>it</i></p>"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn map() -> MapInfo {
        let layout = GridLayout { height: 1, width: 4, cells: vec![esrl_env::Cell::Free; 4] };
        MapInfo {
            layout,
            region_cells: (0..4).map(|i| (0, i)).collect(),
            selected: vec![false, false, true, true],
            near_goal: vec![true, false, false, false],
            optimum: Some((vec![1.0; 4], vec![10.0; 4])),
        }
    }

    fn run(variant: &str, seed: u64, ret: [f64; 4]) -> RunData {
        RunData {
            variant: variant.into(),
            map: "maze".into(),
            seed,
            goal: vec![0.5; 4],
            ret: ret.to_vec(),
            starts: vec![1.0, 1.0, 1.0, 1.0],
            states: vec![1.0, 1.0, 2.0, 4.0],
            stages: vec![],
            baseline_curve: Vec::new(),
        }
    }

    #[test]
    fn measures_by_hand() {
        let m = map();
        let r = run("DQN", 1, [1.0, 2.0, 3.0, 6.0]);
        assert_eq!(r.measure(Measure::ReturnMean, &m), 3.0);
        assert_eq!(r.measure(Measure::ReturnMeanSelected, &m), 4.5);
        // Population variance over the map's regions: (4 + 1 + 0 + 9) / 4.
        assert_eq!(r.measure(Measure::ReturnVariance, &m), 3.5);
        assert_eq!(r.measure(Measure::TrainingShareSelected, &m), 0.75);
        assert_eq!(r.measure(Measure::StartsNearGoal, &m), 0.25);
        let mut solved = r.clone();
        solved.goal = vec![0.2, 0.5, 0.9, 0.49];
        assert_eq!(solved.measure(Measure::SolvedShare, &m), 0.5, "0.5 and 0.9 count, 0.49 does not");
    }

    #[test]
    fn quartiles_interpolate_between_order_statistics() {
        // Type 7 (R, NumPy): 1, 2, 3, 4 -> median 2.5, quartiles 1.75 and 3.25.
        assert_eq!(quartiles(vec![4.0, 1.0, 3.0, 2.0]), (2.5, 1.75, 3.25));
        assert_eq!(quartiles(vec![1.0, 3.0]), (2.0, 1.5, 2.5), "two seeds: the median is their mean");
        assert_eq!(quartiles(vec![5.0, f64::NAN]), (5.0, 5.0, 5.0));
        assert!(quartiles(vec![]).0.is_nan());
    }

    #[test]
    fn a_clear_improvement_supports_and_a_clear_loss_contradicts() {
        let mut maps = BTreeMap::new();
        maps.insert("maze".to_string(), map());
        let mut runs = Vec::new();
        for seed in 1..=8u64 {
            let noise = seed as f64 * 0.1;
            runs.push(run("DQN", seed, [1.0 + noise, 1.0, 1.0 + noise, 1.0]));
            runs.push(run("EID^R_DQN", seed, [3.0 + noise, 1.0, 3.0 + noise * 1.1, 1.0]));
            runs.push(run("EPR^R_DQN", seed, [0.0 + noise, 1.0, 0.0 + noise * 0.9, 1.0]));
        }
        const TESTS: &[Claim] = &[
            Claim {
                variant: "EID^R_DQN",
                baseline: "DQN",
                map: "maze",
                measure: Measure::ReturnMeanSelected,
                direction: Direction::Higher,
                kind: Kind::Paired,
            },
            Claim {
                variant: "EPR^R_DQN",
                baseline: "DQN",
                map: "maze",
                measure: Measure::ReturnMeanSelected,
                direction: Direction::Higher,
                kind: Kind::Paired,
            },
            Claim {
                variant: "EID^G_DQN",
                baseline: "DQN",
                map: "maze",
                measure: Measure::ReturnMeanSelected,
                direction: Direction::Higher,
                kind: Kind::Paired,
            },
        ];
        let f = Figure {
            number: 5,
            caption: "",
            variants: &["DQN", "EID^R_DQN", "EPR^R_DQN"],
            panels: Panels::Heat { map: "maze", property: "return" },
            claim: "",
            tests: TESTS,
        };
        let t = test_figure(&f, &runs, &maps);
        assert_eq!(t[0].verdict, Verdict::Supports);
        assert_eq!(t[1].verdict, Verdict::Contradicts);
        assert_eq!(t[2].verdict, Verdict::Missing);
        assert_eq!(t[2].pairs, 0);
        assert_eq!(figure_verdict(&t), "mixed (2 of 3 comparisons tested)");
        // Holm over the two tested comparisons: the smaller p-value doubled, the larger at
        // least that.
        let s = t[0].stats.as_ref().unwrap();
        let other = t[1].stats.as_ref().unwrap();
        let (small, large) = (s.t_p.min(other.t_p), s.t_p.max(other.t_p));
        let (first, second) = if s.t_p <= other.t_p { (&t[0], &t[1]) } else { (&t[1], &t[0]) };
        assert_eq!(first.holm_t, (2.0 * small).min(1.0));
        assert_eq!(second.holm_t, (2.0 * small).max(large).min(1.0));
        assert_eq!(s.n, 8);
        // Best of N: each variant's best training by average return over the map (seed 8
        // for all three here), variant minus baseline on the claim's measure.
        let best = |v: &str| runs.iter().find(|r| r.variant == v && r.seed == 8).unwrap();
        let want = best("EID^R_DQN").measure(Measure::ReturnMeanSelected, &maps["maze"])
            - best("DQN").measure(Measure::ReturnMeanSelected, &maps["maze"]);
        assert_eq!(t[0].best_difference, want);
        // A comparison whose values are not finite is undefined, not a verdict.
        let mut broken = runs.clone();
        for r in broken.iter_mut().filter(|r| r.variant == "EID^R_DQN") {
            r.ret[2] = f64::NAN;
        }
        let t = test_figure(&f, &broken, &maps);
        assert_eq!(t[0].verdict, Verdict::Undefined);
        assert!(t[0].holm_t.is_nan());
        assert_eq!(figure_verdict(&t), "contradicted (1 of 3 comparisons tested)");
        // A figure that claims no difference is not tested.
        assert_eq!(figure_verdict(&[]), "not tested (no difference claimed)");
    }

    fn claim(
        variant: &'static str,
        baseline: &'static str,
        measure: Measure,
        direction: Direction,
        kind: Kind,
    ) -> Claim {
        Claim { variant, baseline, map: "maze", measure, direction, kind }
    }

    fn maps() -> BTreeMap<String, MapInfo> {
        BTreeMap::from([("maze".to_string(), map())])
    }

    #[test]
    fn the_test_is_two_sided_and_the_verdict_checks_the_sign() {
        // Differences 1..5: t = 4.242641, df 4, p = 0.013236: supports a claimed rise,
        // contradicts a claimed fall.
        let mut runs = Vec::new();
        for (seed, d) in [1.0, 2.0, 3.0, 4.0, 5.0].into_iter().enumerate() {
            runs.push(run("DQN", seed as u64, [0.0; 4]));
            runs.push(run("EID^R_DQN", seed as u64, [d; 4]));
        }
        for (dir, want) in [(Direction::Higher, Verdict::Supports), (Direction::Lower, Verdict::Contradicts)] {
            let t =
                test_family(1, &[claim("EID^R_DQN", "DQN", Measure::ReturnMean, dir, Kind::Paired)], &runs, &maps());
            assert!((t[0].p() - 0.013236).abs() < 1e-6 && t[0].verdict == want, "{:?}", t[0].verdict);
        }
        // Differences −2, 0, 4, 4, 4, 4: t = 2.150033, df 5, two-sided p = 0.084242 (one-sided
        // it would be 0.042): inconclusive.
        let mut runs = Vec::new();
        for (seed, d) in [-2.0, 0.0, 4.0, 4.0, 4.0, 4.0].into_iter().enumerate() {
            runs.push(run("DQN", seed as u64, [0.0; 4]));
            runs.push(run("EID^R_DQN", seed as u64, [d; 4]));
        }
        let t = test_family(
            1,
            &[claim("EID^R_DQN", "DQN", Measure::ReturnMean, Direction::Higher, Kind::Paired)],
            &runs,
            &maps(),
        );
        assert!((t[0].p() - 0.084242).abs() < 1e-6, "{}", t[0].p());
        assert_eq!(t[0].verdict, Verdict::Inconclusive);
        assert_eq!(verdict(true, 0.01, false), Verdict::Contradicts);
    }

    #[test]
    fn differences_in_differences_test_where_the_gain_lies() {
        // Baseline 1 everywhere; the variant gains x in the selected regions (2 and 3) only:
        // gain there x, over the map x/2, so D = x/2 = 1..5 (mean 3, p = 0.013236). A variant
        // that gains everywhere alike has D = 0 (p = 1), though its selected gain is clear.
        let (mut where_, mut alike) = (Vec::new(), Vec::new());
        for (seed, x) in [2.0, 4.0, 6.0, 8.0, 10.0].into_iter().enumerate() {
            let seed = seed as u64;
            for v in [&mut where_, &mut alike] {
                v.push(run("DQN", seed, [1.0; 4]));
            }
            where_.push(run("EID^R_DQN", seed, [1.0, 1.0, 1.0 + x, 1.0 + x]));
            alike.push(run("EID^R_DQN", seed, [1.0 + x; 4]));
        }
        let did = [claim("EID^R_DQN", "DQN", Measure::ReturnSelectedMinusMap, Direction::Higher, Kind::Paired)];
        let t = test_family(1, &did, &where_, &maps());
        let s = t[0].stats.as_ref().unwrap();
        assert!((s.mean - 3.0).abs() < 1e-12 && (s.t_p - 0.013236).abs() < 1e-6 && t[0].verdict == Verdict::Supports);
        let t = test_family(1, &did, &alike, &maps());
        assert_eq!((t[0].p(), t[0].verdict), (1.0, Verdict::Inconclusive));
        let sel = [claim("EID^R_DQN", "DQN", Measure::ReturnMeanSelected, Direction::Higher, Kind::Paired)];
        assert_eq!(test_family(1, &sel, &alike, &maps())[0].verdict, Verdict::Supports);
    }

    #[test]
    fn best_of_n_picks_each_training_by_the_measure_compared() {
        // Selected regions 2 and 3. DQN: seed 1 map 5 / selected 0, seed 2 map 2 / selected 4.
        // EID^R: seed 1 map 3 / selected 6, seed 2 map 4.5 / selected 1. On the selected
        // return the best trainings are EID^R seed 1 and DQN seed 2: 6 − 4 = 2 (picking by the
        // map's return would give 1 − 0). On the variance (smallest wins): ln 9 − ln 4.
        let runs = vec![
            run("DQN", 1, [10.0, 10.0, 0.0, 0.0]),
            run("DQN", 2, [0.0, 0.0, 4.0, 4.0]),
            run("EID^R_DQN", 1, [0.0, 0.0, 6.0, 6.0]),
            run("EID^R_DQN", 2, [8.0, 8.0, 1.0, 1.0]),
        ];
        let sel = claim("EID^R_DQN", "DQN", Measure::ReturnMeanSelected, Direction::Higher, Kind::Paired);
        let var = claim("EID^R_DQN", "DQN", Measure::ReturnVariance, Direction::Lower, Kind::Paired);
        let t = test_family(1, &[sel, var], &runs, &maps());
        assert_eq!(t[0].best_difference, 2.0);
        assert!((t[1].best_difference - (9.0f64.ln() - 4.0f64.ln())).abs() < 1e-12);
    }

    #[test]
    fn claims_about_the_variant_alone_and_the_share_of_the_optimum() {
        // Optimum goal 1 and return 10 everywhere; goal 0.5 and returns 1, 2, 3, 6: score
        // (0.5/1 + 3/10)/2 = 0.4.
        let r = run("DQN", 1, [1.0, 2.0, 3.0, 6.0]);
        assert!((r.measure(Measure::OptimumScore, &map()) - 0.4).abs() < 1e-12);
        let mut no_opt = map();
        no_opt.optimum = None;
        assert!(r.measure(Measure::OptimumScore, &no_opt).is_nan());
        // Scores 0.95..0.98 (returns scaled so goal 0.5 and mean return R give (0.5 + R/10)/2):
        // against 0.9, mean 0.065, t = 10.0698, df 3, p = 0.0020855: supports; all 4 of 4
        // seeds reach 0.9: binomial p = 2/16.
        let score_run = |seed, score: f64| run("DQN", seed, [(2.0 * score - 0.5) * 10.0; 4]);
        let runs: Vec<RunData> =
            [0.95, 0.96, 0.97, 0.98].into_iter().enumerate().map(|(i, v)| score_run(i as u64, v)).collect();
        let at = [claim("DQN", "", Measure::OptimumScore, Direction::Higher, Kind::AtLeast(0.9))];
        let t = test_family(1, &at, &runs, &maps());
        assert!((t[0].p() - 0.0020855).abs() < 1e-6 && t[0].verdict == Verdict::Supports, "{}", t[0].p());
        let most = [claim("DQN", "", Measure::OptimumScore, Direction::Higher, Kind::MostSeeds(0.9))];
        let t = test_family(1, &most, &runs, &maps());
        assert_eq!(t[0].binomial, Some((4, 4, 0.125)));
        assert_eq!(t[0].verdict, Verdict::Inconclusive, "4 seeds cannot pass a binomial test at 0.05");
        // Scores 0.80, 0.85, 0.82, 0.84 against 0.9: p = 0.0072689, contradicts.
        let runs: Vec<RunData> =
            [0.80, 0.85, 0.82, 0.84].into_iter().enumerate().map(|(i, v)| score_run(i as u64, v)).collect();
        let t = test_family(1, &at, &runs, &maps());
        assert!((t[0].p() - 0.0072689).abs() < 1e-6 && t[0].verdict == Verdict::Contradicts, "{}", t[0].p());
    }

    #[test]
    fn the_report_wide_holm_counts_each_comparison_once() {
        // Holm by hand over [0.01, 0.04, 0.03]: [0.03, 0.06, 0.06]; a comparison that two
        // figures show enters the report's family once.
        assert_eq!(holm(&[0.01, 0.04, 0.03]), vec![0.03, 0.06, 0.06]);
        let mut runs = Vec::new();
        for seed in 1..=6u64 {
            let n = seed as f64;
            runs.push(run("DQN", seed, [1.0, 1.0, 1.0 + 0.1 * n, 1.0]));
            runs.push(run("EID^R_DQN", seed, [2.0 + 0.3 * n, 1.0, 2.5 + 0.2 * n * n, 1.0]));
        }
        let mut m = maps();
        m.insert("river-deadend".into(), map());
        let (figures, text) = test_report(&runs, &m);
        let tested: Vec<&Tested> = figures
            .iter()
            .flat_map(|(a, b)| a.iter().chain(b))
            .chain(text.iter().flatten())
            .filter(|t| t.defined())
            .collect();
        // Fig. 5's comparison on Maze recurs in no other figure, but the near-optimal text
        // claim (DQN's seeds against 0.9 of the optimum) is in the family too.
        assert!(text[0].iter().any(|t| t.defined()));
        let mut distinct: Vec<(String, f64)> = tested.iter().map(|t| (format!("{:?}", t.claim), t.p())).collect();
        distinct.sort_by(|a, b| a.0.cmp(&b.0));
        distinct.dedup_by(|a, b| a.0 == b.0);
        let want = holm(&distinct.iter().map(|d| d.1).collect::<Vec<_>>());
        for t in &tested {
            let i = distinct.iter().position(|d| d.0 == format!("{:?}", t.claim)).unwrap();
            assert_eq!(t.holm_report, want[i]);
            assert!(t.holm_report >= t.holm_t || t.family >= distinct.len());
        }
        assert!(distinct.len() >= 3, "{} distinct comparisons", distinct.len());
    }
}
