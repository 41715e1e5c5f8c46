"""Structure-of-arrays state of the LR particles, allocated once with a fixed capacity."""

from __future__ import annotations

import numpy as np

#: Bit in :attr:`ParticleState.flags`: the particle moved during the current frame (cleared at
#: the start of every frame); the adaptivity passes look for changes around such particles.
FLAG_MOVED = np.int32(4)
#: Flag bit: the next substep moves the particle without changing its velocity (set by an
#: adaptivity pass around the particles it changed; see ``sim.kernels.pbd.update_velocities``).
FLAG_SETTLE = np.int32(8)
#: Flag bit: the particle is a child of a split (cleared when it merges). A cool-down blocks only
#: the change back: a split child cannot merge, a merged particle cannot split until it ends.
FLAG_SPLIT = np.int32(16)
#: Flag bit: the particle slept through its last substep and its held velocity did not change
#: (a fixed point: with its neighbours at rest, the next substep would repeat the last one).
#: Set and cleared by ``sim.kernels.pbd.update_velocities``; anything that moves or changes a
#: particle outside a substep clears it.
FLAG_RESTING = np.int32(32)
#: Flag bit: the particle slept through its last substep (it ended it at its start position).
FLAG_ASLEEP = np.int32(64)
#: Flag bit: the particle moved since the HR grains' last update (set at the end of every frame
#: from ``FLAG_MOVED``, cleared by the grains' update). Grains next to particles without it need
#: no update.
FLAG_GRAINS_STALE = np.int32(128)

#: Support radius of an LR particle's velocity field for the HR grains, in its radii.
FIELD_SUPPORT = 3.0

#: Held contacts per particle (see ``sim.kernels.held``); at most 64 (``attach_held`` marks the
#: listed ones in one 64-bit mask).
HELD_SLOTS = 40


