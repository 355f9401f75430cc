"""track._kdtree answers as scipy's cKDTree does (points in general position: no exact ties, whose
order the two libraries break differently)."""

import numpy as np
import pytest
from mvtrack.track import _kdtree
from mvtrack.track._kdtree import KDTree
from scipy.spatial import cKDTree


@pytest.mark.parametrize("k", [1, 4, 16])
@pytest.mark.parametrize("bound", [np.inf, 0.05])
def test_same_neighbours_as_ckdtree(k, bound):
    rng = np.random.default_rng(3)
    data = rng.normal(size=(3000, 3)) * [0.3, 0.9, 0.2]
    x = rng.normal(size=(2000, 3)) * 0.5
    want_d, want_i = cKDTree(data).query(x, k=k, distance_upper_bound=bound)
    for fast_build in (False, True):
        d, i = KDTree(data, fast_build=fast_build).query(x, k=k, distance_upper_bound=bound, workers=-1)
        assert d.shape == want_d.shape and i.shape == want_i.shape
        assert i.dtype == np.int64
        np.testing.assert_array_equal(i, want_i)  # a miss is index n, as cKDTree reports it
        np.testing.assert_array_equal(d, want_d)
    if bound < np.inf:  # the control: the bound does leave misses to compare
        assert np.any(want_i == len(data)) and np.any(want_i < len(data))


def test_more_neighbours_than_points_and_no_queries():
    data = np.array([[0.0, 0, 0], [1, 0, 0]])
    d, i = KDTree(data).query(np.array([[0.1, 0, 0]]), k=3)
    np.testing.assert_array_equal(i, [[0, 1, 2]])
    assert np.isinf(d[0, 2])
    d, i = KDTree(data).query(np.zeros((0, 3)), k=2)
    assert d.shape == (0, 2) and i.shape == (0, 2)


def test_fast_path_is_used_when_installed():
    pytest.importorskip("pykdtree")
    assert _kdtree.FAST
    assert KDTree(np.random.default_rng(0).normal(size=(50, 3)))._fast
