"""The env benchmark (``python -m gran_env.bench``) runs and reports its figures as JSON."""

import json

from gran_env import bench


def test_env_bench_prints_and_writes_steps_per_second(tmp_path, capsys):
    out = tmp_path / "env.json"
    assert bench.main(["--preset", "fast", "--steps", "5", "--resets", "1", "--json", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads(out.read_text())
    assert printed == written
    assert written["preset"] == "fast" and written["steps"] == 5
    assert written["steps_per_second_median"] > 0 and written["reset_seconds_median"] > 0
    assert written["n_hr"] == 8 * written["n_lr"]
    phases = written["frame_phase_ms_median"]
    assert {"lr_update", "hr_update", "neighbor_search", "total"} <= set(phases) and phases["total"] > 0
