//! `esrl sweep plan`: the runs a sweep file expands to, with a rough cost.

use super::*;

/// Rough single-core seconds per episode for `sweep plan`'s estimate: DQN and dueling DQN
/// on maze and DQN on zigzag from the full-schedule rates of the README's speed table
/// (2-core reference machine); DQNPR and A2C are rough guesses. Other maps differ with
/// their episode lengths.
fn seconds_per_episode(cfg: &RunConfig) -> f64 {
    use esrl_learn::Algo;
    let racetrack = cfg.train.env == esrl_env::EnvKind::Racetrack;
    match (racetrack, cfg.train.algo) {
        (true, Algo::Dqn) => 0.0024,
        (true, Algo::Dqnpr) => 0.0031,
        (true, Algo::Ddqn) => 0.0055,
        (true, Algo::A2c) => 0.0012,
        (false, Algo::A2c) => 0.006,
        (false, _) => 0.025,
    }
}

/// Seconds per evaluation stage (okamoto at the paper's ε on 2 cores; exact stages are
/// faster still).
fn seconds_per_stage(cfg: &RunConfig) -> f64 {
    if cfg.stages.kind == StageKind::None {
        0.0
    } else if cfg.train.env == esrl_env::EnvKind::Racetrack {
        2.5
    } else {
        3.0
    }
}

/// A run's estimated wall time on one core.
fn estimate(cfg: &RunConfig) -> f64 {
    cfg.train.episodes as f64 * seconds_per_episode(cfg)
        + cfg.stages.stage_points().len() as f64 * seconds_per_stage(cfg)
}

pub(super) fn plan_cmd(a: PlanArgs) -> Result<()> {
    let p = a.target.plan()?;
    let width = p.plan.runs.iter().map(|r| r.name.len()).max().unwrap_or(4).max(4);
    println!("{:>5}  {:<width$}  {:>9}  {:>12}  {:<8}", "index", "run", "episodes", "est. time", "state");
    let mut total = 0.0;
    for (i, (r, cfg)) in p.plan.runs.iter().zip(&p.configs).enumerate() {
        let est = estimate(cfg);
        total += est;
        println!(
            "{i:>5}  {:<width$}  {:>9}  {:>12}  {:<8}",
            r.name,
            r.episodes,
            human(est),
            p.status(i).map(|s| s.word()).unwrap_or("stale")
        );
    }
    let l = &p.left;
    println!(
        "\n{} runs in {}/runs/ (plan {}); left out: {} baseline duplicates (objective only with stages), {} EPR runs with A2C or DQNPR (EPR only with DQN and DDQN), {} by [[exclude]]",
        p.plan.runs.len(),
        p.dir.root().display(),
        p.plan.fingerprint,
        l.objective_without_stages,
        l.epr_algorithm,
        l.excluded
    );
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!(
        "estimated: {} on one core, about {} with `esrl sweep run` on this machine's {cores} cores (rough: from maze/zigzag rates; other maps differ)",
        human(total),
        human(total / cores as f64)
    );
    Ok(())
}
