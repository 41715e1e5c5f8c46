"""High-resolution (HR) grain kernels: sampling, advection by the LR field, re-seeding, heightmap.

Advection follows Ihmsen et al. (2012); grains collide with the colliders but never with LR
particles, and never feed back into the LR dynamics.

The kernels take the argument groups below and those of :mod:`sim.kernels.groups`. Rules for
groups in a ``prange`` kernel (numba 0.68):

- Groups are flat (no group holds another): numba cannot pass a nested named tuple into a
  ``prange`` body.
- An array the body writes is taken out of its group before the loop (``xh = grains.x``) and
  read and written through that one name: writes through a field read inside the body
  (``grains.x[i, 0] = ...``) are dropped, and so may be those through an array unpacked from a
  group (``xh, vh = grains``). A called, not inlined kernel may write through a group.
- :func:`advect` takes every array out before its loop, so that numba hoists the terms that
  depend only on them (``dt * gravity[k]``) out of it.

No kernel here uses fastmath: with reassociation or contraction allowed, the code numba compiles
in a process rounds differently from the code it loads from its disk cache.
"""

import math
from fractions import Fraction
from typing import NamedTuple

import numpy as np
from numba import prange

from sim._jit import njit, pnjit
from sim.kernels.geometry import boxes_sdf, near_boxes, rigid_sdf
from sim.kernels.neighbors import cell_coords, gather_rows, gather_values
from sim.state import FIELD_SUPPORT

#: Sorted grains per work block of :func:`advect`.
GRAIN_BLOCK = 512

#: :func:`mark_active_cells` flags every cell once more than 1 / MARK_ALL_SHARE of the LR move.
MARK_ALL_SHARE = 4

#: Squared field support in LR radii: LR particle j reaches a point at d^2 / r_j^2 below this.
FIELD_SUPPORT2 = FIELD_SUPPORT**2

#: 1 / FIELD_SUPPORT2, the factor of d^2 / r_j^2 in the advection weight.
_INV_SUPPORT2 = 1.0 / FIELD_SUPPORT2

#: Blend threshold c1 = w(r_j) = (1 - 1 / FIELD_SUPPORT2)^3, correctly rounded (exact rational first).
C1 = float((1 - 1 / Fraction(FIELD_SUPPORT2)) ** 3)


class Grains(NamedTuple):
    """The HR grains' state; rows index grains, the first ``m`` are live."""

    x: np.ndarray
    """Positions [m], (>= m, 3) float64."""
    v: np.ndarray
    """Velocities [m/s], (>= m, 3) float64."""
    lost: np.ndarray
    """Time spent without an LR neighbour [s], (>= m,) float64."""
    alpha: np.ndarray
    """Blend factor of the last update (0 carried by the LR field, 1 ballistic), (>= m,) float64."""
    still: np.ndarray
    """Whether the last update changed nothing (a fixed point of the update), (>= m,) bool."""


class LRField(NamedTuple):
    """The LR velocity field that carries the grains: the LR particles in grid-cell order (:func:`gather_sorted`)."""

    x: np.ndarray
    """Positions [m], (3, >= n) float64."""
    v: np.ndarray
    """Velocities [m/s], (3, >= n) float64."""
    r: np.ndarray
    """Radii [m], (>= n,) float64."""
    inv_r2: np.ndarray
    """1 / radius^2 [1/m^2], (>= n,) float64."""
    r_max: float
    """The largest LR radius [m]."""
    reach: int
    """Stencil half-width in grid cells; ``reach`` cells span the largest support FIELD_SUPPORT * r_max."""


class LRChange(NamedTuple):
    """The LR particles now and at the grains' last update, which :func:`mark_active_cells` compares."""

    x: np.ndarray
    """Positions now [m], (>= n, 3) float64."""
    x_before: np.ndarray
    """Positions at the grains' last update [m], (>= n, 3) float64 (``ParticleState.x_grains``)."""
    radius: np.ndarray
    """Radii now [m], (>= n,) float64."""
    r_before: np.ndarray
    """Radii at the grains' last update, grown over merged or split balls (``ParticleState.r_grains``) [m], (>= n,)."""
    v: np.ndarray
    """Velocities [m/s], (>= n, 3) float64."""
    flags: np.ndarray
    """Particle flags (``sim.state.FLAG_*``), (>= n,) int32."""


class BucketMotion(NamedTuple):
    """The bucket's pose and motion at the end of each of the P parts of a grain update (:attr:`AdvectRule.parts`).

    Without a bucket: the identity, at rest.
    """

    rot: np.ndarray
    """Body-to-world rotations, (P, 3, 3)."""
    trans: np.ndarray
    """Body origins in the world [m], (P, 3)."""
    vel: np.ndarray
    """Velocities of the body origin [m/s], (P, 3)."""
    pitch_rate: np.ndarray
    """Pitch rates [rad/s], (P,); the pitch turns the body about +y by -pitch_rate."""


class Activity(NamedTuple):
    """Where the LR field may have changed since the last update; :func:`advect` skips resting grains elsewhere."""

    active: np.ndarray
    """Per grid cell, 0 where the LR field has not changed (:func:`mark_active_cells`), (>= n_cells,) uint8."""
    near_lo: np.ndarray
    """Low corner of the box around the bucket, where grains are always updated [m], (3,)."""
    near_hi: np.ndarray
    """High corner of that box [m], (3,); below ``near_lo`` on some axis for an empty box."""


class AdvectRule(NamedTuple):
    """The parameters of one :func:`advect` step."""

    dt: float
    """Step [s]."""
    parts: int
    """The grains' motion (blend, move, tether, colliders) runs in this many equal parts of ``dt``
    over the same LR field (1 for a frame; an update over several frames takes one per frame)."""
    gravity: np.ndarray
    """Gravitational acceleration [m/s^2], (3,)."""
    c2: float
    """Dominance threshold of the blend (dimensionless, Ihmsen et al. 2012)."""
    tether: float
    """Distance a grain may lie outside all LR spheres before it is pulled back [m]."""
    r_hr: float
    """Grain radius [m]."""
    rest_speed: float
    """A grain slower than this after its update stops [m/s]."""


