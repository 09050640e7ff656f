"""Point-cloud readers behind one registry keyed by format name and file suffix.

``read_cloud(path)`` picks the reader from the suffix (``format=`` overrides),
passes it the reader options it declares (``read_cloud("d.png", intrinsics=...)``;
an option the reader does not take is a ``ConfigError``), wraps every failure
into the typed errors of ``cloud2grid.core.errors`` naming the file, drops
non-finite points of unorganized clouds (counting them) and keeps them as NaN
in organized ones, and rejects empty or all-invalid clouds.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import (
    Cloud2GridError,
    ConfigError,
    CorruptFileError,
    EmptyCloudError,
    InputNotFoundError,
    UnknownFormatError,
)
from cloud2grid.core.extras import MissingDependencyError
from cloud2grid.io.readers.chunked import DEFAULT_CHUNK_POINTS, ChunkedReader

__all__ = [
    "READERS",
    "ReaderSpec",
    "can_chunk",
    "format_for",
    "open_chunks",
    "read_chunks",
    "read_cloud",
    "reader_options",
    "register_reader",
]


@dataclass(frozen=True)
class ReaderSpec:
    """One reader: its format name, suffixes, and the function that reads it (``module:function``,
    imported only when a file of that format is read, so its library loads only then).

    The function takes the path (and, as keywords, any of the ``options`` it declares) and
    returns the cloud as stored (non-finite points included); it raises
    ``cloud2grid.core.errors.InputError`` subclasses for problems it recognises (and
    ``ConfigError`` for unusable options). Anything else it raises is reported as corrupt data.
    """

    name: str
    suffixes: tuple[str, ...]
    function: str
    description: str
    options: tuple[str, ...] = ()
    extra: str | None = None
    #: ``module:function`` opening the file for reading in chunks (``chunked.ChunkedReader``;
    #: takes the path and the same options): the second capability, for inputs too big to
    #: hold; None = one pass only
    chunks: str | None = None

    def load(self) -> Callable[..., PointCloud]:
        """The reading function (imports its module; MissingDependencyError naming the extra that
        installs its library when that is missing)."""
        fn: Callable[..., PointCloud] = self._import(self.function)
        return fn

    def load_chunks(self) -> Callable[..., ChunkedReader]:
        """The chunked opener (ConfigError when the format has none)."""
        if self.chunks is None:
            raise ConfigError(
                f"the {self.name} reader cannot read in chunks; convert in one pass (--no-stream)"
            )
        fn: Callable[..., ChunkedReader] = self._import(self.chunks)
        return fn

    def _import(self, target: str) -> Any:
        module, _, attr = target.partition(":")
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            if self.extra is None:
                raise
            raise MissingDependencyError(
                f"reading {self.name} files needs a package that could not be imported ({exc}); "
                f"install it with: pip install 'cloud2grid[{self.extra}]'"
            ) from None
        return getattr(mod, attr)


_PKG = "cloud2grid.io.readers"

#: the built-in readers, in lookup order
READERS: dict[str, ReaderSpec] = {
    r.name: r
    for r in (
        ReaderSpec(
            "pcd", (".pcd",), f"{_PKG}.pcd:read_pcd",
            "PCL point cloud data (ascii, binary, binary_compressed); organized clouds keep their shape",
            chunks=f"{_PKG}.pcd:pcd_chunks",
        ),
        ReaderSpec(
            "ply", (".ply",), f"{_PKG}.ply:read_ply",
            "PLY vertices (ascii, binary little/big endian); other vertex properties become fields",
        ),
        ReaderSpec(
            "las", (".las", ".laz"), f"{_PKG}.las:read_las",
            "ASPRS LAS / LAZ (extra [las]: laspy + lazrs, LAZ decoded in a child process); units from the "
            "CRS converted to metres, map coordinates moved to a local origin",
            ("units",), extra="las", chunks=f"{_PKG}.las:las_chunks",
        ),
        ReaderSpec(
            "npy", (".npy", ".npz"), f"{_PKG}.npy:read_npy",
            "NumPy arrays: (N, k>=3) x y z [intensity ...], structured x/y/z, or .npz with 'xyz'/'points'",
            chunks=f"{_PKG}.npy:npy_chunks",
        ),
        ReaderSpec(
            "text", (".xyz", ".csv", ".txt"), f"{_PKG}.text:read_text",
            "whitespace/comma separated x y z [...] text, optional header line of names (or --fields), # comments",
            ("fields",),
            chunks=f"{_PKG}.text:text_chunks",
        ),
        ReaderSpec(
            "kitti", (".bin",), f"{_PKG}.kitti:read_kitti",
            "headerless float32 .bin: KITTI x y z intensity, nuScenes (+ring), SUN RGB-D/ScanNet "
            "(x y z r g b) detected from size and values, or named with --fields",
            ("fields",),
        ),
        ReaderSpec(
            "depth", (".png", ".tif", ".tiff", ".pgm"), f"{_PKG}.depth:read_depth",
            "depth image (16-bit PNG/TIFF/PGM in a named depth encoding, or float metres) + intrinsics → "
            "organized cloud in the camera optical frame",
            ("intrinsics", "depth_scale", "depth_encoding", "color", "frame_id"),
        ),
    )
}  # fmt: skip


def register_reader(spec: ReaderSpec) -> ReaderSpec:
    """Add a reader (a plugin's) to the registry (name and suffixes must be new)."""
    if spec.name in READERS:
        raise ValueError(f"reader {spec.name!r} already registered")
    taken = {s for r in READERS.values() for s in r.suffixes}
    clash = taken.intersection(spec.suffixes)
    if clash:
        raise ValueError(f"suffixes {sorted(clash)} already registered")
    READERS[spec.name] = spec
    return spec


def reader_options(path: str | Path, format: str | None = None) -> tuple[str, ...]:
    """The options the reader for ``path`` (or ``format``) takes."""
    return format_for(Path(path), format).options


def supported() -> str:
    """Human-readable list of formats and suffixes."""
    return ", ".join(f"{r.name} ({' '.join(r.suffixes)})" for r in READERS.values())


def format_for(path: Path, format: str | None = None) -> ReaderSpec:
    """The reader for ``path``: by ``format`` name if given, else by suffix."""
    if format is not None:
        key = format.lower().lstrip(".")
        if key in READERS:
            return READERS[key]
        for r in READERS.values():
            if f".{key}" in r.suffixes:
                return r
        raise UnknownFormatError(f"unknown format {format!r}; supported: {supported()}", path)
    suffix = path.suffix.lower()
    for r in READERS.values():
        if suffix in r.suffixes:
            return r
    raise UnknownFormatError(
        f"cannot tell the format from suffix {suffix or '(none)'!r}; pass --format, supported: {supported()}",
        path,
    )


def _checked(
    path: str | Path, format: str | None, options: dict[str, Any], chunked: bool = False
) -> tuple[Path, ReaderSpec, Callable[..., Any], dict[str, Any]]:
    """The path, its reader, the reading (or chunk-opening) function and the options given —
    every check before the file is read, the same for both capabilities."""
    p = Path(path)
    try:
        exists = p.exists()
    except OSError as exc:  # a name too long, a loop of links
        raise InputNotFoundError(f"cannot use the path: {exc.strerror or exc}", p) from None
    if not exists:
        raise InputNotFoundError("no such file", p)
    reader = format_for(p, format)
    read = reader.load_chunks() if chunked else reader.load()
    given = {k: v for k, v in options.items() if v is not None}
    unknown = sorted(set(given) - set(reader.options))
    if unknown:
        takes = f"it takes {', '.join(reader.options)}" if reader.options else "it takes no options"
        raise ConfigError(f"the {reader.name} reader has no option {', '.join(unknown)} ({takes})", p)
    if not (p.is_file() or (p.is_dir() and reader.name in _DIRECTORY_FORMATS)):
        raise InputNotFoundError("not a regular file", p)
    return p, reader, read, given


@contextmanager
def _reported(p: Path, reader: ReaderSpec) -> Iterator[None]:
    """Every failure of a reader as a typed error naming the file."""
    try:
        yield
    except Cloud2GridError as exc:
        if exc.path is None:
            raise type(exc)(exc.problem, p) from exc
        raise
    except PermissionError:
        raise InputNotFoundError("permission denied: the file cannot be read by this user", p) from None
    except MemoryError as exc:
        raise CorruptFileError(f"{reader.name}: data too large to load", p) from exc
    except Exception as exc:  # any parser failure is a corrupt file, reported with its cause
        raise CorruptFileError(
            f"corrupt or truncated {reader.name} data ({type(exc).__name__}: {exc})", p
        ) from exc


def read_cloud(path: str | Path, format: str | None = None, **options: Any) -> PointCloud:
    """Read a point cloud file into a ``PointCloud``.

    ``options`` go to the reader (options whose value is None are dropped); see
    ``ReaderSpec.options`` / ``cloud2grid formats`` for what each reader takes.

    Raises:
        ConfigError: an option the reader does not take, or an unusable option value.
        InputNotFoundError: the path does not exist or is not a file.
        UnknownFormatError: no reader for the suffix / ``format``.
        CorruptFileError: truncated or corrupt data, header/data mismatch.
        UnsupportedDtypeError, MissingFieldsError: unusable coordinate data.
        EmptyCloudError: no points, or no finite points.
    """
    p, reader, read, given = _checked(path, format, options)
    with _reported(p, reader):
        cloud = read(p, **given)
    return _finish(cloud, p)


def can_chunk(path: str | Path, format: str | None = None) -> bool:
    """True when the reader for ``path`` can read it in chunks."""
    return format_for(Path(path), format).chunks is not None


def open_chunks(path: str | Path, format: str | None = None, **options: Any) -> ChunkedReader:
    """Open a point cloud file for reading in chunks (``chunked.ChunkedReader``), its header
    checked like ``read_cloud``'s; the same options and errors. Iterate with ``read_chunks``."""
    p, reader, opener, given = _checked(path, format, options, chunked=True)
    with _reported(p, reader):
        chunked: ChunkedReader = opener(p, **given)
    chunked.format = reader.name
    return chunked


def read_chunks(
    chunked: ChunkedReader,
    chunk_points: int = DEFAULT_CHUNK_POINTS,
    fields: Sequence[str] | None = None,
) -> Iterator[PointCloud]:
    """The chunks of an opened input in file order, each finished like ``read_cloud``'s cloud
    (non-finite points dropped and counted in ``dropped_nonfinite``); errors typed and naming
    the file, raised where they occur. A file with no points, or no finite ones, raises
    EmptyCloudError once it has been read through."""
    p = chunked.path
    spec = READERS.get(chunked.format, ReaderSpec(chunked.format or "?", (), "", ""))
    total = finite = 0
    it = chunked.chunks(chunk_points, fields)
    while True:
        with _reported(p, spec):
            chunk = next(it, None)
        if chunk is None:
            break
        total += len(chunk)
        if len(chunk) == 0:
            continue
        mask = chunk.finite_mask()
        n = int(np.count_nonzero(mask))
        finite += n
        if n == len(chunk):
            yield chunk
        elif n:
            out = chunk.select(mask)
            out.dropped_nonfinite = len(chunk) - n
            yield out
    if total == 0:
        raise EmptyCloudError("the file holds no points", p)
    if finite == 0:
        raise EmptyCloudError(f"all {total} points are non-finite", p)


def _finish(cloud: PointCloud, path: Path) -> PointCloud:
    if len(cloud) == 0:
        raise EmptyCloudError("the file holds no points", path)
    finite = cloud.finite_mask()
    n_valid = int(np.count_nonzero(finite))
    if n_valid == 0:
        raise EmptyCloudError(f"all {len(cloud)} points are non-finite", path)
    if cloud.is_organized or n_valid == len(cloud):
        return cloud
    out = cloud.select(finite)
    out.dropped_nonfinite = cloud.dropped_nonfinite + len(cloud) - n_valid
    return out


_DIRECTORY_FORMATS: set[str] = set()
