"""The esrl Python package against independent expectations: Gymnasium's own checker, the
command line's answers for the same model and weights, a NumPy forward pass of the same
network, and Stable-Baselines3 training on the environment."""
import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import esrl

HERE = os.path.dirname(__file__)


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """A DQN trained on tiny by esrl.train (the command line's training, in-process)."""
    out = tmp_path_factory.mktemp("runs") / "tiny-dqn"
    run = esrl.train(map="tiny", episodes=1500, seed=3, out=str(out))
    assert os.path.exists(os.path.join(run, "policy.safetensors"))
    assert os.path.exists(os.path.join(run, "check", "results.json"))
    return run


def tensors(path):
    from safetensors.numpy import load_file

    return load_file(path)


def numpy_policy(t):
    """Greedy actions of esrl's tensor layout, computed by NumPy."""

    def act(obs):
        x = obs
        i = 0
        while f"hidden.{i}.weight" in t:
            x = np.maximum(x @ t[f"hidden.{i}.weight"].T + t[f"hidden.{i}.bias"], 0.0)
            i += 1
        return (x @ t["out.weight"].T + t["out.bias"]).argmax(axis=1)

    return act


def test_both_environments_pass_gymnasiums_checker():
    from gymnasium.utils.env_checker import check_env

    for env in [esrl.make("racetrack", map="maze"), esrl.make("minigrid"), gym.make("esrl/Racetrack-v0", map="tiny").unwrapped]:
        check_env(env, skip_render_check=True)
    env = gym.make("esrl/MiniGrid-DynamicObstacles-v0")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (385,) and env.action_space.n == 3


def test_reset_options_terminated_and_truncated():
    env = esrl.make("racetrack", map="maze")
    obs, info = env.reset(seed=5, options={"state": [27, 29, 0, 0]})
    assert info["state"] == [27, 29, 0, 0] and obs[0] == 27 and obs[1] == 29
    obs, info = env.reset(options={"region": 3})
    assert info["region"] == 3
    x, y = env.region_cells[7]
    _, info = env.reset(options={"start": (x, y)})
    assert info["region"] == 7
    # The same seed, the same episode.
    a = [env.reset(seed=11)[0]] + [env.step(4)[0] for _ in range(5)]
    b = [env.reset(seed=11)[0]] + [env.step(4)[0] for _ in range(5)]
    assert all(np.array_equal(u, v) for u, v in zip(a, b))
    # Standing still on maze never terminates: truncated at T = 100, not terminated.
    env.reset(seed=1, options={"state": [27, 29, 0, 0]})
    env = esrl.make("racetrack", map="maze", noise=0.0)
    env.reset(options={"state": [27, 29, 0, 0]})
    for t in range(100):
        _, _, terminated, truncated, _ = env.step(4)
        assert not terminated
        assert truncated == (t == 99)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(4)
    # Accelerating along the row into the wall terminates with the crash reward, and the
    # last observation is that of the state the crashing action was taken in.
    obs, _ = env.reset(options={"state": [27, 29, 0, 0]})
    for _ in range(20):
        before = obs
        obs, reward, terminated, truncated, info = env.step(7)
        if terminated:
            break
    assert terminated and not truncated and info["status"] == "crash" and reward == -50.0
    np.testing.assert_array_equal(obs, before)


def test_bad_arguments_raise_python_exceptions_with_the_command_lines_messages():
    with pytest.raises(ValueError, match="no shipped map"):
        esrl.make("racetrack", map="nowhere")
    with pytest.raises(FileNotFoundError):
        esrl.make("racetrack", map="missing/file.track")
    with pytest.raises(ValueError, match="racetrack"):
        esrl.make("atari")
    env = esrl.make("racetrack", map="tiny")
    with pytest.raises(ValueError, match="region 99"):
        env.reset(options={"region": 99})
    with pytest.raises(ValueError, match="not a valid state"):
        env.reset(options={"state": [100, 100, 0, 0]})
    with pytest.raises(ValueError, match="'region', 'start' or 'state'"):
        env.reset(options={"cell": 1})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action = 9: give 0 to 8"):
        env.step(9)
    with pytest.raises(ValueError, match="dqn.lr"):
        esrl.train(map="tiny", episodes=10, set={"dqn.lr": -1.0}, out=os.path.join(HERE, "never"))
    assert not os.path.exists(os.path.join(HERE, "never"))


