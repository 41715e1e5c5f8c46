"""The PBD substep: its buffers and the sequence predict, neighbour lists, solve, velocity update."""

from __future__ import annotations

import math
import time

import numpy as np

from sim.bucket import Bucket
from sim.kernels.groups import BucketPose, Colliders, Contacts, Friction, Held, WallContacts
from sim.kernels.held import attach_held, permute_held
from sim.kernels.neighbors import permute_particles
from sim.kernels.pbd import (
    VelocityRule,
    add_bucket_wrench,
    bounding_box,
    contact_weights,
    copy_rows,
    jacobi_pass,
    mark_frozen,
    max_displacement,
    predict,
    project_colliders,
    solve_iterations,
    update_velocities,
)
from sim.kernels.sweep import gauss_seidel_iterations
from sim.neighbors import NeighborGrid
from sim.params import SimParams
from sim.state import FLAG_ASLEEP, FLAG_GRAINS_STALE, FLAG_MOVED, FLAG_RESTING, FLAG_SETTLE, HELD_SLOTS, ParticleState
from sim.sweep import SlabSweep

#: The lists are rebuilt once some particle has moved this fraction of the margin since the last
#: build (a Verlet skin: two particles closing in each by less than half the margin stay listed).
SKIN_FRACTION = 0.45


def contact_law(p: SimParams) -> Friction:
    """The contacts' friction coefficients, relaxation and cohesive bond of ``p`` as the kernels' group."""
    return Friction(p.friction_static, p.friction_kinetic, p.boundary_friction_static, p.boundary_friction_kinetic,
                    p.bucket_friction_static, p.bucket_friction_kinetic, p.relaxation, p.cohesion * p.dt**2,
                    p.cohesion_gap * p.radius)  # fmt: skip


def list_capacity(p: SimParams, max_radius: float) -> int:
    """Slots of each neighbour list: ``p.max_neighbors``, or more for particles up to ``max_radius`` [m].

    As many base particles as fill the reach of the largest one (its radius, a base radius and the
    margin), if that is more (adaptive mode: merged particles among base ones).
    """
    reach = max_radius + p.radius * (1.0 + p.neighbor_margin)
    return max(p.max_neighbors, math.ceil((reach / p.radius) ** 3))


#: Height of the load's box over the bucket floor in :func:`add_bucket_wrench` [m]: unbounded in effect.
LOAD_TOP = 1e6


