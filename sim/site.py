"""Geometry of the excavation site: a soil bin, a divider wall, a dump area beyond it, and the bucket.

The ``excavator`` scene (:mod:`sim.scenes`) and the ``gran_env`` environments both build on
:class:`SiteLayout`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Thickness of the divider wall [m] (at every scale).
DIVIDER_THICKNESS = 0.05


def length_factor(scale: float) -> float:
    """Factor on the site's lengths for a bed of ``scale`` times the full particle count: its cube root."""
    return scale ** (1.0 / 3.0)


@dataclass(frozen=True)
class SiteLayout:
    """Geometry of a site [m]; x runs from the bin over the divider to the dump area, y across.

    The container spans ``(0, 0, 0)`` to ``domain_hi``. Lengths other than the wall and plate
    thicknesses are multiplied by :func:`length_factor` of the scale.

    Attributes:
        bin_x: (0, x) extent of the soil bin. divider_x: x extent of the divider wall.
        divider_height: its height. dump_x: x extent of the dump area (to the far wall).
        width: site width along y. bed_depth: mean soil depth. domain_hi: container corner.
        bucket: (length, width, height, thickness) of the bucket.
    """

    bin_x: tuple[float, float]
    divider_x: tuple[float, float]
    divider_height: float
    dump_x: tuple[float, float]
    width: float
    bed_depth: float
    domain_hi: tuple[float, float, float]
    bucket: tuple[float, float, float, float]

    @classmethod
    def for_scale(cls, scale: float, *, divider_rise: float = 0.1, top: float = 1.5) -> SiteLayout:
        """The layout of a site whose bed holds about ``scale`` times 5,760 LR particles.

        Args:
            scale: particle-count factor in (0, 1].
            divider_rise: height of the divider's top above ``bed_depth`` [m].
            top: height of the container [m] (it bounds the neighbour grid, not the particles).
        """
        c = length_factor(scale)
        bin_len, width, depth = 1.2 * c, 1.2 * c, 0.37 * c
        d0, d1 = bin_len, bin_len + DIVIDER_THICKNESS
        x_end = d1 + 0.8 * c
        return cls(
            bin_x=(0.0, bin_len),
            divider_x=(d0, d1),
            divider_height=depth + divider_rise,
            dump_x=(d1, x_end),
            width=width,
            bed_depth=depth,
            domain_hi=(x_end, width, top),
            bucket=(0.3 * c, 0.4 * c, 0.25 * c, 0.02),
        )

    def divider_box(self) -> np.ndarray:
        """The divider wall as :class:`~sim.Simulator` obstacles, (1, 6): centre, half extents [m]."""
        d0, d1 = self.divider_x
        centre = ((d0 + d1) / 2, self.width / 2, self.divider_height / 2)
        half = ((d1 - d0) / 2, self.width / 2, self.divider_height / 2)
        return np.array([[*centre, *half]])
