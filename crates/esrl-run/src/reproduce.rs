//! What `esrl reproduce` reads back from a finished run for its report: the run checked
//! against its own configuration, its final check at the paper's precision (made again
//! through the check runner when it is missing or does not fit), its training intensity and
//! stage evaluations, and the map's picture data and optimum; the grid's sweep files
//! ([`Grid`]) and the report over every finished run ([`report`]).

use crate::check::{execute, plan_task, resolve_threads, CheckPlan, MethodChoice, MethodSettings, Regions};
use crate::observe::{NotesOnly, Observer};
use crate::runconfig::read_run_config;
use crate::subject::{Subject, MAX_POLICY_BYTES};
use anyhow::{anyhow, bail, Context, Result};
use esrl_check::{Method, Property};
use esrl_env::{with_env, AnyEnv, Environment};
use esrl_learn::Algo;
use esrl_report::paper::{Block, GRID};
use esrl_report::reproduce::{write_report, MapInfo, ReportHeader, RunData};
use esrl_stages::{Family, StageKind, Variant};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Component, Path, PathBuf};

/// What the report must say was changed or added after a result was seen.
pub fn disclosures(runs: &[esrl_report::reproduce::RunData]) -> Vec<String> {
    let mut d = Vec::new();
    if runs.iter().any(|r| r.variant == "DQNPR") {
        d.push("DQNPR uses importance-sampling weights (`dqn.per_beta0`, docs/decisions.md#dqnpr-priority). They were added after the first DQNPR seed, trained without them as the paper describes, diverged on Maze (the mean squared TD error doubled about every 2,000 episodes; the final average return was −239, against DQN's +37); that run was deleted. The weights follow the authors' later code and Schaul et al., but the choice was made after a DQNPR result was seen, so the comparisons against DQNPR are not fully pre-declared.".into());
    }
    d.push("Added after the first 8-seed Maze results were seen: the differences in differences (where a gain lies), the claims of the text with the near-optimal threshold 0.9 of the optimum, the report-wide Holm column, the Welch column, the power range, and best of N by the measure compared.".into());
    d
}

/// The picture data of a map, which regions are the quarter nearest the goal, and the
/// optimum per region within `horizon` steps at discount `gamma` (finite maps).
pub fn map_info(env: &AnyEnv, horizon: usize, gamma: f64, observer: &dyn Observer) -> MapInfo {
    let optimum = match env {
        AnyEnv::Racetrack(e) => {
            let all = (0..e.n_regions()).collect();
            let task = esrl_check::CheckTask::exact(
                vec![esrl_check::Property::Goal, esrl_check::Property::Return],
                all,
                horizon,
                gamma,
            );
            match esrl_check::optimal::optimal_within(
                e,
                &task,
                esrl_check::DEFAULT_MAX_STATES,
                esrl_check::DEFAULT_MAX_STEPS,
            ) {
                Ok((r, _, _)) => Some((
                    r.iter().map(|x| x.goal.as_ref().map_or(f64::NAN, |v| v.value)).collect(),
                    r.iter().map(|x| x.ret.as_ref().map_or(f64::NAN, |v| v.value)).collect(),
                )),
                Err(err) => {
                    observer.note(&format!("note: no optimum for {} in the report: {err}", e.name()));
                    None
                }
            }
        }
        AnyEnv::MiniGrid(_) => None,
    };
    // The quarter of Racetrack's regions nearest the goal (a region is one start cell);
    // MiniGrid has no such figure.
    let near_goal = match env {
        AnyEnv::Racetrack(t) => {
            let n = t.n_regions();
            let mut dist: Vec<(f32, usize)> = t
                .region_cells()
                .iter()
                .enumerate()
                .map(|(r, &(x, y))| (t.goal_distance(x as usize, y as usize), r))
                .collect();
            dist.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut near = vec![false; n];
            for &(_, r) in dist.iter().take(n.div_ceil(4)) {
                near[r] = true;
            }
            near
        }
        AnyEnv::MiniGrid(m) => vec![false; m.n_regions()],
    };
    with_env!(env, e => {
        MapInfo { layout: e.layout().clone(), region_cells: e.region_cells().to_vec(), selected: e.selected().to_vec(), near_goal, optimum }
    })
}

