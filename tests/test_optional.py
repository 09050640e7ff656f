"""Optional packages are imported lazily and a missing one names its extra."""

from __future__ import annotations

import subprocess
import sys

import pytest

from cloud2grid.core.extras import MissingDependencyError, require


def test_missing_optional_package_names_the_extra() -> None:
    with pytest.raises(MissingDependencyError, match=r"pip install 'cloud2grid\[bench\]'") as info:
        require("surely_not_installed_pkg", "bench", "the Open3D comparison")
    assert info.value.exit_code == 2
    assert "the Open3D comparison needs the optional package 'surely_not_installed_pkg'" in str(info.value)


def test_present_package_is_returned() -> None:
    assert require("json", "bench", "x").dumps([1]) == "[1]"


def test_core_and_cli_import_no_peer_or_ros_package() -> None:
    code = (
        "import sys, cloud2grid, cloud2grid.cli, cloud2grid.pipelines.convert, cloud2grid.methods;"
        "cloud2grid.methods.available();"
        "bad = [m for m in ('open3d', 'pypatchworkpp', 'foxglove', 'rospy', 'rosbags') if m in sys.modules];"
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_core_is_numpy_only() -> None:
    code = (
        "import sys, cloud2grid, cloud2grid.methods, cloud2grid.synthetic;"
        "cloud2grid.methods.available();"
        "io = ('cv2', 'typer', 'rich', 'pypcd4', 'plyfile', 'laspy', 'rosbags');"
        "print(','.join(m for m in io if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
