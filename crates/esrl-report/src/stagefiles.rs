//! Files of evaluation stages and training intensity in a run directory, written from
//! values ([`StageHeader`], [`StageRecord`], [`Intensity`]): this crate knows neither the
//! learners nor the stage loop.

use crate::write_atomic;
use esrl_check::{Method, Property, RegionResult};
use esrl_env::{Cell, Environment};
use esrl_plot::mapview::{HeatValues, MapPicture};
use std::fmt::Write as _;
use std::io::Result;
use std::path::Path;

/// `create_dir_all` whose error names the folder.
fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .map_err(|e| std::io::Error::new(e.kind(), format!("cannot create {}: {e}", dir.display())))
}

/// What a run's stage files say of it and of its stages: values from its configuration.
#[derive(Clone, Debug)]
pub struct StageHeader {
    /// The paper's name of the variant (EID^G_DQN, ...).
    pub variant: String,
    /// What a stage reweights: `start` (EID), `replay` (EPR) or `none`.
    pub distribution_kind: &'static str,
    /// The stages' objective.
    pub objective: Property,
    /// Their checking method.
    pub method: Method,
    /// Their ε (in units of E).
    pub eps: f64,
    /// Their κ.
    pub kappa: f64,
    /// The return normalisation's name (`rewards` or `bounds`).
    pub return_range: &'static str,
    /// Whether each run's return is clamped to the normalisation interval.
    pub clamp_each_run: bool,
    /// The normalisation interval [r_min, r_max].
    pub return_interval: (f64, f64),
}

/// One stage's outcome, as its files record it.
#[derive(Clone, Copy, Debug)]
pub struct StageRecord<'a> {
    /// Stage number, from 1.
    pub index: usize,
    /// Episodes trained when it ran.
    pub episode: u64,
    /// Its wall time.
    pub seconds: f64,
    /// The check's result per region.
    pub results: &'a [RegionResult],
    /// E per region.
    pub values: &'a [f64],
    /// The new start or replay distribution (empty without one).
    pub distribution: &'a [f64],
}

