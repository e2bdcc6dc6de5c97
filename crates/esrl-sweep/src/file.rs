//! The sweep file: its parsing (errors name the file, the line and the key), its expansion
//! into runs, and the names of runs.
//!
//! ```toml
//! name = "paper-maze"            # optional: the file's stem
//! out = "sweeps/paper-maze"      # optional: sweeps/NAME
//!
//! [fixed]                        # every run: any configuration key, as with --set
//! episodes = 20000
//!
//! [axes]                         # every combination of these values is a run
//! map = ["maze", "river-deadend"]
//! algo = ["dqn", "dqnpr", "ddqn", "a2c"]
//! stages = ["none", "eid", "epr"]
//! objective = ["goal", "return"]
//! seed = { from = 1, to = 10 }
//! "dqn.lr" = [1e-4, 5e-4]
//!
//! [[exclude]]                    # runs matching every key of one table are left out
//! algo = "a2c"
//! objective = "return"
//! ```
//!
//! Two rules hold without being written: the objective applies only to runs with stages
//! (a baseline is one run, whatever the objective axis says), and EPR runs only with DQN and
//! dueling DQN (A2C has no replay buffer; DQNPR's replay is prioritised by TD error already).

use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use toml::{Spanned, Value};

/// The short axis names and the configuration keys they stand for.
pub const ALIASES: [(&str, &str); 2] = [("stages", "stages.kind"), ("objective", "stages.objective")];

/// The order of axes in the expansion, outermost first: seeds outermost, so a sweep that is
/// cut short has every variant at its first seeds; then map, algorithm, stages, objective,
/// and the other keys sorted by name.
const AXIS_ORDER: [&str; 5] = ["seed", "map", "algo", "stages.kind", "stages.objective"];

/// Most runs one sweep may expand to.
pub const MAX_RUNS: usize = 100_000;
/// Largest sweep file read.
const MAX_FILE_BYTES: u64 = 1 << 20;

/// A malformed or impossible sweep file.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The file cannot be read.
    #[error("cannot read sweep file {file}: {cause}")]
    Io {
        /// The file.
        file: String,
        /// Why.
        cause: std::io::Error,
    },
    /// A value or key is wrong; `line` is 1-based.
    #[error("{file}:{line}: {message}")]
    Invalid {
        /// The file.
        file: String,
        /// The line of the offending key or value.
        line: usize,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// The file as a whole is wrong (no line to point at).
    #[error("{file}: {message}")]
    Whole {
        /// The file.
        file: String,
        /// What is wrong and how to fix it.
        message: String,
    },
}

/// A setting of every run.
#[derive(Debug, Clone)]
pub struct Setting {
    /// Dotted configuration key (aliases resolved).
    pub key: String,
    /// The value.
    pub value: Value,
    /// Line in the sweep file.
    pub line: usize,
}

/// An axis: a key and the values it takes.
#[derive(Debug, Clone)]
pub struct Axis {
    /// Dotted configuration key (aliases resolved).
    pub key: String,
    /// The values, in the file's order.
    pub values: Vec<Value>,
    /// Line in the sweep file.
    pub line: usize,
}

/// An exclusion: runs whose value for every key is one of the listed values are left out.
#[derive(Debug, Clone)]
pub struct Exclusion {
    /// Key and the values it matches.
    pub conditions: Vec<(String, Vec<Value>)>,
    /// Line of the `[[exclude]]` table.
    pub line: usize,
}

/// A parsed, checked sweep file.
#[derive(Debug, Clone)]
pub struct SweepFile {
    /// Where it was read from.
    pub path: PathBuf,
    /// The sweep's name (`name`, or the file's stem).
    pub name: String,
    /// Its output directory (`out`, or `sweeps/NAME`).
    pub out: PathBuf,
    /// Settings of every run.
    pub fixed: Vec<Setting>,
    /// The axes, in expansion order (outermost first).
    pub axes: Vec<Axis>,
    /// Exclusions.
    pub exclude: Vec<Exclusion>,
}

/// One run of a sweep before it is named: its settings and where they come from.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Every setting of the run, as `--set` takes them: the fixed ones, then the axis values.
    pub settings: Vec<(String, Value)>,
    /// The run's value on each axis (the objective is absent for a run without stages).
    pub axis_values: Vec<(String, Value)>,
}

