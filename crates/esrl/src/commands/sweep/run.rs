//! `esrl sweep run` (the local executor: child processes N at a time, their outcomes
//! recorded) and `esrl sweep run-one` (one run of a sweep, what every task executes), both
//! in `esrl_run::sweep`, rendered on the terminal.

use super::*;
use crate::interrupt;
use crate::terminal::Terminal;

pub(super) fn run_one_cmd(a: RunOneArgs) -> Result<()> {
    interrupt::install();
    // No bar; the notes go to the run's log.
    let observer = Terminal::new(true, "episodes");
    let (expect, target) = (a.expect.as_deref(), a.target.target());
    esrl_run::sweep::run_one(&target, a.index, expect, a.threads, a.deadline_seconds, a.progress, &observer)
}

pub(super) fn run_cmd(a: RunArgs) -> Result<()> {
    esrl_run::sweep::execute(&a.target.target(), a.jobs, a.retry_failed, &Terminal::new(a.quiet, "episodes"))
}
