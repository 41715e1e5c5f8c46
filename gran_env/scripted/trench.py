"""The trench task's baseline: the dig-and-dump controller cutting along the trench's footprint."""

from __future__ import annotations

import math

import numpy as np

from gran_env.scripted.dump import ScriptedExcavator


class TrenchExcavator(ScriptedExcavator):
    """Dig the trench in passes along its footprint and dump the spoil in the zone (``GranEnv/Trench``).

    Every cycle lowers the bucket, nearly level, with its cutting edge half a radius before the
    trench's near end to the target floor (later cycles, which clean up, half a radius above it) and drags it
    along the centre line until the edge is a quarter radius past the far end; then it lifts the
    load over the divider and tips it out. A new cycle starts only while more than 5 % of the
    footprint stands over one radius above the floor or over 10 % of the trench's soil is in it;
    otherwise the bucket waits over the zone.
    """

    dig_pitch = -0.2
    drag_pitch = -0.2

    def _targets(self):
        e = self.env
        lay = e.layout
        length, _, height, t = lay.bucket
        x0, x1, y0, y1 = e.task.episode["footprint"]
        floor = float(e.task.episode["floor"])
        p = self.drag_pitch
        # the cutting edge (the floor plate's front, outer side) relative to the origin
        edge_dx = length * math.cos(p) + t * math.sin(p)
        edge_dz = length * math.sin(p) - t * math.cos(p)
        r = e.sim.params.radius
        dig_z = floor - edge_dz + (0.6 if self.cycle else 0.25) * r
        lift_z = lay.divider_height + e.workspace.clearance + 0.04 + length * 0.6
        dump_x = 0.5 * (lay.zone_x[0] + lay.zone_x[1]) - 0.5 * length
        return x0 - 0.5 * r - edge_dx, dig_z, lift_z, dump_x, 0.5 * (y0 + y1), x1 + 0.25 * r - edge_dx

    def _work_left(self) -> bool:
        e = self.env
        high = e.site_heights()[e.task.cells] - float(e.task.episode["floor"]) > e.sim.params.radius
        left = e.measurements["trench_mass"] > 0.1 * float(e.task.episode["trench_mass_at_reset"])
        return bool(np.mean(high) > 0.05 or left)

    def act(self) -> np.ndarray:
        """The next action in [-1, 1]; none while the trench needs no more cycles."""
        if self.phase == "approach" and self.cycle > 0 and not self._work_left():
            return np.zeros(self.env.action_space.shape, dtype=np.float32)
        return super().act()