def test_transitions_equal_the_command_lines_json_service():
    env = esrl.make("racetrack", map="maze")
    # States along random episodes, with velocities; every action.
    queries = []
    rng = np.random.default_rng(1)
    for seed in range(20):
        env.reset(seed=seed)
        for _ in range(5):
            state = env.unwrapped._core.state
            if state is None:
                break
            queries.append((state, int(rng.integers(0, 9))))
            env.step(int(rng.integers(0, 9)))
    lines = "".join(json.dumps({"state": s, "action": a}) + "\n" for s, a in queries)
    cli = subprocess.run(
        [sys.executable, "-c", "import esrl; esrl.main()", "env", "transitions", "--map", "maze"],
        input=lines, capture_output=True, text=True, check=True,
    )
    assert len(cli.stdout.splitlines()) == len(queries) > 50
    for (state, action), line in zip(queries, cli.stdout.splitlines()):
        want = json.loads(line)["outcomes"]
        got = env.unwrapped.transitions(state, action)
        assert len(got) == len(want)
        for g, w in zip(got, want):
            assert g["p"] == pytest.approx(w["p"]) and g["state"] == w["state"] and g["reward"] == w["reward"]


def test_check_of_a_file_equals_the_command_lines_check(tiny_run):
    env = esrl.make("racetrack", map="tiny")
    res = esrl.check(os.path.join(tiny_run, "policy.safetensors"), env, property="both")
    cli = json.load(open(os.path.join(tiny_run, "check", "results.json")))
    goal = [r["goal"]["value"] for r in cli["regions"]]
    ret = [r["ret"]["value"] for r in cli["regions"]]
    np.testing.assert_allclose(res["goal"], goal, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["return"], ret, rtol=0, atol=1e-9)
    assert len(res["region"]) == 19 and res["goal_guarantee"][0].startswith("exact")
    # The same files as the command line's check.
    out = os.path.join(tiny_run, "py-check")
    esrl.check(numpy_policy(tensors(os.path.join(tiny_run, "policy.safetensors"))), env, property="both", out=out)
    again = json.load(open(os.path.join(out, "results.json")))
    assert [r["goal"]["value"] for r in again["regions"]] == goal
    for f in ["results.csv", "heatmap-goal.png", "heatmap-goal.svg", "heatmap-return.png"]:
        assert os.path.exists(os.path.join(out, f)), f


def test_a_torch_module_is_checked_like_the_same_weights_saved_as_safetensors(tiny_run, tmp_path):
    torch = pytest.importorskip("torch") if not os.environ.get("ESRL_PYTHON_TESTS") else __import__("torch")
    import torch.nn as nn
    from safetensors.torch import save_file

    t = tensors(os.path.join(tiny_run, "policy.safetensors"))
    seq = nn.Sequential(nn.Linear(15, 64), nn.ReLU(), nn.Linear(64, 64), nn.ReLU(), nn.Linear(64, 9))
    names = {"0": "hidden.0", "2": "hidden.1", "4": "out"}
    seq.load_state_dict({f"{i}.{p}": torch.from_numpy(t[f"{n}.{p}"]) for i, n in names.items() for p in ("weight", "bias")})
    # The module perturbed a little, so it is not the trained file itself.
    with torch.no_grad():
        seq[0].bias.add_(0.01)
    path = tmp_path / "seq.safetensors"
    save_file({f"{n}.{p}": seq.state_dict()[f"{i}.{p}"] for i, n in names.items() for p in ("weight", "bias")}, str(path))
    out = tmp_path / "cli"
    assert esrl.cli(["check", str(path), "--map", "tiny", "--property", "both", "--out", str(out), "--quiet"]) == 0
    cli = json.load(open(out / "results.json"))
    env = esrl.make("racetrack", map="tiny")
    res = esrl.check(seq, env, property="both")
    np.testing.assert_array_equal(res["goal"], [r["goal"]["value"] for r in cli["regions"]])
    np.testing.assert_array_equal(res["return"], [r["ret"]["value"] for r in cli["regions"]])
    with pytest.raises(ValueError, match="Tanh"):
        esrl.check(nn.Sequential(nn.Linear(15, 9), nn.Tanh()), env)


