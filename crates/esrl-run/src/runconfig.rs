//! Resolving a run's configuration: defaults ← the environment's own defaults ← TOML file ←
//! flags ← `--set key=value`, with errors that name the file and the field. The `[stages]`
//! table becomes the `esrl-stages` part of a [`RunConfig`], everything else the learners'.

use anyhow::{anyhow, bail, Context, Result};
use esrl_env::EnvKind;
use esrl_learn::TrainConfig;
use esrl_stages::{RunConfig, StagesConfig};
use std::path::Path;

/// Reads a TOML file into a table (empty when no file is given).
pub fn read_table(path: Option<&str>) -> Result<toml::Table> {
    let Some(path) = path else { return Ok(toml::Table::new()) };
    let text = read_config_text(Path::new(path)).with_context(|| format!("cannot read config file {path}"))?;
    text.parse::<toml::Table>().map_err(|e| anyhow!("config file {path}: {e}"))
}

/// Largest configuration file read.
const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// A configuration file's text (a regular UTF-8 file of at most 1 MiB).
fn read_config_text(path: &Path) -> std::io::Result<String> {
    esrl_env::files::read_text_limited(path, MAX_CONFIG_BYTES, "configuration file")
}

/// Splits one `--set KEY=VALUE` into its trimmed key and value. A line break is refused: a
/// TOML parse of the value would keep its first line and drop the rest without a word.
pub fn split_set(kv: &str) -> Result<(&str, &str)> {
    if kv.contains(['\n', '\r']) {
        bail!("--set {kv:?}: a setting is one KEY=VALUE on one line; give each setting its own --set");
    }
    let (k, v) = kv.split_once('=').ok_or_else(|| anyhow!("--set {kv:?}: expected KEY=VALUE, e.g. dqn.lr=0.001"))?;
    Ok((k.trim(), v.trim()))
}

/// `value` as a TOML value: a number, boolean, quoted string, array, ...; anything that does
/// not parse as exactly one value (a bare word) is a string.
pub fn parse_value(value: &str) -> toml::Value {
    format!("v = {value}")
        .parse::<toml::Table>()
        .ok()
        .filter(|t| t.len() == 1)
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_string()))
}

/// Sets `key` (dotted, e.g. `dqn.lr`) to `value`, parsed by [`parse_value`].
pub fn set_dotted(table: &mut toml::Table, key: &str, value: &str) -> Result<()> {
    set_value(table, key, parse_value(value))
}

/// Sets `key` (dotted) to a TOML value.
pub fn set_value(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<()> {
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        bail!("--set {key}: the key must be a dotted field name such as dqn.lr");
    }
    let mut t = table;
    for p in &parts[..parts.len() - 1] {
        t = t
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| anyhow!("--set {key}: `{p}` is a value, not a section"))?;
    }
    t.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

/// Fills in the settings in which the table's environment differs from the Racetrack
/// defaults ([`esrl_stages::env_defaults`], e.g. MiniGrid's hidden layers and learning rate),
/// wherever the table does not set them.
pub fn apply_env_defaults(table: &mut toml::Table, source: &str) -> Result<()> {
    let Some(env) = table.get("env") else { return Ok(()) };
    let kind: EnvKind = env
        .as_str()
        .ok_or_else(|| anyhow!("{source}: field `env` must be a string (racetrack or minigrid)"))?
        .parse()
        .map_err(|e| anyhow!("{source}: field `env`: {e}"))?;
    for &(k, v) in esrl_stages::env_defaults(kind) {
        let (section, key) = k.split_once('.').map_or((None, k), |(s, k)| (Some(s), k));
        let present = match section {
            None => table.contains_key(key),
            Some(sec) => table.get(sec).and_then(|t| t.as_table()).is_some_and(|t| t.contains_key(key)),
        };
        if !present {
            set_dotted(table, k, v)?;
        }
    }
    Ok(())
}

/// Deserialises one part, naming the dotted field of a value of the wrong type.
fn part<T: serde::de::DeserializeOwned>(value: toml::Value, prefix: &str, source: &str) -> Result<T> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let message = e.into_inner().message().trim().to_string();
        let field = if path == "." { prefix.trim_end_matches('.').to_string() } else { format!("{prefix}{path}") };
        if field.is_empty() || message.contains("unknown field") {
            // The top level also takes the [stages] table, which is read on its own.
            let within = if prefix.is_empty() {
                ", or stages".to_string()
            } else {
                format!(" in [{}]", prefix.trim_end_matches('.'))
            };
            anyhow!("{source}: {message}{within}")
        } else {
            anyhow!("{source}: field `{field}`: {message}")
        }
    })
}

