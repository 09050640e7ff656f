"""Shared test set-up: where the real data lives, and skipping tests that need it when it is absent.

``SHARED`` is ``../shared/data`` beside the project (the team's real sensor files; CI has it).
Tests that read it are marked ``@pytest.mark.shared`` and are skipped, with the reason, when
it is not there. ``DATA`` is the small permissively licensed copy under tests/data.

The reader tests (test_readers*.py, one file per format) share ``expect`` (a reader error of
exactly this type whose message is "<path>: <problem>"), ``assert_bounds``, ``write`` (bytes
to a file under tmp_path) and ``xyz_struct`` (a small structured x/y/z array).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import InputError
from cloud2grid.io.readers import read_cloud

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


# --------------------------------------------------------------------------- reader test helpers


def expect(exc_type: type[InputError], path: Path, problem: str, **kwargs: str) -> InputError:
    """read_cloud(path) must raise exc_type with a message '<path>: <problem regex>'."""
    with pytest.raises(exc_type, match="^" + re.escape(f"{path}: ") + problem) as info:
        read_cloud(path, **kwargs)
    assert type(info.value) is exc_type
    assert info.value.path == path
    return info.value


def assert_bounds(cloud: PointCloud, lo: list[float], hi: list[float], atol: float = 1e-4) -> None:
    got_lo, got_hi = cloud.bounds()
    np.testing.assert_allclose(got_lo, lo, atol=atol, rtol=0)
    np.testing.assert_allclose(got_hi, hi, atol=atol, rtol=0)


def write(tmp_path: Path, name: str, content: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(content)
    return path


def xyz_struct(n: int, names: tuple[str, ...] = ("x", "y", "z")) -> np.ndarray:
    arr = np.zeros(n, dtype=[(c, "<f4") for c in names])
    for i, c in enumerate(names):
        arr[c] = np.arange(n) + i
    return arr
