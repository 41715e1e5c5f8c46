"""Position-based dynamics substep kernels: predict, Jacobi contact/friction solve, velocity update.

Every solve kernel is in gather form: particle ``i`` reads its neighbours and writes only its
own correction, so the ``prange`` loops are race-free and results do not depend on the number of
threads. Friction is Macklin et al. (2014) position-based Coulomb friction with the slip measured
over the whole substep (from the start-of-substep positions), bounded by mu times the penetration.
"""

import math
from typing import NamedTuple

from numba import prange

from sim._jit import njit, pnjit
from sim.kernels.geometry import boxes_sdf, near_boxes, rigid_sdf


@pnjit()
def predict(x, v, v_held, n, dt, gravity, damping, x_prev, x_pred):
    """Set ``v = (v + v_held + dt g)`` damped, ``x_prev = x`` and ``x_pred = x + dt v``.

    ``v_held`` is the velocity a sleeping particle held back (see :func:`update_velocities`).

    Args:
        x: positions [m], (>= n, 3). v: velocities [m/s], (>= n, 3), updated in place.
        n: number of live particles. dt: substep [s]. gravity: acceleration [m/s^2], (3,).
        damping: linear damping rate [1/s].
        x_prev, x_pred: outputs [m], (>= n, 3).
    """
    keep = 1.0 / (1.0 + damping * dt)
    for i in prange(n):
        for a in range(3):
            v[i, a] = (v[i, a] + v_held[i, a] + gravity[a] * dt) * keep
            x_prev[i, a] = x[i, a]
            x_pred[i, a] = x[i, a] + dt * v[i, a]


@njit(inline="always")
def _friction(sx, sy, sz, nx, ny, nz, normal_sum, friction_sum, mu_s, mu_k):
    """Coulomb friction displacement for a contact, bounded by its accumulated normal correction.

    ``s`` is the slip over the substep (measured from the start-of-substep positions) and n the
    contact normal; ``normal_sum`` is the normal correction the contact has produced so far this
    substep and ``friction_sum`` the friction it has already applied. While the tangential slip
    would stay below mu_s times the normal correction, the contact sticks and the whole slip is
    removed; otherwise it slides and the total friction is capped at mu_k times the normal
    correction (the position-level form of the accumulated-impulse clamp).

    Returns:
        (fx, fy, fz, applied): the correction (before the inverse-mass share) and its length.
    """
    sn = sx * nx + sy * ny + sz * nz
    tx = sx - sn * nx
    ty = sy - sn * ny
    tz = sz - sn * nz
    tl = math.sqrt(tx * tx + ty * ty + tz * tz)
    if tl <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if tl + friction_sum <= mu_s * normal_sum:
        applied = tl
    else:
        applied = min(tl, max(mu_k * normal_sum - friction_sum, 0.0))
    k = applied / tl
    return -k * tx, -k * ty, -k * tz, applied


@njit(inline="always")
def _adhesion(i, j, rest, wi, wj, ref, mu):
    """The strength of the bond of ``i`` and ``j`` this substep, as a relative correction [m]; 0: not bonded.

    Bonded when the pair was within ``rest + mu.bond_gap`` at the start of the substep (``ref``):
    ``mu.bond * rest^2 * (w_i + w_j)``, the bond's tensile strength c * rest^2 times dt^2 (w_i + w_j).
    """
    rx = ref[i, 0] - ref[j, 0]
    ry = ref[i, 1] - ref[j, 1]
    rz = ref[i, 2] - ref[j, 2]
    reach = rest + mu.bond_gap
    if rx * rx + ry * ry + rz * rz > reach * reach:
        return 0.0
    return mu.bond * rest * rest * (wi + wj)


