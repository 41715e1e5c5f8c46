"""Adaptivity kernels: boundary classification, merge pairing, merge, split and compaction.

The kernels take named argument groups: :class:`Particles` (the LR arrays), the rules of a pass
(:class:`ClassifyRule`, :class:`Columns`), the bookkeeping of its merges and splits
(:class:`MergeScratch`) and the shared groups of :mod:`sim.kernels.groups` (``Colliders``,
``BucketPose``, ``Grid``, ``Neighbors``, ``Held``). ``sim.adaptivity.Adaptivity`` builds them.
"""

import math
from typing import NamedTuple

import numpy as np
from numba import prange

from sim._jit import njit, pnjit
from sim.kernels.geometry import rigid_sdf
from sim.kernels.held import (
    TOUCH_TOLERANCE,
    distance,
    forget_held,
    held_slot,
    hold,
    hold_walls,
    rest_distance,
    wall_touch,
)
from sim.kernels.neighbors import cell_coords
from sim.state import FLAG_SPLIT

#: A boundary particle splits when it holds at least this many base masses (less: one child
#: would be lighter than the base mass); the factor keeps exact multiples above it.
SPLIT_MASSES = 2.0 * (1.0 - 1e-7)

#: Classification results (:func:`classify`).
BOUNDARY = 0
NEUTRAL = 1
MERGEABLE = 2


class Particles(NamedTuple):
    """The LR particle arrays the adaptivity reads and rewrites (rows of ``sim.state.ParticleState``).

    Rows index LR particles: the ``n`` live ones first, then spare rows (splits append there).
    """

    x: np.ndarray
    """Positions [m], (capacity, 3)."""
    v: np.ndarray
    """Velocities [m/s], (capacity, 3); exactly 0 for a sleeping particle."""
    v_held: np.ndarray
    """Velocity a sleeping particle holds back [m/s], (capacity, 3)."""
    mass: np.ndarray
    """Masses [kg], (capacity,)."""
    inv_mass: np.ndarray
    """Inverse masses [1/kg], (capacity,)."""
    radius: np.ndarray
    """Radii [m], (capacity,)."""
    level: np.ndarray
    """Resolution level, log2 of the mass in base masses, (capacity,) int8."""
    cooldown: np.ndarray
    """Time left before the change back (a split after a merge, or the reverse) is allowed [s], (capacity,)."""
    calm: np.ndarray
    """How long the particle has been slower than the merge speed [s], (capacity,)."""
    flags: np.ndarray
    """Bit flags (``sim.state.FLAG_*``), (capacity,) int32."""


class ClassifyRule(NamedTuple):
    """The thresholds of :func:`classify` (see there for the tests (a)-(d) they set)."""

    reach: float
    """Neighbourhood radius, in the particle's own radii (a merged particle sees as many neighbours as a base one)."""
    shell: float
    """Surface gap within which a neighbour counts for the surface direction, test (b) [m]."""
    r_max: float
    """Largest LR radius [m]."""
    heavy_mass: float
    """A particle heavier than this may split [kg]."""
    calm_time: float
    """A particle calm for this long may merge [s]."""
    surface_depth: float
    """Depth below the top (or a free bottom) of its column within which test (b) applies [m]."""
    n_isolated: int
    """A particle with at most this many neighbours is isolated, test (a)."""
    split_offset: float
    """Surface offset above which a particle is boundary (dimensionless: 0 inside, about 0.3 on a flat top)."""
    merge_offset: float
    """Surface offset below which a particle may merge (dimensionless; below ``split_offset``: hysteresis)."""
    planar_ratio: float
    """Smallest / largest eigenvalue of the neighbour covariance below which it is a thin layer, test (c)."""
    merge_speed: float
    """A particle slower than this may merge [m/s]."""
    bucket_reach: float
    """Particles within this distance of the bucket are boundary, test (d) [m]."""


class Columns(NamedTuple):
    """Extent of the material over square columns from the container corner (:func:`column_extent`)."""

    tops: np.ndarray
    """Highest point of the spheres over each column [m], (nx, ny); -inf where none reaches."""
    bottoms: np.ndarray
    """Lowest point of the spheres under each column [m], (nx, ny); inf where none reaches."""
    side: float
    """Side of a column [m]."""


class MergeScratch(NamedTuple):
    """Bookkeeping and scratch of one pass's :func:`split_particles` and :func:`merge_pairs`.

    ``W`` is the most neighbours two particles can have (list and held ones, doubled for the
    children of split neighbours).
    """

    dead: np.ndarray
    """Rows merged away in this pass, (capacity,) bool (False for the live ones before the pass)."""
    second_child: np.ndarray
    """The child appended when the row split in this pass, or -1, (capacity,) int64."""
    cand: np.ndarray
    """Rows of the neighbours of the particles being changed, (W,) int64."""
    touched: np.ndarray
    """Whether ``cand[t]`` touches them now, (W,) bool."""
    load: np.ndarray
    """The compression of that contact [m], (W,)."""
    listed: np.ndarray
    """Rows in ``cand``, (capacity,) bool; all False between uses."""
    wall_touched: np.ndarray
    """The static colliders (wall slots 0-5) they touch, (6,) bool."""
    wall_load: np.ndarray
    """The compression against each [m], (6,)."""


@njit(inline="always")
def _smallest_eigen_ratio(cxx, cyy, czz, cxy, cxz, cyz):
    """lambda_min / lambda_max of a symmetric positive semi-definite 3x3 matrix (closed form)."""
    p1 = cxy * cxy + cxz * cxz + cyz * cyz
    q = (cxx + cyy + czz) / 3.0
    p2 = (cxx - q) ** 2 + (cyy - q) ** 2 + (czz - q) ** 2 + 2.0 * p1
    if p2 <= 1e-300:
        return 1.0
    p = math.sqrt(p2 / 6.0)
    bxx = (cxx - q) / p
    byy = (cyy - q) / p
    bzz = (czz - q) / p
    bxy = cxy / p
    bxz = cxz / p
    byz = cyz / p
    det = bxx * (byy * bzz - byz * byz) - bxy * (bxy * bzz - byz * bxz) + bxz * (bxy * byz - byy * bxz)
    r = min(max(det / 2.0, -1.0), 1.0)
    phi = math.acos(r) / 3.0
    e1 = q + 2.0 * p * math.cos(phi)
    e3 = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    if e1 <= 0.0:
        return 1.0
    return max(e3, 0.0) / e1


