"""Nearest-neighbour queries of the track step: ``pykdtree`` when installed, else scipy's cKDTree.

The E-step's candidate queries, the surface detail's matches and the sequence's start scores
are k-nearest-neighbour queries on a few thousand to a few tens of thousands of 3-D points,
about a third of the track step's CPU time on the crane (docs/tracking.md, "Speed of the track
stage"). pykdtree answers them with the same neighbours and distances in ~40% less CPU per
query, except where two points are exactly equidistant: the two libraries break such ties
differently (likely where a frame starts in the rest pose: a vertex's predictions by its
patches coincide there). The crane's output stays bit-identical (frames 0-29), the EM bench on
truth points moves (bench_track: 9.29 -> 9.25 mm mean vertex error; docs/tracking.md). Its
OpenMP threads are held to one during a query: on a loaded machine an idle OpenMP thread spins,
and with two the step took more CPU than with cKDTree.

``KDTree(data).query(x, k, distance_upper_bound)`` follows cKDTree's conventions: (Q,) arrays
for k = 1, else (Q, k); a missing neighbour has distance inf and index ``n``.

Within ``helper_thread(pool)`` (``track.pipeline`` sets it: ``pool`` is its one worker thread) a
pykdtree query of many points is split in two halves, the second offered to the worker: if the
worker is busy (a frame's surface detail) the caller takes the half back and answers it itself,
so a query never waits for other work and the process never runs more than the pool's thread
beside the caller. Each point's answer does not depend on the others asked with it, so the
halves give the same arrays as one query (tests/track/test_kdtree.py). Python threads block
while idle, unlike OpenMP's, which spin.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

import numpy as np
from scipy.spatial import cKDTree

try:  # optional: the same neighbours, less CPU
    from pykdtree.kdtree import KDTree as _PyKDTree
except ImportError:  # pragma: no cover - exercised where pykdtree is absent
    _PyKDTree = None

__all__ = ["KDTree", "FAST", "helper_thread", "in_halves", "mark_helper_thread"]

FAST = _PyKDTree is not None  # True when pykdtree answers the queries
_single_thread = None  # threadpoolctl limiter of the OpenMP runtimes, made on first use
_SPLIT_MIN = 2000  # queries of fewer points are not split (a hand-off costs tens of microseconds)
_helper: ThreadPoolExecutor | None = None  # the pool whose thread may take half a query
_local = threading.local()  # .helper: True in that pool's thread (it never splits its own queries)
T = TypeVar("T")


def mark_helper_thread() -> None:
    """The ``initializer`` of the helper pool's thread: queries asked there are not split."""
    _local.helper = True


def in_halves(fn: Callable[[int, int], T], n: int, *, min_n: int = _SPLIT_MIN) -> list[T]:
    """``[fn(0, h), fn(h, n)]`` with ``fn(h, n)`` offered to the helper thread (taken back and
    run here if the helper is busy), or ``[fn(0, n)]`` outside ``helper_thread``, in the helper's
    own thread, or for ``n < min_n``. ``fn(i, j)`` works on rows i..j-1 of something."""
    pool = _helper
    if pool is None or n < min_n or getattr(_local, "helper", False):
        return [fn(0, n)]
    h = n // 2
    second = pool.submit(fn, h, n)
    first = fn(0, h)
    return [first, fn(h, n) if second.cancel() else second.result()]


@contextlib.contextmanager
def helper_thread(pool: ThreadPoolExecutor):
    """Within the block, large pykdtree queries offer half of their points to ``pool`` (one
    thread, made with ``initializer=mark_helper_thread``)."""
    global _helper
    before, _helper = _helper, pool
    try:
        yield
    finally:
        _helper = before


def _one_openmp_thread():
    global _single_thread
    if _single_thread is None:
        from threadpoolctl import ThreadpoolController

        _single_thread = ThreadpoolController().select(user_api="openmp")
    return _single_thread.limit(limits=1)


class KDTree:
    """A k-d tree over (n, 3) float64 points.

    Parameters
    ----------
    data : (n, 3) float64
    fast_build : bool
        With cKDTree: an unbalanced, non-compact tree (quicker to build, for trees queried a
        few times only). No effect with pykdtree (its build is quick either way).
    """

    def __init__(self, data: np.ndarray, *, fast_build: bool = False) -> None:
        self.data = np.ascontiguousarray(data, dtype=np.float64)
        self.n = len(self.data)
        if FAST and self.n > 0:
            self._fast, self._tree = True, _PyKDTree(self.data, leafsize=16)
        else:
            self._fast = False
            self._tree = cKDTree(self.data, balanced_tree=not fast_build, compact_nodes=not fast_build)

    def query(self, x: np.ndarray, k: int = 1, *, distance_upper_bound: float = np.inf,
              workers: int = 1, split: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Distances and indices of the ``k`` nearest points within ``distance_upper_bound``
        (cKDTree's conventions; ``workers`` is used by cKDTree only; ``split``: in halves
        within ``helper_thread``, see the module doc)."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        if not self._fast or k > self.n or len(x) == 0:
            if self._fast:  # cases pykdtree does not take: the same answer from cKDTree
                self._fast, self._tree = False, cKDTree(self.data)
            return self._tree.query(x, k=k, distance_upper_bound=distance_upper_bound, workers=workers)
        if not split:
            return self._query(x, k, distance_upper_bound)
        parts = in_halves(lambda i, j: self._query(x[i:j], k, distance_upper_bound), len(x))
        if len(parts) == 1:
            return parts[0]
        return np.concatenate([parts[0][0], parts[1][0]]), np.concatenate([parts[0][1], parts[1][1]])

    def _query(self, x: np.ndarray, k: int, distance_upper_bound: float) -> tuple[np.ndarray, np.ndarray]:
        with _one_openmp_thread():
            dist, idx = self._tree.query(x, k=k, distance_upper_bound=distance_upper_bound)
        idx = idx.astype(np.int64)
        idx[~np.isfinite(dist)] = self.n
        return dist, idx
