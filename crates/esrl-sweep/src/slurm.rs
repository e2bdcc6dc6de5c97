//! Slurm job arrays: the job script a sweep submits, Slurm's time format, array index
//! lists, and what `squeue` says about the tasks.
//!
//! Each array task runs one run (`esrl sweep run-one FILE --index I`), checked against the
//! plan's fingerprint so that an edited sweep file never makes a task train the wrong run.
//! A task stops with a checkpoint `stop_before` seconds ahead of its time limit, exits with
//! [`crate::EXIT_DEADLINE`], and the script requeues it: the next attempt resumes the run.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Largest array index used (Slurm's default `MaxArraySize` is 1001: indices 0..=1000);
/// larger sweeps are submitted as several arrays with an offset.
pub const MAX_ARRAY_INDEX: usize = 1000;

/// Parses a Slurm time limit into seconds: `MM`, `MM:SS`, `HH:MM:SS`, `D-HH`, `D-HH:MM`,
/// `D-HH:MM:SS`.
pub fn parse_time(s: &str) -> Result<u64, String> {
    let bad = || format!("--time {s}: expected HH:MM:SS (or MM, MM:SS, D-HH, D-HH:MM, D-HH:MM:SS), e.g. 04:00:00");
    let num = |p: &str| -> Result<u64, String> {
        if p.is_empty() || p.len() > 6 || !p.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad());
        }
        p.parse().map_err(|_| bad())
    };
    let (days, rest) = match s.split_once('-') {
        Some((d, r)) => (Some(num(d)?), r),
        None => (None, s),
    };
    let parts: Vec<u64> = rest.split(':').map(num).collect::<Result<_, _>>()?;
    let secs = match (days, parts.as_slice()) {
        (None, [m]) => m * 60,
        (None, [m, s]) => m * 60 + s,
        (None, [h, m, s]) => h * 3600 + m * 60 + s,
        (Some(d), [h]) => d * 86400 + h * 3600,
        (Some(d), [h, m]) => d * 86400 + h * 3600 + m * 60,
        (Some(d), [h, m, s]) => d * 86400 + h * 3600 + m * 60 + s,
        _ => return Err(bad()),
    };
    if secs == 0 {
        return Err(format!("--time {s}: a task needs more than no time"));
    }
    Ok(secs)
}

/// Formats seconds as Slurm's `D-HH:MM:SS` (or `HH:MM:SS` under a day).
pub fn format_time(secs: u64) -> String {
    let (d, h, m, s) = (secs / 86400, secs / 3600 % 24, secs / 60 % 60, secs % 60);
    if d > 0 {
        format!("{d}-{h:02}:{m:02}:{s:02}")
    } else {
        format!("{h:02}:{m:02}:{s:02}")
    }
}

/// An index list in `--array` syntax: sorted, runs of consecutive indices as ranges
/// (`0-3,5,7-9`).
pub fn array_spec(indices: &[usize]) -> String {
    let mut v = indices.to_vec();
    v.sort_unstable();
    v.dedup();
    let mut out = String::new();
    let mut i = 0;
    while i < v.len() {
        let mut j = i;
        while j + 1 < v.len() && v[j + 1] == v[j] + 1 {
            j += 1;
        }
        if !out.is_empty() {
            out.push(',');
        }
        if j == i {
            let _ = write!(out, "{}", v[i]);
        } else {
            let _ = write!(out, "{}-{}", v[i], v[j]);
        }
        i = j + 1;
    }
    out
}

/// The default margin before a task's time limit: a tenth of it, at least 60 s, at most
/// 15 minutes (what the final check and the last checkpoint need, with room to spare).
pub fn default_stop_before(limit: u64) -> u64 {
    (limit / 10).clamp(60, 900)
}

/// One job array of a sweep.
#[derive(Debug, Clone)]
pub struct JobScript {
    /// Job name.
    pub name: String,
    /// The command that runs esrl (absolute): the binary, or an interpreter and its
    /// arguments (`python -m esrl`).
    pub esrl: Vec<String>,
    /// The sweep file (absolute).
    pub sweep_file: PathBuf,
    /// The sweep directory (absolute).
    pub out: PathBuf,
    /// The working directory of the tasks (where relative map paths resolve).
    pub workdir: PathBuf,
    /// The plan's fingerprint.
    pub fingerprint: String,
    /// Runs in the plan.
    pub n_runs: usize,
    /// Array indices (each plus `offset` is a run index), at most [`MAX_ARRAY_INDEX`].
    pub indices: Vec<usize>,
    /// Added to the array index to give the run index.
    pub offset: usize,
    /// Partition, if not the cluster's default.
    pub partition: Option<String>,
    /// Time limit per task, seconds.
    pub time: u64,
    /// Cores per task.
    pub cpus_per_task: usize,
    /// At most this many tasks at once (`%K`).
    pub max_parallel: Option<usize>,
    /// Start only after this job has ended (`--dependency=afterany:JOB`): the arrays of a
    /// sweep with more than 1,001 runs and a `max_parallel` run one after another, so the
    /// limit holds for the sweep.
    pub after: Option<String>,
    /// Seconds before the time limit at which a task checkpoints and requeues.
    pub stop_before: u64,
    /// The esrl version writing it.
    pub version: String,
}