class Candidates(NamedTuple):
    """Per-worker buffers of :func:`advect` for the LR candidates of one grid cell."""

    values: np.ndarray
    """Rows x, y, z [m], vx, vy, vz [m/s], 1 / r^2 [1/m^2] per candidate and two scratch rows (u and w of
    :func:`_field_sums`), (>= workers, 9, >= n) float64."""
    index: np.ndarray
    """Sorted LR index per candidate, (>= workers, >= n) int64."""


class MapArea(NamedTuple):
    """The cells of a height map: ``nx`` x ``ny`` equal cells over [x0, x1] x [y0, y1]."""

    x0: float
    """Low x edge [m]."""
    y0: float
    """Low y edge [m]."""
    x1: float
    """High x edge [m], > x0."""
    y1: float
    """High y edge [m], > y0."""
    nx: int
    """Cells along x."""
    ny: int
    """Cells along y."""
    floor: float
    """Height of a cell nothing reaches [m]."""


class BucketLoad(NamedTuple):
    """The bucket's inner volume, whose grains (its load) :func:`heightmap` leaves out."""

    has_bucket: bool
    """Whether there is a bucket (otherwise no grain is left out for it)."""
    rot: np.ndarray
    """Body-to-world rotation, (3, 3)."""
    trans: np.ndarray
    """Body origin in the world [m], (3,)."""
    box: np.ndarray
    """The inner volume in the body frame, centre and half extents [m], (1, 6)."""
    lo: np.ndarray
    """Low corner of its world bounding box [m], (3,); only grains inside the box are tested."""
    hi: np.ndarray
    """High corner of that box [m], (3,)."""


class MapBuffers(NamedTuple):
    """Scratch of :func:`heightmap`."""

    keep: np.ndarray
    """Per grain, whether it is splatted, (>= m,) bool."""
    partial: np.ndarray
    """One map per chunk of grains, (chunks >= 1, nx, ny) float32."""
    scratch: np.ndarray
    """Work map, (nx, ny) float32."""


@njit()
def sample_in_spheres(centres, radii, n_lr, per_lr, candidates, min_dist, out):
    """Dart-throwing samples inside each LR sphere: ``per_lr`` points per sphere.

    ``candidates`` (n_lr, K, 3) are random points in the unit ball (drawn by the caller's seeded
    generator, so no pattern repeats between spheres). Each is accepted in turn if it lies at
    least ``min_dist`` (a fraction of the sphere radius) from the points already accepted in that
    sphere; if fewer than ``per_lr`` pass, the first rejected candidates fill the rest.

    Args:
        centres: LR positions [m], (>= n_lr, 3). radii: LR radii [m], (>= n_lr,).
        n_lr: number of LR spheres. per_lr: samples per sphere.
        candidates: unit-ball points, (n_lr, K, 3), K >= per_lr.
        min_dist: minimum spacing as a fraction of the sphere radius.
        out: output positions [m], (n_lr * per_lr, 3).
    """
    k_cand = candidates.shape[1]
    for s in range(n_lr):
        base = s * per_lr
        taken = 0
        used = np.zeros(k_cand, dtype=np.bool_)
        for c in range(k_cand):
            if taken == per_lr:
                break
            ok = True
            for t in range(taken):
                d2 = 0.0
                for a in range(3):
                    e = candidates[s, c, a] * radii[s] - (out[base + t, a] - centres[s, a])
                    d2 += e * e
                if d2 < (min_dist * radii[s]) ** 2:
                    ok = False
                    break
            if ok:
                for a in range(3):
                    out[base + taken, a] = centres[s, a] + candidates[s, c, a] * radii[s]
                used[c] = True
                taken += 1
        c = 0
        while taken < per_lr:
            if not used[c]:
                for a in range(3):
                    out[base + taken, a] = centres[s, a] + candidates[s, c, a] * radii[s]
                taken += 1
            c += 1


@njit(inline="always")
def _inside_interval(p, v, lo, hi):
    """Clamp coordinate ``p`` into [lo, hi], dropping the velocity component ``v`` that points out."""
    if p < lo:
        return lo, max(v, 0.0)
    if p > hi:
        return hi, min(v, 0.0)
    return p, v


@njit()
def _gather_candidates(ci, cj, ck, origin, h, dims, reach, start, lr_p, lr_v, lr_inv_r2, buf, idx):
    """Copy the LR particles whose support reaches grid cell (ci, cj, ck) into ``buf``; returns the count.

    A particle j is kept when the cell's box (unbounded on the grid's border sides, where points
    are clamped in) lies within its support FIELD_SUPPORT r_j. ``origin``, ``h`` (the cell edge
    [m]), ``dims``, ``start``: the grid; ``reach``: the stencil half-width in cells. ``lr_p``,
    ``lr_v`` (3, >= n) and ``lr_inv_r2`` are the LR data in grid order. ``buf`` (7, >= n)
    receives x, y, z, vx, vy, vz and 1 / r^2; ``idx`` (>= n,) the sorted index.
    """
    box_lo0, box_hi0 = _slab(origin[0], h, ci, dims[0])
    box_lo1, box_hi1 = _slab(origin[1], h, cj, dims[1])
    box_lo2, box_hi2 = _slab(origin[2], h, ck, dims[2])
    nc = 0
    for a in range(max(ci - reach, 0), min(ci + reach + 1, dims[0])):
        for b in range(max(cj - reach, 0), min(cj + reach + 1, dims[1])):
            base = (a * dims[1] + b) * dims[2]
            for j in range(start[base + max(ck - reach, 0)], start[base + min(ck + reach + 1, dims[2])]):
                dx = max(box_lo0 - lr_p[0, j], 0.0, lr_p[0, j] - box_hi0)
                dy = max(box_lo1 - lr_p[1, j], 0.0, lr_p[1, j] - box_hi1)
                dz = max(box_lo2 - lr_p[2, j], 0.0, lr_p[2, j] - box_hi2)
                if (dx * dx + dy * dy + dz * dz) * lr_inv_r2[j] < FIELD_SUPPORT2:
                    for e in range(3):
                        buf[e, nc] = lr_p[e, j]
                        buf[3 + e, nc] = lr_v[e, j]
                    buf[6, nc] = lr_inv_r2[j]
                    idx[nc] = j
                    nc += 1
    return nc


