"""The fused map's state: a 2D log-odds grid on a fixed lattice that grows, or rolls with the robot.

Cells live on the lattice of the resolution: lattice cell ``(I, J)`` covers
``[I·res, (I+1)·res) × [J·res, (J+1)·res)`` in the map frame, so every frame's evidence
lines up with the map exactly. The arrays cover lattice cells ``origin_i .. origin_i +
width - 1`` (and likewise in j). A *growing* map enlarges its arrays (in chunks, with
slack) whenever a frame reaches outside them; a *rolling* map keeps a fixed window and
moves it with ``recenter``, forgetting what falls out. Memory is O(cells): 10 bytes per
cell (12 in strict mode), never anything per point; the arrays are allocated zeroed, so
cells no frame touched cost no physical memory.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from cloud2grid.core.errors import GridTooLargeError
from cloud2grid.core.grid import GridSpec
from cloud2grid.kernels.fusion import MARK_STAMPS, integrate_frame

__all__ = ["LogOddsMap"]

#: arrays grow in multiples of this many cells per side
CHUNK = 64


class LogOddsMap:
    """Log-odds, hit and miss counts (and strict-mode void counts) over a lattice window.

    Args:
        resolution: cell edge, m.
        strict: keep the per-cell void counts of the strict dynamic-object mode.
        window: (width, height) in cells for a rolling map; None for a growing one.
        max_cells: refuse to grow beyond this many cells.
    """

    def __init__(
        self,
        resolution: float,
        *,
        strict: bool = False,
        three_d: bool = False,
        window: tuple[int, int] | None = None,
        max_cells: int = 100_000_000,
    ) -> None:
        self.resolution = float(resolution)
        self.strict = strict
        self.three_d = three_d
        self.rolling = window is not None
        self.max_cells = int(max_cells)
        self.origin_i = 0
        self.origin_j = 0
        self.width, self.height = (int(window[0]), int(window[1])) if window is not None else (0, 0)
        if self.rolling and self.width * self.height > self.max_cells:
            raise GridTooLargeError(
                f"rolling window of {self.width} x {self.height} cells exceeds the cap of {self.max_cells:,}"
            )
        self._alloc(self.width, self.height)
        self._stamp = 0
        self.frames = 0

    # ------------------------------------------------------------------ state
    def _alloc(self, w: int, h: int) -> None:
        n = w * h
        self.logodds = np.zeros(n, dtype=np.float32)
        self.hits = np.zeros(n, dtype=np.uint16)
        self.misses = np.zeros(n, dtype=np.uint16)
        self.mark = np.zeros(n, dtype=np.uint16)
        self.void = np.zeros(n if self.strict else 0, dtype=np.uint16)
        self.top = np.full(n if self.three_d else 0, -32768, dtype=np.int16)

    def _arrays(self) -> tuple[npt.NDArray[Any], ...]:
        """The per-cell state arrays, in ``_alloc``'s order."""
        return self.logodds, self.hits, self.misses, self.mark, self.void, self.top

    @property
    def empty(self) -> bool:
        """True before any cell was allocated."""
        return self.width * self.height == 0

    @property
    def nbytes(self) -> int:
        """Memory held by the map state, bytes."""
        return sum(a.nbytes for a in self._arrays())

    def spec(self, frame_id: str = "") -> GridSpec:
        """The geometry of the whole array window."""
        r = self.resolution
        return GridSpec(
            r, max(self.width, 1), max(self.height, 1), _tidy(self.origin_i * r), _tidy(self.origin_j * r),
            0.0, frame_id,
        )  # fmt: skip

    def lattice(self, x: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Lattice cell index ``floor(x / res)`` of coordinates (m)."""
        with np.errstate(invalid="ignore"):
            return np.floor(np.asarray(x, dtype=np.float64) / self.resolution).astype(np.int64)

    # ------------------------------------------------------------------ geometry changes
    def _move(self, oi: int, oj: int, w: int, h: int) -> None:
        """Re-window to lattice cells [oi, oi + w) × [oj, oj + h), keeping the overlap."""
        old = self._arrays()
        ooi, ooj, ow, oh = self.origin_i, self.origin_j, self.width, self.height
        self._alloc(w, h)
        new = self._arrays()
        i0, i1 = max(oi, ooi), min(oi + w, ooi + ow)
        j0, j1 = max(oj, ooj), min(oj + h, ooj + oh)
        if i1 > i0 and j1 > j0 and ow * oh:
            for a, b in zip(old, new, strict=True):
                if a.size == 0:
                    continue
                src = a.reshape(oh, ow)[j0 - ooj : j1 - ooj, i0 - ooi : i1 - ooi]
                b.reshape(h, w)[j0 - oj : j1 - oj, i0 - oi : i1 - oi] = src
        self.origin_i, self.origin_j, self.width, self.height = oi, oj, w, h

    def ensure(self, i0: int, j0: int, i1: int, j1: int, *, slack: bool = True) -> None:
        """Grow (never shrink) so that lattice cells [i0, i1] × [j0, j1] are inside (growing map)."""
        if self.rolling:
            return
        if not self.empty and (
            i0 >= self.origin_i
            and j0 >= self.origin_j
            and i1 < self.origin_i + self.width
            and j1 < self.origin_j + self.height
        ):
            return
        if self.empty:
            lo_i, lo_j, hi_i, hi_j = i0, j0, i1 + 1, j1 + 1
        else:
            lo_i, lo_j = min(i0, self.origin_i), min(j0, self.origin_j)
            hi_i = max(i1 + 1, self.origin_i + self.width)
            hi_j = max(j1 + 1, self.origin_j + self.height)
        # slack: half the new size (at least a chunk) on every side that grew, so that a map
        # that keeps growing is copied O(log size) times
        sx = max(CHUNK, (hi_i - lo_i) // 2)
        sy = max(CHUNK, (hi_j - lo_j) // 2)
        if not slack:
            sx = sy = 0
        if self.empty or lo_i < self.origin_i:
            lo_i -= sx
        if self.empty or hi_i > self.origin_i + self.width:
            hi_i += sx
        if self.empty or lo_j < self.origin_j:
            lo_j -= sy
        if self.empty or hi_j > self.origin_j + self.height:
            hi_j += sy
        lo_i = math.floor(lo_i / CHUNK) * CHUNK
        lo_j = math.floor(lo_j / CHUNK) * CHUNK
        hi_i = math.ceil(hi_i / CHUNK) * CHUNK
        hi_j = math.ceil(hi_j / CHUNK) * CHUNK
        w, h = hi_i - lo_i, hi_j - lo_j
        if w * h > self.max_cells and slack:  # without the slack it may still fit
            self.ensure(i0, j0, i1, j1, slack=False)
            return
        if w * h > self.max_cells:
            need = (i1 - i0 + 1, j1 - j0 + 1)
            r = self.resolution
            raise GridTooLargeError(
                f"the fused map would grow to {w} x {h} = {w * h:,} cells ({w * r:.0f} x {h * r:.0f} m at "
                f"{r:g} m/cell), over the cap of {self.max_cells:,} (this frame reaches lattice cells "
                f"{need[0]} x {need[1]}); use a coarser resolution, a smaller max_range, or raise max_cells"
            )
        self._move(lo_i, lo_j, w, h)

    def recenter(self, x: float, y: float, hysteresis: float = 0.25) -> bool:
        """Rolling map: move the window so that (x, y) (m) is near its centre, in whole cells,
        once the point is more than ``hysteresis`` of the window from the centre. Returns True
        when the window moved (cells that left it are forgotten)."""
        if not self.rolling:
            return False
        ci, cj = math.floor(x / self.resolution), math.floor(y / self.resolution)
        oi, oj = ci - self.width // 2, cj - self.height // 2
        if (
            self.frames
            and abs(oi - self.origin_i) <= hysteresis * self.width
            and abs(oj - self.origin_j) <= hysteresis * self.height
        ):
            return False
        if (oi, oj) == (self.origin_i, self.origin_j):
            return False
        self._move(oi, oj, self.width, self.height)
        return True

    # ------------------------------------------------------------------ updates
    def next_stamp(self) -> int:
        """The mark stamp for a new frame (zeroes the marks when the stamps wrap)."""
        self._stamp += 1
        if self._stamp > MARK_STAMPS:
            self.mark.fill(0)
            self._stamp = 1
        return self._stamp

    def integrate(
        self,
        origin: tuple[float, float, float],
        ends: npt.NDArray[np.floating[Any]],
        through: npt.NDArray[np.bool_],
        hit_cells: npt.NDArray[np.int64],
        free_cells: npt.NDArray[np.int64],
        log_odds: tuple[float, float, float, float],
        *,
        l_occ: float = math.inf,
        margin: float = 0.0,
        dilation: int = 0,
        protect: int = 0,
        miss_reach: float = math.inf,
        points: npt.NDArray[np.float64] | None = None,
        band: tuple[float, float] = (-math.inf, math.inf),
        early_stop: int = 4,
    ) -> tuple[int, int, int]:
        """Fuse one frame (see ``kernels.fusion.integrate_frame``). ``origin`` (x, y, z) and
        ``ends`` (N, 3) in map metres, ``margin`` and ``miss_reach`` in metres; ``hit_cells`` and
        ``free_cells`` as (K, 2) lattice cells; ``points`` (P, 3) map-frame returns for the
        tops of the hit cells (3D mode). Returns (ray steps, hit updates, miss updates)."""
        inv = 1.0 / self.resolution
        scale = np.array([inv, inv, 1.0])
        shift = np.array([self.origin_i, self.origin_j, 0.0])
        g = np.asarray(ends, dtype=np.float64) * scale - shift
        pg = None
        if self.three_d and points is not None:
            pg = np.asarray(points, dtype=np.float64) * scale - shift
        stamp = self.next_stamp()
        self.frames += 1
        return integrate_frame(
            self.logodds, self.hits, self.misses, self.mark, self.void, self.width, stamp,
            (origin[0] * inv - self.origin_i, origin[1] * inv - self.origin_j),
            g if self.three_d else g[:, :2], through, self._flat(hit_cells), self._flat(free_cells),
            log_odds, margin * inv, dilation, protect, miss_reach * inv, l_occ,
            top=self.top if self.three_d else None, origin_z=origin[2], points=pg, band=band,
            early_stop=early_stop,
        )  # fmt: skip

    def _flat(self, cells: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
        """Flat array indices of (K, 2) lattice cells; cells outside the window are dropped."""
        if len(cells) == 0:
            return np.empty(0, dtype=np.int64)
        i = cells[:, 0] - self.origin_i
        j = cells[:, 1] - self.origin_j
        keep = (i >= 0) & (j >= 0) & (i < self.width) & (j < self.height)
        out: npt.NDArray[np.int64] = (j[keep] * self.width + i[keep]).astype(np.int64)
        return out


def _tidy(v: float) -> float:
    return round(v, 9) + 0.0