@njit(inline="always")
def _contact(i, a, p, slip, wi, pos, ref, inv_mass, contacts, acc_n, acc_t, acc_p, friction, mu, reset):
    """Slot ``a`` of particle ``i``'s contact list, for ``i`` at ``p`` = (px, py, pz) [m].

    ``slip`` is i's displacement since ``ref`` [m]. The slot's accumulators in ``contacts``
    collect its normal correction, friction and cohesive pull over the substep (restarted with
    ``reset``). With ``friction`` and cohesion (``mu.bond`` > 0) a bonded pair (:func:`_adhesion`)
    apart is pulled back to contact, by at most the bond's strength over the substep in all, and
    the bond's strength adds to the normal correction that bounds the pair's friction (adhesion
    presses the contact). Returns (active, cx, cy, cz): the correction before averaging.
    """
    j = contacts.row[i, a]
    rest = contacts.rest[i, a]
    if reset:
        acc_n[i, a] = 0.0
        acc_t[i, a] = 0.0
        if mu.bond > 0.0:
            acc_p[i, a] = 0.0
    dx = p[0] - pos[j, 0]
    dy = p[1] - pos[j, 1]
    dz = p[2] - pos[j, 2]
    d2 = dx * dx + dy * dy + dz * dz
    adhesion = 0.0
    if friction and mu.bond > 0.0:
        adhesion = _adhesion(i, j, rest, wi, inv_mass[j], ref, mu)
    weight = contacts.weight
    share = weight[i] / (weight[i] + weight[j])
    if d2 >= rest * rest:
        if adhesion <= 0.0 or d2 <= 0.0:
            return False, 0.0, 0.0, 0.0
        dist = math.sqrt(d2)
        pull = min(dist - rest, max(adhesion - acc_p[i, a], 0.0))
        acc_p[i, a] += max(pull, 0.0)
        nx = dx / dist
        ny = dy / dist
        nz = dz / dist
        cx = -share * pull * nx
        cy = -share * pull * ny
        cz = -share * pull * nz
    else:
        if d2 > 0.0:
            dist = math.sqrt(d2)
            nx = dx / dist
            ny = dy / dist
            nz = dz / dist
        else:  # coincident centres: separate along z, the lower index going down
            dist = 0.0
            nx = 0.0
            ny = 0.0
            nz = 1.0 if i > j else -1.0
        depth = rest - dist
        cx = share * depth * nx
        cy = share * depth * ny
        cz = share * depth * nz
        if friction:
            acc_n[i, a] += depth
    if friction:
        fx, fy, fz, applied = _friction(
            slip[0] - (pos[j, 0] - ref[j, 0]),
            slip[1] - (pos[j, 1] - ref[j, 1]),
            slip[2] - (pos[j, 2] - ref[j, 2]),
            nx, ny, nz, acc_n[i, a] + adhesion, acc_t[i, a], mu.mu_s, mu.mu_k,
        )  # fmt: skip
        acc_t[i, a] += applied
        cx += share * fx
        cy += share * fy
        cz += share * fz
    return True, cx, cy, cz


@njit(inline="always")
def _particle_correction(i, pos, ref, inv_mass, contacts, friction, mu, first):
    """Averaged, relaxed correction of particle ``i`` from its particle contacts (Jacobi).

    Constraints are evaluated at ``pos``; friction slips are measured from ``ref``. The contact
    list (``sim.kernels.held.attach_held``) keeps the centres of ``i`` and ``contacts.row[i, a]``
    at least ``contacts.rest[i, a]`` apart. A contact counts once in the average, normal and
    friction together, and keeps counting for the rest of the substep once it has acted (its
    accumulated normal correction is positive): otherwise a particle wedged between two contacts
    that take turns being active gets each one's whole relaxed correction in turn and, with
    ``mu.omega`` > 1, swings between them.
    """
    px = pos[i, 0]
    py = pos[i, 1]
    pz = pos[i, 2]
    wi = inv_mass[i]
    slip = (px - ref[i, 0], py - ref[i, 1], pz - ref[i, 2])
    cx = 0.0
    cy = 0.0
    cz = 0.0
    nc = 0
    reset = friction and first  # the accumulators start afresh every substep
    acc_n = contacts.normal
    acc_t = contacts.tangent
    acc_p = contacts.pulled
    for a in range(contacts.count[i]):
        active, dx, dy, dz = _contact(i, a, (px, py, pz), slip, wi, pos, ref, inv_mass, contacts, acc_n, acc_t,
                                      acc_p, friction, mu, reset)  # fmt: skip
        if active:
            cx += dx
            cy += dy
            cz += dz
            nc += 1
        elif friction and (acc_n[i, a] > 0.0 or (mu.bond > 0.0 and acc_p[i, a] > 0.0)):  # acted earlier: averaged
            nc += 1
    if nc == 0:
        return 0.0, 0.0, 0.0
    s = mu.omega / nc
    return s * cx, s * cy, s * cz