impl RunSpec {
    /// The settings as `KEY=VALUE` strings for `esrl train --set`.
    pub fn set_args(&self) -> Vec<String> {
        self.settings.iter().map(|(k, v)| format!("{k}={v}")).collect()
    }

    /// The run's value on an axis, if it has one.
    pub fn axis(&self, key: &str) -> Option<&Value> {
        self.axis_values.iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }

    /// The axis values other than those that name the variant and seed (map, algorithm,
    /// stages, objective, seed): they go into the run's name and split comparison tables.
    pub fn extras(&self) -> Vec<(String, Value)> {
        self.axis_values.iter().filter(|(k, _)| !AXIS_ORDER.contains(&k.as_str())).cloned().collect()
    }
}

/// What the expansion left out, by rule, with counts.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LeftOut {
    /// Combinations of a baseline with a second, third, ... objective value (one baseline
    /// stands for all).
    pub objective_without_stages: usize,
    /// EPR combined with an algorithm other than DQN and dueling DQN.
    pub epr_algorithm: usize,
    /// Matched by the file's `[[exclude]]` tables.
    pub excluded: usize,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    name: Option<Spanned<String>>,
    out: Option<Spanned<String>>,
    #[serde(default)]
    fixed: BTreeMap<Spanned<String>, Spanned<Value>>,
    #[serde(default)]
    axes: BTreeMap<Spanned<String>, Spanned<Value>>,
    #[serde(default)]
    exclude: Vec<Spanned<BTreeMap<Spanned<String>, Spanned<Value>>>>,
}

/// Line (1-based) of a byte offset.
fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())].iter().filter(|&&b| b == b'\n').count() + 1
}

/// A key written by a user, aliases resolved.
fn canonical(key: &str) -> String {
    ALIASES.iter().find(|(a, _)| *a == key).map(|(_, k)| k.to_string()).unwrap_or_else(|| key.to_string())
}

/// The name a canonical key is shown under (its alias where it has one).
pub fn display_key(key: &str) -> &str {
    ALIASES.iter().find(|(_, k)| *k == key).map(|(a, _)| *a).unwrap_or(key)
}

/// Flattens nested tables into dotted keys (`[fixed.dqn] lr = 1` is `dqn.lr = 1`); a table
/// `{ from, to }` stays a value (an integer range).
fn flatten(prefix: &str, v: Value, out: &mut Vec<(String, Value)>) {
    match v {
        Value::Table(t) if !is_range(&t) => {
            for (k, v) in t {
                flatten(&format!("{prefix}.{k}"), v, out);
            }
        }
        other => out.push((prefix.to_string(), other)),
    }
}

fn is_range(t: &toml::Table) -> bool {
    t.len() == 2 && t.contains_key("from") && t.contains_key("to")
}

