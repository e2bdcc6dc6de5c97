//! `esrl compare`: check the final policies of several runs with one method and tabulate
//! the paper's measures per variant (mean ± 95% interval over seeds, and the best seed).

use crate::args::{MethodArgs, Regions};
use crate::runconfig::{differing_fields, read_run_config};
use crate::subject::Subject;
use crate::terminal::Terminal;
use anyhow::{bail, Context, Result};
use clap::Args;
use esrl_check::{check_exact_within, summarize, CheckTask, Method, Property};
use esrl_env::{with_env, with_finite_env, AnyEnv};
use esrl_report::compare::{write_comparison, MapOptimum, RunMeasures};
use esrl_run::check::{optimum_beside, plan_task, statistical};
use esrl_stages::{RunConfig, StageKind};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Arguments of `esrl compare`.
#[derive(Args, Debug)]
pub struct CompareArgs {
    /// Run directories (several variants, several seeds each).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    #[command(flatten)]
    method: MethodArgs,
    /// Output directory.
    #[arg(long, default_value = "compare")]
    out: PathBuf,
    /// Check every policy afresh, ignoring (and not writing) the per-run cache
    /// RUN/compare-cache/, which otherwise keeps each run's results for the same policy file
    /// and check task (a comparison re-run as more seeds arrive checks only the new runs).
    #[arg(long)]
    no_cache: bool,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// One run of a comparison, resolved and validated.
struct PlannedRun {
    dir: PathBuf,
    cfg: RunConfig,
    subject: Subject,
    task: CheckTask,
}

impl CompareArgs {
    /// The comparison of a sweep's group of runs, into `out`.
    pub fn for_collect(runs: Vec<PathBuf>, method: MethodArgs, out: PathBuf, quiet: bool) -> CompareArgs {
        CompareArgs { runs, method, out, no_cache: false, quiet }
    }

    /// Reads every run and validates its check task (work bound included) before any run is
    /// checked, so a bad run directory fails in the first second, not after hours.
    fn plan(&self) -> Result<Vec<PlannedRun>> {
        let mut seen: BTreeMap<PathBuf, &PathBuf> = BTreeMap::new();
        let mut planned = Vec::new();
        for dir in &self.runs {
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
            let task = plan_task(&subject, &self.method.settings(), props, &Regions::All, false, 1)
                .with_context(|| dir.display().to_string())?;
            planned.push(PlannedRun { dir: dir.clone(), cfg, subject, task });
        }
        same_experiment(&planned)?;
        std::fs::create_dir_all(&self.out).with_context(|| format!("cannot create {}", self.out.display()))?;
        Ok(planned)
    }
}

/// The runs pooled as one variant must be seeds of one experiment: the same configuration
/// but for the seed, and different seeds (a copied run would count twice).
fn same_experiment(planned: &[PlannedRun]) -> Result<()> {
    let mut first: BTreeMap<(String, String), &PlannedRun> = BTreeMap::new();
    for p in planned {
        // The same key `write_comparison` groups by: the map's name and the variant.
        let key = (map_name(&p.subject.env), p.cfg.variant_name());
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

/// The name a comparison groups a run's map under (a file's stem, or the shipped name).
fn map_name(env: &AnyEnv) -> String {
    match env {
        AnyEnv::Racetrack(e) => e.map_name().to_string(),
        AnyEnv::MiniGrid(e) => e.layout_name().to_string(),
    }
}

/// Checks one run: exact, or statistical through the run's cache.
fn check_run(p: &PlannedRun, a: &CompareArgs) -> Result<Vec<esrl_check::RegionResult>> {
    let PlannedRun { dir, subject, task, .. } = p;
    if task.method == Method::Exact {
        let (states, steps) = (a.method.max_states, a.method.max_steps);
        return Ok(with_finite_env!(&subject.env, e => check_exact_within(e, &subject.policy, task, states, steps)?.0,
            _ => bail!("{}: exact analysis needs a finite environment", dir.display())));
    }
    // The hash of the bytes the checked policy was read from (not of a second read).
    let policy = subject.policy_hash.clone().expect("compare loads its policies from files");
    let env_key = with_env!(&subject.env, e => esrl_report::cache::env_key(e, subject.noise));
    if !a.no_cache {
        if let Some(r) = esrl_report::cache::lookup(dir, &policy, task, &env_key) {
            return Ok(r);
        }
    }
    let label = dir.display().to_string();
    let observer = Terminal::new(a.quiet, "regions");
    let r = with_env!(&subject.env, e => statistical(e, &subject.policy, task, None, &label, &observer)?);
    if !a.no_cache {
        // One writer per run directory; one we may not write (read-only, full, in use) still
        // compares, uncached.
        let stored = esrl_report::rundir::RunLock::acquire(dir)
            .map_err(|e| e.to_string())
            .and_then(|_lock| esrl_report::cache::store(dir, &policy, task, &env_key, &r).map_err(|e| e.to_string()));
        if let Err(e) = stored {
            eprintln!("note: results of {} not cached ({e}); the comparison goes on", dir.display());
        }
    }
    Ok(r)
}

/// `esrl compare`.
pub fn run(a: CompareArgs) -> Result<()> {
    let planned = a.plan()?;
    let mut methods_used = Vec::new();
    let mut runs = Vec::new();
    for p in &planned {
        let results = check_run(p, &a)?;
        methods_used.push(p.task.method);
        let g = summarize(&results, Property::Goal).context("no goal results")?;
        let r = summarize(&results, Property::Return).context("no return results")?;
        let (variant, seed) = (p.cfg.variant_name(), p.cfg.train.seed);
        eprintln!(
            "{}: {variant} seed {seed}: goal {:.4} (selected {:.4}), return {:.2}",
            p.dir.display(),
            g.mean,
            g.mean_selected,
            r.mean
        );
        let map = map_name(&p.subject.env);
        runs.push(RunMeasures {
            dir: p.dir.display().to_string(),
            variant,
            map,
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
    // The optimum of every finite map compared (value iteration, within the runs' T and γ).
    let mut optimum = BTreeMap::new();
    // One optimum per map name, so only where every run on it has the same noise, T and γ.
    let mut task_of: BTreeMap<String, (Option<f64>, usize, f64)> = BTreeMap::new();
    let mut mixed = std::collections::BTreeSet::new();
    for p in &planned {
        let key = (p.subject.noise, p.task.horizon, p.task.gamma);
        if *task_of.entry(map_name(&p.subject.env)).or_insert(key) != key {
            mixed.insert(map_name(&p.subject.env));
        }
    }
    for map in &mixed {
        eprintln!("note: runs on {map} differ in noise, T or γ: no optimum is shown for it");
    }
    for p in &planned {
        let map = map_name(&p.subject.env);
        if optimum.contains_key(&map) || mixed.contains(&map) {
            continue;
        }
        let states = a.method.max_states;
        let observer = Terminal::new(a.quiet, "regions");
        let beside = with_finite_env!(&p.subject.env, e => optimum_beside(e, &p.task, states, &observer), _ => None);
        if let Some(o) = beside {
            if let (Some(g), Some(r)) = (o.goal_summary, o.return_summary) {
                optimum.insert(
                    map,
                    MapOptimum {
                        ret: r.mean,
                        ret_selected: r.mean_selected,
                        goal: g.mean,
                        goal_selected: g.mean_selected,
                    },
                );
            }
        }
    }
    let md = write_comparison(&runs, &methods_used, a.method.eps, a.method.kappa, &optimum, &a.out)?;
    print!("{md}");
    eprintln!("wrote {}/table.md, table.csv and bar charts", Path::new(&a.out).display());
    Ok(())
}