@pnjit()
def advect(grains, m, field, grid, colliders, motion, activity, rule, order, n_workers, cand):
    """Move the first ``m`` grains by the LR velocity field for one step ``rule.dt`` [s], in place.

    Per grain, for each of the ``rule.parts`` parts of the step (the LR field held fixed, the
    candidates those of the grain's cell at the part's start, the bucket where ``motion`` has it
    at the part's end): the
    field blend (:func:`_field_sums`, :func:`_blend`), x <- x + dt v, the tether
    (:func:`_nearest_sphere`, :func:`_tether`), the colliders (:func:`_off_bucket`,
    :func:`_off_boxes`, :func:`_in_container`); then the rest rule (:func:`_settle`), :func:`_store`. A grain whose last
    update was a fixed point (``still``), in a cell where ``activity.active`` is 0 and outside
    ``activity.near_lo`` .. ``near_hi``, would get the same result again: it is skipped.

    Grains are visited in ``order`` (>= m,) int64 (cell order, or the storage order, which
    :func:`permute_grains` keeps close to it); ``field`` is sorted by ``grid``. On each change of
    cell the LR particles reaching it are copied into the worker's buffer of ``cand`` for a
    vectorized loop. Worker t < n_workers <= ``cand.values.shape[0]`` takes blocks t, t +
    n_workers, ... of ``GRAIN_BLOCK`` grains (interleaved: resting regions do not unbalance the
    threads); the result depends on neither the worker nor the order.
    """
    # the prange body sees plain arrays and scalars only (see the module docstring)
    xh, vh, lost, alpha_out, still = grains
    buf, buf_idx = cand
    lr_p, lr_v, lr_r, lr_inv_r2, r_max, reach = field
    origin, inv_h, dims, start, _ = grid
    lo, hi, obstacles, has_bucket, bucket_boxes = colliders
    b_rot, b_trans, b_vel, b_omega = motion
    active, near_lo, near_hi = activity
    dt, parts, gravity, c2, tether, r_hr, rest_speed = rule
    dt_part = dt / parts
    h = 1.0 / inv_h
    n_blocks = (m + GRAIN_BLOCK - 1) // GRAIN_BLOCK
    for worker in prange(n_workers):
        cb = buf[worker]
        cidx = buf_idx[worker]
        nc = 0
        cur = -1
        for blk in range(worker, n_blocks, n_workers):
            for p in range(blk * GRAIN_BLOCK, min((blk + 1) * GRAIN_BLOCK, m)):
                i = order[p]
                px = xh[i, 0]
                py = xh[i, 1]
                pz = xh[i, 2]
                ci, cj, ck = cell_coords(px, py, pz, origin, inv_h, dims)
                c = (ci * dims[1] + cj) * dims[2] + ck
                if active[c] == 0 and still[i] and not _in_box(px, py, pz, near_lo, near_hi):
                    continue
                vx, vy, vz = vh[i, 0], vh[i, 1], vh[i, 2]
                lost_i = lost[i]
                alpha = 0.0
                for k in range(parts):
                    back = (parts - 1 - k) * dt_part  # the part ends this long before the update
                    if k > 0 or back > 0.0:  # the LR particles around the grain: where it gets to moving as now
                        ci, cj, ck = cell_coords(px + back * vx, py + back * vy, pz + back * vz, origin, inv_h, dims)
                        c = (ci * dims[1] + cj) * dims[2] + ck
                    if c != cur:
                        nc = _gather_candidates(ci, cj, ck, origin, h, dims, reach, start, lr_p, lr_v, lr_inv_r2, cb,
                                                cidx)  # fmt: skip
                        cur = c
                    wsum, wmax, sx, sy, sz, best_u = _field_sums(px, py, pz, back, cb, nc)
                    best_j, best_gap = _nearest_sphere(px, py, pz, back, best_u, cb, cidx, nc, lr_r, r_max, tether)
                    alpha, vx, vy, vz = _blend(vx, vy, vz, wsum, wmax, sx, sy, sz, best_gap, c2, dt_part, gravity)
                    lost_i = 0.0 if wsum > 0.0 else lost_i + dt_part
                    px += dt_part * vx
                    py += dt_part * vy
                    pz += dt_part * vz
                    px, py, pz = _tether(px, py, pz, back, best_j, best_gap, lr_p, lr_v, lr_r, tether)
                    if _in_box(px, py, pz, near_lo, near_hi):  # the bucket's broad phase
                        px, py, pz, vx, vy, vz = _off_bucket(px, py, pz, vx, vy, vz, has_bucket, bucket_boxes, b_rot[k],
                                                             b_trans[k], b_vel[k], b_omega[k], r_hr)  # fmt: skip
                    if near_boxes(px, py, pz, obstacles, r_hr):
                        px, py, pz, vx, vy, vz = _off_boxes(px, py, pz, vx, vy, vz, obstacles, r_hr)
                    px, py, pz, vx, vy, vz = _in_container(px, py, pz, vx, vy, vz, lo, hi, r_hr)
                lost[i] = lost_i
                vx, vy, vz = _settle(vx, vy, vz, rest_speed)
                _store(xh, vh, alpha_out, still, i, alpha, px, py, pz, vx, vy, vz)