@njit(inline="always")
def may_split(i, mass, cooldown, flags, heavy_mass):
    """Particle ``i`` is heavier than ``heavy_mass`` [kg] and no merge cool-down holds it back.

    A cool-down (``cooldown[i] > 0``) blocks only the change back (``FLAG_SPLIT``): a merged
    particle cannot split during it, a split child can split further.
    """
    return mass[i] > heavy_mass and (cooldown[i] <= 0.0 or (flags[i] & FLAG_SPLIT) != 0)


@njit(inline="always")
def may_merge(i, calm, cooldown, flags, calm_time):
    """Particle ``i`` has been calm for ``calm_time`` [s] and no split cool-down holds it back.

    A merged particle can merge again at once; a split child cannot merge during its cool-down.
    """
    return calm[i] >= calm_time and (cooldown[i] <= 0.0 or (flags[i] & FLAG_SPLIT) == 0)


@njit()
def column_extent(x, radius, n, lo, columns):
    """Top and bottom of the material over the square ``columns`` from corner ``lo`` [m].

    ``columns.tops`` / ``columns.bottoms`` get the highest / lowest point of the union of the
    spheres over each column (z +- sqrt(r^2 - d^2), d the horizontal distance from a sphere's
    centre to the nearest point of the column); -inf / inf where no sphere reaches.
    """
    tops, bottoms, cell = columns.tops, columns.bottoms, columns.side
    nx, ny = tops.shape
    for a in range(nx):
        for b in range(ny):
            tops[a, b] = -math.inf
            bottoms[a, b] = math.inf
    for i in range(n):
        cx = x[i, 0]
        cy = x[i, 1]
        r = radius[i]
        a0 = max(int(math.floor((cx - r - lo[0]) / cell)), 0)
        a1 = min(int(math.floor((cx + r - lo[0]) / cell)), nx - 1)
        b0 = max(int(math.floor((cy - r - lo[1]) / cell)), 0)
        b1 = min(int(math.floor((cy + r - lo[1]) / cell)), ny - 1)
        for a in range(a0, a1 + 1):
            edge = lo[0] + a * cell
            dx = max(edge - cx, 0.0, cx - (edge + cell))
            for b in range(b0, b1 + 1):
                edge_y = lo[1] + b * cell
                dy = max(edge_y - cy, 0.0, cy - (edge_y + cell))
                h2 = r * r - dx * dx - dy * dy
                if h2 >= 0.0:
                    h = math.sqrt(h2)
                    tops[a, b] = max(tops[a, b], x[i, 2] + h)
                    bottoms[a, b] = min(bottoms[a, b], x[i, 2] - h)


@njit()
def seed_cells(x, n, select, grid, seed):
    """Flag the cells of ``x[i]`` [m] for the rows ``i < n`` with ``select[i]``.

    ``seed`` holds one flag per cell of ``grid`` (the adaptivity grid): places where something
    changed since the last pass.
    """
    origin, inv_h, dims = grid.origin, grid.inv_h, grid.dims
    for i in range(n):
        if select[i]:
            a, b, c = cell_coords(x[i, 0], x[i, 1], x[i, 2], origin, inv_h, dims)
            seed[(a * dims[1] + b) * dims[2] + c] = 1


@njit()
def note_frame(lr, x_frame, n, moved_bit, frame_dt, slow_speed, calm_time, grid, seed):
    """Per-frame bookkeeping between passes; returns (something moved, a cool-down or calm wait ended).

    Counts every cool-down down and every calm time up (or back to 0 for a particle at least
    ``slow_speed`` [m/s] fast) by ``frame_dt`` [s], and flags in ``seed`` (one per cell of
    ``grid``) the cells of the frame-start (``x_frame`` [m]) and end positions of every row with
    ``moved_bit`` in ``lr.flags``.
    """
    x, v, flags, cooldown, calm = lr.x, lr.v, lr.flags, lr.cooldown, lr.calm
    origin, inv_h, dims = grid.origin, grid.inv_h, grid.dims
    moved = False
    expired = False
    slow2 = slow_speed * slow_speed
    for i in range(n):
        c = cooldown[i]
        if c > 0.0 and c <= frame_dt:
            expired = True
        cooldown[i] = c - frame_dt
        if v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2 < slow2:
            t = calm[i] + frame_dt
            if calm[i] < calm_time and t >= calm_time:
                expired = True
            calm[i] = t
        else:
            calm[i] = 0.0
        if flags[i] & moved_bit:
            moved = True
            a, b, k = cell_coords(x_frame[i, 0], x_frame[i, 1], x_frame[i, 2], origin, inv_h, dims)
            seed[(a * dims[1] + b) * dims[2] + k] = 1
            a, b, k = cell_coords(x[i, 0], x[i, 1], x[i, 2], origin, inv_h, dims)
            seed[(a * dims[1] + b) * dims[2] + k] = 1
    return moved, expired


@njit()
def could_change(lr, held, held_wall, n, heavy_mass, calm_time):
    """Whether a pass could change anything (returns at the first reason found).

    Some particle :func:`may_split` (heavier than ``heavy_mass`` [kg]) or :func:`may_merge` (calm
    for ``calm_time`` [s]), or some contact (``held``) or collider distance (``held_wall`` [m],
    (>= n, 6)) is held (``sim.kernels.held``), which a pass updates.
    """
    mass, cooldown, calm, flags, radius = lr.mass, lr.cooldown, lr.calm, lr.flags, lr.radius
    held_count = held.count
    for i in range(n):
        if held_count[i] > 0 or may_split(i, mass, cooldown, flags, heavy_mass) or may_merge(i, calm, cooldown, flags,
                                                                                              calm_time):
            return True
        for slot in range(held_wall.shape[1]):
            if held_wall[i, slot] > radius[i]:
                return True
    return False


