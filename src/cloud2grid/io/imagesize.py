"""Image decoding that cannot be lied into huge allocations and does not print on stderr.

Image dimensions come from the header, checked against the file size before any decoder runs.

OpenCV allocates the full image a header declares (up to 2^30 pixels) before it finds the
data missing, so a 1 KB file claiming 100000 x 100000 pixels costs gigabytes. ``check_image``
reads width, height and bytes per pixel from the header of a PNG, TIFF, BMP, JPEG or
PNM (PBM / PGM / PPM) file and refuses images whose pixels could not come out of the bytes
there are: no image codec OpenCV uses expands more than ``MAX_RATIO`` : 1 (deflate's limit is
about 1032:1). Other formats are refused: their size cannot be checked.

``decode_image`` then decodes with OpenCV while file descriptor 2 is captured: libpng and
libtiff print their complaints straight to stderr ("libpng error: Invalid IHDR data"), and
those lines belong in the error message, not on the user's terminal.
"""

from __future__ import annotations

import os
import re
import struct
import tempfile
import threading
from dataclasses import dataclass

import numpy as np

__all__ = ["MAX_RATIO", "ImageHeader", "ImageSizeError", "check_image", "decode_image", "image_header"]

#: most decoded bytes per file byte accepted (+ ``_SLACK`` for tiny files)
MAX_RATIO = 2000
_SLACK = 4 << 20
# one whitespace character or one comment per repetition: no nested quantifier to backtrack into
_PNM = re.compile(rb"P([1-6])(?:\s|#[^\n\r]*[\n\r])+(\d{1,9})(?:\s|#[^\n\r]*[\n\r])+(\d{1,9})")


class ImageSizeError(ValueError):
    """The header is unreadable, the format unsupported, or the declared size impossible."""


@dataclass(frozen=True)
class ImageHeader:
    format: str
    width: int
    height: int
    bytes_per_pixel: float

    @property
    def nbytes(self) -> int:
        return int(self.width * self.height * self.bytes_per_pixel)


def _png(raw: bytes) -> ImageHeader:
    if len(raw) < 33 or raw[12:16] != b"IHDR":
        raise ImageSizeError("PNG without an IHDR chunk")
    w, h, depth, colour = struct.unpack(">IIBB", raw[16:26])
    channels = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}.get(colour)
    if channels is None or depth not in (1, 2, 4, 8, 16):
        raise ImageSizeError(f"PNG with bit depth {depth} and colour type {colour} is not valid")
    return ImageHeader("PNG", w, h, max(channels * depth / 8, 1.0) if colour != 3 else 3.0)


def _tiff(raw: bytes) -> ImageHeader:
    order = "<" if raw[:2] == b"II" else ">"
    magic = struct.unpack(order + "H", raw[2:4])[0]
    if magic == 43:
        raise ImageSizeError("BigTIFF images are not supported")
    (ifd,) = struct.unpack(order + "I", raw[4:8])
    if not 8 <= ifd <= len(raw) - 2:
        raise ImageSizeError(f"TIFF directory offset {ifd} lies outside the {len(raw)}-byte file")
    (n,) = struct.unpack(order + "H", raw[ifd : ifd + 2])
    if ifd + 2 + 12 * n > len(raw):
        raise ImageSizeError(f"TIFF directory of {n} entries runs past the end of the file")
    tags: dict[int, int] = {}
    for k in range(n):
        tag, kind, count, value = struct.unpack(order + "HHII", raw[ifd + 2 + 12 * k : ifd + 14 + 12 * k])
        if kind == 3 and count >= 1:  # SHORT: the first value is in the low-order bytes of the field
            value = struct.unpack(order + "H", raw[ifd + 10 + 12 * k : ifd + 12 + 12 * k])[0]
        if tag in (256, 257, 277) or (tag == 258 and count == 1):
            tags[tag] = value
        elif tag == 258:  # BitsPerSample for several samples: assume they are equal, at most 64
            tags[tag] = 64
    if 256 not in tags or 257 not in tags:
        raise ImageSizeError("TIFF directory has no ImageWidth / ImageLength")
    bits = tags.get(258, 8)
    samples = tags.get(277, 1)
    if not (1 <= bits <= 64 and 1 <= samples <= 16):
        raise ImageSizeError(f"TIFF with {samples} samples of {bits} bits is not valid")
    return ImageHeader("TIFF", tags[256], tags[257], max(bits * samples / 8, 1.0))


