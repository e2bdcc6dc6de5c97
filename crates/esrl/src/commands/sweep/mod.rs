//! `esrl sweep`: experiment grids from a sweep file (see `esrl_sweep` for the format).
//!
//! Every subcommand first resolves the whole sweep into a [`SweepPlan`]: each run's
//! configuration validated exactly as `esrl train` validates it, each run named, so a bad
//! value fails in the first second, naming the sweep file's line. `run` then executes runs
//! as child processes (`esrl sweep run-one`), `submit` writes and submits a Slurm job array
//! whose tasks run the same command, `status` reads the run directories (and `squeue`),
//! `collect` compares the finished runs.

use crate::args::MethodArgs;
use crate::commands::compare::CompareArgs;
use crate::commands::train::{self, TrainArgs, TrainEnd};
use crate::interrupt::{self, Exit};
use crate::runconfig::{read_run_config, same_values};
use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Subcommand};
use esrl_stages::{RunConfig, StageKind};
use esrl_sweep::local::{self, Ended, Event, Task};
use esrl_sweep::slurm::{self, JobScript};
use esrl_sweep::state::{unix_now, Record, RunStatus, SweepDir};
use esrl_sweep::{run_name, NamedRun, Plan, SweepFile};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

mod plan;
mod run;
mod status;
mod submit;

use plan::plan_cmd;
use run::{run_cmd, run_one_cmd};
use status::{collect_cmd, status_cmd};
use submit::submit_cmd;

/// `esrl sweep` subcommands.
#[derive(Subcommand, Debug)]
pub enum SweepCommand {
    /// List the runs a sweep file expands to, with their directory names and estimated cost.
    Plan(PlanArgs),
    /// Run the sweep on this machine, N runs at a time (resumable: run it again to continue).
    Run(RunArgs),
    /// Submit the sweep to Slurm as a job array (one task per run, requeued at its time limit).
    Submit(SubmitArgs),
    /// Show which runs are done, running, failed, stopped or waiting (and queued on Slurm).
    Status(StatusArgs),
    /// Compare the finished runs: one table per map (and per value of the other axes), into
    /// SWEEP/collect/GROUP/ (table.md, table.csv, best.csv, bar charts) with collect/index.md.
    Collect(CollectArgs),
    /// Train one run of the sweep (what `run` and each Slurm task execute).
    RunOne(RunOneArgs),
}