/// Quotes a string for the shell (single quotes).
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

impl JobScript {
    /// The script text.
    pub fn text(&self) -> String {
        let p = |p: &PathBuf| quote(&p.display().to_string());
        let mut s = String::from("#!/bin/bash\n");
        let _ = writeln!(s, "#SBATCH --job-name={}", self.name);
        let limit = self.max_parallel.map(|k| format!("%{k}")).unwrap_or_default();
        let _ = writeln!(s, "#SBATCH --array={}{limit}", array_spec(&self.indices));
        let _ = writeln!(s, "#SBATCH --cpus-per-task={}", self.cpus_per_task);
        let _ = writeln!(s, "#SBATCH --ntasks=1");
        let _ = writeln!(s, "#SBATCH --time={}", format_time(self.time));
        if let Some(part) = &self.partition {
            let _ = writeln!(s, "#SBATCH --partition={part}");
        }
        if let Some(job) = &self.after {
            let _ = writeln!(s, "#SBATCH --dependency=afterany:{job}");
        }
        let _ = writeln!(s, "#SBATCH --chdir={}", self.workdir.display());
        let _ = writeln!(s, "#SBATCH --output={}/logs/slurm-%A_%a.out", self.out.display());
        let _ = writeln!(s, "#SBATCH --open-mode=append");
        let _ = writeln!(s, "#SBATCH --requeue");
        let _ = writeln!(
            s,
            "#\n# Written by esrl sweep submit (esrl {}) for {} ({} runs, plan {}).\n# Each array task trains one run (run index = array index + {}). A task checkpoints {} s\n# before its time limit, requeues itself and resumes where it stopped.\nset -u\nindex=$((SLURM_ARRAY_TASK_ID + {}))",
            self.version,
            self.sweep_file.display(),
            self.n_runs,
            self.fingerprint,
            self.offset,
            self.stop_before,
            self.offset,
        );
        let _ = writeln!(
            s,
            "{} sweep run-one {} --out {} --index \"$index\" --expect {} \\\n    --threads \"${{SLURM_CPUS_PER_TASK:-{}}}\" --deadline-seconds {}",
            self.esrl.iter().map(|w| quote(w)).collect::<Vec<_>>().join(" "),
            p(&self.sweep_file),
            p(&self.out),
            self.fingerprint,
            self.cpus_per_task,
            self.time.saturating_sub(self.stop_before),
        );
        let _ = writeln!(
            s,
            "rc=$?\nif [ \"$rc\" -eq {} ]; then\n    task=\"${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}}\"\n    echo \"esrl: run $index stopped before the time limit; requeueing $task\" >&2\n    if scontrol requeue \"$task\"; then exit 0; fi\n    echo \"esrl: the cluster refused to requeue $task; the run is saved: submit the sweep again to continue it\" >&2\nfi\nexit \"$rc\"",
            crate::EXIT_DEADLINE
        );
        s
    }
}

/// A task's state as Slurm names it (`squeue`'s `%T`, `sacct`'s `State`), sorted by what it
/// means for the run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TaskState {
    /// It will run, or is running, without anyone acting (PENDING, RUNNING, REQUEUED, ...).
    Active(String),
    /// It waits for someone (SUSPENDED, REQUEUE_HOLD, STOPPED).
    Held(String),
    /// It ended well.
    Completed,
    /// It ended otherwise (FAILED, TIMEOUT, CANCELLED, OUT_OF_MEMORY, NODE_FAIL, ...).
    Ended(String),
}

impl TaskState {
    /// The state of a Slurm state name.
    pub fn from_slurm(name: &str) -> TaskState {
        match name {
            "PENDING" | "RUNNING" | "REQUEUED" | "REQUEUE_FED" | "CONFIGURING" | "COMPLETING" | "RESIZING" => {
                TaskState::Active(name.to_string())
            }
            "SUSPENDED" | "REQUEUE_HOLD" | "STOPPED" => TaskState::Held(name.to_string()),
            "COMPLETED" => TaskState::Completed,
            other => TaskState::Ended(other.to_string()),
        }
    }

    /// Slurm's name of it.
    pub fn name(&self) -> &str {
        match self {
            TaskState::Active(s) | TaskState::Held(s) | TaskState::Ended(s) => s,
            TaskState::Completed => "COMPLETED",
        }
    }

