"""Signed distances of the colliders: container planes, axis-aligned boxes, and a plate union."""

import math

from sim._jit import njit


@njit()
def box_sdf(qx, qy, qz, cx, cy, cz, bx, by, bz):
    """Signed distance [m] and outward unit normal of a box at point q.

    The box has centre c and half extents b (all in the same frame as q). Inside the box the
    distance is negative and the normal points to the nearest face.

    Returns:
        (phi, nx, ny, nz).
    """
    dx = qx - cx
    dy = qy - cy
    dz = qz - cz
    sx = 1.0 if dx >= 0.0 else -1.0
    sy = 1.0 if dy >= 0.0 else -1.0
    sz = 1.0 if dz >= 0.0 else -1.0
    ex = abs(dx) - bx
    ey = abs(dy) - by
    ez = abs(dz) - bz
    if ex > 0.0 or ey > 0.0 or ez > 0.0:
        ox = max(ex, 0.0)
        oy = max(ey, 0.0)
        oz = max(ez, 0.0)
        d = math.sqrt(ox * ox + oy * oy + oz * oz)
        return d, sx * ox / d, sy * oy / d, sz * oz / d
    if ex >= ey and ex >= ez:
        return ex, sx, 0.0, 0.0
    if ey >= ez:
        return ey, 0.0, sy, 0.0
    return ez, 0.0, 0.0, sz


@njit(inline="always")
def near_boxes(px, py, pz, boxes, reach):
    """Whether point p is within ``reach`` [m] of some box of ``boxes`` (B, 6) along every axis.

    The broad phase of :func:`boxes_sdf`: where it is False, that returns inf.
    """
    for b in range(boxes.shape[0]):
        if (abs(px - boxes[b, 0]) - boxes[b, 3] <= reach and abs(py - boxes[b, 1]) - boxes[b, 4] <= reach
                and abs(pz - boxes[b, 2]) - boxes[b, 5] <= reach):  # fmt: skip
            return True
    return False


@njit()
def boxes_sdf(qx, qy, qz, boxes, reach):
    """Signed distance [m] and normal of the union of boxes ``boxes`` (B, 6) = centre, half extents.

    Only boxes within ``reach`` [m] of q are evaluated (a cheap per-axis test skips the others,
    which are farther than that); returns ``(inf, 0, 0, 1)`` when none is, or there are no
    boxes. Any result below ``reach`` is the exact one (``math.inf``: always exact).
    """
    best = math.inf
    bnx = 0.0
    bny = 0.0
    bnz = 1.0
    for b in range(boxes.shape[0]):
        if (abs(qx - boxes[b, 0]) - boxes[b, 3] > reach or abs(qy - boxes[b, 1]) - boxes[b, 4] > reach
                or abs(qz - boxes[b, 2]) - boxes[b, 5] > reach):  # fmt: skip
            continue
        phi, nx, ny, nz = box_sdf(
            qx, qy, qz, boxes[b, 0], boxes[b, 1], boxes[b, 2], boxes[b, 3], boxes[b, 4], boxes[b, 5]
        )
        if phi < best:
            best = phi
            bnx = nx
            bny = ny
            bnz = nz
    return best, bnx, bny, bnz


@njit()
def rigid_sdf(px, py, pz, boxes, rot, trans, reach):
    """Signed distance [m] and world normal of a box union posed by rotation ``rot`` and ``trans``.

    ``boxes`` are given in the body frame; world point p maps to body point q = rot^T (p - trans).
    Boxes farther than ``reach`` [m] are skipped, as in :func:`boxes_sdf`.
    """
    rx = px - trans[0]
    ry = py - trans[1]
    rz = pz - trans[2]
    qx = rot[0, 0] * rx + rot[1, 0] * ry + rot[2, 0] * rz
    qy = rot[0, 1] * rx + rot[1, 1] * ry + rot[2, 1] * rz
    qz = rot[0, 2] * rx + rot[1, 2] * ry + rot[2, 2] * rz
    phi, nx, ny, nz = boxes_sdf(qx, qy, qz, boxes, reach)
    wx = rot[0, 0] * nx + rot[0, 1] * ny + rot[0, 2] * nz
    wy = rot[1, 0] * nx + rot[1, 1] * ny + rot[1, 2] * nz
    wz = rot[2, 0] * nx + rot[2, 1] * ny + rot[2, 2] * nz
    return phi, wx, wy, wz


@njit()
def _pitch_rotation(pitch, out):
    c = math.cos(pitch)
    s = math.sin(pitch)
    out[0, 0], out[0, 1], out[0, 2] = c, 0.0, -s
    out[1, 0], out[1, 1], out[1, 2] = 0.0, 1.0, 0.0
    out[2, 0], out[2, 1], out[2, 2] = s, 0.0, c


@njit()
def substep_poses(pitch, pitch_rate, position, velocity, dt, rot0, trans0, rot1, trans1, motion_rot, motion_trans):
    """Poses of a pitched rigid body at the start and end of a substep, and the motion between.

    The body frame maps to the world by the pitch rotation (body x to (cos p, 0, sin p)) and the
    translation ``position`` [m]; over ``dt`` [s] the pitch grows by ``pitch_rate`` [rad/s] and
    the position by ``velocity`` [m/s] times dt. Fills rot0, trans0 (start), rot1, trans1 (end)
    and the rigid motion y -> motion_rot y + motion_trans taking start to end.
    """
    _pitch_rotation(pitch, rot0)
    _pitch_rotation(pitch + pitch_rate * dt, rot1)
    for a in range(3):
        trans0[a] = position[a]
        trans1[a] = position[a] + dt * velocity[a]
    for a in range(3):
        for b in range(3):
            motion_rot[a, b] = rot1[a, 0] * rot0[b, 0] + rot1[a, 1] * rot0[b, 1] + rot1[a, 2] * rot0[b, 2]
    for a in range(3):
        motion_trans[a] = trans1[a] - (motion_rot[a, 0] * trans0[0] + motion_rot[a, 1] * trans0[1]
                                       + motion_rot[a, 2] * trans0[2])  # fmt: skip