@njit(inline="always")
def _in_box(px, py, pz, lo, hi):
    """Whether (px, py, pz) lies in the box ``lo`` .. ``hi`` [m] (3,), faces included."""
    return lo[0] <= px <= hi[0] and lo[1] <= py <= hi[1] and lo[2] <= pz <= hi[2]


@njit(inline="always")
def _field_sums(px, py, pz, back, cand, nc):
    """Weight sums of the LR field at (px, py, pz) over the first ``nc`` candidates of a cell.

    The candidates ``cand`` (9, >= nc) are rows of positions x, y, z [m], velocities x, y, z
    [m/s] and 1 / r^2, taken where they were ``back`` [s] earlier, moving at their velocities
    (0: where they are), and two scratch rows. With u = d^2 / r_j^2 and support h_j =
    FIELD_SUPPORT r_j, w_j = max(0, 1 - d^2 / h_j^2)^3. Returns sum w, max w, sum w v (x, y, z)
    and min u. The weights are computed in a first loop (elementwise, vectorized), the sums in
    candidate order in a second: the same result as one loop, in less time.
    """
    cx, cy, cz, cvx, cvy, cvz, cinv = cand[0], cand[1], cand[2], cand[3], cand[4], cand[5], cand[6]
    us = cand[7]
    ws = cand[8]
    for q in range(nc):  # elementwise: the compiler vectorizes it
        dx = px - cx[q] + back * cvx[q]
        dy = py - cy[q] + back * cvy[q]
        dz = pz - cz[q] + back * cvz[q]
        u = (dx * dx + dy * dy + dz * dz) * cinv[q]
        t = max(1.0 - u * _INV_SUPPORT2, 0.0)
        us[q] = u
        ws[q] = t * t * t
    wsum = 0.0
    wmax = 0.0
    sx = 0.0
    sy = 0.0
    sz = 0.0
    best_u = 1e30
    for q in range(nc):  # the sums in candidate order
        w = ws[q]
        u = us[q]
        wsum += w
        wmax = max(wmax, w)
        sx += w * cvx[q]
        sy += w * cvy[q]
        sz += w * cvz[q]
        best_u = min(best_u, u)
    return wsum, wmax, sx, sy, sz, best_u


@njit(inline="always")
def _nearest_sphere(px, py, pz, back, best_u, cand, cidx, nc, lr_r, r_max, tether):
    """Sorted index of the LR sphere nearest in units of its radius (-1: not looked up), and the gap [m].

    ``best_u`` is the least d^2 / r_j^2 over the candidates (:func:`_field_sums`); the gap is
    negative inside an LR sphere and 1e30 beyond every support. The sphere is looked up, by a
    second pass, only when the gap may exceed ``tether`` [m] (rarely); the pass must compute u
    exactly as :func:`_field_sums` does (the same expression, inlined under the same flags).
    """
    best_j = -1
    best_gap = -1.0 if best_u < 1.0 else 1e30
    if 1.0 <= best_u < FIELD_SUPPORT2 and (math.sqrt(best_u) - 1.0) * r_max > tether:
        cx, cy, cz, cvx, cvy, cvz, cinv = cand[0], cand[1], cand[2], cand[3], cand[4], cand[5], cand[6]
        for q in range(nc):
            dx = px - cx[q] + back * cvx[q]
            dy = py - cy[q] + back * cvy[q]
            dz = pz - cz[q] + back * cvz[q]
            if (dx * dx + dy * dy + dz * dz) * cinv[q] == best_u:
                best_j = cidx[q]
        if best_j >= 0:
            best_gap = (math.sqrt(best_u) - 1.0) * lr_r[best_j]
    return best_j, best_gap


@njit(inline="always")
def _blend(vx, vy, vz, wsum, wmax, sx, sy, sz, best_gap, c2, dt, gravity):
    """Blend factor alpha and new velocity [m/s] of a grain of velocity (vx, vy, vz) [m/s] after ``dt`` [s].

    v <- (1 - alpha) v_bar + alpha (v + dt g), v_bar = sum w v_j / sum w (the sums of
    :func:`_field_sums`). alpha = 0 inside an LR sphere (``best_gap`` < 0); outside all of them
    alpha = 1 - w_max if w_max <= C1 or w_max / sum w >= c2, else 0, so that grains inside the
    sand volume never sink through it at rest; alpha = 1 (ballistic) without an LR neighbour
    (``wsum`` = 0; the caller counts that time as lost).
    """
    if wsum > 0.0:
        # inside an LR sphere the grain is carried by the field; outside all of them it
        # blends in ballistic motion when far (w_max <= c1) or when one LR particle dominates
        if best_gap < 0.0:
            alpha = 0.0
        else:
            alpha = 1.0 - wmax if (wmax <= C1 or wmax / wsum >= c2) else 0.0
        inv = 1.0 / wsum
        vx = (1.0 - alpha) * sx * inv + alpha * (vx + dt * gravity[0])
        vy = (1.0 - alpha) * sy * inv + alpha * (vy + dt * gravity[1])
        vz = (1.0 - alpha) * sz * inv + alpha * (vz + dt * gravity[2])
    else:
        alpha = 1.0
        vx = vx + dt * gravity[0]
        vy = vy + dt * gravity[1]
        vz = vz + dt * gravity[2]
    return alpha, vx, vy, vz