@njit()
def bucket_sphere(boxes, rot, trans):
    """A ball (cx, cy, cz, radius) [m] in the world holding the box union ``boxes`` posed by ``rot``, ``trans``.

    Centred on the middle of the union's body-frame bounding box; a point farther than r from
    the ball cannot touch the union within r (the collision test's broad phase).
    """
    if boxes.shape[0] == 0:
        return 0.0, 0.0, 0.0, 0.0
    lo = [math.inf, math.inf, math.inf]
    hi = [-math.inf, -math.inf, -math.inf]
    for b in range(boxes.shape[0]):
        for a in range(3):
            lo[a] = min(lo[a], boxes[b, a] - boxes[b, 3 + a])
            hi[a] = max(hi[a], boxes[b, a] + boxes[b, 3 + a])
    c0 = 0.5 * (lo[0] + hi[0])
    c1 = 0.5 * (lo[1] + hi[1])
    c2 = 0.5 * (lo[2] + hi[2])
    radius = 0.0
    for b in range(boxes.shape[0]):
        centre = math.sqrt((boxes[b, 0] - c0) ** 2 + (boxes[b, 1] - c1) ** 2 + (boxes[b, 2] - c2) ** 2)
        half = math.sqrt(boxes[b, 3] ** 2 + boxes[b, 4] ** 2 + boxes[b, 5] ** 2)
        radius = max(radius, centre + half)
    wx = rot[0, 0] * c0 + rot[0, 1] * c1 + rot[0, 2] * c2 + trans[0]
    wy = rot[1, 0] * c0 + rot[1, 1] * c1 + rot[1, 2] * c2 + trans[1]
    wz = rot[2, 0] * c0 + rot[2, 1] * c1 + rot[2, 2] * c2 + trans[2]
    return wx, wy, wz, radius


@njit(inline="always")
def _clear_of_ball(px, py, pz, ball, gap):
    """Whether (px, py, pz) is at least ``gap`` [m] outside ``ball`` (cx, cy, cz, radius) [m]."""
    dx = px - ball[0]
    dy = py - ball[1]
    dz = pz - ball[2]
    return dx * dx + dy * dy + dz * dz >= (ball[3] + gap) ** 2


@njit(inline="always")
def _collider_phi(slot, i, px, py, pz, ri, walls, col, pose, ball):
    """Distance and outward normal (phi, nx, ny, nz) of collider ``slot`` at the point; phi = inf: not near.

    Slots: 0-4 walls x-, x+, y-, y+ and floor; 5 obstacles; 6 bucket (``ball`` its broad phase).
    """
    if slot == 6:
        if not col.has_bucket:
            return math.inf, 0.0, 0.0, 0.0
        if _clear_of_ball(px, py, pz, ball, ri):
            return math.inf, 0.0, 0.0, 0.0
        return rigid_sdf(px, py, pz, col.bucket_boxes, pose.rot, pose.trans, ri)
    if slot == 5:
        reach = max(ri, walls.held[i, 5])
        if not near_boxes(px, py, pz, col.obstacles, reach):  # boxes_sdf's broad phase, before calling it
            return math.inf, 0.0, 0.0, 0.0
        return boxes_sdf(px, py, pz, col.obstacles, reach)
    axis = slot // 2
    q = px if axis == 0 else (py if axis == 1 else pz)
    if slot % 2 == 0:
        phi = q - col.lo[axis]
        sign = 1.0
    else:
        phi = col.hi[axis] - q
        sign = -1.0
    return phi, (sign if axis == 0 else 0.0), (sign if axis == 1 else 0.0), (sign if axis == 2 else 0.0)


@njit(inline="always")
def _clear_of_colliders(i, px, py, pz, ri, walls, col, ball):
    """Whether particle ``i`` at (px, py, pz) is clear of every collider: no slot of :func:`_collide_point` acts.

    Clear of the container planes and of each obstacle's box by its reach (its radius, or a
    larger held distance ``walls.held[i]``), and of the bucket's ``ball`` (:func:`bucket_sphere`)
    by its radius. A cheap broad phase: a clear particle skips the collider tests, which would
    leave it where it is.
    """
    reach = ri
    for slot in range(6):
        reach = max(reach, walls.held[i, slot])
    lo = col.lo
    hi = col.hi
    if (pz - lo[2] < reach or px - lo[0] < reach or hi[0] - px < reach or py - lo[1] < reach
            or hi[1] - py < reach):  # fmt: skip
        return False
    if col.has_bucket and not _clear_of_ball(px, py, pz, ball, ri):
        return False
    return not near_boxes(px, py, pz, col.obstacles, reach)


