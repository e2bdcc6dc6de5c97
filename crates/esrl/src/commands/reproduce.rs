//! `esrl reproduce`: the paper's experiment grid (`esrl_report::paper::GRID`) as sweeps,
//! run through the sweep executors, every final policy checked at the paper's final
//! precision, and the report (`esrl_report::reproduce`) with Figs. 5–21 and a verdict per
//! claim.

use crate::terminal::Terminal;
use anyhow::{anyhow, bail, Result};
use clap::Args;
use esrl_run::reproduce::{report, resolve, Grid};
use esrl_run::sweep::Target;
use std::path::PathBuf;

/// Arguments of `esrl reproduce`.
#[derive(Args, Debug)]
pub struct ReproduceArgs {
    /// Seeds per variant (the paper's claims need many: the report says how many).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(2..=1000))]
    seeds: u64,
    /// Scale of every training budget (P and L; N stays): 1 is the paper's (110,000 episodes
    /// on Racetrack, 40,000 on MiniGrid), 0.1 a quick look.
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Only these maps (maze, river-deadend, barto-big, zigzag for MiniGrid), comma-separated
    /// [default: all].
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Only these algorithm families (dqn: DQN, DQNPR and their stage variants; ddqn; a2c),
    /// comma-separated [default: all].
    #[arg(long, value_delimiter = ',')]
    families: Vec<esrl_stages::Family>,
    /// Runs at a time on this machine [default: one per core].
    #[arg(long, short)]
    jobs: Option<usize>,
    /// Submit the sweeps to Slurm instead (then run `esrl reproduce --report-only` with the
    /// same flags once they are done).
    #[arg(long)]
    slurm: bool,
    /// Train the runs that failed before again (killed, out of memory, ...); by default they
    /// are named and skipped.
    #[arg(long, conflicts_with = "report_only")]
    retry_failed: bool,
    /// Slurm time limit per task.
    #[arg(long, default_value = "04:00:00", requires = "slurm")]
    time: String,
    /// Slurm partition.
    #[arg(long, requires = "slurm")]
    partition: Option<String>,
    /// Override a setting of every run (as `esrl train --set`), e.g. `--set stages.eps=0.2`
    /// for a quick look; the report states every override (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Write the report from the runs that are done, without training.
    #[arg(long)]
    report_only: bool,
    /// Output directory (sweeps, runs, report).
    #[arg(long, default_value = "reproduce")]
    out: PathBuf,
}

/// Runs an esrl command line in this process, failing with its message.
fn esrl(args: &[String]) -> Result<()> {
    let argv: Vec<String> = std::iter::once("esrl".to_string()).chain(args.iter().cloned()).collect();
    crate::try_run(argv).map_err(|f| anyhow!("esrl {}: {}", args.join(" "), f.message.trim()))
}

/// `esrl reproduce`.
pub fn run(a: ReproduceArgs) -> Result<()> {
    if !a.slurm {
        crate::commands::sweep::resolve_jobs(a.jobs)?;
    }
    let grid = Grid {
        seeds: a.seeds,
        scale: a.scale,
        only: a.only.clone(),
        families: a.families.clone(),
        set: a.set.clone(),
        out: resolve(&a.out)?,
    };
    if grid.out.is_file() {
        bail!("--out {}: is a file; give a directory", grid.out.display());
    }
    let sweeps = grid.sweeps()?;
    if a.report_only && !sweeps.iter().any(|s| s.file.exists()) {
        bail!("no finished run under {} yet; run esrl reproduce without --report-only first", grid.out.display());
    }
    if !a.report_only {
        grid.write_sweeps(&sweeps)?;
    }
    let n_runs: usize = sweeps.iter().map(|s| s.maps.len() * s.variants.len()).sum::<usize>() * a.seeds as usize;
    eprintln!("reproduce: {n_runs} runs in {} sweeps under {}", sweeps.len(), grid.out.join("sweeps").display());
    if !a.report_only {
        for s in &sweeps {
            if a.slurm {
                let file = s.file.display().to_string();
                let mut args =
                    vec!["sweep".to_string(), "submit".into(), file, "--slurm".into(), "--time".into(), a.time.clone()];
                if let Some(p) = &a.partition {
                    args.extend(["--partition".into(), p.clone()]);
                }
                if a.retry_failed {
                    args.push("--retry-failed".into());
                }
                esrl(&args)?;
            } else {
                let target = Target { file: s.file.clone(), out: None };
                esrl_run::sweep::execute(&target, a.jobs, a.retry_failed, &Terminal::new(false, "episodes"))?;
            }
        }
        if a.slurm {
            eprintln!("submitted; when the sweeps are done (esrl sweep status FILE), write the report with the same flags and --report-only");
            return Ok(());
        }
    }
    let done = report(&grid, &sweeps, crate::command_line(), &Terminal::new(true, "regions"))?;
    if let Some(table) = done.markdown.split("## Verdicts").nth(1).and_then(|t| t.split("\n## ").next()) {
        println!("## Verdicts{table}");
    }
    if done.missing > 0 {
        eprintln!("note: {} sweeps have no runs yet", done.missing);
    }
    if done.not_done > 0 {
        eprintln!(
            "note: {} runs are not done (running, stopped or failed: esrl sweep status FILE) and are not in the report",
            done.not_done
        );
    }
    for s in &done.skipped {
        eprintln!("warning: left out of the report: {s}");
    }
    eprintln!("wrote {} ({} runs)", done.dir.join("report.md").display(), done.runs);
    Ok(())
}