def test_a_python_callable_gives_the_native_networks_results(tiny_run):
    env = esrl.make("racetrack", map="tiny")
    path = os.path.join(tiny_run, "policy.safetensors")
    act = numpy_policy(tensors(path))
    for method in ["exact", "clopper-pearson", "okamoto"]:
        native = esrl.check(path, env, property="both", method=method, eps=0.05, eps_return=5.0)
        py = esrl.check(act, env, property="both", method=method, eps=0.05, eps_return=5.0)
        for k in native:
            np.testing.assert_array_equal(native[k], py[k], err_msg=f"{method}: {k}")
    calls = []

    def bad(obs):
        calls.append(len(obs))
        return np.zeros(len(obs) + 1, dtype=int)

    with pytest.raises(ValueError, match="returned"):
        esrl.check(bad, env, method="okamoto", eps=0.1)
    assert len(calls) == 1  # the first error stops the calls

    def raises(obs):
        raise KeyError("from the policy")

    with pytest.raises(KeyError, match="from the policy"):
        esrl.check(raises, env, method="okamoto", eps=0.1)
    # Booleans are no actions (they passed as 0 and 1).
    with pytest.raises(TypeError, match="booleans"):
        esrl.check(lambda obs: np.zeros(len(obs), dtype=bool), env, method="okamoto", eps=0.1)

    class LooksLikeTorch:
        """A callable with state_dict() and modules() that is no torch module: it was once
        sent to the PyTorch converter (ModuleNotFoundError without torch)."""

        def state_dict(self):
            return {}

        def modules(self):
            return iter(())

        def __call__(self, obs):
            return act(obs)

    like = esrl.check(LooksLikeTorch(), env, property="both", method="exact")
    native = esrl.check(path, env, property="both", method="exact")
    for k in native:
        np.testing.assert_array_equal(native[k], like[k], err_msg=k)