class Solver:
    """Runs PBD substeps on a :class:`~sim.state.ParticleState` and owns the solver's buffers.

    Args:
        params: solver parameters.
        state: the particles (the solver swaps its position buffers).
        colliders: the container, obstacles and bucket plates.
        max_radius: the largest LR radius that will occur [m] (sets the neighbour reach).

    Attributes:
        grid: the neighbour grid; its lists hold every pair closer than r_i + r_j + ``margin``
            at the last build. margin: that extra distance [m]. n_builds: list builds so far.
        contacts: the contact lists (neighbour lists plus held contacts) with their accumulators.
        walls: held collider distances and per-collider accumulators.
        sweep: the slabs of the Gauss-Seidel passes (:class:`~sim.sweep.SlabSweep`), None with Jacobi's.
        wrench: force [N] and torque [N m] (about the bucket origin) of the particles on the bucket,
            summed over the substeps since the owner last zeroed it, (6,).
    """

    def __init__(self, params: SimParams, state: ParticleState, colliders: Colliders, max_radius: float) -> None:
        p, cap = params, state.capacity
        self.params = params
        self.state = state
        self.colliders = colliders
        self.margin = p.neighbor_margin * p.radius
        # cells of half the reach of two base particles (each particle scans the cells within its
        # own radius plus the largest one plus the margin), fitted to the particles at every build
        reach = 2.0 * max_radius + self.margin
        slots = list_capacity(p, max_radius)
        self.grid = NeighborGrid(colliders.lo - reach, colliders.hi + reach, p.radius + self.margin / 2, cap, slots)
        width = slots + HELD_SLOTS  # see attach_held
        self.contacts = Contacts(np.zeros((cap, width), dtype=np.int32), np.zeros(cap, dtype=np.int64),
                                 np.zeros((cap, width)), np.zeros((cap, width)), np.zeros((cap, width)),
                                 np.zeros((cap, width)), np.zeros(cap, dtype=np.uint8), np.zeros(cap, dtype=np.int64),
                                 np.zeros(cap) if p.shock_propagation > 0.0 else state.inv_mass)  # fmt: skip
        self.walls = WallContacts(state.held_wall, np.zeros((cap, 7)), np.zeros((cap, 7)), np.zeros((cap, 3)))
        self.friction = contact_law(p)
        self._shock = p.shock_propagation / (2.0 * p.radius)  # k per base diameter [1/m]
        self._stabilize = Friction(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)  # contacts only, unrelaxed
        moved = int(FLAG_MOVED | FLAG_GRAINS_STALE)
        self._rules = {settle: VelocityRule(p.max_speed, p.sleep_speed, moved, int(settle), int(FLAG_RESTING),
                                            int(FLAG_ASLEEP), p.rest_tolerance)
                       for settle in (0, FLAG_SETTLE)}  # fmt: skip
        self._freeze_bits = (int(FLAG_RESTING), int(FLAG_ASLEEP), int(FLAG_SETTLE))
        self._still = BucketPose(np.eye(3), np.zeros(3))
        self._held = Held(state.held_count, state.held_row, state.held_dist)
        self._held_tmp = Held(np.zeros(cap, dtype=np.int64), np.zeros((cap, HELD_SLOTS), dtype=np.int64),
                              np.zeros((cap, HELD_SLOTS)))  # fmt: skip
        self._x_build = np.zeros((cap, 3))
        self._v_start = np.zeros((cap, 3))  # velocities at the start of a substep
        self._tmp1 = np.zeros(cap)
        self._box = (np.zeros(3), np.zeros(3))
        self._valid = False
        self.n_builds = 0
        self.wrench = np.zeros(6)
        self._x_solve = np.zeros((cap, 3))  # positions before the constraints, for the wrench
        self.sweep = SlabSweep(cap) if p.solver == "gauss_seidel" else None
        self._load = np.zeros(6)

    def set_cohesion(self, params: SimParams) -> None:
        """Take ``params``' contact law (its cohesion; the other parameters must equal the built ones')."""
        self.params = params
        self.friction = contact_law(params)

    # ------------------------------------------------------------------ substep
    def substep(self, dt: float, gravity: np.ndarray, bucket: Bucket | None, settle: bool) -> float:
        """Advance the particles by ``dt`` [s]; returns the seconds spent building neighbour lists.

        ``settle``: the particles flagged ``FLAG_SETTLE`` gain no speed in this substep.
        """
        s, n = self.state, self.state.n
        if bucket is not None:
            bucket.begin_substep(dt)
            start, end = BucketPose(bucket.rot0, bucket.trans0), BucketPose(bucket.rot1, bucket.trans1)
            motion = BucketPose(bucket.motion_rot, bucket.motion_trans)
        else:
            start = end = motion = self._still
        if settle:
            np.copyto(self._v_start[:n], s.v[:n])
        predict(s.x, s.v, s.v_held, n, dt, gravity, self.params.damping, s.x_prev, s.x_pred)
        t_lists = self._refresh_neighbors()
        if self._shock:  # else the contact weights are the inverse masses themselves
            contact_weights(s.x, s.inv_mass, n, self.colliders.lo[2], self._shock, self.contacts.weight)
        awake = mark_frozen(s.x, s.x_pred, s.v, s.flags, n, s.radius, self.contacts, self.colliders, end, self.margin,
                            self._freeze_bits, self.contacts.frozen)  # fmt: skip
        self._stabilize_start(start, awake)
        if bucket is not None:  # where gravity and the velocity take each particle, held velocity aside
            keep = dt / (1.0 + self.params.damping * dt)
            np.multiply(s.v_held[:n], -keep, out=self._x_solve[:n])
            np.add(self._x_solve[:n], s.x_pred[:n], out=self._x_solve[:n])
        self._solve(end, motion, awake)
        update_velocities(s.x, s.x_prev, s.x_pred, s.v, s.v_held, s.flags, awake, dt,
                          self._rules[FLAG_SETTLE if settle else 0], self._v_start, s.radius, self.walls,
                          self.colliders, end, self.contacts.awake)  # fmt: skip
        if bucket is not None:
            # the load: over the bucket's floor, from its back to a base radius past its front edge (a
            # particle resting on the edge), up to any height (a heap above the rim rests on the
            # load; a particle in flight adds nothing)
            front = bucket.length + self.params.radius
            self._load[:] = (front / 2, 0.0, LOAD_TOP / 2, front / 2, bucket.width / 2, LOAD_TOP / 2)
            add_bucket_wrench(s.x, self._x_solve, s.mass, self.walls.bucket, self.contacts.frozen, n, dt, end,
                              self._load, self.wrench)  # fmt: skip
            bucket.end_substep()
        return t_lists

    def _solve(self, pose: BucketPose, motion: BucketPose, awake: int) -> None:
        """The substep's friction passes on the predicted positions, the bucket at ``pose`` after ``motion``.

        ``awake``: how many particles are not frozen (the first of ``contacts.awake``).
        """
        s, p = self.state, self.params
        if self.sweep is not None:
            gauss_seidel_iterations(p.iterations, s.x_pred, s.x_prev, self.sweep.slabs(), s.radius, s.inv_mass,
                                    self.contacts, self.walls, self.colliders, pose, motion, self.friction)  # fmt: skip
        else:
            solve_iterations(p.iterations, s.x_pred, s.x_prev, s.correction, s.n, awake, s.radius, s.inv_mass,
                             self.contacts, self.walls, self.colliders, pose, motion, self.friction)  # fmt: skip

    def _stabilize_start(self, pose: BucketPose, awake: int) -> None:
        """Pre-stabilization: contacts evaluated at the start positions move start and predicted ones.

        Overlaps then vanish without turning into velocity. ``awake`` as for :meth:`_solve`.
        """
        s = self.state
        if self.params.stabilization_iterations:  # the frozen rows stay put in both buffers
            copy_rows(s.x_prev, s.correction, self.contacts.awake, awake, s.n)
        for _ in range(self.params.stabilization_iterations):
            jacobi_pass(s.x_prev, s.x_prev, s.correction, awake, s.radius, s.inv_mass, self.contacts, self.walls,
                        self.colliders, pose, self._still, self._stabilize, False, True, s.x_pred)  # fmt: skip
            s.x_prev, s.correction = s.correction, s.x_prev

    def project_positions(self, pose: BucketPose) -> None:
        """Push the particle positions out of the colliders, the bucket at ``pose`` (velocities kept).

        No particle rests afterwards (``FLAG_RESTING`` is cleared): the moved ones must settle again.
        """
        s = self.state
        project_colliders(s.x, s.n, s.radius, self.walls, self.colliders, pose)
        s.flags[: s.n] &= ~(FLAG_RESTING | FLAG_ASLEEP)

    # ------------------------------------------------------------------ neighbour lists
    @property
    def neighbors_valid(self) -> bool:
        """The neighbour and contact lists hold the current particles."""
        return self._valid

    def invalidate(self) -> None:
        """Rebuild the lists at the next substep (particles were added, removed or replaced)."""
        self._valid = False

    def _refresh_neighbors(self) -> float:
        """Rebuild the lists at the predicted positions if they may miss a pair; returns the seconds spent."""
        s, n = self.state, self.state.n
        t0 = time.perf_counter()
        if not self._valid or max_displacement(s.x_pred, self._x_build, n) > SKIN_FRACTION * self.margin:
            self._rebuild(s.x_pred)
        return time.perf_counter() - t0

    def _rebuild(self, positions: np.ndarray) -> None:
        """Sort the particles by cell (reordering every array) and rebuild the lists at ``positions``."""
        s, n = self.state, self.state.n
        # keep particles sorted by cell: neighbours then sit close together in memory
        if n:
            lo, hi = self._box
            bounding_box(positions, n, lo, hi)
            self.grid.refit(lo, hi + 1e-9)
        self.grid.sort(positions, n)
        permute_particles(self.grid.order, n, (s.x, s.x_prev, s.x_pred, s.v, s.v_held, s.x_frame, s.x_grains,
                          s.d_grains, self._v_start), (s.mass, s.inv_mass, s.radius, s.cooldown, s.r_grains, s.calm,
                          s.surface), s.flags, s.level, s.correction, self._tmp1)  # fmt: skip
        permute_held(self.grid.order, n, self._tmp1, self._held, s.held_wall, self._held_tmp)
        self.grid.build(positions, s.radius, n, self.margin, sorted_=True)
        self._x_build[:n] = positions[:n]
        self.attach_held()
        self._valid = True
        self.n_builds += 1

    def attach_held(self) -> None:
        """Make the contact lists from the neighbour lists and the current held contacts.

        Run after a list build and after every change of the holds (an adaptivity pass).
        """
        s = self.state
        attach_held(s.n, s.radius, self.grid.neighbors(), self._held, self.contacts)
        if self.sweep is not None:  # the sweep's slabs follow the lists (at their build positions)
            self.sweep.update(self._x_build, s.n, self.contacts)

    def build_positions(self) -> np.ndarray:
        """Where the current lists were built [m], (n, 3) copy (part of a snapshot)."""
        return self._x_build[: self.state.n].copy()

    def restore_lists(self, positions: np.ndarray) -> None:
        """Rebuild the lists exactly as they were built at ``positions`` (n, 3) [m] (from a snapshot).

        The particles are not reordered: a snapshot stores them in the order of that build.
        """
        n = self.state.n
        self._x_build[:n] = positions
        self.grid.refit(positions.min(axis=0), positions.max(axis=0) + 1e-9)
        self.grid.build(self._x_build, self.state.radius, n, self.margin)
        self.attach_held()
        self._valid = True
