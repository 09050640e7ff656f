"""Fuzzing the readers: seeded mutations of the small real files in tests/data (and of files
the library writes itself: maps, grid archives, configs, camera_info), each case run in a
worker process with a 10 s timeout and a memory limit, so that hangs, crashes (signals) and
runaway allocations count as failures next to untyped exceptions.

CI runs a few hundred cases (tests/test_fuzz.py). On demand::

    .venv/bin/python -m tests.fuzz --cases 100000 --jobs 2 --out fuzz-failures

prints the outcome per target and exits 1 when any case failed; ``--json FILE`` writes the
full report, ``--targets pcd,laz`` restricts the formats, ``--seed N`` gives another run.
"""
