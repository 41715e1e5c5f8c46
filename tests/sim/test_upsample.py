"""HR grains: sampling, advection by the LR field, colliders, heightmap."""

import numpy as np
import pytest

import sim


def test_sampling_puts_per_lr_grains_inside_each_lr_sphere():
    s = sim.scenes.build("compact_box", scale=0.05)
    assert s.hr.n == 20 * s.lr.n
    # grain k * 20 + j is sampled in LR particle k
    s2 = sim.scenes.build("compact_box", scale=0.05, hr_per_lr=0)
    grains = sim.upsample.HRParticles(s2, 20, np.random.default_rng(0))
    d = np.linalg.norm(grains.x.reshape(s2.lr.n, 20, 3) - s2.lr.x[:, None, :], axis=-1)
    assert np.all(d <= s2.lr.radius[:, None] + 1e-12)
    # not the same pattern in every sphere (no aliasing)
    offsets = grains.x.reshape(s2.lr.n, 20, 3) - s2.lr.x[:, None, :]
    assert not np.allclose(offsets[0], offsets[1])


@pytest.mark.parametrize("name", sim.scenes.NAMES)
def test_grain_count_constant_inside_domain_and_out_of_the_bucket(name, plate_distance):
    s = sim.scenes.build(name, scale=0.1)
    n = s.hr.n
    for _ in range(45):
        s.step(1)
        h = s.hr
        assert h.n == n == h.x.shape[0]
        assert np.all(np.isfinite(h.x))
        assert np.all(h.x[:, 2] >= s.domain_lo[2] + h.radius - 1e-12)
        assert np.all(h.x[:, :2] >= s.domain_lo[:2] + h.radius - 1e-12)
        assert np.all(h.x[:, :2] <= s.domain_hi[:2] - h.radius + 1e-12)
        if s.bucket is not None:
            assert np.all(plate_distance(s.bucket, h.x) >= h.radius * (1 - 1e-9))
    assert s.stats()["n_hr"] == n
    assert s.timings_ms["hr_update"] > 0


def test_grains_stay_with_the_sand():
    s = sim.scenes.build("piling", scale=0.1)
    s.step(120)
    h, lr = s.hr, s.lr
    d = np.linalg.norm(h.x[:, None, :] - lr.x[None], axis=-1) - lr.radius[None]
    far = d.min(axis=1) > 2 * s.params.radius  # farther than one LR diameter from every LR sphere
    assert far.mean() < 0.01