fn valid_key(key: &str) -> bool {
    !key.is_empty()
        && key.split('.').all(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_'))
}

impl SweepFile {
    /// Reads and checks a sweep file.
    pub fn read(path: &Path) -> Result<SweepFile, SweepError> {
        let text = esrl_io::files::read_text_limited(path, MAX_FILE_BYTES, "sweep file")
            .map_err(|cause| SweepError::Io { file: path.display().to_string(), cause })?;
        SweepFile::parse(&text, path)
    }

    /// Parses and checks a sweep file's text (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<SweepFile, SweepError> {
        let file = path.display().to_string();
        let invalid = |line: usize, message: String| SweepError::Invalid { file: file.clone(), line, message };
        let raw: Raw = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| line_of(text, s.start)).unwrap_or(1);
            invalid(
                line,
                format!(
                    "{} (a sweep file has `name`, `out`, and the tables [fixed], [axes] and [[exclude]])",
                    e.message().trim_end()
                ),
            )
        })?;
        let name_ok = |n: &str| {
            !n.is_empty()
                && n.len() <= 64
                && n.bytes().all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b))
                && !n.starts_with('.')
        };
        let name = match &raw.name {
            Some(n) => {
                if !name_ok(n.get_ref()) {
                    return Err(invalid(
                        line_of(text, n.span().start),
                        format!("name {:?}: use at most 64 letters, digits, '-', '_' and '.'", n.get_ref()),
                    ));
                }
                n.get_ref().clone()
            }
            None => {
                let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                if !name_ok(&stem) {
                    return Err(SweepError::Whole {
                        file: file.clone(),
                        message: format!(
                            "the sweep is named after its file, and {stem:?} is not a usable name (at most 64 letters, digits, '-', '_' and '.'); set name = \"...\" in the file"
                        ),
                    });
                }
                stem
            }
        };
        let out = match &raw.out {
            Some(o) if o.get_ref().trim().is_empty() => {
                return Err(invalid(line_of(text, o.span().start), "out is empty: give a directory".into()))
            }
            Some(o) => PathBuf::from(o.get_ref()),
            None => PathBuf::from("sweeps").join(&name),
        };

        // Settings and axes, flattened to dotted keys, each with its line.
        let mut seen: BTreeMap<String, (usize, &str)> = BTreeMap::new();
        let mut note = |key: &str, line: usize, table: &'static str| -> Result<(), SweepError> {
            if !valid_key(key) {
                return Err(invalid(line, format!("{table}: `{key}` is not a configuration key such as dqn.lr")));
            }
            if let Some((first, t)) = seen.insert(key.to_string(), (line, table)) {
                return Err(invalid(
                    line,
                    format!(
                        "`{key}` is set twice (also in [{t}] at line {first}); give it once, in [fixed] or in [axes]"
                    ),
                ));
            }
            Ok(())
        };
        let mut fixed = Vec::new();
        for (k, v) in raw.fixed {
            let line = line_of(text, k.span().start);
            let mut flat = Vec::new();
            flatten(k.get_ref(), v.into_inner(), &mut flat);
            for (key, value) in flat {
                let key = canonical(&key);
                note(&key, line, "fixed")?;
                fixed.push(Setting { key, value, line });
            }
        }
        let mut axes = Vec::new();
        for (k, v) in raw.axes {
            let line = line_of(text, k.span().start);
            let mut flat = Vec::new();
            flatten(k.get_ref(), v.into_inner(), &mut flat);
            for (key, value) in flat {
                let key = canonical(&key);
                note(&key, line, "axes")?;
                let shown = display_key(&key).to_string();
                let values = axis_values(&shown, value).map_err(|m| invalid(line, m))?;
                axes.push(Axis { key, values, line });
            }
        }
        axes.sort_by_key(|a| axis_rank(&a.key));

        let mut exclude = Vec::new();
        for table in raw.exclude {
            let line = line_of(text, table.span().start);
            let mut conditions = Vec::new();
            let mut flat = Vec::new();
            for (k, v) in table.into_inner() {
                let kline = line_of(text, k.span().start);
                let mut one = Vec::new();
                flatten(k.get_ref(), v.into_inner(), &mut one);
                flat.extend(one.into_iter().map(|(key, v)| (key, v, kline)));
            }
            for (k, v, kline) in flat {
                let key = canonical(&k);
                let Some(axis) = axes.iter().find(|a| a.key == key) else {
                    return Err(invalid(
                        kline,
                        format!(
                            "[[exclude]]: `{}` is not an axis; exclusions match axis values (axes: {})",
                            k,
                            axes.iter().map(|a| display_key(&a.key)).collect::<Vec<_>>().join(", ")
                        ),
                    ));
                };
                let values = match v {
                    Value::Array(a) => a,
                    one => vec![one],
                };
                if let Some(v) = values.iter().find(|v| !axis.values.contains(v)) {
                    return Err(invalid(
                        kline,
                        format!(
                            "[[exclude]]: {} = {v} is not one of the axis's values ({}), so it matches nothing",
                            display_key(&key),
                            axis.values.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(", ")
                        ),
                    ));
                }
                conditions.push((key, values));
            }
            if conditions.is_empty() {
                return Err(invalid(line, "[[exclude]] is empty: it would exclude every run".into()));
            }
            exclude.push(Exclusion { conditions, line });
        }
        if axes.is_empty() {
            return Err(SweepError::Whole {
                file,
                message: "no [axes]: a sweep needs at least one axis, e.g. seed = { from = 1, to = 10 }".into(),
            });
        }
        Ok(SweepFile { path: path.to_path_buf(), name, out, fixed, axes, exclude })
    }

    /// The line where `key` is set (a fixed setting or an axis).
    pub fn line_of(&self, key: &str) -> Option<usize> {
        self.fixed
            .iter()
            .find(|s| s.key == key)
            .map(|s| s.line)
            .or_else(|| self.axes.iter().find(|a| a.key == key).map(|a| a.line))
    }

    /// The value every run has for `key`, if it is a fixed setting.
    fn fixed_value(&self, key: &str) -> Option<&Value> {
        self.fixed.iter().find(|s| s.key == key).map(|s| &s.value)
    }

    /// Every run, in expansion order, and what the rules left out.
    pub fn expand(&self) -> Result<(Vec<RunSpec>, LeftOut), SweepError> {
        let total: usize =
            self.axes.iter().try_fold(1usize, |n, a| n.checked_mul(a.values.len())).unwrap_or(usize::MAX);
        if total > MAX_RUNS {
            return Err(SweepError::Whole {
                file: self.path.display().to_string(),
                message: format!(
                    "the axes give {total} combinations, more than {MAX_RUNS}; split the sweep into several files"
                ),
            });
        }
        let mut runs = Vec::new();
        let mut left = LeftOut::default();
        let mut index = vec![0usize; self.axes.len()];
        let objective_first = self.axes.iter().find(|a| a.key == "stages.objective").map(|a| &a.values[0]);
        'all: loop {
            let axis_values: Vec<(String, Value)> =
                self.axes.iter().zip(&index).map(|(a, &i)| (a.key.clone(), a.values[i].clone())).collect();
            let value_of = |key: &str| {
                axis_values.iter().find(|(k, _)| k == key).map(|(_, v)| v).or_else(|| self.fixed_value(key))
            };
            let str_of = |key: &str, default: &str| {
                value_of(key).and_then(Value::as_str).unwrap_or(default).to_ascii_lowercase()
            };
            let stages = str_of("stages.kind", "none");
            let algo = str_of("algo", "dqn");
            let mut keep = true;
            let mut spec_axes = axis_values.clone();
            if stages == "none" {
                if let Some(first) = objective_first {
                    if value_of("stages.objective") != Some(first) {
                        left.objective_without_stages += 1;
                        keep = false;
                    }
                    spec_axes.retain(|(k, _)| k != "stages.objective");
                }
            }
            if keep && stages == "epr" && !matches!(algo.as_str(), "dqn" | "ddqn") {
                left.epr_algorithm += 1;
                keep = false;
            }
            if keep
                && self.exclude.iter().any(|x| {
                    // A baseline has no objective: a condition on the objective never
                    // matches it.
                    x.conditions.iter().all(|(k, vs)| spec_axes.iter().any(|(ak, av)| ak == k && vs.contains(av)))
                })
            {
                left.excluded += 1;
                keep = false;
            }
            if keep {
                let mut settings: Vec<(String, Value)> =
                    self.fixed.iter().map(|s| (s.key.clone(), s.value.clone())).collect();
                settings.extend(spec_axes.iter().cloned());
                runs.push(RunSpec { settings, axis_values: spec_axes });
            }
            // Next combination: the last axis fastest.
            for d in (0..self.axes.len()).rev() {
                index[d] += 1;
                if index[d] < self.axes[d].values.len() {
                    continue 'all;
                }
                index[d] = 0;
            }
            break;
        }
        if runs.is_empty() {
            return Err(SweepError::Whole {
                file: self.path.display().to_string(),
                message: "the exclusions leave no run".into(),
            });
        }
        Ok((runs, left))
    }
}

