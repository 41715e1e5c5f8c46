import numpy as np
import pytest

import sim
from sim.scenes import FULL_COUNTS, repose_angle
from sim.site import SiteLayout


def test_full_scale_counts_match_the_paper():
    for name, count in FULL_COUNTS.items():
        assert sim.scenes.build(name).lr.n == count


def test_unknown_scene_or_override_lists_valid_ones():
    with pytest.raises(ValueError, match="piling"):
        sim.scenes.build("sandcastle")
    with pytest.raises(ValueError, match="friction_static"):
        sim.scenes.build("piling", frictoin=0.3)
    with pytest.raises(ValueError, match="scale"):
        sim.scenes.build("piling", scale=2.0)
    with pytest.raises(ValueError, match="iterations"):
        sim.scenes.build("piling", iterations=0)


@pytest.mark.parametrize("name", sim.scenes.NAMES)
def test_same_seed_is_bit_identical_with_one_and_two_threads(name, threads):
    runs = []
    for k in (1, 2, 2):
        threads(k)
        s = sim.scenes.build(name, seed=3, scale=0.1)
        s.step(30)
        runs.append(s.lr.x.copy())
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[1], runs[2])


@pytest.mark.slow
def test_full_scale_pile_comes_to_rest_with_angle_of_repose_in_range():
    """Column collapse: mean KE per particle below that of a base particle at 1 cm/s within 5 s."""
    s = sim.scenes.build("piling")
    threshold = 0.5 * s.params.base_mass * 0.01 * 0.01  # KE of a base particle at 1 cm/s [J]
    rested_at = None
    for frame in range(300):
        s.step(1)
        if rested_at is None and frame > 30 and s.kinetic_energy() / s.lr.n < threshold:
            rested_at = s.time
    assert rested_at is not None and rested_at <= 5.0
    angle = repose_angle(s)
    assert 28.0 <= angle <= 38.0, angle


def test_excavator_scene_is_built_on_the_site_layout():
    s = sim.scenes.build("excavator", scale=0.1, hr_per_lr=0)
    lay = SiteLayout.for_scale(0.1)
    np.testing.assert_array_equal(s.obstacles, lay.divider_box())
    np.testing.assert_array_equal(s.domain_hi, lay.domain_hi)
    b = s.bucket
    assert (b.length, b.width, b.height, b.thickness) == lay.bucket
    assert np.all(s.lr.x[:, 0] < lay.bin_x[1])