@njit(inline="always")
def _tether(px, py, pz, back, best_j, best_gap, lr_p, lr_v, lr_r, tether):
    """Pull (px, py, pz) back to ``tether`` [m] outside LR sphere ``best_j`` when the gap exceeds it.

    ``lr_p``, ``lr_v`` (3, >= n) and ``lr_r`` are the sorted LR positions, velocities and radii;
    the sphere is where it was ``back`` [s] earlier (as in :func:`_field_sums`). The velocity is
    left unchanged. ``best_j`` is only looked up when this may apply (:func:`_nearest_sphere`).
    """
    if best_j >= 0 and best_gap > tether:
        cx = lr_p[0, best_j] - back * lr_v[0, best_j]
        cy = lr_p[1, best_j] - back * lr_v[1, best_j]
        cz = lr_p[2, best_j] - back * lr_v[2, best_j]
        dx = px - cx
        dy = py - cy
        dz = pz - cz
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        if d > 0.0:
            s = (lr_r[best_j] + tether) / d
            px = cx + dx * s
            py = cy + dy * s
            pz = cz + dz * s
    return px, py, pz


@njit()
def _off_bucket(px, py, pz, vx, vy, vz, has_bucket, bucket_boxes, b_rot, b_trans, b_vel, b_omega, r_hr):
    """Project a grain of radius ``r_hr`` [m] out of the bucket plates; returns position and velocity.

    ``bucket_boxes`` are posed by ``b_rot``, ``b_trans``; the velocity component into a plate
    is removed relative to the plate's velocity (origin velocity ``b_vel``, pitch rate
    ``b_omega``). Repeated three times: a grain in a corner touches two plates.
    """
    for _ in range(3 if has_bucket else 0):
        phi, nx, ny, nz = rigid_sdf(px, py, pz, bucket_boxes, b_rot, b_trans, r_hr)
        if phi >= r_hr:  # clear: another pass would find the same
            break
        px += (r_hr - phi) * nx
        py += (r_hr - phi) * ny
        pz += (r_hr - phi) * nz
        # bucket point velocity: v_b + omega_y x (p - origin), pitch turns about +y by -omega
        rx = px - b_trans[0]
        rz = pz - b_trans[2]
        bvx = b_vel[0] - b_omega * rz
        bvy = b_vel[1]
        bvz = b_vel[2] + b_omega * rx
        rn = (vx - bvx) * nx + (vy - bvy) * ny + (vz - bvz) * nz
        if rn < 0.0:
            vx -= rn * nx
            vy -= rn * ny
            vz -= rn * nz
    return px, py, pz, vx, vy, vz


@njit()
def _off_boxes(px, py, pz, vx, vy, vz, obstacles, r_hr):
    """Project a grain of radius ``r_hr`` [m] out of the static ``obstacles``, dropping the velocity into them."""
    if obstacles.shape[0] > 0:
        phi, nx, ny, nz = boxes_sdf(px, py, pz, obstacles, r_hr)
        if phi < r_hr:
            px += (r_hr - phi) * nx
            py += (r_hr - phi) * ny
            pz += (r_hr - phi) * nz
            rn = vx * nx + vy * ny + vz * nz
            if rn < 0.0:
                vx -= rn * nx
                vy -= rn * ny
                vz -= rn * nz
    return px, py, pz, vx, vy, vz


@njit(inline="always")
def _in_container(px, py, pz, vx, vy, vz, lo, hi, r_hr):
    """Clamp a grain of radius ``r_hr`` [m] into the container [lo, hi] (no ceiling), dropping the velocity out.

    Applied after the other colliders, so the container wins.
    """
    px, vx = _inside_interval(px, vx, lo[0] + r_hr, hi[0] - r_hr)
    py, vy = _inside_interval(py, vy, lo[1] + r_hr, hi[1] - r_hr)
    pz, vz = _inside_interval(pz, vz, lo[2] + r_hr, math.inf)
    return px, py, pz, vx, vy, vz


@njit(inline="always")
def _settle(vx, vy, vz, rest_speed):
    """The velocity [m/s], zero below ``rest_speed``.

    Without the stop a grain resting outside the LR spheres (e.g. on the floor) keeps a
    geometrically decaying creep and is never still.
    """
    if vx * vx + vy * vy + vz * vz < rest_speed * rest_speed:
        vx = 0.0
        vy = 0.0
        vz = 0.0
    return vx, vy, vz


@njit(inline="always")
def _store(xh, vh, alpha_out, still, i, alpha, px, py, pz, vx, vy, vz):
    """Store grain ``i``'s new position [m], velocity [m/s] and blend factor; note whether it is ``still``.

    Still means a fixed point: the same inputs would give this result again.
    """
    still[i] = (alpha < 1.0 and vx == 0.0 and vy == 0.0 and vz == 0.0
                and px == xh[i, 0] and py == xh[i, 1] and pz == xh[i, 2])  # fmt: skip
    xh[i, 0] = px
    xh[i, 1] = py
    xh[i, 2] = pz
    vh[i, 0] = vx
    vh[i, 1] = vy
    vh[i, 2] = vz
    alpha_out[i] = alpha


@pnjit()
def gather_sorted(order, n, x, v, r, field):
    """Copy the first ``n`` LR positions, velocities and radii (rows ``order``) into ``field``; also 1 / r^2.

    ``x``, ``v`` (>= n, 3) and ``r`` (>= n,) are in storage order; ``field`` receives them in
    sorted order, positions and velocities transposed to (3, >= n).
    """
    xs = field.x
    vs = field.v
    rs = field.r
    inv_r2s = field.inv_r2
    for p in prange(n):
        q = order[p]
        for a in range(3):
            xs[a, p] = x[q, a]
            vs[a, p] = v[q, a]
        rs[p] = r[q]
        inv_r2s[p] = 1.0 / (r[q] * r[q])