/// Writes `stages/stage-NN/`: the stage's E per region (JSON, CSV, heat map), the new start or
/// replay distribution, and `stage.json` with its episode count and wall time.
pub fn write_stage<E: Environment>(env: &E, h: &StageHeader, dir: &Path, o: &StageRecord) -> Result<()> {
    let sdir = dir.join("stages").join(format!("stage-{:02}", o.index));
    create_dir(&sdir)?;
    let selected = env.selected();
    let sel: Vec<f64> = o.values.iter().zip(selected).filter(|(_, &s)| s).map(|(v, _)| *v).collect();
    let mean = o.values.iter().sum::<f64>() / o.values.len().max(1) as f64;
    let mean_sel = if sel.is_empty() { f64::NAN } else { sel.iter().sum::<f64>() / sel.len() as f64 };
    let dist_kind = h.distribution_kind;
    let mut csv = format!("region,row,col,selected,E,estimate,lo,hi,runs,{dist_kind}_probability\n");
    for (k, r) in o.results.iter().enumerate() {
        let e = r.goal.as_ref().or(r.ret.as_ref());
        let (v, lo, hi, runs) = e.map_or((f64::NAN, f64::NAN, f64::NAN, 0), |e| (e.value, e.lo, e.hi, e.runs));
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{}",
            r.region,
            r.cell.0,
            r.cell.1,
            r.selected as u8,
            o.values[k],
            v,
            lo,
            hi,
            runs,
            o.distribution.get(k).copied().unwrap_or(f64::NAN)
        );
    }
    write_atomic(&sdir.join("evaluation.csv"), csv.as_bytes())?;
    let json = serde_json::json!({
        "variant": h.variant,
        "stage": o.index,
        "episode": o.episode,
        "seconds": o.seconds,
        "objective": h.objective.as_str(),
        "method": h.method.as_str(),
        "eps": h.eps,
        "return_range": h.return_range,
        "clamp_each_run": h.clamp_each_run,
        "return_interval": h.return_interval,
        "kappa": h.kappa,
        "mean_E": mean,
        "mean_E_selected": if mean_sel.is_nan() { serde_json::Value::Null } else { mean_sel.into() },
        "E": o.values,
        "distribution_kind": dist_kind,
        "distribution": o.distribution,
        "regions": o.results,
    });
    write_atomic(
        &sdir.join("stage.json"),
        serde_json::to_string_pretty(&json).map_err(std::io::Error::other)?.as_bytes(),
    )?;
    let label = match h.objective {
        Property::Goal => "E = goal probability",
        Property::Return => "E = normalised return",
    };
    let pic = MapPicture {
        layout: env.layout(),
        region_cells: env.region_cells(),
        selected: Some(selected),
        heat: Some(HeatValues { values: o.values.to_vec(), lo: 0.0, hi: 1.0, label: label.into(), diverging: false }),
        title: vec![
            format!("{} on {}: stage {} after {} episodes", h.variant, env.name(), o.index, o.episode),
            format!("method {}  eps {}  kappa {}", h.method.as_str(), h.eps, h.kappa),
        ],
    };
    write_atomic(&sdir.join("evaluation.png"), &pic.to_png())?;
    write_atomic(&sdir.join("evaluation.svg"), pic.to_svg().as_bytes())?;
    if !o.distribution.is_empty() {
        let max = o.distribution.iter().copied().fold(0.0, f64::max);
        let pic = MapPicture {
            heat: Some(HeatValues {
                values: o.distribution.to_vec(),
                lo: 0.0,
                hi: max,
                label: format!("{dist_kind} probability"),
                diverging: false,
            }),
            title: vec![format!("{}: {} distribution after stage {}", h.variant, dist_kind, o.index)],
            ..pic
        };
        write_atomic(&sdir.join("distribution.png"), &pic.to_png())?;
        write_atomic(&sdir.join("distribution.svg"), pic.to_svg().as_bytes())?;
    }
    write_stage_summary(dir)
}

/// Rebuilds `stages/summary.csv` from every `stage-NN/stage.json`.
pub fn write_stage_summary(dir: &Path) -> Result<()> {
    let sdir = dir.join("stages");
    let mut rows = Vec::new();
    if let Ok(entries) = std::fs::read_dir(&sdir) {
        for e in entries.flatten() {
            let p = e.path().join("stage.json");
            if let Ok(text) = esrl_env::files::read_text_limited(&p, 1 << 30, "stage file") {
                let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
                    std::io::Error::new(std::io::ErrorKind::InvalidData, format!("{}: {e}", p.display()))
                })?;
                rows.push((
                    v["stage"].as_u64().unwrap_or(0),
                    v["episode"].as_u64().unwrap_or(0),
                    v["seconds"].as_f64().unwrap_or(f64::NAN),
                    v["mean_E"].as_f64().unwrap_or(f64::NAN),
                    v["mean_E_selected"].as_f64().unwrap_or(f64::NAN),
                ));
            }
        }
    }
    rows.sort_by_key(|r| r.0);
    let mut csv = format!("{SUMMARY_HEADER}\n");
    for r in rows {
        let _ = writeln!(csv, "{},{},{:.3},{:.6},{:.6}", r.0, r.1, r.2, r.3, r.4);
    }
    create_dir(&sdir)?;
    write_atomic(&sdir.join("summary.csv"), csv.as_bytes())?;
    Ok(())
}

/// How much training touched each start region and cell, after `episode` episodes.
pub struct Intensity<'a> {
    /// Episodes started per region (in region order).
    pub starts_per_region: &'a [u64],
    /// States on each cell of the layout used for learning (row-major).
    pub used_per_cell: &'a [u64],
    /// Episodes trained.
    pub episode: u64,
}

