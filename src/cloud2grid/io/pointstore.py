"""A spatial partition of points on disk: the scratch store behind tiled streaming.

Points arrive chunk after chunk with a bucket id each (the caller's spatial tiling, row-major
``j * nx + i``); every ``add`` appends one *run* to a single data file, sorted by bucket with
a stable sort, and records where each bucket's records start in it. ``read`` returns every
record of a rectangle of buckets — one contiguous read per run and bucket row — in arrival
order (``seq`` restores it exactly when records carry one), so a tile sees its points in the
same order as a one-pass run does. Memory: the run index (``nx * ny`` offsets per run) and
one run's worth of records while writing; the store deletes its file when closed.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cloud2grid.core.errors import OutputError

__all__ = ["PointStore"]


class PointStore:
    """Records of one structured ``dtype`` partitioned into ``nx`` × ``ny`` buckets on disk."""

    def __init__(
        self, dtype: np.dtype, nx: int, ny: int, directory: Path | None = None, run_points: int = 1 << 22
    ) -> None:
        if nx < 1 or ny < 1:
            raise ValueError(f"a point store needs at least one bucket, got {nx} x {ny}")
        self.dtype = np.dtype(dtype)
        self.nx, self.ny = int(nx), int(ny)
        self.run_points = int(run_points)
        where = directory if directory is not None else Path(tempfile.gettempdir())
        try:
            fd, name = tempfile.mkstemp(prefix=".cloud2grid-store.", suffix=".bin", dir=where)
        except OSError as exc:
            raise OutputError(
                f"cannot create a scratch file for streaming: {exc.strerror or exc}", where
            ) from exc
        self.path = Path(name)
        self._fh = os.fdopen(fd, "w+b")
        self._written = 0  # records in the file
        self._runs: list[npt.NDArray[np.int64]] = []  # per run: (nx*ny + 1,) record offsets
        self._pending: list[tuple[np.ndarray, npt.NDArray[np.int64]]] = []
        self._pending_n = 0
        self._counts = np.zeros(self.nx * self.ny, dtype=np.int64)

    # ------------------------------------------------------------------ writing

    def add(self, records: np.ndarray, buckets: npt.NDArray[np.int64]) -> None:
        """Append ``records`` (structured, ``dtype``) with their bucket ids (−1 = drop)."""
        if len(records) != len(buckets):
            raise ValueError("one bucket id per record")
        keep = buckets >= 0
        if not keep.all():
            records, buckets = records[keep], buckets[keep]
        if len(records) == 0:
            return
        if int(buckets.max()) >= self.nx * self.ny:
            raise ValueError("bucket id out of range")
        self._pending.append((np.asarray(records, dtype=self.dtype), buckets.astype(np.int64, copy=False)))
        self._pending_n += len(records)
        if self._pending_n >= self.run_points:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        recs = np.concatenate([r for r, _ in self._pending])
        ids = np.concatenate([b for _, b in self._pending])
        self._pending.clear()
        self._pending_n = 0
        order = np.argsort(ids, kind="stable")
        counts = np.bincount(ids, minlength=self.nx * self.ny)
        offsets = np.zeros(self.nx * self.ny + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        offsets += self._written
        try:
            self._fh.seek(self._written * self.dtype.itemsize)
            self._fh.write(recs[order].tobytes())
        except OSError as exc:
            raise OutputError(
                f"cannot write the streaming scratch file: {exc.strerror or exc}", self.path
            ) from exc
        self._written += len(recs)
        self._runs.append(offsets)
        self._counts += counts

    def finish(self) -> None:
        """Write what is buffered; reads see every record added so far."""
        self._flush()
        self._fh.flush()

    # ------------------------------------------------------------------ reading

    @property
    def counts(self) -> npt.NDArray[np.int64]:
        """(ny, nx) records per bucket (after ``finish``)."""
        return self._counts.reshape(self.ny, self.nx)

    def __len__(self) -> int:
        return int(self._counts.sum())

    def read(self, i0: int, j0: int, i1: int, j1: int) -> np.ndarray:
        """Every record of buckets [i0, i1) × [j0, j1) (clipped to the store), in arrival order
        run by run; sort by ``seq`` for the exact arrival order across buckets."""
        i0, j0 = max(i0, 0), max(j0, 0)
        i1, j1 = min(i1, self.nx), min(j1, self.ny)
        size = self.dtype.itemsize
        parts: list[np.ndarray] = []
        if i1 <= i0 or j1 <= j0:
            return np.empty(0, dtype=self.dtype)
        for offsets in self._runs:
            for j in range(j0, j1):
                a = int(offsets[j * self.nx + i0])
                b = int(offsets[j * self.nx + i1])
                if b <= a:
                    continue
                self._fh.seek(a * size)
                raw = self._fh.read((b - a) * size)
                if len(raw) != (b - a) * size:
                    raise OutputError("the streaming scratch file was truncated", self.path)
                parts.append(np.frombuffer(raw, dtype=self.dtype))
        if not parts:
            return np.empty(0, dtype=self.dtype)
        return parts[0].copy() if len(parts) == 1 else np.concatenate(parts)

    def close(self) -> None:
        """Delete the scratch file."""
        try:
            self._fh.close()
        finally:
            self.path.unlink(missing_ok=True)

    def __enter__(self) -> PointStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