@njit(inline="always")
def _collide_point(i, p, ri, ref, friction, first, walls, col, pose, ball, motion, mu):
    """Resolve particle ``i`` at ``p`` = (px, py, pz) against the bucket, the obstacles, floor and walls.

    Colliders are immovable, so each contact is applied in full (not averaged with the particle
    contacts), in sequence; the container comes last and so always wins. With ``friction`` the
    slip is measured from ``ref[i]`` (relative to the bucket's ``motion`` over the substep for the
    bucket) and ``walls`` accumulates per collider slot (0-4 walls x-, x+, y-, y+ and floor;
    5 obstacles; 6 bucket). ``walls.held[i, slot]`` (slots 0-5) is a held contact distance
    (``sim.kernels.held``): where it exceeds the radius the particle keeps that far from the
    collider. Returns the new position.
    """
    px, py, pz = p
    wall_n = walls.normal
    wall_t = walls.tangent
    push = walls.bucket
    if friction and first:
        for a in range(7):
            wall_n[i, a] = 0.0
            wall_t[i, a] = 0.0
        for a in range(3):
            push[i, a] = 0.0
    if _clear_of_colliders(i, px, py, pz, ri, walls, col, ball):
        return px, py, pz
    for slot in range(6, -1, -1):
        phi, nx, ny, nz = _collider_phi(slot, i, px, py, pz, ri, walls, col, pose, ball)
        rest = ri if slot == 6 else max(ri, walls.held[i, slot])
        if phi >= rest:
            continue
        depth = rest - phi
        ux = depth * nx
        uy = depth * ny
        uz = depth * nz
        if friction:
            sx = px - ref[i, 0]
            sy = py - ref[i, 1]
            sz = pz - ref[i, 2]
            if slot == 6:  # slip relative to the bucket's own motion at the start position
                m_rot = motion.rot
                m_trans = motion.trans
                rx = ref[i, 0]
                ry = ref[i, 1]
                rz = ref[i, 2]
                sx -= m_rot[0, 0] * rx + m_rot[0, 1] * ry + m_rot[0, 2] * rz + m_trans[0] - rx
                sy -= m_rot[1, 0] * rx + m_rot[1, 1] * ry + m_rot[1, 2] * rz + m_trans[1] - ry
                sz -= m_rot[2, 0] * rx + m_rot[2, 1] * ry + m_rot[2, 2] * rz + m_trans[2] - rz
                mu_s = mu.bucket_mu_s
                mu_k = mu.bucket_mu_k
            else:
                mu_s = mu.wall_mu_s
                mu_k = mu.wall_mu_k
            wall_n[i, slot] += depth
            fx, fy, fz, applied = _friction(sx, sy, sz, nx, ny, nz, wall_n[i, slot], wall_t[i, slot], mu_s, mu_k)
            wall_t[i, slot] += applied
            ux += fx
            uy += fy
            uz += fz
            if slot == 6:
                push[i, 0] += ux
                push[i, 1] += uy
                push[i, 2] += uz
        px += ux
        py += uy
        pz += uz
    return px, py, pz


@pnjit()
def jacobi_pass(src, ref, dst, m, radius, inv_mass, contacts, walls, col, pose, motion, mu, first, stabilize,
                shifted):  # fmt: skip
    """One Jacobi iteration: particle contacts (averaged), then colliders (in full), ``src -> dst``.

    Gather form: particle ``i`` reads ``src`` of its neighbours and writes only ``dst[i]`` (and
    its own accumulator rows), so the loop is race-free and thread-count independent. Only the
    ``m`` awake rows (the first of ``contacts.awake``, :func:`mark_frozen`) are solved; a frozen
    particle keeps its position and accumulators, and the caller keeps its ``dst`` row equal to
    its ``src`` row.

    Args:
        src: positions the constraints are evaluated at [m], (>= n, 3).
        ref: start-of-substep positions, friction slips are measured from them [m], (>= n, 3).
        dst: output positions [m], (>= n, 3); must not alias ``src``.
        m: number of awake particles. radius [m], inv_mass [1/kg]: (>= n,).
        contacts: a :class:`~sim.kernels.groups.Contacts` (lists and per-slot accumulators).
        walls: a :class:`~sim.kernels.groups.WallContacts`. col: the
            :class:`~sim.kernels.groups.Colliders`.
        pose: bucket pose of the constraint. motion: rigid motion of the bucket over the substep
            (both :class:`~sim.kernels.groups.BucketPose`).
        mu: :class:`~sim.kernels.groups.Friction` (coefficients and relaxation ``omega``).
        first: first pass of the substep (resets the accumulators).
        stabilize: a pre-stabilization pass: no friction, and each particle's displacement is also
            added to ``shifted`` [m], (>= n, 3).
    """
    friction = not stabilize
    ball = bucket_sphere(col.bucket_boxes, pose.rot, pose.trans)
    awake = contacts.awake
    for k in prange(m):
        i = awake[k]
        cx, cy, cz = _particle_correction(i, src, ref, inv_mass, contacts, friction, mu, first)
        px, py, pz = _collide_point(i, (src[i, 0] + cx, src[i, 1] + cy, src[i, 2] + cz), radius[i], ref, friction,
                                    first, walls, col, pose, ball, motion, mu)  # fmt: skip
        if stabilize:
            shifted[i, 0] += px - src[i, 0]
            shifted[i, 1] += py - src[i, 1]
            shifted[i, 2] += pz - src[i, 2]
        dst[i, 0] = px
        dst[i, 1] = py
        dst[i, 2] = pz


