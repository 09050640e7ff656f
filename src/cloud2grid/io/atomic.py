"""Atomic file output: write to temporary files beside the targets, rename when all succeeded.

Only regular files are ever replaced. A target that exists as anything else — a directory,
a character or block device (``/dev/null``), a FIFO, a socket — is refused with an
``OutputError`` before anything is written (and checked again just before the rename), so
``-o /dev/null`` cannot turn the device into a regular file. A symbolic link is followed: the
file it points to is replaced and the link stays a link.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from cloud2grid.core.errors import OutputError

__all__ = ["AtomicGroup", "atomic_group", "atomic_write_bytes", "check_output_target", "resolve_target"]

_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
)


def _special(path: Path) -> str | None:
    """What ``path`` is when it exists and is not a regular file (following links), else None."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror or exc}", path) from exc
    if stat.S_ISREG(mode):
        return None
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def check_output_target(path: str | Path) -> None:
    """Raise ``OutputError`` unless ``path`` is absent or a regular file (links followed).

    Checked before anything is written, so a multi-file group never fails in the middle of
    its final renames and never replaces a device, FIFO, socket or directory.
    """
    p = Path(path)
    kind = _special(p)
    if kind is not None:
        raise OutputError(f"cannot write: the target is {kind}; only regular files are replaced", p)


def resolve_target(path: str | Path) -> Path:
    """The file a write to ``path`` replaces: ``path``, or where its symbolic link(s) lead."""
    p = Path(path)
    if p.is_symlink():
        return Path(os.path.realpath(p))
    return p


class AtomicGroup:
    """Files written together: all appear (renamed into place) or none does.

    ``open(path)`` returns a binary file object backed by a temporary file in
    the target's directory. On success the temporaries are flushed, fsynced and
    renamed over their targets in the order they were opened (so put the file
    that refers to the others — e.g. map.yaml — last); on any error they are
    deleted and the targets are left untouched.
    """

    def __init__(self) -> None:
        self._pending: list[tuple[Path, Path, BinaryIO]] = []

    def open(self, path: str | Path) -> BinaryIO:
        check_output_target(path)
        target = resolve_target(path)
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
        except OSError as exc:
            raise OutputError(f"cannot write: {exc.strerror or exc}", target) from exc
        fh = os.fdopen(fd, "wb")
        self._pending.append((target, Path(tmp), fh))
        return fh

    def write_bytes(self, path: str | Path, data: bytes) -> None:
        """Write the whole file now (flushed, synced and closed at once, so a group of thousands
        of files — a tiled map — holds no open file handles); it appears on commit."""
        target = Path(path)
        fh = self.open(target)
        try:
            fh.write(data)
        except OSError as exc:
            raise OutputError(f"cannot write: {exc.strerror or exc}", target) from exc
        self.close_file(fh, target)

    def close_file(self, fh: BinaryIO, target: Path | None = None) -> None:
        """Flush, sync and close a file of the group early (its rename still waits for commit)."""
        try:
            fh.flush()
            os.fsync(fh.fileno())
        except OSError as exc:
            raise OutputError(f"cannot write: {exc.strerror or exc}", target) from exc
        finally:
            fh.close()

    def _commit(self) -> None:
        for target, _tmp, fh in self._pending:
            if fh.closed:
                continue
            self.close_file(fh, target)
        # Move each existing target aside before renaming the new file over it, so a
        # failure part-way through can put every earlier target back as it was.
        done: list[tuple[Path, Path | None]] = []
        try:
            for target, tmp, _fh in self._pending:
                backup: Path | None = None
                check_output_target(target)  # again: it may have changed since open()
                if target.exists() or target.is_symlink():
                    backup = tmp.with_suffix(".bak")
                    os.replace(target, backup)
                done.append((target, backup))
                os.chmod(tmp, 0o644)
                os.replace(tmp, target)
        except OSError as exc:
            self._rollback(done)
            failed = done[-1][0] if done else self._pending[0][0]
            raise OutputError(f"cannot write: {exc.strerror or exc}", failed) from exc
        except OutputError:
            self._rollback(done)
            raise
        for _target, backup in done:
            if backup is not None:
                backup.unlink(missing_ok=True)
        self._pending.clear()

    def _rollback(self, done: list[tuple[Path, Path | None]]) -> None:
        for target, backup in reversed(done):
            try:
                if backup is not None:
                    os.replace(backup, target)
                elif target.exists():
                    target.unlink()
            except OSError:
                pass

    def _abort(self) -> None:
        for _target, tmp, fh in self._pending:
            fh.close()
            tmp.unlink(missing_ok=True)
        self._pending.clear()


@contextmanager
def atomic_group() -> Iterator[AtomicGroup]:
    """Context manager yielding an ``AtomicGroup`` committed on normal exit."""
    group = AtomicGroup()
    try:
        yield group
        group._commit()
    except BaseException:
        group._abort()
        raise


def atomic_write_bytes(path: str | Path, data: bytes, group: AtomicGroup | None = None) -> None:
    """Write one file atomically, or add it to ``group`` when given."""
    if group is not None:
        group.write_bytes(path, data)
        return
    with atomic_group() as g:
        g.write_bytes(path, data)