/// Writes training intensity: per cell, episodes started there and states on it used for
/// learning (CSV and two heat maps).
pub fn write_intensity<E: Environment>(env: &E, t: &Intensity, variant: &str, dir: &Path) -> Result<()> {
    let layout = env.layout();
    let mut starts = vec![0u64; layout.cells.len()];
    for (k, &(r, c)) in env.region_cells().iter().enumerate() {
        starts[r as usize * layout.width + c as usize] = t.starts_per_region[k];
    }
    let used = t.used_per_cell;
    let mut csv = format!("{INTENSITY_HEADER}\n");
    for i in 0..layout.cells.len() {
        if layout.cells[i] == Cell::Wall {
            continue;
        }
        let kind = match layout.cells[i] {
            Cell::Free => "free",
            Cell::Start => "start",
            Cell::Goal => "goal",
            Cell::Inner => "inner",
            Cell::Wall => "wall",
        };
        let _ = writeln!(csv, "{},{},{kind},{},{}", i / layout.width, i % layout.width, starts[i], used[i]);
    }
    write_atomic(&dir.join("intensity.csv"), csv.as_bytes())?;
    let name = variant;
    for (stem, per_cell, label) in [
        ("intensity-starts", &starts, "episodes started"),
        ("intensity-used", &used.to_vec(), "states used for learning"),
    ] {
        let values: Vec<f64> =
            env.region_cells().iter().map(|&(r, c)| per_cell[r as usize * layout.width + c as usize] as f64).collect();
        let max = values.iter().copied().fold(0.0, f64::max);
        let pic = MapPicture {
            layout,
            region_cells: env.region_cells(),
            selected: Some(env.selected()),
            heat: Some(HeatValues { values, lo: 0.0, hi: max.max(1.0), label: label.into(), diverging: false }),
            title: vec![format!("{name} on {}: {label} per cell ({} episodes)", env.name(), t.episode)],
        };
        write_atomic(&dir.join(format!("{stem}.png")), &pic.to_png())?;
        write_atomic(&dir.join(format!("{stem}.svg")), pic.to_svg().as_bytes())?;
    }
    Ok(())
}

/// The header of `intensity.csv`.
pub const INTENSITY_HEADER: &str = "row,col,cell,episodes_started,states_used_for_learning";

/// The header of `stages/summary.csv`.
pub const SUMMARY_HEADER: &str = "stage,episode,seconds,mean_E,mean_E_selected";

/// A CSV file esrl wrote, whole, whose first line must be `header`; errors name the file.
fn read_csv(path: &Path, header: &str, what: &str) -> Result<String> {
    let text = esrl_env::files::read_text_limited(path, 64 << 20, what)
        .map_err(|e| std::io::Error::new(e.kind(), format!("cannot read {}: {e}", path.display())))?;
    if text.lines().next() != Some(header) {
        let m = format!("{}: the first line is not `{header}`", path.display());
        return Err(std::io::Error::new(std::io::ErrorKind::InvalidData, m));
    }
    Ok(text)
}

/// Reads `intensity.csv` as [`write_intensity`] writes it: per cell (row, col), the episodes
/// started there and the states on it used for learning. Any other header, a row that is not
/// `row,col,cell,count,count`, or a cell given twice is an error naming the file and line.
pub fn read_intensity(dir: &Path) -> Result<std::collections::BTreeMap<(u16, u16), (u64, u64)>> {
    let path = dir.join("intensity.csv");
    let bad = |m: String| std::io::Error::new(std::io::ErrorKind::InvalidData, format!("{}: {m}", path.display()));
    let text = read_csv(&path, INTENSITY_HEADER, "intensity file")?;
    let lines = text.lines().skip(1);
    let mut out = std::collections::BTreeMap::new();
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let row = (f.len() == 5 && ["free", "start", "goal", "inner"].contains(&f[2]))
            .then(|| (f[0].parse::<u16>(), f[1].parse::<u16>(), f[3].parse::<u64>(), f[4].parse::<u64>()));
        let Some((Ok(r), Ok(c), Ok(started), Ok(used))) = row else {
            return Err(bad(format!("line {} is not `{INTENSITY_HEADER}`", i + 2)));
        };
        if out.insert((r, c), (started, used)).is_some() {
            return Err(bad(format!("line {}: cell ({r}, {c}) is given twice", i + 2)));
        }
    }
    Ok(out)
}

