//! `esrl compare`: check the final policies of several runs with one method and tabulate
//! the paper's measures per variant (mean ± 95% interval over seeds, and the best seed), by
//! [`esrl_run::compare`].

use crate::args::MethodArgs;
use crate::terminal::Terminal;
use anyhow::Result;
use clap::Args;
use esrl_run::compare::{compare, Comparison};
use std::path::PathBuf;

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

impl CompareArgs {
    /// The comparison of a sweep's group of runs, into `out`.
    pub fn for_collect(runs: Vec<PathBuf>, method: MethodArgs, out: PathBuf, quiet: bool) -> CompareArgs {
        CompareArgs { runs, method, out, no_cache: false, quiet }
    }
}

/// `esrl compare`.
pub fn run(a: CompareArgs) -> Result<()> {
    let c = Comparison { runs: a.runs, method: a.method.settings(), no_cache: a.no_cache, out: a.out };
    let md = compare(&c, &Terminal::new(a.quiet, "regions"))?;
    print!("{md}");
    eprintln!("wrote {}/table.md, table.csv and bar charts", c.out.display());
    Ok(())
}