/// One finished run for the report: its final check (made now, into the run directory, if
/// missing, older than the policy or not the paper's final check), its training intensity
/// and stage evaluations; and how it was checked. Refuses results that do not fit the run's
/// map. Notes (a check made again, a map without an optimum) go to `observer`.
pub fn load_run(
    dir: &Path,
    maps: &mut BTreeMap<String, MapInfo>,
    observer: &dyn Observer,
) -> Result<(RunData, String)> {
    let (cfg, _) = read_run_config(dir)?;
    let finite = cfg.train.env.is_finite();
    let check_dir = if finite { dir.join("check") } else { dir.join("check-paper") };
    let results = check_dir.join("results.json");
    let policy_file = dir.join("policy.safetensors");
    let policy = esrl_env::files::read_limited(&policy_file, MAX_POLICY_BYTES, "policy file")
        .with_context(|| format!("cannot read {}", policy_file.display()))?;
    let policy_hash = esrl_report::results::policy_hash(&policy);
    // The policy must be the one this configuration trained (a file copied in from another
    // run names another variant or seed in its metadata).
    let (_, meta) =
        esrl_nn::from_safetensors(&policy).with_context(|| format!("policy file {}", policy_file.display()))?;
    for (key, want) in [
        ("variant", cfg.variant_name()),
        ("algorithm", cfg.train.algo.as_str().to_string()),
        ("seed", cfg.train.seed.to_string()),
        ("episodes", cfg.train.episodes.to_string()),
    ] {
        if let Some(got) = meta.get(key).filter(|got| **got != want) {
            bail!(
                "{} is not this run's policy: its metadata says {key} = {got}, the run's config.toml {want}",
                policy_file.display()
            );
        }
    }
    // Training wrote the final policy twice: as policy.safetensors and as the last snapshot
    // (archives keep only the former). A policy trained with other settings differs.
    let snapshot = dir.join("checkpoints").join(format!("policy-{:07}.safetensors", cfg.train.episodes));
    if let Ok(last) = esrl_env::files::read_limited(&snapshot, MAX_POLICY_BYTES, "policy file") {
        if last != policy {
            bail!(
                "{} is not the policy this run trained: it differs from its last snapshot {}",
                policy_file.display(),
                snapshot.display()
            );
        }
    }
    let spec = cfg.train.env_spec();
    let env = spec.load()?;
    let map = spec.map_stem();
    // What this run's final check must be: of this policy, on the run's environment, T, γ and
    // action rule, at the paper's final precision, every region; values any check can give.
    let fits = |res: &esrl_report::results::ResultsFile| -> std::result::Result<(), String> {
        let noise = env.noise();
        let t = &res.task;
        let precision = if finite {
            t.method == esrl_check::Method::Exact
        } else {
            t.method == esrl_check::Method::Betting && t.eps_goal == 0.01 && t.eps_return == 0.01 && t.kappa == 0.05
        };
        if res.policy_hash.as_ref().is_some_and(|h| *h != policy_hash) {
            Err("they were made for another policy than the run's".into())
        } else if res.env_kind != cfg.train.env || res.map != map {
            Err(format!(
                "they are of {} {}, the run is on {} {map}",
                res.env_kind.as_str(),
                res.map,
                cfg.train.env.as_str()
            ))
        } else if res.noise.or(if cfg.train.noise.is_none() { noise } else { None }) != noise {
            Err(format!("their noise {:?} is not the run's {noise:?}", res.noise))
        } else if res.obstacles != cfg.train.obstacles && !finite {
            Err(format!("they have {} obstacles, the run {}", res.obstacles, cfg.train.obstacles))
        } else if t.horizon != cfg.train.horizon || t.gamma != cfg.train.gamma {
            Err(format!(
                "they are for T = {}, γ = {}; the run has T = {}, γ = {}",
                t.horizon, t.gamma, cfg.train.horizon, cfg.train.gamma
            ))
        } else if res.action_rule != cfg.train.algo.action_rule().as_str() {
            Err(format!(
                "they check the action rule {:?}, the run's policy acts {}",
                res.action_rule,
                cfg.train.algo.action_rule().as_str()
            ))
        } else if !precision
            || t.properties.len() != 2
            || t.regions != (0..with_env!(&env, e => e.n_regions())).collect::<Vec<_>>()
        {
            Err(format!(
                "they are a {} check of {} properties on {} regions, not the paper's final check ({} of both properties on every region)",
                t.method.as_str(),
                t.properties.len(),
                t.regions.len(),
                if finite { "exact" } else { "betting at ε = 0.01, κ = 0.05" }
            ))
        } else {
            t.accepts(&res.regions)?;
            let (lo, hi) = with_env!(&env, e => t.return_interval(e));
            match res
                .regions
                .iter()
                .filter_map(|r| r.ret.as_ref())
                .find(|e| !(lo - 1e-6..=hi + 1e-6).contains(&e.value))
            {
                Some(e) => Err(format!("a return of {} lies outside the possible [{lo}, {hi}]", e.value)),
                None => Ok(()),
            }
        }
    };
    // Results that do not fit are made again; results of older esrl, without the policy's
    // hash, also when they are older than the policy file.
    let stale = match esrl_report::results::read_results(&results) {
        Err(_) if !results.exists() => true,
        Err(e) => {
            observer.note(&format!("note: {e}; checking the run again"));
            true
        }
        Ok(res) => match fits(&res) {
            Err(why) => {
                observer.note(&format!(
                    "note: {} cannot be this run's final check ({why}); checking the run again",
                    results.display()
                ));
                true
            }
            Ok(()) if res.policy_hash.is_some() => false,
            Ok(()) => {
                let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
                matches!((modified(&results), modified(&policy_file)), (Some(checked), Some(policy)) if checked < policy)
            }
        },
    };
    if stale {
        paper_final_check(dir, &check_dir, observer)?;
    }
    let res = esrl_report::results::read_results(&results).map_err(|e| anyhow!("{e}"))?;
    if let Err(why) = fits(&res) {
        bail!(
            "{} cannot be this run's final check: {why}; check the run again (esrl check {})",
            results.display(),
            dir.display()
        );
    }
    let how = if res.task.method == esrl_check::Method::Exact {
        "exact (the policy-induced Markov chain solved, no sampling error)".to_string()
    } else {
        format!(
            "{} at ε = {} (goal), {} (return), κ = {}",
            res.task.method.as_str(),
            res.task.eps_goal,
            res.task.eps_return,
            res.task.kappa
        )
    };
    if !maps.contains_key(&map) {
        maps.insert(map.clone(), map_info(&env, cfg.train.horizon, cfg.train.gamma, observer));
    }
    let info = &maps[&map];
    let cells: Vec<(u16, u16)> = res.regions.iter().map(|r| r.cell).collect();
    if cells != info.region_cells {
        bail!(
            "{} has {} regions that are not the {} regions of {map} in order; check the run again (esrl check {})",
            results.display(),
            cells.len(),
            info.region_cells.len(),
            dir.display()
        );
    }
    let counts = esrl_report::stagefiles::read_intensity(dir)?;
    let mut starts = Vec::with_capacity(info.region_cells.len());
    let mut states = Vec::with_capacity(info.region_cells.len());
    for &(r, c) in &info.region_cells {
        let Some(&(started, used)) = counts.get(&(r, c)) else {
            bail!("{}: region cell ({r}, {c}) of {map} is missing", dir.join("intensity.csv").display());
        };
        starts.push(started as f64);
        states.push(used as f64);
    }
    let stages = match cfg.stages.kind {
        esrl_stages::StageKind::None => Vec::new(),
        _ => esrl_report::stagefiles::read_stage_summary(dir, &cfg.stages.stage_points())?
            .into_iter()
            .map(|r| (r.episode, r.mean_e, r.mean_e_selected))
            .collect(),
    };
    let run = RunData {
        variant: cfg.variant_name(),
        map,
        seed: cfg.train.seed,
        goal: res.regions.iter().map(|r| r.goal.as_ref().map_or(f64::NAN, |e| e.value)).collect(),
        ret: res.regions.iter().map(|r| r.ret.as_ref().map_or(f64::NAN, |e| e.value)).collect(),
        starts,
        states,
        // The curve is beside the run's results: a run whose curve cannot be made stays in
        // the report, without it.
        baseline_curve: if stages.is_empty() {
            crate::curve::baseline_curve(dir, &cfg, &env, observer).unwrap_or_else(|e| {
                observer.note(&format!("note: {}: no baseline curve ({e:#})", dir.display()));
                Vec::new()
            })
        } else {
            Vec::new()
        },
        stages,
    };
    Ok((run, how))
}

