//! `esrl bench`'s measurements: throughput of the hot paths on this machine, one core,
//! written as report lines to a sink (the command line's standard output).

use anyhow::{Context, Result};
use esrl_env::{with_env, AnyEnv, Environment, Purpose, Racetrack, Rng, RtState};
use esrl_learn::Algo;
use std::hint::black_box;
use std::io::{BufRead, BufReader, Write};
use std::process::Stdio;
use std::time::Instant;

/// Wall time of `esrl sweep run` of the same sweep of `runs` DQN runs on `map`, serially
/// (`--jobs 1`) and on every core, each into a fresh directory.
pub fn sweep(runs: u64, map: &str, episodes: u64, out: &mut dyn Write) -> Result<()> {
    if runs == 0 || episodes == 0 {
        anyhow::bail!("--runs and --episodes must be at least 1");
    }
    let root = std::env::temp_dir().join(format!("esrl-bench-sweep-{}", std::process::id()));
    std::fs::create_dir_all(&root).with_context(|| format!("cannot create {}", root.display()))?;
    let file = root.join("bench.toml");
    let map_value = toml::Value::String(map.to_string());
    std::fs::write(
        &file,
        format!("[fixed]\nepisodes = {episodes}\nmap = {map_value}\n[axes]\nseed = {{ from = 1, to = {runs} }}\n"),
    )
    .with_context(|| format!("cannot write {}", file.display()))?;
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let mut times = Vec::new();
    for jobs in [1, cores] {
        let dir = root.join(format!("jobs{jobs}"));
        let t = Instant::now();
        let status = crate::process::self_command()?
            .args(["sweep", "run"])
            .arg(&file)
            .arg("--out")
            .arg(&dir)
            .args(["--jobs", &jobs.to_string(), "--quiet"])
            .stderr(Stdio::null())
            .status()
            .context("cannot start esrl sweep run")?;
        if !status.success() {
            anyhow::bail!("esrl sweep run --jobs {jobs} failed; run it by hand: esrl sweep run {}", file.display());
        }
        times.push(t.elapsed().as_secs_f64());
        writeln!(
            out,
            "sweep of {} DQN runs on {} ({} episodes each), --jobs {jobs}: {:.2} s",
            runs,
            map,
            episodes,
            times[times.len() - 1]
        )?;
    }
    writeln!(out, "ratio, {cores} jobs / 1 job: {:.3} (ideal {:.3})", times[1] / times[0], 1.0 / cores as f64)?;
    let _ = std::fs::remove_dir_all(&root);
    Ok(())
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

/// Environment step and observation rates, and `esrl env transitions` through a pipe
/// (`queries` lines; Racetrack).
pub fn env(env: AnyEnv, steps: u64, queries: u64, out: &mut dyn Write) -> Result<()> {
    let t = match env {
        AnyEnv::Racetrack(t) => t,
        AnyEnv::MiniGrid(g) => return minigrid_env(&g, steps, out),
    };
    let map = t.map_name().to_string();
    racetrack_env(&t, &map, steps, queries, out)
}

fn minigrid_env(g: &esrl_env::MiniGrid, steps: u64, out: &mut dyn Write) -> Result<()> {
    {
        let a_steps = steps;
        writeln!(
            out,
            "MiniGrid step ({}, random actions): {:.2} M steps/s",
            g.name(),
            step_rate(g, a_steps / 5) / 1e6
        )?;
        for n in [0, 3] {
            let g = esrl_env::MiniGrid::load(None, n)?;
            writeln!(out, "  for scale, with {n} obstacles: {:.2} M steps/s", step_rate(&g, a_steps / 10) / 1e6)?;
        }
        let s = g.sample_initial(0, &mut Rng::seed_from_u64(1));
        let mut obs = vec![0f32; g.obs_len()];
        let n = a_steps / 10;
        let t0 = Instant::now();
        for _ in 0..n {
            g.observe(black_box(&s), &mut obs);
            black_box(&obs);
        }
        writeln!(out, "MiniGrid observe (385 numbers): {:.1} M/s", n as f64 / t0.elapsed().as_secs_f64() / 1e6)?;
    }
    Ok(())
}

fn racetrack_env(t: &Racetrack, map: &str, steps: u64, queries: u64, out: &mut dyn Write) -> Result<()> {
    let a = (map, steps, queries);
    let horizon = t.task_defaults().horizon;
    // Step: random actions, restart from a uniformly random region on termination or at T.
    let mut env_rng = Rng::stream(1, Purpose::Environment, 0, 0);
    let mut act_rng = Rng::stream(1, Purpose::Exploration, 0, 0);
    let mut s = t.sample_initial(0, &mut env_rng);
    let mut steps_in_episode = 0;
    let mut terminal = 0u64;
    let start = Instant::now();
    for _ in 0..a.1 {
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
    writeln!(out, "step (random actions, {}): {:.1} M steps/s", a.0, a.1 as f64 / dt / 1e6)?;

    // Observe: states of every region at varied velocities.
    let states: Vec<RtState> = t
        .region_cells()
        .iter()
        .enumerate()
        .map(|(k, &(x, y))| RtState { x: x as i16, y: y as i16, vx: (k % 5) as i16 - 2, vy: (k % 3) as i16 - 1 })
        .collect();
    let mut obs = [0f32; 15];
    let start = Instant::now();
    for i in 0..a.1 {
        t.observe(black_box(&states[i as usize % states.len()]), &mut obs);
        black_box(&obs);
    }
    let dt = start.elapsed().as_secs_f64();
    writeln!(out, "observe: {:.1} M observations/s", a.1 as f64 / dt / 1e6)?;

    // The JSON-lines service, through a real pipe.
    let mut child = crate::process::self_command()?
        .args(["env", "transitions", "--map", a.0])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .context("cannot start `esrl env transitions`")?;
    let mut stdin = child.stdin.take().context("no stdin")?;
    let stdout = child.stdout.take().context("no stdout")?;
    let cells = t.region_cells().to_vec();
    let n = a.2;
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
    writeln!(out, "env transitions through a pipe: {:.0} k queries/s ({n} queries)", n as f64 / dt / 1e3)?;
    Ok(())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The network: the DQN learning step, the matrix product against the processor's FMA
/// loop, Adam alone, a greedy action for one state, batched inference.
pub fn nn(env: AnyEnv, hidden: &[usize], steps: usize, batch: usize, out: &mut dyn Write) -> Result<()> {
    let hidden = hidden.to_vec();
    // The layer limits of `esrl train`.
    esrl_learn::TrainConfig { hidden: hidden.clone(), ..Default::default() }
        .validate()
        .map_err(|e| anyhow::anyhow!("bench nn --hidden: {e}"))?;
    with_env!(&env, e => nn_on(e, &hidden, steps, batch, out))
}

/// The real DQN learning step ([`Dqn::learn`]: replay sampling, observations, targets,
/// forward, backward, Adam, soft update) on a buffer of 20,000 transitions, then greedy
/// actions and batched inference of its online network.
fn nn_on<E: Environment>(env: &E, hidden: &[usize], steps: usize, batch: usize, out: &mut dyn Write) -> Result<()> {
    use esrl_learn::dqn::Dqn;
    use esrl_learn::learner::{EpisodeInput, Streams};
    use esrl_nn::{Scratch, Workspace};
    // Never learn while the buffer fills.
    let cfg = esrl_learn::DqnConfig { learn_start: usize::MAX, batch, ..Default::default() };
    let mut dqn = Dqn::new(env, &cfg, hidden, 0.99, &mut Rng::stream(1, Purpose::NetworkInit, 0, 0));
    let (mut env_rng, mut explore, mut replay) = (
        Rng::stream(1, Purpose::Environment, 0, 0),
        Rng::stream(1, Purpose::Exploration, 0, 0),
        Rng::stream(1, Purpose::Replay, 0, 0),
    );
    let mut starts = Rng::stream(1, Purpose::Starts, 0, 0);
    let horizon = env.task_defaults().horizon;
    while dqn.buffer.len() < 20_000 {
        let region = starts.index(env.n_regions());
        let start = env.sample_initial(region, &mut starts);
        let input = EpisodeInput { start, region: region as u32, horizon, episode: 0, episodes: 1 };
        dqn.run_episode(env, input, Streams { env: &mut env_rng, explore: &mut explore, replay: &mut replay });
    }
    let mut times = Vec::with_capacity(steps);
    for step in 0..steps + 200 {
        let t0 = Instant::now();
        black_box(dqn.learn(env, &mut replay));
        if step >= 200 {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    let net = dqn.online.clone();
    writeln!(
        out,
        "network {}: DQN learning step (batch {batch}, replay sampling and observations included): median {:.1} µs",
        net.spec().describe(),
        median(times) * 1e6
    )?;
    // The floor: the step's multiply-adds (two forward passes, the weight gradients, the
    // input gradients of every layer but the first) at the best rate the matrix product
    // reaches on this CPU (a 512-512-512 layer pair on a batch of 256). A first layer stored
    // input-major takes the sparse path on grids: not counted. The linear head's gradients
    // (the loss reaches one output per row) cost one row of its inputs each, per sample.
    let sparse_first = net.slots()[0].input_major;
    let dims = net.spec().layer_dims();
    let (head_in, _) = dims[dims.len() - 1];
    let below = &dims[..dims.len() - 1];
    let dense: usize = below.iter().skip(sparse_first as usize).map(|&(i, o)| i * o).sum();
    let input_grads: usize = below.iter().skip(1).map(|&(i, o)| i * o).sum();
    let head: usize = dims[dims.len() - 1..].iter().map(|&(i, o)| i * o).sum();
    let step_fma = cfg.batch * (2 * (dense + head) + dense + input_grads + 2 * head_in);
    let rate = matmul_rate();
    let peak = fma_peak_rate();
    let shapes = step_shapes_rate(&net, cfg.batch);
    writeln!(out, "instruction set: {} ({} to choose avx512, avx2 or plain)", esrl_nn::isa(), esrl_nn::ISA_VARIABLE)?;
    writeln!(
        out,
        "fused multiply-add loop (12 independent vector chains, this CPU's peak): {:.1} G multiply-adds/s",
        peak / 1e9
    )?;
    writeln!(
        out,
        "matrix product in the learning step's passes (target inference, forward, backward; batch {}): best {:.1} G multiply-adds/s ({:.0} % of the loop), median {:.1} G",
        cfg.batch,
        shapes.0 / 1e9,
        100.0 * shapes.0 / peak,
        shapes.1 / 1e9
    )?;
    writeln!(
        out,
        "matrix product at its best on this CPU: {:.1} G multiply-adds/s; the learning step's {:.2} M multiply-adds{} alone take {:.1} µs at that rate",
        rate / 1e9,
        step_fma as f64 / 1e6,
        if sparse_first { " in its dense layers (the sparse first layer not counted)" } else { "" },
        step_fma as f64 / rate * 1e6
    )?;
    // Adam with the soft target update, alone: per parameter one square root and one
    // division, which the vector units take several cycles each for.
    let n_params = net.params.len();
    let mut adam = esrl_nn::Adam::new(n_params, cfg.lr as f32);
    let (mut params, mut target) = (net.params.clone(), net.params.clone());
    let grads: Vec<f32> = (0..n_params).map(|i| ((i * 7919) % 1009) as f32 * 1e-5 - 5e-3).collect();
    let mut adam_times = Vec::with_capacity(steps);
    for _ in 0..steps + 200 {
        let t0 = Instant::now();
        adam.step_tracking(black_box(&mut params), &grads, &mut target, cfg.tau as f32);
        adam_times.push(t0.elapsed().as_secs_f64());
    }
    writeln!(
        out,
        "Adam and the soft target update over its {n_params} parameters: median {:.1} µs",
        median(adam_times.split_off(200)) * 1e6
    )?;
    // Their floor: one square root and one division per parameter, nothing else.
    let mut x: Vec<f32> = (0..n_params).map(|i| 1e-4 + (i % 97) as f32 * 1e-6).collect();
    let mut floor_times = Vec::with_capacity(steps);
    for _ in 0..steps + 200 {
        let t0 = Instant::now();
        esrl_nn::sqrt_div(black_box(&mut x), 1e-3, 1.0, 1e-8);
        floor_times.push(t0.elapsed().as_secs_f64());
    }
    writeln!(
        out,
        "  of which the square roots and divisions alone (the divider's floor): median {:.1} µs",
        median(floor_times.split_off(200)) * 1e6
    )?;
    let pool = 4096;
    let n_in = env.obs_len();
    let mut xs = vec![0f32; pool * n_in];
    for i in 0..pool {
        env.observe(&dqn.buffer.get(i).s, &mut xs[i * n_in..(i + 1) * n_in]);
    }
    let mut sc = Scratch::default();
    let n = 200_000;
    let mut times = Vec::with_capacity(n);
    let mut acc = 0usize;
    for i in 0..n {
        let x = &xs[(i % pool) * n_in..(i % pool + 1) * n_in];
        let t0 = Instant::now();
        acc += net.argmax_one(black_box(x), &mut sc);
        times.push(t0.elapsed().as_secs_f64());
    }
    black_box(acc);
    writeln!(out, "greedy action, one state: median {:.2} µs", median(times) * 1e6)?;
    let batch = 1024;
    let reps = 2000;
    let mut ws = Workspace::default();
    let t0 = Instant::now();
    for r in 0..reps {
        let off = (r % (pool / batch)) * batch * n_in;
        black_box(net.forward(&xs[off..off + batch * n_in], batch, &mut ws));
    }
    let dt = t0.elapsed().as_secs_f64();
    writeln!(out, "batched inference (batch {batch}): {:.2} M states/s", (reps * batch) as f64 / dt / 1e6)?;
    Ok(())
}

/// Multiply-adds per second of the plain FMA loop on the dispatched instruction set (best of
/// 20 timings of 2 M rounds): the processor's own ceiling.
fn fma_peak_rate() -> f64 {
    let mut best = f64::INFINITY;
    let mut done = 0;
    for _ in 0..20 {
        let t0 = Instant::now();
        let (n, v) = esrl_nn::fma_peak(black_box(2_000_000));
        best = best.min(t0.elapsed().as_secs_f64());
        black_box(v);
        done = n;
    }
    done as f64 / best
}

/// Multiply-adds per second of the learning step's own network passes on a batch: the target
/// network's inference on the next states, the online forward pass and its backward pass
/// (one output per row when the head is linear, as DQN's TD loss; dense otherwise), packing
/// and transposes included. Returns (best, median) of 2,000 timings: the best, like the FMA
/// loop's, is what the product reaches when the machine lets it. Counted: two forward passes
/// Σ in·out, weight gradients of the layers below the head, input gradients of those but the
/// first, and the linear head's one row of each per sample (the dueling head: its dense
/// gradients).
fn step_shapes_rate(net: &esrl_nn::Mlp, batch: usize) -> (f64, f64) {
    use esrl_nn::{Head, Workspace};
    let n_in = net.n_in();
    let x: Vec<f32> = (0..batch * n_in).map(|i| ((i * 7919) % 1009) as f32 / 1009.0 - 0.5).collect();
    let x2: Vec<f32> = (0..batch * n_in).map(|i| ((i * 6271) % 1013) as f32 / 1013.0 - 0.5).collect();
    let n_out = net.n_out();
    let d_out: Vec<f32> = (0..batch * n_out).map(|i| ((i * 104729) % 1013) as f32 / 1013.0 - 0.5).collect();
    let index: Vec<usize> = (0..batch).map(|b| (b * 7) % n_out).collect();
    let value: Vec<f32> = (0..batch).map(|b| d_out[b * n_out]).collect();
    let one_hot = net.spec().head == Head::Linear && net.slots().len() >= 2;
    let mut grads = vec![0f32; net.params.len()];
    let (mut ws, mut ws_target) = (Workspace::default(), Workspace::default());
    let dims = net.spec().layer_dims();
    let (head_in, head_out) = dims[dims.len() - 1];
    let below = &dims[..dims.len() - 1];
    let forward: usize = dims.iter().map(|&(i, o)| i * o).sum();
    let weight_grads: usize = below.iter().map(|&(i, o)| i * o).sum();
    let input_grads: usize = below.iter().skip(1).map(|&(i, o)| i * o).sum();
    let head = if one_hot { 2 * head_in } else { 2 * head_in * head_out };
    let per_row = 2 * forward + weight_grads + input_grads + head;
    let mut times = Vec::with_capacity(2000);
    for r in 0..2200 {
        let t0 = Instant::now();
        black_box(net.infer(black_box(&x2), batch, &mut ws_target));
        black_box(net.forward(black_box(&x), batch, &mut ws));
        if one_hot {
            net.backward_one_hot(&mut ws, &index, &value, &mut grads);
        } else {
            net.backward(&mut ws, &d_out, &mut grads);
        }
        if r >= 200 {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    black_box(&grads);
    let best = times.iter().copied().fold(f64::INFINITY, f64::min);
    let fmas = (per_row * batch) as f64;
    (fmas / best, fmas / median(times))
}

/// Multiply-adds per second of the network's matrix product on a large layer (the best of
/// 20 forward passes of a 512-512-512 network on a batch of 256), the rate small layers can
/// at most reach.
fn matmul_rate() -> f64 {
    use esrl_nn::{Head, Mlp, MlpSpec, Workspace};
    let spec = MlpSpec { input: 512, hidden: vec![512], output: 512, head: Head::Linear };
    let net = Mlp::new(spec, &mut Rng::stream(1, Purpose::Other, 0, 0));
    let batch = 256;
    let x: Vec<f32> = (0..batch * 512).map(|i| ((i * 7919) % 1009) as f32 / 1009.0 - 0.5).collect();
    let mut ws = Workspace::default();
    let mut best = f64::INFINITY;
    for _ in 0..20 {
        let t0 = Instant::now();
        black_box(net.infer(black_box(&x), batch, &mut ws));
        best = best.min(t0.elapsed().as_secs_f64());
    }
    (2 * batch * 512 * 512) as f64 / best
}

/// The whole training loop of `algo` for `episodes` episodes with `esrl train`'s
/// configuration (and the `--set` values `sets`): environment steps per second.
pub fn train(
    env: AnyEnv,
    map: Option<&str>,
    algo: Algo,
    episodes: u64,
    sets: &[String],
    out: &mut dyn Write,
) -> Result<()> {
    // The configuration `esrl train` would resolve for these flags (MiniGrid: its defaults).
    let mut table = toml::Table::new();
    let kind = env.kind();
    for (k, v) in [
        ("env", toml::Value::String(kind.as_str().into())),
        ("map", toml::Value::String(map.map_or_else(|| kind.default_map().into(), str::to_string))),
        ("algo", toml::Value::String(algo.as_str().into())),
        ("episodes", toml::Value::Integer(episodes as i64)),
    ] {
        crate::runconfig::set_value(&mut table, k, v)?;
    }
    let cfg = crate::runconfig::resolve(table, sets, "bench train")?.0.train;
    let (steps, dt) = with_env!(&env, e => time_training(e, &cfg));
    let on = with_env!(&env, e => e.name());
    let regime = match algo {
        Algo::A2c => "a learning step per episode".to_string(),
        _ => format!("batch {}, a learning step every {} steps", cfg.dqn.batch, cfg.dqn.train_every),
    };
    writeln!(
        out,
        "training loop {} on {} ({} episodes, {} steps, {regime}): {:.0} steps/s",
        algo.paper_name(),
        on,
        episodes,
        steps,
        steps as f64 / dt
    )?;
    let bytes = match env {
        AnyEnv::MiniGrid(_) => esrl_learn::replay::ReplayBuffer::<esrl_env::MgState>::bytes_per_transition(),
        AnyEnv::Racetrack(_) => esrl_learn::replay::ReplayBuffer::<RtState>::bytes_per_transition(),
    };
    writeln!(out, "replay memory: {bytes} bytes per stored transition")?;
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

/// Checking: simulation on 1 and 2 threads, one evaluation stage, exact analysis, and the
/// runs of the sequential methods against Okamoto's, for `policy` (a file or run directory;
/// default a random network).
pub fn check(env: AnyEnv, map: Option<&str>, policy: Option<&str>, out: &mut dyn Write) -> Result<()> {
    use esrl_check::{check_exact, CheckTask, Property};
    use esrl_nn::{ActionRule, Head, Mlp, MlpSpec, Policy};
    let policy = match policy {
        Some(p) => crate::subject::Subject::load(p, map, None, false)?.policy,
        None => {
            let (input, output) = with_env!(&env, e => (e.obs_len(), e.n_actions()));
            let hidden = if input > 64 { 128 } else { 64 };
            Policy {
                net: Mlp::new(
                    MlpSpec { input, hidden: vec![hidden, hidden], output, head: Head::Linear },
                    &mut Rng::stream(1, Purpose::Other, 0, 0),
                ),
                rule: ActionRule::Greedy,
            }
        }
    };
    match &env {
        AnyEnv::MiniGrid(e) => stage_and_sequential(e, &policy, 0.05, out),
        AnyEnv::Racetrack(e) => {
            stage_and_sequential(e, &policy, 1.0, out)?;
            let t0 = Instant::now();
            let task =
                CheckTask::exact(vec![Property::Goal, Property::Return], (0..e.n_regions()).collect(), 100, 0.99);
            let (_, size) = check_exact(e, &policy, &task)?;
            writeln!(
                out,
                "exact analysis, all {} start cells, both properties: {:.1} ms ({} states, {} transitions)",
                e.n_regions(),
                t0.elapsed().as_secs_f64() * 1e3,
                size.states,
                size.transitions
            )?;
            Ok(())
        }
    }
}

/// One paper stage (okamoto 0.05/0.05, goal, all regions) on 1 and 2 threads, then the runs
/// the sequential methods need against Okamoto's (returns at half-width `eps_return`, on
/// every 10th region).
fn stage_and_sequential<E: Environment>(
    env: &E,
    policy: &esrl_nn::Policy,
    eps_return: f64,
    out: &mut dyn Write,
) -> Result<()> {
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
        clamp_return: None,
    };
    let stage = task(Method::Okamoto, 0.05, vec![Property::Goal]);
    // A policy of another environment is refused before the first simulated step.
    stage.validate(env, policy)?;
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
        writeln!(
        out,
            "evaluation stage ({} regions, {}, okamoto eps 0.05 kappa 0.05, goal; {runs} runs, {steps} steps) on {threads} thread(s): {dt:.2} s = {:.2} M steps/s{}",
            all.len(),
            policy.net.spec().describe(),
            rate / 1e6,
            if threads > 1 { format!(" ({:.2}x one thread)", rate / one) } else { String::new() }
        )?;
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
        writeln!(
            out,
            "runs, {label}: okamoto {okamoto}, sequential {} {seq} (ratio {:.3}; {:.1} s)",
            t.method.as_str(),
            seq as f64 / okamoto as f64,
            t0.elapsed().as_secs_f64()
        )?;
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
