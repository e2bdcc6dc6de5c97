//! The native module of the `esrl` Python package (`esrl._native`). It exposes the esrl
//! crates as they are: an environment with its state and random stream (`Env`), many of
//! them stepped together with observations written into one NumPy array (`VecEnv`), the
//! checker for a policy file, a network given as safetensors bytes, or a Python callable
//! (`check`), and the whole command line in-process (`run_cli`, `train`). The Gymnasium
//! classes and the PyTorch conversion are plain Python on top (`python/esrl/`).
//!
//! Errors become Python exceptions with the command line's messages: `ValueError` for bad
//! arguments, `FileNotFoundError` for missing files, `RuntimeError` otherwise. No panic
//! crosses into Python: pyo3 turns one into `PanicException`, and none is expected.

use esrl_check::{CheckTask, Controller, Method, Property, RegionResult};
use esrl_env::{
    AnyEnv, EnvKind, EnvSpec, Environment, FiniteEnvironment, MiniGrid, Purpose, Racetrack, Rng, RtState, Status,
};
use esrl_nn::{ActionRule, Policy, Workspace};
use esrl_run::check::{results_file, About, MethodChoice, Outcome};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::sync::Mutex;

fn value_err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// An environment of either kind.
enum AnyCore {
    Rt(Core<Racetrack>),
    Mg(Core<MiniGrid>),
}

impl AnyCore {
    /// The environment's kind.
    fn kind(&self) -> EnvKind {
        match self {
            AnyCore::Rt(_) => EnvKind::Racetrack,
            AnyCore::Mg(_) => EnvKind::Minigrid,
        }
    }
}

/// Runs `$body` with `$c` bound to the concrete core.
macro_rules! with_core {
    ($core:expr, $c:ident => $body:expr) => {
        match $core {
            AnyCore::Rt($c) => $body,
            AnyCore::Mg($c) => $body,
        }
    };
}

/// One environment, its current state and its random stream. The environment (its map
/// tables) is shared by the sub-environments of a vector environment.
struct Core<E: Environment> {
    env: std::sync::Arc<E>,
    state: Option<E::State>,
    rng: Rng,
    steps: usize,
    horizon: usize,
    /// The state the last step ended in (the observation of a finished episode).
    last: Option<E::State>,
    /// Episodes started since the last seed (each reset without a seed draws a new stream).
    episode: u64,
    seed: u64,
}

fn load(kind: &str, map: Option<&str>, noise: Option<f64>, obstacles: Option<usize>) -> PyResult<AnyEnv> {
    let kind = kind.parse::<EnvKind>().map_err(|e| value_err(format!("environment {kind:?}: {e}")))?;
    if kind == EnvKind::Racetrack && obstacles.is_some() {
        return Err(value_err("obstacles apply to MiniGrid; Racetrack has none"));
    }
    let map = map.unwrap_or("");
    if !map.is_empty() && (map.ends_with(".track") || map.contains('/')) && !std::path::Path::new(map).exists() {
        return Err(PyFileNotFoundError::new_err(format!("map file {map} does not exist")));
    }
    let default = EnvSpec::of(kind);
    EnvSpec { map: map.into(), noise, obstacles: obstacles.unwrap_or(default.obstacles), ..default }
        .load()
        .map_err(value_err)
}

/// Seeds from the clock when the user gives none (Gymnasium's "seeded from entropy").
fn entropy() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

impl<E: Environment> Core<E> {
    /// A core on `env` whose unseeded resets draw from `seed`'s stream.
    fn new(env: std::sync::Arc<E>, horizon: Option<usize>, seed: u64) -> PyResult<Core<E>> {
        let horizon = horizon.unwrap_or(env.task_defaults().horizon);
        if horizon == 0 {
            return Err(value_err("horizon must be at least 1"));
        }
        Ok(Core {
            env,
            state: None,
            rng: Rng::stream(seed, Purpose::Other, 0, 0),
            steps: 0,
            horizon,
            last: None,
            episode: 0,
            seed,
        })
    }

    fn obs(&self, state: &E::State) -> Vec<f32> {
        let mut o = vec![0.0; self.env.obs_len()];
        self.env.observe(state, &mut o);
        o
    }

    /// Starts an episode in `region` (or a uniformly drawn one), or in `state`.
    fn reset(&mut self, seed: Option<u64>, region: Option<usize>, state: Option<E::State>) -> PyResult<usize> {
        if let Some(s) = seed {
            self.seed = s;
            self.episode = 0;
        }
        self.rng = Rng::stream(self.seed, Purpose::Other, self.episode, 0);
        self.episode += 1;
        let n = self.env.n_regions();
        let (region, state) = match (region, state) {
            (_, Some(s)) => {
                if !self.env.is_state(&s) {
                    return Err(value_err("that state is not a valid state of this environment (off the track, a wall, a goal, or too fast)"));
                }
                let cell = self.env.cell_index(&s);
                let width = self.env.layout().width;
                let region = self.env.region_cells().iter().position(|&(a, b)| a as usize * width + b as usize == cell);
                (region.unwrap_or(usize::MAX), s)
            }
            (Some(r), None) if r >= n => {
                return Err(value_err(format!(
                    "region {r} does not exist (the environment has {n} regions, 0 to {})",
                    n - 1
                )))
            }
            (Some(r), None) => (r, self.env.sample_initial(r, &mut self.rng)),
            (None, None) => {
                let r = (self.rng.uniform() * n as f64) as usize;
                let r = r.min(n - 1);
                (r, self.env.sample_initial(r, &mut self.rng))
            }
        };
        self.state = Some(state);
        self.last = Some(state);
        self.steps = 0;
        Ok(region)
    }