/// The paper's final check of the run in `dir`, into `check_dir`: exact where the
/// environment is finite, else betting at ε = 0.01 for both properties (κ = 0.05), on every
/// region, on all cores, under the run directory's lock.
fn paper_final_check(dir: &Path, check_dir: &Path, observer: &dyn Observer) -> Result<()> {
    let subject = Subject::load(&dir.display().to_string(), None, None, false)?;
    let finite = subject.env.kind().is_finite();
    let m = MethodSettings {
        method: if finite { MethodChoice::Auto } else { MethodChoice::Given(Method::Betting) },
        eps: 0.01,
        eps_return: (!finite).then_some(0.01),
        kappa: 0.05,
        max_steps: esrl_check::DEFAULT_MAX_STEPS,
        max_states: esrl_check::DEFAULT_MAX_STATES,
    };
    let task = plan_task(&subject, &m, vec![Property::Goal, Property::Return], &Regions::All, false, 1)?;
    let plan = CheckPlan {
        subject,
        task,
        threads: resolve_threads(None)?,
        max_states: m.max_states,
        max_steps: m.max_steps,
        lock: true,
        out: check_dir.to_path_buf(),
    };
    // Failures read as those of the command that makes this check (they go into the report).
    let command = match finite {
        true => format!("esrl check {} --property both --quiet", dir.display()),
        false => format!(
            "esrl check {} --property both --quiet --method betting --eps 0.01 --eps-return 0.01 --out {}",
            dir.display(),
            check_dir.display()
        ),
    };
    let out = plan.out.clone();
    let file = execute(plan, &NotesOnly(observer)).map_err(|e| anyhow!("{command}: error: {e:#}"))?;
    for line in crate::check::summary_lines(&file, &out) {
        observer.note(&line);
    }
    Ok(())
}

