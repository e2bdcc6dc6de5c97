//! `esrl compare` as a library call: check the final policies of several runs with one
//! method (through each run's cache where the method is statistical) and tabulate the
//! paper's measures per variant, with the optimum of every finite map beside them.

use crate::check::{optimum_beside, plan_task, statistical, MethodSettings, Regions};
use crate::observe::Observer;
use crate::runconfig::{differing_fields, read_run_config};
use crate::subject::Subject;
use anyhow::{bail, Context, Result};
use esrl_check::{check_exact_within, summarize, CheckTask, Method, Property, RegionResult};
use esrl_env::{with_env, with_finite_env};
use esrl_report::compare::{write_comparison, MapOptimum, RunMeasures};
use esrl_stages::{RunConfig, StageKind};
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

/// What to compare and how.
#[derive(Clone, Debug)]
pub struct Comparison {
    /// Run directories (several variants, several seeds each).
    pub runs: Vec<PathBuf>,
    /// The checking method and its precision.
    pub method: MethodSettings,
    /// Check every policy afresh, ignoring (and not writing) the per-run caches.
    pub no_cache: bool,
    /// Output directory (table.md, table.csv, best.csv, bar charts).
    pub out: PathBuf,
}

/// One run of a comparison, resolved and validated.
struct PlannedRun {
    dir: PathBuf,
    cfg: RunConfig,
    subject: Subject,
    task: CheckTask,
}

/// Runs the comparison and returns its table (markdown), also written to `out`. Every run
/// is read and its check task validated before any is checked, so a bad run directory fails
/// in the first second, not after hours.
pub fn compare(c: &Comparison, observer: &dyn Observer) -> Result<String> {
    let planned = plan(c)?;
    let mut methods_used = Vec::new();
    let mut runs = Vec::new();
    for p in &planned {
        let results = check_run(p, c, observer)?;
        methods_used.push(p.task.method);
        let g = summarize(&results, Property::Goal).context("no goal results")?;
        let r = summarize(&results, Property::Return).context("no return results")?;
        let (variant, seed) = (p.cfg.variant_name(), p.cfg.train.seed);
        observer.note(&format!(
            "{}: {variant} seed {seed}: goal {:.4} (selected {:.4}), return {:.2}",
            p.dir.display(),
            g.mean,
            g.mean_selected,
            r.mean
        ));
        runs.push(RunMeasures {
            dir: p.dir.display().to_string(),
            variant,
            map: p.subject.env.map_name().to_string(),
            seed,
            values: [r.mean, r.variance, r.mean_selected, g.mean, g.mean_selected],
            // What the variant's objective optimises: goal probability for ^G, else the return.
            criterion: if p.cfg.stages.kind != StageKind::None && p.cfg.stages.objective == Property::Goal {
                3
            } else {
                0
            },
        });
    }
    methods_used.dedup();
    let optimum = optima(&planned, c.method.max_states, observer);
    Ok(write_comparison(&runs, &methods_used, c.method.eps, c.method.kappa, &optimum, &c.out)?)
}

fn plan(c: &Comparison) -> Result<Vec<PlannedRun>> {
    let mut seen: BTreeMap<PathBuf, &PathBuf> = BTreeMap::new();
    let mut planned = Vec::new();
    for dir in &c.runs {
        let canonical = std::fs::canonicalize(dir)
            .with_context(|| format!("{} is not a run directory (cannot be opened)", dir.display()))?;
        if let Some(first) = seen.insert(canonical, dir) {
            bail!(
                "run {} is given twice (also as {}); each run directory counts as one seed, give it once",
                dir.display(),
                first.display()
            );
        }
        let (cfg, _) = read_run_config(dir)?;
        let subject = Subject::load(&dir.display().to_string(), None, None, false)?;
        let props = vec![Property::Goal, Property::Return];
        let task = plan_task(&subject, &c.method, props, &Regions::All, false, 1)
            .with_context(|| dir.display().to_string())?;
        planned.push(PlannedRun { dir: dir.clone(), cfg, subject, task });
    }
    same_experiment(&planned)?;
    std::fs::create_dir_all(&c.out).with_context(|| format!("cannot create {}", c.out.display()))?;
    Ok(planned)
}