    /// One step: (reward, terminated, truncated, status).
    fn step(&mut self, action: usize) -> PyResult<(f32, bool, bool, Status)> {
        let Some(state) = self.state else {
            return Err(PyRuntimeError::new_err("call reset() first: the episode has not started or has ended"));
        };
        if action >= self.env.n_actions() {
            return Err(value_err(format!(
                "action {action}: the environment has actions 0 to {}",
                self.env.n_actions() - 1
            )));
        }
        let tr = self.env.step(&state, action, &mut self.rng);
        self.steps += 1;
        let terminated = tr.status.is_terminal();
        let truncated = !terminated && self.steps >= self.horizon;
        self.state = (!(terminated || truncated)).then_some(tr.state);
        // A terminal successor may lie off the map or on a goal cell, which has no
        // observation: an episode that terminates shows the state of its last action (as
        // training does, which never bootstraps from a terminal successor).
        if !terminated {
            self.last = Some(tr.state);
        }
        Ok((tr.reward, terminated, truncated, tr.status))
    }
}

/// A Gymnasium-style environment: `esrl.make` wraps it.
#[pyclass(module = "esrl._native")]
struct Env {
    core: AnyCore,
    /// How it was made (for the results files `check` can write).
    map: String,
    noise: Option<f64>,
    obstacles: usize,
}

fn rt_state(v: &[i64]) -> PyResult<RtState> {
    let [x, y, vx, vy] = v else {
        return Err(value_err("a Racetrack state is [x, y, vx, vy] (row, column, velocities)"));
    };
    let c = |n: i64| i16::try_from(n).map_err(|_| value_err(format!("{n} is far outside any map")));
    Ok(RtState { x: c(*x)?, y: c(*y)?, vx: c(*vx)?, vy: c(*vy)? })
}

fn rt_list(s: &RtState) -> Vec<i64> {
    vec![s.x as i64, s.y as i64, s.vx as i64, s.vy as i64]
}

#[pymethods]
impl Env {
    /// `Env(kind, map=None, noise=None, obstacles=None, horizon=None)`.
    #[new]
    #[pyo3(signature = (kind, map=None, noise=None, obstacles=None, horizon=None))]
    fn new(
        kind: &str,
        map: Option<&str>,
        noise: Option<f64>,
        obstacles: Option<usize>,
        horizon: Option<usize>,
    ) -> PyResult<Env> {
        let core = match load(kind, map, noise, obstacles)? {
            AnyEnv::Racetrack(e) => AnyCore::Rt(Core::new(std::sync::Arc::new(e), horizon, entropy())?),
            AnyEnv::MiniGrid(e) => AnyCore::Mg(Core::new(std::sync::Arc::new(e), horizon, entropy())?),
        };
        let default = EnvSpec::of(core.kind());
        Ok(Env {
            core,
            map: map.map_or(default.map, str::to_string),
            noise,
            obstacles: obstacles.unwrap_or(default.obstacles),
        })
    }

    /// The environment's name (e.g. `racetrack:maze`).
    #[getter]
    fn name(&self) -> String {
        with_core!(&self.core, c => c.env.name())
    }

