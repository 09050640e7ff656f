"""Multi-frame maps: log-odds occupancy fusion with ray casting (``Fuser``), numpy in / out.

>>> from cloud2grid.fusion import Fuser
>>> fuser = Fuser({"resolution": 0.05}, method="height")
>>> # for cloud, pose in frames: fuser.insert(cloud, pose)   # pose: sensor in the map, 4 x 4
>>> # grid = fuser.grid()                                     # OccupancyGrid, Nav2 semantics
"""

from __future__ import annotations

from cloud2grid.fusion.fuser import FrameStats, Fuser, FusionParams, fusion_params, logit
from cloud2grid.fusion.logodds import LogOddsMap

__all__ = ["FrameStats", "Fuser", "FusionParams", "LogOddsMap", "fusion_params", "logit"]