@njit()
def copy_rows(src, dst, rows, lo, hi):
    """``dst[rows[k]] = src[rows[k]]`` for ``lo <= k < hi``: (>= n, 3) arrays, ``rows`` (>= hi,) int64."""
    for k in range(lo, hi):
        i = rows[k]
        for a in range(3):
            dst[i, a] = src[i, a]


@njit()
def solve_iterations(iterations, pos, ref, scratch, n, m, radius, inv_mass, contacts, walls, col, pose, motion,
                     mu):  # fmt: skip
    """``iterations`` friction :func:`jacobi_pass` calls of one substep, ``pos`` -> ``pos`` in place.

    The passes alternate between ``pos`` and ``scratch`` (>= n, 3; overwritten), the first one
    resetting the accumulators; one call instead of one per iteration saves the dispatch of the
    arguments. ``n`` live particles, of which the first ``m`` of ``contacts.awake`` are awake;
    other arguments as for :func:`jacobi_pass`.
    """
    copy_rows(pos, scratch, contacts.awake, m, n)  # the frozen rows, the same in both buffers
    src = pos
    dst = scratch
    for it in range(iterations):
        jacobi_pass(src, ref, dst, m, radius, inv_mass, contacts, walls, col, pose, motion, mu, it == 0, False,
                    scratch)  # fmt: skip
        src, dst = dst, src
    if iterations % 2:  # the result is in scratch
        copy_rows(scratch, pos, contacts.awake, 0, m)


@njit()
def _push_out(i, p, ri, walls, col, pose, ball):
    """The collider slots of :func:`_collide_point` without friction, repeated while they move the particle.

    A particle in a corner touches two colliders.
    """
    px, py, pz = p
    for _ in range(3):
        if _clear_of_colliders(i, px, py, pz, ri, walls, col, ball):
            break
        moved = False
        for slot in range(6, -1, -1):
            phi, nx, ny, nz = _collider_phi(slot, i, px, py, pz, ri, walls, col, pose, ball)
            rest = ri if slot == 6 else max(ri, walls.held[i, slot])
            if phi < rest:
                depth = rest - phi
                qx = px + depth * nx
                qy = py + depth * ny
                qz = pz + depth * nz
                moved = moved or qx != px or qy != py or qz != pz
                px, py, pz = qx, qy, qz
        if not moved:
            break
    return px, py, pz


#: A particle closer to the bucket than its radius times (1 - BUCKET_YIELD) after the push-out
#: has been pressed into a plate by a held collider distance (:func:`_project_point`).
BUCKET_YIELD = 1e-9


@njit()
def _project_point(i, p, ri, walls, col, pose, ball):
    """Hard push-out (no friction) of particle ``i`` at ``p`` from the bucket, obstacles and container.

    ``ball`` is :func:`bucket_sphere` of the bucket at ``pose``. The container comes last, so
    a held distance to the floor, a wall or an obstacle (``walls.held[i]``, larger than the
    radius) can press the particle back into a bucket plate; then the bucket wins: the particle
    is pushed out of the plate and those held distances shrink to where it now is (as a held
    contact that is pushed closer holds at the new distance), or end when that is within the
    radius. Compiled once and called, not inlined: :func:`update_velocities` calls it twice,
    and each inlined copy costs compile time.
    """
    px, py, pz = _push_out(i, p, ri, walls, col, pose, ball)
    holds = False
    for slot in range(6):
        holds = holds or walls.held[i, slot] > ri
    if not holds:  # only a held distance can press it back; a particle squeezed by radii stays as pushed
        return px, py, pz
    phi, nx, ny, nz = _collider_phi(6, i, px, py, pz, ri, walls, col, pose, ball)
    if phi >= ri * (1.0 - BUCKET_YIELD):
        return px, py, pz
    depth = ri - phi
    px += depth * nx
    py += depth * ny
    pz += depth * nz
    for slot in range(6):
        if walls.held[i, slot] > ri:
            d, _, _, _ = _collider_phi(slot, i, px, py, pz, ri, walls, col, pose, ball)
            if d < walls.held[i, slot]:
                walls.held[i, slot] = d if d > ri else 0.0
    return _push_out(i, (px, py, pz), ri, walls, col, pose, ball)