    /// `racetrack` or `minigrid`.
    #[getter]
    fn kind(&self) -> &'static str {
        self.core.kind().as_str()
    }

    /// Observation length.
    #[getter]
    fn obs_len(&self) -> usize {
        with_core!(&self.core, c => c.env.obs_len())
    }

    /// Number of actions.
    #[getter]
    fn n_actions(&self) -> usize {
        with_core!(&self.core, c => c.env.n_actions())
    }

    /// Step limit T (truncation).
    #[getter]
    fn horizon(&self) -> usize {
        with_core!(&self.core, c => c.horizon)
    }

    /// Discount factor γ of the paper's task.
    #[getter]
    fn gamma(&self) -> f64 {
        with_core!(&self.core, c => c.env.task_defaults().gamma)
    }

    /// The regions' cells, `(row, column)` for Racetrack, `(x, y)` for MiniGrid.
    #[getter]
    fn region_cells(&self) -> Vec<(u16, u16)> {
        with_core!(&self.core, c => c.env.region_cells().to_vec())
    }

    /// Whether each region is a selected (hard) one.
    #[getter]
    fn selected(&self) -> Vec<bool> {
        with_core!(&self.core, c => c.env.selected().to_vec())
    }

    /// The smallest and largest terminal reward (crash, goal): the return range the paper's
    /// objective R is normalised over.
    #[getter]
    fn terminal_rewards(&self) -> (f64, f64) {
        with_core!(&self.core, c => { let r = c.env.rewards(); (r.terminal_min, r.terminal_max) })
    }

    /// Starts an episode; returns `(observation, region)`.
    #[pyo3(signature = (seed=None, region=None, start=None, state=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
        region: Option<usize>,
        start: Option<(i64, i64)>,
        state: Option<Vec<i64>>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, Option<usize>)> {
        let chosen = [region.is_some(), start.is_some(), state.is_some()].iter().filter(|&&b| b).count();
        if chosen > 1 {
            return Err(value_err("give at most one of the options region, start and state"));
        }
        let (region, obs) = match &mut self.core {
            AnyCore::Rt(c) => {
                let st = match (start, state) {
                    (Some((x, y)), None) => Some(rt_state(&[x, y, 0, 0])?),
                    (None, Some(v)) => Some(rt_state(&v)?),
                    _ => None,
                };
                let r = c.reset(seed, region, st)?;
                (r, c.obs(&c.state.expect("just reset")))
            }
            AnyCore::Mg(c) => {
                if state.is_some() {
                    return Err(value_err(
                        "MiniGrid starts from a region or a start cell; a full state is not accepted",
                    ));
                }
                let region = match start {
                    Some((x, y)) => Some(
                        c.env
                            .region_cells()
                            .iter()
                            .position(|&cell| {
                                (0..=u16::MAX as i64).contains(&x)
                                    && (0..=u16::MAX as i64).contains(&y)
                                    && cell == (x as u16, y as u16)
                            })
                            .ok_or_else(|| {
                                value_err(format!("start ({x}, {y}) is not an initial cell of this layout"))
                            })?,
                    ),
                    None => region,
                };
                let r = c.reset(seed, region, None)?;
                (r, c.obs(&c.state.expect("just reset")))
            }
        };
        Ok((PyArray1::from_vec(py, obs), (region != usize::MAX).then_some(region)))
    }

    /// One step: `(observation, reward, terminated, truncated, status)`.
    #[allow(clippy::type_complexity)] // Gymnasium's step tuple
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: i64,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, f32, bool, bool, &'static str)> {
        let action = usize::try_from(action).map_err(|_| value_err(format!("action {action} is negative")))?;
        let (r, term, trunc, status, obs) = with_core!(&mut self.core, c => {
            let (r, term, trunc, status) = c.step(action)?;
            let obs = c.obs(&c.last.expect("a step was made"));
            (r, term, trunc, status, obs)
        });
        Ok((PyArray1::from_vec(py, obs), r, term, trunc, status.as_str()))
    }

    /// The current state (`[x, y, vx, vy]` for Racetrack; MiniGrid: agent `[x, y, dir]`),
    /// or None between episodes.
    #[getter]
    fn state(&self) -> Option<Vec<i64>> {
        match &self.core {
            AnyCore::Rt(c) => c.state.as_ref().map(rt_list),
            AnyCore::Mg(c) => c.state.as_ref().map(|s| vec![s.x as i64, s.y as i64, s.dir as i64]),
        }
    }

    /// The observation of a Racetrack state.
    fn observe<'py>(&self, py: Python<'py>, state: Vec<i64>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let AnyCore::Rt(c) = &self.core else {
            return Err(value_err("observe(state) is for Racetrack states"));
        };
        let s = rt_state(&state)?;
        if !c.env.is_state(&s) {
            return Err(value_err(format!("{state:?} is not a valid Racetrack state of this map")));
        }
        Ok(PyArray1::from_vec(py, c.obs(&s)))
    }

    /// The exact successor distribution of a Racetrack state under an action: a list of
    /// dicts `{p, state, reward, status, terminated}` (identical outcomes merged).
    fn transitions<'py>(&self, py: Python<'py>, state: Vec<i64>, action: i64) -> PyResult<Bound<'py, PyList>> {
        let AnyCore::Rt(c) = &self.core else {
            return Err(value_err("transitions are exact for Racetrack only; MiniGrid's successors are sampled"));
        };
        let s = rt_state(&state)?;
        if !c.env.is_state(&s) {
            return Err(value_err(format!("{state:?} is not a valid Racetrack state of this map")));
        }
        let a = usize::try_from(action).ok().filter(|&a| a < c.env.n_actions());
        let a = a.ok_or_else(|| value_err(format!("action {action}: the environment has actions 0 to 8")))?;
        let mut out = Vec::new();
        c.env.transitions(&s, a, &mut out);
        let list = PyList::empty(py);
        for o in out {
            let d = PyDict::new(py);
            d.set_item("p", o.prob)?;
            d.set_item("state", rt_list(&o.state))?;
            d.set_item("reward", o.reward)?;
            d.set_item("status", o.status.as_str())?;
            d.set_item("terminated", o.status.is_terminal())?;
            list.append(d)?;
        }
        Ok(list)
    }
}

/// Many environments of one kind stepped together (Gymnasium's vector semantics with
/// next-step autoreset: the step after an episode ends resets that environment, ignores its
/// action, and returns reward 0, not terminated, not truncated).
#[pyclass(module = "esrl._native")]
struct VecEnv {
    cores: Vec<AnyCore>,
    /// Sub-environments whose episode ended at the last step.
    ended: Vec<bool>,
    obs_len: usize,
}