@njit()
def mark_active_cells(lr, n, moved, grid, force, active):
    """Flag every grid cell where the LR velocity field may have changed since the last update.

    The field near LR particle j changed only if j moved (``flags & moved``) or moves (v != 0).
    With S = FIELD_SUPPORT, its support now is the ball of radius S r_j around x_j, and at the
    last update it was the ball of radius S r_before_j around x_before_j (which also holds the
    balls of particles merged into j or split from it; see ``ParticleState.r_grains``).
    Both lie in the ball of radius R = max(S r_j, S r_before_j + |x_j - x_before_j|)
    around x_j; every cell whose box (unbounded on the grid's border sides, where points are
    clamped in) meets that ball is flagged. When more than 1 / ``MARK_ALL_SHARE`` of the LR
    particles move, every cell is flagged (cheaper). Serial and ordered. Returns True if every
    cell was flagged.

    Args:
        lr: the LR particles now and at the grains' last update.
        n: LR count.
        moved: the flag bit of a particle that moved since the grains' last update.
        grid: the grid (origin, inv_h and dims are used).
        force: flag every cell.
        active: output (>= n_cells,) uint8, 1 where grains need an update.
    """
    v = lr.v
    flags = lr.flags
    dims = grid.dims
    n_cells = dims[0] * dims[1] * dims[2]
    fill = np.uint8(1) if force else np.uint8(0)
    for c in range(n_cells):
        active[c] = fill
    if force:
        return True
    n_moving = 0
    for q in range(n):
        if flags[q] & moved or v[q, 0] != 0.0 or v[q, 1] != 0.0 or v[q, 2] != 0.0:
            n_moving += 1
    if n_moving * MARK_ALL_SHARE > n:  # cheaper to update everything than to mark ball by ball
        for c in range(n_cells):
            active[c] = 1
        return True
    for q in range(n):
        if flags[q] & moved or v[q, 0] != 0.0 or v[q, 1] != 0.0 or v[q, 2] != 0.0:
            _mark_ball(lr, q, grid, active)
    return False


@njit()
def _mark_ball(lr, q, grid, active):
    """Flag the cells that meet the ball holding LR particle q's support now and at the grains' last update."""
    x = lr.x
    origin = grid.origin
    inv_h = grid.inv_h
    dims = grid.dims
    h = 1.0 / inv_h
    dx = x[q, 0] - lr.x_before[q, 0]
    dy = x[q, 1] - lr.x_before[q, 1]
    dz = x[q, 2] - lr.x_before[q, 2]
    reach = max(FIELD_SUPPORT * lr.radius[q], FIELD_SUPPORT * lr.r_before[q] + math.sqrt(dx * dx + dy * dy + dz * dz))
    reach = reach * (1.0 + 1e-9) + 1e-12  # never cut a cell the ball touches by rounding
    a0, a1 = _cell_span(x[q, 0], reach, origin[0], inv_h, dims[0])
    b0, b1 = _cell_span(x[q, 1], reach, origin[1], inv_h, dims[1])
    k0, k1 = _cell_span(x[q, 2], reach, origin[2], inv_h, dims[2])
    r2 = reach * reach
    for a in range(a0, a1 + 1):
        ex = _gap_to_cell(x[q, 0], origin[0], h, a, dims[0])
        for b in range(b0, b1 + 1):
            ey = _gap_to_cell(x[q, 1], origin[1], h, b, dims[1])
            base = (a * dims[1] + b) * dims[2]
            for k in range(k0, k1 + 1):
                ez = _gap_to_cell(x[q, 2], origin[2], h, k, dims[2])
                if ex * ex + ey * ey + ez * ez <= r2:
                    active[base + k] = 1


@njit(inline="always")
def _cell_span(p, reach, origin, inv_h, dim):
    """First and last grid slab (clamped) that the interval [p - reach, p + reach] meets."""
    lo = min(max(int(math.floor((p - reach - origin) * inv_h)), 0), dim - 1)
    hi = min(max(int(math.floor((p + reach - origin) * inv_h)), 0), dim - 1)
    return lo, hi


@njit(inline="always")
def _slab(origin, h, c, dim):
    """Bounds [m] of grid slab ``c`` of ``dim`` along one axis.

    The border slabs are unbounded outward, since points beyond the grid are clamped into them.
    """
    lo = -math.inf if c == 0 else origin + c * h
    hi = math.inf if c == dim - 1 else origin + (c + 1) * h
    return lo, hi


@njit(inline="always")
def _gap_to_cell(p, origin, h, c, dim):
    """Distance [m] from coordinate ``p`` to grid slab ``c`` of ``dim`` (see :func:`_slab`)."""
    lo, hi = _slab(origin, h, c, dim)
    return max(lo - p, 0.0, p - hi)


@njit()
def permute_grains(order, m, grains, tmp3, tmp1):
    """Reorder the first ``m`` grains so that row p takes row ``order[p]`` (every array of ``grains``).

    ``tmp3`` (>= m, 3) and ``tmp1`` (>= m,) float64 are scratch. Serial: a copy, every few updates, that
    compiles in a fraction of a parallel one's time.
    """
    for arr in (grains.x, grains.v):
        gather_rows(arr, order, m, tmp3)
    for arr1 in (grains.lost, grains.alpha):
        gather_values(arr1, order, m, tmp1)
    still = grains.still
    for p in range(m):
        tmp1[p] = still[order[p]]
    for p in range(m):
        still[p] = tmp1[p] != 0.0


@njit()
def reseed_lost(grains, m, max_lost, lr_x, lr_v, lr_r, n_lr, picks, offsets):
    """Move grains lost for longer than ``max_lost`` [s] into LR spheres; returns the count.

    ``lr_x``, ``lr_v`` (>= n_lr, 3) and ``lr_r`` (>= n_lr,) are the LR particles [m, m/s].
    ``picks`` (m,) are uniform random numbers in [0, 1) choosing the host LR particle and
    ``offsets`` (m, 3) random points in the unit ball (both drawn by the caller's generator).
    The re-seeded grain takes the host's velocity. Serial and ordered: deterministic.
    """
    xh = grains.x
    vh = grains.v
    lost = grains.lost
    moved = 0
    if n_lr == 0:
        return 0
    for i in range(m):
        if lost[i] > max_lost:
            j = min(int(picks[i] * n_lr), n_lr - 1)
            for a in range(3):
                xh[i, a] = lr_x[j, a] + offsets[i, a] * lr_r[j]
                vh[i, a] = lr_v[j, a]
            lost[i] = 0.0
            moved += 1
    return moved


