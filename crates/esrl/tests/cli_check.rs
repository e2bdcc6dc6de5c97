//! `esrl check`, `esrl optimal`, `esrl plot heatmap` and `esrl export-chain` end to end, and checking a
//! policy written the way PyTorch writes an `nn.Sequential`.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn esrl(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_esrl")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("esrl-check-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn results(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn check_a_trained_run_exactly_and_statistically() {
    let run = dir("run");
    let (ok, err) = esrl(&["train", "--map", "tiny", "--episodes", "300", "--out", s(&run), "--quiet"]);
    assert!(ok, "{err}");
    let (ok, err) = esrl(&["check", s(&run), "--quiet"]);
    assert!(ok, "{err}");
    assert!(err.contains("induced chain:"), "{err}");
    let out = run.join("check");
    for f in [
        "results.json",
        "results.csv",
        "heatmap-goal.png",
        "heatmap-goal.svg",
        "heatmap-return.png",
        "heatmap-return.svg",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let exact = results(&out.join("results.json"));
    assert_eq!(exact["regions"].as_array().unwrap().len(), 19);
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), 20);
    // Statistical check of the same policy: the exact values lie in (nearly) all intervals.
    let stat_dir = dir("stat");
    let (ok, err) = esrl(&[
        "check",
        s(&run),
        "--method",
        "clopper-pearson",
        "--eps",
        "0.05",
        "--eps-return",
        "10",
        "--out",
        s(&stat_dir),
        "--quiet",
    ]);
    assert!(ok, "{err}");
    let stat = results(&stat_dir.join("results.json"));
    let mut misses = 0;
    for (e, r) in exact["regions"].as_array().unwrap().iter().zip(stat["regions"].as_array().unwrap()) {
        for key in ["goal", "ret"] {
            let v = e[key]["value"].as_f64().unwrap();
            let (lo, hi) = (r[key]["lo"].as_f64().unwrap(), r[key]["hi"].as_f64().unwrap());
            misses += (v < lo - 1e-9 || v > hi + 1e-9) as usize;
            assert!(r[key]["runs"].as_u64().unwrap() > 0);
        }
    }
    assert!(misses <= 2, "{misses} of 38 intervals miss the exact value");
    assert!(stat["guarantees"][0][1].as_str().unwrap().contains("Clopper"));
    // Redraw from saved results.
    let pics = dir("pics");
    let (ok, err) = esrl(&["plot", "heatmap", s(&stat_dir.join("results.json")), "--out", s(&pics)]);
    assert!(ok, "{err}");
    assert_eq!(&std::fs::read(pics.join("heatmap-goal.png")).unwrap()[1..4], b"PNG");
    // Export the chain.
    let chain = dir("chain");
    let (ok, err) = esrl(&["export-chain", s(&run), "--out", s(&chain)]);
    assert!(ok, "{err}");
    let drn = std::fs::read_to_string(chain.join("chain.drn")).unwrap();
    assert!(drn.contains("@type: DTMC") && drn.contains("init start_2_0"));
    for ext in ["tra", "lab", "sta", "srew"] {
        assert!(chain.join(format!("chain.{ext}")).exists());
    }
}

#[test]
fn impossible_parameters_are_refused() {
    let run = dir("bad");
    let (ok, err) = esrl(&["train", "--map", "tiny", "--episodes", "5", "--out", s(&run), "--quiet"]);
    assert!(ok, "{err}");
    let (ok, err) = esrl(&["check", s(&run), "--kappa", "1.2"]);
    assert!(!ok && err.contains("kappa = 1.2"), "{err}");
    let (ok, err) = esrl(&["check", s(&run), "--method", "magic"]);
    assert!(!ok && err.contains("invalid value 'magic' for '--method") && err.contains("clopper-pearson"), "{err}");
    let (ok, err) = esrl(&["check", s(&run), "--map", "maze"]);
    assert!(ok, "a tiny-trained 15-input policy runs on maze too: {err}");
    let (ok, err) =
        esrl(&["check", s(&run.join("policy.safetensors")), "--regions", "selected", "--map", "barto-small"]);
    assert!(!ok && err.contains("no selected regions"), "{err}");
    let (ok, err) = esrl(&["check", "/nonexistent/policy.safetensors"]);
    assert!(!ok && err.contains("cannot read policy file"), "{err}");
}