impl VecEnv {
    /// Observations of every sub-environment's current (or last) state.
    fn observe_all(&self, out: &mut [f32]) {
        for (core, o) in self.cores.iter().zip(out.chunks_exact_mut(self.obs_len)) {
            with_core!(core, c => c.env.observe(&c.last.expect("reset"), o));
        }
    }
}

#[pymethods]
impl VecEnv {
    /// `VecEnv(kind, num_envs, map=None, noise=None, obstacles=None, horizon=None)`.
    #[new]
    #[pyo3(signature = (kind, num_envs, map=None, noise=None, obstacles=None, horizon=None))]
    fn new(
        kind: &str,
        num_envs: usize,
        map: Option<&str>,
        noise: Option<f64>,
        obstacles: Option<usize>,
        horizon: Option<usize>,
    ) -> PyResult<VecEnv> {
        if num_envs == 0 || num_envs > 1 << 20 {
            return Err(value_err(format!("num_envs = {num_envs}: give 1 to 1048576")));
        }
        let env = load(kind, map, noise, obstacles)?;
        let obs_len = esrl_env::with_env!(&env, e => e.obs_len());
        let mut cores = Vec::with_capacity(num_envs);
        // One environment for all; each sub-environment its own seed (clock readings taken
        // in a tight loop could repeat).
        let base = entropy();
        let seed = |i: usize| Rng::stream(base, Purpose::Other, i as u64, 1).next_u64();
        match env {
            AnyEnv::Racetrack(e) => {
                let e = std::sync::Arc::new(e);
                for i in 0..num_envs {
                    cores.push(AnyCore::Rt(Core::new(e.clone(), horizon, seed(i))?));
                }
            }
            AnyEnv::MiniGrid(e) => {
                let e = std::sync::Arc::new(e);
                for i in 0..num_envs {
                    cores.push(AnyCore::Mg(Core::new(e.clone(), horizon, seed(i))?));
                }
            }
        }
        Ok(VecEnv { cores, ended: vec![false; num_envs], obs_len })
    }

    /// Number of sub-environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.cores.len()
    }

    /// Resets every sub-environment: with `seeds` (one per sub-environment, as Gymnasium's
    /// `seed=[...]` or `seed + i`), or, without, each continuing its own stream (seeded from
    /// the clock the first time); returns the observations (`num_envs × obs_len`) and the
    /// start regions.
    #[pyo3(signature = (seeds=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Option<Vec<u64>>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, Vec<usize>)> {
        if let Some(s) = &seeds {
            if s.len() != self.cores.len() {
                return Err(value_err(format!("{} seeds for {} environments", s.len(), self.cores.len())));
            }
        }
        let mut regions = Vec::with_capacity(self.cores.len());
        for (i, core) in self.cores.iter_mut().enumerate() {
            let seed = seeds.as_ref().map(|s| s[i]);
            regions.push(with_core!(core, c => c.reset(seed, None, None)?));
        }
        self.ended.fill(false);
        let mut obs = vec![0f32; self.cores.len() * self.obs_len];
        self.observe_all(&mut obs);
        let n = self.cores.len();
        Ok((PyArray1::from_vec(py, obs).reshape([n, self.obs_len])?, regions))
    }

    /// Steps every sub-environment with its action; returns `(observations, rewards,
    /// terminated, truncated)` as NumPy arrays.
    #[allow(clippy::type_complexity)] // the four arrays of a vector step
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
    )> {
        let actions = actions.as_slice().map_err(|_| value_err("actions must be a contiguous 1-d integer array"))?;
        let n = self.cores.len();
        if actions.len() != n {
            return Err(value_err(format!("{} actions for {n} environments", actions.len())));
        }
        if self.cores.iter().any(|c| with_core!(c, c => c.last.is_none())) {
            return Err(PyRuntimeError::new_err("call reset() first"));
        }
        let n_actions = with_core!(&self.cores[0], c => c.env.n_actions());
        if let Some(&a) = actions.iter().find(|&&a| a < 0 || a as usize >= n_actions) {
            return Err(value_err(format!("action {a}: the environment has actions 0 to {}", n_actions - 1)));
        }
        let obs_len = self.obs_len;
        let (obs, rew, term, trunc) = py.detach(|| {
            let mut obs = vec![0f32; n * obs_len];
            let mut rew = vec![0f64; n];
            let mut term = vec![false; n];
            let mut trunc = vec![false; n];
            for i in 0..n {
                let o = &mut obs[i * obs_len..(i + 1) * obs_len];
                let ended = &mut self.ended[i];
                with_core!(&mut self.cores[i], c => {
                    if *ended {
                        let _ = c.reset(None, None, None);
                        *ended = false;
                    } else {
                        let (r, te, tr, _) = c.step(actions[i] as usize).expect("checked action");
                        rew[i] = r as f64;
                        term[i] = te;
                        trunc[i] = tr;
                        *ended = te || tr;
                    }
                    c.env.observe(&c.last.expect("stepped"), o);
                });
            }
            (obs, rew, term, trunc)
        });
        Ok((
            PyArray1::from_vec(py, obs).reshape([n, obs_len])?,
            PyArray1::from_vec(py, rew),
            PyArray1::from_vec(py, term),
            PyArray1::from_vec(py, trunc),
        ))
    }
}

