//! Experiment grids. A *sweep file* (TOML) names axes (map, algorithm, stage variant,
//! objective, seed, or any configuration key), settings shared by every run, and exclusions;
//! [`SweepFile::expand`] turns it into the list of runs, each a set of `--set` values, in an
//! order that does not depend on how the file orders its axes. The binary resolves each run
//! into a validated configuration and names it ([`run_name`]); a [`Plan`] holds the named
//! runs and a fingerprint that a Slurm task checks before it trusts its index.
//!
//! A sweep's directory holds `runs/NAME/` (ordinary run directories), `logs/NAME.log`,
//! `.sweep/state/NAME.json` (done or failed, written when a run ends: [`state`]),
//! `slurm/` (job scripts and job ids: [`slurm`]) and `collect/` (comparison tables).
//! [`local`] runs the runs as child processes, N at a time.
//!
//! Runs are independent processes, so a sweep's run is exactly the run `esrl train` makes by
//! hand with the same settings, and one run's failure never stops another.

pub mod local;
pub mod slurm;
pub mod state;

pub mod file;
pub use file::{run_name, NamedRun, Plan, RunSpec, SweepError, SweepFile, ALIASES};

/// Exit status of a sweep task that stopped at its deadline with a checkpoint (EX_TEMPFAIL):
/// the Slurm job script requeues it.
pub const EXIT_DEADLINE: i32 = 75;
/// Exit status of a sweep task whose run directory another process is writing.
pub const EXIT_BUSY: i32 = 76;
/// Exit status of a sweep task whose sweep file no longer gives the plan it was started
/// with (the file was edited): the executor stops and asks to start again.
pub const EXIT_PLAN_CHANGED: i32 = 77;