@njit(inline="always")
def _kept_out(i, px, py, pz, ri, walls, col, pose, ball):
    """:func:`_project_point` of particle ``i`` at (px, py, pz); a particle clear of every collider skips its tests."""
    if _clear_of_colliders(i, px, py, pz, ri, walls, col, ball):
        return px, py, pz
    return _project_point(i, (px, py, pz), ri, walls, col, pose, ball)


@pnjit()
def project_colliders(pos, n, radius, walls, col, pose):
    """Hard push-out (no friction) of every particle from the :class:`~sim.kernels.groups.Colliders`.

    ``pos`` (>= n, 3) [m] is updated in place; ``pose`` is the bucket's; ``walls.held`` yields to the bucket
    (see :func:`_project_point`).
    """
    ball = bucket_sphere(col.bucket_boxes, pose.rot, pose.trans)
    for i in prange(n):
        px, py, pz = _project_point(i, (pos[i, 0], pos[i, 1], pos[i, 2]), radius[i], walls, col, pose, ball)
        pos[i, 0] = px
        pos[i, 1] = py
        pos[i, 2] = pz


class VelocityRule(NamedTuple):
    """The end of a substep (:func:`update_velocities`): speed limits and the flag bits it sets or reads."""

    max_speed: float
    """Speeds are clamped to this [m/s]."""
    sleep_speed: float
    """Slower particles that the bucket does not touch sleep [m/s]."""
    moved: int
    """Flag bits set on a particle whose position changes."""
    settle: int
    """Flag bit of particles that must not gain speed this substep (0: none)."""
    resting: int
    """Flag bit set on a sleeping particle whose held velocity changed by at most ``rest_tolerance``."""
    asleep: int
    """Flag bit set on a particle that sleeps this substep."""
    rest_tolerance: float
    """Largest change of the held velocity, per component, of a resting particle [m/s] (0: none rests)."""


@njit(inline="always")
def _rest_bits(flags, rule, sleeping, change):
    """A particle's flags after its substep, with ``rule.asleep`` and ``rule.resting`` updated.

    ``rule.asleep`` while ``sleeping``; ``rule.resting`` while also every component of ``change``
    (new minus old held velocity [m/s]) is at most a positive ``rule.rest_tolerance``.
    """
    bits = rule.asleep | rule.resting
    if not sleeping:
        return flags & ~bits
    tol = rule.rest_tolerance
    if tol > 0.0 and abs(change[0]) <= tol and abs(change[1]) <= tol and abs(change[2]) <= tol:
        return flags | bits
    return (flags & ~rule.resting) | rule.asleep