/// A policy given as a Python callable from a batch of observations (`batch × obs_len`
/// float32) to actions (integers). Its first error is kept and the check stops calling it.
struct PyController {
    f: Py<PyAny>,
    n_in: usize,
    n_act: usize,
    /// Set at the first error; no lock is held while the callable runs (it may itself
    /// check a policy, whose threads may call back here).
    failed: std::sync::atomic::AtomicBool,
    error: Mutex<Option<PyErr>>,
}

impl PyController {
    fn call(&self, obs: &[f32], batch: usize, actions: &mut Vec<usize>) -> Result<(), PyErr> {
        Python::attach(|py| {
            let arr = PyArray1::from_slice(py, obs).reshape([batch, self.n_in])?;
            let out = self.f.bind(py).call1((arr,))?;
            let np = py.import("numpy")?;
            let out = np.call_method1("asarray", (out,))?;
            // Booleans would pass as actions 0 and 1: refuse them, as VectorEnv.step does.
            let kind: String = out.getattr("dtype")?.getattr("kind")?.extract()?;
            if kind == "b" {
                return Err(PyTypeError::new_err(
                    "the policy callable returned booleans; return integer actions (one per observation)",
                ));
            }
            let flat = out.call_method1("reshape", (-1,))?;
            let values: Vec<i64> = flat
                .call_method0("tolist")?
                .extract()
                .map_err(|_| value_err("the policy callable must return integer actions (one per observation)"))?;
            if values.len() != batch {
                return Err(value_err(format!(
                    "the policy callable returned {} actions for a batch of {batch} observations",
                    values.len()
                )));
            }
            actions.clear();
            for a in values {
                if a < 0 || a as usize >= self.n_act {
                    return Err(value_err(format!(
                        "the policy callable returned action {a}; the environment has actions 0 to {}",
                        self.n_act - 1
                    )));
                }
                actions.push(a as usize);
            }
            Ok(())
        })
    }
}

impl Controller for PyController {
    fn n_inputs(&self) -> usize {
        self.n_in
    }

    fn n_actions(&self) -> usize {
        self.n_act
    }

    fn samples(&self) -> bool {
        false
    }

    fn act_batch(&self, obs: &[f32], batch: usize, _ws: &mut Workspace, _u: &[f64], actions: &mut Vec<usize>) {
        use std::sync::atomic::Ordering;
        if !self.failed.load(Ordering::Relaxed) {
            match self.call(obs, batch, actions) {
                Ok(()) => return,
                Err(e) => {
                    let mut err = self.error.lock().unwrap_or_else(|e| e.into_inner());
                    if err.is_none() {
                        *err = Some(e);
                    }
                    self.failed.store(true, Ordering::Relaxed);
                }
            }
        }
        // Stop spending time: every run ends quickly with action 0.
        actions.clear();
        actions.resize(batch, 0);
    }

    fn probs_batch(&self, obs: &[f32], batch: usize, ws: &mut Workspace, probs: &mut Vec<f32>) {
        let mut actions = Vec::with_capacity(batch);
        self.act_batch(obs, batch, ws, &[], &mut actions);
        probs.clear();
        probs.resize(batch * self.n_act, 0.0);
        for (b, &a) in actions.iter().enumerate() {
            probs[b * self.n_act + a] = 1.0;
        }
    }
}

/// A network read from safetensors bytes (a file's, or those `esrl` builds from a PyTorch
/// module); `greedy` overrides the file's action rule.
fn policy_from_bytes(bytes: &[u8], greedy: Option<bool>) -> PyResult<Policy> {
    let (net, meta) = esrl_nn::from_safetensors(bytes).map_err(value_err)?;
    let stated = esrl_learn::stated_action_rule(&meta).map_err(value_err)?;
    let rule = match greedy {
        Some(true) => ActionRule::Greedy,
        Some(false) => ActionRule::Sample,
        None => stated,
    };
    Ok(Policy { net, rule })
}

fn parse_method(method: &str, finite: bool) -> PyResult<Method> {
    if method == "auto" {
        return MethodChoice::Auto.resolve(finite).map_err(value_err);
    }
    // Exact on an infinite environment is refused when the check runs (TaskError::NotFinite).
    serde_json::from_value(serde_json::Value::String(method.to_string())).map_err(|_| {
        value_err(format!(
            "method {method:?}: give auto, exact, okamoto, clopper-pearson, bernstein, betting, wilson or chow-robbins"
        ))
    })
}

