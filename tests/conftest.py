"""Shared test set-up: where the real data lives, and skipping tests that need it when it is absent.

``SHARED`` is ``../shared/data`` beside the project (the team's real sensor files; CI has it).
Tests that read it are marked ``@pytest.mark.shared`` and are skipped, with the reason, when
it is not there. ``DATA`` is the small permissively licensed copy under tests/data.
"""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
DATA = Path(__file__).resolve().parent / "data"
HAVE_SHARED = (SHARED / "MANIFEST.md").is_file()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if HAVE_SHARED:
        return
    skip = pytest.mark.skip(reason=f"../shared/data not present ({SHARED})")
    for item in items:
        if "shared" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def shared() -> Path:
    """The ../shared/data folder (tests using it are skipped when it is absent)."""
    if not HAVE_SHARED:
        pytest.skip(f"../shared/data not present ({SHARED})")
    return SHARED