@pnjit()
def update_velocities(x, x_prev, x_pred, v, v_held, flags, m, dt, rule, v_start, radius, walls, col, pose, rows):
    """Project out of the colliders, then ``v = (x_pred - x_prev) / dt`` (clamped) and ``x = x_pred``.

    The projection (:func:`project_colliders`, fused here) keeps every particle out of the colliders.

    Sleeping: a particle slower than ``rule.sleep_speed`` that the bucket did not touch this
    substep (``walls.normal[i, 6]`` is 0) stays at its start position (pushed out of the
    colliders if it was in one) with ``v = 0``; its computed velocity is held back in ``v_held``
    (added again by the next :func:`predict`). One the contacts hold keeps a small, bounded held
    velocity; one that really accelerates builds up speed and wakes up past the threshold.

    Args:
        x: positions [m], (>= n, 3): start of the substep on entry, ``x_pred`` on return.
        x_prev, x_pred: start and end positions of the substep [m], (>= n, 3).
        v, v_held: outputs [m/s], (>= n, 3).
        flags: particle flags (>= n,); a particle whose position changes gets ``rule.moved``.
        m: awake particles (see ``rows``). dt: substep [s]. rule: a :class:`VelocityRule`.
        v_start: velocities at the start of the substep [m/s], (>= n, 3): a particle flagged
            ``rule.settle`` (set by an adaptivity pass around the particles it changed, for one
            frame) that would end the substep faster than that moves to ``x_pred`` but keeps
            ``v_start``: the substeps resolve what the change left unbalanced without turning it
            into kinetic energy (the paper's energy-neutral step).
        radius, walls, col, pose: the colliders at the end of the substep (see
            :func:`project_colliders`).
        rows: the rows to update, the first ``m`` of them (``contacts.awake`` and the count
            :func:`mark_frozen` returns); a frozen particle keeps x, v_held, flags (and the v = 0
            that :func:`mark_frozen` gave it).

    Flags: a sleeping particle gets ``rule.asleep``, and ``rule.resting`` too when its held
    velocity changes by at most ``rule.rest_tolerance`` (see :func:`_rest_bits`).
    """
    inv_dt = 1.0 / dt
    ball = bucket_sphere(col.bucket_boxes, pose.rot, pose.trans)
    for k in prange(m):
        i = rows[k]
        px, py, pz = _kept_out(i, x_pred[i, 0], x_pred[i, 1], x_pred[i, 2], radius[i], walls, col, pose, ball)
        x_pred[i, 0] = px
        x_pred[i, 1] = py
        x_pred[i, 2] = pz
        vx = (x_pred[i, 0] - x_prev[i, 0]) * inv_dt
        vy = (x_pred[i, 1] - x_prev[i, 1]) * inv_dt
        vz = (x_pred[i, 2] - x_prev[i, 2]) * inv_dt
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        settling = (flags[i] & rule.settle) != 0 and (
            speed * speed > v_start[i, 0] ** 2 + v_start[i, 1] ** 2 + v_start[i, 2] ** 2
        )
        sleeping = not settling and speed < rule.sleep_speed and walls.normal[i, 6] <= 0.0
        flags[i] = _rest_bits(flags[i], rule, sleeping, (vx - v_held[i, 0], vy - v_held[i, 1], vz - v_held[i, 2]))
        if settling:
            for a in range(3):
                v[i, a] = v_start[i, a]
        elif sleeping:
            v_held[i, 0] = vx
            v_held[i, 1] = vy
            v_held[i, 2] = vz
            # back to the start position, itself kept out of the colliders
            px, py, pz = _kept_out(i, x_prev[i, 0], x_prev[i, 1], x_prev[i, 2], radius[i], walls, col, pose, ball)
            x_pred[i, 0] = px
            x_pred[i, 1] = py
            x_pred[i, 2] = pz
            for a in range(3):
                v[i, a] = 0.0
        else:
            if speed > rule.max_speed:
                s = rule.max_speed / speed
                vx *= s
                vy *= s
                vz *= s
            v[i, 0] = vx
            v[i, 1] = vy
            v[i, 2] = vz
            for a in range(3):
                v_held[i, a] = 0.0
        if x[i, 0] != x_pred[i, 0] or x[i, 1] != x_pred[i, 1] or x[i, 2] != x_pred[i, 2]:
            flags[i] |= rule.moved
        for a in range(3):
            x[i, a] = x_pred[i, a]


@njit()
def add_bucket_wrench(x, x_solve, mass, push, frozen, n, dt, pose, load, out):
    """Add the force [N] and torque [N m] of the particles on the bucket over one substep to ``out`` (6,).

    A particle whose end position ``x`` [m] is in ``load`` (a body-frame box, centre and half
    extents [m], (6,): the bucket's inner volume and the space above it) is part of the load: the bucket carries it with
    ``mass * (x - x_solve) / dt^2``, ``x_solve`` being where gravity and its velocity (not a
    sleeping particle's held velocity, the solver's unconverged rest) took it before the
    constraints: the momentum balance of the load, which the solver's averaged contacts do not
    keep pair by pair. Another particle the bucket pushed (``push``, its summed
    corrections, :class:`~sim.kernels.groups.WallContacts`; not a ``frozen`` one, which sat the
    substep out and kept an older sum) feels ``mass * push / dt^2``. The
    bucket feels the opposite, at the particle's centre; the torque is about the bucket origin
    ``pose.trans``. A serial sum: the same order, the same result.
    """
    rot = pose.rot
    o = pose.trans
    k = 1.0 / (dt * dt)
    for i in range(n):
        dx = x[i, 0] - o[0]
        dy = x[i, 1] - o[1]
        dz = x[i, 2] - o[2]
        inside = True
        for a in range(3):
            q = rot[0, a] * dx + rot[1, a] * dy + rot[2, a] * dz - load[a]
            inside = inside and abs(q) <= load[3 + a]
        if inside:
            ux = x[i, 0] - x_solve[i, 0]
            uy = x[i, 1] - x_solve[i, 1]
            uz = x[i, 2] - x_solve[i, 2]
        elif not frozen[i] and (push[i, 0] != 0.0 or push[i, 1] != 0.0 or push[i, 2] != 0.0):
            ux = push[i, 0]
            uy = push[i, 1]
            uz = push[i, 2]
        else:
            continue
        s = -mass[i] * k
        fx = s * ux
        fy = s * uy
        fz = s * uz
        out[0] += fx
        out[1] += fy
        out[2] += fz
        out[3] += dy * fz - dz * fy
        out[4] += dz * fx - dx * fz
        out[5] += dx * fy - dy * fx


