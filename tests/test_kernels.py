"""Shared kernels against plain-numpy references."""

from __future__ import annotations

import numpy as np
import pytest

from cloud2grid.errors import ConfigError
from cloud2grid.kernels.spatial_hash import bucket_of, build, pack_key
from cloud2grid.kernels.voxel import voxelize


def _cloud(n: int = 20000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-2.0, 3.0, size=(n, 3)).astype(np.float32)
    pts[::50] = np.nan
    return pts


@pytest.mark.parametrize("leaf", [0.1, (0.3, 0.2, 0.05)])
def test_voxelize_matches_numpy_unique(leaf: float | tuple[float, float, float]) -> None:
    pts = _cloud()
    vox = voxelize(pts, leaf)
    finite = np.isfinite(pts).all(axis=1)
    keys = np.floor(pts[finite].astype(np.float64) / np.asarray(leaf)).astype(np.int64)
    uniq, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    assert len(vox.centroids) == len(uniq)
    sums = np.zeros((len(uniq), 3))
    np.add.at(sums, inv.ravel(), pts[finite])
    ref = sums / counts[:, None]
    # match voxels by the first point that fell in them
    ours = vox.centroids[vox.point_voxel[finite]]
    np.testing.assert_allclose(ours, ref[inv.ravel()], atol=1e-5)
    assert np.all(vox.point_voxel[~finite] == -1)
    assert vox.counts.sum() == finite.sum()


def test_voxelize_min_points_and_mask() -> None:
    pts = np.array([[0.01, 0.01, 0.01], [0.02, 0.02, 0.02], [0.55, 0.55, 0.55], [0.9, 0.9, 0.9]], np.float32)
    vox = voxelize(pts, 0.1, min_points=2)
    np.testing.assert_allclose(vox.centroids, [[0.015, 0.015, 0.015]], atol=1e-7)
    assert vox.point_voxel.tolist() == [0, 0, -1, -1]
    vox = voxelize(pts, 0.1, mask=np.array([False, True, True, False]))
    assert len(vox.centroids) == 2 and vox.point_voxel.tolist() == [-1, 0, 1, -1]
    with pytest.raises(ConfigError, match="positive"):
        voxelize(pts, 0.0)
    with pytest.raises(ConfigError, match="overflow"):
        voxelize(np.array([[1e6, 0, 0]], np.float32), 0.001)


def test_spatial_hash_finds_every_neighbour() -> None:
    pts = _cloud(3000, seed=2)
    r = 0.25
    h = build(pts, r)
    finite = np.isfinite(pts).all(axis=1)
    assert np.all(h.point_bucket[~finite] == -1)
    for p in np.flatnonzero(finite)[:200]:
        i, j, k = h.cell_ijk[p]
        found: list[int] = []
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                for dk in (-1, 0, 1):
                    b = bucket_of(h.table_keys, h.table_bucket, pack_key(i + di, j + dj, k + dk))
                    if b >= 0:
                        found.extend(h.order[h.starts[b] : h.starts[b + 1]].tolist())
        cand = np.array(found)
        d = np.linalg.norm(pts[cand] - pts[p], axis=1)
        ref = np.flatnonzero(np.linalg.norm(pts - pts[p], axis=1) <= r)
        assert set(cand[d <= r].tolist()) == set(ref.tolist())
