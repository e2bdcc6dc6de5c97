//! `esrl reproduce`: the paper's experiment grid (`esrl_report::paper::GRID`) as sweeps,
//! run through the sweep executors, every final policy checked at the paper's final
//! precision, and the report (`esrl_report::reproduce`) with Figs. 5–21 and a verdict per
//! claim.

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use esrl_report::paper::{variant_settings, Block, GRID};
use esrl_report::reproduce::{write_report, MapInfo, ReportHeader};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Component, Path, PathBuf};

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
    families: Vec<String>,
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

/// One block of the grid as a sweep file.
struct BlockSweep {
    block: Block,
    file: PathBuf,
    /// The sweep file's text.
    text: String,
    maps: Vec<&'static str>,
    variants: Vec<&'static str>,
}

fn family_of(variant: &str) -> &'static str {
    match variant_settings(variant).map(|s| s.0) {
        Some("dqn" | "dqnpr") => "dqn",
        Some("ddqn") => "ddqn",
        _ => "a2c",
    }
}

/// `path` made absolute, `.` and `..` taken lexically, and its existing part's symbolic
/// links resolved, so every spelling of one directory gives the same sweep files.
fn resolve(path: &Path) -> Result<PathBuf> {
    let abs = std::path::absolute(path).with_context(|| format!("cannot resolve {}", path.display()))?;
    let mut lexical = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                lexical.pop();
            }
            other => lexical.push(other),
        }
    }
    let mut existing = lexical;
    let mut rest = Vec::new();
    while !existing.exists() {
        let Some(name) = existing.file_name().map(|n| n.to_os_string()) else { break };
        rest.push(name);
        existing.pop();
    }
    let mut out = existing.canonicalize().unwrap_or(existing);
    for name in rest.iter().rev() {
        out.push(name);
    }
    Ok(out)
}

/// A sweep file's settings without its `out` (where the directory is now, not what its
/// runs were trained with).
fn settings_of(text: &str) -> Option<toml::Table> {
    let mut t = text.parse::<toml::Table>().ok()?;
    t.remove("out");
    Some(t)
}

