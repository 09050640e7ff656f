"""Fuzz worker: a child process that runs cases sent by the runner, one at a time.

Protocol: the runner writes ``<target> <case> <master_seed>`` lines to stdin; the worker
answers each with one JSON line on its result pipe (the original stdout; the library's own
stdout goes to stderr). After start-up (imports, one clean read of every seed) it prints
``{"ready": ...}`` and limits its address space (``RLIMIT_AS``) to what it uses then plus
``--mem-limit-mb``, so a reader that allocates from a lying header fails with MemoryError
here instead of eating the machine. The runner treats silence beyond its timeout as a hang
and a dead worker as a crash; this process only classifies exceptions:

* ``ok`` – the call returned;
* ``typed`` – a ``Cloud2GridError`` (what the CLI turns into exit 2/3/4);
* ``untyped`` – any other exception (what the CLI would print as a traceback);
* ``memory`` – a MemoryError anywhere in the exception chain, even wrapped in a typed error.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import resource
import shutil
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path
from typing import Any


def _chain(exc: BaseException) -> list[BaseException]:
    out: list[BaseException] = []
    e: BaseException | None = exc
    while e is not None and e not in out:
        out.append(e)
        e = e.__cause__ or e.__context__
    return out


def classify(exc: BaseException) -> dict[str, Any]:
    from cloud2grid.core.errors import Cloud2GridError

    chain = _chain(exc)
    if any(isinstance(e, MemoryError) for e in chain):
        outcome = "memory"
    elif isinstance(exc, Cloud2GridError):
        outcome = "typed"
    else:
        outcome = "untyped"
    info: dict[str, Any] = {
        "outcome": outcome,
        "error": type(exc).__name__,
        "cause": type(chain[1]).__name__ if len(chain) > 1 else None,
        "message": str(exc)[:400],
    }
    if isinstance(exc, Cloud2GridError):
        info["exit_code"] = exc.exit_code
    if outcome != "typed":
        info["traceback"] = "".join(traceback.format_exception(exc))[-3000:]
    return info


def run_case(target: str, case: int, master_seed: int, workdir: Path, err_path: Path) -> dict[str, Any]:
    """Run one case with fd 2 sent to ``err_path`` (what C libraries print lands there, and the
    runner reads it back when the worker dies)."""
    from tests.fuzz.targets import TARGETS, case_input, write_case

    seed, files = case_input(target, case, master_seed)
    casedir = Path(tempfile.mkdtemp(dir=workdir))
    saved = os.dup(2)
    err_fd = os.open(err_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.dup2(err_fd, 2)
    os.close(err_fd)
    try:
        write_case(casedir, files)
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                TARGETS[target].call(casedir / seed.main)
            info: dict[str, Any] = {"outcome": "ok"}
        except BaseException as exc:
            if isinstance(exc, KeyboardInterrupt):
                raise
            info = classify(exc)
            caught = []
        info["seconds"] = round(time.perf_counter() - t0, 4)
        if caught:
            info["warnings"] = sorted({f"{w.category.__name__}: {str(w.message)[:120]}" for w in caught})
        info["seed"] = seed.name
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)
        shutil.rmtree(casedir, ignore_errors=True)
    printed = err_path.read_bytes()
    if printed:
        info["stderr"] = printed[-600:].decode("utf-8", "replace")
    return info


def _vm_size() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mem-limit-mb", type=int, default=1536)
    ap.add_argument("--targets", default="")
    ap.add_argument("--stderr-file", type=Path, required=True)
    args = ap.parse_args()

    result = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # anything the library prints goes to stderr, never into the protocol
    sys.stdout = sys.stderr

    from tests.fuzz.targets import TARGETS, seeds_of

    base = Path("/dev/shm") if os.access("/dev/shm", os.W_OK) else Path(tempfile.gettempdir())
    workdir = Path(tempfile.mkdtemp(prefix="c2g-fuzz-", dir=base))
    try:
        # warm up: import everything and read every seed once, unmutated
        names = [t for t in args.targets.split(",") if t] or list(TARGETS)
        for name in names:
            t = TARGETS[name]
            if t.selftest:
                continue
            for seed in seeds_of(name):
                d = Path(tempfile.mkdtemp(dir=workdir))
                from tests.fuzz.targets import write_case

                write_case(d, seed.files)
                t.call(d / seed.main)
                shutil.rmtree(d)
        gc.collect()
        if args.mem_limit_mb > 0:
            limit = _vm_size() + args.mem_limit_mb * (1 << 20)
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        result.write(json.dumps({"ready": True, "pid": os.getpid()}) + "\n")
        for n, line in enumerate(sys.stdin):
            target, case, master = line.split()
            info = run_case(target, int(case), int(master), workdir, args.stderr_file)
            result.write(json.dumps(info) + "\n")
            if n % 200 == 199:
                gc.collect()
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