/// The per-region results as a dict of equal-length lists (pandas.DataFrame takes it).
fn results_dict<'py>(
    py: Python<'py>,
    results: &[RegionResult],
    guarantees: &[(Property, String)],
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("region", results.iter().map(|r| r.region).collect::<Vec<_>>())?;
    d.set_item("row", results.iter().map(|r| r.cell.0).collect::<Vec<_>>())?;
    d.set_item("column", results.iter().map(|r| r.cell.1).collect::<Vec<_>>())?;
    d.set_item("selected", results.iter().map(|r| r.selected).collect::<Vec<_>>())?;
    for (prop, name) in [(Property::Goal, "goal"), (Property::Return, "return")] {
        let est: Vec<_> =
            results.iter().map(|r| if prop == Property::Goal { r.goal.clone() } else { r.ret.clone() }).collect();
        if est.iter().all(Option::is_none) {
            continue;
        }
        let get = |f: fn(&esrl_check::Estimate) -> f64| {
            est.iter().map(|e| e.as_ref().map_or(f64::NAN, f)).collect::<Vec<_>>()
        };
        d.set_item(name, get(|e| e.value))?;
        d.set_item(format!("{name}_lo"), get(|e| e.lo))?;
        d.set_item(format!("{name}_hi"), get(|e| e.hi))?;
        d.set_item(format!("{name}_runs"), est.iter().map(|e| e.as_ref().map_or(0, |e| e.runs)).collect::<Vec<_>>())?;
        let g = guarantees.iter().find(|(p, _)| *p == prop).map(|(_, g)| g.clone()).unwrap_or_default();
        d.set_item(format!("{name}_guarantee"), vec![g; results.len()])?;
    }
    Ok(d)
}

/// The policy argument of [`check`] as `kind` says ("path", "bytes" or "callable"), with
/// the hash of the bytes it was read from.
fn policy_arg(
    policy: Bound<'_, PyAny>,
    kind: &str,
    greedy: Option<bool>,
    n_in: usize,
    n_act: usize,
) -> PyResult<(PolicyArg, Option<String>)> {
    Ok(match kind {
        "path" => {
            let path: std::path::PathBuf = policy.extract()?;
            let bytes = read_policy_file(&path)?;
            let policy =
                policy_from_bytes(&bytes, greedy).map_err(|e| value_err(format!("{}: {e}", path.display())))?;
            (PolicyArg::Net(policy), Some(esrl_report::results::policy_hash(&bytes)))
        }
        "bytes" => {
            let bytes: Vec<u8> = policy.extract()?;
            (PolicyArg::Net(policy_from_bytes(&bytes, greedy)?), Some(esrl_report::results::policy_hash(&bytes)))
        }
        "callable" => {
            if !policy.is_callable() {
                return Err(value_err("policy is not callable"));
            }
            let controller = PyController {
                f: policy.unbind(),
                n_in,
                n_act,
                failed: std::sync::atomic::AtomicBool::new(false),
                error: Mutex::new(None),
            };
            (PolicyArg::Callable(controller), None)
        }
        other => return Err(value_err(format!("policy kind {other:?}"))),
    })
}

/// Refuses an empty region list and work limits that are not positive.
fn check_limits(regions: &[usize], max_steps: f64, max_states: usize) -> PyResult<()> {
    if regions.is_empty() {
        return Err(value_err("regions is empty: give 'all', 'selected' or at least one region index"));
    }
    if !(max_steps > 0.0 && max_steps.is_finite()) {
        return Err(value_err(format!(
            "max_steps = {max_steps}: give a positive number of simulated steps (default 1e11)"
        )));
    }
    if max_states == 0 {
        return Err(value_err("max_states must be at least 1 (default 5,000,000)"));
    }
    Ok(())
}

/// The properties named `goal` and `return`.
fn parse_properties(properties: &[String]) -> PyResult<Vec<Property>> {
    properties
        .iter()
        .map(|p| match p.as_str() {
            "goal" => Ok(Property::Goal),
            "return" => Ok(Property::Return),
            other => Err(value_err(format!("property {other:?}: goal, return or both"))),
        })
        .collect()
}

/// Worker threads of a check: one for a Python callable (it holds the GIL while it runs:
/// more threads would only wait), else as given (at least 1, at most 8 per core) or all cores.
fn check_threads(policy: &PolicyArg, threads: Option<usize>) -> PyResult<usize> {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    match (policy, threads) {
        (PolicyArg::Callable(_), _) => Ok(1),
        (_, Some(0)) => Err(value_err("threads must be at least 1")),
        (_, Some(n)) if n > 8 * cores.max(8) => {
            Err(value_err(format!("threads = {n}: at most 8 per core on this machine")))
        }
        (_, Some(n)) => Ok(n),
        (_, None) => Ok(cores),
    }
}

/// The policy argument of [`check`]: a file path, safetensors bytes, or a callable.
enum PolicyArg {
    Net(Policy),
    Callable(PyController),
}