/// One block of the grid as a sweep file.
pub struct BlockSweep {
    /// The block.
    pub block: Block,
    /// Its sweep file.
    pub file: PathBuf,
    /// The sweep file's text.
    pub text: String,
    /// The maps it runs.
    pub maps: Vec<&'static str>,
    /// The variants it runs.
    pub variants: Vec<&'static str>,
}

/// The family of one of the grid's variant names (all parse: a test of `paper` says so).
fn family_of(variant: &str) -> Family {
    variant.parse::<Variant>().map_or(Family::A2c, |v| v.family())
}

/// `path` made absolute, `.` and `..` taken lexically, and its existing part's symbolic
/// links resolved, so every spelling of one directory gives the same sweep files.
pub fn resolve(path: &Path) -> Result<PathBuf> {
    let abs = std::path::absolute(path).with_context(|| format!("cannot resolve {}", path.display()))?;
    let mut lexical = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                lexical.pop();
            }
            other => lexical.push(other),
        }
    }
    let mut existing = lexical;
    let mut rest = Vec::new();
    while !existing.exists() {
        let Some(name) = existing.file_name().map(|n| n.to_os_string()) else { break };
        rest.push(name);
        existing.pop();
    }
    let mut out = existing.canonicalize().unwrap_or(existing);
    for name in rest.iter().rev() {
        out.push(name);
    }
    Ok(out)
}

/// A sweep file's settings without its `out` (where the directory is now, not what its
/// runs were trained with).
fn settings_of(text: &str) -> Option<toml::Table> {
    let mut t = text.parse::<toml::Table>().ok()?;
    t.remove("out");
    Some(t)
}

/// The part of the paper's grid to run, and where: what `esrl reproduce`'s flags select.
#[derive(Clone, Debug)]
pub struct Grid {
    /// Seeds per variant.
    pub seeds: u64,
    /// Scale of every training budget (P and L; N stays), in (0, 1].
    pub scale: f64,
    /// Only these maps (empty: all).
    pub only: Vec<String>,
    /// Only these algorithm families (empty: all).
    pub families: Vec<Family>,
    /// Settings of every run, `KEY=VALUE`.
    pub set: Vec<String>,
    /// The output directory (sweeps, runs, report), absolute ([`resolve`]).
    pub out: PathBuf,
}

