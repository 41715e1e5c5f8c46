"""High-resolution (HR) particles: many small grains carried by the LR velocity field.

HR particles add visual and observational resolution without adding collisions: they never
feed back into the LR dynamics. Their count is fixed at creation (``per_lr`` times the LR count)
and never changes, also when adaptivity merges or splits LR particles.
"""

from __future__ import annotations

import weakref

import numba
import numpy as np

from sim.kernels.groups import Grid
from sim.kernels.neighbors import assign_cells, counting_sort
from sim.kernels.upsample import (
    Activity,
    AdvectRule,
    BucketLoad,
    BucketMotion,
    Candidates,
    Grains,
    LRChange,
    LRField,
    MapArea,
    MapBuffers,
    advect,
    gather_sorted,
    heightmap,
    mark_active_cells,
    permute_grains,
    place_in_merged,
    reseed_lost,
    sample_in_spheres,
)
from sim.neighbors import NeighborGrid
from sim.state import FIELD_SUPPORT, FLAG_GRAINS_STALE

#: Corner signs of a box, (8, 3).
_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)


def unit_ball(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Uniform random points in the unit ball, shape ``shape + (3,)``."""
    g = rng.standard_normal(shape + (3,))
    g /= np.linalg.norm(g, axis=-1, keepdims=True)
    return g * rng.random(shape + (1,)) ** (1.0 / 3.0)


class HRParticles:
    """HR grains of a :class:`~sim.Simulator`, sampled inside its LR spheres.

    Args:
        sim: the simulator whose LR particles carry the grains.
        per_lr: grains per LR particle at creation.
        rng: the simulator's seeded generator (sampling and re-seeding draw from it).

    Attributes:
        x: positions [m], (n, 3) float64. v: velocities [m/s], (n, 3) float64. The order of the
            grains changes now and then (they are kept sorted by grid cell); it carries no meaning.
        n: number of HR particles (constant).
        radius: HR radius [m], volume-consistent: ``r0 * per_lr ** (-1/3)``.
        alpha: last blend factor per grain (0 follows the LR field, 1 ballistic), (n,).
        lost: time each grain has spent without LR neighbours [s], (n,).
        n_reseeded: grains re-seeded in the last update.
    """

    #: A grain slower than this [m/s] after its update stops: without it a grain resting on the
    #: floor outside the LR spheres keeps a geometrically decaying creep and is never still.
    REST_SPEED = 1e-4
    #: Dominance threshold c2 of the blend (Ihmsen et al. 2012).
    C2 = 0.6
    #: A grain without LR neighbours for this long [s] is re-seeded inside the LR volume.
    MAX_LOST = 0.5
    #: Grains are re-sorted by grid cell in memory every this many updates (between sorts an
    #: update where most grains move visits them through a per-update cell index instead).
    SORT_EVERY = 8

    def __init__(self, sim, per_lr: int, rng: np.random.Generator) -> None:
        if isinstance(per_lr, bool) or not isinstance(per_lr, (int, np.integer)) or per_lr < 1:
            raise ValueError(f"per_lr must be a positive int, got {per_lr!r}")
        lr = sim.lr
        self._sim = weakref.proxy(sim)  # the simulator owns this object: no cycle keeps either alive
        self.per_lr = int(per_lr)
        self.n = lr.n * self.per_lr
        self.radius = sim.params.radius * self.per_lr ** (-1.0 / 3.0)
        self.x = np.zeros((self.n, 3))
        candidates = unit_ball(rng, (lr.n, 4 * self.per_lr))
        # min spacing 1.2 HR radii inside the LR sphere: dense enough to fit, no clumps
        sample_in_spheres(lr.x, lr.radius, lr.n, self.per_lr, candidates, 1.2 * self.radius / sim.params.radius,
                          self.x)  # fmt: skip
        self.v = np.repeat(lr.v, self.per_lr, axis=0)
        self.lost = np.zeros(self.n)
        self.alpha = np.zeros(self.n)
        self._still = np.zeros(self.n, dtype=np.bool_)
        self.n_reseeded = 0
        # query grid: cells of half the largest support, a 5 x 5 x 5 stencil, fitted each update
        # to the LR bounding box (about 4x fewer candidates than one support-sized cell)
        self.reach_cells = 2
        self._cell = FIELD_SUPPORT * sim.max_radius / self.reach_cells
        self.grid = NeighborGrid(sim.domain_lo - FIELD_SUPPORT * sim.max_radius,
                                 sim.domain_hi + FIELD_SUPPORT * sim.max_radius, self._cell, sim.state.capacity,
                                 8)  # fmt: skip
        b = sim.bucket
        self._load_box = np.zeros((1, 6))
        if b is not None:
            self._load_box[0] = [b.length / 2, 0.0, b.height / 2, b.length / 2, b.width / 2, b.height / 2]
        self.tether = 0.5 * sim.params.radius
        cap = sim.state.capacity
        self._lr_x = np.zeros((3, cap))
        self._lr_v = np.zeros((3, cap))
        self._lr_r = np.zeros(cap)
        self._v_mean = np.zeros((cap, 3))
        # the bucket at the end of each frame since the last update: rotation (9), position,
        # velocity, pitch rate (see note_bucket)
        self._path = np.zeros((8, 16))
        self._path_len = 0
        self._now = np.zeros((1, 16))  # the bucket where it is now, in the same layout
        self._inv_r2 = np.zeros(cap)
        self._g_cell = np.zeros(self.n, dtype=np.int64)
        self._g_order = np.zeros(self.n, dtype=np.int64)
        self._g_count = np.zeros(self.grid.max_cells + 1, dtype=np.int64)
        self._tmp3 = np.zeros((self.n, 3))
        self._tmp1 = np.zeros(self.n)
        self._active = np.zeros(self.grid.max_cells, dtype=np.uint8)
        self._keep = np.zeros(self.n, dtype=np.bool_)
        workers = numba.config.NUMBA_NUM_THREADS
        self._candidates = Candidates(np.zeros((workers, 9, cap)), np.zeros((workers, cap), dtype=np.int64))
        self._near = np.zeros((2, 3))
        self._load_world = np.zeros((2, 3))
        self._zero3 = np.zeros(3)
        self.updates = 0
        self._identity = np.arange(self.n, dtype=np.int64)
        # the old spheres of a pass's merges, binned by centre (cells of the largest radius)
        self._merge_grid = NeighborGrid(sim.domain_lo - sim.max_radius, sim.domain_hi + sim.max_radius,
                                        sim.max_radius, sim.state.capacity, 1)  # fmt: skip
        self._pending_merges: list[np.ndarray] = []  # balls of the merges since the last update
        self._maps: np.ndarray | None = None  # per-chunk heightmaps, allocated for the last shape
        self._map_scratch = np.empty((1, 1), dtype=np.float32)
        self.clip_to_colliders()

    def clip_to_colliders(self) -> None:
        """Project grains out of the colliders without moving them otherwise (a zero-length step)."""
        self._advect(0.0, project_only=True, force=True)

    def update(self, dt: float, force: bool = True) -> None:
        """Carry grains into merged spheres, re-seed lost grains, advect all for ``dt`` [s] by the LR field.

        The merges noted by :meth:`place_in_merged` since the last update come first; re-seeding
        comes next so that the advection's collider projection also covers the
        re-seeded grains. Unless ``force``, a grain whose last update changed nothing is skipped
        while no LR particle whose field reaches it moved since the last update (its update would
        change nothing); merges and splits carry the replaced particles' places along
        (``ParticleState.x_grains``, ``r_grains``), and the simulator forces a full update after
        anything that changes the LR set outside a frame (adding particles, restore). ``dt`` may
        span several frames (:meth:`sim.Simulator.advance_grains`): the grains then move through
        the field of the LR particles' mean velocities over it (``ParticleState.d_grains / dt``),
        in one part per frame (``AdvectRule.parts``).
        """
        for balls in self._pending_merges:
            self._place_in_merged(balls)
        self._pending_merges.clear()
        lost = self.lost > self.MAX_LOST
        self.n_reseeded = 0
        if lost.any():
            s = self._sim
            k = int(lost.sum())
            picks = np.ones(self.n)
            offsets = np.zeros((self.n, 3))
            picks[lost] = s.rng.random(k)
            offsets[lost] = unit_ball(s.rng, (k,))
            self.n_reseeded = reseed_lost(self._grains(), self.n, self.MAX_LOST, s.state.x, s.state.v, s.state.radius,
                                          s.lr.n, picks, offsets)  # fmt: skip
            force = True
        self._advect(dt, force=force)
        self.updates += 1
        st = self._sim.state
        n = st.n
        st.x_grains[:n] = st.x[:n]  # where the next update starts from
        st.r_grains[:n] = st.radius[:n]
        st.d_grains[:n] = 0.0
        np.bitwise_and(st.flags[:n], ~FLAG_GRAINS_STALE, out=st.flags[:n])

    def _grains(self) -> Grains:
        """The grain arrays as a kernel argument group."""
        return Grains(self.x, self.v, self.lost, self.alpha, self._still)

    def _advect(self, dt: float, project_only: bool = False, force: bool = True) -> None:
        """Advect every grain for ``dt`` [s]; ``project_only``: only project them out of the colliders.

        A projection keeps the grains' velocities, lost times and still flags (it runs on copies).
        """
        s = self._sim
        st = s.state
        parts = 1 if project_only else max(1, self._path_len)
        if parts > 1:  # the mean velocities over the frames since the last update
            np.multiply(st.d_grains[: st.n], 1.0 / dt, out=self._v_mean[: st.n])
        field, grid = self._sort_lr(self._v_mean if parts > 1 else st.v)
        lr = LRChange(st.x, st.x_grains, st.radius, st.r_grains, st.v, st.flags)
        everything = mark_active_cells(lr, st.n, FLAG_GRAINS_STALE, grid, force or project_only, self._active)
        order = self._visit_order(grid, sort=not project_only and self.updates % self.SORT_EVERY == 0,
                                  everything=everything)  # fmt: skip
        motion = self._bucket_motion(now=project_only)
        activity = Activity(self._active, self._near[0], self._near[1])
        grains = self._grains()
        if project_only:
            grains = Grains(self.x, np.zeros_like(self.v), self.lost.copy(), self.alpha, np.zeros_like(self._still))
        gravity = self._zero3 if project_only else s.gravity
        rule = AdvectRule(dt, parts, gravity, self.C2, self.tether, self.radius, self.REST_SPEED)
        advect(grains, self.n, field, grid, s.colliders, motion, activity, rule, order, numba.get_num_threads(),
               self._candidates)  # fmt: skip

    def _sort_lr(self, v: np.ndarray) -> tuple[LRField, Grid]:
        """Fit the query grid to the LR particles, sort them into it, gather their field (velocities ``v``) in order."""
        st = self._sim.state
        g = self.grid
        r_max = float(st.radius[: st.n].max()) if st.n else 0.0
        if st.n:
            h = FIELD_SUPPORT * r_max
            g.inv_h = 1.0 / max(h / self.reach_cells, 1e-9)
            g.cell_size = 1.0 / g.inv_h
            lo = st.x[: st.n].min(axis=0) - h
            hi = st.x[: st.n].max(axis=0) + h
            g.refit(lo, hi)
        g.sort(st.x, st.n)
        field = LRField(self._lr_x, self._lr_v, self._lr_r, self._inv_r2, r_max, self.reach_cells)
        gather_sorted(g.order, st.n, st.x, v, st.radius, field)
        return field, g.cells()

    def _visit_order(self, grid: Grid, sort: bool, everything: bool) -> np.ndarray:
        """The order in which :func:`advect` visits the grains; with ``sort``, first sort them in memory.

        The advection visits the grains cell by cell: keep them in cell order in memory, and when
        most of them need an update (``everything``), visit them through a fresh cell index.
        """
        order = self._identity
        if sort or everything:
            assign_cells(self.x, self.n, grid.origin, grid.inv_h, grid.dims, self._g_cell)
            counting_sort(self._g_cell, self.n, self.grid.n_cells, self._g_count, self._g_order)
            if sort:
                permute_grains(self._g_order, self.n, self._grains(), self._tmp3, self._tmp1)
            else:
                order = self._g_order
        return order

    def note_bucket(self) -> None:
        """Note the bucket's pose and motion at the end of a frame: the next update's parts follow this path."""
        if self._path_len == self._path.shape[0]:
            self._path = np.concatenate([self._path, np.zeros_like(self._path)])
        self._pose_into(self._path[self._path_len])
        self._path_len += 1

    def _pose_into(self, row: np.ndarray) -> None:
        """Write the bucket's rotation (9), position, velocity and pitch rate into ``row`` (16,)."""
        b = self._sim.bucket
        if b is None:
            row[:9] = np.eye(3).ravel()
            row[9:] = 0.0
        else:
            row[:9] = b.rotation.ravel()
            row[9:12] = b.position
            row[12:15] = b.velocity
            row[15] = b.pitch_rate

    def _bucket_motion(self, now: bool) -> BucketMotion:
        """The bucket's path over the update: the frames noted since the last one (consumed), or where it is ``now``.

        Also sets the box around the path where grains are always updated: the bucket's bounds at
        every pose, padded by a frame's motion, the grain radius and 1 cm.
        """
        if now or self._path_len == 0:
            self._pose_into(self._now[0])
            path = self._now
        else:
            path = self._path[: self._path_len]
            self._path_len = 0
        k = path.shape[0]
        c = np.ascontiguousarray  # one array layout for the kernel
        motion = BucketMotion(c(path[:, :9]).reshape(k, 3, 3), c(path[:, 9:12]), c(path[:, 12:15]), c(path[:, 15]))
        s = self._sim
        b = s.bucket
        if b is None:
            self._near[0] = np.inf
            self._near[1] = -np.inf
            return motion
        corners = b.boxes[:, None, :3] + b.boxes[:, None, 3:] * _SIGNS  # body frame, (boxes, 8, 3)
        world = corners.reshape(-1, 3) @ motion.rot.transpose(0, 2, 1) + motion.trans[:, None, :]  # (k, corners, 3)
        dt = s.params.frame_dt
        speed = np.max(np.linalg.norm(motion.vel, axis=1))
        omega = np.max(np.abs(motion.pitch_rate))
        pad = self.radius + speed * dt + omega * dt * (b.length + b.height) + 0.01
        self._near[0] = world.min(axis=(0, 1)) - pad
        self._near[1] = world.max(axis=(0, 1)) + pad
        return motion

    def place_in_merged(self, balls: np.ndarray) -> None:
        """Note merged LR particles: the next :meth:`update` carries their grains into the merged spheres.

        ``balls`` (2k, 8): per old sphere of k merges its centre and radius [m], then the merged
        sphere's (see :func:`sim.kernels.upsample.place_in_merged`); noted by the adaptivity
        pass after it merged. The work is grain work, so it runs in the grains' update (and is
        timed there); a restore drops what is noted. ``balls`` is kept until then (not copied
        when it is already a contiguous float64 array): pass a fresh array.
        """
        if balls.shape[0]:
            self._pending_merges.append(np.ascontiguousarray(balls, dtype=np.float64))

    def _place_in_merged(self, balls: np.ndarray) -> None:
        g = self._merge_grid
        k = balls.shape[0]
        centres = np.ascontiguousarray(balls[:, :3])
        g.refit(centres.min(axis=0) - g.cell_size, centres.max(axis=0) + g.cell_size)
        g.sort(centres, k)
        place_in_merged(self.x, self.n, self._still, balls, g.cells())

    def heightmap(self, bounds, shape) -> np.ndarray:
        """Surface heights [m] over ``bounds`` = (x_min, y_min, x_max, y_max), (nx, ny) float32.

        A sphere-cap splat of the grains (the top of every grain's sphere over each cell it
        reaches); airborne grains (no LR neighbour carries them) and grains inside the bucket
        (its load) are left out; empty cells hold the floor height, and isolated empty cells
        among filled ones take their neighbours' mean.
        """
        s = self._sim
        area = map_area(bounds, shape, s.domain_lo[2])
        if self._maps is None or self._maps.shape[1:] != (area.nx, area.ny):
            self._maps = np.empty((numba.config.NUMBA_NUM_THREADS, area.nx, area.ny), dtype=np.float32)
            self._map_scratch = np.empty((area.nx, area.ny), dtype=np.float32)
        bufs = MapBuffers(self._keep, self._maps[: numba.get_num_threads()], self._map_scratch)
        out = np.empty((area.nx, area.ny), dtype=np.float32)
        heightmap(self._grains(), self.n, self.radius, area, self._bucket_load(), bufs, out)
        return out

    def _bucket_load(self) -> BucketLoad:
        """The bucket's inner volume and its world bounding box (only grains inside that box are tested)."""
        s = self._sim
        pose = s.bucket_pose()
        has_bucket = s.bucket is not None
        if has_bucket:
            corners = (self._load_box[0, :3] + self._load_box[0, 3:] * _SIGNS) @ pose.rot.T + pose.trans
            self._load_world[0] = corners.min(axis=0)
            self._load_world[1] = corners.max(axis=0)
        return BucketLoad(has_bucket, pose.rot, pose.trans, self._load_box, self._load_world[0], self._load_world[1])

    def snapshot(self) -> dict[str, np.ndarray]:
        """Plain-array copy of the grain state."""
        return {"hr_x": self.x.copy(), "hr_v": self.v.copy(), "hr_lost": self.lost.copy(),
                "hr_alpha": self.alpha.copy(), "hr_updates": np.array(self.updates, dtype=np.int64),
                "hr_bucket_path": self._path[: self._path_len].copy()}  # fmt: skip

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        """Restore :meth:`snapshot` output; raises ``ValueError`` on a mismatch."""
        shapes = {"hr_x": (self.n, 3), "hr_v": (self.n, 3), "hr_lost": (self.n,), "hr_alpha": (self.n,)}
        for key, shape in shapes.items():
            if key not in snap:
                raise ValueError(f"restore(): missing {key!r}")
            arr = np.asarray(snap[key])
            if arr.shape != shape or not np.all(np.isfinite(arr)):
                raise ValueError(f"restore(): {key!r} must be finite with shape {shape}, got {arr.shape}")
        path = np.asarray(snap.get("hr_bucket_path", np.zeros((0, 16))), dtype=np.float64)
        if path.ndim != 2 or path.shape[1] != 16 or not np.all(np.isfinite(path)):
            raise ValueError(f"restore(): 'hr_bucket_path' must be finite with shape (k, 16), got {path.shape}")
        self._pending_merges.clear()
        self._path = np.zeros((max(8, len(path)), 16))
        self._path[: len(path)] = path
        self._path_len = len(path)
        self.x[:] = snap["hr_x"]
        self.v[:] = snap["hr_v"]
        self.lost[:] = snap["hr_lost"]
        self.alpha[:] = snap["hr_alpha"]
        self.updates = int(np.asarray(snap.get("hr_updates", 0)))


def map_area(bounds, shape, floor: float) -> MapArea:
    """Validate height map ``bounds`` (x_min, y_min, x_max, y_max) [m] and ``shape`` (nx, ny).

    Returns the map's cells with ``floor`` [m], the height of cells nothing reaches.

    Raises:
        ValueError: the bounds are not finite and increasing, or the shape not two ints in [1, 4096].
    """
    try:
        x0, y0, x1, y1 = (float(v) for v in bounds)
        nx, ny = shape
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"bounds must be (x_min, y_min, x_max, y_max) and shape (nx, ny); got {bounds}, {shape}"
        ) from err
    if not all(np.isfinite([x0, y0, x1, y1])) or not (x1 > x0 and y1 > y0):
        raise ValueError(f"bounds must be finite with x_max > x_min and y_max > y_min, got {bounds}")
    for v in (nx, ny):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= 4096:
            raise ValueError(f"shape must be two ints in [1, 4096], got {shape}")
    return MapArea(x0, y0, x1, y1, int(nx), int(ny), floor)
