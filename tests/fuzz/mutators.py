"""Seeded mutators: bytes in, damaged bytes out, reproducible from ``random.Random(seed)``.

Generic mutators work on any file (bit flips, interesting bytes and integers, truncation,
insertion, deletion, duplication). Structure-aware ones reach deeper into the parsers:
numbers in text headers (PCD, PLY, PGM, NPY dicts, YAML) replaced by hostile values,
header lines dropped / repeated / swapped, YAML nesting and alias bombs, integer fields at
the known offsets of a LAS header and of the LAZ chunk table, PNG chunks rewritten with a
valid CRC, and members of zip archives (``.npz``) mutated and re-packed.
"""

from __future__ import annotations

import io
import random
import re
import struct
import zipfile
import zlib
from collections.abc import Callable

Mutator = Callable[[bytes, random.Random], bytes]

INTERESTING_BYTES = (0x00, 0x01, 0x7F, 0x80, 0xFF, 0x20, 0x0A, 0x23, 0x2D, 0x39)
INTERESTING_INTS = (
    0,
    1,
    -1,
    2,
    0x7F,
    0x80,
    0xFF,
    0x7FFF,
    0x8000,
    0xFFFF,
    0x7FFFFFFF,
    0x80000000,
    0xFFFFFFFF,
    0x7FFFFFFFFFFFFFFF,
    0x8000000000000000,
    0xFFFFFFFFFFFFFFFF,
    1 << 20,
    1 << 30,
    1 << 40,
)
HOSTILE_NUMBERS = (
    "0",
    "-1",
    "1",
    "2147483647",
    "2147483648",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "18446744073709551616",
    "99999999999999999999",
    "1e308",
    "1e999",
    "-1e999",
    "nan",
    "inf",
    "-0",
    "0.5",
    "",
    "x",
    "0x10",
    "1" * 400,
)
_NUMBER = re.compile(rb"(?<![A-Za-z_])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def _header_end(data: bytes) -> int:
    """Rough end of a file's header: after DATA / end_header / the PGM maxval, else 512 bytes."""
    for marker in (b"\nDATA ", b"end_header\n", b"\n255\n", b"\n65535\n"):
        i = data.find(marker, 0, 1 << 16)
        if i >= 0:
            j = data.find(b"\n", i + 1)
            return max(j + 1, 16) if j >= 0 else len(data)
    return min(len(data), 512)


def _pos(data: bytes, rng: random.Random) -> int:
    """A position, half the time inside the header."""
    if not data:
        return 0
    if rng.random() < 0.5:
        return rng.randrange(max(1, min(len(data), _header_end(data))))
    return rng.randrange(len(data))


def flip_bits(data: bytes, rng: random.Random) -> bytes:
    buf = bytearray(data)
    for _ in range(rng.choice((1, 1, 2, 3, 8))):
        if buf:
            i = _pos(data, rng)
            buf[i] ^= 1 << rng.randrange(8)
    return bytes(buf)


def set_bytes(data: bytes, rng: random.Random) -> bytes:
    buf = bytearray(data)
    for _ in range(rng.choice((1, 2, 4))):
        if buf:
            buf[_pos(data, rng)] = rng.choice(INTERESTING_BYTES)
    return bytes(buf)


def set_int(data: bytes, rng: random.Random, offset: int | None = None, width: int | None = None) -> bytes:
    width = width or rng.choice((1, 2, 4, 8))
    if len(data) < width:
        return data
    if offset is None:
        offset = min(_pos(data, rng), len(data) - width)
    offset = max(0, min(offset, len(data) - width))
    value = rng.choice(INTERESTING_INTS) % (1 << (8 * width))
    order = "little" if rng.random() < 0.8 else "big"
    return data[:offset] + value.to_bytes(width, order) + data[offset + width :]


def truncate(data: bytes, rng: random.Random) -> bytes:
    if len(data) < 2:
        return b""
    r = rng.random()
    if r < 0.3:
        cut = rng.randrange(min(len(data), _header_end(data) + 16))
    elif r < 0.6:
        cut = len(data) - rng.randrange(1, min(len(data), 64) + 1)
    else:
        cut = rng.randrange(len(data))
    return data[:cut]


def insert(data: bytes, rng: random.Random) -> bytes:
    i = _pos(data, rng)
    r = rng.random()
    if r < 0.4:
        blob = bytes(rng.randrange(256) for _ in range(rng.choice((1, 2, 7, 64))))
    elif r < 0.7 and data:
        j = rng.randrange(len(data))
        blob = data[j : j + rng.choice((1, 16, 256, 4096))]
    else:
        blob = bytes([rng.choice(INTERESTING_BYTES)]) * rng.choice((1, 100, 5000))
    return data[:i] + blob + data[i:]


def delete(data: bytes, rng: random.Random) -> bytes:
    if not data:
        return data
    i = _pos(data, rng)
    n = rng.choice((1, 1, 2, 4, 16, 333))
    return data[:i] + data[i + n :]


def duplicate(data: bytes, rng: random.Random) -> bytes:
    if not data:
        return data
    i = rng.randrange(len(data))
    n = rng.choice((8, 64, 1024, len(data)))
    return data[: i + n] + data[i : i + n] * rng.choice((1, 3)) + data[i + n :]


def text_number(data: bytes, rng: random.Random) -> bytes:
    """Replace one number in the header region with a hostile one."""
    head = data[: _header_end(data) if rng.random() < 0.8 else min(len(data), 1 << 16)]
    spots = list(_NUMBER.finditer(head))
    if not spots:
        return set_bytes(data, rng)
    m = rng.choice(spots)
    new = rng.choice(HOSTILE_NUMBERS).encode()
    return data[: m.start()] + new + data[m.end() :]


def text_lines(data: bytes, rng: random.Random) -> bytes:
    """Drop, repeat, swap or blank a line of the header region."""
    end = _header_end(data)
    lines = data[:end].split(b"\n")
    if len(lines) < 2:
        return set_bytes(data, rng)
    i = rng.randrange(len(lines))
    op = rng.randrange(4)
    if op == 0:
        del lines[i]
    elif op == 1:
        lines.insert(i, lines[i])
    elif op == 2:
        j = rng.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
    else:
        words = lines[i].split(b" ")
        words = words[:1] + [rng.choice(HOSTILE_NUMBERS).encode()] * rng.choice((1, 3, 50))
        lines[i] = b" ".join(words)
    return b"\n".join(lines) + data[end:]


def yaml_bomb(data: bytes, rng: random.Random) -> bytes:
    """Deep nesting, alias fan-out, huge numbers or wrong types in a YAML document."""
    r = rng.randrange(6)
    if r == 0:
        depth = rng.choice((100, 1000, 5000, 20000))
        return data + b"\nbomb: " + b"[" * depth + b"]" * depth + b"\n"
    if r == 1:
        depth = rng.choice((5000, 20000))
        return b"[" * depth
    if r == 2:
        lines = [b"a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
        for k in range(1, 12):
            lines.append(b"a%d: &a%d [" % (k, k) + b", ".join([b"*a%d" % (k - 1)] * 10) + b"]")
        return data + b"\n" + b"\n".join(lines) + b"\n"
    if r == 3:
        depth = rng.choice((1000, 5000))
        return data + b"\nbomb: " + b"{a: " * depth + b"1" + b"}" * depth + b"\n"
    if r == 4:
        return text_number(data, rng)
    lines = data.split(b"\n")
    i = rng.randrange(len(lines))
    key = lines[i].split(b":")[0]
    value = rng.choice((b"[1, 2]", b"{a: 1}", b"null", b"yes", b"!!binary AAAA", b"'x'", b"*undefined", b"&"))
    lines[i] = key + b": " + value
    return b"\n".join(lines)


# --------------------------------------------------------------------------- structure-aware

#: (offset, width) of the integer fields of a LAS header (1.0-1.4)
LAS_FIELDS = (
    (94, 2),  # header size
    (96, 4),  # offset to point data
    (100, 4),  # number of VLRs
    (104, 1),  # point format
    (105, 2),  # point record length
    (107, 4),  # legacy point count
    (111, 4),  # legacy points by return[0]
    (235, 8),  # start of first EVLR (1.4)
    (243, 4),  # number of EVLRs (1.4)
    (247, 8),  # point count (1.4)
)


def las_field(data: bytes, rng: random.Random) -> bytes:
    r = rng.random()
    if r < 0.7:
        off, width = rng.choice(LAS_FIELDS)
        return set_int(data, rng, off, width)
    if r < 0.85 and len(data) > 100:  # a VLR header field: record length after header / record id
        hdr = int.from_bytes(data[94:96], "little")
        return set_int(data, rng, hdr + rng.choice((18, 20)), 2)
    # the LAZ chunk table (offset at the start of the point data, table at that offset)
    start = int.from_bytes(data[96:100], "little") if len(data) >= 100 else 0
    if start + 8 > len(data):
        return set_int(data, rng)
    if rng.random() < 0.5:
        return set_int(data, rng, start, 8)
    table = int.from_bytes(data[start : start + 8], "little", signed=True)
    if 0 <= table < len(data) - 8:
        return set_int(data, rng, table + rng.choice((0, 4)), 4)
    return set_int(data, rng, start, 8)


def _png_chunks(data: bytes) -> list[tuple[bytes, bytes]] | None:
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        return None
    pos, chunks = 8, []
    while pos + 8 <= len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        chunks.append((kind, data[pos + 8 : pos + 8 + n]))
        pos += 12 + n
    return chunks


def _png_pack(chunks: list[tuple[bytes, bytes]]) -> bytes:
    out = [b"\x89PNG\r\n\x1a\n"]
    for kind, body in chunks:
        out.append(struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body)))
    return b"".join(out)