impl ReproduceArgs {
    /// The blocks of the grid these flags select, written as sweep files.
    fn sweeps(&self) -> Result<Vec<BlockSweep>> {
        if !(self.scale > 0.0 && self.scale <= 1.0) {
            bail!("--scale {}: give a fraction in (0, 1] of the paper's budgets", self.scale);
        }
        let known_maps: Vec<&str> = GRID.iter().flat_map(|b| b.maps.iter().copied()).collect();
        for m in &self.only {
            if !known_maps.contains(&m.as_str()) {
                bail!("--only {m}: the paper's maps are maze, river-deadend, barto-big and zigzag (MiniGrid)");
            }
        }
        for f in &self.families {
            if !["dqn", "ddqn", "a2c"].contains(&f.as_str()) {
                bail!("--families {f}: give dqn, ddqn or a2c");
            }
        }
        // --set in a fixed order, each key once, so the sweep files do not depend on the
        // order of the flags.
        let mut sets: BTreeMap<String, String> = BTreeMap::new();
        for kv in &self.set {
            let (k, v) = crate::runconfig::split_set(kv)?;
            if sets.insert(k.to_string(), v.to_string()).is_some() {
                bail!("--set {k}: given twice; give each setting once");
            }
        }
        let dir = self.out.join("sweeps");
        let mut out = Vec::new();
        for (k, block) in GRID.iter().enumerate() {
            let maps: Vec<&str> = block
                .maps
                .iter()
                .copied()
                .filter(|m| self.only.is_empty() || self.only.iter().any(|o| o == m))
                .collect();
            let variants: Vec<&str> = block
                .variants
                .iter()
                .copied()
                .filter(|v| self.families.is_empty() || self.families.iter().any(|f| f == family_of(v)))
                .collect();
            if maps.is_empty() || variants.is_empty() {
                continue;
            }
            let (p, l) =
                ((10_000.0 * self.scale).round().max(1.0) as u64, (10_000.0 * self.scale).round().max(1.0) as u64);
            let mut algos: Vec<&str> = Vec::new();
            let mut stages: Vec<&str> = Vec::new();
            for v in &variants {
                let (a, s, _) = variant_settings(v).ok_or_else(|| anyhow!("unknown variant {v}"))?;
                if !algos.contains(&a) {
                    algos.push(a);
                }
                if !stages.contains(&s) {
                    stages.push(s);
                }
            }
            let list = |v: &[&str]| v.iter().map(|s| format!("{s:?}")).collect::<Vec<_>>().join(", ");
            let name = format!("{}-{}", block.env, k);
            let mut text = format!(
                "# The paper's grid, block {k}: {} on {}. Written by esrl reproduce.\nname = {name:?}\nout = {:?}\n\n[fixed]\nenv = {:?}\n\"stages.pretrain\" = {p}\n\"stages.interval\" = {l}\n\n[axes]\nmap = [{}]\nalgo = [{}]\nstages = [{}]\nobjective = [\"goal\", \"return\"]\nseed = {{ from = 1, to = {} }}\n",
                variants.join(", "),
                maps.join(", "),
                self.out.join("sweeps").join(&name).display().to_string(),
                block.env,
                list(&maps),
                list(&algos),
                list(&stages),
                self.seeds
            );
            for (k, v) in &sets {
                let (k, v) = (k.as_str(), v.as_str());
                if [
                    "env",
                    "map",
                    "algo",
                    "seed",
                    "stages.kind",
                    "stages.objective",
                    "stages.pretrain",
                    "stages.interval",
                ]
                .contains(&k)
                {
                    bail!("--set {k}: the grid sets it (use --only, --families, --seeds, --scale)");
                }
                let value = crate::runconfig::parse_value(v);
                text = text.replacen("\n[axes]", &format!("{k:?} = {value}\n\n[axes]"), 1);
            }
            // DQNPR is a baseline only (its replay is already prioritised; EID with it is not
            // a variant of the paper).
            if algos.contains(&"dqnpr") && stages.contains(&"eid") {
                text.push_str("\n[[exclude]]\nalgo = \"dqnpr\"\nstages = \"eid\"\n");
            }
            let file = dir.join(format!("{name}.toml"));
            out.push(BlockSweep { block: *block, file, text, maps, variants });
        }
        if out.is_empty() {
            bail!("--only and --families select no part of the paper's grid");
        }
        // An output directory made with other flags keeps its sweep files: its runs were
        // trained for them, and a report must not mix the two. Where it was (a moved or
        // copied directory) does not matter.
        for s in &out {
            if let Some(old) = existing_sweep_file(&s.file)? {
                if old.as_deref().and_then(settings_of).is_none()
                    || old.as_deref().and_then(settings_of) != settings_of(&s.text)
                {
                    bail!(
                        "{} was made with other flags (its sweep file {} differs: scale, seeds, --only, --families or --set); repeat the flags that made it, or choose another --out",
                        self.out.display(),
                        s.file.display()
                    );
                }
            }
        }
        Ok(out)
    }

    /// Writes the sweep files that are new, then plans each (every run's configuration
    /// validated, as `esrl sweep plan` does); a refused plan removes the files written here.
    fn write_sweeps(&self, sweeps: &[BlockSweep]) -> Result<()> {
        let mut written = Vec::new();
        let result = (|| -> Result<()> {
            for s in sweeps {
                // sweeps() refused any existing file that is not this one's text, moved.
                let old = existing_sweep_file(&s.file)?.flatten();
                if old.is_none() {
                    let dir = s.file.parent().expect("a sweep file's directory");
                    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
                    esrl_report::write_atomic(&s.file, s.text.as_bytes())?;
                    written.push(s.file.clone());
                } else if old.as_deref() != Some(s.text.as_str()) {
                    // The same settings in a directory that moved: point it at where it is.
                    esrl_report::write_atomic(&s.file, s.text.as_bytes())?;
                }
            }
            for s in sweeps {
                crate::commands::sweep::validate(&s.file)?;
            }
            Ok(())
        })();
        if result.is_err() {
            for f in &written {
                let _ = std::fs::remove_file(f);
            }
        }
        result
    }
}

