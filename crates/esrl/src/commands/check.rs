//! `esrl check`, `esrl plot heatmap` and `esrl export-chain`.

use crate::args::{resolve_threads, MethodArgs, PropertyFlag, Regions};
use crate::subject::Subject;
use crate::terminal::Terminal;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use esrl_check::{CheckTask, Property};
use esrl_env::{with_env, with_finite_env, EnvSpec, Environment, FiniteEnvironment};
use esrl_report::results::{read_results, write_heatmaps};
use esrl_report::write_atomic;
use esrl_run::check::{execute, plan_task, summary_lines, CheckPlan};
use std::path::{Path, PathBuf};

/// Arguments of `esrl check`.
#[derive(Args, Debug)]
pub struct CheckArgs {
    /// A policy file (safetensors) or a run directory (uses its policy.safetensors and config).
    policy: String,
    /// Map (default: the one the policy was trained on).
    #[arg(long)]
    map: Option<String>,
    /// Racetrack noise (default: the run's, else the map's).
    #[arg(long)]
    noise: Option<f64>,
    /// What to estimate per region.
    #[arg(long, value_enum, default_value_t = PropertyFlag::Both)]
    property: PropertyFlag,
    /// Regions: all, selected, or an overlay FILE of the map's shape with `#` on the cells to check.
    #[arg(long, default_value = "all")]
    regions: Regions,
    #[command(flatten)]
    method: MethodArgs,
    /// One guarantee for all regions together (κ divided over them) instead of per region.
    #[arg(long)]
    simultaneous: bool,
    /// Seed of the simulation streams.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Evaluate a stochastic (A2C) policy by its most likely action instead of sampling.
    #[arg(long)]
    greedy: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Output directory [default: RUN/check (RUN/check-MAP with --map or --noise), or POLICY.check].
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// `esrl plot ...`
#[derive(Subcommand, Debug)]
pub enum PlotCommand {
    /// Redraw the heat maps of a results.json.
    Heatmap(HeatmapArgs),
}

/// Arguments of `esrl plot heatmap`.
#[derive(Args, Debug)]
pub struct HeatmapArgs {
    /// A results.json written by `esrl check`.
    results: PathBuf,
    /// Output folder [default: beside results.json].
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Arguments of `esrl export-chain`.
#[derive(Args, Debug)]
pub struct ExportArgs {
    /// A policy file or run directory.
    policy: String,
    /// Map (default: the one the policy was trained on).
    #[arg(long)]
    map: Option<String>,
    /// Racetrack noise (default: the run's, else the map's).
    #[arg(long)]
    noise: Option<f64>,
    /// Evaluate a stochastic policy by its most likely action.
    #[arg(long)]
    greedy: bool,
    /// Output directory (chain.drn for Storm; chain.tra/.lab/.sta/.srew for PRISM).
    #[arg(long)]
    out: PathBuf,
    /// Give up once the chain reaches more states than this (memory stays bounded).
    #[arg(long, default_value_t = esrl_check::DEFAULT_MAX_STATES, value_name = "STATES")]
    max_states: usize,
}

impl CheckArgs {
    /// Resolves every setting (policy, environment, task, threads, output) before any work.
    fn plan(&self) -> Result<CheckPlan> {
        let subject = Subject::load(&self.policy, self.map.as_deref(), self.noise, self.greedy)?;
        let m = self.method.settings();
        let task = plan_task(&subject, &m, self.property.properties(), &self.regions, self.simultaneous, self.seed)?;
        let threads = resolve_threads(self.threads)?;
        let out = self.out.clone().unwrap_or_else(|| match &subject.run_dir {
            // Another map or noise than the run's: beside the run's own check, not over it.
            Some(d) if self.map.is_some() || self.noise.is_some() => {
                let stem =
                    Path::new(&subject.map).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                let noise = self.noise.map(|n| format!("-noise{n}")).unwrap_or_default();
                d.join(format!("check-{stem}{noise}"))
            }
            Some(d) => d.join("check"),
            None => subject.policy_file.with_extension("check"),
        });
        // Writing into a run directory: one writer at a time (see esrl_report::rundir).
        let lock = subject.run_dir.as_ref().is_some_and(|d| out.starts_with(d));
        Ok(CheckPlan { subject, task, threads, max_states: m.max_states, max_steps: m.max_steps, lock, out })
    }
}

/// `esrl check`.
pub fn run(a: CheckArgs) -> Result<()> {
    let plan = a.plan()?;
    let out = plan.out.clone();
    let file = execute(plan, &Terminal::new(a.quiet, "regions"))?;
    for line in summary_lines(&file, &out) {
        eprintln!("{line}");
    }
    Ok(())
}

/// `esrl plot ...`.
pub fn plot(c: PlotCommand) -> Result<()> {
    match c {
        PlotCommand::Heatmap(a) => {
            let f = read_results(&a.results)?;
            let noise = if f.env_kind.is_finite() { f.noise } else { None };
            let env = EnvSpec { kind: f.env_kind, map: f.map.clone(), noise, obstacles: f.obstacles }.load()?;
            let out = a.out.clone().unwrap_or_else(|| a.results.parent().unwrap_or(Path::new(".")).to_path_buf());
            std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
            with_env!(&env, e => {
                if let Some(r) = f.regions.iter().find(|r| r.region >= e.n_regions() || e.region_cells()[r.region] != r.cell) {
                    bail!("{}: region {} does not match map {} (was the map file changed?)", a.results.display(), r.region, f.map);
                }
                write_heatmaps(e, &f, &out)?
            });
            eprintln!("wrote heat maps to {}", out.display());
            Ok(())
        }
    }
}

/// `esrl export-chain`.
pub fn export(a: ExportArgs) -> Result<()> {
    let subject = Subject::load(&a.policy, a.map.as_deref(), a.noise, a.greedy)?;
    with_finite_env!(&subject.env, env => export_on(env, &subject, &a), _ => bail!(
        "export-chain needs a finite environment: the state space of {} is too large to enumerate",
        subject.env.describe().0
    ))
}

/// [`export`] on the subject's finite environment `env`.
fn export_on<E: FiniteEnvironment>(env: &E, subject: &Subject, a: &ExportArgs) -> Result<()> {
    let task = CheckTask::exact(vec![Property::Goal], (0..env.n_regions()).collect(), subject.horizon, subject.gamma);
    task.validate(env, &subject.policy)?;
    if a.max_states == 0 {
        bail!("--max-states must be positive");
    }
    let chain =
        esrl_check::exact::build_chain_within(env, &subject.policy, subject.horizon, a.max_states).map_err(|e| {
            anyhow::anyhow!(
                "the induced Markov chain has more than {} reachable states; raise --max-states to export it",
                e.limit
            )
        })?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
    let header = format!(
        "Exported by esrl {} from {} on {} ({}); T = {}.\nCheck e.g. P=? [F<={} \"goal\"] per initial state.",
        env!("CARGO_PKG_VERSION"),
        subject.policy_file.display(),
        env.name(),
        subject.env.describe().1,
        subject.horizon,
        subject.horizon
    );
    write_atomic(&a.out.join("chain.drn"), esrl_check::export::to_drn(env, &chain, &header).as_bytes())?;
    let [tra, lab, sta, srew] = esrl_check::export::to_prism(env, &chain);
    for (ext, text) in [("tra", tra), ("lab", lab), ("sta", sta), ("srew", srew)] {
        write_atomic(&a.out.join(format!("chain.{ext}")), text.as_bytes())?;
    }
    eprintln!(
        "chain with {} states (+ goal, crash) and {} transitions written to {} (chain.drn for Storm; chain.tra/.lab/.sta/.srew for PRISM)",
        chain.states.len(),
        chain.edges.len(),
        a.out.display()
    );
    Ok(())
}