/// The sweep file and where its runs go.
#[derive(Args, Debug, Clone)]
pub struct SweepTarget {
    /// The sweep file (TOML: [fixed] settings, [axes], [[exclude]]; see README "Sweeps").
    file: PathBuf,
    /// The sweep directory [default: the file's `out`, else sweeps/NAME].
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Arguments of `esrl sweep plan`.
#[derive(Args, Debug)]
pub struct PlanArgs {
    #[command(flatten)]
    target: SweepTarget,
}

/// Arguments of `esrl sweep run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    target: SweepTarget,
    /// Runs at a time [default: one per core]; each gets cores / jobs threads for its stages
    /// and final check (results do not depend on it).
    #[arg(long, short)]
    jobs: Option<usize>,
    /// Run the runs that failed before again (by default they are reported and skipped).
    #[arg(long)]
    retry_failed: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Arguments of `esrl sweep submit`.
#[derive(Args, Debug)]
pub struct SubmitArgs {
    #[command(flatten)]
    target: SweepTarget,
    /// Submit to Slurm (the scheduler esrl supports; the default).
    #[arg(long)]
    slurm: bool,
    /// Slurm partition [default: the cluster's default partition].
    #[arg(long)]
    partition: Option<String>,
    /// Time limit per task (HH:MM:SS, D-HH:MM:SS, ...). A run longer than this checkpoints
    /// before the limit and is requeued, so it need not cover a whole run.
    #[arg(long, default_value = "04:00:00")]
    time: String,
    /// Cores per task (its stages and final check use them all).
    #[arg(long, default_value_t = 1)]
    cpus_per_task: usize,
    /// At most this many tasks at once (`--array=...%K`) [default: no limit].
    #[arg(long)]
    max_parallel: Option<usize>,
    /// Seconds before the time limit at which a task checkpoints and requeues [default: a
    /// tenth of --time, at least 60, at most 900].
    #[arg(long)]
    stop_before: Option<u64>,
    /// Write the job script and print it, without submitting.
    #[arg(long)]
    dry_run: bool,
    /// Submit the runs that failed before too.
    #[arg(long)]
    retry_failed: bool,
}

/// Arguments of `esrl sweep status`.
#[derive(Args, Debug)]
pub struct StatusArgs {
    #[command(flatten)]
    target: SweepTarget,
    /// List every run, not only those that are not done.
    #[arg(long)]
    all: bool,
    /// Wait until no run is running or queued (and no `sweep run` is at work), then show the
    /// status (exit status 0 when every run is done, 1 otherwise).
    #[arg(long)]
    wait: bool,
    /// With --wait: give up after this many seconds (exit status 2).
    #[arg(long, value_name = "SECONDS", requires = "wait")]
    timeout: Option<u64>,
}

/// Arguments of `esrl sweep collect`.
#[derive(Args, Debug)]
pub struct CollectArgs {
    #[command(flatten)]
    target: SweepTarget,
    #[command(flatten)]
    method: MethodArgs,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// Arguments of `esrl sweep run-one`.
#[derive(Args, Debug)]
pub struct RunOneArgs {
    #[command(flatten)]
    target: SweepTarget,
    /// The run's index in the plan (`esrl sweep plan` lists them).
    #[arg(long)]
    index: usize,
    /// Refuse to run unless the plan's fingerprint is this (job scripts pass the one they
    /// were written for, so an edited sweep file cannot shift a task onto another run).
    #[arg(long)]
    expect: Option<String>,
    /// Worker threads of the stages and the final check [default: $SLURM_CPUS_PER_TASK, else
    /// all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// Stop with a checkpoint once this many seconds have passed (exit status 75, resumable).
    #[arg(long, value_name = "SECONDS", value_parser = clap::value_parser!(u64).range(..=10 * 365 * 86400))]
    deadline_seconds: Option<u64>,
    /// Print `progress EPISODE TOTAL` lines on stdout.
    #[arg(long)]
    progress: bool,
}

/// `esrl sweep`.
pub fn run(c: SweepCommand) -> Result<()> {
    match c {
        SweepCommand::Plan(a) => plan_cmd(a),
        SweepCommand::Run(a) => run_cmd(a),
        SweepCommand::Submit(a) => submit_cmd(a),
        SweepCommand::Status(a) => status_cmd(a),
        SweepCommand::Collect(a) => collect_cmd(a),
        SweepCommand::RunOne(a) => run_one_cmd(a),
    }
}

/// A sweep resolved: every run's configuration validated and named.
struct SweepPlan {
    file: SweepFile,
    dir: SweepDir,
    plan: Plan,
    configs: Vec<RunConfig>,
    left: esrl_sweep::file::LeftOut,
}

/// The configuration `--set` values resolve to, as `esrl train` resolves them.
fn resolve(set: Vec<String>) -> Result<(RunConfig, String)> {
    TrainArgs::for_sweep(set, PathBuf::new(), false, 1).resolved_config()
}

/// `KEY=VALUE` of one setting.
fn set_arg(key: &str, value: &toml::Value) -> String {
    format!("{key}={value}")
}

impl SweepTarget {
    /// Reads, expands and validates the sweep.
    fn plan(&self) -> Result<SweepPlan> {
        let file = SweepFile::read(&self.file)?;
        let path = file.path.display().to_string();
        // Each value alone first, so that a bad one is reported at its line.
        let fixed: Vec<String> = file.fixed.iter().map(|s| set_arg(&s.key, &s.value)).collect();
        for s in &file.fixed {
            resolve(vec![set_arg(&s.key, &s.value)])
                .map_err(|e| anyhow!("{path}:{}: [fixed] {}: {e:#}", s.line, s.key))?;
        }
        resolve(fixed.clone()).map_err(|e| anyhow!("{path}: the [fixed] settings together: {e:#}"))?;
        for axis in &file.axes {
            for v in &axis.values {
                let mut set = fixed.clone();
                set.push(set_arg(&axis.key, v));
                // The objective is tried with the stages the sweep runs.
                if axis.key == "stages.objective" {
                    let with_stages = file
                        .axes
                        .iter()
                        .find(|a| a.key == "stages.kind")
                        .and_then(|a| a.values.iter().find(|v| v.as_str() != Some("none")).cloned())
                        .or_else(|| file.fixed.iter().find(|s| s.key == "stages.kind").map(|s| s.value.clone()))
                        .filter(|v| v.as_str() != Some("none"));
                    let Some(kind) = with_stages else {
                        bail!(
                            "{path}:{}: axis objective: no run of this sweep has stages, and the objective applies only to them; add stages = [\"none\", \"eid\", \"epr\"] to [axes] or remove the objective",
                            axis.line
                        );
                    };
                    set.push(set_arg("stages.kind", &kind));
                }
                resolve(set).map_err(|e| {
                    anyhow!("{path}:{}: axis {} = {v}: {e:#}", axis.line, esrl_sweep::file::display_key(&axis.key))
                })?;
            }
        }
        let (specs, left) = file.expand()?;
        let mut runs: Vec<NamedRun> = Vec::with_capacity(specs.len());
        let mut configs = Vec::with_capacity(specs.len());
        let mut same: BTreeMap<String, usize> = BTreeMap::new();
        for (i, spec) in specs.into_iter().enumerate() {
            let (run, cfg, text) = named_run(&path, i, spec)?;
            // Two values that resolve to the same setting (1 and 1.0) would train one run twice.
            if let Some(j) = same.insert(text, i) {
                bail!(
                    "{path}: runs {j} and {i} have the same configuration ({} and {}); an axis lists one value twice in different forms",
                    runs[j].spec.set_args().join(" "),
                    run.spec.set_args().join(" ")
                );
            }
            runs.push(run);
            configs.push(cfg);
        }
        let plan = Plan::new(&file, runs)?;
        let out = self.out.clone().unwrap_or_else(|| file.out.clone());
        Ok(SweepPlan { dir: SweepDir::new(&out), file, plan, configs, left })
    }

