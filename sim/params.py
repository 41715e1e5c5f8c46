"""Validated, immutable simulation parameters (:class:`SimParams`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np


def _range(lo: float, hi: float, *, lo_open: bool = False, integer: bool = False) -> dict:
    return {"lo": lo, "hi": hi, "lo_open": lo_open, "integer": integer}


def bounded_float(default: float, lo: float, hi: float, *, lo_open: bool = False):
    """A dataclass field of a number in [lo, hi] (``lo_open``: (lo, hi]), checked by :func:`validate_fields`."""
    return field(default=default, metadata=_range(lo, hi, lo_open=lo_open))


def bounded_int(default: int, lo: int, hi: int):
    """A dataclass field of an int in [lo, hi], checked by :func:`validate_fields`."""
    return field(default=default, metadata=_range(lo, hi, integer=True))


def validate_fields(obj) -> None:
    """Check every dataclass field of ``obj`` against the type and range stored in its metadata.

    An integer field takes an ``int`` or a numpy integer scalar; a number field takes an
    ``int``, a ``float`` or a numpy integer or floating scalar (``bool`` is neither). A numpy
    scalar is stored as the equal python ``int`` or ``float`` (``obj`` may be frozen).

    Raises:
        ValueError: a field has the wrong type (naming field, value, its type and the expected
            type) or is outside its allowed range (naming field, value and range).
    """
    for f in dataclasses.fields(obj):
        spec = f.metadata
        if "lo" not in spec:
            continue
        value = getattr(obj, f.name)
        integral = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
        if spec["integer"]:
            if not integral:
                raise ValueError(
                    f"{type(obj).__name__}.{f.name} = {value!r} ({type(value).__name__}); expected an int"
                )
        elif not (integral or isinstance(value, (float, np.floating))):
            raise ValueError(
                f"{type(obj).__name__}.{f.name} = {value!r} ({type(value).__name__}); expected a number (int or float)"
            )
        if isinstance(value, np.generic):
            value = value.item()
            object.__setattr__(obj, f.name, value)
        lo, hi = spec["lo"], spec["hi"]
        bracket = "(" if spec["lo_open"] else "["
        if not math.isfinite(value):
            raise ValueError(f"{type(obj).__name__}.{f.name} = {value!r} is not finite; allowed {bracket}{lo}, {hi}]")
        below = value <= lo if spec["lo_open"] else value < lo
        if below or value > hi:
            raise ValueError(
                f"{type(obj).__name__}.{f.name} = {value!r} is out of range; allowed {bracket}{lo}, {hi}]"
            )


#: The values of :attr:`SimParams.solver`.
SOLVERS = ("jacobi", "gauss_seidel")


@dataclass(frozen=True)
class SimParams:
    """Parameters of the low-resolution (LR) position-based granular solver.

    All quantities are SI. Create with keyword arguments; every value is validated at
    construction and a bad one raises ``ValueError`` naming the field, the value and the range
    or the expected type. Numbers may be numpy scalars; they are stored as python ``int`` /
    ``float`` (see :func:`validate_fields`).
    Use :func:`dataclasses.replace` to derive a modified copy.
    """

    # --- time stepping -------------------------------------------------------------------
    frame_dt: float = bounded_float(1.0 / 60.0, 0.0, 0.1, lo_open=True)
    """Duration of one :meth:`Simulator.step` frame [s]."""
    substeps: int = bounded_int(4, 1, 64)
    """PBD substeps per frame; each substep lasts ``frame_dt / substeps``."""
    iterations: int = bounded_int(4, 1, 64)
    """Jacobi constraint iterations per substep."""
    stabilization_iterations: int = bounded_int(0, 0, 16)
    """Contact-only pre-stabilization iterations per substep (move start and predicted positions)."""
    shock_propagation: float = bounded_float(0.0, 0.0, 10.0)
    """Shock propagation k (dimensionless): in a particle contact, each partner's share of the
    correction is weighted by its inverse mass times exp(k h / d), h its height over the floor at
    the substep's start and d a base diameter, so a particle yields to the one below it and a
    resting pile holds sooner (FleX's aid for stacks). Moves no centre of mass apart from the
    solve's split; 0: shares by inverse mass alone."""
    relaxation: float = bounded_float(1.8, 0.0, 2.0, lo_open=True)
    """Over-relaxation factor applied to the averaged Jacobi correction (dimensionless)."""
    solver: str = field(default="jacobi")
    """How a substep's passes run: ``"jacobi"`` (each particle corrected from its partners' positions
    of the last pass, the paper's) or ``"gauss_seidel"`` (in place, slab by slab, race-free:
    :mod:`sim.kernels.sweep`; converges in fewer ``iterations``)."""
    gravity: float = bounded_float(9.81, 0.0, 100.0)
    """Gravitational acceleration along -z [m/s^2]."""
    damping: float = bounded_float(0.0, 0.0, 100.0)
    """Linear velocity damping rate [1/s]; 0 disables it."""
    max_speed: float = bounded_float(20.0, 0.0, 1000.0, lo_open=True)
    """Speeds are clamped to this value after each substep [m/s]."""
    sleep_speed: float = bounded_float(0.02, 0.0, 1.0)
    """Particles slower than this after a substep do not move (they sleep) [m/s]; see
    :func:`sim.kernels.pbd.update_velocities`."""
    rest_tolerance: float = bounded_float(1e-3, 0.0, 1.0)
    """A sleeping particle whose held velocity changes by at most this in a substep rests [m/s];
    a resting particle all of whose contact partners rest sits the next substep out (frozen, see
    :func:`sim.kernels.pbd.mark_frozen`). 0: nothing rests or freezes."""

    # --- material --------------------------------------------------------------------------
    radius: float = bounded_float(0.025, 0.0, 1.0, lo_open=True)
    """Base LR particle radius r0 [m]."""
    density: float = bounded_float(1600.0, 0.0, 1e5, lo_open=True)
    """Mass density of an LR particle's sphere [kg/m^3]; base mass = density * 4/3 pi r0^3."""
    friction_static: float = bounded_float(0.8, 0.0, 5.0)
    """Particle-particle static friction coefficient mu_s (dimensionless)."""
    friction_kinetic: float = bounded_float(0.6, 0.0, 5.0)
    """Particle-particle kinetic friction coefficient mu_k (dimensionless), at most mu_s."""
    boundary_friction_static: float = bounded_float(1.0, 0.0, 5.0)
    """Static friction against the floor, container walls and static obstacles."""
    boundary_friction_kinetic: float = bounded_float(0.8, 0.0, 5.0)
    """Kinetic friction against the floor, container walls and static obstacles, at most static."""
    bucket_friction_static: float = bounded_float(0.6, 0.0, 5.0)
    """Static friction against the bucket plates."""
    bucket_friction_kinetic: float = bounded_float(0.5, 0.0, 5.0)
    """Kinetic friction against the bucket plates, at most static."""
    cohesion: float = bounded_float(0.0, 0.0, 1e6)
    """Soil cohesion c [Pa]; 0 for dry sand. Two particles that touch at the start of a substep
    are bonded: pulled back to contact while within ``cohesion_gap`` of it, by at most the bond's
    tensile strength c * (r_i + r_j)^2 [N]; a pair pulled apart beyond the gap is no longer bonded."""
    cohesion_gap: float = bounded_float(0.2, 0.0, 4.0)
    """Reach of a bond beyond contact, as a multiple of ``radius``, at most ``neighbor_margin``: a
    pair that touched stays in the contact lists while it is less than the margin apart."""

    # --- neighbour search ------------------------------------------------------------------
    neighbor_margin: float = bounded_float(0.4, 0.0, 4.0)
    """Extra search distance beyond contact, as a multiple of ``radius`` (dimensionless)."""
    max_neighbors: int = bounded_int(40, 8, 256)
    """Capacity of each particle's neighbour list, at least (adaptive mode sizes the lists for its largest
    particle, ``sim.solver.list_capacity``); overflow raises ``SimulationError``."""

    # --- adaptivity ---------------------------------------------------------------------------
    adaptive: bool = field(default=False)
    """Merge interior LR particles and split boundary ones (fixed mode if False)."""
    adaptive_max_mass: float = bounded_float(16.0, 1.0, 64.0)
    """Largest merged mass, in base masses (dimensionless); each merge level doubles the mass, so 2
    allows one level (the paper's) and 16 four."""
    adaptive_split_offset: float = bounded_float(0.22, 0.0, 1.0)
    """A particle whose neighbours' solid-angle-weighted mean direction is longer than this is
    boundary (split): 0 when material surrounds it, about 0.3 on a flat free surface (see
    :func:`sim.kernels.adaptivity.classify`)."""
    adaptive_surface_depth: float = bounded_float(4.0, 0.0, 1e3)
    """The offset test applies only to particles whose top is within this many base radii of the
    top of the material above them; deeper ones are not near the free surface."""
    adaptive_merge_offset: float = bounded_float(0.15, 0.0, 1.0)
    """Only particles whose neighbours' mean direction (as above) is shorter than this merge."""
    adaptive_planar_ratio: float = bounded_float(0.08, 0.0, 1.0)
    """Neighbourhoods flatter than this eigenvalue ratio are thin layers (boundary)."""
    adaptive_isolated: int = bounded_int(3, 0, 100)
    """Particles with at most this many neighbours (within 3 base radii) are isolated (boundary)."""
    adaptive_merge_speed: float = bounded_float(0.05, 0.0, 10.0)
    """Only particles slower than this, pairs whose velocities differ less, merge [m/s]."""
    adaptive_bucket_reach: float = bounded_float(3.0, 0.0, 100.0)
    """Particles within this many base radii of the bucket, plus the distance the bucket moves
    until the next pass, are boundary (dimensionless)."""
    adaptive_merge_room: float = bounded_float(0.0, 0.0, 1e3)
    """If positive, a pair merges only if the merged sphere overlaps every other neighbour of
    the pair by at most this many base radii (0: no limit)."""
    adaptive_grade: float = bounded_float(0.0, 0.0, 64.0)
    """If positive, a pair merges only if its merged mass is at most this many times that of every
    particle touching either (dimensionless; 0: no limit): much finer particles beside a merged
    one could drop through the gaps between it and its neighbours."""
    adaptive_calm_time: float = bounded_float(0.2, 0.0, 100.0)
    """Only particles slower than ``adaptive_merge_speed`` for this long merge [s]: sand that has
    just stopped (a column about to collapse, a heap still settling) is left alone."""
    adaptive_cooldown: float = bounded_float(0.3, 0.0, 100.0)
    """Time a merged particle must wait before it can split, and a split child before it can
    merge [s] (the change back; a merged particle can merge again at the next pass, so a resting
    interior reaches the largest mass within a few passes)."""
    adaptive_settle_reach: float = bounded_float(10.0, 0.0, 1e3)
    """During the frame after a pass, particles within about this many base radii of a changed
    particle gain no kinetic energy in a substep (they move, but keep the smaller of their old
    and new velocities): the packing settles into the change without velocity, the paper's
    energy-neutral step (see ``sim.kernels.pbd.update_velocities``); 0 for only the particles
    sharing an adaptivity grid cell with a change."""
    adaptive_interval: int = bounded_int(4, 1, 60)
    """Frames from one adaptivity pass to the next (a pass runs after each frame whose number is
    divisible by it): a pass costs more than a frame, and the packing changes little in between."""

    # --- high-resolution grains --------------------------------------------------------------
    hr_per_lr: int = bounded_int(20, 0, 64)
    """HR grains sampled per LR particle when a scene is built; 0 builds no grains."""

    def __post_init__(self) -> None:
        validate_fields(self)
        if isinstance(self.adaptive, np.bool_):
            object.__setattr__(self, "adaptive", bool(self.adaptive))
        if not isinstance(self.adaptive, bool):
            raise ValueError(
                f"SimParams.adaptive = {self.adaptive!r} ({type(self.adaptive).__name__}); expected a bool"
            )
        if self.solver not in SOLVERS:
            raise ValueError(f"SimParams.solver = {self.solver!r}; allowed {', '.join(map(repr, SOLVERS))}")
        if self.adaptive_merge_offset > self.adaptive_split_offset:
            raise ValueError(
                f"SimParams.adaptive_merge_offset = {self.adaptive_merge_offset!r} is out of range; "
                f"allowed [0, adaptive_split_offset = {self.adaptive_split_offset!r}]"
            )
        if self.cohesion_gap > self.neighbor_margin:
            raise ValueError(
                f"SimParams.cohesion_gap = {self.cohesion_gap!r} is out of range; "
                f"allowed [0, neighbor_margin = {self.neighbor_margin!r}] (a bond is kept only while the contact "
                "lists hold its pair)"
            )
        for kind in ("", "boundary_", "bucket_"):
            mu_s = getattr(self, f"{kind}friction_static")
            mu_k = getattr(self, f"{kind}friction_kinetic")
            if mu_k > mu_s:
                raise ValueError(
                    f"SimParams.{kind}friction_kinetic = {mu_k!r} is out of range; "
                    f"allowed [0, {kind}friction_static = {mu_s!r}]"
                )

    @property
    def dt(self) -> float:
        """Substep duration [s]."""
        return self.frame_dt / self.substeps

    @property
    def base_mass(self) -> float:
        """Mass of a base-resolution LR particle [kg]."""
        return self.density * 4.0 / 3.0 * math.pi * self.radius**3

    @property
    def max_radius(self) -> float:
        """Largest LR radius that can occur [m]: ``radius`` scaled to ``adaptive_max_mass`` if adaptive."""
        return self.radius * (self.adaptive_max_mass if self.adaptive else 1.0) ** (1.0 / 3.0)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of all parameters."""
        return tuple(f.name for f in dataclasses.fields(cls))
