"""Adaptive position-based granular-material simulator (numpy + numba, CPU only).

Public API: :class:`Simulator`, :class:`SimParams`, :class:`Bucket`, :mod:`sim.scenes`
(``sim.scenes.build``) and :class:`SimulationError`.
"""

from sim import scenes, upsample  # noqa: E402  (needs Simulator)
from sim.bucket import Bucket
from sim.errors import SimulationError
from sim.params import SimParams
from sim.simulator import PHASES, Simulator

__all__ = ["PHASES", "Bucket", "SimParams", "SimulationError", "Simulator", "scenes", "upsample"]
