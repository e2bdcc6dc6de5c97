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
}

/// Arguments of `esrl bench env`.
#[derive(Args, Debug)]
pub struct EnvBenchArgs {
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
    }
}

fn bench_env(a: EnvBenchArgs) -> Result<()> {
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