def _bmp(raw: bytes) -> ImageHeader:
    if len(raw) < 30:
        raise ImageSizeError("BMP header is truncated")
    w, h = struct.unpack("<ii", raw[18:26])
    (bpp,) = struct.unpack("<H", raw[28:30])
    return ImageHeader("BMP", abs(w), abs(h), max(bpp / 8, 3.0))


def _jpeg(raw: bytes) -> ImageHeader:
    pos = 2
    while pos + 4 <= len(raw):
        if raw[pos] != 0xFF:
            raise ImageSizeError(f"JPEG marker expected at byte {pos}")
        marker = raw[pos + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7 or marker == 0xFF:
            pos += 1 if marker == 0xFF else 2
            continue
        (length,) = struct.unpack(">H", raw[pos + 2 : pos + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if pos + 10 > len(raw):
                break
            h, w = struct.unpack(">HH", raw[pos + 5 : pos + 9])
            return ImageHeader("JPEG", w, h, float(max(raw[pos + 9], 1)))
        if length < 2:
            raise ImageSizeError(f"JPEG segment at byte {pos} has length {length}")
        pos += 2 + length
    raise ImageSizeError("JPEG without a frame header (SOF)")


def _pnm(raw: bytes) -> ImageHeader:
    m = _PNM.match(raw)
    if m is None:
        raise ImageSizeError("PNM header is malformed")
    kind = int(m.group(1))
    channels = 3 if kind in (3, 6) else 1
    return ImageHeader("PNM", int(m.group(2)), int(m.group(3)), 2.0 * channels)


def image_header(raw: bytes) -> ImageHeader:
    """Format and declared size of an encoded image (ImageSizeError if unsupported or unreadable)."""
    try:
        if raw.startswith(b"\x89PNG\r\n\x1a\n"):
            return _png(raw)
        if raw[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
            return _tiff(raw)
        if raw[:2] == b"BM":
            return _bmp(raw)
        if raw[:3] == b"\xff\xd8\xff":
            return _jpeg(raw)
        if raw[:1] == b"P" and raw[1:2] in b"123456" and len(raw) > 2:
            return _pnm(raw)
    except struct.error:
        raise ImageSizeError("image header is truncated") from None
    shown = raw[:8]
    raise ImageSizeError(
        f"unsupported or unknown image format (starts with {shown!r}); cloud2grid reads PNG, TIFF, "
        "PGM/PPM, BMP and JPEG"
    )


def check_image(raw: bytes) -> ImageHeader:
    """``image_header`` plus the check that the declared pixels fit in the file (see the module doc)."""
    h = image_header(raw)
    if h.width < 1 or h.height < 1:
        raise ImageSizeError(f"{h.format} header says {h.width} x {h.height} pixels: no image")
    limit = MAX_RATIO * len(raw) + _SLACK
    if h.nbytes > limit:
        raise ImageSizeError(
            f"{h.format} header says {h.width} x {h.height} pixels ({h.nbytes:,} bytes decoded), more than "
            f"its {len(raw):,} bytes can hold: the header is corrupt"
        )
    return h


_STDERR_LOCK = threading.Lock()


def decode_image(raw: bytes, flags: int) -> tuple[np.ndarray | None, str]:
    """``cv2.imdecode(raw, flags)`` after ``check_image``; returns (image or None, what the codec printed).

    Raises:
        ImageSizeError: see ``check_image``.
    """
    import cv2

    check_image(raw)
    data = np.frombuffer(raw, dtype=np.uint8)
    with _STDERR_LOCK, tempfile.TemporaryFile() as capture:
        saved = os.dup(2)
        try:
            os.dup2(capture.fileno(), 2)
            img = cv2.imdecode(data, flags)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        capture.seek(0)
        printed = capture.read(4096).decode("utf-8", "replace")
    lines = [ln.strip() for ln in printed.splitlines() if ln.strip()]
    # OpenCV's own "[ WARN:0@0.8] global loadsave.cpp ... imdecode_(''): can't read data: OpenCV(5.1) ...
    # error: (-2) <reason>" lines: keep the reason
    said = "; ".join(ln.rsplit("error: ", 1)[-1][:200] if "global " in ln else ln[:200] for ln in lines[:4])
    return (None if img is None else np.asarray(img)), said
