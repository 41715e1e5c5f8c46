"""The energy check of adaptivity (sim.energy): no pass injects kinetic energy."""

import pytest

from sim.energy import run


@pytest.mark.slow
@pytest.mark.parametrize("name", ["piling", "compact_box", "excavator"])
def test_no_adaptivity_pass_injects_kinetic_energy(name):
    """Over 4 s at 0.4 scale: every pass leaves the kinetic energy as it was, and after the next
    substep it is within 1 % (plus 1 cm/s per changed particle) of the same substep without it."""
    r = run(name, 240, scale=0.4)
    assert r["passes"] >= 20 and r["changes"] > r["n_lr_start"] / 2  # the check covers many changes
    assert r["pass_ratio_max"] <= 1.0 + 1e-9
    assert r["over_tolerance"] == 0, r["worst"]
