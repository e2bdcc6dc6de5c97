//! The model as a JSON-lines service (`esrl env transitions` and `esrl env observe`).
//!
//! Both read one JSON object per line on stdin and write one JSON line per query to stdout,
//! in order. A malformed or invalid query yields `{"error": "..."}` on its line; blank
//! lines are skipped, a line that is not UTF-8 gets an error line too. Output is flushed
//! whenever no further input is already waiting, so an interactive client gets every reply at
//! once while a piped batch of millions of lines is still written in large blocks.

use anyhow::Result;
use esrl_env::racetrack::N_ACTIONS;
use esrl_env::{AnyEnv, Environment, FiniteEnvironment, MgState, MiniGrid, Purpose, Racetrack, Rng};
use serde::Deserialize;
use std::fmt::Write as _;
use std::io::{BufRead, Write};

#[derive(Deserialize)]
struct MgJson {
    agent: [u8; 2],
    dir: u8,
    #[serde(default)]
    obstacles: Vec<[u8; 2]>,
    #[serde(default)]
    steps: u16,
}

#[derive(Deserialize)]
struct MgQuery {
    state: MgJson,
    #[serde(default)]
    action: Option<i64>,
}

fn mg_state(env: &MiniGrid, j: &MgJson) -> Result<MgState, String> {
    if j.obstacles.len() != env.n_obstacles() {
        return Err(format!(
            "the state lists {} obstacles, the environment has {} (set --obstacles)",
            j.obstacles.len(),
            env.n_obstacles()
        ));
    }
    let mut s = MgState {
        x: j.agent[0],
        y: j.agent[1],
        dir: j.dir,
        n_obstacles: j.obstacles.len() as u8,
        steps: j.steps,
        ..Default::default()
    };
    for (k, o) in j.obstacles.iter().enumerate() {
        s.obstacles[k] = (o[0], o[1]);
    }
    env.validate(&s)?;
    Ok(s)
}

fn mg_json(s: &MgState, out: &mut String) {
    let _ = write!(out, "{{\"agent\":[{},{}],\"dir\":{},\"obstacles\":[", s.x, s.y, s.dir);
    for (k, (x, y)) in s.obstacles().iter().enumerate() {
        if k > 0 {
            out.push(',');
        }
        let _ = write!(out, "[{x},{y}]");
    }
    let _ = write!(out, "],\"steps\":{}}}", s.steps);
}

#[derive(Deserialize)]
struct Query {
    state: [i64; 4],
    #[serde(default)]
    action: Option<i64>,
}

/// Serves exact transition distributions (Racetrack) or `samples` sampled successors per
/// query, from streams of `seed` (MiniGrid), on stdin and stdout.
pub fn transitions(env: AnyEnv, samples: u32, seed: u64) -> Result<()> {
    match env {
        AnyEnv::MiniGrid(env) => {
            if samples == 0 || samples > MAX_SAMPLES {
                anyhow::bail!("--samples {samples}: give 1 to {MAX_SAMPLES} sampled successors per query");
            }
            serve(|line, q: MgQuery, out| {
                let s = mg_state(&env, &q.state)?;
                let a = q.action.ok_or("missing \"action\" (0 left, 1 right, 2 forward)")?;
                if !(0..3).contains(&a) {
                    return Err(format!("action {a} is not 0 (left), 1 (right) or 2 (forward)"));
                }
                out.push_str("{\"samples\":[");
                for k in 0..samples {
                    if k > 0 {
                        out.push(',');
                    }
                    let mut rng = Rng::stream(seed, Purpose::Other, line, k as u64);
                    let t = env.step(&s, a as usize, &mut rng);
                    out.push_str("{\"state\":");
                    mg_json(&t.state, out);
                    let _ = write!(out, ",\"reward\":{},\"status\":\"{}\"}}", t.reward, t.status.as_str());
                }
                out.push_str("]}");
                Ok(())
            })
        }
        AnyEnv::Racetrack(t) => serve(|_, q, out| transitions_line(&t, q, out)),
    }
}

