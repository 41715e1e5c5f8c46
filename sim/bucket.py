"""Kinematic excavator bucket: an open box of thin plates, posed by a position and a pitch angle."""

from __future__ import annotations

import math

import numpy as np

from sim.kernels.geometry import substep_poses


def pitch_rotation(pitch: float, out: np.ndarray | None = None) -> np.ndarray:
    """Rotation (3, 3) taking the bucket's body frame to the world for a pitch [rad].

    The body x axis (the bucket's opening direction) maps to (cos p, 0, sin p): positive pitch
    tilts the opening upward (curling the bucket); body y stays the world y.
    """
    c, s = math.cos(pitch), math.sin(pitch)
    if out is None:
        out = np.empty((3, 3))
    out[0, 0], out[0, 1], out[0, 2] = c, 0.0, -s
    out[1, 0], out[1, 1], out[1, 2] = 0.0, 1.0, 0.0
    out[2, 0], out[2, 1], out[2, 2] = s, 0.0, c
    return out


class Bucket:
    """An open box (floor, back and two side plates) moved kinematically; it is never pushed back.

    Body frame: the origin is the inner bottom-back edge's midpoint; the inner volume is
    ``0 <= x <= length``, ``|y| <= width / 2``, ``0 <= z <= height``. Open at the top (z) and the
    front (+x). Plates are ``thickness`` thick, outside the inner volume.

    Args:
        length, width, height: inner dimensions [m].
        thickness: plate thickness [m].
        position: body origin in the world [m], (3,).
        pitch: initial pitch [rad] (see :func:`pitch_rotation`).

    Attributes:
        boxes: plates as (4, 6) centre + half extents in the body frame [m].
        position: (3,) [m]. pitch: [rad]. velocity: (3,) [m/s]. pitch_rate: [rad/s].
    """

    def __init__(
        self,
        length: float = 0.3,
        width: float = 0.4,
        height: float = 0.25,
        thickness: float = 0.02,
        position=(0.0, 0.0, 0.5),
        pitch: float = 0.0,
    ) -> None:
        for name, value in (("length", length), ("width", width), ("height", height), ("thickness", thickness)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"Bucket.{name} must be a positive finite number [m], got {value!r}")
        self.length, self.width, self.height, self.thickness = map(float, (length, width, height, thickness))
        t, hw = self.thickness, self.width / 2
        lx = (self.length + t) / 2
        self.boxes = np.array(
            [
                [lx - t, 0.0, -t / 2, lx, hw + t, t / 2],  # floor
                [-t / 2, 0.0, (self.height - t) / 2, t / 2, hw + t, (self.height + t) / 2],  # back
                [lx - t, hw + t / 2, (self.height - t) / 2, lx, t / 2, (self.height + t) / 2],  # side +y
                [lx - t, -hw - t / 2, (self.height - t) / 2, lx, t / 2, (self.height + t) / 2],  # side -y
            ]
        )
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self.pitch = 0.0
        self.pitch_rate = 0.0
        self.set_pose(position, pitch)
        # substep poses and motion, filled by begin_substep (no allocation while stepping)
        self.rot0 = np.eye(3)
        self.trans0 = np.zeros(3)
        self.rot1 = np.eye(3)
        self.trans1 = np.zeros(3)
        self.motion_rot = np.eye(3)
        self.motion_trans = np.zeros(3)
        self._dt = 0.0

    @staticmethod
    def _vec3(value, name: str) -> np.ndarray:
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"bucket {name} must be 3 finite numbers, got {value!r}")
        return arr

    def set_pose(self, position, pitch: float) -> None:
        """Place the bucket: body origin ``position`` (3,) [m] and ``pitch`` [rad]."""
        pos = self._vec3(position, "position")
        if not (isinstance(pitch, (int, float, np.floating)) and math.isfinite(pitch)):
            raise ValueError(f"bucket pitch must be a finite number [rad], got {pitch!r}")
        self.position[:] = pos
        self.pitch = float(pitch)

    def set_velocity(self, velocity, pitch_rate: float = 0.0) -> None:
        """Set the linear velocity (3,) [m/s] of the body origin and the pitch rate [rad/s]."""
        vel = self._vec3(velocity, "velocity")
        if not (isinstance(pitch_rate, (int, float, np.floating)) and math.isfinite(pitch_rate)):
            raise ValueError(f"bucket pitch_rate must be a finite number [rad/s], got {pitch_rate!r}")
        self.velocity[:] = vel
        self.pitch_rate = float(pitch_rate)

    @property
    def rotation(self) -> np.ndarray:
        """Current body-to-world rotation, (3, 3)."""
        return pitch_rotation(self.pitch)

    def begin_substep(self, dt: float) -> None:
        """Store the poses at the start and end of a substep of ``dt`` [s], and the motion between."""
        self._dt = dt
        substep_poses(self.pitch, self.pitch_rate, self.position, self.velocity, dt, self.rot0, self.trans0,
                      self.rot1, self.trans1, self.motion_rot, self.motion_trans)  # fmt: skip

    def end_substep(self) -> None:
        """Advance the pose to the end of the substep prepared by :meth:`begin_substep`."""
        self.position[:] = self.trans1
        self.pitch += self.pitch_rate * self._dt

    def to_body(self, x: np.ndarray) -> np.ndarray:
        """Points ``x`` (k, 3) [m] expressed in the body frame, (k, 3)."""
        return (np.asarray(x, dtype=np.float64) - self.position) @ self.rotation

    def inside(self, x: np.ndarray) -> np.ndarray:
        """Mask (k,) of the points ``x`` (k, 3) inside the open inner volume (the load)."""
        q = self.to_body(x)
        return (
            (q[:, 0] >= 0.0)
            & (q[:, 0] <= self.length)
            & (np.abs(q[:, 1]) <= self.width / 2)
            & (q[:, 2] >= 0.0)
            & (q[:, 2] <= self.height)
        )
