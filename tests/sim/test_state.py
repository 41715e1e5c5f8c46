import numpy as np
import pytest

from sim.state import LRView, ParticleState


def _filled(n=5, cap=10):
    s = ParticleState(cap)
    rng = np.random.default_rng(0)
    s.add(rng.random((n, 3)), rng.random((n, 3)), np.full(n, 2.0), np.full(n, 0.1))
    return s


def test_add_and_views():
    s = _filled()
    view = LRView(s)
    assert view.n == 5 and view.x.shape == (5, 3) and view.mass.shape == (5,)
    assert np.all(s.inv_mass[:5] == 0.5)


@pytest.mark.parametrize("bad", ["shape", "nan", "mass", "capacity"])
def test_add_rejects_bad_input_and_keeps_state(bad):
    s = _filled()
    x, v, m, r = np.zeros((2, 3)), np.zeros((2, 3)), np.ones(2), np.ones(2)
    if bad == "shape":
        x = np.zeros((2, 2))
    elif bad == "nan":
        v[0, 0] = np.nan
    elif bad == "mass":
        m[1] = 0.0
    else:
        x, v, m, r = np.zeros((6, 3)), np.zeros((6, 3)), np.ones(6), np.ones(6)
    with pytest.raises(ValueError):
        s.add(x, v, m, r)
    assert s.n == 5


def test_snapshot_round_trip_and_mismatch():
    s = _filled()
    snap = s.snapshot()
    before = s.x[:5].copy()
    s.x[:5] = 0.0
    s.restore(snap)
    np.testing.assert_array_equal(s.x[:5], before)
    bad = dict(snap)
    bad["x"] = bad["x"][:, :2]
    with pytest.raises(ValueError, match="'x'"):
        s.restore(bad)
    missing = {k: v for k, v in snap.items() if k != "radius"}
    with pytest.raises(ValueError, match="radius"):
        s.restore(missing)
    np.testing.assert_array_equal(s.x[:5], before)


def test_capacity_must_be_positive_int():
    with pytest.raises(ValueError):
        ParticleState(0)
    with pytest.raises(ValueError):
        ParticleState(2.5)
