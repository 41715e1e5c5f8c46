"""The force of the soil on the bucket: zero in the air, a held load's weight, more resistance deeper."""

import numpy as np
import pytest

import sim
from sim.lattice import close_packing


def _bucket_sim(pitch=0.0, capacity=2000):
    p = sim.SimParams()
    bucket = sim.Bucket(0.3, 0.4, 0.25, 0.02, position=(0.5, 0.5, 0.4), pitch=pitch)
    return sim.Simulator(p, domain_lo=np.zeros(3), domain_hi=np.array([1.0, 1.0, 1.5]), capacity=capacity,
                         bucket=bucket)  # fmt: skip


def test_an_empty_bucket_in_the_air_feels_nothing():
    s = _bucket_sim()
    s.add_particles(np.array([[0.1, 0.1, s.params.radius]]))  # a grain on the floor, far away
    force, torque = s.bucket_wrench()
    assert not force.any() and not torque.any()  # before a frame
    s.bucket.set_velocity((0.3, 0.0, 0.1), 0.5)
    for _ in range(10):
        s.step(1)
        force, torque = s.bucket_wrench()
        assert not force.any() and not torque.any()


@pytest.mark.parametrize("top", [0.51, 0.6, 0.7])
def test_a_bucket_held_still_with_a_settled_load_reads_its_weight(top):
    """One to a heap of six layers (above the rim at 0.65 m), settled for 5 s, then 0.5 s averaged."""
    s = _bucket_sim()
    x = close_packing([0.501, 0.301, 0.401], [0.799, 0.699, top], s.params.radius)
    s.add_particles(x[s.bucket.inside(x)] if top < 0.65 else x)
    s.step(300)
    forces, torques = [], []
    for _ in range(30):
        s.step(1)
        forces.append(s.bucket_wrench()[0])
        torques.append(s.bucket_wrench()[1])
    carried = s.lr.x[:, 2] > 0.3  # nothing else holds a particle above the floor
    weight = s.lr.mass[carried].sum() * s.params.gravity
    force = np.mean(forces, axis=0)
    assert carried.sum() > 40
    assert force[2] == pytest.approx(-weight, rel=0.1)
    assert abs(force[0]) < 0.1 * weight and abs(force[1]) < 0.1 * weight
    # the torque about the bucket origin is the load's weight at its centre of mass's lever
    lever = (s.lr.x[carried] * s.lr.mass[carried, None]).sum(axis=0) / s.lr.mass[carried].sum() - s.bucket.position
    expected = np.cross(lever, [0.0, 0.0, -weight])
    np.testing.assert_allclose(np.mean(torques, axis=0), expected, atol=0.1 * weight * 0.3)


@pytest.mark.slow
def test_dragging_deeper_meets_more_horizontal_resistance():
    from gran_env.site import Layout, build_site

    lay = Layout.for_scale(0.17)
    resistance = []
    for depth in (0.03, 0.06, 0.09):
        p = sim.SimParams(frame_dt=1 / 60, substeps=3, friction_static=0.75, friction_kinetic=0.56)
        s = build_site(lay, p, np.random.default_rng(0), lambda x, y: np.full(np.shape(x), lay.bed_depth), 1,
                       round(5760 * 0.17), 0.1)  # fmt: skip
        s.settle()
        b = s.bucket
        top = s.lr.x[:, 2].max() + p.radius
        b.pitch = -0.2
        target = top - depth + b.length * np.sin(0.2) + b.thickness * np.cos(0.2)  # the cutting edge at depth
        b.position[:] = (0.12, lay.width / 2, top + 0.1)
        while b.position[2] > target + 1e-4:
            b.set_velocity((0.0, 0.0, -min(0.3, (b.position[2] - target) * 60)), 0.0)
            s.step(1)
        b.set_velocity((0.3, 0.0, 0.0), 0.0)
        forces = []
        for k in range(45):  # 0.75 s at 0.3 m/s; the first 0.15 s left out
            s.step(1)
            if k >= 9:
                forces.append(s.bucket_wrench()[0])
        resistance.append(-np.mean(forces, axis=0)[0])
    assert 0 < resistance[0] < resistance[1] < resistance[2], resistance
