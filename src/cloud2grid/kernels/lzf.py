"""Streaming LZF decompression (the codec of PCD ``binary_compressed``), in bounded memory.

LZF (liblzf) is a byte stream of instructions: a control byte ``c < 32`` copies the next
``c + 1`` literal bytes; otherwise ``len = c >> 5`` (7 = one more length byte follows) and
one offset byte make a back-reference: ``len + 2`` bytes copied from ``((c & 31) << 8) +
offset + 1`` bytes back. References reach at most 8192 bytes back, so a decoder needs only
the last 8 KiB of its output: ``lzf_decode_step`` decodes as much of an input block as fits
in an output buffer that starts with that history, and the caller flushes the rest.

Every read and write is bounds-checked (a corrupt stream is reported, never followed).
"""

from __future__ import annotations

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["LZF_HISTORY", "LZF_MAX_INSTRUCTION", "LzfError", "lzf_decode_step"]

#: bytes of output history a back-reference can reach
LZF_HISTORY = 8192
#: longest instruction in input bytes (a literal run: control byte + 32 bytes)
LZF_MAX_INSTRUCTION = 33
#: most output bytes one instruction produces (a back-reference: 7 + 255 + 2)
_MAX_OUT = 264

#: status codes of ``lzf_decode_step``
NEED_INPUT, OUTPUT_FULL, DONE, BAD_REFERENCE, TRUNCATED = 0, 1, 2, -1, -2


class LzfError(ValueError):
    """The LZF stream is corrupt (a reference before the start, or a truncated instruction)."""


@nb.njit(cache=True, nogil=True)
def _step(
    src: npt.NDArray[np.uint8],
    ip: int,
    end: int,
    final: bool,
    dst: npt.NDArray[np.uint8],
    op: int,
    produced_before: int,
) -> tuple[int, int, int]:
    cap = dst.shape[0]
    while True:
        if ip >= end:
            return ip, op, DONE if final else NEED_INPUT
        if not final and end - ip < LZF_MAX_INSTRUCTION:
            return ip, op, NEED_INPUT
        if cap - op < _MAX_OUT:
            return ip, op, OUTPUT_FULL
        ctrl = np.int64(src[ip])
        if ctrl < 32:
            n = ctrl + 1
            if ip + 1 + n > end:
                return ip, op, TRUNCATED
            for t in range(n):
                dst[op + t] = src[ip + 1 + t]
            ip += 1 + n
            op += n
        else:
            length = ctrl >> 5
            q = ip + 1
            if length == 7:
                if q >= end:
                    return ip, op, TRUNCATED
                length += np.int64(src[q])
                q += 1
            if q >= end:
                return ip, op, TRUNCATED
            back = ((ctrl & 31) << 8) + np.int64(src[q]) + 1
            q += 1
            ref = op - back
            if produced_before + ref < 0 or ref < 0:
                return ip, op, BAD_REFERENCE
            for t in range(length + 2):  # byte by byte: the source may overlap the output
                dst[op + t] = dst[ref + t]
            ip = q
            op += length + 2


def lzf_decode_step(
    src: npt.NDArray[np.uint8],
    ip: int,
    end: int,
    final: bool,
    dst: npt.NDArray[np.uint8],
    op: int,
    produced_before: int,
) -> tuple[int, int, int]:
    """Decode instructions of ``src[ip:end]`` into ``dst`` from ``op``.

    Args:
        src: input buffer; ``final`` says that ``src[end]`` is the end of the stream (else an
            instruction that might continue past ``end`` is left for the next block).
        dst: output buffer (at least ``LZF_HISTORY + 264`` bytes); ``dst[:op]`` holds the most
            recent output (the history references may reach).
        produced_before: bytes of output flushed before ``dst[0]`` (references may not reach
            before the stream's start).

    Returns:
        (ip, op, status): where decoding stopped and why — 0 needs more input, 1 the output
        buffer is full (flush ``dst[:op]`` keeping the last ``LZF_HISTORY`` bytes), 2 done.

    Raises:
        LzfError: a reference reaches before the start of the stream, or the stream ends
            inside an instruction.
    """
    if dst.shape[0] < LZF_HISTORY + _MAX_OUT:
        raise LzfError("LZF output buffer too small")
    ip, op, status = _step(src, int(ip), int(end), bool(final), dst, int(op), int(produced_before))
    if status == BAD_REFERENCE:
        raise LzfError(f"corrupt LZF stream: a back-reference reaches before the start (at input byte {ip})")
    if status == TRUNCATED:
        raise LzfError(f"truncated LZF stream: the last instruction is cut off (at input byte {ip})")
    return ip, op, status