/// Where an axis goes in the expansion order.
fn axis_rank(key: &str) -> (usize, String) {
    (AXIS_ORDER.iter().position(|k| *k == key).unwrap_or(AXIS_ORDER.len()), key.to_string())
}

/// An axis's values: a non-empty list without repeats, or an integer range `{ from, to }`.
fn axis_values(key: &str, v: Value) -> Result<Vec<Value>, String> {
    let values = match v {
        Value::Array(a) => a,
        Value::Table(t) if is_range(&t) => {
            let (Some(from), Some(to)) = (t["from"].as_integer(), t["to"].as_integer()) else {
                return Err(format!("axis {key}: from and to must be integers, e.g. {{ from = 1, to = 10 }}"));
            };
            if from > to {
                return Err(format!("axis {key}: from = {from} is larger than to = {to}"));
            }
            if (to - from) as u128 >= MAX_RUNS as u128 {
                return Err(format!("axis {key}: {from}..={to} has more than {MAX_RUNS} values"));
            }
            (from..=to).map(Value::Integer).collect()
        }
        other => {
            return Err(format!(
                "axis {key} = {other}: an axis is a list of values, e.g. {key} = [{other}], or a range {{ from = 1, to = 10 }}"
            ))
        }
    };
    if values.is_empty() {
        return Err(format!("axis {key} has no values; give at least one"));
    }
    let mut seen = BTreeSet::new();
    for v in &values {
        if !seen.insert(v.to_string()) {
            return Err(format!("axis {key}: the value {v} is listed twice"));
        }
    }
    Ok(values)
}