@njit()
def _dilate_axis(src, dst, dims, lo, hi, axis, k):
    """Write to ``dst`` the cells of ``src`` widened by ``k`` both ways along ``axis``, in the box [lo, hi].

    ``lo`` and ``hi`` are 3-tuples of cell indices.
    """
    nb, nc = dims[1], dims[2]
    stride = nb * nc if axis == 0 else (nc if axis == 1 else 1)
    # the lines along ``axis`` start on the box's lower face across it
    last0 = lo[0] if axis == 0 else hi[0]
    last1 = lo[1] if axis == 1 else hi[1]
    last2 = lo[2] if axis == 2 else hi[2]
    for a in range(lo[0], last0 + 1):
        for b in range(lo[1], last1 + 1):
            for c in range(lo[2], last2 + 1):
                base = (a * nb + b) * nc + c
                seen = -(1 << 30)  # the last flagged cell on the line, going up
                for t in range(lo[axis], hi[axis] + 1):
                    q = base + (t - lo[axis]) * stride
                    if src[q]:
                        seen = t
                    dst[q] = 1 if t - seen <= k else 0
                seen = 1 << 30  # going down
                for t in range(hi[axis], lo[axis] - 1, -1):
                    q = base + (t - lo[axis]) * stride
                    if src[q]:
                        seen = t
                    if seen - t <= k:
                        dst[q] = 1


@njit()
def flag_near(x, n, select, reach, grid, cells, tmp, flags, bit):
    """Set ``bit`` in ``flags`` for the rows ``i < n`` near a row with ``select[i]``.

    On ``grid`` (its origin, cell size and dims), a row is flagged when its cell lies within
    k = ceil(reach / h) cells of a selected row's cell along every axis: every row within
    ``reach`` [m] of a selected one, and some up to two cells farther. The selected cells are
    widened by k along each axis in turn, inside their bounding box grown by k, so the cost does
    not grow with the reach or the grid. ``cells`` and ``tmp`` (one uint8 per cell) are scratch.
    """
    origin, inv_h, dims = grid.origin, grid.inv_h, grid.dims
    k = int(math.ceil(reach * inv_h))
    lo0 = lo1 = lo2 = 1 << 30
    hi0 = hi1 = hi2 = -1
    for i in range(n):
        if select[i]:
            a, b, c = cell_coords(x[i, 0], x[i, 1], x[i, 2], origin, inv_h, dims)
            lo0, lo1, lo2 = min(lo0, a), min(lo1, b), min(lo2, c)
            hi0, hi1, hi2 = max(hi0, a), max(hi1, b), max(hi2, c)
    if hi0 < 0:
        return
    lo = (max(lo0 - k, 0), max(lo1 - k, 0), max(lo2 - k, 0))
    hi = (min(hi0 + k, dims[0] - 1), min(hi1 + k, dims[1] - 1), min(hi2 + k, dims[2] - 1))
    for a in range(lo[0], hi[0] + 1):
        for b in range(lo[1], hi[1] + 1):
            base = (a * dims[1] + b) * dims[2]
            for c in range(lo[2], hi[2] + 1):
                cells[base + c] = 0
    for i in range(n):
        if select[i]:
            a, b, c = cell_coords(x[i, 0], x[i, 1], x[i, 2], origin, inv_h, dims)
            cells[(a * dims[1] + b) * dims[2] + c] = 1
    _dilate_axis(cells, tmp, dims, lo, hi, 0, k)
    _dilate_axis(tmp, cells, dims, lo, hi, 1, k)
    _dilate_axis(cells, tmp, dims, lo, hi, 2, k)
    for i in range(n):
        a, b, c = cell_coords(x[i, 0], x[i, 1], x[i, 2], origin, inv_h, dims)
        if lo[0] <= a <= hi[0] and lo[1] <= b <= hi[1] and lo[2] <= c <= hi[2] and tmp[(a * dims[1] + b) * dims[2] + c]:
            flags[i] |= bit


@njit(inline="always")
def _any_seed(seed, a0, a1, b0, b1, c0, c1, dims):
    """Whether a cell of the box [a0, a1] x [b0, b1] x [c0, c1] (cell indices) is flagged in ``seed``."""
    for a in range(a0, a1 + 1):
        for b in range(b0, b1 + 1):
            base = (a * dims[1] + b) * dims[2]
            for c in range(c0, c1 + 1):
                if seed[base + c]:
                    return True
    return False


@pnjit()
def classify(lr, n, grid, seed, rule, columns, colliders, pose, surface, status, todo, work):
    """Classify every LR particle as boundary, neutral or mergeable.

    A particle is *boundary* if (a) it has at most ``rule.n_isolated`` neighbours within
    ``rule.reach`` times its radius, (b) it is near the free surface: the mean direction to the
    neighbours whose surface is within ``rule.shell`` of its own, each weighted by the solid
    angle it covers, has a length above ``rule.split_offset`` (the solid angle makes a small
    particle next to big ones look surrounded, which the plain centre of its neighbours does
    not) and it lies within ``rule.surface_depth`` of the top or the bottom of the material in
    its column (the bottom counts unless it is on the floor; deeper inside, a mix of sizes can
    tilt that direction without any free surface near; a particle two of its radii deeper than
    that may merge whatever the direction), (c) its neighbourhood is flat (a thin layer: the
    smallest / largest eigenvalue of the neighbour covariance is below ``rule.planar_ratio``),
    or (d) it is within ``rule.bucket_reach`` of the bucket. The floor and the container walls
    continue the material: neighbours are mirrored across a wall, so a particle resting on them
    is not a surface particle. A non-boundary particle is *mergeable* if that length is below
    ``rule.merge_offset`` (hysteresis), it is slower than ``rule.merge_speed`` and
    :func:`may_merge`; otherwise it is *neutral*. A particle that neither :func:`may_split` nor
    may merge is neutral without being examined.

    Tests (a)-(c) depend only on the positions and radii around the particle, so they are
    recomputed only for particles whose neighbourhood holds a cell flagged in ``seed`` (a
    particle moved, appeared or disappeared there since the last pass); the others keep their
    ``surface`` value (NaN: not examined last time, so it is now), which makes the result the
    same as a full classification.

    Args:
        lr: the LR particles (>= n rows).
        n: live particles.
        grid: an LR grid sorted on ``lr.x`` (any cell size; each particle scans the cells its
            reach spans).
        seed: (n_cells,) uint8, the changed cells (all ones for a full classification).
        rule: the thresholds.
        columns: the extent of the material over its columns (:func:`column_extent`).
        colliders: the container (its walls and floor mirror the neighbours) and the bucket.
        pose: the bucket's pose.
        surface: in/out, (>= n,) float64: the offset of test (b), inf where (a) or (c) holds.
        status: output, (>= n,) int8: BOUNDARY, NEUTRAL or MERGEABLE.
        todo: scratch, (>= n,) int8.
        work: scratch, (>= n,) int64.

    Returns:
        the number of particles whose tests (a)-(c) were recomputed.
    """
    x, radius, mass, cooldown, calm, flags = lr.x, lr.radius, lr.mass, lr.cooldown, lr.calm, lr.flags
    # which particles need their tests (a)-(c) recomputed: listed first, then shared out evenly
    # (they cluster where something moved, which a split of the index range would not balance)
    for i in prange(n):
        todo[i] = 0
        if not (may_merge(i, calm, cooldown, flags, rule.calm_time) or may_split(i, mass, cooldown, flags,
                                                                                   rule.heavy_mass)):
            # can neither split nor merge: not examined (its offset is recomputed when it can)
            surface[i] = math.nan
            continue
        todo[i] = 2 if _stale(i, x, radius, grid, seed, rule, surface) else 1
    examined = 0
    for i in range(n):
        if todo[i] == 2:
            work[examined] = i
            examined += 1
    for k in prange(examined):
        i = work[k]
        surface[i] = _surface_offset(i, x, radius, grid, rule, colliders.lo, colliders.hi)
    for i in prange(n):
        status[i] = NEUTRAL if todo[i] == 0 else _status(i, lr, surface[i], rule, columns, colliders, pose)
    return examined


