"""The dump task's baseline: the heuristic dig-and-dump controller.

It reads the bucket pose and load from the env (privileged state, as a baseline may) and loops
through phases: go to the dig start, lower the tilted bucket into the soil, drag it through
the bed, curl it, lift it over the divider while travelling to the dump zone, tip it out, and
go back.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class ScriptedExcavator:
    """Dig-and-dump state machine for ``GranEnv/Excavate`` (planar or spatial actions).

    Subclasses dig elsewhere by overriding :meth:`_targets`; ``dig_pitch`` is the pitch the
    bucket is lowered at, ``drag_pitch`` the one it drags at [rad].
    """

    dig_pitch = -0.45
    drag_pitch = -0.2

    def __init__(self, env: gym.Env) -> None:
        self.env = env.unwrapped
        self.reset()

    def reset(self) -> None:
        """Start a new episode at the first phase."""
        self.phase = "approach"
        self.cycle = 0
        self.wait = 0
        self.last_z = None
        self.last_x = None

    def _targets(self):
        """(dig x, dig z, lift z, dump x, lane y, drag end x) of the bucket origin [m] for this cycle."""
        e = self.env
        lay = e.layout
        length, _, height, _ = lay.bucket
        x0, x1 = lay.bin_x
        lanes = (0.5, 0.3, 0.7)
        y = lanes[self.cycle % len(lanes)] * lay.width
        dig_x = x0 + 0.08 * (x1 - x0) + e.workspace.clearance
        dig_z = 0.25 * lay.bed_depth - 0.03 * self.cycle
        lift_z = lay.divider_height + e.workspace.clearance + 0.04 + length * 0.6
        dump_x = 0.5 * (lay.zone_x[0] + lay.zone_x[1]) - 0.5 * length
        return dig_x, dig_z, lift_z, dump_x, y, x1 - length - 2 * e.workspace.clearance

    def act(self) -> np.ndarray:
        """The next action in [-1, 1]."""
        e = self.env
        b = e.sim.bucket
        cfg = e.config
        x, y, z = b.position
        pitch = b.pitch
        dig_x, dig_z, lift_z, dump_x, lane_y, drag_end = self._targets()
        load = e.measurements["mass_in_bucket"] / e.task.nominal_load
        vx = vy = vz = rate = 0.0

        def toward(cur, goal, gain=6.0):
            return float(np.clip(gain * (goal - cur), -1.0, 1.0))

        # blocked / stalled: no descent / advance since the last step of this phase
        lowering, dragging = self.phase == "lower", self.phase == "drag"
        if self.phase == "approach":  # above the dig start, tipped, at the lane
            vx, vy = toward(x, dig_x), toward(y, lane_y)
            vz = toward(z, lift_z)
            rate = toward(pitch, self.dig_pitch, 3.0)
            lane_ok = abs(y - lane_y) < 0.02 or cfg.action_mode != "spatial"
            if abs(x - dig_x) < 0.02 and abs(pitch - self.dig_pitch) < 0.05 and lane_ok:
                self.phase = "lower"
        elif self.phase == "lower":
            vz = toward(z, dig_z)
            vx = toward(x, dig_x)
            blocked = self.last_z is not None and self.last_z - z < 1e-3
            if z - dig_z < 0.015 or blocked:
                self.phase = "drag"
        elif self.phase == "drag":
            vx = 0.7
            vz = toward(z, dig_z)
            rate = toward(pitch, self.drag_pitch, 1.0)
            stalled = self.last_x is not None and x - self.last_x < 1e-4  # held back by the workspace
            if x > drag_end or load > 1.2 or stalled:
                self.phase = "curl"
        elif self.phase == "curl":
            rate = 1.0
            vz = 0.3
            if pitch > 0.6:
                self.phase = "carry"
        elif self.phase == "carry":  # lift and travel at once; the workspace holds x back near the wall
            vx = toward(x, dump_x)
            vz = toward(z, lift_z)
            rate = toward(pitch, 0.6, 3.0)
            if abs(x - dump_x) < 0.03 and z > lift_z - 0.03:
                self.phase = "dump"
        elif self.phase == "dump":
            rate = -1.0
            if pitch < -1.2:
                self.wait += 1
                if self.wait > 3:
                    self.wait = 0
                    self.phase = "back"
        elif self.phase == "back":  # level the bucket while travelling back
            rate = toward(pitch, self.dig_pitch, 3.0)
            vz = toward(z, lift_z)
            vx = toward(x, dig_x) if pitch > -0.8 else 0.0
            if pitch > -0.8:
                self.cycle += 1
                self.phase = "approach"
        self.last_z = z if self.phase == "lower" and lowering else None
        self.last_x = x if self.phase == "drag" and dragging else None
        a = [vx, vy, vz, rate] if cfg.action_mode == "spatial" else [vx, vz, rate]
        return np.asarray(a, dtype=np.float32)