/// A value as it appears in a run's name: strings as they are, lists joined by `x`
/// (`hidden = [128, 128]` is `128x128`), anything outside letters, digits, `.`, `+` and
/// `-` replaced by `_`.
fn name_part(v: &Value) -> String {
    let raw = match v {
        Value::String(s) => s.clone(),
        Value::Array(a) => a.iter().map(name_part).collect::<Vec<_>>().join("x"),
        other => other.to_string(),
    };
    raw.chars().map(|c| if c.is_ascii_alphanumeric() || ".+-".contains(c) { c } else { '_' }).collect()
}

/// A run's directory name: `MAP-VARIANT[-KEY-VALUE...]-seedS`, the name `esrl train` gives
/// the same run by default plus the sweep's other axes (sorted by key, so the name does not
/// depend on how the file orders its axes), e.g. `maze-eid-g-dqn-dqn.lr-0.0001-seed3`.
pub fn run_name(map_stem: &str, variant_slug: &str, extras: &[(String, Value)], seed: u64) -> String {
    let group = group_name(map_stem, extras);
    let map = name_part(&Value::String(map_stem.to_string()));
    format!("{map}-{variant_slug}{}-seed{seed}", &group[map.len()..])
}

/// The name of a comparison group: `MAP[-KEY-VALUE...]`, a run's name without its variant
/// and seed.
pub fn group_name(map_stem: &str, extras: &[(String, Value)]) -> String {
    let mut name = name_part(&Value::String(map_stem.to_string()));
    let mut extras: Vec<&(String, Value)> = extras.iter().collect();
    extras.sort_by(|a, b| a.0.cmp(&b.0));
    for (k, v) in extras {
        name.push_str(&format!("-{k}-{}", name_part(v)));
    }
    name
}

/// Longest run name (a file system allows 255 bytes a name; logs and records add a suffix).
pub const MAX_NAME_BYTES: usize = 200;

/// A named run of a plan.
#[derive(Debug, Clone)]
pub struct NamedRun {
    /// Directory name under `runs/`.
    pub name: String,
    /// Its settings.
    pub spec: RunSpec,
    /// Episodes it trains.
    pub episodes: u64,
}

/// The fingerprint of a sweep's runs: their settings, in order. It depends on the expanded
/// file alone, so a task can check it before it resolves (and names) its own run, without
/// resolving the whole plan; a run's name is a function of its settings.
pub fn fingerprint<'a>(specs: impl IntoIterator<Item = &'a RunSpec>) -> String {
    let mut h = esrl_rng::Fnv::default();
    for spec in specs {
        for s in spec.set_args() {
            h.write(s.as_bytes());
            h.write(&[0]);
        }
        h.write(b"\n");
    }
    format!("{:016x}", h.0)
}

/// A sweep's runs, named, with the fingerprint of the list (their settings, in order).
#[derive(Debug, Clone)]
pub struct Plan {
    /// The runs, in index order.
    pub runs: Vec<NamedRun>,
    /// 16 hex digits; a Slurm task refuses to run when the file's plan no longer has it.
    pub fingerprint: String,
}

