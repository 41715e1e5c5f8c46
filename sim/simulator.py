"""The simulator: a thin orchestrator that sequences the PBD kernels over substeps and frames."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import numpy as np

from sim import rng_state
from sim.adaptivity import Adaptivity
from sim.bucket import Bucket
from sim.errors import SimulationError
from sim.kernels.groups import BucketPose, Colliders
from sim.kernels.pbd import all_finite
from sim.kernels.upsample import sphere_cap_heights
from sim.params import SimParams
from sim.solver import Solver
from sim.state import FLAG_ASLEEP, FLAG_MOVED, FLAG_RESTING, FLAG_SETTLE, LRView, ParticleState
from sim.upsample import HRParticles, map_area

#: Phase names of :attr:`Simulator.timings_ms`: the paper's Table 1 (LR update, HR update,
#: neighbour search, total) and the adaptivity pass, which is part of the LR update (0 in fixed mode).
PHASES = ("lr_update", "hr_update", "neighbor_search", "adaptivity", "total")


class Simulator:
    """Low-resolution PBD granular simulation in a container with obstacles and a kinematic bucket.

    z is up; the floor is ``z = domain_lo[2]`` and the container walls are the planes
    ``x = lo/hi[0]`` and ``y = lo/hi[1]``; there is no ceiling (``domain_hi[2]`` only bounds
    the neighbour grid; particles above it are still simulated).

    Args:
        params: solver parameters.
        domain_lo, domain_hi: container corners [m], (3,).
        capacity: maximum number of LR particles.
        obstacles: static axis-aligned boxes (B, 6) = centre, half extents [m], or None.
        bucket: the kinematic bucket, or None.
        max_radius: the largest LR radius that will occur [m] (sets the neighbour reach and list
            capacity); defaults to ``params.max_radius`` (the base radius in fixed mode).
        seed: seed of :attr:`rng`, the only random source of the simulation.

    Attributes:
        lr: live LR particle views (``x``, ``v``, ``mass``, ``radius``, ``n``).
        state: the full particle state.
        colliders: the container, obstacles and bucket plates as a kernel argument group.
        grid: the LR neighbour grid; its lists are valid while :attr:`neighbors_valid`.
        timings_ms: wall time of the last frame per phase [ms] (see :data:`PHASES`).
        controller: optional callable ``f(sim)`` run at the start of every frame (scripted bucket).
        grains_every_frame: advance the HR grains at the end of every frame (True, the default);
            when False they wait for :meth:`advance_grains`, which carries them over all the
            frames since their last update in one go (the env does so once per env step).
        gravity: gravitational acceleration [m/s^2], (3,); ``(0, 0, -params.gravity)`` unless a
            caller tilts it (a tilted gravity is a tilted world).
    """

    def __init__(
        self,
        params: SimParams,
        *,
        domain_lo,
        domain_hi,
        capacity: int,
        obstacles: np.ndarray | None = None,
        bucket: Bucket | None = None,
        max_radius: float | None = None,
        seed: int = 0,
    ) -> None:
        if not isinstance(params, SimParams):
            raise TypeError(f"params must be a SimParams, got {type(params).__name__}")
        self.params = params
        self.domain_lo = np.asarray(domain_lo, dtype=np.float64).copy()
        self.domain_hi = np.asarray(domain_hi, dtype=np.float64).copy()
        if self.domain_lo.shape != (3,) or self.domain_hi.shape != (3,) or np.any(self.domain_hi <= self.domain_lo):
            raise ValueError(f"domain needs lo < hi, both (3,); got {domain_lo}, {domain_hi}")
        self.state = ParticleState(capacity)
        self.lr = LRView(self.state)
        self.obstacles = np.zeros((0, 6)) if obstacles is None else np.ascontiguousarray(obstacles, dtype=np.float64)
        if self.obstacles.ndim != 2 or self.obstacles.shape[1] != 6 or np.any(self.obstacles[:, 3:] <= 0):
            raise ValueError("obstacles must be (B, 6) rows of centre and positive half extents [m]")
        self.bucket = bucket
        self._still = BucketPose(np.eye(3), np.zeros(3))  # the pose without a bucket
        self.colliders = Colliders(self.domain_lo, self.domain_hi, self.obstacles, bucket is not None,
                                   bucket.boxes if bucket is not None else np.zeros((0, 6)))  # fmt: skip
        self.max_radius = float(max_radius) if max_radius is not None else params.max_radius
        if self.max_radius < params.radius:
            raise ValueError(f"max_radius {self.max_radius} is below params.radius {params.radius}")
        self.solver = Solver(params, self.state, self.colliders, self.max_radius)
        self.grid = self.solver.grid
        self.settle_pending = False  # some particle carries FLAG_SETTLE
        self.rng = np.random.default_rng(seed)
        self.gravity = np.array([0.0, 0.0, -params.gravity])
        self.controller: Callable[[Simulator], None] | None = None
        self.time = 0.0
        self.frame = 0
        self.timings_ms = dict.fromkeys(PHASES, 0.0)
        self._wrench = np.zeros(6)  # the last frame's bucket_wrench
        self.hr: HRParticles | None = None
        self._hr_force = True
        self.grains_every_frame = True
        self._grain_lag = 0.0  # simulated time since the grains' last update [s]
        self.adaptivity = Adaptivity(self) if params.adaptive else None

    def enable_hr(self, per_lr: int = 20) -> HRParticles:
        """Sample ``per_lr`` HR grains inside every current LR particle; they move with the LR field."""
        self.hr = HRParticles(self, per_lr, self.rng)
        self._hr_force = True
        return self.hr

    # ------------------------------------------------------------------ particles
    def add_particles(self, x, v=None, radius=None, mass=None) -> None:
        """Add LR particles at ``x`` (k, 3) [m]; velocity defaults to 0, radius and mass to base."""
        x = np.asarray(x, dtype=np.float64)
        k = x.shape[0] if x.ndim == 2 else 0
        v = np.zeros((k, 3)) if v is None else v
        radius = np.full(k, self.params.radius) if radius is None else radius
        mass = np.full(k, self.params.base_mass) if mass is None else mass
        self.state.add(x, v, mass, radius)
        self._hr_force = True
        self.invalidate_neighbors()
        if self.adaptivity is not None:
            self.adaptivity.invalidate()

    def settle(self, max_frames: int = 300, speed: float | None = None, hold: float = 0.25, wake: bool = True) -> int:
        """Let the particles come to rest before the run: the scene's preparation, not part of it.

        Runs frames with the controller, the bucket and the adaptivity off until every LR particle
        has been slower than ``speed`` [m/s] (default ``params.sleep_speed``) for ``hold`` [s] (a
        ringing bed passes through rest at every turn), or ``max_frames`` have run; then zeroes
        the velocities and resets the clock to 0. With ``wake`` every particle also drops the
        velocity it held back asleep and must find its rest again (a bed may sag a little as it
        does); ``wake=False`` keeps the sleeping particles asleep with their
        held velocities (``update_velocities``), so a bed at rest stays at rest until something
        disturbs it. The particles have been at rest for that final
        stretch: it counts as calm time (``ParticleState.calm``) if ``speed`` is below
        ``params.adaptive_merge_speed``, so a resting bed can merge from the first pass on. A
        lattice built touching is not yet in equilibrium under gravity: the solver compresses it
        within a few frames, and the bed rings for about half a second unless it is settled first.

        Returns:
            the number of frames run.

        Raises:
            ValueError: ``max_frames`` is not a positive int, ``speed`` is not positive, ``hold``
                is negative or ``wake`` is not a bool.
        """
        if isinstance(max_frames, bool) or not isinstance(max_frames, (int, np.integer)) or max_frames < 1:
            raise ValueError(f"max_frames must be a positive int, got {max_frames!r}")
        speed = self.params.sleep_speed if speed is None else speed
        for name, value, least in (("speed", speed, "positive"), ("hold", hold, "non-negative")):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
            if value < 0 or (value == 0 and least == "positive"):
                raise ValueError(f"{name} must be {least}, got {value!r}")
        if not isinstance(wake, (bool, np.bool_)):
            raise ValueError(f"wake must be a bool, got {wake!r}")
        controller, adaptivity, every_frame = self.controller, self.adaptivity, self.grains_every_frame
        b = self.bucket
        motion = (b.velocity.copy(), b.pitch_rate) if b is not None else None
        self.controller = self.adaptivity = None
        self.grains_every_frame = True
        if b is not None:
            b.set_velocity((0.0, 0.0, 0.0), 0.0)
        s = self.state
        frames = 0
        resting = 0  # frames in a row with every particle slower than speed
        try:
            while frames < max_frames and resting * self.params.frame_dt < hold:
                self._frame()
                frames += 1
                slow = np.max(np.einsum("ij,ij->i", s.v[: s.n], s.v[: s.n]), initial=0.0) < speed * speed
                resting = resting + 1 if slow else 0
        finally:
            self.controller, self.adaptivity, self.grains_every_frame = controller, adaptivity, every_frame
            if b is not None:
                b.set_velocity(*motion)
        s.v[: s.n] = 0.0
        if wake:
            s.v_held[: s.n] = 0.0
            s.flags[: s.n] &= ~(FLAG_RESTING | FLAG_ASLEEP)  # held velocities gone: each must find its rest again
        s.calm[: s.n] = resting * self.params.frame_dt if speed <= self.params.adaptive_merge_speed else 0.0
        self.time = 0.0
        self.frame = 0
        self._hr_force = True
        if adaptivity is not None:
            adaptivity.invalidate()
        return frames

    def set_cohesion(self, cohesion: float) -> None:
        """Give the soil cohesion ``cohesion`` [Pa] from the next substep on (e.g. wet a bed settled dry).

        Raises:
            ValueError: a value :class:`SimParams` rejects (``self.params`` is then unchanged).
        """
        self.params = dataclasses.replace(self.params, cohesion=cohesion)
        self.solver.set_cohesion(self.params)

    @property
    def neighbors_valid(self) -> bool:
        """The neighbour lists (``grid``) and contact lists hold the current particles."""
        return self.solver.neighbors_valid

    def bucket_pose(self) -> BucketPose:
        """The bucket's current body-to-world pose (the identity without a bucket)."""
        b = self.bucket
        return self._still if b is None else BucketPose(b.rotation, b.position)

    def invalidate_neighbors(self) -> None:
        """Force a neighbour-list rebuild at the next substep (after particles were changed)."""
        self.solver.invalidate()

    # ------------------------------------------------------------------ stepping
    def step(self, frames: int = 1) -> None:
        """Advance ``frames`` frames of ``params.frame_dt`` each.

        Raises:
            ValueError: ``frames`` is not a positive int.
            SimulationError: the state became non-finite or a neighbour list overflowed.
        """
        if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
            raise ValueError(f"frames must be a positive int, got {frames!r}")
        for _ in range(int(frames)):
            self._frame()

    def bucket_wrench(self) -> tuple[np.ndarray, np.ndarray]:
        """The force [N] (3,) and torque [N m] (3,) of the soil on the bucket in the last frame.

        Averaged over the frame's substeps; the torque is about the bucket origin; zeros without a
        bucket or before a frame. The load (particles over the bucket's floor, up to any height)
        counts by its momentum balance, every other particle by the bucket's corrections of it
        (docs/method.md#the-force-on-the-bucket).
        """
        w = self._wrench
        return w[:3].copy(), w[3:].copy()

    def _frame(self) -> None:
        p = self.params
        t_start = time.perf_counter()
        self.solver.wrench[:] = 0.0
        t_ns = 0.0
        if self.controller is not None:
            self.controller(self)
        dt = p.dt
        s = self.state
        np.bitwise_and(s.flags[: s.n], ~FLAG_MOVED, out=s.flags[: s.n])
        s.x_frame[: s.n] = s.x[: s.n]
        for _ in range(p.substeps):
            t_ns += self.solver.substep(dt, self.gravity, self.bucket, self.settle_pending)
        if self.hr is not None and not self.grains_every_frame:  # the frame's motion, for advance_grains
            n = s.n
            np.add(s.d_grains[:n], s.x[:n], out=s.d_grains[:n])
            np.subtract(s.d_grains[:n], s.x_frame[:n], out=s.d_grains[:n])
        if self.settle_pending:  # the particles around the last pass's changes have settled
            np.bitwise_and(s.flags[: s.n], ~FLAG_SETTLE, out=s.flags[: s.n])
            self.settle_pending = False
        self.time += p.frame_dt
        self.frame += 1
        np.multiply(self.solver.wrench, 1.0 / p.substeps, out=self._wrench)
        if not all_finite(self.state.x, self.state.n):
            raise SimulationError(f"non-finite LR positions at frame {self.frame}; lower frame_dt or speeds")
        t_pass = 0.0
        if self.adaptivity is not None:
            t0 = time.perf_counter()
            if self.adaptivity.apply():  # it flagged particles to settle into its changes
                self.settle_pending = True
            t_pass = time.perf_counter() - t0
        self._grain_lag += p.frame_dt
        t_hr = time.perf_counter()
        if self.hr is not None:
            self.hr.note_bucket()
        if self.grains_every_frame:
            self._update_grains()
        t_end = time.perf_counter()
        total = (t_end - t_start) * 1e3
        self.timings_ms["neighbor_search"] = t_ns * 1e3
        self.timings_ms["hr_update"] = (t_end - t_hr) * 1e3
        self.timings_ms["adaptivity"] = t_pass * 1e3
        self.timings_ms["lr_update"] = total - t_ns * 1e3 - self.timings_ms["hr_update"]
        self.timings_ms["total"] = total

    def advance_grains(self) -> float:
        """Carry the HR grains over the frames since their last update; returns the wall time [ms].

        For ``grains_every_frame = False`` (otherwise the frames keep them current and this
        returns 0 at once). One update over the whole interval: the grains move with the LR
        velocity field at its end, then the tether and the colliders apply as in every update.

        Raises:
            SimulationError: the grain positions became non-finite.
        """
        t0 = time.perf_counter()
        self._update_grains()
        return (time.perf_counter() - t0) * 1e3

    def _update_grains(self) -> None:
        """Advance the grains (if any) over ``_grain_lag`` and mark them current."""
        if self.hr is not None and self._grain_lag > 0.0:
            self.hr.update(self._grain_lag, force=self._hr_force)
            self._hr_force = False
            if not all_finite(self.hr.x, self.hr.n):
                raise SimulationError(f"non-finite HR positions at frame {self.frame}")
        self._grain_lag = 0.0

    def substep(self) -> float:
        """One substep of ``params.dt`` outside a frame; returns the seconds spent in the neighbour search.

        No frame bookkeeping runs (controller, clock, grains, adaptivity): for diagnostics such as
        :mod:`sim.energy`.
        """
        return self.solver.substep(self.params.dt, self.gravity, self.bucket, self.settle_pending)

    def attach_held(self) -> None:
        """Make the solver's contact lists from the neighbour lists and the current held contacts.

        Run after every change of the holds while :attr:`neighbors_valid` (an adaptivity pass).
        """
        self.solver.attach_held()

    def project_positions(self) -> None:
        """Push the particle positions out of the colliders (positions only, velocities kept)."""
        self.solver.project_positions(self.bucket_pose())

    # ------------------------------------------------------------------ diagnostics
    def kinetic_energy(self) -> float:
        """Total kinetic energy of the LR particles [J]."""
        n = self.state.n
        return float(0.5 * np.dot(self.state.mass[:n], np.einsum("ij,ij->i", self.state.v[:n], self.state.v[:n])))

    def momentum(self) -> np.ndarray:
        """Total linear momentum of the LR particles [kg m/s], (3,)."""
        n = self.state.n
        return self.state.mass[:n] @ self.state.v[:n]

    def stats(self) -> dict:
        """Counts, conserved quantities and last-frame timings.

        Keys: ``n_lr``, ``n_hr``, ``n_merges`` and ``n_splits`` (last frame), ``n_lr_per_level``
        ({level: count}), ``total_mass`` [kg], ``kinetic_energy`` [J], ``momentum`` [kg m/s] (3,),
        ``time`` [s], ``frame``, ``timings_ms`` (see :data:`PHASES`).
        """
        n = self.state.n
        return {
            "n_lr": n,
            "total_mass": float(self.state.mass[:n].sum()),
            "kinetic_energy": self.kinetic_energy(),
            "momentum": self.momentum(),
            "time": self.time,
            "frame": self.frame,
            "n_hr": 0 if self.hr is None else self.hr.n,
            "n_merges": 0 if self.adaptivity is None else self.adaptivity.n_merges,
            "n_splits": 0 if self.adaptivity is None else self.adaptivity.n_splits,
            "n_lr_per_level": self._level_counts(),
            "timings_ms": dict(self.timings_ms),
        }

    def _level_counts(self) -> dict[int, int]:
        counts = np.bincount(self.state.level[: self.state.n].astype(np.int64), minlength=1)
        return {lvl: int(c) for lvl, c in enumerate(counts)}

    def surface_heights(self, bounds, shape) -> np.ndarray:
        """LR surface: highest point of the union of LR spheres over each cell, (nx, ny) float64 [m].

        ``bounds`` = (x_min, y_min, x_max, y_max) [m]; cells no sphere covers hold the floor
        height. A cheap LR-only height field, used for the angle-of-repose fit and as the
        reference for the HR heightmap.
        """
        area = map_area(bounds, shape, self.domain_lo[2])
        out = np.empty((area.nx, area.ny))
        sphere_cap_heights(self.state.x, self.state.radius, self.state.n, area, out)
        return out

    def heightmap(self, bounds, shape) -> np.ndarray:
        """Surface heights [m] over ``bounds`` = (x_min, y_min, x_max, y_max), shape (nx, ny) float32.

        The first axis runs along x. Built from the HR grains when they exist (see
        :meth:`HRParticles.heightmap`), otherwise from the LR spheres.
        """
        if self.hr is not None:
            return self.hr.heightmap(bounds, shape)
        return self.surface_heights(bounds, shape).astype(np.float32)

    def snapshot(self) -> dict[str, np.ndarray]:
        """Plain-array copy of the full dynamic state (particles, grains, bucket, clock, generator)."""
        snap = {f"lr_{k}": v for k, v in self.state.snapshot().items()}
        # where the neighbour lists were built: restoring them makes the continuation bit-identical
        snap["neighbors_x"] = self.solver.build_positions()
        snap["neighbors_valid"] = np.array(self.neighbors_valid)
        if self.hr is not None:
            snap.update(self.hr.snapshot())
        snap["time"] = np.array(self.time)
        snap["grain_lag"] = np.array(self._grain_lag)
        snap["frame"] = np.array(self.frame, dtype=np.int64)
        if self.bucket is not None:
            b = self.bucket
            snap["bucket"] = np.concatenate([b.position, [b.pitch], b.velocity, [b.pitch_rate]])
        snap.update(rng_state.encode(self.rng))
        return snap

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        """Restore a :meth:`snapshot`; raises ``ValueError`` when it does not fit this simulator."""
        if not isinstance(snap, dict):
            raise ValueError("restore() expects the dict returned by snapshot()")
        if (self.bucket is None) != ("bucket" not in snap):
            raise ValueError("restore(): snapshot and simulator disagree on having a bucket")
        for key in ("time", "frame", "rng_state", "rng_extra"):
            if key not in snap:
                raise ValueError(f"restore(): missing {key!r}")
        lr = {k[3:]: v for k, v in snap.items() if k.startswith("lr_")}
        if self.bucket is not None:
            b = np.asarray(snap["bucket"], dtype=np.float64)
            if b.shape != (8,) or not np.all(np.isfinite(b)):
                raise ValueError(f"restore(): bucket must be 8 finite numbers, got shape {b.shape}")
        t = float(np.asarray(snap["time"]))
        lag = float(np.asarray(snap.get("grain_lag", 0.0)))
        if not math.isfinite(t) or not math.isfinite(lag) or lag < 0.0:
            raise ValueError(f"restore(): time and grain_lag must be finite (grain_lag >= 0), got {t}, {lag}")
        if (self.hr is None) != ("hr_x" not in snap):
            raise ValueError("restore(): snapshot and simulator disagree on having HR grains")
        xb = np.asarray(snap.get("neighbors_x", np.zeros((0, 3))), dtype=np.float64)
        self.state.restore(lr)
        self.settle_pending = bool(np.any(self.state.flags[: self.state.n] & FLAG_SETTLE))
        self._hr_force = True  # the grains must not rely on a previous frame
        if self.adaptivity is not None:
            self.adaptivity.invalidate()
        if self.hr is not None:
            self.hr.restore(snap)
        self.invalidate_neighbors()
        n = self.state.n
        if bool(np.asarray(snap.get("neighbors_valid", False))) and xb.shape == (n, 3) and np.all(np.isfinite(xb)):
            self.solver.restore_lists(xb)
        if self.bucket is not None:
            self.bucket.set_pose(b[:3], float(b[3]))
            self.bucket.set_velocity(b[4:7], float(b[7]))
        self.time = t
        self._grain_lag = lag
        self.frame = int(np.asarray(snap["frame"]))
        rng_state.decode_into(self.rng, snap)