class ParticleState:
    """LR particle arrays of a fixed ``capacity``; the live particles are the first :attr:`n` rows.

    Rows ``n .. capacity-1`` are spare storage for adaptivity (splits add rows at the end, merges
    remove rows by swapping the last live row in), so nothing is reallocated during a step.

    Attributes:
        x: positions at the end of the last substep [m], shape (capacity, 3), float64.
        x_prev: positions at the start of the current substep [m], shape (capacity, 3), float64.
        x_pred: predicted / corrected positions inside a substep [m], shape (capacity, 3), float64.
        v: velocities [m/s], shape (capacity, 3), float64; zero for a sleeping particle.
        v_held: velocity a sleeping particle holds back until it wakes up [m/s], shape
            (capacity, 3), float64 (zero for awake particles).
        mass: masses [kg], shape (capacity,), float64.
        inv_mass: inverse masses [1/kg], shape (capacity,), float64.
        radius: radii [m], shape (capacity,), float64; they differ when particles merge or split.
        flags: bit flags (see ``FLAG_*``), shape (capacity,), int32.
        level: resolution level (0 base, 1 merged once, ...), shape (capacity,), int8.
        cooldown: time left before the particle may merge or split again [s], shape (capacity,),
            float64.
        calm: how long the particle has been slower than ``SimParams.adaptive_merge_speed`` [s],
            shape (capacity,), float64 (counted by the adaptivity passes).
        surface: the surface offset of the particle's last classification (dimensionless, inf for
            an isolated particle or a flat neighbourhood, NaN if it was not examined), shape
            (capacity,), float64; derived data the adaptivity passes keep to reclassify only
            where something moved (not in :meth:`snapshot`).
        held_count: number of held contacts, shape (capacity,), int64 (see ``sim.kernels.held``).
        held_row: their partner rows, shape (capacity, HELD_SLOTS), int64.
        held_dist: their rest distances [m], shape (capacity, HELD_SLOTS), float64.
        held_wall: held distances to the walls x-, x+, y-, y+, the floor and the obstacles [m],
            shape (capacity, 6), float64; 0 (or anything up to the radius) means none.
        x_frame: positions at the start of the current frame [m], shape (capacity, 3), float64; the
            adaptivity passes seed their search at these places of the particles that moved.
        x_grains: positions at the HR grains' last update [m], shape (capacity, 3), float64.
        r_grains: radii at the HR grains' last update [m], shape (capacity,), float64. Together
            with ``x_grains``, the ball of radius ``FIELD_SUPPORT * r_grains`` around x_grains holds
            the field supports of every particle this row replaced since that update (merges and
            splits keep it so), which tells the grains' next update where the LR field may have changed.
        d_grains: the particles' motion since the HR grains' last update [m], shape (capacity, 3),
            float64: the sum of every frame's solver displacement, mass-weighted over merges and
            inherited by split children (the field a multi-frame grain update carries grains by).
        correction: scratch positions for the Jacobi double buffer [m], shape (capacity, 3), float64;
            the solver swaps it with ``x_prev`` / ``x_pred``, so hold no references to those.
    """

    FIELDS = ("x", "x_prev", "x_pred", "v", "v_held", "mass", "inv_mass", "radius", "flags", "level", "cooldown",
              "calm", "held_count", "held_row", "held_dist", "held_wall", "d_grains")

    def __init__(self, capacity: int) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ValueError(f"capacity must be a positive int, got {capacity!r}")
        capacity = int(capacity)
        self.capacity = capacity
        self.n = 0
        self.x = np.zeros((capacity, 3))
        self.x_prev = np.zeros((capacity, 3))
        self.x_pred = np.zeros((capacity, 3))
        self.v = np.zeros((capacity, 3))
        self.v_held = np.zeros((capacity, 3))
        self.mass = np.zeros(capacity)
        self.inv_mass = np.zeros(capacity)
        self.radius = np.zeros(capacity)
        self.flags = np.zeros(capacity, dtype=np.int32)
        self.level = np.zeros(capacity, dtype=np.int8)
        self.cooldown = np.zeros(capacity)
        self.calm = np.zeros(capacity)
        self.surface = np.full(capacity, np.nan)
        self.held_count = np.zeros(capacity, dtype=np.int64)
        self.held_row = np.zeros((capacity, HELD_SLOTS), dtype=np.int64)
        self.held_dist = np.zeros((capacity, HELD_SLOTS))
        self.held_wall = np.zeros((capacity, 6))
        self.x_frame = np.zeros((capacity, 3))
        self.x_grains = np.zeros((capacity, 3))
        self.r_grains = np.zeros(capacity)
        self.d_grains = np.zeros((capacity, 3))
        self.correction = np.zeros((capacity, 3))

    def add(self, x: np.ndarray, v: np.ndarray, mass: np.ndarray, radius: np.ndarray) -> None:
        """Append particles at positions ``x`` (k, 3) [m] with velocities ``v`` (k, 3) [m/s].

        Args:
            x: positions [m], shape (k, 3).
            v: velocities [m/s], shape (k, 3).
            mass: masses [kg], shape (k,), all positive.
            radius: radii [m], shape (k,), all positive.

        Raises:
            ValueError: on wrong shapes, non-finite or non-positive values, or a capacity overflow.
        """
        x = np.asarray(x, dtype=np.float64)
        k = x.shape[0] if x.ndim == 2 else -1
        v = np.asarray(v, dtype=np.float64)
        mass = np.asarray(mass, dtype=np.float64)
        radius = np.asarray(radius, dtype=np.float64)
        if x.shape != (k, 3) or v.shape != (k, 3) or mass.shape != (k,) or radius.shape != (k,):
            raise ValueError(
                "add() expects x (k, 3), v (k, 3), mass (k,), radius (k,); got "
                f"{x.shape}, {v.shape}, {mass.shape}, {radius.shape}"
            )
        for name, arr in (("x", x), ("v", v), ("mass", mass), ("radius", radius)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"add(): {name} contains non-finite values")
        if np.any(mass <= 0) or np.any(radius <= 0):
            raise ValueError("add(): mass and radius must be positive")
        if self.n + k > self.capacity:
            raise ValueError(f"add(): {self.n} + {k} particles exceed the capacity {self.capacity}")
        s = slice(self.n, self.n + k)
        self.x[s] = x
        self.x_prev[s] = x
        self.x_pred[s] = x
        self.v[s] = v
        self.v_held[s] = 0.0
        self.mass[s] = mass
        self.inv_mass[s] = 1.0 / mass
        self.radius[s] = radius
        self.flags[s] = 0
        self.level[s] = 0
        self.cooldown[s] = 0.0
        self.calm[s] = 0.0
        self.surface[s] = np.nan
        self.held_count[s] = 0
        self.held_wall[s] = 0.0
        self.x_grains[s] = x
        self.r_grains[s] = radius
        self.d_grains[s] = 0.0
        self.n += k

    def snapshot(self) -> dict[str, np.ndarray]:
        """Copies of the live rows of every field, plus ``n``, as plain numpy arrays."""
        out = {name: getattr(self, name)[: self.n].copy() for name in self.FIELDS}
        out["n"] = np.array(self.n, dtype=np.int64)
        return out

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        """Restore the state from :meth:`snapshot` output; raises ``ValueError`` if it does not fit."""
        if not isinstance(snap, dict) or "n" not in snap:
            raise ValueError("restore() expects the dict returned by snapshot()")
        n = int(np.asarray(snap["n"]))
        if not 0 <= n <= self.capacity:
            raise ValueError(f"restore(): n = {n} is outside [0, capacity = {self.capacity}]")
        checked = {}
        for name in self.FIELDS:
            if name not in snap:
                raise ValueError(f"restore(): missing field {name!r}")
            dst = getattr(self, name)
            src = np.asarray(snap[name])
            if src.shape != (n,) + dst.shape[1:] or src.dtype != dst.dtype:
                raise ValueError(
                    f"restore(): field {name!r} has shape {src.shape} dtype {src.dtype}, expected "
                    f"{(n,) + dst.shape[1:]} dtype {dst.dtype}"
                )
            if src.dtype.kind == "f" and not np.all(np.isfinite(src)):
                raise ValueError(f"restore(): field {name!r} contains non-finite values")
            checked[name] = src
        count, rows = checked["held_count"], checked["held_row"]
        used = np.arange(HELD_SLOTS)[None, :] < count[:, None]
        if np.any((count < 0) | (count > HELD_SLOTS)) or np.any(used & ((rows < 0) | (rows >= n))):
            raise ValueError(f"restore(): held contacts must name rows below n = {n}, at most {HELD_SLOTS} each")
        for name, src in checked.items():
            getattr(self, name)[:n] = src
        self.n = n


class LRView:
    """Read-only-by-convention views of the live LR particles of a :class:`ParticleState`.

    Attributes are views (no copies) of the first ``n`` rows: ``x`` (n, 3) [m], ``v`` (n, 3)
    [m/s], ``mass`` (n,) [kg], ``radius`` (n,) [m], ``level`` (n,) int8.
    """

    def __init__(self, state: ParticleState) -> None:
        self._s = state

    @property
    def n(self) -> int:
        """Number of live LR particles."""
        return self._s.n

    @property
    def x(self) -> np.ndarray:
        """Positions [m], shape (n, 3), float64."""
        return self._s.x[: self._s.n]

    @property
    def v(self) -> np.ndarray:
        """Velocities [m/s], shape (n, 3), float64."""
        return self._s.v[: self._s.n]

    @property
    def mass(self) -> np.ndarray:
        """Masses [kg], shape (n,), float64."""
        return self._s.mass[: self._s.n]

    @property
    def radius(self) -> np.ndarray:
        """Radii [m], shape (n,), float64."""
        return self._s.radius[: self._s.n]

    @property
    def level(self) -> np.ndarray:
        """Resolution levels, shape (n,), int8."""
        return self._s.level[: self._s.n]
