"""Regenerate the reader test files in tests/data from the real scans in ../shared/data.

Usage: python tests/data/make_test_data.py [SHARED_DATA_DIR]

Every file is a small, deterministic crop or subsample (fixed strides, no
randomness) of a permissively licensed real scan; LICENSES.md names the
source of each and licenses/ holds the licence texts, which this script
copies too. It reads the sources with pypcd4 / laspy directly (not with
cloud2grid), so the test expectations do not depend on the code under test.
Nothing from KITTI / SemanticKITTI (non-commercial licence) is used.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import laspy
import numpy as np
import plyfile
from pypcd4.pypcd4 import Encoding
from pypcd4.pypcd4 import PointCloud as PcdCloud

HERE = Path(__file__).resolve().parent
DEFAULT_SHARED = HERE.parents[2] / "shared" / "data"

FASTGICP_STRIDE = 64  # 69088 points -> 1080
VLP16_STRIDE = 16  # 14831 points -> 927
AUTZEN_STRIDE = 100  # 110000 points -> 1100
NEBRASKA_STRIDE = 20  # 25408 points -> 1271
OFFICE1_WINDOW = (slice(368, 416), slice(224, 288))  # 48 rows x 64 columns of the 480x640 image
PATCHWORK_WINDOW = (slice(56, 72), slice(900, 1020))  # 16 rings x 120 columns of 128x1875
LICENCES = (
    "PointCloudLibrary_pcl_LICENSE.txt",
    "koide3_fast_gicp_LICENSE.txt",
    "tier4_nebula_LICENSE.txt",
    "laspy_laspy_LICENSE.txt",
    "LimHyungTae_patchwork_LICENSE.txt",
)


def _pcd(points: dict[str, np.ndarray], path: Path, encoding: Encoding, **meta: object) -> None:
    names = list(points)
    cloud = PcdCloud.from_points([points[n] for n in names], names, [points[n].dtype for n in names])
    if meta:
        cloud.metadata = cloud.metadata.derive(**meta)
    cloud.save(path, encoding=encoding)


def _structured(points: dict[str, np.ndarray]) -> np.ndarray:
    out = np.empty(len(next(iter(points.values()))), dtype=[(n, a.dtype) for n, a in points.items()])
    for n, a in points.items():
        out[n] = a
    return out


def _ply(points: dict[str, np.ndarray], path: Path, text: bool, byte_order: str, source: str) -> None:
    element = plyfile.PlyElement.describe(_structured(points), "vertex")
    comments = [f"derived from {source} (subsample written by tests/data/make_test_data.py)"]
    plyfile.PlyData([element], text=text, byte_order=byte_order, comments=comments).write(str(path))


def fastgicp(shared: Path) -> None:
    """HDL-32E scan (fast_gicp, BSD-3): the same 1080 points in seven formats."""
    src = PcdCloud.from_path(shared / "lidar" / "fastgicp_251370668.pcd").pc_data[::FASTGICP_STRIDE]
    pts = {n: np.ascontiguousarray(src[n], dtype=np.float32) for n in ("x", "y", "z", "intensity")}
    _pcd(pts, HERE / "fastgicp_sub.pcd", Encoding.BINARY)
    _pcd(pts, HERE / "fastgicp_sub_ascii.pcd", Encoding.ASCII)
    _ply(pts, HERE / "fastgicp_sub_ascii.ply", True, "=", "fast_gicp data/251370668.pcd")
    _ply(pts, HERE / "fastgicp_sub_le.ply", False, "<", "fast_gicp data/251370668.pcd")
    table = np.column_stack([pts[n] for n in ("x", "y", "z", "intensity")]).astype(np.float32)
    np.save(HERE / "fastgicp_sub.npy", table)
    np.savetxt(HERE / "fastgicp_sub.xyz", table, fmt="%.9g")
    table.astype("<f4").tofile(HERE / "fastgicp_sub.bin")


def office1(shared: Path) -> None:
    """Kinect frame (PCL, BSD-3): an organized 64x48 crop with NaNs, binary_compressed and PCL-style ascii."""
    src = PcdCloud.from_path(shared / "rgbd" / "pcl_office1.pcd")
    grid = src.pc_data.reshape(src.metadata.height, src.metadata.width)[OFFICE1_WINDOW].reshape(-1)
    pts = {n: np.ascontiguousarray(grid[n], dtype=np.float32) for n in ("x", "y", "z", "rgb")}
    h, w = grid.size // 64, 64
    viewpoint = src.metadata.viewpoint
    _pcd(pts, HERE / "office1_crop.pcd", Encoding.BINARY_COMPRESSED, width=w, height=h, viewpoint=viewpoint)
    # PCL's own ascii writer declares rgb as TYPE U and prints the packed bits as an integer.
    header = "\n".join(
        [
            "# .PCD v0.7 - Point Cloud Data file format",
            "VERSION 0.7",
            "FIELDS x y z rgb",
            "SIZE 4 4 4 4",
            "TYPE F F F U",
            "COUNT 1 1 1 1",
            f"WIDTH {w}",
            f"HEIGHT {h}",
            "VIEWPOINT " + " ".join(f"{v:g}" for v in viewpoint),
            f"POINTS {w * h}",
            "DATA ascii",
        ]
    )
    rows = _structured({"x": pts["x"], "y": pts["y"], "z": pts["z"], "rgb": pts["rgb"].view(np.uint32)})
    np.savetxt(
        HERE / "office1_crop_ascii.pcd", rows, fmt=["%.9g", "%.9g", "%.9g", "%u"], header=header, comments=""
    )
    # The finite points as a big-endian PLY with unpacked colour.
    ok = np.isfinite(pts["x"])
    rgb = pts["rgb"][ok].view(np.uint32)
    colour = {
        "red": ((rgb >> 16) & 0xFF).astype(np.uint8),
        "green": ((rgb >> 8) & 0xFF).astype(np.uint8),
        "blue": (rgb & 0xFF).astype(np.uint8),
    }
    xyz = {n: pts[n][ok] for n in ("x", "y", "z")}
    _ply({**xyz, **colour}, HERE / "office1_crop_rgb_be.ply", False, ">", "PCL test/office1.pcd")


def vlp16(shared: Path) -> None:
    """VLP-16 scan (nebula, Apache-2.0): 927 points with ten mixed-type fields as PCD, structured NPY, CSV."""
    src = PcdCloud.from_path(shared / "lidar" / "nebula_velodyne_vlp16_1673400472138016708.pcd")
    data = src.pc_data[::VLP16_STRIDE]
    pts = {n: np.ascontiguousarray(data[n]) for n in data.dtype.names or ()}
    _pcd(pts, HERE / "vlp16_sub.pcd", Encoding.BINARY)
    np.save(HERE / "vlp16_sub_structured.npy", _structured(pts))
    cols = ("x", "y", "z", "intensity", "channel")
    table = np.column_stack([pts[n].astype(np.float64) for n in cols])
    np.savetxt(
        HERE / "vlp16_sub.csv",
        table,
        fmt=["%.9g", "%.9g", "%.9g", "%d", "%d"],
        delimiter=",",
        header="# VLP-16 subsample (tier4/nebula, Apache-2.0), see LICENSES.md\n" + ",".join(cols),
        comments="",
    )


def patchwork(shared: Path) -> None:
    """128-beam scan (patchwork, MIT): organized 16x120 crop, binary_compressed with F8/U1/U2 fields."""
    src = PcdCloud.from_path(shared / "lidar" / "patchwork_128beam_000002.pcd")
    grid = src.pc_data.reshape(src.metadata.height, src.metadata.width)[PATCHWORK_WINDOW]
    h, w = grid.shape
    flat = grid.reshape(-1)
    pts = {n: np.ascontiguousarray(flat[n]) for n in flat.dtype.names or ()}
    _pcd(pts, HERE / "patchwork_crop.pcd", Encoding.BINARY_COMPRESSED, width=w, height=h)


def _local_origin(las: laspy.LasData) -> np.ndarray:
    xyz = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])
    lo = xyz.min(axis=0)
    big = np.abs(xyz).max(axis=0) > 1e5
    return np.where(big, np.floor(lo / 100.0) * 100.0, 0.0)


def _las_subsample(src: Path, stride: int) -> laspy.LasData:
    las = laspy.read(str(src))
    sub = laspy.LasData(las.header)
    # index array: a contiguous copy that keeps the scales (.copy() drops them, a slice is not contiguous)
    sub.points = las.points[np.arange(0, len(las.points), stride)]
    return sub


def las_files(shared: Path) -> None:
    """Autzen (laspy, BSD-2) as LAZ, LAS and NPZ; Nebraska (laspy, BSD-2) as LAS 1.4 and text."""
    autzen = _las_subsample(shared / "als" / "laspy_autzen_trim.laz", AUTZEN_STRIDE)
    autzen.write(str(HERE / "autzen_sub.laz"))
    autzen.write(str(HERE / "autzen_sub.las"))
    origin = _local_origin(autzen)
    xyz = np.column_stack([np.asarray(autzen.x), np.asarray(autzen.y), np.asarray(autzen.z)]) - origin
    np.savez_compressed(
        HERE / "autzen_sub.npz",
        xyz=xyz,
        labels=np.asarray(autzen.classification, dtype=np.uint8),
        intensity=np.asarray(autzen.intensity, dtype=np.uint16),
        origin=origin,
    )
    nebraska = _las_subsample(shared / "als" / "laspy_nebraska_wkt_geotiff.las", NEBRASKA_STRIDE)
    nebraska.write(str(HERE / "nebraska_sub.las"))
    origin = _local_origin(nebraska)
    local = np.column_stack([np.asarray(nebraska.x), np.asarray(nebraska.y), np.asarray(nebraska.z)]) - origin
    table = np.column_stack([local, np.asarray(nebraska.classification, dtype=np.float64)])
    header = (
        "# Nebraska LAS subsample (laspy, BSD-2), US survey feet, local origin "
        + " ".join(f"{v:.1f}" for v in origin)
        + "\nX Y Z Classification"
    )
    np.savetxt(
        HERE / "nebraska_sub.txt", table, fmt=["%.3f", "%.3f", "%.3f", "%d"], header=header, comments=""
    )


def main(argv: list[str]) -> int:
    shared = Path(argv[1]) if len(argv) > 1 else DEFAULT_SHARED
    if not (shared / "MANIFEST.md").is_file():
        print(f"shared data not found at {shared}", file=sys.stderr)
        return 1
    fastgicp(shared)
    office1(shared)
    vlp16(shared)
    patchwork(shared)
    las_files(shared)
    (HERE / "licenses").mkdir(exist_ok=True)
    for name in LICENCES:
        shutil.copyfile(shared / "licenses" / name, HERE / "licenses" / name)
    total = 0
    for p in sorted(HERE.iterdir()):
        if p.is_file() and p.suffix not in (".py", ".md"):
            total += p.stat().st_size
            print(f"{p.name:28s} {p.stat().st_size:8d} bytes")
    print(f"{'total':28s} {total:8d} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
