"""Where numba keeps the compiled kernels: always writable, never stale.

Two problems with numba's own ``cache=True`` locators, both solved here for the functions of
this package (other numba code in the process keeps numba's behaviour):

* **Read-only installs.** numba looks for ``__pycache__`` beside the source, then
  ``$NUMBA_CACHE_DIR``, then the user's cache directory under ``$HOME``; for a service account
  without a writable HOME in a read-only install (a container, a system package) none is
  writable and numba raised "cannot cache function …: no locator available" at import, so every
  command failed. Here the first writable of those is used, else a private directory under the
  system temporary directory (mode 0700, owned by this user, never someone else's), else caching
  is switched off and the kernels compile in memory.
* **Stale kernels.** numba stamps a cached function with the hash of *its own* source file, but
  a kernel compiles in the kernels it calls from other modules (``binning.cell_of`` inside the
  slope kernel). Change the callee — a new release, a patch — and the caller's cache still loads,
  with the old arithmetic inlined: a silently wrong grid. Here every kernel's cache lives in a
  directory named after a digest of *all* kernel sources, and that digest is the source stamp,
  so any change to any kernel recompiles them all.

``ensure_numba_cache()`` runs when ``cloud2grid.kernels`` is imported, before any kernel
module decorates; it installs ``KernelsLocator`` through numba's ``CACHE_LOCATOR_CLASSES``
setting (the environment variable when numba is not imported yet, so importing the kernels
package does not import numba), ahead of numba's own locators, which stay in place for
everything else.
"""

from __future__ import annotations

import hashlib
import os
import stat
import sys
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["cache_dir", "cache_mode", "ensure_numba_cache", "kernel_digest"]

KERNELS = Path(__file__).resolve().parent
_NUMBA_DEFAULT = (
    "UserProvidedCacheLocator,InTreeCacheLocator,UserWideCacheLocator,IPythonCacheLocator,ZipCacheLocator"
)
_LOCATOR = f"{__name__}.KernelsLocator"

_mode: str | None = None
_base: Path | None = None


def kernel_digest(directory: Path = KERNELS) -> str:
    """SHA-256 over the names and contents of the kernel sources (``*.py`` in ``directory``)."""
    h = hashlib.sha256()
    for p in sorted(directory.glob("*.py")):
        h.update(p.name.encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


DIGEST = kernel_digest()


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


def cache_dir() -> Path | None:
    """The directory the kernels are cached in (None when caching is off)."""
    return None if _base is None else _base / f"cloud2grid-kernels-{DIGEST[:16]}"


def _disable_caching() -> None:
    """Make ``cache=True`` a no-op (numba's own NullCache), kernels compile in memory."""
    from numba.core import caching, dispatcher

    def enable_caching(self: object) -> None:
        self._cache = caching.NullCache()  # type: ignore[attr-defined]

    dispatcher.Dispatcher.enable_caching = enable_caching  # type: ignore[method-assign]


def _install_locator() -> None:
    """Put ``KernelsLocator`` first in numba's locator list (environment and, if loaded, config)."""
    numba_mod = sys.modules.get("numba")
    current = os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES") or (
        numba_mod.config.CACHE_LOCATOR_CLASSES if numba_mod is not None else ""
    )
    if _LOCATOR in current:
        return
    value = f"{_LOCATOR},{current or _NUMBA_DEFAULT}"
    os.environ["NUMBA_CACHE_LOCATOR_CLASSES"] = value
    if numba_mod is not None:
        numba_mod.config.CACHE_LOCATOR_CLASSES = value


def ensure_numba_cache() -> str:
    """Choose the kernels' cache directory and install the locator (see the module docstring);
    returns how: ``in-tree``, ``NUMBA_CACHE_DIR``, ``user``, ``tmp`` or ``off``. Once per process;
    numba is imported only when caching has to be switched off."""
    global _mode, _base
    if _mode is not None:
        return _mode
    numba_mod = sys.modules.get("numba")
    given = os.environ.get("NUMBA_CACHE_DIR") or (numba_mod.config.CACHE_DIR if numba_mod else "")
    candidates: list[tuple[str, Path | None]] = [  # numba's own order
        ("NUMBA_CACHE_DIR", Path(given) if given else None),
        ("in-tree", KERNELS / "__pycache__"),
        ("user", _user_cache_dir()),
    ]
    for mode, path in candidates:
        if path is not None and _writable(path):
            _mode, _base = mode, path
            break
    else:
        tmp = _private_tmp_dir()
        if tmp is not None:
            _mode, _base = "tmp", tmp
        else:
            _mode, _base = "off", None
    if _base is not None:
        _install_locator()
    else:
        _disable_caching()
    return _mode


def cache_mode() -> str | None:
    """How the cache was set up in this process (None before ``ensure_numba_cache``)."""
    return _mode


def _make_locator() -> type:
    from numba.core.caching import _CacheLocator

    class KernelsLocator(_CacheLocator):
        """numba cache locator for the functions defined in ``cloud2grid/kernels``."""

        def __init__(self, py_func: Any, py_file: str) -> None:
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno

        def get_cache_path(self) -> str:
            return str(cache_dir())

        def get_source_stamp(self) -> str:
            return DIGEST

        def get_disambiguator(self) -> str:
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> KernelsLocator | None:
            if _base is None or Path(py_file).resolve().parent != KERNELS:
                return None  # not ours: numba's own locators handle it
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()  # type: ignore[no-untyped-call]
            except OSError:
                return None
            return self

    return KernelsLocator


def __getattr__(name: str) -> Any:
    """``KernelsLocator`` is built on first use (numba asks for it by name), so that importing
    this module does not import numba."""
    if name == "KernelsLocator":
        cls = _make_locator()
        globals()[name] = cls
        return cls
    raise AttributeError(name)