@njit(inline="always")
def _classify_box(i, radius, rule):
    """Half side [m] of the box around particle ``i`` that holds every neighbour its tests (a)-(c) see."""
    return max(rule.reach * radius[i] + max(rule.r_max - radius[i], 0.0), radius[i] + rule.r_max + rule.shell)


@njit()
def _stale(i, x, radius, grid, seed, rule, surface):
    """Whether the tests (a)-(c) of particle ``i`` must be recomputed: never examined, or a seed in its box."""
    box = _classify_box(i, radius, rule)
    a0, b0, c0 = cell_coords(x[i, 0] - box, x[i, 1] - box, x[i, 2] - box, grid.origin, grid.inv_h, grid.dims)
    a1, b1, c1 = cell_coords(x[i, 0] + box, x[i, 1] + box, x[i, 2] + box, grid.origin, grid.inv_h, grid.dims)
    return math.isnan(surface[i]) or _any_seed(seed, a0, a1, b0, b1, c0, c1, grid.dims)


@njit()
def _status(i, lr, offset, rule, columns, colliders, pose):
    """Status of an examined particle ``i`` from its surface ``offset``, its column's depth and the bucket."""
    x, radius, lo = lr.x, lr.radius, colliders.lo
    tops, bottoms = columns.tops, columns.bottoms
    px = x[i, 0]
    py = x[i, 1]
    pz = x[i, 2]
    ca = min(max(int((px - lo[0]) / columns.side), 0), tops.shape[0] - 1)
    cb = min(max(int((py - lo[1]) / columns.side), 0), tops.shape[1] - 1)
    inside = tops[ca, cb] - pz - radius[i]
    if bottoms[ca, cb] > lo[2] + 0.5 * radius[i]:  # a column resting on the floor has no free bottom
        inside = min(inside, pz - radius[i] - bottoms[ca, cb])
    st = BOUNDARY
    if offset <= rule.split_offset or (inside > rule.surface_depth and offset < math.inf):
        st = NEUTRAL
        speed = math.sqrt(lr.v[i, 0] ** 2 + lr.v[i, 1] ** 2 + lr.v[i, 2] ** 2)
        # hysteresis in depth as well: a merge raises the particle's top by up to a radius
        deep = inside > rule.surface_depth + 2.0 * radius[i]
        if (offset < rule.merge_offset or deep) and speed < rule.merge_speed and may_merge(
            i, lr.calm, lr.cooldown, lr.flags, rule.calm_time
        ):
            st = MERGEABLE
    if st != BOUNDARY and colliders.has_bucket:
        phi, _, _, _ = rigid_sdf(px, py, pz, colliders.bucket_boxes, pose.rot, pose.trans, rule.bucket_reach)
        if phi < rule.bucket_reach:
            st = BOUNDARY
    return st


@njit()
def _wall_images(px, py, pz, box, lo, hi):
    """The images of the neighbours within ``box`` [m] of a point, as bits.

    Bit 0: the neighbours themselves; bits 1-5: their mirrors in the walls x-, x+, y-, y+ and the
    floor (no ceiling) of the container ``lo``, ``hi`` [m], where that wall is within the box.
    """
    images = 1
    for image in range(1, 6):
        axis = (image - 1) // 2
        wall = lo[axis] if image % 2 == 1 else hi[axis]
        p_axis = px if axis == 0 else (py if axis == 1 else pz)
        if abs(p_axis - wall) <= box:
            images |= 1 << image
    return images


@njit()
def _mirrored(image, xj, yj, zj, px, py, pz, lo, hi):
    """Offset [m] from (px, py, pz) to the mirror ``image`` of (xj, yj, zj): 1-4 walls x-, x+, y-, y+; 5 floor."""
    dx = xj - px
    dy = yj - py
    dz = zj - pz
    if image == 1:
        dx = 2.0 * lo[0] - xj - px
    elif image == 2:
        dx = 2.0 * hi[0] - xj - px
    elif image == 3:
        dy = 2.0 * lo[1] - yj - py
    elif image == 4:
        dy = 2.0 * hi[1] - yj - py
    else:
        dz = 2.0 * lo[2] - zj - pz
    return dx, dy, dz


