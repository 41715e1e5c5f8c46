import json

import pytest

from sim import PHASES, bench


def test_bench_prints_and_writes_phase_timings(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert bench.main(["--scene", "compact_box", "--frames", "3", "--scale", "0.05", "--json", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads(out.read_text())
    assert printed["scene"] == written["scene"] == "compact_box"
    assert set(written["fixed"]["mean_ms"]) == set(PHASES)
    assert written["fixed"]["mean_ms"]["total"] > 0 and written["fixed"]["n_lr_mean"] > 0


def test_bench_times_the_solver_it_is_given(capsys):
    assert bench.main(["--scene", "excavator", "--frames", "2", "--scale", "0.05", "--solver", "gauss_seidel",
                       "--iterations", "3"]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out)["overrides"] == {"solver": "gauss_seidel", "iterations": 3}
    for bad in (["--solver", "sor"], ["--iterations", "0"]):
        with pytest.raises(SystemExit):
            bench.main(["--frames", "2", *bad])
    assert "--iterations must be positive" in capsys.readouterr().err


def test_bench_both_modes_prints_table1_layout(capsys):
    assert bench.main(["--scene", "excavator", "--mode", "both", "--frames", "3", "--scale", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "| excavator | fixed |" in out and "| excavator | adaptive |" in out


def test_the_adaptivity_pass_is_timed_as_part_of_the_lr_update():
    """``adaptivity`` is the passes' share of ``lr_update``: 0 in fixed mode."""
    result = bench.run("excavator", 8, scale=0.05, modes=("fixed", "adaptive"))
    assert result["fixed"]["mean_ms"]["adaptivity"] == 0.0
    ms = result["adaptive"]["mean_ms"]
    assert 0.0 < ms["adaptivity"] < ms["lr_update"]


def test_energy_check_reports_every_pass_and_the_pass_itself_adds_no_energy(capsys):
    """Merges are inelastic and splits keep the kinetic energy: a pass never raises it."""
    from sim import energy

    assert energy.main(["--scene", "compact_box", "--frames", "40", "--scale", "0.1"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["scene"] == "compact_box" and result["passes"] > 0
    assert result["pass_ratio_max"] <= 1.0 + 1e-9
    assert result["substep_ratio_max"] >= result["substep_ratio_median"] > 0
    assert 0 <= result["over_tolerance"] <= result["passes"]
