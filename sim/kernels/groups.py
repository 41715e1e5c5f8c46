"""Named argument groups shared by the kernels (numba passes named tuples of arrays and scalars).

A kernel takes a few of these instead of dozens of positional arguments; the groups are built
by the orchestrating classes (:class:`~sim.Simulator`, ``Adaptivity``, ``HRParticles``), never
by position in tests. Rows index LR particles; ``n`` live rows come first.

In a ``prange`` kernel, take an array that the loop writes out of its group once (``acc =
group.field`` before the loop, or in one helper that passes it on) and use that one name for
every read and write: numba hoists each ``group.field`` out of the loop and hands the parallel
body every hoisted copy as a separate, non-aliasing argument, so a write through one copy and a
read through another of the same array may be reordered (seen: wrong friction sums).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Colliders(NamedTuple):
    """What particles and grains are kept out of: the container, static obstacles, the bucket plates.

    The floor is ``z = lo[2]``, the walls the planes ``x = lo/hi[0]`` and ``y = lo/hi[1]``; there
    is no ceiling.
    """

    lo: np.ndarray
    """Container corner [m], (3,)."""
    hi: np.ndarray
    """Opposite container corner [m], (3,)."""
    obstacles: np.ndarray
    """Static axis-aligned boxes, centre and half extents [m], (B, 6)."""
    has_bucket: bool
    """Whether there is a bucket (``bucket_boxes`` is then (P >= 1, 6))."""
    bucket_boxes: np.ndarray
    """Bucket plates in the body frame, centre and half extents [m], (P, 6)."""


class BucketPose(NamedTuple):
    """A rigid pose or motion of the bucket: ``y -> rot @ y + trans``."""

    rot: np.ndarray
    """Rotation, (3, 3)."""
    trans: np.ndarray
    """Translation [m], (3,)."""


class Friction(NamedTuple):
    """Coulomb friction coefficients (dimensionless) per kind of contact, the Jacobi relaxation, the cohesive bond."""

    mu_s: float
    """Particle-particle static."""
    mu_k: float
    """Particle-particle kinetic."""
    wall_mu_s: float
    """Against the floor, walls and obstacles, static."""
    wall_mu_k: float
    """Against the floor, walls and obstacles, kinetic."""
    bucket_mu_s: float
    """Against the bucket, static."""
    bucket_mu_k: float
    """Against the bucket, kinetic."""
    omega: float
    """Over-relaxation factor of the averaged particle correction."""
    bond: float
    """Cohesion times the substep squared [kg/m] (0: no bonds): a bond pulls its pair together by at
    most ``bond * rest^2 * (w_i + w_j)`` [m] per substep (strength c * rest^2 over dt^2)."""
    bond_gap: float
    """A pair closer than its rest distance plus this at the start of a substep is bonded [m]."""


class Contacts(NamedTuple):
    """The solver's particle contact lists (``sim.kernels.held.attach_held``) and their accumulators."""

    row: np.ndarray
    """Partner rows, (>= n, L) int32."""
    count: np.ndarray
    """Contacts per particle, (>= n,) int64."""
    rest: np.ndarray
    """Rest distances: r_i + r_j or a held distance [m], (>= n, L)."""
    normal: np.ndarray
    """Normal correction of each contact so far this substep [m], (>= n, L)."""
    tangent: np.ndarray
    """Friction applied by each contact so far this substep [m], (>= n, L)."""
    pulled: np.ndarray
    """Cohesive pull of each contact so far this substep [m], (>= n, L)."""
    frozen: np.ndarray
    """1 where a particle sits this substep out at its start position, (>= n,) uint8
    (``sim.kernels.pbd.mark_frozen``)."""
    awake: np.ndarray
    """The rows that are not frozen, ascending, then the frozen ones (descending), (>= n,) int64
    (``sim.kernels.pbd.mark_frozen``, which returns how many are awake): the solve's loops run
    over the awake rows only, so the threads share the work that is there."""
    weight: np.ndarray
    """Each particle's weight in the split of a contact's correction, (>= n,) [1/kg]: its inverse
    mass scaled by shock propagation (``sim.kernels.pbd.contact_weights``), or without it the
    inverse-mass array itself."""


class Slabs(NamedTuple):
    """The Gauss-Seidel sweep's x-slabs (``sim.kernels.sweep``) and how the threads share them."""

    start: np.ndarray
    """First slot of each slab in ``order``, (>= count + 1,) int64."""
    order: np.ndarray
    """Particle rows by slab, ascending within one, (>= n,) int64: slab ``s`` is ``order[start[s]:start[s + 1]]``."""
    count: int
    """Number of slabs."""
    workers: int
    """Threads that share each colour's slabs."""
    bounds: np.ndarray
    """Scratch: each colour's runs of slabs, one a worker, (2, >= workers + 1) int64."""


class WallContacts(NamedTuple):
    """Per particle contacts with the colliders: held distances and per-slot accumulators.

    Slots 0-3 are the walls x-, x+, y-, y+, 4 the floor, 5 the obstacles, 6 the bucket.
    """

    held: np.ndarray
    """Held distance to colliders 0-5 [m], (>= n, 6); at most the radius means none."""
    normal: np.ndarray
    """Normal correction per slot this substep [m], (>= n, 7)."""
    tangent: np.ndarray
    """Friction per slot this substep [m], (>= n, 7)."""
    bucket: np.ndarray
    """The bucket's corrections of the particle (normal and friction) summed over the substep's
    solver passes [m], (>= n, 3) (``sim.kernels.pbd.add_bucket_wrench``)."""


class Held(NamedTuple):
    """Held particle contacts (``sim.kernels.held``): per particle up to ``HELD_SLOTS`` entries."""

    count: np.ndarray
    """Entries per particle, (>= n,) int64."""
    row: np.ndarray
    """Partner rows, (>= n, HELD_SLOTS) int64."""
    dist: np.ndarray
    """Rest distances [m], (>= n, HELD_SLOTS)."""


class Grid(NamedTuple):
    """A sorted uniform grid (``sim.neighbors.NeighborGrid``): cell ``c`` holds ``order[start[c]:start[c+1]]``."""

    origin: np.ndarray
    """Corner of cell (0, 0, 0) [m], (3,)."""
    inv_h: float
    """1 / cell edge [1/m]."""
    dims: np.ndarray
    """Cells per axis, (3,) int64."""
    start: np.ndarray
    """First sorted slot per cell, (n_cells + 1,) int64."""
    order: np.ndarray
    """Point indices sorted by cell, (>= n,) int64."""


class Neighbors(NamedTuple):
    """Fixed-capacity neighbour lists (``sim.kernels.neighbors.build_neighbor_lists``)."""

    nbr: np.ndarray
    """Neighbour rows, (>= n, K) int32; the first ``min(count, K)`` are valid."""
    count: np.ndarray
    """Neighbours per particle, (>= n,) int64."""