@njit(inline="always")
def _surface_offset(i, x, radius, grid, rule, lo, hi):
    """Tests (a)-(c) of :func:`classify` for particle ``i``: its surface offset, or inf."""
    dims, start, order, shell = grid.dims, grid.start, grid.order, rule.shell
    box = _classify_box(i, radius, rule)
    reach_r = rule.reach * radius[i]
    px = x[i, 0]
    py = x[i, 1]
    pz = x[i, 2]
    a0, b0, c0 = cell_coords(px - box, py - box, pz - box, grid.origin, grid.inv_h, dims)
    a1, b1, c1 = cell_coords(px + box, py + box, pz + box, grid.origin, grid.inv_h, dims)
    wx = wy = wz = wsum = 0.0  # solid-angle weighted directions to the neighbours of test (b)
    cnt = 0  # neighbours of tests (a) and (c), their mean and second moments
    mx = my = mz = 0.0
    sxx = syy = szz = sxy = sxz = syz = 0.0
    images = _wall_images(px, py, pz, box, lo, hi)  # the mirrors come from the same cells
    ri = radius[i]
    for a in range(a0, a1 + 1):
        for b in range(b0, b1 + 1):
            base = (a * dims[1] + b) * dims[2]
            for s in range(start[base + c0], start[base + c1 + 1]):
                j = order[s]
                xj = x[j, 0]
                yj = x[j, 1]
                zj = x[j, 2]
                rj = radius[j]
                near = ri + rj + shell
                near2 = near * near
                # a neighbour bigger than i counts while its centre is within reach plus the
                # difference of the radii (its near side is where a same-size one would be)
                lim = reach_r + max(rj - ri, 0.0)
                lim2 = lim * lim
                for image in range(6):
                    if image == 0:
                        if j == i:
                            continue
                        dx = xj - px
                        dy = yj - py
                        dz = zj - pz
                    elif images == 1:  # no wall within the box: no mirrors (the common case)
                        break
                    elif not (images >> image) & 1:
                        continue
                    else:
                        dx, dy, dz = _mirrored(image, xj, yj, zj, px, py, pz, lo, hi)
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 >= near2 and d2 >= lim2:  # the usual case: too far for either test
                        continue
                    if d2 < near2 and d2 > 0.0:
                        d = math.sqrt(d2)
                        sin_t = min(rj / d, 1.0)
                        omega = 1.0 - math.sqrt(1.0 - sin_t * sin_t)  # solid angle / 2 pi
                        wx += omega * dx / d
                        wy += omega * dy / d
                        wz += omega * dz / d
                        wsum += omega
                    if d2 >= lim2:
                        continue
                    cnt += 1
                    mx += dx
                    my += dy
                    mz += dz
                    sxx += dx * dx
                    syy += dy * dy
                    szz += dz * dz
                    sxy += dx * dy
                    sxz += dx * dz
                    syz += dy * dz
    if cnt <= rule.n_isolated:
        return math.inf
    inv = 1.0 / cnt
    mx *= inv
    my *= inv
    mz *= inv
    ratio = _smallest_eigen_ratio(sxx * inv - mx * mx, syy * inv - my * my, szz * inv - mz * mz,
                                  sxy * inv - mx * my, sxz * inv - mx * mz, syz * inv - my * mz)  # fmt: skip
    if ratio < rule.planar_ratio:
        return math.inf
    return math.sqrt(wx * wx + wy * wy + wz * wz) / wsum if wsum > 0.0 else 1.0


@njit()
def _merge_overlap(x, mass, radius, nbr, count, i, j):
    """Largest overlap [m] of the sphere merged from i and j with the other neighbours of either."""
    m = mass[i] + mass[j]
    c0 = (mass[i] * x[i, 0] + mass[j] * x[j, 0]) / m
    c1 = (mass[i] * x[i, 1] + mass[j] * x[j, 1]) / m
    c2 = (mass[i] * x[i, 2] + mass[j] * x[j, 2]) / m
    r = (radius[i] ** 3 + radius[j] ** 3) ** (1.0 / 3.0)
    worst = 0.0
    cap = nbr.shape[1]
    for side in range(2):
        p = i if side == 0 else j
        for a in range(min(count[p], cap)):
            k = nbr[p, a]
            if k == i or k == j:
                continue
            d = math.sqrt((x[k, 0] - c0) ** 2 + (x[k, 1] - c1) ** 2 + (x[k, 2] - c2) ** 2)
            worst = max(worst, r + radius[k] - d)
    return worst


@njit(inline="always")
def _calm_around(i, x, v, n, nbr, count, rel_speed):
    """No listed neighbour of ``i`` comes closer to it faster than ``rel_speed`` [m/s]."""
    for a in range(min(count[i], nbr.shape[1])):
        k = nbr[i, a]
        if k >= n:
            continue
        dx = x[i, 0] - x[k, 0]
        dy = x[i, 1] - x[k, 1]
        dz = x[i, 2] - x[k, 2]
        closing = (v[k, 0] - v[i, 0]) * dx + (v[k, 1] - v[i, 1]) * dy + (v[k, 2] - v[i, 2]) * dz
        if closing > 0.0 and closing * closing >= rel_speed * rel_speed * (dx * dx + dy * dy + dz * dz):
            return False
    return True


@njit(inline="always")
def _graded(i, j, x, mass, radius, n, nbr, count, grade):
    """The pair's merged mass is at most ``grade`` times that of every particle touching either."""
    m = (mass[i] + mass[j]) / grade
    for side in range(2):
        p = i if side == 0 else j
        for a in range(min(count[p], nbr.shape[1])):
            k = nbr[p, a]
            if k >= n or k == i or k == j or mass[k] >= m:
                continue
            d2 = (x[p, 0] - x[k, 0]) ** 2 + (x[p, 1] - x[k, 1]) ** 2 + (x[p, 2] - x[k, 2]) ** 2
            if d2 < (1.1 * (radius[p] + radius[k])) ** 2:
                return False
    return True


