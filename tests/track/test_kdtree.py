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


@pytest.mark.parametrize("busy", [False, True])
def test_a_query_split_with_the_helper_thread_gives_the_same_arrays(busy):
    import threading
    from concurrent.futures import ThreadPoolExecutor

    pytest.importorskip("pykdtree")
    rng = np.random.default_rng(5)
    data = rng.normal(size=(4000, 3))
    x = rng.normal(size=(5001, 3))  # odd: unequal halves
    tree = KDTree(data)
    want = tree.query(x, k=8, distance_upper_bound=0.3)
    release = threading.Event()
    with ThreadPoolExecutor(1, initializer=_kdtree.mark_helper_thread) as pool:
        if busy:  # the worker is occupied: the caller answers both halves itself
            pool.submit(release.wait, 30)
        asked = []
        real = tree._query

        def spy(q, *a):
            asked.append((threading.current_thread() is threading.main_thread(), len(q)))
            return real(q, *a)

        tree._query = spy
        with _kdtree.helper_thread(pool):
            got = tree.query(x, k=8, distance_upper_bound=0.3)
            small = tree.query(x[:100], k=8, distance_upper_bound=0.3)  # below the split size
        release.set()
        # inside the helper's own thread a query is never split
        in_helper = pool.submit(tree.query, x, k=8, distance_upper_bound=0.3).result()
    for a, b in zip(got, want):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert all(np.array_equal(a, b[:100]) for a, b in zip(small, want))
    assert all(np.array_equal(a, b) for a, b in zip(in_helper, want))
    halves = sorted(asked[:2], key=lambda a: a[1])
    assert [n for _, n in halves] == [2500, 2501]
    if busy:  # (idle, the worker takes the second half unless the caller is done with the first sooner)
        assert halves[1][0]  # the caller took it back
    assert asked[2] == (True, 100) and asked[3] == (False, 5001)
    assert _kdtree._helper is None  # the block restored it


def test_split_queries_installs_one_helper_for_the_block_and_gives_the_same_arrays():
    from mvtrack.track.pipeline import split_queries

    rng = np.random.default_rng(5)
    data, x = rng.normal(size=(4000, 3)), rng.normal(size=(6000, 3))  # above the split size
    want_d, want_i = KDTree(data).query(x, k=8)
    with split_queries(2):
        assert _kdtree._helper is not None  # queries in the block are offered in halves
        d, i = KDTree(data).query(x, k=8)
    assert _kdtree._helper is None  # the block leaves no helper behind
    np.testing.assert_array_equal(i, want_i)
    np.testing.assert_array_equal(d, want_d)
    with split_queries(1):
        assert _kdtree._helper is None
    with pytest.raises(ValueError, match="threads"):
        with split_queries(3):
            pass