impl Plan {
    /// Checks that names are unique and computes the fingerprint.
    pub fn new(file: &SweepFile, runs: Vec<NamedRun>) -> Result<Plan, SweepError> {
        let mut seen: BTreeMap<&str, usize> = BTreeMap::new();
        for (i, r) in runs.iter().enumerate() {
            if r.name.len() > MAX_NAME_BYTES {
                return Err(SweepError::Whole {
                    file: file.path.display().to_string(),
                    message: format!(
                        "run {i} would be named {} ({} bytes, at most {MAX_NAME_BYTES}); give the map file a shorter name or use fewer axes",
                        r.name,
                        r.name.len()
                    ),
                });
            }
            if let Some(j) = seen.insert(&r.name, i) {
                return Err(SweepError::Whole {
                    file: file.path.display().to_string(),
                    message: format!(
                        "runs {j} and {i} would both be named {} ({} and {}); give the maps different file names or add an axis that tells them apart",
                        r.name,
                        runs[j].spec.set_args().join(" "),
                        r.spec.set_args().join(" ")
                    ),
                });
            }
        }
        let fingerprint = fingerprint(runs.iter().map(|r| &r.spec));
        Ok(Plan { runs, fingerprint })
    }

    /// The index of the run with this name.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.runs.iter().position(|r| r.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<SweepFile, SweepError> {
        SweepFile::parse(text, Path::new("s.toml"))
    }

    fn names(f: &SweepFile) -> Vec<String> {
        f.expand().unwrap().0.iter().map(|r| r.set_args().join(" ")).collect()
    }

    #[test]
    fn the_paper_grid_has_16_runs_per_map_and_seed() {
        // 4 baselines, EID^G and EID^R for 4 algorithms, EPR^G and EPR^R for DQN and DDQN.
        let f = parse(
            "[axes]\nalgo = [\"dqn\", \"dqnpr\", \"ddqn\", \"a2c\"]\nstages = [\"none\", \"eid\", \"epr\"]\nobjective = [\"goal\", \"return\"]\nseed = [1]\n",
        )
        .unwrap();
        let (runs, left) = f.expand().unwrap();
        assert_eq!(runs.len(), 16);
        assert_eq!(left, LeftOut { objective_without_stages: 4, epr_algorithm: 4, excluded: 0 });
        // A baseline carries no objective.
        let base: Vec<&RunSpec> = runs.iter().filter(|r| r.axis("stages.kind") == Some(&Value::from("none"))).collect();
        assert_eq!(base.len(), 4);
        assert!(base.iter().all(|r| r.axis("stages.objective").is_none()));
    }

    #[test]
    fn axis_order_in_the_file_does_not_change_the_runs() {
        let a = parse("[axes]\nseed = [1, 2]\nalgo = [\"dqn\", \"a2c\"]\n\"dqn.lr\" = [0.001, 0.01]\n").unwrap();
        let b = parse("[axes]\n\"dqn.lr\" = [0.001, 0.01]\nalgo = [\"dqn\", \"a2c\"]\nseed = [1, 2]\n").unwrap();
        assert_eq!(names(&a), names(&b));
        // Seeds outermost: the first half of the runs is seed 1.
        assert!(names(&a)[..4].iter().all(|s| s.contains("seed=1")));
    }

    #[test]
    fn ranges_nested_keys_and_exclusions() {
        let f = parse(
            "[fixed.dqn]\nbatch_size = 32\n[axes]\nseed = { from = 3, to = 5 }\nalgo = [\"dqn\", \"ddqn\"]\n[[exclude]]\nalgo = \"ddqn\"\nseed = [4, 5]\n",
        )
        .unwrap();
        let runs = names(&f);
        assert_eq!(
            runs,
            [
                "dqn.batch_size=32 seed=3 algo=\"dqn\"",
                "dqn.batch_size=32 seed=3 algo=\"ddqn\"",
                "dqn.batch_size=32 seed=4 algo=\"dqn\"",
                "dqn.batch_size=32 seed=5 algo=\"dqn\""
            ]
        );
        assert_eq!(f.expand().unwrap().1.excluded, 2);
    }

    #[test]
    fn errors_name_the_line_and_the_key() {
        let e = parse("name = \"x\"\n[axes]\nseed = [1]\n\n[fixed]\nseed = 2\n").unwrap_err().to_string();
        assert!(e.starts_with("s.toml:3:") && e.contains("`seed` is set twice (also in [fixed] at line 6)"), "{e}");
        let e = parse("[axes]\nseed = []\n").unwrap_err().to_string();
        assert!(e.starts_with("s.toml:2:") && e.contains("no values"), "{e}");
        let e = parse("[axes]\nseed = 1\n").unwrap_err().to_string();
        assert!(e.contains("seed = [1]"), "{e}");
        let e = parse("[axes]\nseed = [1, 1]\n").unwrap_err().to_string();
        assert!(e.contains("listed twice"), "{e}");
        let e = parse("[axes]\nseed = [1]\n[[exclude]]\nalgo = \"a2c\"\n").unwrap_err().to_string();
        assert!(e.starts_with("s.toml:4:") && e.contains("not an axis"), "{e}");
        let e = parse("[axes]\nseed = [1]\nalgo=[\"dqn\"]\n[[exclude]]\nalgo = \"a2c\"\n").unwrap_err().to_string();
        assert!(e.contains("matches nothing"), "{e}");
        let e = parse("[axis]\nseed = [1]\n").unwrap_err().to_string();
        assert!(e.starts_with("s.toml:1:") && e.contains("[axes]"), "{e}");
        let e = parse("[axes]\nseed = { from = 5, to = 1 }\n").unwrap_err().to_string();
        assert!(e.contains("larger than"), "{e}");
        let e = parse("[fixed]\nepisodes = 5\n").unwrap_err().to_string();
        assert!(e.contains("no [axes]"), "{e}");
        let e = parse("[axes]\nseed = { from = 0, to = 9223372036854775807 }\n").unwrap_err().to_string();
        assert!(e.contains("more than"), "{e}");
        let e = parse("[axes]\nseed = { from = 1, to = 1000 }\n\"dqn.lr\" = [1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,22,23,24,25,26,27,28,29,30,31,32,33,34,35,36,37,38,39,40,41,42,43,44,45,46,47,48,49,50,51,52,53,54,55,56,57,58,59,60,61,62,63,64,65,66,67,68,69,70,71,72,73,74,75,76,77,78,79,80,81,82,83,84,85,86,87,88,89,90,91,92,93,94,95,96,97,98,99,100,101]\n")
            .unwrap()
            .expand()
            .unwrap_err()
            .to_string();
        assert!(e.contains("101000 combinations"), "{e}");
    }

    #[test]
    fn an_exclusion_on_the_objective_keeps_the_baseline_and_dotted_keys_work() {
        let f = parse(
            "[axes]\nstages = [\"none\", \"eid\"]\nobjective = [\"goal\", \"return\"]\nseed = [1]\n\"dqn.lr\" = [0.1, 0.2]\n[[exclude]]\nobjective = \"goal\"\ndqn.lr = 0.2\n",
        )
        .unwrap();
        let (runs, left) = f.expand().unwrap();
        // 2 baselines, EID^G at lr 0.1, EID^R at both.
        assert_eq!(runs.len(), 5);
        assert_eq!(left.excluded, 1);
        assert_eq!(runs.iter().filter(|r| r.axis("stages.objective").is_none()).count(), 2);
    }

    #[test]
    fn a_name_taken_from_the_file_must_be_usable() {
        let e = SweepFile::parse("[axes]\nseed = [1]\n", Path::new("x y\nrm -rf HOME.toml")).unwrap_err().to_string();
        assert!(e.contains("set name ="), "{e}");
    }

    #[test]
    fn names_are_stable_and_readable() {
        let extras = vec![
            ("hidden".to_string(), Value::Array(vec![128.into(), 128.into()])),
            ("dqn.lr".to_string(), Value::Float(1e-4)),
        ];
        assert_eq!(run_name("maze", "eid-g-dqn", &extras, 3), "maze-eid-g-dqn-dqn.lr-0.0001-hidden-128x128-seed3");
        let mut rev = extras.clone();
        rev.reverse();
        assert_eq!(run_name("maze", "eid-g-dqn", &rev, 3), run_name("maze", "eid-g-dqn", &extras, 3));
        assert_eq!(group_name("tiny-xl", &extras), "tiny-xl-dqn.lr-0.0001-hidden-128x128");
        assert_eq!(run_name("tiny-xl", "dqn", &[], 1), "tiny-xl-dqn-seed1");
    }
}
