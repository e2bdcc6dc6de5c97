//! A baseline's learning curve at its stage variants' stage points. A run without stages
//! has no stage evaluations, so `reproduce` checks the policy snapshots training wrote
//! (`checkpoints/policy-EPISODE.safetensors`) at the episodes where its variants were
//! evaluated, and checks each as a stage checks its variant: the stages' method, ε and κ,
//! and for the return each run's return clamped to the normalisation interval before it is
//! averaged (`stages.clamp_each_run`). Each snapshot gives mean E for both objectives, so the
//! curves of a variant and of its baseline are one estimator on one scale. (An exact check
//! would not be: it gives the clamped mean, not the mean of clamped runs, which on Maze lies
//! up to 0.04 lower in E.)
//! The values are kept in the run directory (`baseline-curve.csv`, with the hash of every
//! snapshot), so archives carry them and a report written from an archive without the
//! snapshots draws them too.

use crate::observe::Observer;
use anyhow::{anyhow, Context, Result};
use esrl_check::{CheckTask, Method, Property, RegionResult};
use esrl_env::{with_env, with_finite_env, AnyEnv, Environment, Purpose, Rng};
use esrl_nn::Policy;
use esrl_report::reproduce::CurvePoint;
use esrl_stages::{evaluation_values, RunConfig};
use std::path::Path;

/// The file in a baseline's run directory.
pub const CURVE_FILE: &str = "baseline-curve.csv";

const HEADER: &str =
    "episode,snapshot_hash,method,mean_e_goal,mean_e_goal_selected,mean_e_return,mean_e_return_selected";

/// The episodes a baseline is evaluated at: its configuration's stage schedule (P, P + L,
/// ..., N points), as its stage variants' stages are.
pub fn curve_points(cfg: &RunConfig) -> Vec<u64> {
    let st = &cfg.stages;
    // Episode 0 has no snapshot (training writes them after an episode).
    (0..st.count).map(|k| st.pretrain + k * st.interval).filter(|&e| e > 0).collect()
}

/// The curve of the baseline run in `dir` (config `cfg`, environment `env`): read from its
/// file where each row still matches its snapshot (or the snapshot is gone), computed and
/// written again otherwise. A point whose snapshot and row are both missing is left out,
/// with a note.
pub fn baseline_curve(dir: &Path, cfg: &RunConfig, env: &AnyEnv, observer: &dyn Observer) -> Result<Vec<CurvePoint>> {
    let file = dir.join(CURVE_FILE);
    // A cache: a damaged file counts as none (its points are computed again from the
    // snapshots, and where a snapshot is gone too, the point is left out with a note). The
    // run itself stays in the report either way.
    let cached = match std::fs::read_to_string(&file).map(|text| parse(&text)) {
        Ok(Ok(rows)) => rows,
        Ok(Err(e)) => {
            observer
                .note(&format!("note: {}: {e:#}; its values are computed again where snapshots allow", file.display()));
            Vec::new()
        }
        Err(_) => Vec::new(),
    };
    let st = &cfg.stages;
    // A row counts for the snapshot it was made of, by the stages' method it was made with.
    let method = format!("{} eps {} kappa {}", st.method.as_str(), st.eps, st.kappa);
    let mut rows = Vec::new();
    let mut changed = false;
    let mut missing = Vec::new();
    for episode in curve_points(cfg) {
        let snapshot = dir.join("checkpoints").join(format!("policy-{episode:07}.safetensors"));
        let old = cached.iter().find(|(p, _, _)| p.episode == episode);
        let bytes = match esrl_env::files::read_limited(&snapshot, crate::subject::MAX_POLICY_BYTES, "policy file") {
            Ok(b) => b,
            Err(_) => {
                // Kept only if made by the stages' method as it is now.
                match old.filter(|(_, _, m)| *m == method) {
                    Some(row) => rows.push(row.clone()),
                    None => missing.push(episode.to_string()),
                }
                continue;
            }
        };
        let hash = esrl_report::results::policy_hash(&bytes);
        if let Some(row) = old.filter(|(_, h, m)| *h == hash && *m == method) {
            rows.push(row.clone());
            continue;
        }
        let (net, meta) =
            esrl_nn::from_safetensors(&bytes).with_context(|| format!("policy file {}", snapshot.display()))?;
        let rule =
            esrl_learn::stated_action_rule(&meta).map_err(|e| anyhow!("policy file {}: {e}", snapshot.display()))?;
        let policy = Policy { net, rule };
        let point = evaluate(env, cfg, &policy, episode)
            .with_context(|| format!("evaluating the snapshot {} for the baseline's curve", snapshot.display()))?;
        rows.push((point, hash, method.clone()));
        changed = true;
    }
    if !missing.is_empty() {
        observer.note(&format!(
            "note: {} has neither a policy snapshot nor a value in {CURVE_FILE} at episode {}; its baseline curve leaves {} out",
            dir.display(),
            missing.join(", "),
            if missing.len() == 1 { "it" } else { "them" }
        ));
    }
    if changed || rows.len() != cached.len() {
        esrl_report::write_atomic(&file, render(&rows).as_bytes())
            .with_context(|| format!("cannot write {}", file.display()))?;
    }
    Ok(rows.into_iter().map(|(p, _, _)| p).collect())
}

