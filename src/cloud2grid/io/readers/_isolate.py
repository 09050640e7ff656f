"""Run a native decoder where a corrupt stream cannot take the process down.

``decode_isolated(fill, nbytes, ...)`` forks; the child calls ``fill(buffer)`` on an anonymous
shared mapping of ``nbytes`` and exits; the parent gets the filled mapping back. A decoder
that aborts (lazrs requests a 32 GB allocation for a corrupt chunk table and calls
``abort()``), segfaults, raises or runs past ``timeout`` only ends the child, and the parent
raises ``IsolatedDecodeError`` saying which. The child's address space is limited so a corrupt
stream cannot make it eat the machine either.

Where ``os.fork`` does not exist (Windows) the decoder runs in-process.
"""

from __future__ import annotations

import contextlib
import faulthandler
import mmap
import os
import resource
import select
import signal
import time
import warnings
from collections.abc import Callable

__all__ = ["IsolatedDecodeError", "decode_isolated"]

#: extra address space the child may use beyond the parent's, bytes
CHILD_HEADROOM = 2 << 30


class IsolatedDecodeError(Exception):
    """The decoder failed in the child: it raised (``message``), was killed by a signal, or timed out."""


def _vm_size() -> int:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def decode_isolated(
    fill: Callable[[memoryview], None], nbytes: int, *, timeout: float, what: str = "decoder"
) -> mmap.mmap:
    """``fill`` a fresh ``nbytes`` buffer in a child process and return it (see the module doc).

    Raises:
        IsolatedDecodeError: the child raised, died of a signal or exceeded ``timeout`` seconds.
        MemoryError: the buffer itself cannot be mapped.
    """
    try:
        buf = mmap.mmap(-1, max(nbytes, 1))
    except (OSError, OverflowError, ValueError) as exc:
        raise MemoryError(f"cannot map {nbytes} bytes for the {what}: {exc}") from None
    if not hasattr(os, "fork"):  # pragma: no cover - Windows
        try:
            fill(memoryview(buf)[:nbytes])
        except Exception as exc:
            raise IsolatedDecodeError(f"{type(exc).__name__}: {exc}") from None
        return buf
    r, w = os.pipe()
    er, ew = os.pipe()  # the child's stderr (a Rust abort explains itself there)
    limit = _vm_size() + CHILD_HEADROOM
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # "use of fork() may lead to deadlocks"
        pid = os.fork()
    if pid == 0:  # child: fill the buffer, report, and leave without running any parent cleanup
        code = 0
        try:
            faulthandler.disable()  # a crash dump would go to the parent's terminal (pytest keeps its own fd)
            os.close(r)
            os.close(er)
            os.dup2(ew, 2)
            if limit > CHILD_HEADROOM:
                with contextlib.suppress(ValueError, OSError):
                    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
            fill(memoryview(buf)[:nbytes])
            msg = b"ok"
        except BaseException as exc:
            msg = f"{type(exc).__name__}: {exc}".encode("utf-8", "replace")[:4000]
            code = 1
        try:
            os.write(w, msg)
        finally:
            os._exit(code)
    os.close(w)
    os.close(ew)
    deadline = time.monotonic() + timeout
    got: dict[int, list[bytes]] = {r: [], er: []}
    open_fds = [r, er]
    try:
        while open_fds:
            left = deadline - time.monotonic()
            if left <= 0:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                pid = 0
                buf.close()
                raise IsolatedDecodeError(f"the {what} did not finish within {timeout:.0f} s")
            ready, _, _ = select.select(open_fds, [], [], min(left, 1.0))
            for fd in ready:
                data = os.read(fd, 65536)
                if not data:
                    open_fds.remove(fd)
                elif sum(map(len, got[fd])) < 65536:
                    got[fd].append(data)
        _, status = os.waitpid(pid, 0)
        pid = 0
    finally:
        os.close(r)
        os.close(er)
        if pid:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
    text = b"".join(got[r]).decode("utf-8", "replace")
    if os.WIFSIGNALED(status):
        buf.close()
        sig = os.WTERMSIG(status)
        name = signal.Signals(sig).name if sig in signal.Signals._value2member_map_ else str(sig)
        printed = b"".join(got[er]).decode("utf-8", "replace").strip().splitlines()
        why = f": {printed[0][:200]}" if printed else ""
        raise IsolatedDecodeError(f"the {what} crashed ({name}){why}")
    if text != "ok":
        buf.close()
        raise IsolatedDecodeError(text or f"the {what} exited with status {os.WEXITSTATUS(status)}")
    return buf
