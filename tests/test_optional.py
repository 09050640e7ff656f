"""Imports are light and lazy: the core is numpy-only, each reader loads its library when it runs,
and a missing optional package names the extra that installs it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from cloud2grid.core.extras import MissingDependencyError, require
from tests.conftest import DATA


def _loaded(code: str) -> set[str]:
    probe = f"import sys\n{code}\nprint(' '.join(sorted({{m.split('.')[0] for m in sys.modules}})))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def _modules_after(code: str) -> set[str]:
    """Top-level names of the modules a fresh interpreter loads for ``code`` beyond what it loads
    at start-up anyway (site hooks such as a .pth importing certifi are not ours)."""
    return _loaded(code) - _loaded("pass")


def _third_party(mods: set[str]) -> set[str]:
    stdlib = set(sys.stdlib_module_names) | {"_distutils_hack", "sitecustomize", "usercustomize"}
    return {m for m in mods if m not in stdlib and not m.startswith("_") and m != "cloud2grid"}


def test_missing_optional_package_names_the_extra() -> None:
    with pytest.raises(MissingDependencyError, match=r"pip install 'cloud2grid\[bench\]'") as info:
        require("surely_not_installed_pkg", "bench", "the Open3D comparison")
    assert info.value.exit_code == 2
    assert "the Open3D comparison needs the optional package 'surely_not_installed_pkg'" in str(info.value)


def test_import_cloud2grid_loads_nothing_heavy() -> None:
    assert _third_party(_modules_after("import cloud2grid")) == set()


#: every module of the numpy-only core, imported and used: a lazy import inside a function counts too
CORE_IN_USE = """
import pkgutil, importlib, numpy as np
import cloud2grid.core as core
for m in pkgutil.iter_modules(core.__path__):
    if m.name != "safeyaml":  # YAML limits: loads PyYAML when a YAML file is read (by io and pipelines)
        importlib.import_module("cloud2grid.core." + m.name)
from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.grid import GridSpec, OccupancyGrid, merge_grids
xyz = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.5], [np.nan, 0.0, 0.0]], np.float32)
cloud = PointCloud(xyz, fields={"i": np.arange(3.0)})
lo, hi = cloud.valid().bounds()
spec = GridSpec.fit(cloud.valid().xyz, 0.5)
grid = OccupancyGrid.unknown(spec)
merge_grids(merge_grids(None, grid), grid).counts()
spec.world_to_cell(cloud.valid().xyz[:, :2])
"""


def test_core_is_numpy_only() -> None:
    assert _third_party(_modules_after(CORE_IN_USE)) == {"numpy"}


def test_the_import_probe_sees_a_heavy_import() -> None:
    """The probe above would fail if the core pulled in numba, scipy or OpenCV."""
    for module, name in (("numba", "numba"), ("scipy.spatial", "scipy"), ("cv2", "cv2")):
        assert name in _third_party(_modules_after(CORE_IN_USE + f"import {module}\n")), module


def test_reading_npy_imports_no_other_format_library() -> None:
    mods = _modules_after(f"import cloud2grid as c; c.read({str(DATA / 'fastgicp_sub.npy')!r})")
    assert not mods & {"laspy", "lazrs", "pypcd4", "plyfile", "cv2", "rosbags", "numba", "scipy", "pydantic"}


def test_cli_imports_no_peer_or_ros_package() -> None:
    mods = _modules_after("import cloud2grid.cli, cloud2grid.methods; cloud2grid.methods.get_method('slope')")
    assert not mods & {"open3d", "pypatchworkpp", "rospy", "rclpy", "rosbags", "laspy", "cv2"}


def test_missing_format_library_names_its_extra(tmp_path: Path) -> None:
    code = (
        "import sys; sys.modules['laspy'] = None\n"  # as if the [las] extra were not installed
        "import cloud2grid as c\n"
        "from cloud2grid.core.extras import MissingDependencyError\n"
        "try:\n"
        f"    c.read({str(DATA / 'autzen_sub.las')!r})\n"
        "except MissingDependencyError as e:\n"
        "    print('MISSING', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("MISSING") and "pip install 'cloud2grid[las]'" in out.stdout