/// Reads an `nn.Sequential`-named file directly with the safetensors crate and builds the
/// network layer by layer, independently of esrl's loader.
fn sequential_reference(path: &Path) -> esrl_nn::Mlp {
    use safetensors::SafeTensors;
    let bytes = std::fs::read(path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let f32s = |n: &str| -> Vec<f32> {
        st.tensor(n).unwrap().data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    };
    let spec = esrl_nn::MlpSpec { input: 15, hidden: vec![8, 8], output: 9, head: esrl_nn::Head::Linear };
    let mut net = esrl_nn::Mlp::zeros(spec);
    for (l, (slot, idx)) in net.slots().to_vec().iter().zip([0, 2, 4]).enumerate() {
        net.set_weight(l, &f32s(&format!("{idx}.weight")));
        net.params[slot.b..slot.b + slot.n_out].copy_from_slice(&f32s(&format!("{idx}.bias")));
    }
    net
}

#[test]
fn foreign_sequential_policy_is_checked_exactly() {
    if !common::python_has("numpy, safetensors") {
        return;
    }
    let d = dir("torch");
    std::fs::create_dir_all(&d).unwrap();
    let seq = d.join("sequential.safetensors");
    // What torch.nn.Sequential(Linear(15,8), ReLU(), Linear(8,8), ReLU(), Linear(8,9)).state_dict()
    // saved with safetensors looks like: positional names, float32, weight [out, in].
    let script = format!(
        "import numpy as np\nfrom safetensors.numpy import save_file\nr = np.random.default_rng(3)\nt = {{}}\nfor i, (a, b) in zip([0, 2, 4], [(15, 8), (8, 8), (8, 9)]):\n    t[f'{{i}}.weight'] = (r.standard_normal((b, a)) * 0.3).astype('float32')\n    t[f'{{i}}.bias'] = (r.standard_normal(b) * 0.1).astype('float32')\nsave_file(t, '{}')\n",
        seq.display()
    );
    let st = Command::new("python3").args(["-c", &script]).status().unwrap();
    assert!(st.success());
    let conv = d.join("policy.safetensors");
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/from_sequential.py");
    let st = Command::new("python3")
        .args([s(&repo), s(&seq), s(&conv), "--env", "racetrack:tiny", "--map", "tiny"])
        .status()
        .unwrap();
    assert!(st.success());
    let out = d.join("check");
    let (ok, err) = esrl(&["check", s(&conv), "--out", s(&out), "--quiet"]);
    assert!(ok, "{err}");
    let got = results(&out.join("results.json"));
    let env = esrl_env::Racetrack::load("tiny", None).unwrap();
    let policy = esrl_nn::Policy { net: sequential_reference(&seq), rule: esrl_nn::ActionRule::Greedy };
    let task = esrl_check::CheckTask::exact(
        vec![esrl_check::Property::Goal, esrl_check::Property::Return],
        (0..19).collect(),
        100,
        0.99,
    );
    let (want, _) = esrl_check::check_exact(&env, &policy, &task).unwrap();
    for (g, w) in got["regions"].as_array().unwrap().iter().zip(&want) {
        assert_eq!(g["goal"]["value"].as_f64().unwrap(), w.goal.as_ref().unwrap().value);
        assert_eq!(g["ret"]["value"].as_f64().unwrap(), w.ret.as_ref().unwrap().value);
    }
}

#[test]
fn storm_confirms_the_exact_goal_probabilities() {
    if !common::python_has("stormpy") {
        return;
    }
    let run = dir("storm");
    let (ok, err) = esrl(&["train", "--map", "tiny", "--episodes", "400", "--out", s(&run), "--quiet"]);
    assert!(ok, "{err}");
    let chain = dir("storm-chain");
    let (ok, err) = esrl(&["export-chain", s(&run), "--out", s(&chain)]);
    assert!(ok, "{err}");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/storm_check.py");
    let out = Command::new("python3")
        .args([s(&script), s(&chain.join("chain.drn")), s(&run.join("check/results.json"))])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("19 regions"), "{text}");
}