/// Serves observation vectors of the states read on stdin.
pub fn observe(env: AnyEnv) -> Result<()> {
    match env {
        AnyEnv::MiniGrid(env) => {
            let mut obs = vec![0f32; env.obs_len()];
            serve(|_, q: MgQuery, out| {
                let s = mg_state(&env, &q.state)?;
                env.observe(&s, &mut obs);
                write_obs(&obs, out);
                Ok(())
            })
        }
        AnyEnv::Racetrack(t) => serve(|_, q, out| observe_line(&t, q, out)),
    }
}

fn write_obs(obs: &[f32], out: &mut String) {
    out.push_str("{\"obs\":[");
    for (i, v) in obs.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        let _ = write!(out, "{v}");
    }
    out.push_str("]}");
}

/// Longest query line (the longest valid one, a MiniGrid state with all its obstacles, is
/// under 1 KB); a longer line gets an error reply and is skipped to its end.
const MAX_LINE_BYTES: usize = 1 << 20;

/// Most sampled successors per MiniGrid query.
const MAX_SAMPLES: u32 = 100_000;

/// Reads queries line by line, answers each with `answer` (given the 1-based line number,
/// blank lines counted), writes errors as error lines.
fn serve<Q: serde::de::DeserializeOwned>(
    mut answer: impl FnMut(u64, Q, &mut String) -> Result<(), String>,
) -> Result<()> {
    let stdin = std::io::stdin();
    let mut input = std::io::BufReader::with_capacity(1 << 16, stdin.lock());
    let stdout = std::io::stdout();
    let mut output = std::io::BufWriter::with_capacity(1 << 16, stdout.lock());
    let mut line = Vec::new();
    let mut reply = String::with_capacity(256);
    let mut line_no = 0usize;
    let broken = |e: std::io::Error| -> Result<bool> {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            Ok(true)
        } else {
            Err(e.into())
        }
    };
    loop {
        // Nothing more is buffered: the client may be waiting for what we have written.
        if input.buffer().is_empty() {
            if let Err(e) = output.flush() {
                if broken(e)? {
                    return Ok(());
                }
            }
        }
        line.clear();
        if std::io::Read::take(&mut input, MAX_LINE_BYTES as u64 + 1).read_until(b'\n', &mut line)? == 0 {
            break;
        }
        line_no += 1;
        reply.clear();
        let too_long = line.len() > MAX_LINE_BYTES && line.last() != Some(&b'\n');
        if too_long {
            // The rest of the line is skipped as it arrives, never held.
            loop {
                let buf = input.fill_buf()?;
                if buf.is_empty() {
                    break;
                }
                match buf.iter().position(|&b| b == b'\n') {
                    Some(i) => {
                        input.consume(i + 1);
                        break;
                    }
                    None => {
                        let n = buf.len();
                        input.consume(n);
                    }
                }
            }
        }
        let result = match std::str::from_utf8(&line) {
            _ if too_long => Err(format!("longer than {MAX_LINE_BYTES} bytes; send one JSON object per line")),
            Ok(text) if text.trim().is_empty() => continue,
            Ok(text) => serde_json::from_str::<Q>(text.trim())
                .map_err(|e| e.to_string())
                .and_then(|q| answer(line_no as u64, q, &mut reply)),
            Err(e) => Err(format!("not UTF-8 text ({e}); send one JSON object per line")),
        };
        if let Err(msg) = result {
            reply.clear();
            let _ = write!(reply, "{{\"error\":{}}}", serde_json::to_string(&format!("line {line_no}: {msg}"))?);
        }
        reply.push('\n');
        if let Err(e) = output.write_all(reply.as_bytes()) {
            if broken(e)? {
                return Ok(());
            }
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
    write_obs(&obs, out);
    Ok(())
}
