//! `esrl bench`: throughput of the hot paths, measured on this machine, one core.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use esrl_env::{Environment, Purpose, Racetrack, Rng, RtState};
use std::hint::black_box;
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::Instant;

/// `esrl bench ...`
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Environment step and observation rates, and `esrl env transitions` through a pipe.
    Env(EnvBenchArgs),
    /// Network: DQN learning step, greedy action for one state, batched inference.
    Nn(NnBenchArgs),
    /// The whole DQN training loop on a map: environment steps per second.
    Train(TrainBenchArgs),
    /// Checking: simulation throughput on 1 and 2 threads, one evaluation stage, exact
    /// analysis, and runs needed by the sequential methods versus Okamoto.
    Check(CheckBenchArgs),
}

/// Arguments of `esrl bench check`.
#[derive(Args, Debug)]
pub struct CheckBenchArgs {
    /// racetrack, or minigrid (zig-zag, six obstacles).
    #[arg(long, default_value = "racetrack")]
    env: String,
    /// A trained policy (file or run directory) on the map; default: a random network
    /// (15-64-64-9 for Racetrack, 385-128-128-3 for MiniGrid).
    #[arg(long)]
    policy: Option<String>,
    /// Map.
    #[arg(long, default_value = "maze")]
    map: String,
}

/// Arguments of `esrl bench nn`.
#[derive(Args, Debug)]
pub struct NnBenchArgs {
    /// Hidden layer sizes.
    #[arg(long, value_delimiter = ',', default_value = "64,64")]
    hidden: Vec<usize>,
    /// Input size (15: Racetrack).
    #[arg(long, default_value_t = 15)]
    input: usize,
    /// Output size (9: Racetrack).
    #[arg(long, default_value_t = 9)]
    output: usize,
    /// Learning steps to time.
    #[arg(long, default_value_t = 20_000)]
    steps: usize,
}

/// Arguments of `esrl bench train`.
#[derive(Args, Debug)]
pub struct TrainBenchArgs {
    /// racetrack, or minigrid (zig-zag, six obstacles, 385-128-128-3 with lr 1e-4 as in the
    /// paper).
    #[arg(long, default_value = "racetrack")]
    env: String,
    /// Map (Racetrack).
    #[arg(long, default_value = "maze")]
    map: String,
    /// Algorithm.
    #[arg(long, default_value = "dqn")]
    algo: String,
    /// Episodes to time.
    #[arg(long, default_value_t = 3000)]
    episodes: u64,
}

/// Arguments of `esrl bench env`.
#[derive(Args, Debug)]
pub struct EnvBenchArgs {
    /// racetrack or minigrid (the zig-zag layout with six obstacles).
    #[arg(long, default_value = "racetrack")]
    env: String,
    /// Map to measure on.
    #[arg(long, default_value = "maze")]
    map: String,
    /// Steps (and observations) to time.
    #[arg(long, default_value_t = 50_000_000)]
    steps: u64,
    /// Queries sent through the `esrl env transitions` pipe.
    #[arg(long, default_value_t = 2_000_000)]
    queries: u64,
}

/// `esrl bench ...`.
pub fn run(c: BenchCommand) -> Result<()> {
    match c {
        BenchCommand::Env(a) => bench_env(a),
        BenchCommand::Nn(a) => bench_nn(a),
        BenchCommand::Train(a) => bench_train(a),
        BenchCommand::Check(a) => bench_check(a),
    }
}

/// Steps per second with random actions, restarting from a random region at the end of an
/// episode or at T.
fn step_rate<E: Environment>(env: &E, steps: u64) -> f64 {
    let horizon = env.task_defaults().horizon;
    let mut env_rng = Rng::stream(1, Purpose::Environment, 0, 0);
    let mut act_rng = Rng::stream(1, Purpose::Exploration, 0, 0);
    let mut s = env.sample_initial(0, &mut env_rng);
    let mut t = 0;
    let start = Instant::now();
    for _ in 0..steps {
        let tr = env.step(&s, act_rng.index(env.n_actions()), &mut env_rng);
        t += 1;
        if tr.status.is_terminal() || t == horizon {
            s = env.sample_initial(act_rng.index(env.n_regions()), &mut env_rng);
            t = 0;
        } else {
            s = tr.state;
        }
    }
    steps as f64 / start.elapsed().as_secs_f64()
}

