"""Soil presets: the ranges an episode's friction, cohesion and density are drawn from.

Each preset gives the ranges of the soil's static friction coefficient mu_s = tan(phi) (phi the
friction angle), its cohesion c [Pa] and its particles' density [kg/m^3] (the bulk density of the
bed is about 0.6 times that), and the solver passes its simulation needs per substep, for each
solver (``ExcavationConfig.solver``): a cohesive bed's load runs through its bonds to the floor
and walls over many particles, and with the passes of the dry soils the face of a cut creeps
(see docs/tasks.md#soils). Gauss-Seidel passes carry a correction across the packing in place,
so it needs fewer of them. The counts are per substep of the env's default frame (1/30 s in 4
substeps).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Soil:
    """Ranges of one soil's parameters, drawn uniformly per episode."""

    friction_range: tuple[float, float]
    """Static friction coefficient mu_s (kinetic: times ``KINETIC_FRICTION_RATIO``)."""
    cohesion_range: tuple[float, float]
    """Cohesion c [Pa] (``sim.SimParams.cohesion``)."""
    density_range: tuple[float, float]
    """Particle density [kg/m^3]."""
    jacobi_iterations: int
    """Jacobi passes per substep (``sim.SimParams.iterations`` with ``solver="jacobi"``)."""
    gauss_seidel_iterations: int
    """Gauss-Seidel passes per substep (with ``solver="gauss_seidel"``)."""

    def iterations(self, solver: str) -> int:
        """The passes per substep with ``solver`` (a value of ``sim.SimParams.solver``)."""
        return self.gauss_seidel_iterations if solver == "gauss_seidel" else self.jacobi_iterations


#: The presets by name (``ExcavationConfig.soil``); docs/tasks.md#soils gives the sources.
SOILS: dict[str, Soil] = {
    # cohesionless sand, friction angle 31-42 deg
    "dry_sand": Soil((0.6, 0.9), (0.0, 0.0), (1400.0, 1900.0), 6, 4),
    # capillary (apparent) cohesion of a few kPa, the friction of the dry sand
    "moist_sand": Soil((0.6, 0.9), (2.0e3, 5.0e3), (1500.0, 2000.0), 18, 8),
    # soft to firm clay: low friction angle (22-29 deg), cohesion 10-25 kPa
    "clay": Soil((0.4, 0.55), (10.0e3, 25.0e3), (1600.0, 2000.0), 18, 8),
    # angular gravel: friction angle 38-48 deg, no cohesion, denser grains
    "gravel": Soil((0.8, 1.1), (0.0, 0.0), (1700.0, 2200.0), 6, 4),
}