/// `check(env, policy, kind, properties, regions, method, eps, eps_return, kappa, seed,
/// simultaneous, threads, max_steps, max_states, greedy)`: per-region results as a dict of
/// lists. `kind` is "path", "bytes" or "callable".
#[pyfunction]
#[pyo3(signature = (env, policy, kind, properties, regions=None, method="auto", eps=0.01, eps_return=None, kappa=0.05, seed=1, simultaneous=false, threads=None, max_steps=esrl_check::DEFAULT_MAX_STEPS, max_states=esrl_check::DEFAULT_MAX_STATES, greedy=None, out=None, label=None))]
#[allow(clippy::too_many_arguments)] // the checker's whole task, as keyword arguments
fn check<'py>(
    py: Python<'py>,
    env: &Env,
    policy: Bound<'py, PyAny>,
    kind: &str,
    properties: Vec<String>,
    regions: Option<Vec<usize>>,
    method: &str,
    eps: f64,
    eps_return: Option<f64>,
    kappa: f64,
    seed: u64,
    simultaneous: bool,
    threads: Option<usize>,
    max_steps: f64,
    max_states: usize,
    greedy: Option<bool>,
    out: Option<std::path::PathBuf>,
    label: Option<String>,
) -> PyResult<Bound<'py, PyDict>> {
    let started = std::time::Instant::now();
    let env_kind = env.core.kind();
    let finite = env_kind.is_finite();
    let (n_in, n_act, n_regions, horizon, gamma) = with_core!(&env.core, c => (
        c.env.obs_len(),
        c.env.n_actions(),
        c.env.n_regions(),
        c.horizon,
        c.env.task_defaults().gamma
    ));
    let (policy, policy_hash) = policy_arg(policy, kind, greedy, n_in, n_act)?;
    let properties = parse_properties(&properties)?;
    let method = parse_method(method, finite)?;
    let regions = regions.unwrap_or_else(|| (0..n_regions).collect());
    check_limits(&regions, max_steps, max_states)?;
    let task = CheckTask {
        properties,
        regions,
        method,
        eps_goal: eps,
        eps_return: eps_return.unwrap_or(env_kind.task_defaults().eps_return),
        kappa,
        simultaneous,
        seed,
        horizon,
        gamma,
        clamp_return: None,
    };
    let controller: &dyn Controller = match &policy {
        PolicyArg::Net(p) => p,
        PolicyArg::Callable(c) => c,
    };
    let threads = check_threads(&policy, threads)?;
    let result = run_task(py, env, controller, &task, threads, max_states, max_steps)?;
    if let PolicyArg::Callable(c) = &policy {
        if let Some(e) = c.error.lock().unwrap_or_else(|e| e.into_inner()).take() {
            return Err(e);
        }
    }
    let results = result.map_err(value_err)?;
    let guarantees = with_core!(&env.core, c => task.guarantees(&*c.env));
    let dict = results_dict(py, &results, &guarantees)?;
    if let Some(out) = out {
        let about = About {
            policy: label.unwrap_or_else(|| kind.to_string()),
            policy_hash,
            env_kind,
            map: env.map.clone(),
            noise: env.noise,
            obstacles: env.obstacles,
            action_rule: match &policy {
                PolicyArg::Net(p) => p.rule.as_str().to_string(),
                PolicyArg::Callable(_) => "python callable".to_string(),
            },
        };
        let outcome = Outcome { chain: None, seconds: started.elapsed().as_secs_f64(), threads, optimum: None };
        write_check(env, about, task, results, outcome, &out)?;
    }
    Ok(dict)
}

/// Runs `task` for `controller` on `env`'s environment (exact or statistical on `threads`
/// threads) beside Python's main thread, which a Ctrl-C reaches: a KeyboardInterrupt stops it
/// and is raised; the check's own failure is the inner error.
fn run_task(
    py: Python<'_>,
    env: &Env,
    controller: &dyn Controller,
    task: &CheckTask,
    threads: usize,
    max_states: usize,
    max_steps: f64,
) -> PyResult<Result<Vec<RegionResult>, String>> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    interruptible(py, &stop, || {
        if task.method == Method::Exact {
            match &env.core {
                AnyCore::Rt(c) => esrl_check::check_exact_within(&*c.env, controller, task, max_states, max_steps)
                    .map(|r| r.0)
                    .map_err(|e| e.to_string()),
                AnyCore::Mg(_) => Err(esrl_check::TaskError::NotFinite.to_string()),
            }
        } else {
            with_core!(&env.core, c => {
                task.check_work(&*c.env, max_steps).map_err(|e| e.to_string())?;
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|e| e.to_string())?;
                pool.install(|| esrl_check::check_statistical_until(&*c.env, controller, task, &|| {}, &stop))
                    .map_err(|e| e.to_string())
            })
        }
    })
}

/// The files `esrl check` writes (results.json, results.csv, heat maps) into `out`.
fn write_check(
    env: &Env,
    about: About,
    task: CheckTask,
    results: Vec<RegionResult>,
    outcome: Outcome,
    out: &std::path::Path,
) -> PyResult<()> {
    let file = with_core!(&env.core, c => results_file(&*c.env, about, task, results, outcome));
    std::fs::create_dir_all(out).map_err(|e| value_err(format!("cannot create {}: {e}", out.display())))?;
    with_core!(&env.core, c => esrl_report::results::write_results(&*c.env, &file, out))
        .map_err(|e| PyRuntimeError::new_err(format!("cannot write results into {}: {e}", out.display())))
}

/// A policy file's bytes (a regular file within the command line's size limit).
fn read_policy_file(path: &std::path::Path) -> PyResult<Vec<u8>> {
    if !path.exists() {
        return Err(PyFileNotFoundError::new_err(format!("policy file {} does not exist", path.display())));
    }
    esrl_env::files::read_limited(path, esrl_run::subject::MAX_POLICY_BYTES, "policy file")
        .map_err(|e| value_err(format!("{}: {e}", path.display())))
}

