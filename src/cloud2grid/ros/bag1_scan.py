"""Linear scan of a ROS 1 bag's records, for bags whose index is damaged (truncated files).

A ROS 1 bag (format 2.0) is ``#ROSBAG V2.0\\n`` followed by records
``<u32 header length><header><u32 data length><data>``; a header is a list of
``<u32 length>name=value`` fields with an ``op`` byte. Chunks (op 0x05, data
``none``/``bz2``/``lz4``-compressed) hold connection (0x07) and message (0x02)
records; the index that rosbags' reader needs sits at the end, so a cut-off
file loses it. This scanner walks the records from the start and yields every
message up to the first damaged record, then reports where it stopped.
"""

from __future__ import annotations

import bz2
import mmap
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ScannedConnection", "first_overrun", "mcap_overrun", "scan_ros1"]

MAGIC = b"#ROSBAG V2.0\n"
OP_MSG, OP_CHUNK, OP_CONN = 0x02, 0x05, 0x07


@dataclass(frozen=True)
class ScannedConnection:
    """A connection record: id, topic, message type (``pkg/msg/Name``) and its definition text."""

    id: int
    topic: str
    msgtype: str
    msgdef: str


class ScanStoppedError(Exception):
    """The scan hit a damaged or truncated record; ``offset`` is where (bytes)."""

    def __init__(self, offset: int, reason: str) -> None:
        super().__init__(f"damaged record at byte {offset}: {reason}")
        self.offset = offset


def _fields(header: bytes) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    i = 0
    while i < len(header):
        if i + 4 > len(header):
            raise ValueError("header field length cut off")
        (n,) = struct.unpack_from("<I", header, i)
        i += 4
        item = header[i : i + n]
        if len(item) != n or b"=" not in item:
            raise ValueError("bad header field")
        name, _, value = item.partition(b"=")
        out[name.decode("ascii", "replace")] = value
        i += n
    return out


def _records(
    buf: bytes | mmap.mmap, start: int, end: int, *, partial_tail: bool = False
) -> Iterator[tuple[dict[str, bytes], bytes]]:
    """Records of ``buf[start:end]``; with ``partial_tail`` the last record's data may be cut off
    (it is then yielded short, with header field ``_partial``)."""
    i = start
    while i < end:
        if i + 4 > end:
            raise ScanStoppedError(i, "record header length cut off")
        (hl,) = struct.unpack_from("<I", buf, i)
        if i + 4 + hl + 4 > end:
            raise ScanStoppedError(i, "record header cut off")
        try:
            header = _fields(bytes(buf[i + 4 : i + 4 + hl]))
        except ValueError as exc:
            raise ScanStoppedError(i, str(exc)) from None
        (dl,) = struct.unpack_from("<I", buf, i + 4 + hl)
        d0 = i + 8 + hl
        if d0 + dl > end:
            if partial_tail:
                header["_partial"] = b"1"
                yield header, bytes(buf[d0:end])
            raise ScanStoppedError(i, "record data cut off")
        yield header, bytes(buf[d0 : d0 + dl])
        i = d0 + dl


def _normalize(msgtype: str) -> str:
    pkg, _, name = msgtype.partition("/")
    return msgtype if "/msg/" in msgtype else f"{pkg}/msg/{name}"


def _decompress(kind: str, data: bytes) -> bytes:
    if kind == "none":
        return data
    if kind == "bz2":
        return bz2.decompress(data)
    if kind == "lz4":
        import lz4.frame  # a dependency of rosbags

        return bytes(lz4.frame.decompress(bytes(data)))
    raise ValueError(f"unknown chunk compression {kind!r}")


def scan_ros1(
    path: Path,
    connections: dict[int, ScannedConnection],
) -> Iterator[tuple[ScannedConnection, int, bytes]]:
    """Yield (connection, time ns, raw message bytes) in file order; fills ``connections`` as it goes.

    Raises:
        ScanStoppedError: at the first damaged or truncated record (everything before it was yielded).
        ValueError: the file is not a ROS 1 bag.
    """
    with path.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        if mm[: len(MAGIC)] != MAGIC:
            raise ValueError("not a ROS 1 bag (no '#ROSBAG V2.0' line)")
        for header, data in _records(mm, len(MAGIC), len(mm), partial_tail=True):
            op = header.get("op", b"\0")[:1] or b"\0"
            if op[0] == OP_CONN and "_partial" not in header:
                _add_connection(header, data, connections)
            elif op[0] == OP_CHUNK:
                kind = header.get("compression", b"none").decode("ascii", "replace")
                if "_partial" in header and kind != "none":
                    continue  # a cut-off compressed chunk cannot be decoded; the scan stops next
                try:
                    chunk = _decompress(kind, data)
                except Exception as exc:  # corrupt compressed data
                    raise ScanStoppedError(0, f"chunk does not decompress: {exc}") from None
                try:
                    yield from _chunk_messages(chunk, connections)
                except ScanStoppedError:
                    if "_partial" not in header:
                        raise


#: what a record with missing or malformed header fields raises while it is read
_MALFORMED = (KeyError, IndexError, struct.error, ValueError, UnicodeDecodeError)


