//! `esrl sweep submit`: the sweep as a Slurm job array (`esrl_run::sweep::submit`).

use super::*;

pub(super) fn submit_cmd(a: SubmitArgs) -> Result<()> {
    let _ = a.slurm; // Slurm is the one scheduler; the flag states it.
    let settings = esrl_run::sweep::SubmitSettings {
        partition: a.partition.clone(),
        time: a.time.clone(),
        cpus_per_task: a.cpus_per_task,
        max_parallel: a.max_parallel,
        stop_before: a.stop_before,
        dry_run: a.dry_run,
        retry_failed: a.retry_failed,
    };
    let observer = crate::terminal::Terminal::new(true, "runs");
    esrl_run::sweep::submit(&a.target.target(), &settings, &mut std::io::stdout().lock(), &observer)
}
