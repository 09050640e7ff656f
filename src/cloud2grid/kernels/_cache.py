"""Where numba keeps the compiled kernels when the install itself is read-only.

``@njit(cache=True)`` looks for a writable cache directory when a kernel module is imported:
``__pycache__`` beside the source, then ``$NUMBA_CACHE_DIR``, then the user's cache directory
under ``$HOME``. For a service account without a writable HOME in a read-only install (a
container, a system package) none is writable and numba raises "cannot cache function …: no
locator available" at import — every command failed. ``ensure_numba_cache()``, run by
``cloud2grid.kernels`` before any kernel module is imported, checks those places the way
numba does and, when none is writable, points numba at a private directory under the system
temporary directory (mode 0700, owned by this user, re-created if anything else is there);
when not even that can be made, caching is switched off and kernels compile in memory. The
user sees correct results either way; only the first-run compile time differs.
"""

from __future__ import annotations

import os
import stat
import sys
import tempfile
from pathlib import Path

__all__ = ["cache_mode", "ensure_numba_cache"]

_mode: str | None = None


def _writable(directory: Path) -> bool:
    """Can a file be created in ``directory`` (made if missing)? The test numba itself makes."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=directory).close()
    except OSError:
        return False
    return True


def _user_cache_dir() -> Path | None:
    """numba's user-wide cache directory (its appdirs rule), without importing numba on Linux."""
    platform: str = sys.platform
    if platform not in ("darwin", "win32"):  # Linux and other unixes: the XDG rule
        base = os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")
        return Path(base) / "numba"
    try:
        from numba.misc.appdirs import AppDirs

        return Path(AppDirs(appname="numba", appauthor=False).user_cache_dir)  # type: ignore[no-untyped-call]
    except Exception:  # numba internals moved: treat as not writable and fall back
        return None


def _private_tmp_dir() -> Path | None:
    """A cache directory under the temp dir that only this user can write (None if impossible)."""
    try:
        base = Path(tempfile.gettempdir())
    except (OSError, FileNotFoundError):
        return None
    uid = os.getuid() if hasattr(os, "getuid") else 0
    path = base / f"cloud2grid-numba-cache-{uid}"
    try:
        path.mkdir(mode=0o700, exist_ok=True)
        st = path.lstat()
        safe = stat.S_ISDIR(st.st_mode) and (not hasattr(os, "getuid") or st.st_uid == uid)
        safe = safe and not (st.st_mode & (stat.S_IWGRP | stat.S_IWOTH))
        if not safe:  # someone else's or a link: never load pickled code from there
            path = Path(tempfile.mkdtemp(prefix="cloud2grid-numba-cache-", dir=base))
    except OSError:
        return None
    return path if _writable(path) else None


def _disable_caching() -> None:
    """Make ``cache=True`` a no-op (numba's own NullCache), kernels compile in memory."""
    from numba.core import caching, dispatcher

    def enable_caching(self: object) -> None:
        self._cache = caching.NullCache()  # type: ignore[attr-defined]

    dispatcher.Dispatcher.enable_caching = enable_caching  # type: ignore[method-assign]


def _set_cache_dir(path: str) -> None:
    os.environ["NUMBA_CACHE_DIR"] = path  # read by numba at import, and by child processes
    if "numba" in sys.modules:  # numba already imported: its config was read then
        sys.modules["numba"].config.CACHE_DIR = path


def ensure_numba_cache() -> str:
    """Pick numba's cache directory (see the module docstring); returns how: ``in-tree``,
    ``NUMBA_CACHE_DIR``, ``user``, ``tmp:<dir>`` or ``off``. Runs once per process and imports
    numba only when caching has to be switched off."""
    global _mode
    if _mode is not None:
        return _mode
    kernels = Path(__file__).resolve().parent
    numba_mod = sys.modules.get("numba")
    given = os.environ.get("NUMBA_CACHE_DIR") or (numba_mod.config.CACHE_DIR if numba_mod else "")
    if given and _writable(Path(given)):
        _mode = "NUMBA_CACHE_DIR"
    elif _writable(kernels / "__pycache__"):
        _mode = "in-tree"
    elif (user := _user_cache_dir()) is not None and _writable(user):
        _mode = "user"
    elif (tmp := _private_tmp_dir()) is not None:
        _set_cache_dir(str(tmp))
        _mode = f"tmp:{tmp}"
    else:
        if given:  # numba would try the unwritable directory first and fail
            _set_cache_dir("")
        _disable_caching()
        _mode = "off"
    return _mode


def cache_mode() -> str | None:
    """How the cache was set up in this process (None before ``ensure_numba_cache``)."""
    return _mode