/// One row of `stages/summary.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageRow {
    /// The stage's number, from 1.
    pub stage: u64,
    /// Episodes trained before it.
    pub episode: u64,
    /// Its wall-clock seconds.
    pub seconds: f64,
    /// Mean E over all regions.
    pub mean_e: f64,
    /// Mean E over the selected regions (NaN on a map with none).
    pub mean_e_selected: f64,
}

/// Reads `stages/summary.csv` of a run with stages: one row per stage, numbered 1, 2, ... and
/// at the episodes `points` (the schedule's stage points). A missing row, a row out of order
/// or at another episode, a header or row of another form, or an E outside [0, 1] is an error
/// naming the file and line (E is NaN only where no region gave it).
pub fn read_stage_summary(dir: &Path, points: &[u64]) -> Result<Vec<StageRow>> {
    let path = dir.join("stages").join("summary.csv");
    let bad = |m: String| std::io::Error::new(std::io::ErrorKind::InvalidData, format!("{}: {m}", path.display()));
    let text = read_csv(&path, SUMMARY_HEADER, "stage summary")?;
    let lines = text.lines().skip(1);
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let parsed = (f.len() == 5).then(|| {
            (f[0].parse::<u64>(), f[1].parse::<u64>(), f[2].parse::<f64>(), f[3].parse::<f64>(), f[4].parse::<f64>())
        });
        let Some((Ok(stage), Ok(episode), Ok(seconds), Ok(mean_e), Ok(mean_e_selected))) = parsed else {
            return Err(bad(format!("line {} is not `{SUMMARY_HEADER}`", i + 2)));
        };
        let want = points.get(i).copied();
        if stage != i as u64 + 1 || Some(episode) != want {
            return Err(bad(format!(
                "line {}: stage {stage} after {episode} episodes, where the run's schedule has stage {} after {}",
                i + 2,
                i + 1,
                want.map_or("no more stages".to_string(), |e| e.to_string())
            )));
        }
        let unit = |v: f64| v.is_nan() || (0.0..=1.0).contains(&v);
        if !(unit(mean_e) && unit(mean_e_selected) && seconds >= 0.0) {
            return Err(bad(format!("line {}: a mean E outside [0, 1] or negative seconds", i + 2)));
        }
        rows.push(StageRow { stage, episode, seconds, mean_e, mean_e_selected });
    }
    if rows.len() != points.len() {
        return Err(bad(format!("{} stages, where the run's schedule has {}", rows.len(), points.len())));
    }
    Ok(rows)
}

/// The replay counters of a run at a stage, as `stage-NN/replay-counters.csv` (region, draws so
/// far, draws expected so far): the start of the interval whose replay shares are written at
/// the next stage or at the end of training.
pub fn write_replay_counters(dir: &Path, stage: usize, draws: &[u64], expected: &[f64]) -> Result<()> {
    let sdir = dir.join("stages").join(format!("stage-{stage:02}"));
    create_dir(&sdir)?;
    let mut csv = String::from("region,draws,expected\n");
    for (r, (d, e)) in draws.iter().zip(expected).enumerate() {
        let _ = writeln!(csv, "{r},{d},{e:?}");
    }
    write_atomic(&sdir.join("replay-counters.csv"), csv.as_bytes())
}