#[test]
fn a_two_stream_dueling_network_from_pytorch_computes_what_numpy_computes() {
    if !common::python_has("numpy, safetensors") {
        return;
    }
    let d = dir("dueling");
    std::fs::create_dir_all(&d).unwrap();
    let src = d.join("dueling.safetensors");
    let want = d.join("q.json");
    // Two nn.Sequential streams `value` (15-8-8-1) and `advantage` (15-8-8-9), as a PyTorch
    // state_dict names them; numpy computes Q = V + A - mean(A) for 20 observations.
    let script = format!(
        "import json, numpy as np\nfrom safetensors.numpy import save_file\nr = np.random.default_rng(4)\nt = {{}}\nfor s, out in [('value', 1), ('advantage', 9)]:\n    for i, (a, b) in zip([0, 2, 4], [(15, 8), (8, 8), (8, out)]):\n        t[f'{{s}}.{{i}}.weight'] = (r.standard_normal((b, a)) * 0.3).astype('float32')\n        t[f'{{s}}.{{i}}.bias'] = (r.standard_normal(b) * 0.1).astype('float32')\nsave_file(t, '{src}')\nX = (r.standard_normal((20, 15)) * 3).astype('float32')\ndef run(s, x):\n    for i in [0, 2, 4]:\n        x = t[f'{{s}}.{{i}}.weight'].astype('float64') @ x + t[f'{{s}}.{{i}}.bias']\n        x = np.maximum(x, 0) if i < 4 else x\n    return x\nQ = [(run('value', x) + run('advantage', x) - run('advantage', x).mean()).tolist() for x in X.astype('float64')]\njson.dump({{'x': X.tolist(), 'q': Q}}, open('{want}', 'w'))\n",
        src = src.display(),
        want = want.display()
    );
    assert!(Command::new("python3").args(["-c", &script]).status().unwrap().success());
    let conv = d.join("policy.safetensors");
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/from_sequential.py");
    let st = Command::new("python3")
        .args([s(&repo), s(&src), s(&conv), "--env", "racetrack:tiny", "--map", "tiny"])
        .status()
        .unwrap();
    assert!(st.success());
    let (net, meta) = esrl_nn::from_safetensors(&std::fs::read(&conv).unwrap()).unwrap();
    assert_eq!(meta["streams"], "separate");
    assert_eq!(net.spec().describe(), "15-8-8-9 (dueling, two streams, mean-subtracted)");
    let j = results(&want);
    let mut sc = esrl_nn::Scratch::default();
    for (x, q) in j["x"].as_array().unwrap().iter().zip(j["q"].as_array().unwrap()) {
        let x: Vec<f32> = x.as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
        let got = net.forward_one(&x, &mut sc).to_vec();
        for (g, w) in got.iter().zip(q.as_array().unwrap()) {
            let w = w.as_f64().unwrap();
            assert!((*g as f64 - w).abs() < 1e-4 * (1.0 + w.abs()), "{got:?} vs {q:?}");
        }
    }
    // esrl writes the same names back, and reads its own file to the same network.
    let again = esrl_nn::to_safetensors(&net, &Default::default());
    assert_eq!(esrl_nn::from_safetensors(&again).unwrap().0, net);
    let (ok, err) = esrl(&["check", s(&conv), "--quiet", "--out", s(&d.join("check"))]);
    assert!(ok, "{err}");
}

