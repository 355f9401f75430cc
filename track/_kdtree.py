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
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

try:  # optional: the same neighbours, less CPU
    from pykdtree.kdtree import KDTree as _PyKDTree
except ImportError:  # pragma: no cover - exercised where pykdtree is absent
    _PyKDTree = None

__all__ = ["KDTree", "FAST"]

FAST = _PyKDTree is not None  # True when pykdtree answers the queries
_single_thread = None  # threadpoolctl limiter of the OpenMP runtimes, made on first use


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
              workers: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Distances and indices of the ``k`` nearest points within ``distance_upper_bound``
        (cKDTree's conventions; ``workers`` is used by cKDTree only)."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        if not self._fast or k > self.n or len(x) == 0:
            if self._fast:  # cases pykdtree does not take: the same answer from cKDTree
                self._fast, self._tree = False, cKDTree(self.data)
            return self._tree.query(x, k=k, distance_upper_bound=distance_upper_bound, workers=workers)
        with _one_openmp_thread():
            dist, idx = self._tree.query(x, k=k, distance_upper_bound=distance_upper_bound)
        idx = idx.astype(np.int64)
        idx[~np.isfinite(dist)] = self.n
        return dist, idx
