//! Resolving a training configuration: defaults ← TOML file ← flags ← `--set key=value`,
//! with errors that name the file and the field.

use anyhow::{anyhow, bail, Context, Result};
use esrl_learn::TrainConfig;

/// Reads a TOML file into a table (empty when no file is given).
pub fn read_table(path: Option<&str>) -> Result<toml::Table> {
    let Some(path) = path else { return Ok(toml::Table::new()) };
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read config file {path}"))?;
    text.parse::<toml::Table>().map_err(|e| anyhow!("config file {path}: {e}"))
}

/// Sets `key` (dotted, e.g. `dqn.lr`) to `value`, parsed as a TOML value (a bare word
/// becomes a string).
pub fn set_dotted(table: &mut toml::Table, key: &str, value: &str) -> Result<()> {
    let parsed = format!("v = {value}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_string()));
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        bail!("--set {key}={value}: the key must be a dotted field name such as dqn.lr");
    }
    let mut t = table;
    for p in &parts[..parts.len() - 1] {
        t = t
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| anyhow!("--set {key}: `{p}` is a value, not a section"))?;
    }
    t.insert(parts[parts.len() - 1].to_string(), parsed);
    Ok(())
}

/// Fills in the settings in which the table's environment differs from the Racetrack
/// defaults (`esrl_learn::config::env_defaults`, e.g. MiniGrid's hidden layers and learning
/// rate), wherever the table does not set them.
pub fn apply_env_defaults(table: &mut toml::Table) -> Result<()> {
    let Some(env) = table.get("env").and_then(|v| v.as_str()).map(str::to_string) else {
        return Ok(());
    };
    for &(k, v) in esrl_learn::config::env_defaults(&env) {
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

/// Deserialises a table without validating it; a value of the wrong type is reported with
/// its dotted field name (`horizon`, `dqn.lr`).
pub fn to_config_unchecked(table: toml::Table, source: &str) -> Result<TrainConfig> {
    serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
        let path = e.path().to_string();
        let message = e.into_inner().message().trim().to_string();
        if path == "." || message.contains("unknown field") {
            anyhow!("{source}: {message}")
        } else {
            anyhow!("{source}: field `{path}`: {message}")
        }
    })
}

/// Deserialises and validates a table into a configuration; `source` names it in errors.
pub fn to_config(table: toml::Table, source: &str) -> Result<TrainConfig> {
    let mut cfg = to_config_unchecked(table, source)?;
    cfg.apply_algo();
    cfg.validate().map_err(|e| anyhow!("{source}: {e}"))?;
    Ok(cfg)
}

/// The resolved configuration as TOML, with a header naming the esrl version.
pub fn to_toml(cfg: &TrainConfig) -> Result<String> {
    let body = toml::to_string_pretty(cfg).context("serialising the configuration")?;
    Ok(format!(
        "# esrl {} — resolved training configuration (every hyperparameter; edit and pass back as CONFIG)\n{body}",
        env!("CARGO_PKG_VERSION")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_overrides_nested_fields_and_errors_name_the_field() {
        let mut t = toml::Table::new();
        set_dotted(&mut t, "dqn.lr", "0.01").unwrap();
        set_dotted(&mut t, "map", "tiny").unwrap();
        set_dotted(&mut t, "algo", "a2c").unwrap();
        let cfg = to_config(t, "test").unwrap();
        assert_eq!(cfg.dqn.lr, 0.01);
        assert_eq!(cfg.map, "tiny");
        let mut t = toml::Table::new();
        set_dotted(&mut t, "dqn.tau", "2").unwrap();
        let e = to_config(t, "cfg.toml").unwrap_err().to_string();
        assert!(e.contains("cfg.toml") && e.contains("dqn.tau"), "{e}");
        let mut t = toml::Table::new();
        set_dotted(&mut t, "dqn.learning_rate", "2").unwrap();
        let e = to_config(t, "cfg.toml").unwrap_err().to_string();
        assert!(e.contains("learning_rate"), "{e}");
    }

    #[test]
    fn resolved_config_round_trips() {
        let cfg = TrainConfig::default();
        let text = to_toml(&cfg).unwrap();
        let back = to_config(text.parse().unwrap(), "x").unwrap();
        assert_eq!(back, cfg);
    }
}
