"""Adaptive sampling (Gupta & Keyser): merge interior LR particles, split boundary ones.

Every ``SimParams.adaptive_interval`` frames :meth:`Adaptivity.apply` classifies the LR
particles, splits boundary particles heavier than the base mass (paper Eq. 2) and merges pairs
of slow, co-moving interior particles (paper Eq. 1). A merged particle or a pair of children
does not fit the place of the particles it replaces: it overlaps some neighbours and leaves a
gap under others. Resolving that the usual way would push the neighbours out with velocity
(kinetic energy injected), and even done without velocity (the paper's one energy-neutral
iteration) it shoves the packing around, which makes a pile slump. So every contact a change
touches is held at its distance (``sim.kernels.held``): nothing moves when particles merge or
split, and a held overlap only opens as the packing moves on by itself. Everything happens
inside the fixed capacity of the particle state.
"""

from __future__ import annotations

import weakref

import numpy as np

from sim.errors import SimulationError
from sim.kernels.adaptivity import (
    NEUTRAL,
    SPLIT_MASSES,
    ClassifyRule,
    Columns,
    MergeScratch,
    Particles,
    classify,
    column_extent,
    compact,
    could_change,
    flag_near,
    hold_pushed,
    merge_pairs,
    note_frame,
    pair_for_merge,
    seed_cells,
    split_candidates,
    split_particles,
)
from sim.kernels.groups import Held
from sim.kernels.held import tighten_held, update_held, update_walls
from sim.neighbors import NeighborGrid
from sim.state import (
    FIELD_SUPPORT,
    FLAG_ASLEEP,
    FLAG_GRAINS_STALE,
    FLAG_MOVED,
    FLAG_RESTING,
    FLAG_SETTLE,
    HELD_SLOTS,
    ParticleState,
)


def particles_of(state: ParticleState) -> Particles:
    """The LR arrays of ``state`` as a :class:`~sim.kernels.adaptivity.Particles` group (views)."""
    return Particles(state.x, state.v, state.v_held, state.mass, state.inv_mass, state.radius, state.level,
                     state.cooldown, state.calm, state.flags)  # fmt: skip


def held_of(state: ParticleState) -> Held:
    """The held contacts of ``state`` as a :class:`~sim.kernels.groups.Held` group (views)."""
    return Held(state.held_count, state.held_row, state.held_dist)


