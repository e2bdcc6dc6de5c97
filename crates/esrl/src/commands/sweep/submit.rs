//! `esrl sweep submit`: the sweep as a Slurm job array.

use super::*;

pub(super) fn submit_cmd(a: SubmitArgs) -> Result<()> {
    let _ = a.slurm; // Slurm is the one scheduler; the flag states it.
    let time = slurm::parse_time(&a.time).map_err(|e| anyhow!(e))?;
    let stop_before = a.stop_before.unwrap_or_else(|| slurm::default_stop_before(time));
    if stop_before >= time {
        bail!("--stop-before {stop_before}: must be shorter than --time {} ({time} s)", a.time);
    }
    if stop_before == 0 {
        bail!("--stop-before 0 leaves a task no time to save its checkpoint before the limit; give at least 1 (default: a tenth of --time)");
    }
    if a.cpus_per_task == 0 {
        bail!("--cpus-per-task 0: give at least 1");
    }
    if a.max_parallel == Some(0) {
        bail!("--max-parallel 0: give at least 1 (or leave it out for no limit)");
    }
    if let Some(p) = &a.partition {
        if p.is_empty() || !p.bytes().all(|b| b.is_ascii_alphanumeric() || b"-_,.".contains(&b)) {
            bail!("--partition {p:?}: a partition name has letters, digits, '-', '_' and '.' only");
        }
    }
    let p = a.target.plan()?;
    p.refuse_stale()?;
    let workdir = std::env::current_dir().context("cannot read the working directory")?;
    // #SBATCH lines take no shell quoting, and Slurm expands % in file names.
    for (what, path) in [
        ("the working directory", workdir.clone()),
        ("the sweep directory", p.dir.root().to_path_buf()),
        ("the sweep file", a.target.file.clone()),
    ] {
        let text = path.display().to_string();
        if text.chars().any(|c| c.is_whitespace() || c.is_control() || "'\"\\%$`".contains(c)) {
            bail!("{what} {text:?} has a space, quote, %, $ or control character, which a Slurm job script cannot carry; submit from (and to) a path without them");
        }
    }
    p.dir.create()?;
    let active = slurm::queue_states(p.dir.root(), &p.plan.fingerprint);
    let mut pending = Vec::new();
    let mut skipped = (0, 0, 0);
    for (i, r) in p.plan.runs.iter().enumerate() {
        match p.dir.status(&r.name) {
            RunStatus::Done(_) => skipped.0 += 1,
            RunStatus::Failed(_) if !a.retry_failed => skipped.1 += 1,
            RunStatus::Running { .. } => skipped.2 += 1,
            _ if active.get(&i).is_some_and(|s| s.is_active() || s.is_held()) => skipped.2 += 1,
            _ => pending.push(i),
        }
    }
    eprintln!(
        "sweep {}: {} runs; {} done, {} failed before (--retry-failed submits them), {} running or queued; submitting {}",
        p.file.name,
        p.plan.runs.len(),
        skipped.0,
        skipped.1,
        skipped.2,
        pending.len()
    );
    if pending.is_empty() {
        return Ok(());
    }
    let abs = |path: &Path| -> Result<PathBuf> {
        std::fs::canonicalize(path).with_context(|| format!("cannot resolve {}", path.display()))
    };
    let esrl = crate::self_command_words()?;
    let slurm_dir = p.dir.root().join("slurm");
    std::fs::create_dir_all(&slurm_dir).with_context(|| format!("cannot create {}", slurm_dir.display()))?;
    let chunk = slurm::MAX_ARRAY_INDEX + 1;
    let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for &i in &pending {
        groups.entry(i / chunk * chunk).or_default().push(i);
    }
    // With a limit on parallel tasks, the arrays run one after another so the limit holds
    // for the whole sweep.
    let mut previous: Option<String> = None;
    for (offset, indices) in groups {
        let script = JobScript {
            name: format!("esrl-{}", p.file.name),
            esrl: esrl.clone(),
            sweep_file: abs(&a.target.file)?,
            out: abs(p.dir.root())?,
            workdir: workdir.clone(),
            fingerprint: p.plan.fingerprint.clone(),
            n_runs: p.plan.runs.len(),
            indices: indices.iter().map(|i| i - offset).collect(),
            offset,
            partition: a.partition.clone(),
            time,
            cpus_per_task: a.cpus_per_task,
            max_parallel: a.max_parallel,
            after: if a.max_parallel.is_some() { previous.clone() } else { None },
            stop_before,
            version: env!("CARGO_PKG_VERSION").into(),
        };
        let n = std::fs::read_dir(&slurm_dir).map(|d| d.count()).unwrap_or(0);
        let path = slurm_dir.join(format!("job-{n:03}-{offset}.sbatch"));
        esrl_report::write_atomic(&path, script.text().as_bytes())?;
        if a.dry_run {
            println!("# {}\n{}", path.display(), script.text());
            continue;
        }
        let out = Command::new("sbatch").arg("--parsable").arg(&path).output().map_err(|e| {
            anyhow!(
                "cannot run sbatch ({e}): is this a Slurm login node? the job script is {}; submit it with: sbatch {}",
                path.display(),
                path.display()
            )
        })?;
        if !out.status.success() {
            bail!("sbatch refused {}: {}", path.display(), String::from_utf8_lossy(&out.stderr).trim());
        }
        let job = String::from_utf8_lossy(&out.stdout).trim().split(';').next().unwrap_or("").to_string();
        if job.is_empty() || !job.bytes().all(|b| b.is_ascii_digit()) {
            bail!("sbatch printed {:?}, not a job id", String::from_utf8_lossy(&out.stdout));
        }
        previous = Some(job.clone());
        slurm::record_job(
            p.dir.root(),
            &slurm::SubmittedJob { job: job.clone(), offset, plan: p.plan.fingerprint.clone() },
        )?;
        eprintln!(
            "submitted job {job}: {} tasks (array {}), script {}",
            indices.len(),
            slurm::array_spec(&script.indices),
            path.display()
        );
    }
    if !a.dry_run {
        eprintln!("follow it with: esrl sweep status {}", a.target.file.display());
    }
    Ok(())
}
