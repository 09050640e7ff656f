"""A small TF buffer: static and time-stamped transforms between named frames (numpy only).

Transforms come in as (parent, child, stamp, translation, quaternion) — exactly
what ``geometry_msgs/TransformStamped`` carries in ``/tf`` and ``/tf_static``.
``lookup(target, source, t)`` chains them through the frame tree, interpolating
dynamic ones at ``t`` (linear translation, spherical-linear rotation), and
returns the 4 × 4 matrix mapping points in ``source`` into ``target``.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections import defaultdict, deque
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from cloud2grid.core.errors import InputError
from cloud2grid.frames.transforms import compose, invert, quaternion_to_matrix

__all__ = ["TransformBuffer", "TransformLookupError"]

F64 = npt.NDArray[np.float64]


class TransformLookupError(InputError):
    """No chain of transforms connects two frames at the requested time."""


def _slerp(q0: F64, q1: F64, a: float) -> F64:
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + a * (q1 - q0)
    else:
        th = math.acos(d)
        q = (math.sin((1 - a) * th) * q0 + math.sin(a * th) * q1) / math.sin(th)
    out: F64 = q / np.linalg.norm(q)
    return out


def _matrix(t: F64, q: F64) -> F64:
    m = np.eye(4)
    m[:3, :3] = quaternion_to_matrix(*q)
    m[:3, 3] = t
    return m


@dataclass
class _Edge:
    static: F64 | None = None
    stamps: list[int] = field(default_factory=list)
    trans: list[F64] = field(default_factory=list)
    quats: list[F64] = field(default_factory=list)

    def at(self, stamp: int, tolerance_ns: int) -> F64 | None:
        if self.static is not None:
            return self.static
        k = bisect.bisect_left(self.stamps, stamp)
        if k < len(self.stamps) and self.stamps[k] == stamp:
            return _matrix(self.trans[k], self.quats[k])
        if 0 < k < len(self.stamps):
            t0, t1 = self.stamps[k - 1], self.stamps[k]
            a = (stamp - t0) / (t1 - t0)
            tr = (1 - a) * self.trans[k - 1] + a * self.trans[k]
            return _matrix(tr, _slerp(self.quats[k - 1], self.quats[k], a))
        j = 0 if k == 0 else len(self.stamps) - 1
        if abs(self.stamps[j] - stamp) <= tolerance_ns:
            return _matrix(self.trans[j], self.quats[j])
        return None


class TransformBuffer:
    """Transforms between frames, static or over time; see the module docstring."""

    def __init__(self, tolerance_ns: int = 50_000_000) -> None:
        """``tolerance_ns``: how far before the first / after the last sample a dynamic
        transform may still be used (held constant), ns."""
        self.tolerance_ns = tolerance_ns
        self._edges: dict[tuple[str, str], _Edge] = {}
        self._adjacent: dict[str, set[str]] = defaultdict(set)
        self._sorted = True

    @property
    def frames(self) -> set[str]:
        """Every frame name seen."""
        return set(self._adjacent)

    def add(
        self,
        parent: str,
        child: str,
        translation: npt.ArrayLike,
        rotation_xyzw: npt.ArrayLike,
        stamp_ns: int = 0,
        *,
        static: bool = False,
    ) -> None:
        """Add the pose of ``child`` in ``parent`` (maps child points into parent)."""
        parent, child = parent.lstrip("/"), child.lstrip("/")
        edge = self._edges.setdefault((parent, child), _Edge())
        t = np.asarray(translation, dtype=np.float64).reshape(3)
        q = np.asarray(rotation_xyzw, dtype=np.float64).reshape(4)
        if static:
            edge.static = _matrix(t, q)
        else:
            edge.stamps.append(int(stamp_ns))
            edge.trans.append(t)
            edge.quats.append(q / np.linalg.norm(q))
            self._sorted = False
        self._adjacent[parent].add(child)
        self._adjacent[child].add(parent)

    def prune(self, before_ns: int) -> None:
        """Forget dynamic samples older than ``before_ns``, keeping the last one before it on each
        link (so that stamps just after ``before_ns`` still interpolate); static links stay."""
        if not self._sorted:
            self._sort()
        for e in self._edges.values():
            k = bisect.bisect_left(e.stamps, before_ns) - 1
            if k > 0:
                del e.stamps[:k], e.trans[:k], e.quats[:k]

    def _sort(self) -> None:
        for e in self._edges.values():
            if any(a > b for a, b in itertools.pairwise(e.stamps)):
                order = np.argsort(e.stamps, kind="stable")
                e.stamps = [e.stamps[i] for i in order]
                e.trans = [e.trans[i] for i in order]
                e.quats = [e.quats[i] for i in order]
        self._sorted = True

    def _path(self, target: str, source: str) -> list[str] | None:
        prev: dict[str, str | None] = {source: None}
        queue = deque([source])
        while queue:
            f = queue.popleft()
            if f == target:
                path = [f]
                while prev[path[-1]] is not None:
                    path.append(prev[path[-1]])  # type: ignore[arg-type]
                return path[::-1]  # source … target
            for g in self._adjacent.get(f, ()):
                if g not in prev:
                    prev[g] = f
                    queue.append(g)
        return None

    def lookup(self, target: str, source: str, stamp_ns: int) -> F64:
        """4 × 4 transform taking points in ``source`` to ``target`` at ``stamp_ns``.

        Raises:
            TransformLookupError: unknown frames, no connecting chain, or a dynamic link
                with no sample near ``stamp_ns``; the message names both frames.
        """
        target, source = target.lstrip("/"), source.lstrip("/")
        if target == source:
            return np.eye(4)
        if not self._sorted:
            self._sort()
        known = ", ".join(sorted(self.frames)) or "none"
        if source not in self._adjacent or target not in self._adjacent:
            missing = source if source not in self._adjacent else target
            raise TransformLookupError(
                f"no transform from {source!r} to {target!r}: frame {missing!r} is not in /tf or /tf_static "
                f"(frames: {known})"
            )
        path = self._path(target, source)
        if path is None:
            raise TransformLookupError(
                f"no transform from {source!r} to {target!r}: the frames are not connected"
            )
        out = np.eye(4)
        for a, b in itertools.pairwise(path):  # step from frame a to frame b
            if (b, a) in self._edges:  # a is a child of b: a → b is the edge itself
                m = self._edges[(b, a)].at(stamp_ns, self.tolerance_ns)
                step = m
            else:
                m = self._edges[(a, b)].at(stamp_ns, self.tolerance_ns)
                step = None if m is None else invert(m)
            if step is None:
                raise TransformLookupError(
                    f"no transform from {source!r} to {target!r} at t = {stamp_ns / 1e9:.3f} s: "
                    f"link {a!r} – {b!r} has no sample within {self.tolerance_ns / 1e6:g} ms"
                )
            out = compose(step, out)
        return out