    /// Reads and expands the sweep and resolves run `index` alone (what a task needs): the
    /// whole plan was validated by the `sweep run` or `sweep submit` that started the task,
    /// and the fingerprint, taken over the expanded settings, says whether the file still
    /// gives that plan. With `expect`, a file that cannot be read, parsed or resolved now
    /// counts as a changed plan: the task stops and records nothing.
    fn plan_one(&self, index: usize, expect: Option<&str>) -> Result<OneRun> {
        let changed = |why: String| -> anyhow::Error {
            Exit {
                code: esrl_sweep::EXIT_PLAN_CHANGED,
                message: format!(
                    "error: {why}; so this task cannot tell which run index {index} names now. Nothing was recorded: restore the file and start the sweep again (esrl sweep run, or esrl sweep submit on Slurm)"
                ),
            }
            .into()
        };
        let read = SweepFile::read(&self.file).and_then(|file| file.expand().map(|(specs, _)| (file, specs)));
        let (file, mut specs) = match (read, expect) {
            (Ok(r), _) => r,
            (Err(e), Some(_)) => return Err(changed(format!("the sweep file cannot be used now ({e})"))),
            (Err(e), None) => return Err(e.into()),
        };
        let path = file.path.display().to_string();
        let now = esrl_sweep::file::fingerprint(&specs);
        if let Some(expect) = expect {
            if expect != now {
                return Err(changed(format!("{path} changed since this task was started (plan {expect}, now {now})")));
            }
        }
        if index >= specs.len() {
            bail!("--index {index}: the sweep has runs 0 to {}", specs.len().saturating_sub(1));
        }
        let spec = specs.swap_remove(index);
        let (run, config, _) = match (named_run(&path, index, spec), expect) {
            (Ok(r), _) => r,
            (Err(e), Some(_)) => return Err(changed(format!("{e:#}"))),
            (Err(e), None) => return Err(e),
        };
        let out = self.out.clone().unwrap_or_else(|| file.out.clone());
        Ok(OneRun { dir: SweepDir::new(&out), run, config })
    }
}

/// One run of a sweep, resolved and named (what `sweep run-one` trains).
struct OneRun {
    dir: SweepDir,
    run: NamedRun,
    config: RunConfig,
}

/// Resolves run `i` of a sweep as `esrl train` would and names it: the run, its
/// configuration and that configuration's canonical text.
fn named_run(path: &str, i: usize, spec: esrl_sweep::RunSpec) -> Result<(NamedRun, RunConfig, String)> {
    let (cfg, text) =
        resolve(spec.set_args()).map_err(|e| anyhow!("{path}: run {i} ({}): {e:#}", spec.set_args().join(" ")))?;
    let stem = Path::new(&cfg.train.map).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = run_name(&stem, &cfg.variant_slug(), &spec.extras(), cfg.train.seed);
    Ok((NamedRun { name, spec, episodes: cfg.train.episodes }, cfg, text))
}

/// Whether a run's final policy reads back whole (its checksum matches): a damaged one makes a
/// done run one to resume, which writes it again.
fn policy_reads_back(run_dir: &Path) -> bool {
    let reads = |name: &str| {
        esrl_env::files::read_limited(&run_dir.join(name), crate::subject::MAX_POLICY_BYTES, "policy file")
            .is_ok_and(|b| esrl_nn::from_safetensors(&b).is_ok())
    };
    // The best-window network, where the run has one, too.
    reads("policy.safetensors")
        && (!run_dir.join("policy-best.safetensors").exists() || reads("policy-best.safetensors"))
}

/// A run directory's state; one trained with other settings than `config` is `Err` with
/// the fields that differ.
pub fn run_status(dir: &SweepDir, name: &str, config: &RunConfig) -> std::result::Result<RunStatus, String> {
    let run_dir = dir.run_dir(name);
    if run_dir.join("config.toml").exists() {
        match read_run_config(&run_dir) {
            Ok((_, text)) if same_values(config, &text) => {}
            Ok((stored, _)) => {
                let mut fields = crate::runconfig::differing_fields(&stored, config);
                if stored.train.seed != config.train.seed {
                    fields.insert(0, "seed".into());
                }
                return Err(format!(
                    "{} was trained with other settings than the sweep file gives it ({})",
                    run_dir.display(),
                    if fields.is_empty() { "checkpoint frequency".to_string() } else { fields.join(", ") }
                ));
            }
            Err(e) => return Err(format!("{e:#}")),
        }
    }
    Ok(dir.status(name))
}

impl SweepPlan {
    /// Run `i`'s state; a run directory trained with other settings than the plan's is
    /// `Err` with the fields that differ.
    fn status(&self, i: usize) -> std::result::Result<RunStatus, String> {
        run_status(&self.dir, &self.plan.runs[i].name, &self.configs[i])
    }