/// Reads a policy file's network: `(layer sizes, metadata)`; raises on a bad file.
#[pyfunction]
fn policy_info(path: std::path::PathBuf) -> PyResult<(Vec<usize>, std::collections::BTreeMap<String, String>)> {
    let bytes = read_policy_file(&path)?;
    let (net, meta) = esrl_nn::from_safetensors(&bytes).map_err(|e| value_err(format!("{}: {e}", path.display())))?;
    esrl_learn::stated_action_rule(&meta).map_err(|e| value_err(format!("{}: {e}", path.display())))?;
    let spec = net.spec();
    let mut sizes = vec![spec.input];
    sizes.extend(&spec.hidden);
    sizes.push(spec.output);
    Ok((sizes, meta))
}

/// Runs an `esrl` command line in this process (`args` without the program name); returns
/// its exit status. Output goes to this process's stdout and stderr.
#[pyfunction]
#[pyo3(signature = (args, embedded=true))]
fn run_cli(py: Python<'_>, args: Vec<String>, embedded: bool) -> PyResult<i32> {
    as_child_command(py)?;
    if embedded {
        embed();
    }
    let argv: Vec<String> = std::iter::once("esrl".to_string()).chain(args).collect();
    let code = py.detach(|| esrl::run(argv));
    match take_pending() {
        Some(e) => Err(e),
        None => Ok(code),
    }
}

/// A KeyboardInterrupt (or another error of a Python signal handler) raised while an
/// embedded command ran, kept for its caller.
static PENDING: Mutex<Option<PyErr>> = Mutex::new(None);

fn take_pending() -> Option<PyErr> {
    PENDING.lock().unwrap_or_else(|e| e.into_inner()).take()
}

/// Starts an embedded command: Ctrl-C reaches it through [`python_stop_requested`].
fn embed() {
    take_pending();
    esrl_run::interrupt::embed(python_stop_requested);
}

/// The embedded commands' stop poll: runs Python's signal handlers (on the main thread,
/// where training runs); an error they raise is kept and means stop.
fn python_stop_requested() -> bool {
    Python::attach(|py| match py.check_signals() {
        Ok(()) => false,
        Err(e) => {
            *PENDING.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
            true
        }
    })
}

/// Runs `work` on a thread of its own while this thread (Python's main thread, the only one
/// that runs signal handlers) runs Python's signal handlers every 50 ms; the error one raises
/// (a KeyboardInterrupt) sets `stop`, which `work` obeys, and is returned once it has ended.
fn interruptible<T: Send>(
    py: Python<'_>,
    stop: &std::sync::atomic::AtomicBool,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    let mut interrupt: Option<PyErr> = None;
    let poll = || match Python::attach(|py| py.check_signals()) {
        Ok(()) => false,
        Err(e) => {
            interrupt = Some(e);
            true
        }
    };
    let out = py.detach(|| esrl_run::interrupt::beside(std::time::Duration::from_millis(50), stop, poll, work));
    if let Some(e) = interrupt {
        return Err(e);
    }
    out.map_err(|_| PyRuntimeError::new_err("the check's worker thread panicked"))
}

/// Child esrl processes (a sweep's runs) start as this interpreter with `-m esrl`.
fn as_child_command(py: Python<'_>) -> PyResult<()> {
    let exe: String = py.import("sys")?.getattr("executable")?.extract()?;
    esrl_run::process::set_self_command(vec![exe.into(), "-m".into(), "esrl".into()]);
    Ok(())
}

/// Runs an `esrl` command line in this process and raises its failure: `ValueError` for
/// refused arguments and settings (exit status 1 or 2), `RuntimeError` otherwise (an
/// interrupt: 130), with the command line's message.
#[pyfunction]
fn run_cli_checked(py: Python<'_>, args: Vec<String>) -> PyResult<()> {
    as_child_command(py)?;
    embed();
    let argv: Vec<String> = std::iter::once("esrl".to_string()).chain(args).collect();
    py.detach(|| esrl::try_run(argv)).map_err(|f| {
        // Stopped by Ctrl-C: the KeyboardInterrupt itself, once the run is saved.
        if let Some(e) = take_pending() {
            return e;
        }
        let msg = f.message.trim().trim_start_matches("error: ").to_string();
        if f.code == 1 || f.code == 2 {
            value_err(msg)
        } else {
            PyRuntimeError::new_err(format!("{msg} (exit status {})", f.code))
        }
    })
}

/// The esrl version.
#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

/// The module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    m.add_class::<VecEnv>()?;
    m.add_function(wrap_pyfunction!(check, m)?)?;
    m.add_function(wrap_pyfunction!(policy_info, m)?)?;
    m.add_function(wrap_pyfunction!(run_cli, m)?)?;
    m.add_function(wrap_pyfunction!(run_cli_checked, m)?)?;
    m.add_function(wrap_pyfunction!(version, m)?)?;
    Ok(())
}