def png_chunk(data: bytes, rng: random.Random) -> bytes:
    """Rewrite IHDR fields or the inflated IDAT stream, with valid CRCs (reaches the decoder)."""
    chunks = _png_chunks(data)
    if not chunks:
        return flip_bits(data, rng)
    kinds = [k for k, _ in chunks]
    if rng.random() < 0.5 and b"IHDR" in kinds:
        i = kinds.index(b"IHDR")
        body = chunks[i][1]
        off, width = rng.choice(((0, 4), (4, 4), (8, 1), (9, 1), (12, 1)))
        chunks[i] = (b"IHDR", set_int(body, rng, off, width))
        return _png_pack(chunks)
    idat = b"".join(b for k, b in chunks if k == b"IDAT")
    try:
        raw = zlib.decompress(idat)
    except zlib.error:
        return flip_bits(data, rng)
    raw = rng.choice((flip_bits, truncate, insert, delete))(raw, rng)
    first = kinds.index(b"IDAT") if b"IDAT" in kinds else len(chunks)
    rest = [c for c in chunks if c[0] != b"IDAT"]
    rest.insert(min(first, len(rest)), (b"IDAT", zlib.compress(raw)))
    return _png_pack(rest)


def zip_member(data: bytes, rng: random.Random) -> bytes:
    """Mutate one member of a zip archive (an .npy in an .npz) and re-pack it validly."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            members = [(i, zf.read(i)) for i in zf.infolist()]
    except Exception:
        return flip_bits(data, rng)
    if not members:
        return data
    k = rng.randrange(len(members))
    info, body = members[k]
    members[k] = (
        info,
        rng.choice((text_number, text_number, flip_bits, truncate, set_int, insert))(body, rng),
    )
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", compression=rng.choice((zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED))) as zf:
        for i, b in members:
            zf.writestr(i.filename, b)
    return out.getvalue()


def zip_header(data: bytes, rng: random.Random) -> bytes:
    """Lie in a zip local/central header: sizes, counts, offsets."""
    spots = [m.start() for m in re.finditer(rb"PK\x03\x04|PK\x01\x02|PK\x05\x06", data)]
    if not spots:
        return set_int(data, rng)
    at = rng.choice(spots)
    sig = data[at : at + 4]
    fields = {
        b"PK\x03\x04": ((18, 4), (22, 4), (26, 2), (28, 2)),
        b"PK\x01\x02": ((20, 4), (24, 4), (28, 2), (30, 2), (42, 4)),
        b"PK\x05\x06": ((8, 2), (10, 2), (12, 4), (16, 4)),
    }[sig]
    off, width = rng.choice(fields)
    return set_int(data, rng, at + off, width)


def pcd_compressed_sizes(data: bytes, rng: random.Random) -> bytes:
    """The two uint32 sizes after ``DATA binary_compressed``."""
    i = data.find(b"DATA binary_compressed")
    if i < 0:
        return text_number(data, rng)
    j = data.find(b"\n", i) + 1
    return set_int(data, rng, j + rng.choice((0, 4)), 4)


GENERIC: tuple[Mutator, ...] = (flip_bits, set_bytes, set_int, truncate, insert, delete, duplicate)
TEXT: tuple[Mutator, ...] = (text_number, text_number, text_lines)


def mutators_for(kind: str) -> tuple[Mutator, ...]:
    """The mutator mix for a kind of file (``text-header``, ``las``, ``png``, ``zip``, ``yaml`` …)."""
    extra: dict[str, tuple[Mutator, ...]] = {
        "text-header": TEXT * 2,
        "pcd-compressed": (*TEXT, pcd_compressed_sizes, pcd_compressed_sizes),
        "text": (*TEXT, text_lines),
        "las": (las_field,) * 5,
        "png": (png_chunk,) * 4,
        "tiff": (set_int, set_int),
        "zip": (zip_member, zip_member, zip_member, zip_header),
        "npy": (text_number, text_number, text_lines),
        "yaml": (yaml_bomb, yaml_bomb, text_number, text_lines),
        "raw": (),
    }
    return GENERIC + extra[kind]


def mutate(data: bytes, kind: str, rng: random.Random) -> bytes:
    """One to three mutations of ``data`` chosen for ``kind``."""
    pool = mutators_for(kind)
    for _ in range(rng.choice((1, 1, 1, 2, 3))):
        data = rng.choice(pool)(data, rng)
    return data
