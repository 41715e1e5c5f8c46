import json

from sim import PHASES, bench


def test_bench_prints_and_writes_phase_timings(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert bench.main(["--scene", "compact_box", "--frames", "3", "--scale", "0.05", "--json", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads(out.read_text())
    assert printed["scene"] == written["scene"] == "compact_box"
    assert set(written["fixed"]["mean_ms"]) == set(PHASES)
    assert written["fixed"]["mean_ms"]["total"] > 0 and written["fixed"]["n_lr_mean"] > 0


def test_bench_both_modes_prints_table1_layout(capsys):
    assert bench.main(["--scene", "excavator", "--mode", "both", "--frames", "3", "--scale", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "| excavator | fixed |" in out and "| excavator | adaptive |" in out