impl Grid {
    /// The blocks of the grid these flags select, written as sweep files.
    pub fn sweeps(&self) -> Result<Vec<BlockSweep>> {
        if !(self.scale > 0.0 && self.scale <= 1.0) {
            bail!("--scale {}: give a fraction in (0, 1] of the paper's budgets", self.scale);
        }
        let known_maps: Vec<&str> = GRID.iter().flat_map(|b| b.maps.iter().copied()).collect();
        for m in &self.only {
            if !known_maps.contains(&m.as_str()) {
                bail!("--only {m}: the paper's maps are maze, river-deadend, barto-big and zigzag (MiniGrid)");
            }
        }
        // --set in a fixed order, each key once, so the sweep files do not depend on the
        // order of the flags.
        let mut sets: BTreeMap<String, String> = BTreeMap::new();
        for kv in &self.set {
            let (k, v) = crate::runconfig::split_set(kv)?;
            if sets.insert(k.to_string(), v.to_string()).is_some() {
                bail!("--set {k}: given twice; give each setting once");
            }
        }
        let dir = self.out.join("sweeps");
        let mut out = Vec::new();
        for (k, block) in GRID.iter().enumerate() {
            let maps: Vec<&str> = block
                .maps
                .iter()
                .copied()
                .filter(|m| self.only.is_empty() || self.only.iter().any(|o| o == m))
                .collect();
            let variants: Vec<&str> = block
                .variants
                .iter()
                .copied()
                .filter(|v| self.families.is_empty() || self.families.contains(&family_of(v)))
                .collect();
            if maps.is_empty() || variants.is_empty() {
                continue;
            }
            let (p, l) =
                ((10_000.0 * self.scale).round().max(1.0) as u64, (10_000.0 * self.scale).round().max(1.0) as u64);
            let mut algos: Vec<&str> = Vec::new();
            let mut stages: Vec<&str> = Vec::new();
            for v in &variants {
                let v = v.parse::<Variant>().map_err(|e| anyhow!(e))?;
                let (a, s) = (v.algo.as_str(), v.stages.as_str());
                if !algos.contains(&a) {
                    algos.push(a);
                }
                if !stages.contains(&s) {
                    stages.push(s);
                }
            }
            let name = format!("{}-{}", block.env, k);
            // The sweep file as values; text only when it is written.
            let list = |v: &[&str]| toml::Value::Array(v.iter().map(|s| toml::Value::String(s.to_string())).collect());
            let int = |v: u64| toml::Value::Integer(v as i64);
            let mut fixed = toml::Table::new();
            fixed.insert("env".into(), block.env.into());
            fixed.insert("stages.pretrain".into(), int(p));
            fixed.insert("stages.interval".into(), int(l));
            let mut axes = toml::Table::new();
            axes.insert("map".into(), list(&maps));
            axes.insert("algo".into(), list(&algos));
            axes.insert("stages".into(), list(&stages));
            axes.insert("objective".into(), list(&["goal", "return"]));
            axes.insert(
                "seed".into(),
                toml::Value::Table([("from".into(), int(1)), ("to".into(), int(self.seeds))].into_iter().collect()),
            );
            for (k, v) in &sets {
                let (k, v) = (k.as_str(), v.as_str());
                if [
                    "env",
                    "map",
                    "algo",
                    "seed",
                    "stages.kind",
                    "stages.objective",
                    "stages.pretrain",
                    "stages.interval",
                ]
                .contains(&k)
                {
                    bail!("--set {k}: the grid sets it (use --only, --families, --seeds, --scale)");
                }
                fixed.insert(k.into(), crate::runconfig::parse_value(v));
            }
            let mut file = toml::Table::new();
            file.insert("name".into(), name.clone().into());
            file.insert("out".into(), self.out.join("sweeps").join(&name).display().to_string().into());
            file.insert("fixed".into(), toml::Value::Table(fixed));
            file.insert("axes".into(), toml::Value::Table(axes));
            // DQNPR is a baseline only (its replay is already prioritised; EID with it is not
            // a variant of the paper).
            if algos.contains(&Algo::Dqnpr.as_str()) && stages.contains(&StageKind::Eid.as_str()) {
                let exclude: toml::Table =
                    [("algo".into(), Algo::Dqnpr.as_str().into()), ("stages".into(), StageKind::Eid.as_str().into())]
                        .into_iter()
                        .collect();
                file.insert("exclude".into(), toml::Value::Array(vec![toml::Value::Table(exclude)]));
            }
            let text = format!(
                "# The paper's grid, block {k}: {} on {}. Written by esrl reproduce.\n{}",
                variants.join(", "),
                maps.join(", "),
                toml::to_string(&file).map_err(|e| anyhow!("cannot write the sweep file of block {k}: {e}"))?
            );
            let file = dir.join(format!("{name}.toml"));
            out.push(BlockSweep { block: *block, file, text, maps, variants });
        }
        if out.is_empty() {
            bail!("--only and --families select no part of the paper's grid");
        }
        // An output directory made with other flags keeps its sweep files: its runs were
        // trained for them, and a report must not mix the two. Where it was (a moved or
        // copied directory) does not matter.
        for s in &out {
            if let Some(old) = existing_sweep_file(&s.file)? {
                if old.as_deref().and_then(settings_of).is_none()
                    || old.as_deref().and_then(settings_of) != settings_of(&s.text)
                {
                    bail!(
                        "{} was made with other flags (its sweep file {} differs: scale, seeds, --only, --families or --set); repeat the flags that made it, or choose another --out",
                        self.out.display(),
                        s.file.display()
                    );
                }
            }
        }
        Ok(out)
    }