fn read_replay_counters(path: &Path, n: usize) -> Result<(Vec<u64>, Vec<f64>)> {
    let bad = |m: String| std::io::Error::new(std::io::ErrorKind::InvalidData, format!("{}: {m}", path.display()));
    let text = esrl_env::files::read_text_limited(path, 1 << 30, "replay counters file")?;
    let (mut draws, mut expected) = (vec![0u64; n], vec![0f64; n]);
    for (i, line) in text.lines().skip(1).enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let parsed = (f.len() == 3).then(|| (f[0].parse::<usize>(), f[1].parse::<u64>(), f[2].parse::<f64>()));
        match parsed {
            Some((Ok(r), Ok(d), Ok(e))) if r < n => {
                draws[r] = d;
                expected[r] = e;
            }
            _ => return Err(bad(format!("line {} is not `region,draws,expected` of a region", i + 2))),
        }
    }
    Ok((draws, expected))
}

/// EPR's mechanism made visible (eq. 16): for the interval from stage `stage` to now, per start
/// region, the share of replay draws the priorities intended (count × priority over the
/// total, summed over the interval's draws) and the share measured, as
/// `stage-NN/replay-shares.csv` and heat maps of both (`replay-shares-intended.*`,
/// `replay-shares-measured.*`, one colour scale).
pub fn write_replay_shares<E: Environment>(
    env: &E,
    variant: &str,
    dir: &Path,
    stage: usize,
    now: &(Vec<u64>, Vec<f64>),
) -> Result<()> {
    let sdir = dir.join("stages").join(format!("stage-{stage:02}"));
    let (d0, e0) = read_replay_counters(&sdir.join("replay-counters.csv"), env.n_regions())?;
    let draws: Vec<f64> = now.0.iter().zip(&d0).map(|(a, b)| a.saturating_sub(*b) as f64).collect();
    let expected: Vec<f64> = now.1.iter().zip(&e0).map(|(a, b)| (a - b).max(0.0)).collect();
    let (dt, et) = (draws.iter().sum::<f64>(), expected.iter().sum::<f64>());
    let share = |v: f64, t: f64| if t > 0.0 { v / t } else { f64::NAN };
    let intended: Vec<f64> = expected.iter().map(|&e| share(e, et)).collect();
    let measured: Vec<f64> = draws.iter().map(|&d| share(d, dt)).collect();
    let mut csv = String::from("region,row,col,selected,intended_share,measured_share,draws,expected_draws\n");
    for (r, &(row, col)) in env.region_cells().iter().enumerate() {
        let _ = writeln!(
            csv,
            "{r},{row},{col},{},{},{},{},{}",
            env.selected()[r] as u8,
            intended[r],
            measured[r],
            draws[r],
            expected[r]
        );
    }
    write_atomic(&sdir.join("replay-shares.csv"), csv.as_bytes())?;
    let hi = intended.iter().chain(&measured).copied().filter(|v| v.is_finite()).fold(0.0, f64::max).max(1e-12);
    for (stem, values, what) in
        [("intended", &intended, "intended (count x priority)"), ("measured", &measured, "measured")]
    {
        let pic = MapPicture {
            layout: env.layout(),
            region_cells: env.region_cells(),
            selected: Some(env.selected()),
            heat: Some(HeatValues {
                values: values.clone(),
                lo: 0.0,
                hi,
                label: format!("{what} share of replay draws"),
                diverging: false,
            }),
            title: vec![format!(
                "{}: replay share per start region, {what}, stage {stage} to {} ({} draws)",
                variant,
                if dir.join("stages").join(format!("stage-{:02}", stage + 1)).exists() { "next stage" } else { "end" },
                dt
            )],
        };
        write_atomic(&sdir.join(format!("replay-shares-{stem}.png")), &pic.to_png())?;
        write_atomic(&sdir.join(format!("replay-shares-{stem}.svg")), pic.to_svg().as_bytes())?;
    }
    Ok(())
}
