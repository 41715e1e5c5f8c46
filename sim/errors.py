"""Exceptions raised by the simulator."""


class SimulationError(RuntimeError):
    """The simulation cannot continue: non-finite state, a full neighbour list or full capacity."""
