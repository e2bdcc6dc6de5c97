//! `esrl sweep status` (each run's state, and Slurm's) and `esrl sweep collect` (the
//! finished runs compared).

use super::*;
use esrl_run::sweep::RowState;

pub(super) fn status_cmd(a: StatusArgs) -> Result<()> {
    let p = a.target.plan()?;
    let started = std::time::Instant::now();
    loop {
        let (rows, active, executor) = esrl_run::sweep::status(&p);
        let timed_out = a.timeout.is_some_and(|t| started.elapsed().as_secs_f64() >= t as f64);
        if a.wait && active && !timed_out {
            std::thread::sleep(std::time::Duration::from_millis(500));
            continue;
        }
        let mut counts: BTreeMap<RowState, usize> = BTreeMap::new();
        let width = p.plan.runs.iter().map(|r| r.name.len()).max().unwrap_or(4);
        for row in &rows {
            *counts.entry(row.state).or_default() += 1;
            if a.all || row.state != RowState::Done {
                let (i, name, word) = (row.index, &p.plan.runs[row.index].name, row.state.as_str());
                println!("{i:>5}  {name:<width$}  {word:<8}  {}", row.detail);
            }
        }
        let summary: Vec<String> =
            RowState::ALL.iter().map(|w| format!("{} {}", counts.get(w).copied().unwrap_or(0), w.as_str())).collect();
        println!("sweep {}: {} runs: {}", p.file.name, p.plan.runs.len(), summary.join(", "));
        if let Some(pid) = &executor {
            println!("esrl sweep run (process {pid}) is running this sweep");
        }
        if a.wait {
            if timed_out && active {
                return Err(Exit {
                    code: 2,
                    message: format!("--timeout {}: runs are still running or queued", a.timeout.unwrap_or(0)),
                }
                .into());
            }
            if counts.get(&RowState::Done).copied().unwrap_or(0) != p.plan.runs.len() {
                return Err(Exit { code: 1, message: String::new() }.into());
            }
        }
        return Ok(());
    }
}

pub(super) fn collect_cmd(a: CollectArgs) -> Result<()> {
    let p = a.target.plan()?;
    p.refuse_stale()?;
    // One table per map and per value of the axes beyond variant and seed.
    let mut groups: BTreeMap<String, (String, Vec<PathBuf>)> = BTreeMap::new();
    let mut missing = Vec::new();
    for (r, cfg) in p.plan.runs.iter().zip(&p.configs) {
        if !matches!(p.dir.status(&r.name), RunStatus::Done(_)) {
            missing.push(r.name.clone());
            continue;
        }
        let stem = Path::new(&cfg.train.map).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let group = esrl_sweep::file::group_name(&stem, &r.spec.extras());
        // Two maps whose file names look alike must not share a table.
        let key = format!("{} {:?}", cfg.train.map, r.spec.extras());
        let entry = groups.entry(group.clone()).or_insert_with(|| (key.clone(), Vec::new()));
        if entry.0 != key {
            bail!(
                "two groups of runs would share the table {group} (maps {} and {}); give the map files distinct names",
                entry.0,
                key
            );
        }
        entry.1.push(p.dir.run_dir(&r.name));
    }
    if groups.is_empty() {
        bail!("no run of {} is done yet (esrl sweep status {} shows them)", p.file.name, a.target.file.display());
    }
    let collect = p.dir.root().join("collect");
    let mut index = format!("# Sweep {}: comparison tables\n\n", p.file.name);
    for (group, (_, runs)) in &groups {
        let out = collect.join(group);
        eprintln!("== {group}: {} runs", runs.len());
        println!("## {group}\n");
        crate::commands::compare::run(CompareArgs::for_collect(runs.clone(), a.method.clone(), out.clone(), a.quiet))
            .with_context(|| format!("comparing the runs of {group}"))?;
        println!();
        index.push_str(&format!("* [{group}]({group}/table.md): {} runs\n", runs.len()));
    }
    if !missing.is_empty() {
        index.push_str(&format!("\nNot done when collected ({}): {}\n", missing.len(), missing.join(", ")));
        eprintln!("note: {} of {} runs are not done and are not in the tables", missing.len(), p.plan.runs.len());
    }
    esrl_report::write_atomic(&collect.join("index.md"), index.as_bytes())?;
    eprintln!("wrote {} tables under {}", groups.len(), collect.display());
    Ok(())
}