/// Deserialises a table without validating it: `[stages]` into the stages' settings, the
/// rest into the learners'.
pub fn to_config_unchecked(mut table: toml::Table, source: &str) -> Result<RunConfig> {
    let stages = match table.remove("stages") {
        None => StagesConfig::default(),
        Some(v @ toml::Value::Table(_)) => part(v, "stages.", source)?,
        Some(_) => bail!("{source}: `stages` must be a table ([stages])"),
    };
    let train: TrainConfig = part(toml::Value::Table(table), "", source)?;
    Ok(RunConfig { train, stages })
}

/// Deserialises and validates a table into a configuration; `source` names it in errors.
pub fn to_config(table: toml::Table, source: &str) -> Result<RunConfig> {
    let mut cfg = to_config_unchecked(table, source)?;
    cfg.apply_algo();
    cfg.validate().map_err(|e| anyhow!("{source}: {e}"))?;
    Ok(cfg)
}

/// Fields added after runs existed, with the value that runs written before them used. A
/// configuration esrl wrote (a run's config.toml, a checkpoint's copy) that lacks one meant
/// that value, not today's default.
const LEGACY_VALUES: [(&str, &str); 3] =
    [("stages.return_range", "\"bounds\""), ("dqn.dueling_streams", "\"shared\""), ("stages.clamp_each_run", "false")];

/// Gives a configuration esrl wrote before [`LEGACY_VALUES`] existed the values it meant;
/// also `dqn.per_beta_anneal`, which before it existed was on exactly when `dqn.per_beta0`
/// was positive.
fn apply_legacy_values(table: &mut toml::Table) -> Result<()> {
    let present = |table: &toml::Table, section: &str, key: &str| {
        table.get(section).and_then(|t| t.as_table()).is_some_and(|t| t.contains_key(key))
    };
    for (k, v) in LEGACY_VALUES {
        let (section, key) = k.split_once('.').expect("dotted");
        if !present(table, section, key) {
            set_dotted(table, k, v)?;
        }
    }
    if !present(table, "dqn", "per_beta_anneal") {
        let beta0 = table
            .get("dqn")
            .and_then(|t| t.get("per_beta0"))
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .unwrap_or(0.0);
        set_dotted(table, "dqn.per_beta_anneal", if beta0 > 0.0 { "true" } else { "false" })?;
        if !present(table, "dqn", "per_beta0") {
            set_dotted(table, "dqn.per_beta0", "0.0")?;
        }
    }
    Ok(())
}