/// An existing sweep file's text: None when there is none, Some(None) when its bytes are not
/// UTF-8 text (so not a file esrl wrote); other read errors fail with the path.
fn existing_sweep_file(path: &Path) -> Result<Option<Option<String>>> {
    match std::fs::read(path) {
        Ok(bytes) => Ok(Some(String::from_utf8(bytes).ok())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(anyhow!("cannot read {}: {e}", path.display())),
    }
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
    let mut a = a;
    a.out = resolve(&a.out)?;
    if a.out.is_file() {
        bail!("--out {}: is a file; give a directory", a.out.display());
    }
    let sweeps = a.sweeps()?;
    if a.report_only && !sweeps.iter().any(|s| s.file.exists()) {
        bail!("no finished run under {} yet; run esrl reproduce without --report-only first", a.out.display());
    }
    if !a.report_only {
        a.write_sweeps(&sweeps)?;
    }
    let n_runs: usize = sweeps.iter().map(|s| s.maps.len() * s.variants.len()).sum::<usize>() * a.seeds as usize;
    eprintln!("reproduce: {n_runs} runs in {} sweeps under {}", sweeps.len(), a.out.join("sweeps").display());
    if !a.report_only {
        for s in &sweeps {
            let file = s.file.display().to_string();
            if a.slurm {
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
                let mut args = vec!["sweep".to_string(), "run".into(), file];
                if let Some(j) = a.jobs {
                    args.extend(["--jobs".into(), j.to_string()]);
                }
                if a.retry_failed {
                    args.push("--retry-failed".into());
                }
                esrl(&args)?;
            }
        }
        if a.slurm {
            eprintln!("submitted; when the sweeps are done (esrl sweep status FILE), write the report with the same flags and --report-only");
            return Ok(());
        }
    }
    // Every finished run, checked at the paper's final precision: Racetrack exactly (the
    // run's own final check is exact, both properties), MiniGrid sequentially at ε = 0.01.
    // A run that cannot be read is left out of the report and named in it.
    let terminal = crate::terminal::Terminal::new(true, "regions");
    let mut runs = Vec::new();
    let mut maps: BTreeMap<String, MapInfo> = BTreeMap::new();
    let mut checking: BTreeMap<&str, BTreeSet<String>> = BTreeMap::new();
    let mut skipped = Vec::new();
    let mut not_done = 0;
    let mut missing = 0;
    let mut seen = BTreeSet::new();
    for s in &sweeps {
        let sweep_dir =
            esrl_sweep::state::SweepDir::new(&a.out.join("sweeps").join(s.file.file_stem().unwrap_or_default()));
        if !sweep_dir.root().join("runs").is_dir() {
            missing += 1;
            continue;
        }
        // The plan's runs only, each checked against the settings the plan gives it: a run
        // directory whose config.toml was edited, swapped or emptied, or that links to
        // another run, is not the run its name says.
        for (name, cfg) in crate::commands::sweep::planned_runs(&s.file)? {
            let dir = sweep_dir.run_dir(&name);
            if !dir.exists() {
                continue;
            }
            match crate::commands::sweep::run_status(&sweep_dir, &name, &cfg) {
                Err(why) => {
                    skipped.push(format!("{}: {why}", dir.display()));
                    continue;
                }
                Ok(esrl_sweep::state::RunStatus::Done(_)) => {}
                Ok(_) => {
                    not_done += 1;
                    continue;
                }
            }
            match esrl_run::reproduce::load_run(&dir, &mut maps, &terminal) {
                Ok((run, how)) => {
                    let key = (run.variant.clone(), run.map.clone(), run.seed);
                    if !seen.insert(key) {
                        skipped.push(format!(
                            "{}: a second run of {} on {} with seed {}",
                            dir.display(),
                            run.variant,
                            run.map,
                            run.seed
                        ));
                        continue;
                    }
                    checking.entry(s.block.env).or_default().insert(how);
                    runs.push(run);
                }
                Err(e) => skipped.push(format!("{}: {e:#}", dir.display())),
            }
        }
    }
    if runs.is_empty() {
        bail!("no finished run under {} yet; run esrl reproduce without --report-only first", a.out.display());
    }
    let header = ReportHeader {
        command: crate::command_line(),
        version: env!("CARGO_PKG_VERSION").into(),
        checking: checking
            .iter()
            .map(|(env, how)| format!("{env}: {}", how.iter().cloned().collect::<Vec<_>>().join(", and ")))
            .collect::<Vec<_>>()
            .join("; "),
        skipped: skipped.clone(),
        seeds: a.seeds as usize,
        scale: a.scale,
        overrides: a.set.clone(),
        disclosures: esrl_run::reproduce::disclosures(&runs),
    };
    let report_dir = a.out.join("report");
    let md = write_report(&header, &runs, &maps, &report_dir)?;
    if let Some(table) = md.split("## Verdicts").nth(1).and_then(|t| t.split("\n## ").next()) {
        println!("## Verdicts{table}");
    }
    if missing > 0 {
        eprintln!("note: {missing} sweeps have no runs yet");
    }
    if not_done > 0 {
        eprintln!("note: {not_done} runs are not done (running, stopped or failed: esrl sweep status FILE) and are not in the report");
    }
    for s in &skipped {
        eprintln!("warning: left out of the report: {s}");
    }
    eprintln!("wrote {} ({} runs)", report_dir.join("report.md").display(), runs.len());
    Ok(())
}
