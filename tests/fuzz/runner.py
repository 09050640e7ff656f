"""Fuzz runner: hands cases to worker processes, times them out, restarts crashed workers.

Case ``i`` of a run goes to target ``targets[i % len(targets)]`` as that target's case
``i // len(targets)``, so every target gets the same share and every case can be rebuilt
from (target, case, seed) alone. A case is a failure when the worker

* answers ``untyped`` (an exception that is not a ``Cloud2GridError``) or ``memory``
  (a MemoryError anywhere in the chain: an allocation beyond the worker's limit),
* stays silent longer than ``timeout`` seconds (a hang; the worker is killed), or
* dies (a crash: a signal such as SIGABRT/SIGSEGV, or any exit).

Failing inputs are written to ``out_dir`` (one folder per case with ``info.json``).
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from tests.fuzz.targets import DEFAULT_TARGETS, case_input, write_case

ROOT = Path(__file__).resolve().parents[2]
FAILURES = ("untyped", "memory", "hang", "crash")


@dataclass
class Report:
    cases: int = 0
    seconds: float = 0.0
    outcomes: collections.Counter[str] = field(default_factory=collections.Counter)
    by_target: dict[str, collections.Counter[str]] = field(default_factory=dict)
    errors: collections.Counter[str] = field(default_factory=collections.Counter)
    failures: list[dict[str, Any]] = field(default_factory=list)
    slowest: tuple[float, str] = (0.0, "")
    stderr_cases: collections.Counter[str] = field(default_factory=collections.Counter)
    warning_cases: collections.Counter[str] = field(default_factory=collections.Counter)
    samples: dict[str, list[str]] = field(default_factory=dict)

    @property
    def n_failures(self) -> int:
        return sum(self.outcomes[k] for k in FAILURES)

    def add(self, target: str, case: int, info: dict[str, Any]) -> None:
        self.cases += 1
        outcome = info["outcome"]
        self.outcomes[outcome] += 1
        self.by_target.setdefault(target, collections.Counter())[outcome] += 1
        if outcome == "typed":
            self.errors[
                f"{target}: {info['error']}" + (f" <- {info['cause']}" if info.get("cause") else "")
            ] += 1
        if info.get("seconds", 0.0) > self.slowest[0]:
            self.slowest = (info["seconds"], f"{target} #{case} ({info.get('seed')})")
        if info.get("stderr"):
            self.stderr_cases[target] += 1
            self._sample(f"stderr {target}", info["stderr"][-300:])
        if info.get("warnings"):
            self.warning_cases[target] += 1
            self._sample(f"warning {target}", "; ".join(info["warnings"]))
        if outcome in FAILURES:
            self.failures.append({"target": target, "case": case, **info})

    def _sample(self, key: str, text: str) -> None:
        got = self.samples.setdefault(key, [])
        if len(got) < 3 and text not in got:
            got.append(text)

    def summary(self) -> str:
        rate = self.cases / self.seconds if self.seconds else 0.0
        lines = [
            f"{self.cases} cases in {self.seconds:.0f} s ({rate:.0f}/s): "
            + ", ".join(f"{k} {self.outcomes[k]}" for k in ("ok", "typed", *FAILURES)),
            f"slowest case {self.slowest[0]:.2f} s: {self.slowest[1]}",
        ]
        for t, c in sorted(self.by_target.items()):
            lines.append(f"  {t:10s} " + "  ".join(f"{k} {c[k]}" for k in ("ok", "typed", *FAILURES) if c[k]))
        if self.stderr_cases:
            lines.append(
                "cases that printed to stderr: " + ", ".join(f"{k} {v}" for k, v in self.stderr_cases.items())
            )
        if self.warning_cases:
            lines.append(
                "cases that raised Python warnings: "
                + ", ".join(f"{k} {v}" for k, v in self.warning_cases.items())
            )
        for f in self.failures[:30]:
            msg = f.get("message") or f.get("stderr", "")[-200:]
            lines.append(
                f"FAIL {f['outcome']} {f['target']} #{f['case']} ({f.get('seed')}): {f.get('error', '')} {msg}"
            )
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        return {
            "cases": self.cases,
            "seconds": round(self.seconds, 1),
            "outcomes": dict(self.outcomes),
            "by_target": {k: dict(v) for k, v in self.by_target.items()},
            "typed_errors": dict(self.errors.most_common()),
            "stderr_cases": dict(self.stderr_cases),
            "warning_cases": dict(self.warning_cases),
            "slowest": list(self.slowest),
            "samples": self.samples,
            "failures": self.failures,
        }


class Worker:
    """One worker process and the case it is working on."""

    def __init__(self, targets: list[str], mem_limit_mb: int, startup_timeout: float) -> None:
        self.errfile = Path(tempfile.mkstemp(prefix="c2g-fuzz-stderr-")[1])
        env = {**os.environ, "PYTHONFAULTHANDLER": "1"}
        err = self.errfile.open("wb")  # start-up errors land here; each case then truncates it
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tests.fuzz.worker", "--mem-limit-mb", str(mem_limit_mb),
             "--targets", ",".join(targets), "--stderr-file", str(self.errfile)],
            cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err,
            env=env, text=True, bufsize=1,
        )  # fmt: skip
        err.close()
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.stdin: IO[str] = self.proc.stdin
        self.stdout: IO[str] = self.proc.stdout
        self.case: tuple[str, int] | None = None
        self.deadline = time.monotonic() + startup_timeout
        self.ready = False

    def send(self, target: str, case: int, seed: int, timeout: float) -> None:
        self.case = (target, case)
        self.deadline = time.monotonic() + timeout
        self.stdin.write(f"{target} {case} {seed}\n")
        self.stdin.flush()

    def last_stderr(self) -> str:
        try:
            return self.errfile.read_bytes()[-1500:].decode("utf-8", "replace")
        except OSError:
            return ""

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()
        for fh in (self.stdin, self.stdout):
            with contextlib.suppress(OSError):
                fh.close()
        self.errfile.unlink(missing_ok=True)


def _save(out_dir: Path | None, target: str, case: int, seed: int, info: dict[str, Any]) -> None:
    if out_dir is None:
        return
    s, files = case_input(target, case, seed)
    d = out_dir / f"{target}-{case:06d}-{info['outcome']}"
    d.mkdir(parents=True, exist_ok=True)
    write_case(d, files)
    (d / "info.json").write_text(
        json.dumps({"target": target, "case": case, "seed": seed, "main": s.main, **info}, indent=2)
    )


def run(
    cases: int,
    *,
    seed: int = 0,
    jobs: int = 2,
    timeout: float = 10.0,
    targets: list[str] | None = None,
    out_dir: Path | None = None,
    mem_limit_mb: int = 1536,
    startup_timeout: float = 300.0,
    progress: bool = False,
) -> Report:
    """Run ``cases`` fuzz cases over ``targets`` (default: every format) and report."""
    names = list(targets or DEFAULT_TARGETS)
    report = Report()
    todo = collections.deque(range(cases))
    sel = selectors.DefaultSelector()
    workers: list[Worker] = []
    t0 = time.monotonic()
    next_progress = t0 + 30

    def spawn() -> Worker:
        w = Worker(names, mem_limit_mb, startup_timeout)
        workers.append(w)
        sel.register(w.stdout, selectors.EVENT_READ, w)
        return w

    def retire(w: Worker) -> None:
        sel.unregister(w.stdout)
        workers.remove(w)
        w.stop()

    def feed(w: Worker) -> None:
        if todo:
            i = todo.popleft()
            w.send(names[i % len(names)], i // len(names), seed, timeout)
        else:
            w.case = None

    for _ in range(max(1, min(jobs, cases))):
        spawn()
    try:
        while workers and (todo or any(w.case is not None or not w.ready for w in workers)):
            now = time.monotonic()
            wait = max(0.0, min(w.deadline for w in workers) - now)
            for key, _ in sel.select(timeout=min(wait, 1.0)):
                w = key.data
                line = w.stdout.readline()
                if not line:  # the worker died
                    code = w.proc.wait()
                    if w.case is None:
                        raise RuntimeError(f"fuzz worker died at start-up (exit {code}): {w.last_stderr()}")
                    target, case = w.case
                    sig = -code if code < 0 else None
                    name = signal.Signals(sig).name if sig else f"exit {code}"
                    info = {"outcome": "crash", "error": name, "stderr": w.last_stderr(), "seed": None}
                    report.add(target, case, info)
                    _save(out_dir, target, case, seed, info)
                    retire(w)
                    if todo:
                        spawn()
                    continue
                msg = json.loads(line)
                if msg.get("ready"):
                    w.ready = True
                elif w.case is not None:
                    target, case = w.case
                    report.add(target, case, msg)
                    if msg["outcome"] in FAILURES:
                        _save(out_dir, target, case, seed, msg)
                feed(w)
            now = time.monotonic()
            for w in list(workers):
                if now > w.deadline and (w.case is not None or not w.ready):
                    if not w.ready:
                        raise RuntimeError(
                            f"fuzz worker did not start within {startup_timeout} s: {w.last_stderr()}"
                        )
                    assert w.case is not None
                    target, case = w.case
                    info = {
                        "outcome": "hang",
                        "error": f"no answer within {timeout:g} s",
                        "stderr": w.last_stderr(),
                        "seed": None,
                    }
                    report.add(target, case, info)
                    _save(out_dir, target, case, seed, info)
                    retire(w)
                    if todo:
                        spawn()
            if progress and now > next_progress:
                next_progress = now + 60
                print(
                    f"... {report.cases}/{cases} cases, {report.n_failures} failures",
                    file=sys.stderr,
                    flush=True,
                )
    finally:
        for w in list(workers):
            retire(w)
        report.seconds = time.monotonic() - t0
    return report
