"""Per-point labels shared by every method (uint8, one per input point)."""

from __future__ import annotations

from enum import IntEnum

__all__ = ["PointLabel"]


class PointLabel(IntEnum):
    """What a method decided about one point."""

    INVALID = 0  #: non-finite coordinates (kept in organized clouds)
    GROUND = 1  #: traversable / ground return: evidence of free space
    OBSTACLE = 2  #: obstacle point: marks its cell occupied (or votes for it)
    IGNORED = 3  #: outside the grid or the clearance band (overhangs, ceilings)
    NO_NORMAL = 4  #: too few neighbours to estimate a normal (slope method)
    OVERHANG = 5  #: above the clearance band over the local ground (tree crowns, ceilings, roofs over)
    NEGATIVE = 6  #: below the local ground: part of a hole or drop (negative obstacle)