fn bench_env(a: EnvBenchArgs) -> Result<()> {
    if a.env == "minigrid" {
        let g = esrl_env::MiniGrid::load(None, 6)?;
        println!(
            "MiniGrid step (zig-zag, 6 obstacles, random actions): {:.2} M steps/s",
            step_rate(&g, a.steps / 5) / 1e6
        );
        for n in [0, 3] {
            let g = esrl_env::MiniGrid::load(None, n)?;
            println!("  for scale, with {n} obstacles: {:.2} M steps/s", step_rate(&g, a.steps / 10) / 1e6);
        }
        let s = g.sample_initial(0, &mut Rng::seed_from_u64(1));
        let mut obs = vec![0f32; g.obs_len()];
        let n = a.steps / 10;
        let t0 = Instant::now();
        for _ in 0..n {
            g.observe(black_box(&s), &mut obs);
            black_box(&obs);
        }
        println!("MiniGrid observe (385 numbers): {:.1} M/s", n as f64 / t0.elapsed().as_secs_f64() / 1e6);
        return Ok(());
    }
    let t = Racetrack::load(&a.map, None)?;
    let horizon = t.task_defaults().horizon;
    // Step: random actions, restart from a uniformly random region on termination or at T.
    let mut env_rng = Rng::stream(1, Purpose::Environment, 0, 0);
    let mut act_rng = Rng::stream(1, Purpose::Exploration, 0, 0);
    let mut s = t.sample_initial(0, &mut env_rng);
    let mut steps_in_episode = 0;
    let mut terminal = 0u64;
    let start = Instant::now();
    for _ in 0..a.steps {
        let tr = t.step(&s, act_rng.index(9), &mut env_rng);
        steps_in_episode += 1;
        if tr.status.is_terminal() || steps_in_episode == horizon {
            terminal += tr.status.is_terminal() as u64;
            s = t.sample_initial(act_rng.index(t.n_regions()), &mut env_rng);
            steps_in_episode = 0;
        } else {
            s = tr.state;
        }
    }
    let dt = start.elapsed().as_secs_f64();
    black_box(terminal);
    println!("step (random actions, {}): {:.1} M steps/s", a.map, a.steps as f64 / dt / 1e6);

    // Observe: states of every region at varied velocities.
    let states: Vec<RtState> = t
        .region_cells()
        .iter()
        .enumerate()
        .map(|(k, &(x, y))| RtState { x: x as i16, y: y as i16, vx: (k % 5) as i16 - 2, vy: (k % 3) as i16 - 1 })
        .collect();
    let mut obs = [0f32; 15];
    let start = Instant::now();
    for i in 0..a.steps {
        t.observe(black_box(&states[i as usize % states.len()]), &mut obs);
        black_box(&obs);
    }
    let dt = start.elapsed().as_secs_f64();
    println!("observe: {:.1} M observations/s", a.steps as f64 / dt / 1e6);

    // The JSON-lines service, through a real pipe.
    let exe = std::env::current_exe().context("cannot find the esrl executable")?;
    let mut child = Command::new(exe)
        .args(["env", "transitions", "--map", &a.map])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .context("cannot start `esrl env transitions`")?;
    let mut stdin = child.stdin.take().context("no stdin")?;
    let stdout = child.stdout.take().context("no stdout")?;
    let cells = t.region_cells().to_vec();
    let n = a.queries;
    let start = Instant::now();
    let writer = std::thread::spawn(move || -> std::io::Result<()> {
        let mut w = std::io::BufWriter::with_capacity(1 << 16, &mut stdin);
        for i in 0..n {
            let (x, y) = cells[i as usize % cells.len()];
            writeln!(
                w,
                "{{\"state\":[{},{},{},{}],\"action\":{}}}",
                x,
                y,
                (i % 3) as i64 - 1,
                (i % 5) as i64 - 2,
                i % 9
            )?;
        }
        w.flush()
    });
    let mut lines = 0u64;
    let mut errors = 0u64;
    for line in BufReader::with_capacity(1 << 16, stdout).lines() {
        let line = line?;
        errors += line.starts_with("{\"error\"") as u64;
        lines += 1;
    }
    let dt = start.elapsed().as_secs_f64();
    writer.join().expect("writer thread")?;
    child.wait()?;
    anyhow::ensure!(lines == n && errors == 0, "pipe answered {lines} lines ({errors} errors) to {n} queries");
    println!("env transitions through a pipe: {:.0} k queries/s ({n} queries)", n as f64 / dt / 1e3);
    Ok(())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn bench_nn(a: NnBenchArgs) -> Result<()> {
    use esrl_nn::{Adam, Head, Mlp, MlpSpec, Scratch, Workspace};
    let spec = MlpSpec { input: a.input, hidden: a.hidden.clone(), output: a.output, head: Head::Linear };
    let mut rng = Rng::stream(1, Purpose::Other, 0, 0);
    let mut online = Mlp::new(spec.clone(), &mut rng);
    let mut target = online.clone();
    let mut adam = Adam::new(online.params.len(), 8e-4);
    let b = 64;
    let pool = 4096;
    let xs: Vec<f32> = (0..pool * a.input).map(|_| (rng.uniform() * 20.0) as f32).collect();
    let (mut ws_o, mut ws_t) = (Workspace::default(), Workspace::default());
    let mut grads = vec![0.0; online.params.len()];
    let mut obs_s = vec![0.0; b * a.input];
    let mut obs_s2 = vec![0.0; b * a.input];
    let mut d_out = vec![0.0; b * a.output];
    let mut times = Vec::with_capacity(a.steps);
    for step in 0..a.steps + 200 {
        let t0 = Instant::now();
        // Inputs copied in from host slices every step, as in nn-backend.md's protocol.
        for k in 0..b {
            let i = rng.index(pool);
            let j = rng.index(pool);
            obs_s[k * a.input..(k + 1) * a.input].copy_from_slice(&xs[i * a.input..(i + 1) * a.input]);
            obs_s2[k * a.input..(k + 1) * a.input].copy_from_slice(&xs[j * a.input..(j + 1) * a.input]);
        }
        let qn = target.forward(&obs_s2, b, &mut ws_t);
        let y: Vec<f32> =
            qn.chunks_exact(a.output).map(|r| 0.99 * r.iter().copied().fold(f32::MIN, f32::max)).collect();
        let q = online.forward(&obs_s, b, &mut ws_o);
        d_out.fill(0.0);
        for k in 0..b {
            let act = k % a.output;
            d_out[k * a.output + act] = -2.0 * (y[k] - q[k * a.output + act]) / b as f32;
        }
        online.backward(&mut ws_o, &d_out, &mut grads);
        adam.step(&mut online.params, &grads);
        target.soft_update_from(&online, 0.001);
        if step >= 200 {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    println!("network {}: DQN learning step (batch 64): median {:.1} µs", spec.describe(), median(times) * 1e6);
    let mut sc = Scratch::default();
    let n = 200_000;
    let mut times = Vec::with_capacity(n);
    let mut acc = 0usize;
    for i in 0..n {
        let x = &xs[(i % pool) * a.input..(i % pool + 1) * a.input];
        let t0 = Instant::now();
        acc += online.argmax_one(black_box(x), &mut sc);
        times.push(t0.elapsed().as_secs_f64());
    }
    black_box(acc);
    println!("greedy action, one state: median {:.2} µs", median(times) * 1e6);
    let batch = 1024;
    let reps = 2000;
    let mut ws = Workspace::default();
    let t0 = Instant::now();
    for r in 0..reps {
        let off = (r % (pool / batch)) * batch * a.input;
        black_box(online.forward(&xs[off..off + batch * a.input], batch, &mut ws));
    }
    let dt = t0.elapsed().as_secs_f64();
    println!("batched inference (batch {batch}): {:.2} M states/s", (reps * batch) as f64 / dt / 1e6);
    Ok(())
}

fn bench_train(a: TrainBenchArgs) -> Result<()> {
    use esrl_learn::{Algo, TrainConfig};
    let algo = match a.algo.as_str() {
        "dqn" => Algo::Dqn,
        "dqnpr" => Algo::Dqnpr,
        "ddqn" => Algo::Ddqn,
        "a2c" => Algo::A2c,
        other => anyhow::bail!("unknown algorithm {other} (dqn, dqnpr, ddqn, a2c)"),
    };
    let mut cfg = TrainConfig { map: a.map.clone(), algo, episodes: a.episodes, ..TrainConfig::default() };
    cfg.apply_algo();
    let (steps, dt, on) = match a.env.as_str() {
        "racetrack" => {
            let env = Racetrack::load(&a.map, None)?;
            let (steps, dt) = time_training(&env, &cfg);
            (steps, dt, a.map.clone())
        }
        "minigrid" => {
            let env = esrl_env::MiniGrid::load(None, 6)?;
            let mut table = toml::Table::new();
            for (k, v) in [
                ("env", "\"minigrid\""),
                ("algo", &format!("{:?}", algo.as_str())),
                ("episodes", &a.episodes.to_string()),
            ] {
                crate::runconfig::set_dotted(&mut table, k, v)?;
            }
            crate::runconfig::apply_env_defaults(&mut table)?;
            cfg = crate::runconfig::to_config(table, "bench train --env minigrid")?;
            let (steps, dt) = time_training(&env, &cfg);
            (steps, dt, "minigrid zig-zag".into())
        }
        other => anyhow::bail!("--env {other}: expected racetrack or minigrid"),
    };
    println!(
        "training loop {} on {} ({} episodes, {} steps, one learning step per step): {:.0} steps/s",
        algo.paper_name(),
        on,
        a.episodes,
        steps,
        steps as f64 / dt
    );
    let bytes = match a.env.as_str() {
        "minigrid" => esrl_learn::replay::ReplayBuffer::<esrl_env::MgState>::bytes_per_transition(),
        _ => esrl_learn::replay::ReplayBuffer::<RtState>::bytes_per_transition(),
    };
    println!("replay memory: {bytes} bytes per stored transition");
    Ok(())
}

/// Runs `cfg.episodes` training episodes; returns (environment steps, seconds).
fn time_training<E: Environment>(env: &E, cfg: &esrl_learn::TrainConfig) -> (u64, f64) {
    let mut t = esrl_learn::Trainer::new(env, cfg);
    let t0 = Instant::now();
    let mut steps = 0u64;
    while t.episode < cfg.episodes {
        steps += t.run_episode().stats.steps as u64;
    }
    (steps, t0.elapsed().as_secs_f64())
}

fn bench_check(a: CheckBenchArgs) -> Result<()> {
    use esrl_check::{check_exact, CheckTask, Property};
    use esrl_nn::{ActionRule, Head, Mlp, MlpSpec, Policy};
    let random = |input: usize, hidden: usize, output: usize| Policy {
        net: Mlp::new(
            MlpSpec { input, hidden: vec![hidden, hidden], output, head: Head::Linear },
            &mut Rng::stream(1, Purpose::Other, 0, 0),
        ),
        rule: ActionRule::Greedy,
    };
    match a.env.as_str() {
        "minigrid" => {
            let env = esrl_env::MiniGrid::load(None, 6)?;
            let policy = match &a.policy {
                Some(p) => crate::policyarg::load_policy(p, None, None, false)?.policy,
                None => random(env.obs_len(), 128, 3),
            };
            stage_and_sequential(&env, &policy, 0.05)
        }
        "racetrack" => {
            let env = Racetrack::load(&a.map, None)?;
            let policy = match &a.policy {
                Some(p) => crate::policyarg::load_policy(p, Some(&a.map), None, false)?.policy,
                None => random(15, 64, 9),
            };
            stage_and_sequential(&env, &policy, 1.0)?;
            let t0 = Instant::now();
            let task =
                CheckTask::exact(vec![Property::Goal, Property::Return], (0..env.n_regions()).collect(), 100, 0.99);
            let (_, size) = check_exact(&env, &policy, &task)?;
            println!(
                "exact analysis, all {} start cells, both properties: {:.1} ms ({} states, {} transitions)",
                env.n_regions(),
                t0.elapsed().as_secs_f64() * 1e3,
                size.states,
                size.transitions
            );
            Ok(())
        }
        other => anyhow::bail!("--env {other}: expected racetrack or minigrid"),
    }
}

/// One paper stage (okamoto 0.05/0.05, goal, all regions) on 1 and 2 threads, then the runs
/// the sequential methods need against Okamoto's (returns at half-width `eps_return`, on
/// every 10th region).
fn stage_and_sequential<E: Environment>(env: &E, policy: &esrl_nn::Policy, eps_return: f64) -> Result<()> {
    use esrl_check::{check_statistical, CheckTask, Method, Property};
    let all: Vec<usize> = (0..env.n_regions()).collect();
    let (horizon, gamma) = (env.task_defaults().horizon, env.task_defaults().gamma);
    let task = |method, eps: f64, props: Vec<Property>| CheckTask {
        properties: props,
        regions: all.clone(),
        method,
        eps_goal: eps,
        eps_return,
        kappa: 0.05,
        simultaneous: false,
        seed: 1,
        horizon,
        gamma,
    };
    let stage = task(Method::Okamoto, 0.05, vec![Property::Goal]);
    let steps = stage_steps(env, policy, &all);
    let mut one = 0.0;
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
        let t0 = Instant::now();
        let res = pool.install(|| check_statistical(env, policy, &stage, &|| {}))?;
        let dt = t0.elapsed().as_secs_f64();
        let runs: u64 = res.iter().map(|r| r.goal.as_ref().map_or(0, |e| e.runs)).sum();
        let rate = steps as f64 / dt;
        if threads == 1 {
            one = rate;
        }
        println!(
            "evaluation stage ({} regions, {}, okamoto eps 0.05 kappa 0.05, goal; {runs} runs, {steps} steps) on {threads} thread(s): {dt:.2} s = {:.2} M steps/s{}",
            all.len(),
            policy.net.spec().describe(),
            rate / 1e6,
            if threads > 1 { format!(" ({:.2}x one thread)", rate / one) } else { String::new() }
        );
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build()?;
    let bounds = env.rewards().return_bounds(gamma, horizon);
    let every_tenth: Vec<usize> = all.iter().copied().step_by(10).collect();
    for (eps, prop, regions) in
        [(0.05, Property::Goal, &all), (0.01, Property::Goal, &all), (eps_return, Property::Return, &every_tenth)]
    {
        let mut t = task(Method::Okamoto, eps, vec![prop]);
        t.regions = regions.clone();
        let range = if prop == Property::Goal { 1.0 } else { bounds.1 - bounds.0 };
        let okamoto = esrl_check::stats::okamoto_runs(eps, 0.05, range) * regions.len() as u64;
        t.method = if prop == Property::Goal { Method::ClopperPearson } else { Method::Bernstein };
        let t0 = Instant::now();
        let r = pool.install(|| check_statistical(env, policy, &t, &|| {}))?;
        let seq: u64 = r.iter().map(|r| r.goal.as_ref().or(r.ret.as_ref()).map_or(0, |e| e.runs)).sum();
        let label = format!(
            "{}, eps {eps}, {}",
            if prop == Property::Goal { "goal" } else { "return" },
            if regions.len() == all.len() { "all regions" } else { "every 10th region" }
        );
        println!(
            "runs, {label}: okamoto {okamoto}, sequential {} {seq} (ratio {:.3}; {:.1} s)",
            t.method.as_str(),
            seq as f64 / okamoto as f64,
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// Simulated steps of one Okamoto stage (738 runs per region), counted single-threaded.
fn stage_steps<E: Environment>(env: &E, policy: &esrl_nn::Policy, all: &[usize]) -> u64 {
    let (horizon, gamma) = (env.task_defaults().horizon, env.task_defaults().gamma);
    let mut steps = 0u64;
    let mut buf = esrl_check::sim::SimBuffers::default();
    let mut out = Vec::new();
    for &r in all {
        esrl_check::sim::simulate(env, policy, r, 1, horizon, gamma, 0, 738, &mut buf, &mut out);
        steps += out.iter().map(|o| o.steps as u64).sum::<u64>();
    }
    steps
}