    /// Writes the sweep files that are new, then plans each (every run's configuration
    /// validated, as `esrl sweep plan` does); a refused plan removes the files written here.
    pub fn write_sweeps(&self, sweeps: &[BlockSweep]) -> Result<()> {
        let mut written = Vec::new();
        let result = (|| -> Result<()> {
            for s in sweeps {
                // sweeps() refused any existing file that is not this one's text, moved.
                let old = existing_sweep_file(&s.file)?.flatten();
                if old.is_none() {
                    let dir = s.file.parent().expect("a sweep file's directory");
                    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
                    esrl_report::write_atomic(&s.file, s.text.as_bytes())?;
                    written.push(s.file.clone());
                } else if old.as_deref() != Some(s.text.as_str()) {
                    // The same settings in a directory that moved: point it at where it is.
                    esrl_report::write_atomic(&s.file, s.text.as_bytes())?;
                }
            }
            for s in sweeps {
                crate::sweep::validate(&s.file)?;
            }
            Ok(())
        })();
        if result.is_err() {
            for f in &written {
                let _ = std::fs::remove_file(f);
            }
        }
        result
    }
}

/// An existing sweep file's text: None when there is none, Some(None) when its bytes are not
/// UTF-8 text (so not a file esrl wrote); other read errors fail with the path.
fn existing_sweep_file(path: &Path) -> Result<Option<Option<String>>> {
    match std::fs::read(path) {
        Ok(bytes) => Ok(Some(String::from_utf8(bytes).ok())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(anyhow!("cannot read {}: {e}", path.display())),
    }
}

/// What `esrl reproduce` found under its directory: the report's runs, and what it could
/// not use.
pub struct Collected {
    /// The report's markdown.
    pub markdown: String,
    /// The report's folder.
    pub dir: PathBuf,
    /// Runs in the report.
    pub runs: usize,
    /// Sweeps without runs yet.
    pub missing: usize,
    /// Runs not done (running, stopped or failed).
    pub not_done: usize,
    /// Finished runs left out, each with the reason.
    pub skipped: Vec<String>,
}

/// Reads back every finished run of `sweeps` (checking again the final checks that do not
/// fit), and writes the report into OUT/report; `command` is the command line it names.
pub fn report(grid: &Grid, sweeps: &[BlockSweep], command: String, observer: &dyn Observer) -> Result<Collected> {
    // Every finished run, checked at the paper's final precision: Racetrack exactly (the
    // run's own final check is exact, both properties), MiniGrid sequentially at ε = 0.01.
    // A run that cannot be read is left out of the report and named in it.
    let mut runs = Vec::new();
    let mut maps: BTreeMap<String, MapInfo> = BTreeMap::new();
    let mut checking: BTreeMap<&str, BTreeSet<String>> = BTreeMap::new();
    let mut skipped = Vec::new();
    let mut not_done = 0;
    let mut missing = 0;
    let mut seen = BTreeSet::new();
    for s in sweeps {
        let sweep_dir =
            esrl_sweep::state::SweepDir::new(&grid.out.join("sweeps").join(s.file.file_stem().unwrap_or_default()));
        if !sweep_dir.root().join("runs").is_dir() {
            missing += 1;
            continue;
        }
        // The plan's runs only, each checked against the settings the plan gives it: a run
        // directory whose config.toml was edited, swapped or emptied, or that links to
        // another run, is not the run its name says.
        for (name, cfg) in crate::sweep::planned_runs(&s.file)? {
            let dir = sweep_dir.run_dir(&name);
            if !dir.exists() {
                continue;
            }
            match crate::sweep::run_status(&sweep_dir, &name, &cfg) {
                Err(why) => {
                    skipped.push(format!("{}: {why}", dir.display()));
                    continue;
                }
                Ok(esrl_sweep::state::RunStatus::Done(_)) => {}
                Ok(_) => {
                    not_done += 1;
                    continue;
                }
            }
            match load_run(&dir, &mut maps, observer) {
                Ok((run, how)) => {
                    let key = (run.variant.clone(), run.map.clone(), run.seed);
                    if !seen.insert(key) {
                        skipped.push(format!(
                            "{}: a second run of {} on {} with seed {}",
                            dir.display(),
                            run.variant,
                            run.map,
                            run.seed
                        ));
                        continue;
                    }
                    checking.entry(s.block.env).or_default().insert(how);
                    runs.push(run);
                }
                Err(e) => skipped.push(format!("{}: {e:#}", dir.display())),
            }
        }
    }
    if runs.is_empty() {
        bail!("no finished run under {} yet; run esrl reproduce without --report-only first", grid.out.display());
    }
    let header = ReportHeader {
        command,
        version: env!("CARGO_PKG_VERSION").into(),
        checking: checking
            .iter()
            .map(|(env, how)| format!("{env}: {}", how.iter().cloned().collect::<Vec<_>>().join(", and ")))
            .collect::<Vec<_>>()
            .join("; "),
        skipped: skipped.clone(),
        seeds: grid.seeds as usize,
        scale: grid.scale,
        overrides: grid.set.clone(),
        disclosures: disclosures(&runs),
    };
    let dir = grid.out.join("report");
    let markdown = write_report(&header, &runs, &maps, &dir)?;
    Ok(Collected { markdown, dir, runs: runs.len(), missing, not_done, skipped })
}

#[cfg(test)]
mod tests {
    use super::*;
    use esrl_report::paper::{ADDED, FIGURES, TEXT_CLAIMS};

    #[test]
    fn every_variant_the_grid_and_the_claims_name_is_a_variant_that_prints_back() {
        let grid = GRID.iter().flat_map(|b| b.variants.iter().copied());
        let claims = FIGURES
            .iter()
            .flat_map(|f| f.tests)
            .chain(ADDED.iter().flat_map(|a| a.tests))
            .chain(TEXT_CLAIMS.iter().flat_map(|t| t.tests))
            .flat_map(|c| [c.variant, c.baseline]);
        for name in grid.chain(claims).filter(|v| !v.is_empty()) {
            let v: Variant = name.parse().unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(v.to_string(), name);
        }
        assert_eq!(family_of("DQNPR"), Family::Dqn);
        assert_eq!(family_of("EPR^G_DDQN"), Family::Ddqn);
    }
}

#[cfg(test)]
mod sweep_file_tests {
    use super::*;

    #[test]
    fn the_grid_writes_the_sweep_files_it_wrote_as_text_before() {
        let out = PathBuf::from("/tmp/grid");
        let grid = Grid {
            seeds: 8,
            scale: 1.0,
            only: vec!["maze".into()],
            families: vec![Family::Dqn],
            set: vec!["stages.eps=0.2".into(), "dqn.lr=0.001".into()],
            out: out.clone(),
        };
        let sweeps = grid.sweeps().unwrap();
        assert_eq!(sweeps.len(), 1);
        // The text the grid wrote by hand before it built the file as values.
        let before = r#"# The paper's grid, block 0: DQN, DQNPR, EID^R_DQN, EPR^R_DQN, EID^G_DQN, EPR^G_DQN on maze. Written by esrl reproduce.
name = "racetrack-0"
out = "/tmp/grid/sweeps/racetrack-0"

[fixed]
env = "racetrack"
"stages.pretrain" = 10000
"stages.interval" = 10000
"dqn.lr" = 0.001
"stages.eps" = 0.2

[axes]
map = ["maze"]
algo = ["dqn", "dqnpr"]
stages = ["none", "eid", "epr"]
objective = ["goal", "return"]
seed = { from = 1, to = 8 }

[[exclude]]
algo = "dqnpr"
stages = "eid"
"#;
        let s = &sweeps[0];
        assert_eq!(s.text.parse::<toml::Table>().unwrap(), before.parse::<toml::Table>().unwrap(), "{}", s.text);
        assert!(s.text.starts_with("# The paper's grid, block 0: DQN, DQNPR"));
        assert_eq!(settings_of(&s.text), settings_of(before));
        assert_eq!(s.file, out.join("sweeps/racetrack-0.toml"));
    }
}