@pnjit()
def heightmap(grains, m, r_hr, area, load, bufs, out):
    """Surface height field [m] from the first ``m`` grains (radius ``r_hr`` [m]): a sphere-cap splat.

    Each grain raises the cells it reaches to the top of its sphere, so the map does not depend
    on whether the cell is smaller or larger than the grain spacing. Grains that are airborne
    (``alpha`` = 1: no LR neighbour carries them) and grains inside the bucket's inner volume
    (``load``) are left out, so the map shows the terrain. Cells that no grain reaches hold
    ``area.floor``, except isolated holes, which :func:`fill_holes` closes.

    Two passes, exact: the first raises each grain's own cell to its top (z + r, no square
    root); the second splats only grains that could still raise one of the cells they reach
    (most grains lie below the surface and are skipped, most of them after one look at a
    precomputed neighbourhood minimum). Each pass runs over ``bufs.partial.shape[0]`` contiguous
    chunks of grains in parallel (one per thread), each into its own map, combined by a
    maximum, which does not depend on the order: the result is the same for any chunk count.
    ``out`` is the (nx, ny) float32 output.
    """
    partial = bufs.partial
    keep = bufs.keep
    scratch = bufs.scratch
    chunks = partial.shape[0]
    for t in prange(chunks):
        _own_cell_tops(grains, t * m // chunks, (t + 1) * m // chunks, r_hr, area, load, keep, partial[t])
    _max_of_maps(partial, out)
    reach = int(r_hr * area.nx / (area.x1 - area.x0)) + 1, int(r_hr * area.ny / (area.y1 - area.y0)) + 1
    _window_min(out, reach[0], reach[1], scratch)
    for t in prange(chunks):
        _copy_map(out, partial[t])
        _splat_higher(grains.x, t * m // chunks, (t + 1) * m // chunks, r_hr, area, keep, scratch, partial[t])
    _max_of_maps(partial, out)
    fill_holes(out, area.floor, scratch)


@njit()
def _own_cell_tops(grains, i0, i1, r_hr, area, load, keep, part):
    """First pass of :func:`heightmap` over grains i0:i1: which to keep, and their own cells' tops."""
    xh = grains.x
    alpha = grains.alpha
    x0 = area.x0
    y0 = area.y0
    lo = load.lo
    hi = load.hi
    nx, ny = part.shape
    ix = nx / (area.x1 - x0)
    iy = ny / (area.y1 - y0)
    _fill_map(part, area.floor)
    for i in range(i0, i1):
        px = xh[i, 0]
        py = xh[i, 1]
        pz = xh[i, 2]
        ok = alpha[i] < 1.0
        if (ok and load.has_bucket and lo[0] <= px <= hi[0] and lo[1] <= py <= hi[1]
                and lo[2] <= pz <= hi[2]):  # fmt: skip
            phi, _, _, _ = rigid_sdf(px, py, pz, load.box, load.rot, load.trans, 0.0)
            ok = phi > 0.0
        keep[i] = ok
        if ok:
            fa = (px - x0) * ix
            fb = (py - y0) * iy
            if 0.0 <= fa < nx and 0.0 <= fb < ny:  # truncation is the floor here
                a = int(fa)
                b = int(fb)
                part[a, b] = max(part[a, b], pz + r_hr)


@njit()
def _splat_higher(xh, i0, i1, r_hr, area, keep, low, part):
    """Second pass of :func:`heightmap` over grains i0:i1: splat those that can raise a cell of ``part``.

    ``low`` (nx, ny) is a lower bound of ``part`` over every cell a grain centred in that cell
    can reach: a grain whose top is not above it is skipped without looking further.
    """
    x0 = area.x0
    y0 = area.y0
    nx, ny = part.shape
    hx = (area.x1 - x0) / nx
    hy = (area.y1 - y0) / ny
    ix = 1.0 / hx
    iy = 1.0 / hy
    ra = r_hr * ix
    rb = r_hr * iy
    for i in range(i0, i1):
        if not keep[i]:
            continue
        fa = (xh[i, 0] - x0) * ix
        fb = (xh[i, 1] - y0) * iy
        if fa + ra < 0.0 or fb + rb < 0.0 or fa - ra >= nx or fb - rb >= ny:
            continue  # reaches no cell of the map
        top = xh[i, 2] + r_hr
        if 0.0 <= fa < nx and 0.0 <= fb < ny and top <= low[int(fa), int(fb)]:
            continue
        higher = False
        for a in range(int(max(fa - ra, 0.0)), min(int(fa + ra), nx - 1) + 1):
            for b in range(int(max(fb - rb, 0.0)), min(int(fb + rb), ny - 1) + 1):
                if part[a, b] < top:
                    higher = True
        if higher:
            _splat_sphere(part, xh[i, 0], xh[i, 1], xh[i, 2], r_hr, x0, y0, hx, hy, nx, ny)


@njit()
def _window_min(h, ka, kb, out):
    """``out`` (nx, ny) = the minimum of ``h`` over the (2 ka + 1) x (2 kb + 1) cells around each cell."""
    nx, ny = h.shape
    for a in range(nx):
        for b in range(ny):
            lo = h[a, b]
            for p in range(max(a - ka, 0), min(a + ka + 1, nx)):
                for q in range(max(b - kb, 0), min(b + kb + 1, ny)):
                    lo = min(lo, h[p, q])
            out[a, b] = lo


@njit()
def _copy_map(src, dst):
    """``dst[a, b] = src[a, b]`` over the (nx, ny) cells of ``dst`` (a loop compiles faster than a slice copy)."""
    for a in range(dst.shape[0]):
        for b in range(dst.shape[1]):
            dst[a, b] = src[a, b]


@njit()
def _fill_map(dst, value):
    """Set every cell of ``dst`` (nx, ny) to ``value``."""
    for a in range(dst.shape[0]):
        for b in range(dst.shape[1]):
            dst[a, b] = value


@njit()
def _max_of_maps(partial, out):
    """``out`` (nx, ny) = the cell-wise maximum of the maps ``partial`` (chunks, nx, ny)."""
    _copy_map(partial[0], out)
    for t in range(1, partial.shape[0]):
        for a in range(out.shape[0]):
            for b in range(out.shape[1]):
                out[a, b] = max(out[a, b], partial[t, a, b])


@njit()
def fill_holes(h, floor, scratch):
    """Fill empty cells (``== floor``) of ``h`` (nx, ny) that lie among filled ones, in place.

    An empty cell with at least 4 filled cells among its 8 neighbours takes their mean height;
    this closes the speckle left where few grains happen to fall into a cell, while the edge of
    the material (fewer filled neighbours) stays sharp. ``scratch`` (nx, ny) float32.
    """
    nx, ny = h.shape
    _copy_map(h, scratch)
    for a in range(nx):
        for b in range(ny):
            if scratch[a, b] != floor:
                continue
            total = 0.0
            k = 0
            for da in range(-1, 2):
                for db in range(-1, 2):
                    p = a + da
                    q = b + db
                    if (da != 0 or db != 0) and 0 <= p < nx and 0 <= q < ny and scratch[p, q] != floor:
                        total += scratch[p, q]
                        k += 1
            if k >= 4:
                h[a, b] = total / k


@njit(inline="always")
def _splat_sphere(out, cx, cy, cz, r, x0, y0, hx, hy, nx, ny):
    """Raise ``out`` (nx, ny) to the top of a sphere over each cell it reaches.

    Over a cell the sphere reaches up to z + sqrt(r^2 - d^2), with d the horizontal distance
    from its centre to the nearest point of the cell.
    """
    a0 = max(int(math.floor((cx - r - x0) / hx)), 0)
    a1 = min(int(math.floor((cx + r - x0) / hx)), nx - 1)
    b0 = max(int(math.floor((cy - r - y0) / hy)), 0)
    b1 = min(int(math.floor((cy + r - y0) / hy)), ny - 1)
    for a in range(a0, a1 + 1):
        lo_x = x0 + a * hx
        dx = max(lo_x - cx, 0.0, cx - (lo_x + hx))
        for b in range(b0, b1 + 1):
            lo_y = y0 + b * hy
            dy = max(lo_y - cy, 0.0, cy - (lo_y + hy))
            d2 = r * r - dx * dx - dy * dy
            if d2 >= 0.0:
                top = cz + math.sqrt(d2)
                if top > out[a, b]:
                    out[a, b] = top


@njit()
def sphere_cap_heights(x, r, n, area, out):
    """Highest point of the union of spheres (centres ``x``, radii ``r``, the first ``n``) over each cell [m].

    ``out`` (area.nx, area.ny) float64 holds, per cell, the maximum over spheres of
    z + sqrt(r^2 - d^2), with d the horizontal distance from the sphere centre to the nearest
    point of the cell, or ``area.floor`` where no sphere reaches the cell.
    """
    nx = area.nx
    ny = area.ny
    for a in range(nx):
        for b in range(ny):
            out[a, b] = area.floor
    hx = (area.x1 - area.x0) / nx
    hy = (area.y1 - area.y0) / ny
    for i in range(n):
        _splat_sphere(out, x[i, 0], x[i, 1], x[i, 2], r[i], area.x0, area.y0, hx, hy, nx, ny)


@pnjit()
def place_in_merged(xh, m, still, balls, grid):
    """Carry the grains of merged pairs into the merged spheres, each old sphere by a similarity.

    ``balls`` (2k, 8) lists, for each old sphere of a pass's k merges, its centre and radius
    [m] (columns 0-3) and the merged sphere's (columns 4-7). A grain inside an old sphere
    (the one it is deepest in, in units of the radius, if several) moves to
    ``new_centre + (x - old_centre) * new_radius / old_radius``: the two old spheres' grains
    fill the merged sphere at the density they had, where left in place a third of them would
    lie outside it and sink onto the spheres below. Moved grains are marked not ``still``.

    ``xh`` (>= m, 3) and ``still`` (>= m,) are the grains' positions [m] and still flags;
    ``grid`` is sorted on the old centres, with cells at least as large as the largest old
    radius. Each grain writes only its own row.
    """
    origin = grid.origin
    inv_h = grid.inv_h
    dims = grid.dims
    start = grid.start
    order = grid.order
    h = 1.0 / inv_h
    for g in prange(m):
        px = xh[g, 0]
        py = xh[g, 1]
        pz = xh[g, 2]
        a0, b0, c0 = cell_coords(px - h, py - h, pz - h, origin, inv_h, dims)
        a1, b1, c1 = cell_coords(px + h, py + h, pz + h, origin, inv_h, dims)
        best = -1
        best_u = 1.0  # squared distance in units of the radius: inside below 1
        for a in range(a0, a1 + 1):
            for b in range(b0, b1 + 1):
                base = (a * dims[1] + b) * dims[2]
                for s in range(start[base + c0], start[base + c1 + 1]):
                    t = order[s]
                    u = ((px - balls[t, 0]) ** 2 + (py - balls[t, 1]) ** 2 + (pz - balls[t, 2]) ** 2) / balls[t, 3] ** 2
                    if u < best_u:
                        best_u = u
                        best = t
        if best >= 0:
            k = balls[best, 7] / balls[best, 3]
            xh[g, 0] = balls[best, 4] + (px - balls[best, 0]) * k
            xh[g, 1] = balls[best, 5] + (py - balls[best, 1]) * k
            xh[g, 2] = balls[best, 6] + (pz - balls[best, 2]) * k
            still[g] = False
