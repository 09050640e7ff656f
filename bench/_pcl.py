"""The PCL 1.13 reference harness (../shared/tools/pcl_harness) as a peer in our benchmarks.

The harness is a measurement tool, not part of the project: its source stays in ../shared; this
module compiles a copy into ``bench/out/pcl/`` (untracked) with the camera height, tilt and
depth limit of the frame we time, runs it single-threaded on the same frame (written as raw
float32 in the optical frame) and reads its medians. Needs g++ and Debian's ``libpcl-dev``
``libopencv-dev`` (see the harness README); ``available()`` says why not when they are missing.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

HARNESS = Path(__file__).resolve().parents[2] / "shared" / "tools" / "pcl_harness" / "fogg_pcl_ratio.cpp"
_PKGS = "pcl_common pcl_filters pcl_segmentation pcl_features pcl_search pcl_kdtree opencv4"
_LINE = re.compile(r"^(\S.*?)\s+n=\s*(\d+) min=\s*([0-9.]+) med=\s*([0-9.]+) max=\s*([0-9.]+) ms$")


def available() -> str | None:
    """None when the harness can be built here, else the reason it cannot."""
    if not HARNESS.exists():
        return f"{HARNESS} not found"
    if shutil.which("g++") is None or shutil.which("pkg-config") is None:
        return "g++ / pkg-config not installed"
    if subprocess.run(["pkg-config", "--exists", *_PKGS.split()], capture_output=True).returncode != 0:
        return "PCL / OpenCV development packages not installed (apt-get install libpcl-dev libopencv-dev)"
    return None


def _patched(height: float, tilt_deg: float, depth_max: float) -> str:
    """The harness source with our frame's camera height and tilt (its floor cut) and depth limit
    (its PassThrough and manual filter), as its README says to edit them."""
    src = HARNESS.read_text()
    t = math.radians(tilt_deg)
    up = f"static const float UP[3] = {{0.0f, {-math.cos(t)!r}f, {-math.sin(t)!r}f}};"
    src, n1 = re.subn(r"static const float UP\[3\] = \{[^}]*\};", up, src)
    src, n2 = re.subn(
        r"static const float CAM_H = [0-9.]+f;", f"static const float CAM_H = {height!r}f;", src
    )
    src, n3 = re.subn(r"std::nextafter\(1\.8f, 0\.0f\)", f"std::nextafter({depth_max!r}f, 0.0f)", src)
    src, n4 = re.subn(r"p\.z < 1\.8f", f"p.z < {depth_max!r}f", src)
    if (n1, n2, n3, n4) != (1, 1, 1, 1):
        raise RuntimeError(f"the PCL harness changed: cannot set the frame geometry in {HARNESS}")
    return src


def build(out: Path, height: float, tilt_deg: float, depth_max: float) -> Path:
    """The harness binary for this geometry (compiled once into ``out``, ~10 s)."""
    src = _patched(height, tilt_deg, depth_max)
    tag = hashlib.sha1(src.encode()).hexdigest()[:12]
    out.mkdir(parents=True, exist_ok=True)
    exe = out / f"fogg_pcl_{tag}"
    if exe.exists():
        return exe
    cpp = out / f"fogg_pcl_{tag}.cpp"
    cpp.write_text(src)
    flags = subprocess.run(
        ["pkg-config", "--cflags", "--libs", *_PKGS.split()], capture_output=True, text=True
    )
    cmd = ["g++", "-O2", "-std=c++17", "-fopenmp", "-o", str(exe), str(cpp), *flags.stdout.split()]
    subprocess.run(cmd, check=True, capture_output=True)
    return exe


def frame_file(xyz_optical: np.ndarray, out: Path) -> Path:
    """The organized 640 × 480 frame in the harness's input format (raw little-endian float32)."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "frame.f32"
    np.ascontiguousarray(xyz_optical, dtype="<f4").tofile(path)
    return path


def run(exe: Path, frame: Path, runs: int) -> dict[str, Any]:
    """The harness's medians (ms) by stage name and its summary line (points, voxels, clusters)."""
    env = {**os.environ, "FOGG_ONLY": "1", "OMP_NUM_THREADS": "1"}
    p = subprocess.run([str(exe), str(frame), str(runs), "0", "1"], capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise RuntimeError(f"PCL harness failed: {p.stderr.strip()[-500:]}")
    stages: dict[str, dict[str, float]] = {}
    summary = ""
    for line in p.stdout.splitlines():
        m = _LINE.match(line.strip())
        if m:
            stages[m.group(1).strip()] = {
                "n": int(m.group(2)), "min": float(m.group(3)), "median": float(m.group(4)), "max": float(m.group(5)),
            }  # fmt: skip
        elif line.startswith("valid "):
            summary = line.strip()
    return {"stages": stages, "summary": summary}