/// Mean E of `policy` for both objectives, over all regions and the selected ones.
fn evaluate(env: &AnyEnv, cfg: &RunConfig, policy: &Policy, episode: u64) -> Result<CurvePoint> {
    let (horizon, gamma, st) = (cfg.train.horizon, cfg.train.gamma, &cfg.stages);
    let (range, regions, selected) = with_env!(env, e => (
        st.return_range.interval(e.rewards(), gamma, horizon),
        e.n_regions(),
        e.selected().to_vec()
    ));
    // The task of a stage (`esrl_stages::stage_task`), for both objectives at once.
    let task = CheckTask {
        properties: vec![Property::Goal, Property::Return],
        regions: (0..regions).collect(),
        method: st.method,
        eps_goal: st.eps,
        eps_return: st.eps * (range.1 - range.0),
        kappa: st.kappa,
        simultaneous: false,
        // Its own stream: the stages' evaluations draw theirs by stage index.
        seed: Rng::stream(cfg.train.seed, Purpose::Evaluation, u64::MAX - 1, episode).next_u64(),
        horizon,
        gamma,
        clamp_return: st.clamp_each_run.then_some(range),
    };
    let results: Vec<RegionResult> = if st.method == Method::Exact {
        with_finite_env!(env, e => esrl_check::check_exact(e, policy, &task)?.0, _ => {
            return Err(anyhow!("exact stages need a finite environment"))
        })
    } else {
        with_env!(env, e => esrl_check::check_statistical(e, policy, &task, &|| {})?)
    };
    let mean = |v: &[f64], only: bool| {
        let picked: Vec<f64> = v.iter().zip(&selected).filter(|(_, &s)| !only || s).map(|(x, _)| *x).collect();
        // No selected regions: no value, as the stage files have it.
        if picked.is_empty() {
            f64::NAN
        } else {
            picked.iter().sum::<f64>() / picked.len() as f64
        }
    };
    let goal = evaluation_values(&results, Property::Goal, range);
    let ret = evaluation_values(&results, Property::Return, range);
    let point = CurvePoint {
        episode,
        goal: mean(&goal, false),
        goal_selected: mean(&goal, true),
        ret: mean(&ret, false),
        ret_selected: mean(&ret, true),
    };
    Ok(point)
}

fn render(rows: &[(CurvePoint, String, String)]) -> String {
    let mut s = format!("{HEADER}\n");
    for (p, hash, method) in rows {
        s.push_str(&format!(
            "{},{hash},{method},{},{},{},{}\n",
            p.episode, p.goal, p.goal_selected, p.ret, p.ret_selected
        ));
    }
    s
}

fn parse(text: &str) -> Result<Vec<(CurvePoint, String, String)>> {
    let mut lines = text.lines();
    if lines.next() != Some(HEADER) {
        return Err(anyhow!("the first line is not `{HEADER}`"));
    }
    lines
        .enumerate()
        .map(|(i, line)| {
            let f: Vec<&str> = line.split(',').collect();
            let num = |k: usize| -> Result<f64> {
                f[k].parse::<f64>().map_err(|_| anyhow!("line {}: `{}` is not a number", i + 2, f[k]))
            };
            if f.len() != 7 {
                return Err(anyhow!("line {}: {} fields, not 7", i + 2, f.len()));
            }
            let episode = f[0].parse::<u64>().map_err(|_| anyhow!("line {}: `{}` is not an episode", i + 2, f[0]))?;
            let point =
                CurvePoint { episode, goal: num(3)?, goal_selected: num(4)?, ret: num(5)?, ret_selected: num(6)? };
            Ok((point, f[1].to_string(), f[2].to_string()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_file_reads_back_what_it_wrote_and_refuses_damage() {
        let rows = vec![(
            CurvePoint { episode: 10000, goal: 0.25, goal_selected: 0.125, ret: 0.5, ret_selected: 0.0625 },
            "ab12".to_string(),
            "exact".to_string(),
        )];
        let back = parse(&render(&rows)).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!((back[0].0.episode, back[0].0.goal_selected, back[0].1.as_str()), (10000, 0.125, "ab12"));
        assert!(parse("episode\n").unwrap_err().to_string().contains("first line"));
        let torn = format!("{HEADER}\n10000,ab12,exact,0.25\n");
        assert!(parse(&torn).unwrap_err().to_string().contains("line 2"));
    }
}