@pnjit()
def mark_frozen(x, x_pred, v, flags, n, radius, contacts, col, pose, reach, bits, frozen):
    """Freeze, for one substep, each resting particle whose contact partners all slept.

    ``bits`` = (resting, asleep, unsettled) flag bits: a particle is frozen when it carries
    ``resting`` and not ``unsettled``, every partner in its contact list (``contacts.row``)
    carries ``asleep``, and it is farther than ``reach`` [m] (plus its radius) from the ball
    holding the bucket at ``pose`` (``col``). Its substep would end where it starts (it sleeps
    among particles that do not move), so the solve leaves it out: ``frozen[i]`` = 1 and its
    predicted position is its position ``x`` [m]; a partner that is not frozen still sees it
    there, and its velocity ``v`` [m/s] is 0 (predicted, it would hold gravity's pull). Gather
    form: row ``i`` reads the partners' flags and writes only its own entries.

    Then lists the rows in ``contacts.awake``: the awake ones ascending, then the frozen ones
    (descending).
    Returns how many are awake.
    """
    resting, asleep, unsettled = bits
    ball = bucket_sphere(col.bucket_boxes, pose.rot, pose.trans)
    row = contacts.row
    count = contacts.count
    for i in prange(n):
        still = (flags[i] & resting) != 0 and (flags[i] & unsettled) == 0
        if still and col.has_bucket:
            dx = x[i, 0] - ball[0]
            dy = x[i, 1] - ball[1]
            dz = x[i, 2] - ball[2]
            still = dx * dx + dy * dy + dz * dz > (ball[3] + radius[i] + reach) ** 2
        if still:
            for a in range(count[i]):
                if (flags[row[i, a]] & asleep) == 0:
                    still = False
                    break
        frozen[i] = 1 if still else 0
        if still:
            for k in range(3):
                x_pred[i, k] = x[i, k]
                v[i, k] = 0.0
    awake = contacts.awake
    m = 0
    k = n
    for i in range(n):
        if frozen[i]:
            k -= 1
            awake[k] = i
        else:
            awake[m] = i
            m += 1
    return m


@pnjit()
def contact_weights(x, inv_mass, n, floor, k_per_m, weight):
    """Write each particle's contact weight: ``inv_mass * exp(k_per_m * (z - floor))`` [1/kg].

    ``x`` (>= n, 3) [m] are the positions at the substep's start, ``floor`` the height [m] the
    exponent counts from, ``k_per_m`` the shock propagation k over a base diameter [1/m].
    """
    for i in prange(n):
        weight[i] = inv_mass[i] * math.exp(k_per_m * (x[i, 2] - floor))


@njit()
def all_finite(x, n):
    """True if the first ``n`` rows of ``x`` (>= n, 3) are all finite."""
    for i in range(n):
        for a in range(3):
            if not math.isfinite(x[i, a]):
                return False
    return True


@njit()
def max_displacement(x, x_ref, n):
    """Largest distance [m] between rows of ``x`` and ``x_ref`` over the first ``n`` rows."""
    worst = 0.0
    for i in range(n):
        dx = x[i, 0] - x_ref[i, 0]
        dy = x[i, 1] - x_ref[i, 1]
        dz = x[i, 2] - x_ref[i, 2]
        worst = max(worst, dx * dx + dy * dy + dz * dz)
    return math.sqrt(worst)


@njit()
def bounding_box(x, n, lo, hi):
    """Write the componentwise min and max of the first ``n`` rows of ``x`` into ``lo`` and ``hi``."""
    for a in range(3):
        lo[a] = math.inf
        hi[a] = -math.inf
    for i in range(n):
        for a in range(3):
            lo[a] = min(lo[a], x[i, a])
            hi[a] = max(hi[a], x[i, a])