@njit()
def pair_for_merge(lr, n, status, neighbors, max_mass, rel_speed, room, partner, grade):
    """Greedy, deterministic pairing of mergeable neighbours; returns the number of pairs.

    Particles are visited in index order; each takes its nearest still-free mergeable
    neighbour whose combined mass stays within ``max_mass`` [kg], whose velocity differs by less
    than ``rel_speed`` [m/s], and for which the merged sphere (radius cbrt(r_i^3 + r_j^3) at the
    centre of mass) overlaps no other neighbour of the pair by more than ``room`` [m] (``inf``:
    not checked). Both must be calm around: a neighbour closing in on either faster than
    ``rel_speed`` (a grain about to land) would meet the merged sphere elsewhere than the old
    pair, and the merge would change that collision. With ``grade`` > 0 the merged mass must
    also be at most ``grade`` times that of every other particle touching either (within 1.1
    times the contact distance). ``status`` (>= n,) is the :func:`classify` result and
    ``neighbors`` the LR neighbour lists.
    ``partner`` (>= n,) int64 gets the partner index or -1; the lower index of a pair keeps
    the merged particle.
    """
    x, v, mass, radius = lr.x, lr.v, lr.mass, lr.radius
    nbr, count = neighbors.nbr, neighbors.count
    for i in range(n):
        partner[i] = -1
    pairs = 0
    cap = nbr.shape[1]
    for i in range(n):
        if status[i] != MERGEABLE or partner[i] != -1 or not _calm_around(i, x, v, n, nbr, count, rel_speed):
            continue
        best = -1
        best_d2 = 1e30
        for a in range(min(count[i], cap)):
            j = nbr[i, a]
            if j >= n or status[j] != MERGEABLE or partner[j] != -1:
                continue
            if mass[i] + mass[j] > max_mass:
                continue
            dvx = v[i, 0] - v[j, 0]
            dvy = v[i, 1] - v[j, 1]
            dvz = v[i, 2] - v[j, 2]
            if dvx * dvx + dvy * dvy + dvz * dvz >= rel_speed * rel_speed or not _calm_around(j, x, v, n, nbr,
                                                                                                count, rel_speed):
                continue
            d2 = (x[i, 0] - x[j, 0]) ** 2 + (x[i, 1] - x[j, 1]) ** 2 + (x[i, 2] - x[j, 2]) ** 2
            if d2 < best_d2 and (room == math.inf or _merge_overlap(x, mass, radius, nbr, count, i, j) <= room) and (
                grade <= 0.0 or _graded(i, j, x, mass, radius, n, nbr, count, grade)
            ):
                best_d2 = d2
                best = j
        if best >= 0:
            partner[i] = best
            partner[best] = i
            pairs += 1
    return pairs


@njit()
def _gather_touching(i, j, x, radius, neighbors, held, scratch):
    """Neighbours of ``i`` (and ``j`` if >= 0), before they change: returns their count.

    ``scratch.cand`` gets each distinct live neighbour row once (list and held neighbours, and
    the appended children of neighbours split in this pass), ``scratch.touched`` whether it
    touches ``i`` or ``j`` now (centre distance below its rest distance times 1 +
    TOUCH_TOLERANCE) and ``scratch.load`` its largest compression (rest distance minus centre
    distance, >= 0) [m]: the overlap by which the contact carries its share of the weight.
    ``scratch.listed`` marks the rows already in ``cand``; it is all False on entry and again
    on return.
    """
    nbr, nbr_count = neighbors.nbr, neighbors.count
    held_count, held_row = held.count, held.row
    dead, second_child, cand, touched, load, listed = (scratch.dead, scratch.second_child, scratch.cand,
                                                       scratch.touched, scratch.load, scratch.listed)  # fmt: skip
    m = 0
    cap = nbr.shape[1]
    for side in range(2):
        p = i if side == 0 else j
        if p < 0:
            continue
        total = min(nbr_count[p], cap) + held_count[p]
        for a in range(total):
            k0 = nbr[p, a] if a < min(nbr_count[p], cap) else held_row[p, a - min(nbr_count[p], cap)]
            for extra in range(2):
                k = k0 if extra == 0 else second_child[k0]
                if k < 0 or k == i or k == j or dead[k] or listed[k] or m >= cand.shape[0]:
                    continue
                listed[k] = True
                hit = False
                press = 0.0
                for q in (i, j):
                    if q >= 0:
                        rest = rest_distance(q, k, radius, held)
                        d = distance(x, q, k)
                        if d < rest * (1.0 + TOUCH_TOLERANCE):
                            hit = True
                            press = max(press, rest - d)
                cand[m] = k
                touched[m] = hit
                load[m] = press
                m += 1
    for t in range(m):
        listed[cand[t]] = False
    return m


@njit()
def _take_over(i, j, x, radius, neighbors, held, held_wall, colliders, scratch):
    """Before ``i`` (and ``j`` if >= 0) change: note what they touch, then end their holds.

    Returns the number of neighbours noted by :func:`_gather_touching`; ``scratch.wall_touched``
    and ``scratch.wall_load`` get the static colliders they touch (:func:`~sim.kernels.held.wall_touch`).
    """
    m_near = _gather_touching(i, j, x, radius, neighbors, held, scratch)
    scratch.wall_touched[:] = False
    scratch.wall_load[:] = 0.0
    for q in (i, j):
        if q >= 0:
            wall_touch(q, x, radius, held_wall, colliders, scratch.wall_touched, scratch.wall_load)
    for q in (i, j):
        if q >= 0:
            forget_held(q, held)
    return m_near


@njit()
def _hold_around(c, x, radius, m, scratch, held):
    """Hold every contact of the new particle ``c`` that overlaps or that touched the old one.

    The ``m`` neighbours are those :func:`_gather_touching` noted in ``scratch``. A contact that
    touched keeps its compression (``scratch.load``): its rest distance is the centre distance
    plus it, so it goes on carrying the same weight. Returns the number of contacts that found
    no free slot (they are solved as ordinary ones).
    """
    cand, touched, load = scratch.cand, scratch.touched, scratch.load
    lost = 0
    for t in range(m):
        k = cand[t]
        d = distance(x, c, k)
        if d < radius[c] + radius[k] or touched[t]:
            if not hold(c, k, d + load[t] if touched[t] else d, held):
                lost += 1
    return lost


