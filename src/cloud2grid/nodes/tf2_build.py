"""Generate and compile ``tf2_msgs/msg/TFMessage`` into a ROS 2 wheels environment.

The ROS 2 Jazzy wheels have rclpy, geometry_msgs … but no tf2_msgs, and rclpy has
no dynamic-type subscriptions, so /tf and /tf_static need a compiled type support.
The wheels do carry the rosidl generators and ament_cmake, and lay the venv out as
an ament prefix (``include/``, ``share/*/cmake``, ``lib/``): the one-line package in
``tf2_msgs/`` beside this file is built with cmake and a C/C++ compiler and installed
into that prefix (about 10 s). Its definition is upstream's, so the type hash is
stock Jazzy's and real tf2_ros broadcasters match it.

    cloud2grid ros2 --build-tf2-msgs        # or: python -m cloud2grid.nodes.tf2_build
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from cloud2grid.core.errors import ConfigError

__all__ = ["PACKAGE_DIR", "TYPE_HASH", "build_tf2_msgs", "have_tf2_msgs", "main"]

PACKAGE_DIR = Path(__file__).with_name("tf2_msgs")
#: RIHS01 hash of stock Jazzy tf2_msgs/msg/TFMessage (what the build must reproduce)
TYPE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def have_tf2_msgs(python: str = sys.executable) -> bool:
    """Whether ``python`` imports tf2_msgs.msg.TFMessage."""
    r = subprocess.run([python, "-c", "from tf2_msgs.msg import TFMessage"], capture_output=True)
    return r.returncode == 0


def build_tf2_msgs(prefix: str | Path = sys.prefix, python: str = sys.executable, jobs: int = 2) -> Path:
    """Configure, compile and install tf2_msgs into ``prefix`` (the venv holding the wheels).

    Returns the installed TFMessage type description (``share/tf2_msgs/msg/TFMessage.json``).

    Raises:
        ConfigError: no cmake / compiler, the wheels or their generators are missing, or the
            build failed (the message ends with the tail of the build log).
    """
    prefix = Path(prefix)
    for tool in ("cmake", "cc", "c++"):
        if shutil.which(tool) is None:
            raise ConfigError(f"building tf2_msgs needs {tool!r} (Debian: apt-get install cmake g++)")
    if not (prefix / "share" / "rosidl_default_generators").is_dir():
        raise ConfigError(
            f"{prefix} has no rosidl generators: install the extra first, pip install 'cloud2grid[ros2]'"
        )
    env = dict(os.environ, PATH=f"{prefix / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}")
    with tempfile.TemporaryDirectory(prefix="cloud2grid-tf2-msgs-") as tmp:
        src, build = Path(tmp) / "tf2_msgs", Path(tmp) / "build"
        shutil.copytree(PACKAGE_DIR, src)
        steps = [
            ["cmake", "-S", str(src), "-B", str(build), f"-DCMAKE_PREFIX_PATH={prefix}",
             f"-DCMAKE_INSTALL_PREFIX={prefix}", f"-DPython3_EXECUTABLE={python}", "-DBUILD_TESTING=OFF",
             "-DCMAKE_BUILD_TYPE=Release"],
            ["cmake", "--build", str(build), "-j", str(jobs)],
            ["cmake", "--install", str(build)],
        ]  # fmt: skip
        for cmd in steps:
            r = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if r.returncode:
                tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-15:])
                raise ConfigError(f"building tf2_msgs failed at `{' '.join(cmd[:2])}`:\n{tail}")
    desc = prefix / "share" / "tf2_msgs" / "msg" / "TFMessage.json"
    if not desc.is_file() or TYPE_HASH not in desc.read_text(encoding="utf-8"):
        raise ConfigError(f"tf2_msgs was built but its type hash is not {TYPE_HASH} ({desc})")
    if not have_tf2_msgs(python):
        raise ConfigError(f"tf2_msgs was built into {prefix} but {python} cannot import it")
    return desc


def main() -> int:
    """Build into the running interpreter's environment; exit 0 on success, 2 on failure."""
    try:
        desc = build_tf2_msgs()
    except ConfigError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2
    print(f"tf2_msgs built and installed into {sys.prefix} (type description {desc})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
