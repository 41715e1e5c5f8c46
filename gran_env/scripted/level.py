"""The levelling task's baseline: the bucket used as a dozer blade, in sweeps across and along the bin."""

from __future__ import annotations

import math
from typing import NamedTuple

import gymnasium as gym
import numpy as np


class Sweep(NamedTuple):
    """One blade pass: the bucket origin's start and end (x, y) [m] at a pitch [rad]."""

    start: tuple[float, float]
    end: tuple[float, float]
    pitch: float


class Leveler:
    """Grade ``GranEnv/Level``'s area with the bucket as a blade (spatial actions).

    It picks one sweep at a time (:meth:`choose`) from a set, the bucket level (pitch 0)
    throughout: across the bin (y) over two strips of the area, a side plate leading and the
    floor plate skimming, both ways; and along the bin in lanes toward the near wall (-x), the
    back plate leading. In every sweep the bucket's floor rides ``lift`` base radii above the
    target plane, so soil above it goes ahead of the blade and drops into the low ground on its
    way; between sweeps the bucket travels ``travel`` m above that.
    """

    push_speed = 0.8
    lift = 0.75
    travel = 0.06

    def __init__(self, env: gym.Env) -> None:
        self.env = env.unwrapped
        if self.env.config.action_mode != "spatial":
            raise ValueError("Leveler needs action_mode='spatial' (it moves the bucket across the bin)")
        self.reset()

    def reset(self) -> None:
        """Start a new episode at the first sweep."""
        self.phase = "rise"
        self.sweeps_done = 0
        self.current = None
        self.last = None
        self._plan = None  # the episode's sweeps and their footprints, made at its first action

    def _offsets(self, pitch: float):
        """The bucket's lowest point's (x, z) offset from its origin, and its x reach behind and ahead [m]."""
        length, _, height, t = self.env.layout.bucket
        c, s = math.cos(pitch), math.sin(pitch)
        corners = [(bx * c - bz * s, bx * s + bz * c) for bx in (-t, length) for bz in (-t, height)]
        low = min(corners, key=lambda p: (round(p[1], 9), p[0]))
        return low, min(p[0] for p in corners), max(p[0] for p in corners)

    def sweeps(self) -> list[Sweep]:
        """The candidate sweeps for this episode's graded area."""
        e = self.env
        lay, ws = e.layout, e.workspace
        length, width, _, t = lay.bucket
        half = width / 2 + t
        x0, x1, _, _ = e.task.episode["area"]
        y_lo, y_hi = ws.clearance + half + 0.005, lay.width - ws.clearance - half - 0.005
        strips = (x0 + t, max(x0 + t, x1 - length))
        across = [Sweep((x, a), (x, b), 0.0) for a, b in ((y_lo, y_hi), (y_hi, y_lo)) for x in strips]
        lanes = np.linspace(y_lo, y_hi, max(2, math.ceil((y_hi - y_lo) / (1.6 * half)) + 1))
        # along -x, the back plate leading: from the area's far end to its near end
        back_start = min(x1 - length, lay.bin_x[1] - ws.clearance - length - 0.005)
        back = [Sweep((back_start, y), (max(x0 + t, ws.clearance + t + 0.005), y), 0.0) for y in lanes]
        return across + back

    def _footprints(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per sweep: the graded cells the bucket passes in its first and second half, and the cells' order along it."""
        e = self.env
        length, width, _, t = e.layout.bucket
        half = width / 2 + t
        x, y = e.grid.centres
        area = e.task.cells
        out = []
        for sw in self.sweeps():
            (low_dx, _), rear, front = self._offsets(sw.pitch)
            (sx, sy), (ex, ey) = sw.start, sw.end
            xs = (min(sx, ex) + rear, max(sx, ex) + front)
            ys = (min(sy, ey) - half, max(sy, ey) + half)
            inside = area & (x >= xs[0]) & (x <= xs[1]) & (y >= ys[0]) & (y <= ys[1])
            # the share of the way along the sweep of each cell
            way = ((x - sx) * (ex - sx) + (y - sy) * (ey - sy)) / max((ex - sx) ** 2 + (ey - sy) ** 2, 1e-12)
            out.append((inside & (way < 0.5), inside & (way >= 0.5), np.argsort(way, axis=None, kind="stable")))
        return out

    def choose(self) -> int:
        """The sweep expected to lower the squared height error over the area the most.

        The estimate, from the heights against the target (privileged): cells above the target
        along the sweep are cut to it, and what is cut in its first half fills the cells below
        the target in its second half, in order along the way, until it is used up.
        """
        e = self.env
        err = (e.site_heights() - e.task.target_heights).astype(np.float64)
        cell = e.grid.cell_area
        best, best_gain = 0, -np.inf
        for k, (first, second, order) in enumerate(self._plan[1]):
            high = np.maximum(err[first | second], 0.0)
            gain = float(np.sum(high**2))
            volume = float(np.sum(np.maximum(err[first], 0.0))) * cell
            ahead = order[second.ravel()[order]]  # the second half's cells, in order along the sweep
            holes = -err.ravel()[ahead]
            need = np.maximum(holes, 0.0) * cell
            filled = np.clip(volume - (np.cumsum(need) - need), 0.0, need) / cell
            gain += float(np.sum(holes[holes > 0] ** 2 - (holes - filled)[holes > 0] ** 2))
            if gain > best_gain:
                best, best_gain = k, gain
        return best

    def act(self) -> np.ndarray:
        """The next action in [-1, 1]."""
        e = self.env
        b = e.sim.bucket
        x, y, z = b.position
        if self._plan is None:
            self._plan = (self.sweeps(), self._footprints())
        if self.current is None:
            self.current = self.choose()
        sweep = self._plan[0][self.current]
        (low_dx, low_dz), _, _ = self._offsets(sweep.pitch)
        z0, slope, x_mid = e.task.episode["plane"]
        ride = self.lift * e.sim.params.radius

        def toward(cur, goal, gain=6.0):
            return float(np.clip(gain * (goal - cur), -1.0, 1.0))

        def blade_z(at_x):  # the origin height that puts the lowest point on the plane plus the ride
            return z0 + slope * (at_x + low_dx - x_mid) + ride - low_dz

        (sx, sy), (ex, ey) = sweep.start, sweep.end
        travel_z = blade_z(x) + self.travel
        vx = vy = vz = 0.0
        rate = toward(b.pitch, sweep.pitch, 3.0)
        if self.phase == "rise":
            vz = toward(z, travel_z)
            if z > travel_z - 0.03:
                self.phase = "goto"
        elif self.phase == "goto":
            vx, vy, vz = toward(x, sx), toward(y, sy), toward(z, travel_z)
            if abs(x - sx) < 0.02 and abs(y - sy) < 0.02 and abs(b.pitch - sweep.pitch) < 0.05:
                self.phase = "lower"
        elif self.phase == "lower":
            vx, vy, vz = toward(x, sx), toward(y, sy), toward(z, blade_z(x))
            if z - blade_z(x) < 0.015:
                self.phase = "push"
                self.last = None
        elif self.phase == "push":
            dx, dy = ex - x, ey - y
            dist = math.hypot(dx, dy)
            speed = min(self.push_speed, 6.0 * dist)
            vx, vy = speed * dx / max(dist, 1e-9), speed * dy / max(dist, 1e-9)
            vz = toward(z, blade_z(x))
            stalled = self.last is not None and math.hypot(x - self.last[0], y - self.last[1]) < 1e-3
            self.last = (x, y)
            if dist < 0.01 or stalled:
                self.sweeps_done += 1
                self.current = None
                self.phase = "rise"
        return np.asarray([vx, vy, vz, rate], dtype=np.float32)