@njit()
def _hold_new_overlaps(c, x, radius, grid, search, scratch, held):
    """Hold every overlap of the new particle ``c`` not held yet, found in the adaptivity ``grid``.

    The grid was sorted at the start of the pass, so the cells within ``search`` [m] of ``c``
    hold every particle that can overlap it when ``search`` is at least r_c plus the largest
    radius plus the farthest any particle moved since the sort. Children appended in this pass
    are reached through ``scratch.second_child``; rows ``scratch.dead`` are skipped. Returns the
    number of overlaps that found no free slot.
    """
    origin, inv_h, dims, start, order = grid.origin, grid.inv_h, grid.dims, grid.start, grid.order
    dead, second_child = scratch.dead, scratch.second_child
    lost = 0
    a0, b0, c0 = cell_coords(x[c, 0] - search, x[c, 1] - search, x[c, 2] - search, origin, inv_h, dims)
    a1, b1, c1 = cell_coords(x[c, 0] + search, x[c, 1] + search, x[c, 2] + search, origin, inv_h, dims)
    for a in range(a0, a1 + 1):
        for b in range(b0, b1 + 1):
            base = (a * dims[1] + b) * dims[2]
            for slot in range(start[base + c0], start[base + c1 + 1]):
                q = order[slot]
                for extra in range(2):
                    k = q if extra == 0 else second_child[q]
                    if k < 0 or k == c or dead[k]:
                        continue
                    d = distance(x, c, k)
                    if d < radius[c] + radius[k] and held_slot(c, k, held.count, held.row) < 0:
                        if not hold(c, k, d, held):
                            lost += 1
    return lost


@njit()
def hold_pushed(x, radius, n, pushed, grid, search, scratch, held):
    """Hold the new overlaps of every particle flagged in ``pushed`` (out of a collider).

    See :func:`_hold_new_overlaps` for ``grid``, ``search`` [m] and ``scratch``. Returns the
    number of overlaps that found no free slot.
    """
    lost = 0
    for c in range(n):
        if pushed[c]:
            lost += _hold_new_overlaps(c, x, radius, grid, search, scratch, held)
    return lost


@njit()
def _merge_into(i, j, lr, base_mass, cooldown_time):
    """Merge particle ``j`` into ``i`` (paper Eq. 1); returns how far i's centre moved [m].

    ``i`` takes the summed mass, the volume-summed radius, the centre of mass and the momentum
    average of both velocities; its cool-down restarts and it is no longer a split child.
    """
    x, v, v_held, mass = lr.x, lr.v, lr.v_held, lr.mass
    m1 = mass[i]
    m2 = mass[j]
    m = m1 + m2
    shift = 0.0
    for a in range(3):
        com = (m1 * x[i, a] + m2 * x[j, a]) / m
        shift += (com - x[i, a]) ** 2
        x[i, a] = com
        v[i, a] = (m1 * v[i, a] + m2 * v[j, a]) / m
        v_held[i, a] = (m1 * v_held[i, a] + m2 * v_held[j, a]) / m
    mass[i] = m
    lr.inv_mass[i] = 1.0 / m
    lr.radius[i] = (lr.radius[i] ** 3 + lr.radius[j] ** 3) ** (1.0 / 3.0)
    lr.level[i] = np.int8(round(math.log2(m / base_mass)))
    lr.cooldown[i] = cooldown_time
    lr.flags[i] &= ~FLAG_SPLIT
    return math.sqrt(shift)


@njit()
def merge_pairs(lr, n, partner, base_mass, cooldown_time, neighbors, held, held_wall, colliders, grid, search,
                scratch, removed, moved):  # fmt: skip
    """Merge each pair (paper Eq. 1) into its lower index; returns (removed rows, unheld contacts).

    m = m1 + m2; v = (m1 v1 + m2 v2) / m (also for the held-back velocity); r = cbrt(r1^3 + r2^3);
    x = centre of mass. Every contact of the merged particle that overlaps, or whose neighbour
    touched one of the pair, is held at its distance (``sim.kernels.held``), and so is its
    distance to a wall, the floor or an obstacle one of the pair touched: nothing around it
    moves. The higher index is marked ``scratch.dead`` and listed in ``removed`` (ascending) for
    compaction (after the caller's collider push-out); the merged particle's cool-down restarts.

    The new overlaps of a merged particle c are searched in the grid (sorted before the pass)
    within r_c + the largest radius + how far any particle moved since the sort: ``moved`` [m]
    (by the splits) at first, then also by the merges so far; never beyond ``search`` [m].

    Args:
        lr: the LR particles (rewritten).
        n: live particles.
        partner: (>= n,) int64, :func:`pair_for_merge`'s pairing.
        base_mass: mass of a base particle [kg] (sets the level).
        cooldown_time: cool-down of a merged particle [s].
        neighbors: the LR neighbour lists of the particles before the pass's splits.
        held: the held contacts (updated).
        held_wall: held collider distances [m], (>= n, 6) (updated).
        colliders: the container and obstacles.
        grid: the adaptivity grid, sorted at the start of the pass.
        search: the largest reach of the overlap search [m].
        scratch: the pass's bookkeeping; ``second_child`` names the children of its splits.
        removed: output, (>= n,) int64: the removed rows, ascending.
        moved: how far the splits moved any particle [m].
    """
    x, radius = lr.x, lr.radius
    r_max = 0.0
    for i in range(n):
        r_max = max(r_max, radius[i])
    k = 0
    lost = 0
    for i in range(n):
        j = partner[i]
        if j < 0 or j < i:
            continue
        m_near = _take_over(i, j, x, radius, neighbors, held, held_wall, colliders, scratch)
        held_wall[j, :] = 0.0
        shift = _merge_into(i, j, lr, base_mass, cooldown_time)
        scratch.dead[j] = True
        lost += _hold_around(i, x, radius, m_near, scratch, held)
        moved = max(moved, shift)
        r_max = max(r_max, radius[i])
        reach = min(search, radius[i] + r_max + moved)
        lost += _hold_new_overlaps(i, x, radius, grid, reach, scratch, held)
        hold_walls(i, x, radius, held_wall, colliders, scratch.wall_touched, scratch.wall_load)
        removed[k] = j
        k += 1
    removed[:k].sort()
    return k, lost


