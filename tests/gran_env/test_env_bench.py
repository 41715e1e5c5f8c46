"""The env benchmark (``python -m gran_env.bench``): scripted or random policy, one or more workers, JSON out."""

import json

import pytest

from gran_env import bench
from gran_env.excavation_env import STEP_PHASES

SMALL = ["--set", "scale=0.05", "--set", "hr_per_lr=2"]


def test_env_bench_times_the_scripted_policy_and_writes_json(tmp_path, capsys):
    out = tmp_path / "env.json"
    assert bench.main(["--preset", "fast", "--steps", "6", *SMALL, "--json", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads(out.read_text())
    assert printed == written
    assert written["preset"] == "fast" and written["policy"] == "scripted" and written["steps"] == 6
    assert written["steps_per_second"] > 0 and written["steps_per_second_median"] > 0
    assert written["n_hr"] == 2 * written["n_lr"]
    phases = written["step_phase_ms_median"]
    assert set(phases) == set(STEP_PHASES) and phases["step"] >= phases["total"] > 0


def test_env_bench_random_policy_and_overrides(capsys):
    args = ["--policy", "random", "--steps", "3", "--set", "scale=0.1", "--set", "hr_per_lr=2",
            "--set", "adaptive=true"]
    assert bench.main(args) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["policy"] == "random" and result["adaptive"] is True


def test_env_bench_workers_start_together_and_add_up(capsys):
    assert bench.main(["--workers", "2", "--steps", "4", *SMALL]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["workers"] == 2 and len(result["per_worker"]) == 2
    assert all(w["threads"] == 1 for w in result["per_worker"])
    assert result["steps_per_second"] <= sum(w["steps_per_second"] for w in result["per_worker"]) * 1.0001


def test_env_bench_kernels_times_each_kernel_per_step(capsys):
    assert bench.main(["--steps", "4", *SMALL, "--kernels"]) == 0
    result = json.loads(capsys.readouterr().out)
    kernels = result["kernel_ms_per_step"]
    assert {"gauss_seidel_iterations", "update_velocities", "advect", "heightmap"} <= set(kernels)
    assert all(ms >= 0.0 for ms in kernels.values())
    assert sum(kernels.values()) <= 1e3 / result["steps_per_second"]  # the kernels' share of a step


@pytest.mark.parametrize(
    ("bad", "message"),
    [(["--set", "adaptive"], "expected KEY=VALUE"), (["--steps", "0"], "must be positive"),
     (["--workers", "0"], "must be positive"), (["--policy", "greedy"], "invalid choice"),
     (["--workers", "2", "--kernels"], "leave out --workers")],
)  # fmt: skip
def test_env_bench_rejects_bad_arguments(bad, message, capsys):
    with pytest.raises(SystemExit) as err:
        bench.main(bad)
    assert err.value.code == 2
    assert message in capsys.readouterr().err
