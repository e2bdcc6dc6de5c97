//! `esrl compare`: check the final policies of several runs with one method and tabulate
//! the paper's measures per variant (mean ± 95% interval over seeds, and the best seed).

use crate::args::{MethodArgs, Regions};
use crate::commands::check::{check_with_bar, plan_task};
use crate::runconfig::read_run_config;
use crate::subject::Subject;
use anyhow::{bail, Context, Result};
use clap::Args;
use esrl_check::{check_exact_within, summarize, CheckTask, Method, Property};
use esrl_env::{with_env, with_finite_env, AnyEnv};
use esrl_report::compare::{write_comparison, RunMeasures};
use esrl_stages::RunConfig;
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
            let task = plan_task(&subject, &self.method, props, &Regions::All, false, 1)
                .with_context(|| dir.display().to_string())?;
            planned.push(PlannedRun { dir: dir.clone(), cfg, subject, task });
        }
        Ok(planned)
    }
}

/// Checks one run: exact, or statistical through the run's cache.
fn check_run(p: &PlannedRun, a: &CompareArgs) -> Result<Vec<esrl_check::RegionResult>> {
    let PlannedRun { dir, subject, task, .. } = p;
    if task.method == Method::Exact {
        return Ok(
            with_finite_env!(&subject.env, e => check_exact_within(e, &subject.policy, task, a.method.max_states)?.0,
            _ => bail!("{}: exact analysis needs a finite environment", dir.display())),
        );
    }
    let policy = std::fs::read(&subject.policy_file)
        .with_context(|| format!("cannot read {}", subject.policy_file.display()))?;
    if !a.no_cache {
        if let Some(r) = esrl_report::cache::lookup(dir, &policy, task) {
            return Ok(r);
        }
    }
    let label = dir.display().to_string();
    let r = with_env!(&subject.env, e => check_with_bar(e, &subject.policy, task, &label, a.quiet)?);
    if !a.no_cache {
        // A run directory we may not write (read-only, full) still compares, uncached.
        if let Err(e) = esrl_report::cache::store(dir, &policy, task, &r) {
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
        let map = match &p.subject.env {
            AnyEnv::Racetrack(e) => e.map_name().to_string(),
            AnyEnv::MiniGrid(e) => e.layout_name().to_string(),
        };
        runs.push(RunMeasures {
            dir: p.dir.display().to_string(),
            variant,
            map,
            seed,
            values: [r.mean, r.variance, r.mean_selected, g.mean, g.mean_selected],
        });
    }
    methods_used.dedup();
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
    let md = write_comparison(&runs, &methods_used, a.method.eps, a.method.kappa, &a.out)?;
    print!("{md}");
    eprintln!("wrote {}/table.md, table.csv and bar charts", Path::new(&a.out).display());
    Ok(())
}
