import json

from sim import PHASES, bench


def test_bench_prints_and_writes_phase_timings(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert bench.main(["--scene", "compact_box", "--frames", "3", "--scale", "0.05", "--json", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads(out.read_text())
    assert printed["scene"] == written["scene"] == "compact_box"
    assert set(written["mean_ms"]) == set(PHASES)
    assert written["mean_ms"]["total"] > 0 and written["n_lr_mean"] > 0