def test_same_seed_bit_identical_grains_with_one_and_two_threads(threads):
    runs = []
    for k in (1, 2):
        threads(k)
        s = sim.scenes.build("excavator", seed=5, scale=0.1)
        s.step(20)
        runs.append(s.hr.x.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_heightmap_contract_and_validation():
    s = sim.scenes.build("compact_box", scale=0.1)
    s.step(30)
    bounds = (0.0, 0.0, s.domain_hi[0], s.domain_hi[1])
    h = s.heightmap(bounds, (40, 30))
    assert h.shape == (40, 30) and h.dtype == np.float32
    lr = s.surface_heights(bounds, (40, 30))
    inner = lr[5:-5, 5:-5]
    assert np.sqrt(np.mean((h[5:-5, 5:-5] - inner) ** 2)) < 2 * s.params.radius
    for bad_bounds, bad_shape in [((0, 0, -1, 1), (4, 4)), ((0, 0, 1, 1), (0, 4)), ((0, 0, 1), (4, 4)),
                                  ((0, 0, 1, float("nan")), (4, 4)), ((0, 0, 1, 1), (4.5, 4))]:  # fmt: skip
        with pytest.raises(ValueError):
            s.heightmap(bad_bounds, bad_shape)


def test_heightmap_leaves_out_the_bucket_load():
    s = sim.scenes.build("excavator", scale=0.2)
    s.step(150)  # descend, drag and start curling: the bucket holds a load
    b = s.bucket
    inside = b.inside(s.hr.x)
    assert inside.sum() > 0
    bounds = (0.0, 0.0, s.domain_hi[0], s.domain_hi[1])
    h = s.heightmap(bounds, (64, 64))
    assert h.max() <= s.hr.x[~inside, 2].max() + s.hr.radius + 1e-6


def test_heightmap_is_the_exact_splat_of_the_kept_grains_with_any_thread_count(threads):
    """The culled, chunked splat equals splatting every kept grain, for 1 and 2 threads."""
    from sim.kernels.upsample import fill_holes, sphere_cap_heights

    s = sim.scenes.build("excavator", scale=0.2)
    s.step(150)
    h = s.hr
    bounds = (0.0, 0.0, s.domain_hi[0], s.domain_hi[1])
    maps = []
    for k in (1, 2):
        threads(k)
        maps.append(s.heightmap(bounds, (50, 40)))
    np.testing.assert_array_equal(maps[0], maps[1])
    kept = (h.alpha < 1.0) & ~s.bucket.inside(h.x)
    area = sim.upsample.map_area(bounds, (50, 40), s.domain_lo[2])
    ref = np.empty((area.nx, area.ny))
    sphere_cap_heights(h.x[kept], np.full(kept.sum(), h.radius), int(kept.sum()), area, ref)
    ref = ref.astype(np.float32)
    fill_holes(ref, np.float32(s.domain_lo[2]), np.empty_like(ref))
    np.testing.assert_allclose(maps[0], ref, rtol=0, atol=1e-6)


def test_snapshot_restore_includes_grains():
    s = sim.scenes.build("excavator", scale=0.1)
    s.step(5)
    snap = s.snapshot()
    s.step(5)
    ref = s.hr.x.copy()
    s.restore(snap)
    s.step(5)
    np.testing.assert_array_equal(s.hr.x, ref)
    bad = dict(snap)
    bad["hr_x"] = bad["hr_x"][:-1]
    with pytest.raises(ValueError, match="hr_x"):
        s.restore(bad)


@pytest.mark.parametrize(("name", "adaptive"), [("piling", False), ("excavator", False), ("compact_box", True)])
def test_skipping_resting_grains_changes_nothing(name, adaptive):
    """Grains at rest among LR particles that did not move are skipped; a full update agrees bit for bit."""
    runs = []
    for force in (False, True):
        s = sim.scenes.build(name, scale=0.1, adaptive=adaptive)
        for _ in range(150):
            if force:
                s._hr_force = True
            s.step(1)
        runs.append(s.hr.x.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.slow
def test_settled_pile_heightmap_matches_the_lr_surface_and_grains_do_not_drift():
    """Piling (scale 0.2), 5 s: HR map within half a base radius RMS of the LR surface and finer, no drift."""
    s = sim.scenes.build("piling", scale=0.2)

    def nn_median(x):
        idx = np.random.default_rng(0).choice(len(x), 1500, replace=False)
        d = np.linalg.norm(x[idx, None] - x[None], axis=-1)
        d[d == 0] = np.inf
        return np.median(d.min(axis=1))

    before = nn_median(s.hr.x)
    s.step(300)
    after = nn_median(s.hr.x)
    assert after >= 0.7 * before  # the median spacing shrinks by at most 30 %
    lr = s.lr
    gap = (np.linalg.norm(s.hr.x[:, None] - lr.x[None], axis=-1) - lr.radius[None]).min(axis=1)
    assert np.mean(gap > 2 * s.params.radius) < 0.01
    c = lr.x[:, :2].mean(axis=0)
    ext = np.max(np.hypot(*(lr.x[:, :2] - c).T)) + 0.05
    bounds = (c[0] - ext, c[1] - ext, c[0] + ext, c[1] + ext)
    cells = int(2 * ext / (1.4 * s.params.radius))
    hr_map = s.heightmap(bounds, (cells, cells))
    lr_map = s.surface_heights(bounds, (cells, cells))
    covered = lr_map > 1e-3
    assert np.sqrt(np.mean((hr_map - lr_map)[covered] ** 2)) <= 0.5 * s.params.radius
    # finer detail: at cells of a quarter base radius (a third of a grain diameter) the HR map
    # resolves at least 1.5 times as many surface bumps (local height maxima) as the LR spheres
    fine = int(2 * ext / (0.25 * s.params.radius))
    hr_fine = s.heightmap(bounds, (fine, fine)).astype(np.float64)
    lr_fine = s.surface_heights(bounds, (fine, fine))
    on_pile = lr_fine > 2 * s.params.radius
    assert on_pile.sum() > 1000
    assert _local_maxima(hr_fine, on_pile) >= 1.5 * _local_maxima(lr_fine, on_pile)


def _local_maxima(height, mask):
    """Cells of ``mask`` strictly higher than their 8 neighbours (plateaus do not count)."""
    pad = np.pad(height, 1, mode="edge")
    n0, n1 = height.shape
    higher = np.ones(height.shape, dtype=bool)
    for a in range(3):
        for b in range(3):
            if a != 1 or b != 1:
                higher &= height > pad[a : a + n0, b : b + n1]
    return int(np.sum(higher & mask))


def test_field_change_marking_covers_old_and_new_support_and_nothing_far():
    """A moved LR particle flags every cell its support reached at the grains' last update or reaches now."""
    from sim.kernels.groups import Grid
    from sim.kernels.upsample import LRChange, mark_active_cells
    from sim.state import FIELD_SUPPORT, FLAG_GRAINS_STALE

    h = 0.05
    dims = np.array([20, 20, 20], dtype=np.int64)
    none = np.zeros(0, dtype=np.int64)  # the marking reads no sort
    grid = Grid(origin=np.zeros(3), inv_h=1 / h, dims=dims, start=none, order=none)
    # particle 0 moved 5 cm since the grains' last update; nine others rest in a corner
    x = np.vstack([[0.5, 0.5, 0.5], 0.1 + 0.05 * np.arange(9)[:, None] * np.array([1.0, 0.0, 0.0])])
    x[1:, 1:] = 0.1
    x_before = x.copy()
    x_before[0, 0] = 0.45
    radius = np.full(10, 0.025)
    flags = np.zeros(10, dtype=np.int32)
    flags[0] = FLAG_GRAINS_STALE
    active = np.zeros(dims.prod(), dtype=np.uint8)
    lr = LRChange(x=x, x_before=x_before, radius=radius, r_before=radius.copy(), v=np.zeros((10, 3)), flags=flags)
    everything = mark_active_cells(lr, 10, FLAG_GRAINS_STALE, grid, False, active)
    assert not everything
    centres = (np.stack(np.meshgrid(*[np.arange(20)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5) * h
    support = FIELD_SUPPORT * radius[0]
    for p in (x[0], x_before[0]):  # every cell whose centre lies in either support ball is flagged
        inside = np.linalg.norm(centres - p, axis=1) < support
        assert np.all(active[inside] == 1)
    far = np.linalg.norm(centres - x[0], axis=1) > support + 0.05 + np.sqrt(3) * h
    assert np.all(active[far] == 0)  # nothing far away, in particular not around the resting particle


def test_grains_of_a_merged_pair_move_into_the_merged_sphere():
    """A pass that merges has the grains' update carry each old sphere's grains into the merged one (a similarity)."""
    s = sim.scenes.build("excavator", scale=0.1, adaptive=True, adaptive_calm_time=0.0)  # a bed at rest
    s.step(1)
    ad = s.adaptivity
    calls = []
    place = s.hr._place_in_merged  # run by the grains' update, before they advect

    def record(balls):
        before = s.hr.x.copy()
        place(balls)
        calls.append((balls.copy(), before, s.hr.x.copy()))

    s.hr._place_in_merged = record
    s.step(3)  # frame 4: a pass, and the resting bed merges
    assert ad.n_merges > 0 and len(calls) == 1
    balls, before, after = calls[0]
    assert balls.shape == (2 * ad.n_merges, 8)
    old = np.linalg.norm(before[:, None] - balls[None, :, :3], axis=-1) / balls[None, :, 3]
    inside = old.min(axis=1) < 1.0
    assert inside.sum() > 20 * ad.n_merges  # the pairs' grains (20 per base particle)
    t = old.argmin(axis=1)[inside]
    scale = (balls[t, 7] / balls[t, 3])[:, None]
    np.testing.assert_allclose(after[inside], balls[t, 4:7] + (before[inside] - balls[t, :3]) * scale, atol=1e-12)
    assert np.all(np.linalg.norm(after[inside] - balls[t, 4:7], axis=1) < balls[t, 7])  # inside the merged one
    np.testing.assert_array_equal(after[~inside], before[~inside])  # the others stay


def _rms_over_radius(a, b, radius):
    return float(np.sqrt(np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2))) / radius


def test_grains_advanced_once_over_several_frames_follow_the_same_lr_run():
    """advance_grains after 6 frames: the LR run is bit-identical, the heightmap within half a base radius RMS."""
    every, deferred = (sim.scenes.build("excavator", scale=0.1) for _ in range(2))
    deferred.grains_every_frame = False
    assert every.advance_grains() >= 0.0  # nothing waits: a no-op
    bounds, shape = (0.0, 0.0, float(every.domain_hi[0]), float(every.domain_hi[1])), (48, 48)
    errors, moved = [], 0
    for _ in range(10):
        every.step(6)
        hr_before = deferred.hr.x.copy()
        deferred.step(6)
        assert np.array_equal(deferred.hr.x, hr_before)  # the grains wait for the update
        deferred.advance_grains()
        moved += not np.array_equal(deferred.hr.x, hr_before)
        np.testing.assert_array_equal(deferred.lr.x, every.lr.x)
        errors.append(_rms_over_radius(deferred.heightmap(bounds, shape), every.heightmap(bounds, shape),
                                       every.params.radius))  # fmt: skip
    assert moved >= 5  # the updates carried them while the bucket dug
    assert max(errors) <= 0.5, errors


def test_a_snapshot_between_grain_updates_continues_bit_identically():
    s = sim.scenes.build("excavator", scale=0.1)
    s.grains_every_frame = False
    s.step(3)
    snap = s.snapshot()
    s.step(3)
    s.advance_grains()
    ref = s.hr.x.copy()
    s.restore(snap)
    s.step(3)
    s.advance_grains()
    np.testing.assert_array_equal(s.hr.x, ref)
    bad = dict(snap)
    bad["grain_lag"] = np.array(-1.0)
    with pytest.raises(ValueError, match="grain_lag"):
        s.restore(bad)


def test_permute_grains_moves_every_array_of_the_grains_by_the_order():
    from sim.kernels.upsample import Grains, permute_grains

    m = 3000
    rng = np.random.default_rng(0)
    grains = Grains(rng.random((m, 3)), rng.random((m, 3)), rng.random(m), rng.random(m), rng.random(m) > 0.5)
    order = rng.permutation(m).astype(np.int64)
    expected = [a[order].copy() for a in grains]
    permute_grains(order, m, grains, np.zeros((m, 3)), np.zeros(m))
    for name, got, want in zip(Grains._fields, grains, expected, strict=True):
        assert np.array_equal(got, want), name