def _chunk_messages(
    chunk: bytes, connections: dict[int, ScannedConnection]
) -> Iterator[tuple[ScannedConnection, int, bytes]]:
    for h, d in _records(chunk, 0, len(chunk)):
        try:
            o = h.get("op", b"\0")[0]
            if o == OP_CONN:
                _add_connection(h, d, connections)
                continue
            if o != OP_MSG:
                continue
            conn = connections.get(struct.unpack("<I", h["conn"])[0])
            if conn is None:
                continue
            sec, nsec = struct.unpack("<II", h["time"])
        except _MALFORMED as exc:
            raise ScanStoppedError(0, f"malformed record in a chunk ({type(exc).__name__}: {exc})") from None
        yield conn, sec * 1_000_000_000 + nsec, d


def _add_connection(header: dict[str, bytes], data: bytes, connections: dict[int, ScannedConnection]) -> None:
    try:
        _add_connection_fields(header, data, connections)
    except _MALFORMED as exc:
        raise ScanStoppedError(0, f"malformed connection record ({type(exc).__name__}: {exc})") from None


def _add_connection_fields(
    header: dict[str, bytes], data: bytes, connections: dict[int, ScannedConnection]
) -> None:
    cid = struct.unpack("<I", header["conn"])[0]
    if cid in connections:
        return
    fields = _fields(data)
    connections[cid] = ScannedConnection(
        cid,
        header.get("topic", fields.get("topic", b"")).decode(),
        _normalize(fields.get("type", b"").decode()),
        fields.get("message_definition", b"").decode(),
    )


def first_overrun(path: Path) -> tuple[int, str] | None:
    """Where the first top-level record of a ROS 1 bag claims more bytes than the file holds
    (offset, reason), or None when every record fits. rosbags' reader trusts these lengths and
    allocates them, so a lying one in the index at the end costs gigabytes; such a bag is read
    by the linear scan instead (which never allocates beyond the file)."""
    size = path.stat().st_size
    if size < len(MAGIC):
        return (0, "file shorter than the bag magic")
    with path.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
        if buf[: len(MAGIC)] != MAGIC:
            return (0, "no ROS 1 bag magic")
        i = len(MAGIC)
        while i < size:
            if i + 4 > size:
                return (i, "record header length cut off")
            (hl,) = struct.unpack_from("<I", buf, i)
            if i + 8 + hl > size:
                return (i, f"record header claims {hl} bytes, past the end of the file ({size} bytes)")
            (dl,) = struct.unpack_from("<I", buf, i + 4 + hl)
            if i + 8 + hl + dl > size:
                return (i, f"record data claims {dl} bytes, past the end of the file ({size} bytes)")
            i += 8 + hl + dl
    return None


MCAP_MAGIC = b"\x89MCAP0\r\n"


def _chunk_index_overrun(buf: mmap.mmap, at: int, n: int, size: int) -> str | None:
    """A ChunkIndex record (opcode 0x08) must point at a chunk inside the file: rosbags reads
    ``compressed_size`` bytes from ``chunk_start_offset`` as the index says."""
    try:
        start, length = struct.unpack_from("<QQ", buf, at + 16)
        (map_len,) = struct.unpack_from("<I", buf, at + 32)
        j = at + 36 + map_len + 8  # the message index offsets, then message_index_length
        (name_len,) = struct.unpack_from("<I", buf, j)
        compressed, _uncompressed = struct.unpack_from("<QQ", buf, j + 4 + name_len)
    except struct.error:
        return "chunk index record is cut off"
    if j + 4 + name_len + 16 > at + n:
        return "chunk index record runs past its length"
    if start + length > size or compressed > length:
        return (
            f"chunk index points at {compressed} bytes of a {length}-byte chunk at byte {start}, "
            f"past the end of the file ({size} bytes)"
        )
    return None


def mcap_overrun(path: Path) -> tuple[int, str] | None:
    """Like ``first_overrun`` for an MCAP file: every top-level record (opcode, u64 length) must
    fit between the two magics."""
    size = path.stat().st_size
    with path.open("rb") as fh:
        if fh.read(8) != MCAP_MAGIC:
            return (0, "no MCAP magic")
        if size < 16:
            return (8, "file shorter than the two MCAP magics")
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            i, end = 8, size - 8
            starts: set[int] = set()
            footer: tuple[int, int] | None = None
            while i < end:
                starts.add(i)
                if i + 9 > end:
                    return (i, "record length cut off")
                (n,) = struct.unpack_from("<Q", buf, i + 1)
                if i + 9 + n > end:
                    return (
                        i,
                        f"record (opcode 0x{buf[i]:02x}) claims {n} bytes, past the end of the file ({size} bytes)",
                    )
                if buf[i] == 0x08 and (bad := _chunk_index_overrun(buf, i + 9, n, size)) is not None:
                    return (i, bad)
                if buf[i] == 0x02 and n >= 16:  # footer: where the summary sections start
                    footer = struct.unpack_from("<QQ", buf, i + 9)
                i += 9 + n
            if buf[end:] != MCAP_MAGIC:
                return (end, "no MCAP magic at the end")
            for offset in footer or ():
                if offset and offset not in starts:  # rosbags would parse from there
                    return (offset, "the footer points into the middle of a record")
    return None