/// The runs pooled as one variant must be seeds of one experiment: the same configuration
/// but for the seed, and different seeds (a copied run would count twice).
fn same_experiment(planned: &[PlannedRun]) -> Result<()> {
    let mut first: BTreeMap<(String, String), &PlannedRun> = BTreeMap::new();
    for p in planned {
        // The same key `write_comparison` groups by: the map's name and the variant.
        let key = (p.subject.env.map_name().to_string(), p.cfg.variant_name());
        let Some(q) = first.get(&key) else {
            first.insert(key, p);
            continue;
        };
        if q.cfg.train.seed == p.cfg.train.seed {
            bail!(
                "runs {} and {} are both {} on {} with seed {}: the same experiment twice would count as two seeds; give one of them",
                q.dir.display(),
                p.dir.display(),
                key.1,
                key.0,
                p.cfg.train.seed
            );
        }
        let differ = differing_fields(&q.cfg, &p.cfg);
        if !differ.is_empty() {
            bail!(
                "runs {} and {} are both {} on {} but differ in {}; compare runs that differ only in the seed (one configuration per variant)",
                q.dir.display(),
                p.dir.display(),
                key.1,
                key.0,
                differ.join(", ")
            );
        }
    }
    Ok(())
}

/// Checks one run: exact, or statistical through the run's cache.
fn check_run(p: &PlannedRun, c: &Comparison, observer: &dyn Observer) -> Result<Vec<RegionResult>> {
    let PlannedRun { dir, subject, task, .. } = p;
    if task.method == Method::Exact {
        let (states, steps) = (c.method.max_states, c.method.max_steps);
        return Ok(with_finite_env!(&subject.env, e => check_exact_within(e, &subject.policy, task, states, steps)?.0,
            _ => bail!("{}: exact analysis needs a finite environment", dir.display())));
    }
    // The hash of the bytes the checked policy was read from (not of a second read).
    let policy = subject.policy_hash.clone().context("compare loads its policies from files")?;
    let env_key = with_env!(&subject.env, e => esrl_report::cache::env_key(e, subject.noise));
    if !c.no_cache {
        if let Some(r) = esrl_report::cache::lookup(dir, &policy, task, &env_key) {
            return Ok(r);
        }
    }
    let label = dir.display().to_string();
    let r = with_env!(&subject.env, e => statistical(e, &subject.policy, task, None, &label, observer)?);
    if !c.no_cache {
        // One writer per run directory; one we may not write (read-only, full, in use) still
        // compares, uncached.
        let stored = esrl_report::rundir::RunLock::acquire(dir)
            .map_err(|e| e.to_string())
            .and_then(|_lock| esrl_report::cache::store(dir, &policy, task, &env_key, &r).map_err(|e| e.to_string()));
        if let Err(e) = stored {
            observer.note(&format!("note: results of {} not cached ({e}); the comparison goes on", dir.display()));
        }
    }
    Ok(r)
}

/// The optimum of every finite map compared (value iteration, within the runs' T and γ): one
/// per map name, so only where every run on it has the same noise, T and γ.
fn optima(planned: &[PlannedRun], max_states: usize, observer: &dyn Observer) -> BTreeMap<String, MapOptimum> {
    let mut task_of: BTreeMap<String, (Option<f64>, usize, f64)> = BTreeMap::new();
    let mut mixed = BTreeSet::new();
    for p in planned {
        let key = (p.subject.noise, p.task.horizon, p.task.gamma);
        let map = p.subject.env.map_name().to_string();
        if *task_of.entry(map.clone()).or_insert(key) != key {
            mixed.insert(map);
        }
    }
    for map in &mixed {
        observer.note(&format!("note: runs on {map} differ in noise, T or γ: no optimum is shown for it"));
    }
    let mut optimum = BTreeMap::new();
    for p in planned {
        let map = p.subject.env.map_name().to_string();
        if optimum.contains_key(&map) || mixed.contains(&map) {
            continue;
        }
        let beside = with_finite_env!(&p.subject.env, e => optimum_beside(e, &p.task, max_states, observer), _ => None);
        if let Some(o) = beside {
            if let (Some(g), Some(r)) = (o.goal_summary, o.return_summary) {
                let m = MapOptimum {
                    ret: r.mean,
                    ret_selected: r.mean_selected,
                    goal: g.mean,
                    goal_selected: g.mean_selected,
                };
                optimum.insert(map, m);
            }
        }
    }
    optimum
}