    /// Whether it will run, or runs, without anyone acting.
    pub fn is_active(&self) -> bool {
        matches!(self, TaskState::Active(_))
    }

    /// Whether it waits for someone.
    pub fn is_held(&self) -> bool {
        matches!(self, TaskState::Held(_))
    }

    /// Whether it ended well.
    pub fn is_completed(&self) -> bool {
        matches!(self, TaskState::Completed)
    }
}

impl std::fmt::Display for TaskState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A job array submitted for a sweep, as `SWEEP/slurm/jobs.txt` lists it (one line `JOBID
/// OFFSET PLAN` per submission, in submission order).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SubmittedJob {
    /// Slurm's job id.
    pub job: String,
    /// Run index of its array index 0.
    pub offset: usize,
    /// The fingerprint of the plan it was submitted for.
    pub plan: String,
}

fn jobs_file(sweep_root: &Path) -> std::path::PathBuf {
    sweep_root.join("slurm").join("jobs.txt")
}

/// The jobs submitted for the sweep in `sweep_root`, in submission order.
pub fn read_jobs(sweep_root: &Path) -> Vec<SubmittedJob> {
    let Ok(text) = esrl_io::files::read_text_limited(&jobs_file(sweep_root), 1 << 24, "job list") else {
        return Vec::new();
    };
    text.lines()
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            Some(SubmittedJob {
                job: it.next()?.to_string(),
                offset: it.next()?.parse().ok()?,
                plan: it.next()?.to_string(),
            })
        })
        .collect()
}

/// Appends a submission to the sweep's job list.
pub fn record_job(sweep_root: &Path, job: &SubmittedJob) -> std::io::Result<()> {
    let path = jobs_file(sweep_root);
    let mut text = std::fs::read_to_string(&path).unwrap_or_default();
    text.push_str(&format!("{} {} {}\n", job.job, job.offset, job.plan));
    esrl_io::write_atomic(&path, text.as_bytes())
}

/// What Slurm says of each run of the plan with `fingerprint` (`squeue`, and `sacct` for
/// tasks that have left the queue): run index → state, the latest submission's winning.
/// Empty where nothing was submitted or Slurm cannot be asked.
pub fn queue_states(sweep_root: &Path, fingerprint: &str) -> BTreeMap<usize, TaskState> {
    let jobs: Vec<SubmittedJob> = read_jobs(sweep_root).into_iter().filter(|j| j.plan == fingerprint).collect();
    let mut states = BTreeMap::new();
    if jobs.is_empty() {
        return states;
    }
    let ids = jobs.iter().map(|j| j.job.as_str()).collect::<Vec<_>>().join(",");
    let run = |cmd: &str, args: &[&str]| {
        std::process::Command::new(cmd)
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
    };
    let mut listed = run("squeue", &["-h", "-r", "-t", "all", "-o", "%F %K %T", "-j", &ids])
        .map(|t| parse_squeue(&t))
        .unwrap_or_default();
    // Finished jobs leave squeue after MinJobAge; sacct (with accounting) still knows them.
    if let Some(text) = run("sacct", &["-n", "-P", "-X", "-o", "JobID,State", "-j", &ids]) {
        for line in text.lines() {
            let Some((id, state)) = line.split_once('|') else { continue };
            let Some((job, task)) = id.split_once('_') else { continue };
            let Ok(index) = task.parse::<usize>() else { continue };
            if !listed.iter().any(|q| q.job == job && q.index == index) {
                // sacct writes "CANCELLED by 1000": the state is its first word.
                let state = TaskState::from_slurm(state.split_whitespace().next().unwrap_or(""));
                listed.push(QueuedTask { job: job.to_string(), index, state });
            }
        }
    }
    // Later jobs override earlier ones.
    for j in &jobs {
        for q in listed.iter().filter(|q| q.job == j.job) {
            states.insert(j.offset + q.index, q.state.clone());
        }
    }
    states
}

/// A task as `squeue` lists it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct QueuedTask {
    /// The array job's id.
    pub job: String,
    /// The array index.
    pub index: usize,
    /// Its state (Slurm's PENDING, RUNNING, COMPLETED, FAILED, TIMEOUT, ..., by meaning).
    pub state: TaskState,
}

