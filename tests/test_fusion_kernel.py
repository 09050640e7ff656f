"""Fusion kernels: ray traversal, once-per-frame updates, hit veto, clamping, strict void counts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cloud2grid.kernels.fusion import MARK_STAMPS, classify, integrate_frame, observed_bounds, ray_consistency

L = (math.log(0.7 / 0.3), math.log(0.4 / 0.6), math.log(0.12 / 0.88), math.log(0.97 / 0.03))
NONE = np.empty(0, dtype=np.int64)


def _state(w: int, h: int, strict: bool = False) -> tuple[np.ndarray, ...]:
    n = w * h
    return (
        np.zeros(n, np.float32),
        np.zeros(n, np.uint16),
        np.zeros(n, np.uint16),
        np.zeros(n, np.uint16),
        np.zeros(n if strict else 0, np.uint16),
    )


def _brute_cells(
    o: tuple[float, float], e: tuple[float, float], samples: int = 200_000
) -> set[tuple[int, int]]:
    """Cells a segment passes through, by dense sampling (excluding the endpoint's cell)."""
    t = np.linspace(0.0, 1.0, samples)
    x = o[0] + t * (e[0] - o[0])
    y = o[1] + t * (e[1] - o[1])
    cells = set(zip(np.floor(x).astype(int).tolist(), np.floor(y).astype(int).tolist(), strict=True))
    cells.discard((math.floor(e[0]), math.floor(e[1])))
    return cells


@pytest.mark.parametrize(
    ("o", "e"),
    [((0.5, 0.5), (9.5, 0.5)), ((0.3, 0.7), (8.2, 5.9)), ((9.7, 9.1), (0.2, 3.3)), ((4.5, 0.2), (4.5, 9.8))],
)
def test_ray_clears_exactly_the_cells_before_its_endpoint(
    o: tuple[float, float], e: tuple[float, float]
) -> None:
    lo, hi, mi, mk, vo = _state(10, 10)
    steps, n_hit, n_miss = integrate_frame(
        lo, hi, mi, mk, vo, 10, 1, o, np.array([e]), np.array([False]), NONE, NONE, L
    )
    got = {(c % 10, c // 10) for c in np.flatnonzero(mi)}
    assert got == _brute_cells(o, e)
    assert n_miss == steps == len(got)
    np.testing.assert_allclose(lo[mi > 0], L[1], rtol=1e-6)
    assert n_hit == 0 and not hi.any()


def test_through_ray_clears_its_endpoint_cell_and_rays_are_clipped() -> None:
    lo, hi, mi, mk, vo = _state(10, 4)
    integrate_frame(
        lo, hi, mi, mk, vo, 10, 1, (-5.5, 1.5), np.array([[3.5, 1.5]]), np.array([True]), NONE, NONE, L
    )
    row = mi.reshape(4, 10)[1]
    assert row.tolist() == [1, 1, 1, 1, 0, 0, 0, 0, 0, 0]  # outside origin clipped, endpoint cell 3 cleared
    assert mi.reshape(4, 10)[[0, 2, 3]].sum() == 0


def test_each_cell_updated_once_per_frame_and_hits_veto_misses() -> None:
    lo, hi, mi, mk, vo = _state(10, 1)
    ends = np.array([[9.5, 0.5]] * 50)  # 50 identical rays
    hit = np.array([9], dtype=np.int64)
    integrate_frame(lo, hi, mi, mk, vo, 10, 1, (0.5, 0.5), ends, np.zeros(50, bool), hit, NONE, L)
    assert mi.tolist() == [1] * 9 + [0]
    assert hi.tolist() == [0] * 9 + [1]
    # a through ray over the hit cell in the same frame does not clear it
    lo2, hi2, mi2, mk2, vo2 = _state(10, 1)
    integrate_frame(
        lo2, hi2, mi2, mk2, vo2, 10, 1, (0.5, 0.5), np.array([[9.9, 0.5]]), np.array([True]),
        np.array([4], dtype=np.int64), NONE, L,
    )  # fmt: skip
    assert mi2[4] == 0 and hi2[4] == 1 and mi2[9] == 1
    np.testing.assert_allclose(lo2[4], L[0], rtol=1e-6)


def test_log_odds_clamp_and_thresholds() -> None:
    lo, hi, mi, mk, vo = _state(3, 1)
    for stamp in range(1, 21):
        integrate_frame(
            lo, hi, mi, mk, vo, 3, stamp, (0.5, 0.5), np.array([[2.5, 0.5]]), np.array([False]),
            np.array([2], dtype=np.int64), NONE, L,
        )  # fmt: skip
    np.testing.assert_allclose(lo, [L[2], L[2], L[3]], rtol=1e-6)  # clamped both ways
    assert mi.tolist() == [20, 20, 0] and hi.tolist() == [0, 0, 20]
    data, vetoed = classify(lo, hi, mi, vo, math.log(0.65 / 0.35), math.log(0.196 / 0.804))
    assert data.tolist() == [0, 0, 100] and vetoed == 0
    scale, _ = classify(lo, hi, mi, vo, 0.0, 0.0, scale=True)
    assert scale.tolist() == [12, 12, 97]


def test_three_misses_are_not_yet_free_four_are() -> None:
    """p_miss 0.4: 3 misses give p = 0.229 (> 0.196, unknown in trinary), 4 give 0.165 (free)."""
    lo, hi, mi, mk, vo = _state(2, 1)
    l_occ, l_free = math.log(0.65 / 0.35), math.log(0.196 / 0.804)
    for stamp in range(1, 5):
        integrate_frame(
            lo, hi, mi, mk, vo, 2, stamp, (0.5, 0.5), np.array([[1.5, 0.5]]), np.array([False]), NONE, NONE, L
        )
        data, _ = classify(lo, hi, mi, vo, l_occ, l_free)
        assert data.tolist() == ([-1, -1] if stamp < 4 else [0, -1])


def test_miss_reach_weakens_far_misses() -> None:
    lo, hi, mi, mk, vo = _state(20, 1)
    integrate_frame(
        lo, hi, mi, mk, vo, 20, 1, (0.0, 0.5), np.array([[19.5, 0.5]]), np.array([False]), NONE, NONE, L,
        miss_reach=5.0,
    )  # fmt: skip
    # cell i is left at distance i + 1 (its exit): full misses up to 5, then 5 / d of one
    expected = [L[1] * min(1.0, 5.0 / (i + 1)) for i in range(19)]
    np.testing.assert_allclose(lo[:19], expected, rtol=1e-5)


def test_protect_keeps_occupied_cells_next_to_the_frames_hits() -> None:
    lo, hi, mi, mk, vo = _state(10, 1)
    lo[7] = 2.0  # occupied from earlier frames
    lo[6] = 0.0
    integrate_frame(
        lo, hi, mi, mk, vo, 10, 1, (0.5, 0.5), np.array([[9.9, 0.5]]), np.array([True]),
        np.array([8], dtype=np.int64), NONE, L, protect=1, l_occ=math.log(0.65 / 0.35),
    )  # fmt: skip
    assert lo[7] == pytest.approx(2.0)  # occupied, next to the hit: kept
    assert lo[9] == pytest.approx(L[1])  # next to the hit but not occupied: cleared
    assert lo[6] == pytest.approx(L[1])


def test_strict_void_counts_need_margin_and_distance_from_hits() -> None:
    lo, hi, mi, mk, vo = _state(12, 1, strict=True)
    integrate_frame(
        lo, hi, mi, mk, vo, 12, 1, (0.5, 0.5), np.array([[10.5, 0.5]]), np.array([False]),
        np.array([10], dtype=np.int64), NONE, L, margin=3.0, dilation=1,
    )  # fmt: skip
    # cells 0..9 missed; void only where the ray goes on >= 3 cells beyond the cell's exit,
    # i.e. cells 0..6 (cell 6 exits at 7, 3.5 before the endpoint), and never cell 9 (next to the hit)
    assert mi[:10].tolist() == [1] * 10
    assert vo[:10].tolist() == [1] * 7 + [0, 0, 0]
    _data, vetoed = classify(lo, hi, mi, vo, 0.5, -1.0, 1)
    assert vetoed == 0  # the hit cell was never seen empty


def test_stamps_must_be_in_range() -> None:
    lo, hi, mi, mk, vo = _state(2, 1)
    with pytest.raises(ValueError, match="stamp"):
        integrate_frame(
            lo,
            hi,
            mi,
            mk,
            vo,
            2,
            MARK_STAMPS + 1,
            (0.5, 0.5),
            np.empty((0, 2)),
            np.empty(0, bool),
            NONE,
            NONE,
            L,
        )


def test_observed_bounds_and_ray_consistency() -> None:
    hits = np.zeros(30, np.uint16)
    misses = np.zeros(30, np.uint16)
    assert observed_bounds(hits, misses, 6) is None
    misses[1 * 6 + 2] = 1
    hits[3 * 6 + 4] = 2
    assert observed_bounds(hits, misses, 6) == (2, 1, 4, 3)
    data = np.full((5, 6), 0, np.int8)
    data[2, 5] = 100
    data[2, 2] = 100
    data[0, 0] = -1
    ends = np.array([[5.5, 2.5], [5.5, 4.5]])
    n, near, crossed, known, occ = ray_consistency(data.reshape(-1), 6, (0.5, 2.5), ends)
    assert (n, near) == (2, 1)  # the second endpoint is 2 cells from the occupied one
    # ray 1 crosses cells 0..4 of row 2 (cell 2 occupied); ray 2 crosses 5 cells to (5, 4)
    assert occ >= 1 and known == crossed


def test_early_stop_clears_what_full_rays_clear() -> None:
    """Rays walked back from their endpoints stop once earlier rays of the frame cleared the way:
    a subset of the full rays' cells, and nearly all of them."""
    rng = np.random.default_rng(3)
    a = rng.uniform(0, 2 * math.pi, 3000)
    r = rng.uniform(5, 90, 3000)
    o = (100.3, 100.6)
    ends = np.stack([o[0] + r * np.cos(a), o[1] + r * np.sin(a)], axis=1)
    out = []
    for k in (0, 4):
        lo, hi, mi, mk, vo = _state(201, 201)
        steps, _, _n_miss = integrate_frame(
            lo, hi, mi, mk, vo, 201, 1, o, ends, np.zeros(len(ends), bool), NONE, NONE, L, early_stop=k
        )  # fmt: skip
        out.append((mi > 0, steps))
    (full, s_full), (early, s_early) = out
    assert not (early & ~full).any()
    assert early.sum() >= 0.96 * full.sum()  # 3000 rays: the sparse case; 30k rays give 99.9 %
    assert s_early < 0.3 * s_full
