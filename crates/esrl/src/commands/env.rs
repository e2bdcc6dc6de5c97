//! `esrl env transitions` and `esrl env observe`: the model as a JSON-lines service.
//!
//! Both read one JSON object per line on stdin and write one JSON line per query to stdout,
//! in order. A malformed or invalid query yields `{"error": "..."}` on its line; blank
//! lines are skipped. Input and output are buffered for throughput (millions of lines).

use crate::maparg::load_racetrack;
use anyhow::Result;
use clap::{Args, Subcommand};
use esrl_env::racetrack::N_ACTIONS;
use esrl_env::{Environment, FiniteEnvironment, Racetrack};
use serde::Deserialize;
use std::fmt::Write as _;
use std::io::{BufRead, Write};

/// `esrl env ...`
#[derive(Subcommand, Debug)]
pub enum EnvCommand {
    /// Exact transition distribution. Reads lines {"state":[x,y,vx,vy],"action":a}
    /// (x = row, y = column, a in 0..9 with a = (ay+1)*3 + (ax+1)); writes
    /// {"outcomes":[{"p":0.9,"state":[x,y,vx,vy],"reward":0,"status":"running"},...]}.
    /// For goal/crash outcomes the state is the cell where the car stopped, with its velocity.
    Transitions(TransitionsArgs),
    /// Observation vector. Reads {"state":[x,y,vx,vy]}; writes {"obs":[15 numbers]}:
    /// x, y, vx, vy, eight wall distances, goal offset (dx, dy) and its Manhattan distance.
    Observe(ObserveArgs),
}

/// Arguments of `esrl env transitions`.
#[derive(Args, Debug)]
pub struct TransitionsArgs {
    /// A shipped map name or a .track file.
    #[arg(long, default_value = "maze")]
    map: String,
    /// Probability that an action fails (default: the map's, e.g. maze 0.1).
    #[arg(long)]
    noise: Option<f64>,
}

/// Arguments of `esrl env observe`.
#[derive(Args, Debug)]
pub struct ObserveArgs {
    /// A shipped map name or a .track file.
    #[arg(long, default_value = "maze")]
    map: String,
}

#[derive(Deserialize)]
struct Query {
    state: [i64; 4],
    #[serde(default)]
    action: Option<i64>,
}

/// `esrl env ...`.
pub fn run(c: EnvCommand) -> Result<()> {
    match c {
        EnvCommand::Transitions(a) => {
            let t = load_racetrack(&a.map, a.noise, None)?;
            serve(|q, out| transitions_line(&t, q, out))
        }
        EnvCommand::Observe(a) => {
            let t = load_racetrack(&a.map, None, None)?;
            serve(|q, out| observe_line(&t, q, out))
        }
    }
}

/// Reads queries line by line, answers each with `answer`, writes errors as error lines.
fn serve(mut answer: impl FnMut(Query, &mut String) -> Result<(), String>) -> Result<()> {
    let stdin = std::io::stdin();
    let mut input = stdin.lock();
    let stdout = std::io::stdout();
    let mut output = std::io::BufWriter::with_capacity(1 << 16, stdout.lock());
    let mut line = String::new();
    let mut reply = String::with_capacity(256);
    let mut line_no = 0usize;
    loop {
        line.clear();
        if input.read_line(&mut line)? == 0 {
            break;
        }
        line_no += 1;
        let text = line.trim();
        if text.is_empty() {
            continue;
        }
        reply.clear();
        let result = serde_json::from_str::<Query>(text).map_err(|e| e.to_string()).and_then(|q| answer(q, &mut reply));
        if let Err(msg) = result {
            reply.clear();
            let _ = write!(reply, "{{\"error\":{}}}", serde_json::to_string(&format!("line {line_no}: {msg}"))?);
        }
        reply.push('\n');
        if let Err(e) = output.write_all(reply.as_bytes()) {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                return Ok(());
            }
            return Err(e.into());
        }
    }
    match output.flush() {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

fn transitions_line(t: &Racetrack, q: Query, out: &mut String) -> Result<(), String> {
    let a = q.action.ok_or("missing \"action\" (an index 0..9)")?;
    if !(0..N_ACTIONS as i64).contains(&a) {
        return Err(format!("action {a} is not an index 0..9 (a = (ay+1)*3 + (ax+1))"));
    }
    let [x, y, vx, vy] = q.state;
    let s = t.validate(x, y, vx, vy).map_err(|e| e.to_string())?;
    let mut outcomes = Vec::with_capacity(2);
    t.transitions(&s, a as usize, &mut outcomes);
    out.push_str("{\"outcomes\":[");
    for (i, o) in outcomes.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        let st = o.state;
        let _ = write!(
            out,
            "{{\"p\":{},\"state\":[{},{},{},{}],\"reward\":{},\"status\":\"{}\"}}",
            o.prob,
            st.x,
            st.y,
            st.vx,
            st.vy,
            o.reward,
            o.status.as_str()
        );
    }
    out.push_str("]}");
    Ok(())
}

fn observe_line(t: &Racetrack, q: Query, out: &mut String) -> Result<(), String> {
    let [x, y, vx, vy] = q.state;
    let s = t.validate(x, y, vx, vy).map_err(|e| e.to_string())?;
    let mut obs = [0f32; esrl_env::racetrack::OBS_LEN];
    t.observe(&s, &mut obs);
    out.push_str("{\"obs\":[");
    for (i, v) in obs.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        let _ = write!(out, "{v}");
    }
    out.push_str("]}");
    Ok(())
}