/// Parses `squeue -h -r -o '%F %K %T'` output (array job id, array index, state) (one line per array task; lines that are not
/// array tasks are skipped).
pub fn parse_squeue(text: &str) -> Vec<QueuedTask> {
    text.lines()
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            let job = it.next()?.to_string();
            let index = it.next()?.parse().ok()?;
            let state = TaskState::from_slurm(it.next()?);
            Some(QueuedTask { job, index, state })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_states_are_sorted_by_what_they_mean_for_the_run() {
        for (name, active, held, completed) in [
            ("PENDING", true, false, false),
            ("RUNNING", true, false, false),
            ("REQUEUED", true, false, false),
            ("SUSPENDED", false, true, false),
            ("REQUEUE_HOLD", false, true, false),
            ("COMPLETED", false, false, true),
            ("FAILED", false, false, false),
            ("TIMEOUT", false, false, false),
            ("OUT_OF_MEMORY", false, false, false),
        ] {
            let s = TaskState::from_slurm(name);
            assert_eq!((s.is_active(), s.is_held(), s.is_completed()), (active, held, completed), "{name}");
            assert_eq!(s.to_string(), name);
        }
    }

    #[test]
    fn submitted_jobs_read_back_in_order() {
        let root = std::env::temp_dir().join(format!("esrl-slurm-jobs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(root.join("slurm")).unwrap();
        assert!(read_jobs(&root).is_empty());
        let a = SubmittedJob { job: "17".into(), offset: 0, plan: "00ff".into() };
        let b = SubmittedJob { job: "18".into(), offset: 1000, plan: "00ff".into() };
        record_job(&root, &a).unwrap();
        record_job(&root, &b).unwrap();
        std::fs::write(
            root.join("slurm/jobs.txt"),
            std::fs::read_to_string(root.join("slurm/jobs.txt")).unwrap() + "garbage\n",
        )
        .unwrap();
        assert_eq!(read_jobs(&root), vec![a, b]);
        // No Slurm here, or no job of this plan: no states, and no error.
        assert!(queue_states(&root, "other").is_empty());
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn slurm_time_formats() {
        assert_eq!(parse_time("30"), Ok(1800));
        assert_eq!(parse_time("30:15"), Ok(1815));
        assert_eq!(parse_time("04:00:00"), Ok(14400));
        assert_eq!(parse_time("1-02"), Ok(93600));
        assert_eq!(parse_time("1-02:03"), Ok(93780));
        assert_eq!(parse_time("1-02:03:04"), Ok(93784));
        for bad in ["", "1:2:3:4", "a", "-1", "1-", "00:00:00", "1:-2", "9999999:00"] {
            assert!(parse_time(bad).is_err(), "{bad}");
        }
        assert_eq!(format_time(93784), "1-02:03:04");
        assert_eq!(format_time(parse_time("04:00:00").unwrap()), "04:00:00");
    }

    #[test]
    fn array_specs_compress_runs() {
        assert_eq!(array_spec(&[0, 1, 2, 3]), "0-3");
        assert_eq!(array_spec(&[7, 5, 0, 1, 8, 9]), "0-1,5,7-9");
        assert_eq!(array_spec(&[4]), "4");
    }

    #[test]
    fn squeue_lines() {
        let q = parse_squeue("12_[3-4] N/A PENDING\n12 3 RUNNING\n12 0 COMPLETED\n");
        assert_eq!(q.len(), 2);
        assert_eq!(q[0], QueuedTask { job: "12".into(), index: 3, state: TaskState::Active("RUNNING".into()) });
        assert!(q[1].state.is_completed() && q[1].state.name() == "COMPLETED");
    }

    #[test]
    fn the_script_runs_the_planned_index_and_requeues_at_the_deadline() {
        let j = JobScript {
            name: "esrl-s".into(),
            esrl: vec!["/opt/esrl's/esrl".into()],
            sweep_file: "/w/s.toml".into(),
            out: "/w/sweeps/s".into(),
            workdir: "/w".into(),
            fingerprint: "00ff".into(),
            n_runs: 1200,
            indices: vec![0, 1, 2, 5],
            offset: 1000,
            partition: Some("short".into()),
            time: 3600,
            cpus_per_task: 2,
            max_parallel: Some(4),
            after: Some("41".into()),
            stop_before: 300,
            version: "0.1.0".into(),
        };
        let t = j.text();
        assert!(t.contains("#SBATCH --array=0-2,5%4\n"), "{t}");
        assert!(t.contains("#SBATCH --time=01:00:00\n"));
        assert!(t.contains("#SBATCH --partition=short\n"));
        assert!(t.contains("index=$((SLURM_ARRAY_TASK_ID + 1000))"));
        assert!(t.contains("'/opt/esrl'\\''s/esrl' sweep run-one '/w/s.toml'"), "{t}");
        assert!(t.contains("--expect 00ff"));
        assert!(t.contains("--deadline-seconds 3300"));
        assert!(t.contains("if [ \"$rc\" -eq 75 ]"));
        assert!(t.contains("#SBATCH --dependency=afterany:41\n"));
        assert!(t.contains("if scontrol requeue \"$task\"; then exit 0; fi"), "{t}");
    }
}