def test_the_vector_env_steps_like_single_envs_and_autoresets_on_the_next_step():
    n = 8
    venv = esrl.make_vec("racetrack", n, map="tiny")
    obs, _ = venv.reset(seed=100)
    singles = [esrl.make("racetrack", map="tiny") for _ in range(n)]
    sobs = [e.reset(seed=100 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(sobs))
    rng = np.random.default_rng(0)
    pending = [False] * n
    saw_reset = False
    for _ in range(300):
        actions = rng.integers(0, 9, size=n)
        obs, rew, term, trunc, _ = venv.step(actions)
        for i, e in enumerate(singles):
            if pending[i]:
                o, _ = e.reset()
                assert rew[i] == 0 and not term[i] and not trunc[i]
                pending[i] = False
                saw_reset = True
            else:
                o, r, te, tr, _ = e.step(int(actions[i]))
                assert (rew[i], term[i], trunc[i]) == (r, te, tr)
                pending[i] = te or tr
            np.testing.assert_array_equal(obs[i], o)
    assert saw_reset
    assert obs.dtype == np.float32 and obs.shape == (n, 15)


def test_a_million_sub_environments_share_one_map():
    # Each sub-environment once cloned the map's tables: 2**20 of them on maze took 46 GB.
    script = (
        "import esrl, resource\n"
        "v = esrl.make_vec('racetrack', 2**20, map='maze')\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout) < 1_000_000, f"{done.stdout} KB"
    # Sub-environments reset without seeds draw from streams of their own.
    obs, _ = esrl.make_vec("racetrack", 8, map="maze").reset()
    assert len({o.tobytes() for o in obs}) > 1


def test_stable_baselines3_dqn_trains_on_racetrack_and_its_policy_is_checked():
    sb3 = pytest.importorskip("stable_baselines3") if not os.environ.get("ESRL_PYTHON_TESTS") else __import__("stable_baselines3")
    env = esrl.make("racetrack", map="tiny")
    model = sb3.DQN("MlpPolicy", env, learning_starts=200, buffer_size=5000, seed=0, verbose=0)
    model.learn(total_timesteps=3000)
    res = esrl.check(lambda obs: model.predict(obs, deterministic=True)[0], env, property="goal", method="exact")
    assert res["goal"].shape == (19,) and np.all((res["goal"] >= 0) & (res["goal"] <= 1))


def test_a_hostile_review_found_these(tmp_path, tiny_run):
    torch = __import__("torch")
    import torch.nn as nn

    env = esrl.make("racetrack", map="tiny")
    path = os.path.join(tiny_run, "policy.safetensors")
    # A check inside a callable policy used to deadlock on a lock held during the call.
    script = (
        "import esrl, numpy as np\n"
        f"env = esrl.make('racetrack', map='tiny')\n"
        "def f(o):\n"
        f"    esrl.check({path!r}, env, regions=[0], method='okamoto', eps=0.2)\n"
        "    return np.full(len(o), 8)\n"
        "r = esrl.check(f, env, regions=[0, 1, 2], method='okamoto', eps=0.2)\n"
        "print(len(r['goal']))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "3", done.stderr
    # Layer orders and forward passes that are not the network the weights describe.
    for bad in [
        nn.Sequential(nn.Linear(15, 9), nn.Linear(9, 9)),
        nn.Sequential(nn.Linear(15, 9), nn.ReLU()),
        nn.Sequential(nn.ReLU(), nn.Linear(15, 9)),
    ]:
        with pytest.raises(ValueError, match="Linear, ReLU"):
            esrl.check(bad, env)

    class Tanh(nn.Module):
        def __init__(self):
            super().__init__()
            self.hidden = nn.ModuleList([nn.Linear(15, 8)])
            self.out = nn.Linear(8, 9)

        def forward(self, x):
            return self.out(torch.tanh(self.hidden[0](x)))

    with pytest.raises(ValueError, match="forward pass"):
        esrl.check(Tanh(), env)
    # Nested containers, Flatten and bias-free layers are the same function.
    nested = nn.Sequential(nn.Flatten(), nn.Sequential(nn.Linear(15, 8, bias=False), nn.ReLU()), nn.Linear(8, 9))
    assert esrl.check(nested, env)["goal"].shape == (19,)
    # Actions must be integers in range, one per environment.
    venv = esrl.make_vec("racetrack", 4, map="tiny")
    venv.reset(seed=0)
    with pytest.raises(TypeError, match="integers"):
        venv.step(np.array([1.9, 2.7, 3.2, 4.9]))
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((2, 2), dtype=int))
    with pytest.raises(ValueError, match="actions 0 to 8"):
        venv.step(np.array([0, 0, 0, 2**40]))
    env.reset(seed=0)
    with pytest.raises(TypeError, match="action must be an integer"):
        env.step(1.7)
    # Numbers out of range name their argument instead of an OverflowError.
    with pytest.raises(ValueError, match="region = -1"):
        env.reset(options={"region": -1})
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=-1)
    with pytest.raises(ValueError, match="start"):
        esrl.make("minigrid").reset(options={"start": (1 + 65536, 1)})
    # A vector env reset without a seed continues its streams: reproducible.
    a = [venv.reset(seed=5)[0], venv.reset()[0]]
    b = [venv.reset(seed=5)[0], venv.reset()[0]]
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    # A TimeLimit other than the environment's own T is refused by the checker.
    with pytest.raises(ValueError, match="TimeLimit of 5"):
        esrl.check(path, gym.make("esrl/Racetrack-v0", map="tiny", max_episode_steps=5))
    # train: values that start with '-' and strings with quotes reach the command line intact.
    with pytest.raises(ValueError, match="episodes"):
        esrl.train(map="tiny", episodes=-5, out=str(tmp_path / "neg"))
    with pytest.raises(ValueError, match='no\\\\npe|no\\npe'):
        esrl.train(map="tiny", episodes=10, set={"map": "no\npe"}, out=str(tmp_path / "q"))
    assert esrl.cli(a for a in ["maps"]) == 0
    # Arguments meant as True/False take nothing else: force="False" once replaced a run.
    esrl.train(map="tiny", episodes=50, out=str(tmp_path / "keep"))
    with pytest.raises(TypeError, match="force must be True or False"):
        esrl.train(map="tiny", episodes=60, out=str(tmp_path / "keep"), force="False")
    assert "episodes = 50" in (tmp_path / "keep" / "config.toml").read_text()
    with pytest.raises(TypeError, match="simultaneous"):
        esrl.check(path, env, method="okamoto", eps=0.2, simultaneous="no")
    with pytest.raises(TypeError, match="noise must be a number"):
        esrl.make("racetrack", map="tiny", noise=True)
    with pytest.raises(TypeError, match="noise must be a number"):
        esrl.make_vec("racetrack", 2, map="tiny", noise=True)
    # A DQN policy edited to sample its actions was checked as a sampling policy: refused by
    # its checksum, and without the checksum by the algorithm that wrote it.
    raw = open(path, "rb").read()
    n = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8 : 8 + n])
    for drop_checksum, match in [(False, "checksum"), (True, "disagrees with algorithm")]:
        h = json.loads(json.dumps(header))
        h["__metadata__"]["action_rule"] = "sample"
        if drop_checksum:
            del h["__metadata__"]["checksum"]
        text = json.dumps(h).encode()
        text += b" " * (-len(text) % 8)
        edited = tmp_path / f"edited-{drop_checksum}.safetensors"
        edited.write_bytes(len(text).to_bytes(8, "little") + text + raw[8 + n :])
        with pytest.raises(ValueError, match=match):
            esrl.load_policy(edited)
        with pytest.raises(ValueError, match=match):
            esrl.check(str(edited), env)


