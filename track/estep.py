"""E-step (Eqs. 6-8): soft assignments of observations to patches, with an outlier component.

For observation i and patch k the candidate vertex v_ik is the nearest, among the vertices of
P_k as predicted by k and by each of its neighbours, whose predicted normal is compatible with
the observed normal (dot product above a threshold). One KD-tree over all candidates answers
every observation at once: its ``max_candidates`` nearest candidates within ``search_sigmas``
sigma; the nearest compatible candidate of each patch among them is v_ik.
Posteriors are kept sparse: one row per (observation, patch) pair that found a candidate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mvtrack.track._kdtree import KDTree, in_halves

__all__ = ["CandidateSearch", "Candidates", "Posteriors", "posteriors", "squared_distances"]


def squared_distances(a: np.ndarray, ia: np.ndarray, b: np.ndarray, ib: np.ndarray) -> np.ndarray:
    """|a[ia] - b[ib]|^2 per row, (n,) float64: the same sums as ``np.sum(... ** 2, axis=1)``
    (x + y + z in that order) at a quarter of its time (numpy's reduction over an axis of
    length 3 costs more than the three columns' adds)."""
    d = a.take(ia, axis=0)
    d -= b.take(ib, axis=0)
    d *= d
    return d[:, 0] + d[:, 1] + d[:, 2]


@dataclass(frozen=True)
class Candidates:
    """For each observation, its nearest compatible candidate of each nearby patch.

    Attributes
    ----------
    obs, patch, vertex : (n,) int64
        Pair e: observation ``obs[e]``, patch ``patch[e]``, matched vertex v_ik ``vertex[e]``.
    n_obs : int
        M, the number of observations.
    """

    obs: np.ndarray
    patch: np.ndarray
    vertex: np.ndarray
    n_obs: int


@dataclass(frozen=True)
class Posteriors:
    """Sparse posteriors P(z_i = k | y_i) (Eq. 8).

    Attributes
    ----------
    obs, patch, vertex : (n,) int64
        As in ``Candidates``.
    weight : (n,) float64
        The posterior of each (observation, patch) pair.
    outlier : (M,) float64
        Posterior of the uniform outlier component; each observation's row sums to 1.
    """

    obs: np.ndarray
    patch: np.ndarray
    vertex: np.ndarray
    weight: np.ndarray
    outlier: np.ndarray


class CandidateSearch:
    """Nearest compatible candidate per (observation, patch), reusing KD-tree queries.

    Observations are fixed during a frame and candidates move little between late EM
    iterations, so each observation's ``max_candidates`` nearest candidates are looked up again
    only when some candidate moved more than ``requery_distance`` since the last query; in
    between, the distances of the stored neighbours are recomputed at the current positions.

    Parameters
    ----------
    points, normals : (M, 3) float64
        Observations y_i and their unit normals, world frame.
    cand_vertex, cand_patch : (n_c,) int64
        Per candidate: its vertex v and the patch k it stands for (v's own patch).
    n_patches : int
    max_candidates : int
        KD-tree k.
    query_radius : float
        Upper bound of the KD-tree query, metres (the largest search radius of the frame).
    requery_distance : float
        Metres.
    normal_threshold : float
    """

    def __init__(self, points: np.ndarray, normals: np.ndarray, cand_vertex: np.ndarray,
                 cand_patch: np.ndarray, n_patches: int, *, max_candidates: int,
                 query_radius: float, requery_distance: float, normal_threshold: float) -> None:
        self.points, self.normals = points, normals
        self.cand_vertex, self.cand_patch, self.n_patches = cand_vertex, cand_patch, n_patches
        self._patch_or_miss = np.append(cand_patch, n_patches)  # index n_c (a miss) -> n_patches
        self.k = min(max_candidates, len(cand_vertex))
        self.query_radius, self.requery = query_radius, requery_distance
        self.normal_threshold = normal_threshold
        self._idx: np.ndarray | None = None
        self._queried_at: np.ndarray | None = None
        self.n_queries = 0

    def _query(self, cand_positions: np.ndarray) -> None:
        tree = KDTree(cand_positions, fast_build=True)
        m, k = len(self.points), self.k

        def rows(i: int, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            _, idx = tree.query(self.points[i:j], k=k, distance_upper_bound=self.query_radius,
                                workers=-1, split=False)
            idx = idx.reshape(j - i, k)
            # a miss is reported as index n_c: its patch is the sentinel n_patches
            patch = self._patch_or_miss.take(idx)
            # Each row's neighbours grouped by patch (stable: nearest first within a patch,
            # misses last), so that every find() picks each group's nearest valid entry by
            # segment minima over fixed runs instead of sorting the (M, k) table again. The
            # stable order is that of the unique keys patch * k + column, sorted in place
            # (2x faster than a stable argsort and three take_along_axis, the same order).
            key = patch * k
            key += np.arange(k)
            key.sort(axis=1)
            col = key % k
            patch = key // k
            col += np.arange(0, (j - i) * k, k)[:, None]
            idx = idx.take(col)
            found = patch < self.n_patches
            idx[~found] = 0
            return idx, patch, found

        # rows are independent: in two halves when a helper thread is there (track._kdtree)
        parts = in_halves(rows, m)
        self._idx, patch, self._found = (np.concatenate(a) if len(parts) > 1 else a[0] for a in zip(*parts))
        patch = patch.ravel()
        head = patch < self.n_patches
        head[1:] &= (patch[1:] != patch[:-1]) | (np.arange(1, m * k) % k == 0)
        self._run_start = np.flatnonzero(head)  # first flat entry of each (row, patch) run
        self._run_patch = patch[self._run_start]
        self._run_row = self._run_start // k
        # Run of every flat entry (entries after a row's last run, misses, join that run:
        # never valid, they cannot win it).
        self._entry_run = np.cumsum(head) - 1
        self._queried_at = cand_positions.copy()
        self.n_queries += 1

    def find(self, cand_positions: np.ndarray, cand_normals: np.ndarray, *, radius: float) -> Candidates:
        """Candidates within ``radius`` (metres) at the current predictions.

        Parameters
        ----------
        cand_positions, cand_normals : (n_c, 3) float64
            Predicted positions x_l(v) and normals R_l n0(v) of every candidate.
        radius : float
        """
        moved = cand_positions - self._queried_at if self._idx is not None else None
        if moved is None or np.einsum("ij,ij->i", moved, moved).max() > self.requery**2:
            self._query(cand_positions)
        m, idx = len(self.points), self._idx
        r2 = radius**2

        def rows(i: int, j: int) -> np.ndarray:
            # Per axis with take: (M, k) gathers instead of (M, k, 3) temporaries, 3x faster.
            sub = idx[i:j]
            d2 = np.zeros(sub.shape)
            dot = np.zeros(sub.shape)
            for a in range(3):
                diff = cand_positions[:, a].take(sub)
                diff -= self.points[i:j, a:a + 1]
                d2 += diff * diff
                dot += cand_normals[:, a].take(sub) * self.normals[i:j, a:a + 1]
            valid = self._found[i:j] & (d2 <= r2) & (dot > self.normal_threshold)
            return np.where(valid, d2, np.inf).ravel()

        # Per (row, patch) run its nearest valid entry: the run's minimum of d2 over valid
        # entries, then the first entry that attains it. The rows' distances in two halves when
        # a helper thread is there (track._kdtree).
        parts = in_halves(rows, m)
        d2 = np.concatenate(parts) if len(parts) > 1 else parts[0]
        starts = self._run_start
        if len(starts) == 0:
            empty = np.zeros(0, dtype=np.int64)
            return Candidates(empty, empty, empty, m)
        best = np.minimum.reduceat(d2, starts)
        run = self._entry_run
        hit = np.flatnonzero((d2 == best[run]) & (d2 < np.inf))
        first = hit[np.r_[True, run[hit[1:]] != run[hit[:-1]]]] if len(hit) else hit
        r = run[first]
        return Candidates(self._run_row[r], self._run_patch[r], self.cand_vertex[idx.ravel()[first]], m)


def posteriors(
    cands: Candidates,
    points: np.ndarray,
    match_positions: np.ndarray,
    sigma: float,
    *,
    log_patch_priors: np.ndarray,
    outlier_density: float,
) -> Posteriors:
    """Posteriors of the (observation, patch) pairs and of the outlier component (Eq. 8).

    Pi_k N(y | x, sigma) against ``outlier_density`` (Pi_out / box volume).

    Parameters
    ----------
    cands : Candidates
    points : (M, 3) float64
    match_positions : (V, 3) float64
        Where the Gaussian of Eq. 7 is centred for each vertex (the blended x(v)).
    sigma : float
        Metres.
    log_patch_priors : (P,) float64
        log Pi_k.
    outlier_density : float
        Pi_out / volume of the scene box, per cubic metre.
    """
    d2 = squared_distances(points, cands.obs, match_positions, cands.vertex)
    log_norm = -1.5 * np.log(2.0 * np.pi * sigma**2)
    g = np.exp(log_patch_priors[cands.patch] + log_norm - d2 / (2.0 * sigma**2))
    floor = outlier_density
    denom = np.bincount(cands.obs, weights=g, minlength=cands.n_obs) + floor
    weight = g / denom[cands.obs]
    return Posteriors(cands.obs, cands.patch, cands.vertex, weight, floor / denom)
