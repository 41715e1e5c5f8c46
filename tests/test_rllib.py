"""RLlib on a Ray cluster: the env seeding rule, and one PPO iteration of two env runners on a local cluster."""

import importlib.util
import json
import os
import pathlib
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest

# a skip without importing ray (an import of ray.rllib takes seconds, even for deselected tests)
if importlib.util.find_spec("ray") is None:
    pytest.skip("ray is not installed (the [ray] extra)", allow_module_level=True)

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "examples" / "train_rllib.py"
#: Longest wait for ``ray start`` to report its node up [s].
START_TIMEOUT_S = 120


def _train_rllib():
    spec = importlib.util.spec_from_file_location("example_train_rllib", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_seed_for_gives_every_env_of_every_runner_its_own_seed():
    seed_for = _train_rllib().seed_for
    seeds = [seed_for(s, r, e) for s in (0, 1, 7) for r in range(5) for e in range(4)]
    assert len(set(seeds)) == len(seeds)
    # RLlib's own rule (run seed + runner index, then + env index in the vector env) repeats here
    assert seed_for(0, 1, 1) != seed_for(0, 2, 0)
    assert seed_for(3, 2, 1) == seed_for(3, 2, 1)
    assert all(isinstance(s, int) and s >= 0 for s in seeds)
    for bad in [(-1, 0, 0), (0, -1, 0), (0, 10_000, 0), (0, 0, -1), (0, 0, 1_000)]:
        with pytest.raises(ValueError):
            seed_for(*bad)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_cluster():
    """A one-node Ray cluster on loopback (2 CPUs, no dashboard); yields what a driver's environment needs.

    That is its address (``RAY_ADDRESS``) and the cluster's own authentication token
    (``RAY_AUTH_TOKEN``): Ray 2.61's ``ray start --head`` refuses to start with token
    authentication on and no token. ``ray start --block`` runs in its own process group; the
    fixture ends that group, which takes the cluster's processes down with it, so no other Ray on
    the machine is touched.
    """
    # a short path: Ray's socket paths under the temp dir must stay within the OS limit
    temp_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")
    port = _free_port()
    token = secrets.token_hex(32)
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_TOKEN": token}
    log = open(os.path.join(temp_dir, "ray_start.log"), "w+")
    cmd = [sys.executable, "-m", "ray.scripts.scripts", "start", "--head", "--block", f"--port={port}",
           "--node-ip-address=127.0.0.1", f"--temp-dir={temp_dir}", "--num-cpus=2", "--include-dashboard=false",
           "--disable-usage-stats"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while "Ray runtime started" not in pathlib.Path(log.name).read_text():
            assert proc.poll() is None, pathlib.Path(log.name).read_text()
            assert time.monotonic() < deadline, "ray start did not come up in time"
            time.sleep(0.5)
        yield {"RAY_ADDRESS": f"127.0.0.1:{port}", "RAY_AUTH_TOKEN": token}
    finally:
        _stop(proc)
        log.close()
        shutil.rmtree(temp_dir, ignore_errors=True)


def _stop(proc: subprocess.Popen) -> None:
    """End the ``ray start --block`` process (it stops the node's processes), then its process group."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=10)


@pytest.mark.slow  # a training smoke run: the whole suite (CI) runs it
def test_one_ppo_iteration_on_a_cluster_steps_both_env_runners_and_saves_a_checkpoint(ray_cluster, tmp_path):
    out = tmp_path / "run"
    args = ["--address", "auto", "--num-env-runners", "2", "--envs-per-runner", "1", "--iterations", "1",
            "--train-batch", "32", "--minibatch", "16", "--epochs", "1", "--set", "scale=0.05",
            "--set", "hr_per_lr=2", "--set", "heightmap_size=36", "--out", str(out)]  # fmt: skip
    env = {**os.environ, **ray_cluster, "RAY_USAGE_STATS_ENABLED": "0"}
    res = subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["address"] == "auto"
    by_runner = summary["env_steps_by_runner"]
    assert set(by_runner) == {"1", "2"} and all(n > 0 for n in by_runner.values()), by_runner
    assert sum(by_runner.values()) == summary["iterations"][0]["env_steps"] >= 32
    checkpoint = pathlib.Path(summary["checkpoint"])
    assert checkpoint.is_dir() and any(checkpoint.iterdir())
    assert "iteration 1:" in res.stdout and "env steps/s" in res.stdout


@pytest.mark.parametrize("name", ["train_rllib.py", "rllib_throughput.py"])
def test_rllib_example_has_help_and_docstring(name):
    path = ROOT / "examples" / name
    assert path.read_text().startswith('"""')
    res = subprocess.run([sys.executable, str(path), "--help"], capture_output=True, text=True)
    assert res.returncode == 0 and "usage" in res.stdout.lower()