class Adaptivity:
    """Merge/split bookkeeping for one :class:`~sim.Simulator` (see the module docstring).

    Uses only the simulator's public interface (``colliders``, ``bucket_pose()``, ``grid``,
    ``neighbors_valid``, ``project_positions()``, ``attach_held()``, ...), so the simulator's
    internals can change under it.

    Attributes:
        n_merges: merges in the last pass.
        n_splits: splits in the last pass.
        n_unheld: contacts of the last pass's changes that found no free held-contact slot (they
            are solved as ordinary contacts).
        n_skipped: passes skipped so far (see :meth:`apply`).
        n_classified: particles whose neighbourhood tests the last pass recomputed.
        status: classification of the last pass per LR row (see ``sim.kernels.adaptivity``).
        seed: the cells of :attr:`grid` where something changed since the last pass, (n_cells,) uint8.
    """

    def __init__(self, sim) -> None:
        p = sim.params
        self._sim = weakref.proxy(sim)  # the simulator owns this object: no cycle keeps either alive
        cap = sim.state.capacity
        self.reach = 3.0  # classification neighbourhood, in each particle's radii
        self.grid = NeighborGrid(sim.domain_lo, sim.domain_hi, self.reach * p.radius, cap, 8)
        # how far from a changed particle its new overlaps may lie in the grid sorted at the start
        # of a pass: its radius plus the largest one, plus how far the other may have moved since
        # (a merge or a split moves a centre by at most the largest radius; a collider push-out
        # after the merges by up to one more)
        self.search = 3.0 * sim.max_radius
        self.search_pushed = 4.0 * sim.max_radius
        boxes = sim.colliders.bucket_boxes  # the bucket's reach from its origin: plate centre plus half diagonal [m]
        self.bucket_arm = float(np.max(np.linalg.norm(boxes[:, :3], axis=1) + np.linalg.norm(boxes[:, 3:], axis=1),
                                       initial=0.0))  # fmt: skip
        self.column = p.radius  # side of the columns of the surface depth test [m]
        extent = np.asarray(sim.domain_hi) - np.asarray(sim.domain_lo)
        tops = np.zeros(tuple(np.maximum(np.ceil(extent[:2] / self.column).astype(int), 1)))
        self.columns = Columns(tops, np.zeros_like(tops), self.column)
        self.seed = np.ones(self.grid.n_cells, dtype=np.uint8)  # cells changed since the last pass
        self.near = np.zeros(self.grid.n_cells, dtype=np.uint8)  # scratch of flag_near
        self._near_tmp = np.zeros_like(self.near)
        self.n_classified = 0
        self.status = np.zeros(cap, dtype=np.int8)
        self._todo = np.zeros(cap, dtype=np.int8)  # scratch of classify
        self._splitting = np.zeros(cap, dtype=np.bool_)  # the particles a pass splits
        self._work = np.zeros(cap, dtype=np.int64)
        self.partner = np.zeros(cap, dtype=np.int64)
        self.removed = np.zeros(cap, dtype=np.int64)
        self.directions = np.zeros((cap, 3))
        width = 2 * (sim.grid.max_neighbors + HELD_SLOTS) * 2  # list and held neighbours of a pair, and their children
        self.scratch = MergeScratch(
            dead=np.zeros(cap, dtype=np.bool_),
            second_child=np.full(cap, -1, dtype=np.int64),
            cand=np.zeros(width, dtype=np.int64),
            touched=np.zeros(width, dtype=np.bool_),
            load=np.zeros(width),
            listed=np.zeros(cap, dtype=np.bool_),
            wall_touched=np.zeros(6, dtype=np.bool_),
            wall_load=np.zeros(6),
        )
        self.n_merges = 0
        self.n_splits = 0
        self.n_unheld = 0
        self.n_skipped = 0
        self._changed = True
        self._due = True

    def apply(self) -> bool:
        """Note what moved this frame; every ``SimParams.adaptive_interval`` frames, run a pass.

        Call between frames. A pass can change nothing when no particle moved since the last
        one, the last pass changed nothing, no cool-down ran out and there is no bucket, or when
        no particle could split or merge and no contact is held: then it is skipped (counted in
        ``n_skipped``), which makes a settled scene and the first frames of a moving one cheap.

        Returns:
            True when the pass merged or split particles and flagged those near the changes with
            ``FLAG_SETTLE`` (the simulator then moves them without gaining kinetic energy during
            the next frame).
        """
        s = self._sim
        self._note_frame()
        if s.frame % s.params.adaptive_interval:
            return False
        if not self._could_change():
            self.n_skipped += 1
            return False
        self._due = False
        self._prepare()
        self._classify()
        self._split()  # first: children are appended, so the neighbour lists of the old rows stay valid
        merged = self._merge()
        changed = bool(self.n_merges or self.n_splits)
        if changed:
            self._settle_changes(merged)
        self._changed = changed
        if s.neighbors_valid:  # the holds changed under valid lists (a rebuild attaches them itself)
            s.attach_held()
        return changed

    def invalidate(self) -> None:
        """Make the next pass classify every particle afresh (after particles were added or restored)."""
        self.seed[:] = 1
        self._changed = True
        self._due = True

    # ------------------------------------------------------------------ the steps of a pass
    def _note_frame(self) -> None:
        """Count cool-downs down and calm times up, and seed the cells where particles moved this frame.

        ``FLAG_MOVED`` is cleared every frame, so the seeds collect it until the next pass.
        """
        s = self._sim
        p, st = s.params, s.state
        moved, expired = note_frame(particles_of(st), st.x_frame, st.n, FLAG_MOVED, p.frame_dt,
                                    p.adaptive_merge_speed, p.adaptive_calm_time, self.grid.cells(),
                                    self.seed)  # fmt: skip
        self._due |= moved or expired
        self.n_merges = self.n_splits = self.n_unheld = self.n_classified = 0

    def _could_change(self) -> bool:
        """Whether a pass could change anything (else it is skipped, see :meth:`apply`)."""
        s = self._sim
        p, st = s.params, s.state
        if not (self._changed or self._due or s.bucket is not None):
            return False
        return could_change(particles_of(st), held_of(st), st.held_wall, st.n, SPLIT_MASSES * p.base_mass,
                            p.adaptive_calm_time)  # fmt: skip

    def _prepare(self) -> None:
        """Update the holds to the current positions, sort the grid and measure the material's columns."""
        s = self._sim
        st, n = s.state, s.state.n
        update_held(st.x, st.v, st.radius, n, held_of(st))
        update_walls(st.x, st.radius, n, st.held_wall, s.colliders)
        self.grid.sort(st.x, n)
        column_extent(st.x, st.radius, n, s.colliders.lo, self.columns)

    def _classify(self) -> None:
        """Classify the particles into :attr:`status`; the seeds are used up."""
        s = self._sim
        p, st = s.params, s.state
        # the boundary band around the bucket covers its travel until the next pass
        bucket_reach = p.adaptive_bucket_reach * p.radius
        b = s.bucket
        if b is not None:
            speed = float(np.linalg.norm(b.velocity)) + abs(b.pitch_rate) * self.bucket_arm
            bucket_reach += speed * p.adaptive_interval * p.frame_dt
        rule = ClassifyRule(
            reach=self.reach,
            shell=2.0 * p.radius,
            r_max=s.max_radius,
            heavy_mass=SPLIT_MASSES * p.base_mass,
            calm_time=p.adaptive_calm_time,
            surface_depth=p.adaptive_surface_depth * p.radius,
            n_isolated=p.adaptive_isolated,
            split_offset=p.adaptive_split_offset,
            merge_offset=p.adaptive_merge_offset,
            planar_ratio=p.adaptive_planar_ratio,
            merge_speed=p.adaptive_merge_speed,
            bucket_reach=bucket_reach,
        )
        self.n_classified = classify(particles_of(st), st.n, self.grid.cells(), self.seed, rule, self.columns,
                                     s.colliders, s.bucket_pose(), st.surface, self.status, self._todo,
                                     self._work)  # fmt: skip
        self.seed[:] = 0

    def _split(self) -> None:
        """Split the boundary particles of at least two base masses; their children are appended."""
        s = self._sim
        p, st, n = s.params, s.state, s.state.n
        self.scratch.dead[:n] = False  # appended children set their own rows
        self.scratch.second_child[:n] = -1
        self.n_unheld = 0
        k = split_candidates(self.status, particles_of(st), n, p.base_mass, self._splitting)
        heavy = self._splitting[:n]
        self.n_splits = 0
        if not k:
            return
        seed_cells(st.x, n, heavy, self.grid.cells(), self.seed)  # the parents' places
        u = s.rng.standard_normal((k, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        self.directions[:n][heavy] = u
        new_n, lost = split_particles(particles_of(st), n, self._splitting, p.base_mass, self.directions,
                                      p.adaptive_cooldown, st.capacity, s.grid.neighbors(), held_of(st),
                                      st.held_wall, s.colliders, self.grid.cells(), self.search,
                                      self.scratch)  # fmt: skip
        if new_n < 0:
            raise SimulationError(f"splitting {k} particles would exceed the LR capacity {st.capacity} ({n} live)")
        self.status[n:new_n] = NEUTRAL
        # the appended children take over the parent's places (see ParticleState.x_frame, r_grains)
        st.x_frame[n:new_n] = st.x_frame[:n][heavy]
        st.x_grains[n:new_n] = st.x_grains[:n][heavy]
        st.d_grains[n:new_n] = st.d_grains[:n][heavy]
        st.r_grains[n:new_n] = st.r_grains[:n][heavy]
        st.calm[n:new_n] = st.calm[:n][heavy]
        st.surface[n:new_n] = np.nan  # examined afresh
        self.n_splits = new_n - n
        self.n_unheld += lost
        st.n = new_n

    def _merge(self) -> tuple[np.ndarray, np.ndarray | None] | None:
        """Pair mergeable neighbours and merge each pair into its lower row (removed rows stay until compaction).

        Returns:
            None without merges; else the merged rows and, with HR grains, the spheres of the
            pairs (first rows, then their partners; (2 k, 4) centre and radius [m]) whose grains
            go into the merged ones.
        """
        s = self._sim
        p, st, n = s.params, s.state, s.state.n
        neighbors = s.grid.neighbors()
        max_mass = p.adaptive_max_mass * p.base_mass * 1.0000001  # the factor keeps exact multiples within it
        room = p.adaptive_merge_room * p.radius if p.adaptive_merge_room > 0 else np.inf
        pairs = pair_for_merge(particles_of(st), n, self.status, neighbors, max_mass, p.adaptive_merge_speed, room,
                               self.partner, p.adaptive_grade)  # fmt: skip
        self.n_merges = 0
        if not pairs:
            return None
        # the merged row's support ball at the grains' last update grows to hold its partner's
        first = np.flatnonzero(self.partner[:n] > np.arange(n))
        second = self.partner[first]
        seed_cells(st.x, n, self.partner[:n] >= 0, self.grid.cells(), self.seed)  # the pairs' places
        gap = np.linalg.norm(st.x_grains[first] - st.x_grains[second], axis=1)
        st.r_grains[first] = np.maximum(st.r_grains[first], st.r_grains[second] + gap / FIELD_SUPPORT)
        m1, m2 = st.mass[first, None], st.mass[second, None]  # the merged particle's motion: the pair's mean
        st.d_grains[first] = (m1 * st.d_grains[first] + m2 * st.d_grains[second]) / (m1 + m2)
        old_balls = None
        if s.hr is not None:  # the pairs' spheres, whose grains go into the merged ones
            old_balls = np.concatenate([np.column_stack([st.x[rows], st.radius[rows]]) for rows in (first, second)])
        k, lost = merge_pairs(particles_of(st), n, self.partner, p.base_mass, p.adaptive_cooldown, neighbors,
                              held_of(st), st.held_wall, s.colliders, self.grid.cells(), self.search, self.scratch,
                              self.removed, s.max_radius if self.n_splits else 0.0)  # fmt: skip
        self.n_merges = k
        self.n_unheld += lost
        return first, old_balls

    def _settle_changes(self, merged: tuple[np.ndarray, np.ndarray | None] | None) -> None:
        """After merges or splits: push out, hold, carry the grains, flag the changes, compact.

        ``merged`` is what :meth:`_merge` returned.
        """
        s = self._sim
        st, n = s.state, s.state.n
        before, pushed = self._push_out()
        if merged is not None and s.hr is not None:
            self._carry_grains(*merged)
        self.n_unheld += hold_pushed(st.x, st.radius, n, pushed, self.grid.cells(), self.search_pushed, self.scratch,
                                     held_of(st))  # fmt: skip
        self._flag_changes(before, pushed)
        if self.n_merges:
            self._compact()

    def _push_out(self) -> tuple[np.ndarray, np.ndarray]:
        """Push the particles out of the colliders; a pushed particle's holds follow the push.

        A grown or moved particle must not reach into a collider, but it keeps its place among
        its neighbours: their held distances change with it. Returns the positions before the
        push [m], (n, 3), and which live particles it moved, (n,) bool.
        """
        s = self._sim
        st, n = s.state, s.state.n
        s.invalidate_neighbors()
        before = st.x[:n].copy()
        s.project_positions()
        pushed = np.any(st.x[:n] != before, axis=1) & ~self.scratch.dead[:n]
        tighten_held(st.x, before, st.radius, n, pushed, held_of(st), st.held_wall, s.colliders)
        return before, pushed

    def _carry_grains(self, first: np.ndarray, old_balls: np.ndarray) -> None:
        """Carry the HR grains of each merged pair's spheres ``old_balls`` into the merged sphere at row ``first``."""
        st = self._sim.state
        merged = np.column_stack([st.x[first], st.radius[first]])
        self._sim.hr.place_in_merged(np.column_stack([old_balls, np.concatenate([merged, merged])]))

    def _flag_changes(self, before: np.ndarray, pushed: np.ndarray) -> None:
        """Flag the changed particles moved, those near them to settle, and seed their cells for the next pass.

        Grains near new or moved particles must be updated (the balls of ``ParticleState.r_grains`` cover the places
        of the removed partners and split parents); the particles near the changes settle into them
        without gaining kinetic energy during the next frame (``sim.kernels.pbd.update_velocities``).
        """
        s = self._sim
        p, st, n = s.params, s.state, s.state.n
        changed = pushed | (st.cooldown[:n] == p.adaptive_cooldown)
        st.flags[:n][changed] |= FLAG_MOVED | FLAG_GRAINS_STALE
        st.flags[:n][changed] &= ~(FLAG_RESTING | FLAG_ASLEEP)  # changed particles must find their rest again
        changed &= ~self.scratch.dead[:n]
        grid = self.grid.cells()
        flag_near(st.x, n, changed, p.adaptive_settle_reach * p.radius, grid, self.near, self._near_tmp, st.flags,
                  FLAG_SETTLE)  # fmt: skip
        seed_cells(before, n, pushed, grid, self.seed)
        seed_cells(st.x, n, changed, grid, self.seed)  # the next pass looks around them

    def _compact(self) -> None:
        """Remove the rows merged away, moving the last live rows into their places."""
        st = self._sim.state
        st.n = compact((st.x, st.v, st.v_held, st.x_frame, st.x_grains, st.d_grains),
                       (st.mass, st.inv_mass, st.radius, st.cooldown, st.r_grains, st.calm, st.surface), st.flags,
                       st.level, held_of(st), st.held_wall, st.n, self.removed, self.n_merges)  # fmt: skip
