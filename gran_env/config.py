"""Typed, validated configuration of the excavation environments, with named presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from gran_env.soils import SOILS
from sim.params import SOLVERS, SimParams, bounded_float, bounded_int, validate_fields

#: The soil's kinetic friction coefficient as a fraction of its static one.
KINETIC_FRICTION_RATIO = 0.75

#: The text fields of :class:`ExcavationConfig` and their allowed values.
_CHOICES = {"action_mode": ("planar", "spatial"), "heightmap_format": ("uint8", "float32"),
            "grain_update": ("frame", "step"), "task": ("dump", "trench", "level"), "solver": SOLVERS,
            "soil": tuple(SOILS)}  # fmt: skip

#: The soil range fields of :class:`ExcavationConfig` and the bounds of their values.
_RANGES = (("friction_range", 0.1, 2.0), ("cohesion_range", 0.0, 1e6), ("density_range", 100.0, 1e4))

PRESETS: dict[str, dict] = {
    # small and quick: for training (about 1,000 LR particles, 8 HR grains each)
    "fast": {},
    # the paper's excavator demo scale: 5,760 LR particles and 115,200 HR grains, adaptive (merged
    # interior particles make its deep bed faster while the bucket digs; docs/performance.md)
    "paper": {"scale": 1.0, "hr_per_lr": 20, "adaptive": True},
}


@dataclass(frozen=True)
class ExcavationConfig:
    """Configuration of :class:`gran_env.excavation_env.ExcavationEnv`.

    Lengths in metres, times in seconds, masses in kilograms. Every value is validated at
    construction; a bad value raises ``ValueError`` naming the field, the value and the range
    or the expected type. Numbers may be numpy scalars (``np.int64(64)``); they are stored as
    python ``int`` / ``float`` (see :func:`sim.params.validate_fields`).
    Unknown keys given to :meth:`from_dict` raise ``ValueError`` listing the valid ones.
    """

    # --- task ------------------------------------------------------------------------------------
    task: Literal["dump", "trench", "level"] = "dump"
    """The job (:data:`gran_env.tasks.TASKS`): ``dump`` soil into the zone, dig a ``trench``, ``level`` the bed."""
    observe_target: bool = False
    """Add the task's target height field to the heightmap observation as a second channel."""

    # --- site ---------------------------------------------------------------------------------
    scale: float = bounded_float(0.17, 0.01, 1.0)
    """Particle-count factor of the site: 1.0 is the paper's 5,760-particle excavator bed."""
    hr_per_lr: int = bounded_int(8, 1, 64)
    """HR grains per LR particle (the heightmap is built from them)."""
    adaptive: bool = field(default=False)
    """Run the simulator in adaptive (merge / split) mode (the ``paper`` preset does)."""
    adaptive_max_mass: float = bounded_float(16.0, 1.0, 64.0)
    """Heaviest merged LR particle, in base masses (``SimParams.adaptive_max_mass``)."""
    grain_update: Literal["frame", "step"] = "frame"
    """When the HR grains advance: after every simulator frame (``frame``, as in the paper), or once
    per env step over all its frames (``step``: one part per frame through the LR particles'
    mean velocities over the step, the bucket's noted path; see docs/performance.md for its
    speed and its heightmap error)."""
    mound_height: float = bounded_float(0.3, 0.0, 1.0)
    """Largest mound height as a fraction of the mean bed depth (random per episode)."""
    soil: Literal["dry_sand", "moist_sand", "clay", "gravel"] = "dry_sand"
    """The soil preset (:data:`gran_env.soils.SOILS`): the ranges below, and its solver iterations."""
    friction_range: tuple[float, float] | None = None
    """Range of the soil's static friction coefficient drawn per episode (kinetic: times
    ``KINETIC_FRICTION_RATIO``); ``None``: the soil's."""
    cohesion_range: tuple[float, float] | None = None
    """Range of the soil's cohesion drawn per episode [Pa]; ``None``: the soil's."""
    density_range: tuple[float, float] | None = None
    """Range of the soil's particle density drawn per episode [kg/m^3]; ``None``: the soil's."""

    # --- control -------------------------------------------------------------------------------
    action_mode: Literal["planar", "spatial"] = "planar"
    """``planar``: (vx, vz, pitch rate); ``spatial`` adds lateral vy: (vx, vy, vz, pitch rate)."""
    control_dt: float = bounded_float(0.1, 0.01, 1.0)
    """Simulated time per env step [s]."""
    frame_dt: float = bounded_float(1.0 / 30.0, 0.001, 0.05)
    """Simulator frame [s]; ``control_dt`` is rounded to whole frames."""
    substeps: int = bounded_int(4, 1, 16)
    """PBD substeps per frame."""
    solver: Literal["jacobi", "gauss_seidel"] = "gauss_seidel"
    """How a substep's passes run (``SimParams.solver``): ``gauss_seidel`` (in place, slab by slab;
    the soil's Gauss-Seidel passes) or ``jacobi`` (the paper's; the soil's Jacobi passes, more;
    see docs/performance.md#the-environment for their speeds)."""
    sleep_speed: float = bounded_float(0.02, 0.0, 1.0)
    """LR particles slower than this after a substep sleep [m/s] (``SimParams.sleep_speed``)."""
    shock_propagation: float = bounded_float(0.0, 0.0, 10.0)
    """Shock propagation k of the solve (``SimParams.shock_propagation``): a resting bed holds sooner."""
    max_speed: float = bounded_float(0.6, 0.01, 1.0)
    """Bucket speed at action magnitude 1 [m/s] (at most 1 m/s, the solver's tested limit)."""
    max_pitch_rate: float = bounded_float(1.2, 0.01, 5.0)
    """Bucket pitch rate at action magnitude 1 [rad/s]."""

    # --- observation ---------------------------------------------------------------------------
    heightmap_size: int = bounded_int(64, 36, 256)
    """Heightmap side H = W in cells."""
    observe_force: bool = False
    """Add the force and torque of the soil on the bucket (the step's mean, scaled) to the bucket vector."""
    heightmap_format: Literal["uint8", "float32"] = "uint8"
    """``uint8``: a (1, H, W) image over [0, ``max_height``]; ``float32``: a flat (H * W,) vector [m]."""

    # --- reward ------------------------------------------------------------------------------------
    target_loads: float = bounded_float(2.0, 0.05, 20.0)
    """Dump task: success when the dumped mass reaches this many nominal bucket loads."""
    dump_weight: float = bounded_float(10.0, 0.0, 1e3)
    """Reward per target of mass newly dumped in the zone."""
    carry_weight: float = bounded_float(2.0, 0.0, 1e3)
    """Reward per target of change in the mass carried in the bucket (shaping)."""
    spill_weight: float = bounded_float(5.0, 0.0, 1e3)
    """Penalty per target of mass newly spilled (outside bin, bucket and zone; level task: per nominal load
    carried out of the bin)."""
    effort_weight: float = bounded_float(0.01, 0.0, 1e3)
    """Penalty per step for the mean squared action."""
    success_bonus: float = bounded_float(10.0, 0.0, 1e4)
    """Reward on the step the target is reached."""
    error_weight: float = bounded_float(10.0, 0.0, 1e3)
    """Trench and level tasks: reward per unit decrease of the task's error (1 at reset, 0 when done)."""
    progress_weight: float = bounded_float(5.0, 0.0, 1e3)
    """Potential-based shaping (0 = off): reward per target of change in load * progress, where
    progress in [0, 1] rises with the bucket's height over the divider and its way to the zone.
    It pays for carrying a load toward the zone, which the dump reward pays only once it is tipped."""

    # --- runtime ---------------------------------------------------------------------------------
    report_timings: bool = False
    """Put the wall time of each step per phase [ms] in the step's ``info["timings_ms"]`` (keys:
    :data:`gran_env.excavation_env.STEP_PHASES`). Off by default: the times are measurements, so
    with it on ``info`` is no longer a function of seed and actions."""
    num_threads: int = bounded_int(0, 0, 256)
    """Numba threads (0 keeps the current setting); one per worker in vector envs. Applied at every
    ``reset`` and ``step`` in the thread that calls them (numba's count is per thread), never at
    construction, so a forked vector-env worker starts its own thread pool."""

    def __post_init__(self) -> None:
        validate_fields(self)
        for name in ("adaptive", "observe_target", "observe_force", "report_timings"):
            value = getattr(self, name)
            if isinstance(value, np.bool_):
                object.__setattr__(self, name, bool(value))
            elif not isinstance(value, bool):
                raise ValueError(f"ExcavationConfig.{name} = {value!r} ({type(value).__name__}); expected a bool")
        for name, allowed in _CHOICES.items():
            value = getattr(self, name)
            if value not in allowed:
                raise ValueError(f"ExcavationConfig.{name} = {value!r}; allowed {', '.join(map(repr, allowed))}")
        for name, lo, hi in _RANGES:
            value = getattr(self, name)
            if value is None:
                continue
            if (
                not isinstance(value, (tuple, list))
                or len(value) != 2
                or not all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
                           for v in value)
                or not lo <= value[0] <= value[1] <= hi
            ):
                raise ValueError(
                    f"ExcavationConfig.{name} = {value!r}; expected (low, high) with {lo} <= low <= high <= {hi}"
                )
            object.__setattr__(self, name, (float(value[0]), float(value[1])))
        if round(self.control_dt / self.frame_dt) < 1:
            raise ValueError(f"ExcavationConfig.control_dt = {self.control_dt} is shorter than frame_dt")

    def soil_ranges(self) -> dict[str, tuple[float, float]]:
        """The friction, cohesion [Pa] and density [kg/m^3] ranges of an episode: given ones, else the soil's."""
        soil = SOILS[self.soil]
        return {name: getattr(self, name) or getattr(soil, name) for name, _, _ in _RANGES}

    @property
    def frames_per_step(self) -> int:
        """Simulator frames per env step."""
        return max(1, round(self.control_dt / self.frame_dt))

    def sim_params(self, friction_static: float, density: float, cohesion: float = 0.0) -> SimParams:
        """Simulator parameters of an episode whose soil has this static friction, density [kg/m^3] and cohesion [Pa].

        Raises:
            TypeError, ValueError: a value :class:`~sim.SimParams` rejects.
        """
        return SimParams(frame_dt=self.frame_dt, substeps=self.substeps, sleep_speed=self.sleep_speed,
                         shock_propagation=self.shock_propagation, friction_static=friction_static,
                         friction_kinetic=KINETIC_FRICTION_RATIO * friction_static, density=density,
                         cohesion=cohesion, solver=self.solver, iterations=SOILS[self.soil].iterations(self.solver),
                         adaptive=self.adaptive,
                         adaptive_max_mass=self.adaptive_max_mass)  # fmt: skip

    @classmethod
    def from_dict(cls, values: dict | None = None, preset: str | None = None) -> ExcavationConfig:
        """Build from a preset name and a dict of overrides; unknown keys raise ``ValueError``."""
        merged = {}
        if preset is not None:
            if preset not in PRESETS:
                raise ValueError(f"unknown preset {preset!r}; valid presets: {', '.join(PRESETS)}")
            merged.update(PRESETS[preset])
        values = dict(values or {})
        valid = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - valid)
        if unknown:
            raise ValueError(f"unknown config key(s) {unknown}; valid keys: {', '.join(sorted(valid))}")
        merged.update(values)
        return cls(**merged)