    /// Refuses to go on while any run directory holds other settings than the plan's.
    fn refuse_stale(&self) -> Result<()> {
        let stale: Vec<String> = (0..self.plan.runs.len()).filter_map(|i| self.status(i).err()).collect();
        if !stale.is_empty() {
            bail!(
                "{} runs of {} do not match the sweep file (edited since they ran, or another sweep file uses the same directory):\n  {}\nremove those run directories to train them afresh, restore the file, or give this sweep another --out",
                stale.len(),
                self.file.path.display(),
                stale.iter().take(10).cloned().collect::<Vec<_>>().join("\n  ")
            );
        }
        Ok(())
    }
}

/// Reads, expands and validates a sweep file as every subcommand does, without touching
/// its directory (for `esrl reproduce`, which writes sweep files).
pub fn validate(file: &Path) -> Result<()> {
    SweepTarget { file: file.to_path_buf(), out: None }.plan().map(|_| ())
}

/// The runs a sweep file gives, in plan order: each run's name and resolved configuration
/// (what `esrl reproduce` checks every run directory against).
pub fn planned_runs(file: &Path) -> Result<Vec<(String, RunConfig)>> {
    let p = SweepTarget { file: file.to_path_buf(), out: None }.plan()?;
    Ok(p.plan.runs.iter().map(|r| r.name.clone()).zip(p.configs).collect())
}

/// Seconds as `1 h 02 min`, `3 min 20 s` or `12 s`.
fn human(secs: f64) -> String {
    let s = secs.round() as u64;
    if s >= 3600 {
        format!("{} h {:02} min", s / 3600, s / 60 % 60)
    } else if s >= 60 {
        format!("{} min {:02} s", s / 60, s % 60)
    } else {
        format!("{s} s")
    }
}

/// Runs at a time for `--jobs`: at least 1, at most 64 per core; one per core by default.
pub fn resolve_jobs(jobs: Option<usize>) -> Result<usize> {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    match jobs {
        Some(0) => bail!("--jobs 0: give at least 1 (default: one per core, {cores} here)"),
        Some(n) if n > 64 * cores => bail!("--jobs {n}: at most {} on this machine ({cores} cores)", 64 * cores),
        Some(n) => Ok(n),
        None => Ok(cores),
    }
}
