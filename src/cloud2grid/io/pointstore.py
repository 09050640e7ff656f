"""A spatial partition of points on disk: the scratch store behind tiled streaming.

Points arrive chunk after chunk with a bucket id each (the caller's spatial tiling, row-major
``j * nx + i``); ``add`` gathers them into *runs* of up to ``run_points`` records, each
appended to a single data file grouped by bucket with a stable counting sort
(``kernels.binning.bucket_sort``), and records where each bucket's records start in it.
``read`` returns every record of a rectangle of buckets — one contiguous read per run and
bucket row — in arrival order (``seq`` restores it exactly when records carry one), so a tile
sees its points in the same order as a one-pass run does. Memory: the run index (``nx * ny``
offsets per run) and, while writing, two runs' worth of records (the run gathered, its sorted
copy; freed by ``finish``); the store deletes its file when closed.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cloud2grid.core.errors import OutputError
from cloud2grid.kernels.binning import bucket_sort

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
        self._counts = np.zeros(self.nx * self.ny, dtype=np.int64)
        # the run being gathered (allocated once: pages are touched as records arrive) and the
        # bucket-sorted copy written out
        self._buf: npt.NDArray[np.uint8] | None = None
        self._ids: npt.NDArray[np.int64] | None = None
        self._out: npt.NDArray[np.uint8] | None = None
        self._pending_n = 0

    # ------------------------------------------------------------------ writing

    def add(self, records: np.ndarray, buckets: npt.NDArray[np.int64]) -> None:
        """Append ``records`` (structured, ``dtype``) with their bucket ids (−1 = drop)."""
        if len(records) != len(buckets):
            raise ValueError("one bucket id per record")
        m = len(records)
        if m == 0:
            return
        if int(buckets.max()) >= self.nx * self.ny:
            raise ValueError("bucket id out of range")
        rows = np.ascontiguousarray(records, dtype=self.dtype).view(np.uint8).reshape(m, self.dtype.itemsize)
        ids = np.ascontiguousarray(buckets, dtype=np.int64)
        if self._pending_n + m > self.run_points:
            self._flush()
        if m >= self.run_points:  # a run on its own
            self._write_run(rows, ids)
            return
        if self._buf is None or self._ids is None:
            self._buf = np.empty((self.run_points, self.dtype.itemsize), dtype=np.uint8)
            self._ids = np.empty(self.run_points, dtype=np.int64)
        n = self._pending_n
        self._buf[n : n + m] = rows
        self._ids[n : n + m] = ids
        self._pending_n = n + m

    def _flush(self) -> None:
        n = self._pending_n
        if n == 0 or self._buf is None or self._ids is None:
            return
        self._pending_n = 0
        self._write_run(self._buf[:n], self._ids[:n])

    def _write_run(self, rows: npt.NDArray[np.uint8], ids: npt.NDArray[np.int64]) -> None:
        """Sort one run by bucket (stable: arrival order kept) and append it to the file."""
        if self._out is None or len(self._out) < len(rows):
            self._out = np.empty((max(len(rows), self.run_points), self.dtype.itemsize), dtype=np.uint8)
        counts = bucket_sort(rows, ids, self.nx * self.ny, self._out)
        total = int(counts.sum())
        offsets = np.zeros(self.nx * self.ny + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        offsets += self._written
        try:
            self._fh.seek(self._written * self.dtype.itemsize)
            self._fh.write(self._out[:total].data)
        except OSError as exc:
            raise OutputError(
                f"cannot write the streaming scratch file: {exc.strerror or exc}", self.path
            ) from exc
        self._written += total
        self._runs.append(offsets)
        self._counts += counts

    def finish(self) -> None:
        """Write what is buffered; reads see every record added so far."""
        self._flush()
        self._buf = self._ids = self._out = None  # the buffers are not needed for reading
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
        if i1 <= i0 or j1 <= j0:
            return np.empty(0, dtype=self.dtype)
        spans: list[list[int]] = []  # record ranges of the file, in reading order (touching ones merged)
        for offsets in self._runs:
            for j in range(j0, j1):
                a = int(offsets[j * self.nx + i0])
                b = int(offsets[j * self.nx + i1])
                if b <= a:
                    continue
                if spans and spans[-1][1] == a:
                    spans[-1][1] = b
                else:
                    spans.append([a, b])
        out = np.empty(sum(b - a for a, b in spans), dtype=self.dtype)
        view = out.view(np.uint8).data
        pos = 0
        for a, b in spans:  # straight into the result: one copy from the page cache
            n = (b - a) * size
            self._fh.seek(a * size)
            if self._fh.readinto(view[pos : pos + n]) != n:
                raise OutputError("the streaming scratch file was truncated", self.path)
            pos += n
        return out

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