/// A run directory's `config.toml`, validated, and its text.
pub fn read_run_config(dir: &Path) -> Result<(RunConfig, String)> {
    let path = dir.join("config.toml");
    if !path.exists() {
        bail!("{} is not a run directory (it has no config.toml)", dir.display());
    }
    let text = read_config_text(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut table = text.parse::<toml::Table>().map_err(|e| anyhow!("{}: {e}", path.display()))?;
    apply_legacy_values(&mut table)?;
    Ok((to_config(table, &path.display().to_string())?, text))
}

/// Whether the configuration text stored in a checkpoint is `cfg`: compared by value, so
/// edits to comments or layout of config.toml, or to the checkpoint frequency, do not matter.
pub fn same_values(cfg: &RunConfig, stored: &str) -> bool {
    let Ok(mut table) = stored.parse::<toml::Table>() else { return false };
    if apply_legacy_values(&mut table).is_err() {
        return false;
    }
    let Ok(mut old) = to_config_unchecked(table, "checkpoint") else { return false };
    old.apply_algo();
    let mut new = cfg.clone();
    for c in [&mut old.train, &mut new.train] {
        c.checkpoint_every = 0;
        c.checkpoint_minutes = 0.0;
        *c = c.without_unused();
    }
    old == new
}

/// The resolved configuration as TOML, with a header naming the esrl version, the
/// networks' arithmetic generation ([`arithmetic_marker`]) and the instruction set the
/// kernels dispatched to (every one gives the same bits; recorded for speed figures).
pub fn to_toml(cfg: &RunConfig) -> Result<String> {
    let body = toml::to_string_pretty(cfg).context("serialising the configuration")?;
    Ok(format!(
        "# esrl {} {} [kernels: {}] — resolved training configuration (every hyperparameter; edit and pass back as CONFIG)\n{body}",
        env!("CARGO_PKG_VERSION"),
        arithmetic_marker(),
        esrl_nn::isa()
    ))
}

/// `(network arithmetic N)`, as config.toml's header records it ([`esrl_nn::NUMERICS`]).
pub fn arithmetic_marker() -> String {
    format!("(network arithmetic {})", esrl_nn::NUMERICS)
}

/// A warning when a run's config.toml was written by esrl with other network arithmetic
/// (a header without the marker is generation 1): resumed from a checkpoint, the rest of the
/// run rounds differently from its start, so it is not the run either version trains alone.
pub fn arithmetic_warning(dir: &Path, text: &str) -> Option<String> {
    let header = text.lines().next().unwrap_or("");
    (!header.contains(&arithmetic_marker())).then(|| {
        format!(
            "warning: {} was begun by esrl with other network arithmetic than this esrl's {}; resuming from its checkpoint continues it, but not bit for bit as either version would train it from the start (train it again with --force for that)",
            dir.display(),
            arithmetic_marker()
        )
    })
}

/// The run configuration of `table` (a configuration file's table with the typed flags
/// already set) after the `--set` values `sets`, with the environment's defaults where the
/// user gave none and, without an explicit episode count, M = P + N·L of the stage schedule
/// (the paper's 110,000 for Racetrack, 40,000 for MiniGrid), so every variant, baselines
/// included, trains as long. `source` names the file (or "command line") in errors. Returns
/// the configuration and its config.toml text.
pub fn resolve(mut table: toml::Table, sets: &[String], source: &str) -> Result<(RunConfig, String)> {
    for s in sets {
        let (k, v) = split_set(s)?;
        set_dotted(&mut table, k, v)?;
    }
    apply_env_defaults(&mut table, source)?;
    if !table.contains_key("episodes") {
        let probe = to_config_unchecked(table.clone(), source)?;
        probe.stages.validate_schedule().map_err(|e| anyhow!("{source}: {e}"))?;
        let m = i64::try_from(probe.stages.total_episodes()).expect("bounded by validate_schedule");
        table.insert("episodes".into(), toml::Value::Integer(m));
    }
    let cfg = to_config(table, source)?;
    let text = to_toml(&cfg)?;
    Ok((cfg, text))
}

/// The dotted fields in which two configurations differ, the seed and checkpoint frequency
/// aside (and settings an algorithm never reads).
pub fn differing_fields(a: &RunConfig, b: &RunConfig) -> Vec<String> {
    fn flat(prefix: &str, v: &toml::Value, out: &mut std::collections::BTreeMap<String, String>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    flat(&format!("{prefix}{k}."), v, out);
                }
            }
            other => {
                out.insert(prefix.trim_end_matches('.').to_string(), other.to_string());
            }
        }
    }
    let (mut fa, mut fb) = (Default::default(), Default::default());
    // Settings an algorithm never reads do not make two runs differ.
    let (a, b) = (
        RunConfig { train: a.train.without_unused(), stages: a.stages.clone() },
        RunConfig { train: b.train.without_unused(), stages: b.stages.clone() },
    );
    flat("", &toml::Value::try_from(&a).unwrap_or(toml::Value::Table(Default::default())), &mut fa);
    flat("", &toml::Value::try_from(&b).unwrap_or(toml::Value::Table(Default::default())), &mut fb);
    let keys: std::collections::BTreeSet<&String> = fa.keys().chain(fb.keys()).collect();
    keys.into_iter()
        .filter(|k| !matches!(k.as_str(), "seed" | "checkpoint_every" | "checkpoint_minutes"))
        .filter(|k| fa.get(*k) != fb.get(*k))
        .cloned()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_begun_with_other_network_arithmetic_is_named_on_resume() {
        let text = to_toml(&RunConfig::default()).unwrap();
        let dir = Path::new("runs/x");
        assert_eq!(arithmetic_warning(dir, &text), None, "this esrl's own header");
        // The header esrl wrote before the marker existed (its own matrix product).
        let old = text.lines().skip(1).fold(
            "# esrl 0.1.0 — resolved training configuration (every hyperparameter; edit and pass back as CONFIG)"
                .to_string(),
            |acc, l| acc + "\n" + l,
        );
        let w = arithmetic_warning(dir, &old).expect("a warning");
        assert!(w.contains("runs/x") && w.contains("--force"), "{w}");
        assert!(same_values(&RunConfig::default(), &old), "the settings themselves still match");
    }

    #[test]
    fn set_overrides_nested_fields_and_errors_name_the_field() {
        let mut t = toml::Table::new();
        set_dotted(&mut t, "dqn.lr", "0.01").unwrap();
        set_dotted(&mut t, "map", "tiny").unwrap();
        set_dotted(&mut t, "algo", "a2c").unwrap();
        let cfg = to_config(t, "test").unwrap();
        assert_eq!(cfg.train.dqn.lr, 0.01);
        assert_eq!(cfg.train.map, "tiny");
        let mut t = toml::Table::new();
        set_dotted(&mut t, "dqn.tau", "2").unwrap();
        let e = to_config(t, "cfg.toml").unwrap_err().to_string();
        assert!(e.contains("cfg.toml") && e.contains("dqn.tau"), "{e}");
        let mut t = toml::Table::new();
        set_dotted(&mut t, "dqn.learning_rate", "2").unwrap();
        let e = to_config(t, "cfg.toml").unwrap_err().to_string();
        assert!(e.contains("learning_rate"), "{e}");
        for (k, v, field) in
            [("horizon", "-1", "horizon"), ("stages.method", "okamotoo", "stages.method"), ("env", "foo", "env")]
        {
            let mut t = toml::Table::new();
            set_dotted(&mut t, k, v).unwrap();
            let e = to_config(t, "cfg.toml").unwrap_err().to_string();
            assert!(e.contains(&format!("field `{field}`")), "{e}");
        }
    }

    #[test]
    fn resolved_config_round_trips_and_keeps_the_stages_table() {
        let mut cfg = RunConfig::default();
        cfg.stages.kind = esrl_stages::StageKind::Eid;
        cfg.stages.method = esrl_check::Method::ClopperPearson;
        cfg.train.episodes = cfg.stages.total_episodes();
        let text = to_toml(&cfg).unwrap();
        assert!(text.contains("[stages]\nkind = \"eid\""), "{text}");
        assert!(text.contains("method = \"clopper-pearson\""), "{text}");
        let back = to_config(text.parse().unwrap(), "x").unwrap();
        assert_eq!(back, cfg);
        assert!(same_values(&cfg, &text.replace("# esrl", "# edited comment, esrl")));
    }

    #[test]
    fn a_config_written_before_a_field_existed_keeps_the_value_it_meant() {
        // A run of an earlier esrl: no stages.return_range, clamp_each_run or dqn.dueling_streams;
        // a DQNPR run with per_beta0 = 0 written out and no per_beta_anneal.
        let mut old = RunConfig::default();
        old.train.algo = esrl_learn::Algo::Dqnpr;
        old.apply_algo();
        old.stages.return_range = esrl_stages::ReturnRange::Bounds;
        old.stages.clamp_each_run = false;
        old.train.dqn.per_beta0 = 0.0;
        old.train.dqn.per_beta_anneal = false;
        old.train.dqn.dueling_streams = esrl_learn::DuelingStreams::Shared;
        let text = to_toml(&old).unwrap();
        let stripped: String = text
            .lines()
            .filter(|l| {
                !["return_range", "clamp_each_run", "dueling_streams", "per_beta_anneal"]
                    .iter()
                    .any(|k| l.starts_with(k))
            })
            .map(|l| format!("{l}\n"))
            .collect();
        assert!(same_values(&old, &stripped), "legacy values apply to configs esrl wrote");
        assert!(!same_values(&RunConfig::default(), &stripped));
        let dir = std::env::temp_dir().join(format!("esrl-legacy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("config.toml"), &stripped).unwrap();
        assert_eq!(read_run_config(&dir).unwrap().0, old);
        std::fs::remove_dir_all(&dir).unwrap();
        // A user's own config file gets today's defaults.
        let cfg = to_config(toml::Table::new(), "x").unwrap();
        assert_eq!(cfg.stages.return_range, esrl_stages::ReturnRange::Rewards);
        assert!(cfg.stages.clamp_each_run);
        // Before per_beta_anneal existed a positive per_beta0 annealed.
        let mut annealed = old.clone();
        annealed.train.dqn.per_beta0 = 0.4;
        annealed.train.dqn.per_beta_anneal = true;
        let text = to_toml(&annealed).unwrap().replace("per_beta_anneal = true\n", "");
        assert!(same_values(&annealed, &text));
        // A plain DQN run trained the same way whatever its unused DQNPR settings say.
        let dqn = RunConfig::default();
        let text = to_toml(&dqn)
            .unwrap()
            .replace("per_beta0 = 0.5", "per_beta0 = 0.0")
            .replace("per_beta_anneal = false\n", "");
        assert!(same_values(&dqn, &text), "{text}");
    }
}
