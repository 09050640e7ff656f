"""Regenerate the depth-image test files from ../shared/data (run once; the outputs are committed).

    python tests/data/make_depth_test_data.py [path/to/shared/data]

* ``grabber_depth_crop.tiff`` / ``.png``: rows 0-59, columns 80-159 of PCL's
  ``frame_20121214T142255.814212_depth.tiff`` (16-bit depth in mm, 0 = invalid), unchanged values.
* ``grabber_crop_xyz.npy``: the same 60 x 80 window of the companion PCD's x, y, z (float32,
  NaN = invalid), shape (60, 80, 3). Back-projecting the crop with fx = fy = 525,
  cx = 320 - 80, cy = 240 - 0 and 0.001 m/unit must reproduce it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from cloud2grid.io.readers import read_cloud

HERE = Path(__file__).parent
ROWS = slice(0, 60)
COLS = slice(80, 160)


def main() -> None:
    shared = Path(sys.argv[1]) if len(sys.argv) > 1 else HERE.parents[2] / "shared" / "data"
    stem = shared / "rgbd" / "pcl_grabber_frame_20121214T142255.814212"
    depth = cv2.imread(str(stem.with_name(stem.name + "_depth.tiff")), cv2.IMREAD_UNCHANGED)
    crop = np.ascontiguousarray(depth[ROWS, COLS])
    cv2.imwrite(str(HERE / "grabber_depth_crop.tiff"), crop)
    cv2.imwrite(str(HERE / "grabber_depth_crop.png"), crop)
    cloud = read_cloud(stem.with_name(stem.name + ".pcd"))
    xyz = cloud.xyz.reshape(480, 640, 3)[ROWS, COLS]
    np.save(HERE / "grabber_crop_xyz.npy", np.ascontiguousarray(xyz, dtype=np.float32))


if __name__ == "__main__":
    main()
