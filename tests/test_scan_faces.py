"""The scan-line face test (``kernels.faces.scan_faces``) on a known answer: a spinning LiDAR
0.8 m up looking at a road that meets, along the line y = 3 m, either a vertical step up to a
level top or a slope rising from the line. Seen over azimuths 20–80° the face lies 3.2–8.8 m
away: near, two or three beams land on it; far, one beam grazes it along the line."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from cloud2grid.kernels.faces import scan_faces

SENSOR = (0.0, 0.0, 0.8)
LINE = 3.0


def _scan(kind: str, size: float, noise: float = 0.01, seed: int = 0) -> npt.NDArray[np.float32]:
    """Returns of 33 beams (−22.5° … 0°, 0.703° apart) every 0.35° of azimuth over 20–80°, range
    noise ``noise``: ``kind`` step (a vertical face ``size`` m tall at y = LINE, level top) or slope
    (rising at ``size`` degrees from y = LINE)."""
    el = np.radians(np.linspace(-22.5, 0.0, 33))[:-1]
    az = np.radians(np.arange(20.0, 80.0, 0.35))
    e, a = np.meshgrid(el, az, indexing="ij")
    e, a = e.ravel(), a.ravel()
    h = SENSOR[2]
    down = -np.tan(e)  # the ray drops this much per metre of horizontal range
    r = h / down  # horizontal range where it meets the road
    beyond = r * np.sin(a) >= LINE
    r_line = LINE / np.sin(a)  # horizontal range at the line
    z_line = h - r_line * down
    if kind == "step":
        on_face = beyond & (z_line <= size)
        r = np.where(on_face, r_line, np.where(beyond, (h - size) / down, r))
    else:
        g = math.tan(math.radians(size))
        r = np.where(beyond, (h + LINE * g) / (g * np.sin(a) + down), r)
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=1)
    rng = np.random.default_rng(seed)
    t = r / np.cos(e) + rng.normal(0.0, noise, len(r))
    out: npt.NDArray[np.float32] = (np.asarray(SENSOR) + d * t[:, None]).astype(np.float32)
    return out


def _faces(xyz: npt.NDArray[np.float32]) -> npt.NDArray[np.bool_]:
    return scan_faces(xyz, np.ones(len(xyz), dtype=np.bool_), SENSOR, 0.08)


def test_a_curb_grazed_by_the_beams_is_a_face() -> None:
    xyz = _scan("step", 0.15)
    face = _faces(xyz)
    on = (np.abs(xyz[:, 1] - LINE) < 0.03) & (xyz[:, 2] > 0.01) & (xyz[:, 2] < 0.14)
    assert on.sum() > 100
    assert face[on].mean() >= 0.8, f"{face[on].mean():.2f} of the face's returns found"
    far = on & (np.hypot(xyz[:, 0], xyz[:, 1]) > 6.0)  # one beam per column on the face
    assert far.sum() > 20 and face[far].mean() >= 0.8
    # the face's returns and the top's edge, nothing on the road or the top beyond
    assert np.all(np.abs(xyz[face, 1] - LINE) < 0.15)


@pytest.mark.parametrize(("kind", "size"), [("slope", 15.0), ("slope", 30.0), ("step", 0.05)])
def test_slopes_and_low_edges_are_no_faces(kind: str, size: float) -> None:
    assert not _faces(_scan(kind, size)).any()


def test_faces_need_a_sensor_side_and_points() -> None:
    xyz = _scan("step", 0.15)
    assert not scan_faces(xyz, np.zeros(len(xyz), dtype=np.bool_), SENSOR, 0.08).any()
    assert not scan_faces(np.zeros((0, 3), np.float32), np.zeros(0, np.bool_), SENSOR, 0.08).any()


def test_flat_ground_with_ring_gaps_has_no_faces() -> None:
    """Flat ground seen with every third beam missing and a tenth of the returns dropped (ring
    gaps: the next beam up lands much further on) and 2 cm range noise."""
    xyz = _scan("slope", 0.0, noise=0.02, seed=3)
    rng = np.random.default_rng(3)
    beam = np.repeat(np.arange(32), len(xyz) // 32)
    keep = (beam % 3 != 1) & (rng.random(len(xyz)) > 0.1)
    assert not _faces(xyz[keep]).any()


def test_a_vertical_side_without_a_level_top_is_no_face() -> None:
    """A 1.5 m vertical side (a van seen from 0.8 m: every beam that reaches the line hits the
    side, none comes down on a top) is no face for this test."""
    assert not _faces(_scan("step", 1.5)).any()


def _grid(kind: str, size: float, faces: bool) -> tuple[npt.NDArray[np.int8], npt.NDArray[np.int64]]:
    """The height method's grid (``ouster_os1``, floor alignment included) of ``_scan`` with the
    face test on or off, and the flat cell of every return of the scan (-1 off the grid)."""
    from cloud2grid.core.cloud import PointCloud
    from cloud2grid.kernels.binning import cell_indices
    from cloud2grid.pipelines.convert import Converter

    xyz = _scan(kind, size) - np.float32([0.0, 0.0, SENSOR[2]])  # the sensor's own frame
    conv = Converter.from_options("height", params={"scan_faces": faces}, source={"preset": "ouster_os1"})
    res = conv.run(PointCloud(xyz, frame_id="lidar"))
    assert res.preparation.aligned
    return res.grid.data.ravel(), cell_indices(res.cloud.xyz, *res.grid.spec.raster())


def test_the_preset_stops_at_a_curb_grazed_by_one_beam() -> None:
    """Every cell holding a return of the far stretch of a 0.15 m curb (one beam per column on the
    face, 6-8.8 m away) is occupied with the face test."""
    from cloud2grid.core.grid import OCCUPIED

    xyz = _scan("step", 0.15)
    data, cell = _grid("step", 0.15, True)
    far = (np.abs(xyz[:, 1] - LINE) < 0.03) & (xyz[:, 2] > 0.01) & (xyz[:, 2] < 0.14)
    far &= np.hypot(xyz[:, 0], xyz[:, 1]) > 6.0
    cells = np.unique(cell[far & (cell >= 0)])
    assert len(cells) > 20
    assert np.all(data[cells] == OCCUPIED)


@pytest.mark.parametrize(("kind", "size"), [("slope", 30.0), ("slope", 0.0), ("step", 0.6)])
def test_the_face_test_leaves_other_grids_alone(kind: str, size: float) -> None:
    """A 30° ramp, flat ground and a 0.6 m vertical side under a level top (a car's flank and
    bonnet: its returns stand above min_obstacle_height and above the face test's band): the same
    grid with the face test on as off."""
    on, _ = _grid(kind, size, True)
    off, _ = _grid(kind, size, False)
    assert np.array_equal(on, off)