@njit()
def compact(arrays3, arrays1, flags, level, held, held_wall, n, removed, k):
    """Remove rows ``removed[:k]`` (ascending) by moving the last live rows in; returns the new n.

    ``arrays3`` is a tuple of (capacity, 3) arrays, ``arrays1`` of (capacity,) float arrays;
    ``flags`` and ``level`` are the int arrays, ``held`` and ``held_wall`` [m] (capacity, 6)
    the holds. Removed rows must hold no contacts; a moved row's held partners learn its new row.
    """
    held_count, held_row, held_dist = held.count, held.row, held.dist
    for t in range(k - 1, -1, -1):
        r = removed[t]
        last = n - 1
        if r != last:
            for arr in arrays3:
                for a in range(3):
                    arr[r, a] = arr[last, a]
            for arr1 in arrays1:
                arr1[r] = arr1[last]
            flags[r] = flags[last]
            level[r] = level[last]
            held_count[r] = held_count[last]
            for s in range(held_count[last]):
                q = held_row[last, s]
                held_row[r, s] = q
                held_dist[r, s] = held_dist[last, s]
                held_row[q, held_slot(q, last, held_count, held_row)] = r
            held_count[last] = 0
            for slot in range(held_wall.shape[1]):
                held_wall[r, slot] = held_wall[last, slot]
        n -= 1
    return n


@njit()
def split_candidates(status, lr, n, base_mass, out):
    """Mark in ``out`` (>= n,) bool the boundary particles that split now; returns their number.

    A particle splits when its ``status`` is ``BOUNDARY`` and it :func:`may_split` (at least
    ``SPLIT_MASSES`` base masses of ``base_mass`` [kg], no merge cool-down).
    """
    k = 0
    for i in range(n):
        out[i] = status[i] == BOUNDARY and may_split(i, lr.mass, lr.cooldown, lr.flags, SPLIT_MASSES * base_mass)
        k += out[i]
    return k


@njit()
def _split_into(i, c, lr, direction, base_mass, cooldown_time):
    """Split particle ``i`` into itself and the new row ``c`` (paper Eq. 2, see :func:`split_particles`).

    The children touch along the unit vector ``direction`` (3,) about the parent's centre of mass.
    """
    x, v, v_held, mass, radius = lr.x, lr.v, lr.v_held, lr.mass, lr.radius
    m = mass[i]
    k = math.floor(m / base_mass + 1e-6)  # whole base masses
    m_c = 0.5 * m if k % 2 == 0 else (k // 2) * base_mass  # the appended child
    m_i = m - m_c
    r_i = radius[i] * (m_i / m) ** (1.0 / 3.0)
    r_c = radius[i] * (m_c / m) ** (1.0 / 3.0)
    for a in range(3):
        span = (r_i + r_c) * direction[a]
        x[c, a] = x[i, a] - (m_i / m) * span
        x[i, a] = x[i, a] + (m_c / m) * span
        v[c, a] = v[i, a]
        v_held[c, a] = v_held[i, a]
    for idx, m_child, r_child in ((i, m_i, r_i), (c, m_c, r_c)):
        mass[idx] = m_child
        lr.inv_mass[idx] = 1.0 / m_child
        radius[idx] = r_child
        lr.level[idx] = np.int8(max(round(math.log2(m_child / base_mass)), 0))
        lr.cooldown[idx] = cooldown_time
        lr.flags[idx] = lr.flags[i] | FLAG_SPLIT


@njit()
def split_particles(lr, n, splitting, base_mass, directions, cooldown_time, capacity, neighbors, held, held_wall,
                    colliders, grid, search, scratch):  # fmt: skip
    """Split every particle marked in ``splitting`` (:func:`split_candidates`) in two (paper Eq. 2).

    A particle of k base masses (merges add whole base masses) splits into floor(k / 2) and
    the rest: m / 2 each and radius r / cbrt(2) for even k, as in Eq. 2; for odd k the nearest
    whole halves, so that no child is lighter than the base mass (halving 3 base masses would
    leave children of 1.5 and then 0.75, finer than the base resolution). Radii keep the volume
    (r_child^3 / r^3 = m_child / m); both children get the parent's velocity (momentum and
    kinetic energy conserved) and touch, placed along the unit vector ``directions[i]`` drawn by
    the caller about the parent's centre, which stays their centre of mass. The second child is
    appended (``scratch.second_child[i]`` names it); both restart their cool-down. Each child
    holds every contact that overlaps or whose neighbour touched the parent, and its distance to
    every wall, floor or obstacle the parent touched (``sim.kernels.held``). Rows marked
    ``scratch.dead`` are skipped as neighbours.

    Args:
        lr: the LR particles (rewritten; children appended from row n).
        n: live particles.
        splitting: (>= n,) bool, the particles to split.
        base_mass: mass of a base particle [kg].
        directions: (>= n, 3) unit vectors, the children's axis per parent.
        cooldown_time: cool-down of a split child [s].
        capacity: rows available in ``lr``.
        neighbors: the LR neighbour lists.
        held: the held contacts (updated).
        held_wall: held collider distances [m], (capacity, 6) (updated).
        colliders: the container and obstacles.
        grid: the adaptivity grid, sorted at the start of the pass.
        search: reach of the overlap search [m].
        scratch: the pass's bookkeeping.

    Returns:
        (new live count, unheld contacts), or (-1, 0) with nothing written if the children
        would not fit in ``capacity``.
    """
    x, radius = lr.x, lr.radius
    dead, second_child = scratch.dead, scratch.second_child
    need = 0
    for i in range(n):
        if splitting[i] and not dead[i]:
            need += 1
    if n + need > capacity:
        return -1, 0
    m_new = n
    lost = 0
    for i in range(n):
        if not splitting[i] or dead[i]:
            continue
        m_near = _take_over(i, -1, x, radius, neighbors, held, held_wall, colliders, scratch)
        c = m_new
        _split_into(i, c, lr, directions[i], base_mass, cooldown_time)
        held.count[c] = 0
        dead[c] = False
        second_child[c] = -1
        second_child[i] = c
        lost += _hold_around(i, x, radius, m_near, scratch, held)
        lost += _hold_around(c, x, radius, m_near, scratch, held)
        for child in (i, c):
            lost += _hold_new_overlaps(child, x, radius, grid, search, scratch, held)
        hold_walls(i, x, radius, held_wall, colliders, scratch.wall_touched, scratch.wall_load)
        hold_walls(c, x, radius, held_wall, colliders, scratch.wall_touched, scratch.wall_load)
        m_new += 1
    return m_new, lost
