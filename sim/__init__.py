"""Adaptive position-based granular-material simulator (numpy + numba, CPU only).

Public API: :class:`Simulator`, :class:`SimParams`, :class:`Bucket`, :mod:`sim.scenes`
(``sim.scenes.build``), :mod:`sim.site` (the excavation site's layout), :mod:`sim.rng_state`
(generator state as arrays) and :class:`SimulationError`.
"""

from sim import rng_state, scenes, site, upsample
from sim.bucket import Bucket
from sim.errors import SimulationError
from sim.params import SimParams
from sim.simulator import PHASES, Simulator

__all__ = ["PHASES", "Bucket", "SimParams", "SimulationError", "Simulator", "rng_state", "scenes", "site", "upsample"]