def test_ctrl_c_stops_check_and_train_at_once_and_leaves_a_resumable_run(tmp_path, tiny_run):
    # Both once ran on for 40 s and more after Ctrl-C.
    import signal
    import time

    path = os.path.join(tiny_run, "policy.safetensors")
    out = tmp_path / "long"
    # The command line in-process too: a statistical check, and a sweep (which ran every run
    # to its end before the KeyboardInterrupt came).
    sweep = tmp_path / "long.toml"
    sweep.write_text('[fixed]\nepisodes = 10000000\n[axes]\nmap = ["tiny"]\nseed = [1, 2]\n')
    cli_check = ["check", path, "--method", "okamoto", "--eps", "0.0003", "--quiet", "--out", str(tmp_path / "c")]
    cli_sweep = ["sweep", "run", str(sweep), "--out", str(tmp_path / "sw"), "--jobs", "1", "--quiet"]
    for name, call, limit in [
        ("check", f"esrl.check({path!r}, esrl.make('racetrack', map='tiny'), method='okamoto', eps=3e-4)", 3),
        ("train", f"esrl.train(map='tiny', episodes=10**7, out={str(out)!r})", 3),
        ("cli check", f"esrl.cli({cli_check!r})", 5),
        ("cli sweep run", f"esrl.cli({cli_sweep!r})", 5),
    ]:
        script = f"import esrl\nprint('started', flush=True)\n{call}\nprint('finished')\n"
        p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert p.stdout.readline().strip() == "started"
        time.sleep(3)
        sent = time.monotonic()
        p.send_signal(signal.SIGINT)
        rest, err = p.communicate(timeout=120)
        waited = time.monotonic() - sent
        assert "KeyboardInterrupt" in err and "finished" not in rest, f"{name}: {err}"
        assert waited < limit, f"{name}: ended {waited:.1f} s after Ctrl-C"
    assert not (tmp_path / "sw" / ".sweep" / "state").exists() or not any(
        "failed" in f.read_text() for f in (tmp_path / "sw" / ".sweep" / "state").iterdir()
    )
    # The interrupted run is saved as the command line leaves it: no half-written file, and it
    # resumes from where it stopped.
    assert not [f for f in out.rglob("*.tmp")]
    done = sum(1 for _ in open(out / "metrics.csv")) - 1
    assert done > 0
    assert esrl.cli(["train", "--resume", str(out), "--stop-after", str(done + 5), "--quiet"]) == 0
    assert sum(1 for _ in open(out / "metrics.csv")) - 1 == done + 5


def test_a_sweep_from_python_runs_its_runs_with_this_interpreter(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[fixed]\nepisodes = 100\n[axes]\nmap = ["tiny"]\nseed = [1, 2]\n')
    out = tmp_path / "out"
    assert esrl.cli(["sweep", "run", str(f), "--out", str(out), "--jobs", "1", "--quiet"]) == 0
    assert (out / "runs" / "tiny-dqn-seed2" / "policy.safetensors").exists()