/// Per region: (goal value, return value) of a results.json.
fn values(v: &serde_json::Value) -> Vec<(f64, f64)> {
    v["regions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["goal"]["value"].as_f64().unwrap(), r["ret"]["value"].as_f64().unwrap()))
        .collect()
}

#[test]
fn the_optimum_bounds_every_policy_and_grows_with_the_step_limit() {
    // A trained policy's exact values never exceed the optimum (value iteration over all
    // policies), region by region, for both properties; the optimal goal probability is
    // nondecreasing in T, and on the shipped Maze it is what an independent computation gave.
    let run = dir("opt-run");
    let (ok, err) = esrl(&["train", "--map", "tiny", "--episodes", "300", "--out", s(&run), "--quiet"]);
    assert!(ok, "{err}");
    let (opt, short) = (dir("opt"), dir("opt-short"));
    let (ok, err) = esrl(&["optimal", "--map", "tiny", "--out", s(&opt)]);
    assert!(ok, "{err}");
    let (ok, err) = esrl(&["optimal", "--map", "tiny", "--horizon", "5", "--out", s(&short)]);
    assert!(ok, "{err}");
    let policy = values(&results(&run.join("check/results.json")));
    let best = values(&results(&opt.join("results.json")));
    let best5 = values(&results(&short.join("results.json")));
    assert_eq!(policy.len(), best.len());
    for ((p, o), o5) in policy.iter().zip(&best).zip(&best5) {
        assert!(p.0 <= o.0 + 1e-12 && p.1 <= o.1 + 1e-9, "policy {p:?} above the optimum {o:?}");
        assert!(o5.0 <= o.0 + 1e-12, "goal within 5 steps {} above within 100 {}", o5.0, o.0);
    }
    assert!(best.iter().any(|o| o.0 > 0.5), "the tiny map's goal is reachable");
    // The run's own check carries the same optimum per region, and draws its regret maps.
    let beside = results(&run.join("check/results.json"))["optimum"]["regions"].clone();
    let beside: Vec<(f64, f64)> =
        beside.as_array().unwrap().iter().map(|r| (r[0].as_f64().unwrap(), r[1].as_f64().unwrap())).collect();
    assert_eq!(beside, best);
    for f in ["regret-goal.png", "regret-goal.svg", "regret-return.png", "regret-return.svg"] {
        assert!(run.join("check").join(f).exists(), "{f}");
    }
    // Maze: an independent value iteration (the baseline issue's) gave 0.974 and 77.3 on
    // average over the 606 regions, 0.969 and 75.3 over the 141 selected ones.
    let maze = dir("opt-maze");
    let (ok, err) = esrl(&["optimal", "--out", s(&maze)]);
    assert!(ok, "{err}");
    let m = results(&maze.join("results.json"));
    let (g, r) = (&m["goal_summary"], &m["return_summary"]);
    assert_eq!(g["regions"].as_u64(), Some(606));
    for (got, want, tol) in [
        (g["mean"].as_f64().unwrap(), 0.974, 5e-4),
        (g["mean_selected"].as_f64().unwrap(), 0.969, 5e-4),
        (r["mean"].as_f64().unwrap(), 77.3, 0.05),
        (r["mean_selected"].as_f64().unwrap(), 75.3, 0.05),
    ] {
        assert!((got - want).abs() <= tol, "{got} vs {want}");
    }
    let (ok, err) = esrl(&["optimal", "--env", "minigrid", "--out", s(&dir("opt-mg"))]);
    assert!(!ok && err.contains("finite environment") && err.contains("MiniGrid zigzag"), "{err}");
    // The optimum beside a check keeps within the check's state limit: here it is skipped,
    // with a note, and the check itself goes on.
    let small = dir("opt-small");
    let (ok, err) = esrl(&[
        "check",
        s(&run),
        "--method",
        "clopper-pearson",
        "--eps",
        "0.2",
        "--max-states",
        "10",
        "--out",
        s(&small),
        "--quiet",
    ]);
    assert!(ok && err.contains("the optimum is not shown"), "{err}");
    assert!(results(&small.join("results.json"))["optimum"].is_null());
}

#[test]
fn storm_confirms_the_optimal_goal_probability_of_every_maze_region() {
    if !common::python_has("stormpy") {
        return;
    }
    let opt = dir("opt-storm");
    let (ok, err) = esrl(&["optimal", "--map", "maze", "--drn", "--out", s(&opt)]);
    assert!(ok, "{err}");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/storm_check.py");
    let out = Command::new("python3")
        .args([s(&script), s(&opt.join("mdp.drn")), s(&opt.join("results.json")), "--pmax"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("606 regions"), "{text}");
}
