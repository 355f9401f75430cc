"""The E-step's and M-step's speed-ups (docs/tracking.md, "Speed of the track stage") give the
same numbers as the code they replaced: the candidate tables, the row sums, and a tracked
sequence to 1e-9 m (to the bit, in fact) against the replaced implementations kept here."""

from __future__ import annotations

import numpy as np
import pytest
from mvtrack.data_synth.body import body_mesh
from mvtrack.track import Reference, TrackConfig, Tracker, estep, mstep
from mvtrack.track import em as em_module
from mvtrack.track._kdtree import KDTree
from scipy.spatial.transform import Rotation

from tests.track.synth import sample_points


class ArgsortSearch(estep.CandidateSearch):
    """The candidate tables as built before the in-place key sort (a stable argsort of the
    patches and three take_along_axis)."""

    def _query(self, cand_positions):
        tree = KDTree(cand_positions, fast_build=True)
        m, k, n_c = len(self.points), self.k, len(cand_positions)
        _, idx = tree.query(self.points, k=k, distance_upper_bound=self.query_radius, split=False)
        idx = idx.reshape(m, k)
        found = idx < n_c
        idx = np.where(found, idx, 0)
        patch = np.where(found, self.cand_patch[idx], self.n_patches)
        order = np.argsort(patch, axis=1, kind="stable")
        self._idx = np.take_along_axis(idx, order, axis=1)
        patch = np.take_along_axis(patch, order, axis=1)
        self._found = np.take_along_axis(found, order, axis=1)
        patch = patch.ravel()
        head = patch < self.n_patches
        head[1:] &= (patch[1:] != patch[:-1]) | (np.arange(1, m * k) % k == 0)
        self._run_start = np.flatnonzero(head)
        self._run_patch = patch[self._run_start]
        self._run_row = self._run_start // k
        self._entry_run = np.cumsum(head) - 1
        self._queried_at = cand_positions.copy()
        self.n_queries += 1


def sum_squared_distances(a, ia, b, ib):
    return np.sum((a.take(ia, axis=0) - b.take(ib, axis=0)) ** 2, axis=1)


def sum_squared_norms(x, out):
    np.sum(x**2, axis=1, out=out)


def broadcast_data_columns(vertex_moments, offsets0, vertex, points, cols):
    """The M-step's data columns as filled before (one broadcast outer product, np.sum)."""
    n = len(vertex)
    cols[:, :13] = vertex_moments.take(vertex, axis=0)
    cols[:, 13:16] = points
    d = offsets0.take(vertex, axis=0)
    np.multiply(d[:, :, None], points[:, None, :], out=cols[:, 16:25].reshape(n, 3, 3))
    np.sum(points**2, axis=1, out=cols[:, 25])


def test_row_sums_are_numpys_to_the_bit():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(5000, 3)), rng.normal(size=(700, 3)) * 1e-3
    ia, ib = rng.integers(0, 5000, 9000), rng.integers(0, 700, 9000)
    assert np.array_equal(estep.squared_distances(a, ia, b, ib), sum_squared_distances(a, ia, b, ib))
    out, ref = np.empty(5000), np.empty(5000)
    mstep._squared_norms(a, out)
    sum_squared_norms(a, ref)
    assert np.array_equal(out, ref)
    vm, off = rng.normal(size=(700, 13)), rng.normal(size=(700, 3))
    cols, cref = np.empty((9000, 26)), np.zeros((9000, 26))
    mstep._data_columns(vm, off, ib, a.take(ia, axis=0), cols)
    broadcast_data_columns(vm, off, ib, a.take(ia, axis=0), cref)
    assert np.array_equal(cols, cref)


def test_candidate_tables_equal_the_argsort_ones():
    """Random candidates with exact duplicates (ties, as in a rest pose), observations beyond
    the query radius (misses, whole rows of them) and few patches per row."""
    rng = np.random.default_rng(5)
    cand = rng.uniform(-1.0, 1.0, size=(3000, 3))
    cand = np.concatenate([cand, cand[:800]])  # duplicates: equidistant neighbours
    patch = rng.integers(0, 40, len(cand))
    points = np.concatenate([rng.uniform(-1.0, 1.0, size=(2500, 3)), rng.uniform(3.0, 4.0, size=(50, 3))])
    normals = rng.normal(size=points.shape)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    cnorm = rng.normal(size=cand.shape)
    cnorm /= np.linalg.norm(cnorm, axis=1, keepdims=True)
    kw = dict(max_candidates=16, query_radius=0.3, requery_distance=0.05, normal_threshold=0.0)
    new = estep.CandidateSearch(points, normals, np.arange(len(cand)), patch, 40, **kw)
    old = ArgsortSearch(points, normals, np.arange(len(cand)), patch, 40, **kw)
    for step in range(3):  # the first query, a reuse, a re-query after a large move
        moved = cand + (0.0, 0.01, 0.2)[step]
        a, b = new.find(moved, cnorm, radius=0.25), old.find(moved, cnorm, radius=0.25)
        for name in ("_idx", "_found", "_run_start", "_run_patch", "_run_row", "_entry_run"):
            assert np.array_equal(getattr(new, name), getattr(old, name)), name
        for name in ("obs", "patch", "vertex"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert new.n_queries == old.n_queries == 2
    miss = ~new._found
    assert miss[-50:].all() and (miss.any(axis=1) & ~miss.all(axis=1)).any()  # whole and partial misses


@pytest.fixture(scope="module")
def bending_body():
    """The body mesh turning and bending (the upper half rotating about a horizontal axis),
    three frames of 6000 noiseless samples."""
    b = body_mesh()
    v, f = b.vertices, b.faces
    c = v.mean(axis=0)
    frames = []
    for t in (1, 2, 3):
        turn = Rotation.from_rotvec(np.radians(4.0 * t) * np.array([0.0, 0.0, 1.0])).as_matrix()
        bend = Rotation.from_rotvec(np.radians(6.0 * t) * np.array([1.0, 0.0, 0.0])).as_matrix()
        x = (v - c) @ turn.T + c + np.array([0.01 * t, 0.0, 0.0])
        up = x[:, 2] > c[2]
        x[up] = (x[up] - c) @ bend.T + c
        frames.append(sample_points(x, f, 6000, noise=0.0, seed=t))
    return Reference(v, f), frames


def track(reference, frames):
    tracker = Tracker(reference, TrackConfig())
    motions, out = None, []
    for points, normals in frames:
        r = tracker.track_frame(points, normals, motions)
        motions = r.motions
        out.append(r)
    return out


def test_tracked_vertices_equal_the_replaced_codes(bending_body, monkeypatch):
    reference, frames = bending_body
    fast = track(reference, frames)
    monkeypatch.setattr(em_module, "CandidateSearch", ArgsortSearch)
    monkeypatch.setattr(em_module, "squared_distances", sum_squared_distances)
    monkeypatch.setattr(estep, "squared_distances", sum_squared_distances)
    monkeypatch.setattr(mstep, "_data_columns", broadcast_data_columns)
    slow = track(reference, frames)
    for a, b in zip(fast, slow):
        assert a.iterations == b.iterations
        assert np.abs(a.vertices - b.vertices).max() <= 1e-9  # metres; in fact to the bit
        assert np.array_equal(a.vertices, b.vertices)
    # control: the case moves the mesh by centimetres, so equal outputs are not both the rest pose
    assert np.linalg.norm(fast[-1].vertices - reference.vertices, axis=1).mean() > 0.02
