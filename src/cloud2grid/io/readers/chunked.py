"""Reading big clouds in chunks: the second capability of a ``ReaderSpec`` (``chunks=``).

A chunked reader opens the file, checks its header like the one-pass reader, and returns a
``ChunkedReader``: what the header says (``ChunkInfo``) and ``chunks(n)``, an iterator over
consecutive parts of at most ``n`` points each, in file order — every pass re-reads the file,
so a stream can make several passes in bounded memory. The chunks carry the cloud's frame,
sensor pose and ``file_to_cloud`` like the one-pass cloud; concatenated they are exactly it.

Helpers here serve the formats: ``record_blocks`` (fixed-size binary records: PCD binary,
NPY, uncompressed LAS), ``column_blocks`` (column planes: PCD binary_compressed after
``lzf_to_file``), ``line_blocks`` (text: whole lines per block).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError

__all__ = [
    "DEFAULT_CHUNK_POINTS",
    "ChunkInfo",
    "ChunkedReader",
    "column_blocks",
    "line_blocks",
    "lzf_to_file",
    "record_blocks",
    "scratch_dir",
]

#: points per chunk unless the caller asks otherwise (~ 30–60 MB of working arrays)
DEFAULT_CHUNK_POINTS = 1 << 20
#: bytes read per block by the byte-level helpers
_BLOCK_BYTES = 1 << 24


@dataclass(frozen=True)
class ChunkInfo:
    """What a chunked reader knows before reading the points.

    Attributes:
        points: points stored in the file (None when only a full read can tell, e.g. text).
        organized: (height, width) of an organized cloud, None otherwise.
        fields: names of the per-point fields the chunks can carry.
        bytes_per_point: stored bytes per point (for memory estimates), 0 if unknown.
    """

    points: int | None
    organized: tuple[int, int] | None = None
    fields: tuple[str, ...] = ()
    bytes_per_point: float = 0.0


@dataclass
class ChunkedReader:
    """An open chunked input: ``info`` and a re-iterable ``chunks(n, fields)``.

    ``chunks(n, fields=None)`` yields PointClouds of at most ``n`` points in file order;
    ``fields`` names the per-point fields to decode (None = all, () = none: coordinates only,
    the fastest). ``close()`` removes any scratch files (also on garbage collection).
    """

    path: Path
    info: ChunkInfo
    read: Callable[[int, Sequence[str] | None], Iterator[PointCloud]]
    cleanup: list[Path] = field(default_factory=list)
    #: the reader's format name (set by ``open_chunks``)
    format: str = ""

    def chunks(
        self, chunk_points: int = DEFAULT_CHUNK_POINTS, fields: Sequence[str] | None = None
    ) -> Iterator[PointCloud]:
        if chunk_points < 1:
            raise ValueError(f"chunk_points must be >= 1, got {chunk_points}")
        return self.read(int(chunk_points), fields)

    def close(self) -> None:
        for p in self.cleanup:
            p.unlink(missing_ok=True)
        self.cleanup.clear()

    def __enter__(self) -> ChunkedReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()


def scratch_dir() -> Path:
    """Where scratch files go: ``$CLOUD2GRID_TMPDIR``, else the system temporary directory."""
    return Path(os.environ.get("CLOUD2GRID_TMPDIR") or tempfile.gettempdir())


def record_blocks(
    path: Path, offset: int, dtype: np.dtype, count: int, chunk_points: int
) -> Iterator[np.ndarray]:
    """Structured arrays of ``dtype`` records from byte ``offset``: ``count`` records in blocks of
    at most ``chunk_points`` (each block is a fresh array: nothing is kept between blocks)."""
    size = dtype.itemsize
    with path.open("rb") as fp:
        fp.seek(offset)
        done = 0
        while done < count:
            n = min(chunk_points, count - done)
            buf = bytearray(n * size)
            got = fp.readinto(buf)
            if got != len(buf):
                raise CorruptFileError(
                    f"data ends after {done + got // size} of {count} records (truncated while streaming)"
                )
            yield np.frombuffer(buf, dtype=dtype)
            done += n


def column_blocks(
    path: Path, dtype: np.dtype, count: int, chunk_points: int, names: Sequence[str]
) -> Iterator[dict[str, np.ndarray]]:
    """Blocks of the columns ``names`` of a file holding ``count`` values of each column of the
    structured ``dtype`` one after the other (column planes), as {name: array}."""
    fields: Any = dtype.fields or {}
    starts: dict[str, tuple[int, np.dtype]] = {}
    pos = 0
    for name in dtype.names or ():
        dt = fields[name][0]
        starts[name] = (pos, dt)
        pos += count * dt.itemsize
    with path.open("rb") as fp:
        done = 0
        while done < count:
            n = min(chunk_points, count - done)
            block: dict[str, np.ndarray] = {}
            for name in names:
                base, dt = starts[name]
                fp.seek(base + done * dt.itemsize)
                raw = fp.read(n * dt.itemsize)
                if len(raw) != n * dt.itemsize:
                    raise CorruptFileError("decompressed column data ends early (truncated while streaming)")
                block[name] = np.frombuffer(raw, dtype=dt.base).reshape(n, *dt.shape)
            yield block
            done += n


def lzf_to_file(src: IO[bytes], compressed: int, expected: int, target: Path) -> None:
    """Decompress ``compressed`` LZF bytes read from ``src`` into the file ``target`` in bounded
    memory; CorruptFileError unless exactly ``expected`` bytes come out."""
    from cloud2grid.kernels.lzf import LZF_HISTORY, LZF_MAX_INSTRUCTION, LzfError, lzf_decode_step

    dst = np.empty(LZF_HISTORY + _BLOCK_BYTES, dtype=np.uint8)
    inbuf = np.empty(_BLOCK_BYTES + LZF_MAX_INSTRUCTION, dtype=np.uint8)
    have = 0  # valid bytes in inbuf
    ip = 0
    op = 0
    flushed = 0  # bytes of output written to target
    left = compressed
    with target.open("wb") as out:
        while True:
            if left > 0 and have - ip < LZF_MAX_INSTRUCTION:
                rest = inbuf[ip:have].copy()
                have = len(rest)
                inbuf[:have] = rest
                ip = 0
                raw = src.read(min(left, _BLOCK_BYTES))
                if not raw:
                    raise CorruptFileError(
                        f"PCD binary_compressed data is truncated: {compressed - left} of {compressed} compressed bytes"
                    )
                inbuf[have : have + len(raw)] = np.frombuffer(raw, dtype=np.uint8)
                have += len(raw)
                left -= len(raw)
            try:
                ip, op, status = lzf_decode_step(inbuf, ip, have, left == 0, dst, op, flushed)
            except LzfError as exc:
                raise CorruptFileError(f"PCD binary_compressed data is corrupt: {exc}") from None
            if status == 2 or status == 1 or op >= LZF_HISTORY + _BLOCK_BYTES // 2:
                keep = 0 if status == 2 else min(op, LZF_HISTORY)
                out.write(dst[: op - keep].tobytes())
                flushed += op - keep
                if flushed + keep > expected:
                    raise CorruptFileError(
                        f"PCD binary_compressed data decompresses to more than the {expected} bytes the header says"
                    )
                dst[:keep] = dst[op - keep : op]
                op = keep
            if status == 2:
                break
    if flushed != expected:
        raise CorruptFileError(
            f"PCD binary_compressed data decompresses to {flushed} bytes, the header says {expected}"
        )


def line_blocks(path: Path, offset: int = 0, block_bytes: int = _BLOCK_BYTES) -> Iterator[tuple[int, str]]:
    """(first line number, text of whole lines) blocks of a UTF-8 text file from byte ``offset``."""
    with path.open("rb") as fp:
        fp.seek(offset)
        carry = b""
        line = 0
        while True:
            raw = fp.read(block_bytes)
            if not raw:
                if carry:
                    yield line, _decode(carry, offset)
                return
            raw = carry + raw
            cut = raw.rfind(b"\n")
            if cut < 0:
                carry = raw
                continue
            body, carry = raw[: cut + 1], raw[cut + 1 :]
            yield line, _decode(body, offset)
            line += body.count(b"\n")
            offset += len(body)


def _decode(raw: bytes, offset: int) -> str:
    nul = raw.find(b"\x00")
    if nul >= 0:
        raise CorruptFileError(f"not a text file: binary data (NUL byte at offset {offset + nul})")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CorruptFileError(f"not a text file: invalid UTF-8 at byte {offset + exc.start}") from None
