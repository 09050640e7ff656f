"""Fuzzing in CI: a few hundred mutated inputs over every format, each in a worker process.

The full run (10^5 cases) is on demand: ``.venv/bin/python -m tests.fuzz --cases 100000``
(see tests/fuzz/__init__.py); its figure is in the README.
"""

from __future__ import annotations

import os

import pytest

from tests.fuzz.runner import run
from tests.fuzz.targets import DEFAULT_TARGETS, TARGETS, case_input, seeds_of

#: cases per CI run (spread evenly over the targets); C2G_FUZZ_CASES overrides
CI_CASES = int(os.environ.get("C2G_FUZZ_CASES", str(40 * len(DEFAULT_TARGETS))))


def test_harness_reports_each_kind_of_failure() -> None:
    """The harness itself: a hang, a crash, an untyped error and a runaway allocation are each
    caught and named, and a well-behaved target passes."""
    names = ["selftest-ok", "selftest-hang", "selftest-crash", "selftest-untyped", "selftest-memory"]
    report = run(len(names) * 2, targets=names, timeout=3.0, jobs=2, startup_timeout=120)
    got = {t: dict(c) for t, c in report.by_target.items()}
    assert got == {
        "selftest-ok": {"ok": 2},
        "selftest-hang": {"hang": 2},
        "selftest-crash": {"crash": 2},
        "selftest-untyped": {"untyped": 2},
        "selftest-memory": {"memory": 2},
    }
    crashes = [f for f in report.failures if f["outcome"] == "crash"]
    assert all(f["error"] == "SIGABRT" for f in crashes)
    assert report.n_failures == 8


def test_cases_are_reproducible_and_mutated() -> None:
    for target in DEFAULT_TARGETS:
        seeds = seeds_of(target)
        assert seeds, target
        first = case_input(target, 3, 11)
        again = case_input(target, 3, 11)
        assert first[1] == again[1]
        changed = sum(case_input(target, k, 11)[1] != dict(seeds[k % len(seeds)].files) for k in range(20))
        assert changed >= 18, f"{target}: only {changed} of 20 cases differ from their seed"


@pytest.mark.parametrize("seed", [20241215])
def test_fuzz_every_format_no_untyped_error_hang_or_crash(seed: int) -> None:
    report = run(CI_CASES, seed=seed, jobs=2, timeout=10.0, startup_timeout=300)
    print(report.summary())
    assert report.cases == CI_CASES
    assert set(report.by_target) == set(DEFAULT_TARGETS)
    assert report.n_failures == 0, report.summary()
    # every target sees damaged inputs it refuses and inputs it still reads
    for target in DEFAULT_TARGETS:
        assert report.by_target[target]["typed"] > 0, target
    assert not report.stderr_cases, f"libraries printed on stderr: {report.samples}"
    assert not report.warning_cases, f"Python warnings escaped: {report.samples}"


def test_targets_cover_every_registered_reader() -> None:
    from pathlib import Path

    from cloud2grid.io.readers import READERS, format_for

    format_for(Path("x.pcd"))  # loads the built-in readers
    mains = {Path(s.main).suffix for t in DEFAULT_TARGETS for s in seeds_of(t)}
    for reader in READERS.values():
        assert mains & set(reader.suffixes), f"no fuzz seed for the {reader.name} reader"
    assert set(TARGETS) >= {"map", "config", "camera", "gridnpz"}
