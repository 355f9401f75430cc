import numpy as np
import pytest
from mvtrack.eval import geometry as g

from tests.conftest import sphere


def _closest_on_triangles(p, a, b, c):
    """Reference: closest points of triangles (a, b, c) to points p, all (..., 3), by the
    Voronoi-region tests of Ericson, Real-Time Collision Detection, 5.1.5 (an independent
    formulation from eval.geometry's plane-or-edges one)."""

    def dot(x, y):
        return np.einsum("...i,...i", x, y)

    ab, ac, ap, bp, cp = b - a, c - a, p - a, p - b, p - c
    d1, d2, d3, d4, d5, d6 = (
        dot(ab, ap),
        dot(ac, ap),
        dot(ab, bp),
        dot(ac, bp),
        dot(ab, cp),
        dot(ac, cp),
    )
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        out = a + ab * (vb / denom)[..., None] + ac * (vc / denom)[..., None]
        cases = [
            (
                (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
                b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[..., None],
            ),
            ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * (d2 / (d2 - d6))[..., None]),
            ((d6 >= 0) & (d5 <= d6), c),
            ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * (d1 / (d1 - d3))[..., None]),
            ((d3 >= 0) & (d4 <= d3), b),
            ((d1 <= 0) & (d2 <= 0), a),
        ]
    for cond, value in cases:  # reverse priority: the first test of Ericson's order wins
        out = np.where(cond[..., None], value, out)
    return out


def _sequence(T=6, subdivisions=2):
    """A sphere moving on a curve and breathing: (T, V, 3) truth vertices and faces."""
    v0, f = sphere(0.3, center=(0.0, 0.0, 1.0), subdivisions=subdivisions)
    t = np.arange(T)[:, None, None]
    centre = np.array([0.0, 0.0, 1.0])
    scale = 1.0 + 0.05 * np.sin(t)
    path = np.concatenate([0.04 * t, 0.01 * t**2, 0.0 * t], axis=2)
    return centre + (v0 - centre) * scale + path, f


def test_truth_against_itself_is_zero():
    truth, f = _sequence()
    idx, used = g.vertex_correspondence(truth[0], f, truth[0], f)
    assert used == "identity"
    assert np.all(g.vertex_errors(truth, truth, idx) == 0.0)


def test_truth_shifted_by_d_has_error_exactly_d():
    truth, f = _sequence()
    d = np.array([0.012, -0.02, 0.005])  # |d| = 2.385 cm
    shifted = truth + d
    idx, used = g.vertex_correspondence(shifted[0], f, truth[0], f)
    assert used == "identity"  # same faces: the tracker's reference was the truth's frame 0
    err = g.vertex_errors(shifted, truth, idx)
    assert err.shape == truth.shape[:2]
    np.testing.assert_allclose(err, np.linalg.norm(d), rtol=0, atol=1e-12)


def test_nearest_correspondence_recovers_a_permutation():
    truth, f = _sequence()
    rng = np.random.default_rng(3)
    perm = rng.permutation(truth.shape[1])  # tracked vertex i is truth vertex perm[i]
    inverse = np.argsort(perm)
    tracked = truth[:, perm].copy()
    tracked_faces = inverse[f]
    tracked[1:] += [0.0, 0.0, 0.01]  # after the matching frame, a 1 cm error
    idx, used = g.vertex_correspondence(tracked[0], tracked_faces, truth[0], f)
    assert used == "nearest"  # the faces differ, so auto does not assume the same order
    np.testing.assert_array_equal(idx, perm)
    err = g.vertex_errors(tracked, truth, idx)
    assert np.all(err[0] == 0.0)
    np.testing.assert_allclose(err[1:], 0.01, atol=1e-12)


def test_identity_needs_the_truth_vertex_count():
    truth, f = _sequence()
    with pytest.raises(ValueError, match="vertex count"):
        g.vertex_correspondence(truth[0][:-3], f[:10], truth[0], f, method="identity")


def test_point_mesh_distance_is_exact_against_brute_force():
    rng = np.random.default_rng(0)
    v, f = sphere(0.5, subdivisions=2)
    v = v + 0.08 * rng.standard_normal(v.shape)  # irregular triangles of many sizes
    pts = np.concatenate([rng.normal(size=(200, 3)) * 0.6 + [0, 0, 1], rng.normal(size=(50, 3)) * 4])
    d = g.point_mesh_distance(pts, v, f)
    tri = v[f]
    q = np.broadcast_to(pts[:, None], (len(pts), len(f), 3))
    closest = _closest_on_triangles(q, *(np.broadcast_to(tri[None, :, i], q.shape) for i in range(3)))
    brute = np.linalg.norm(closest - q, axis=2).min(axis=1)
    np.testing.assert_allclose(d, brute, rtol=0, atol=1e-12)
    # and the closest points are on the triangles: never farther than the nearest vertex
    assert np.all(d <= np.linalg.norm(pts[:, None] - v[None], axis=2).min(axis=1) + 1e-12)


def test_surface_distance_of_scaled_sphere_is_the_scale_gap():
    # Scaling a polyhedron about its centre by s moves each face plane out by (s - 1) h, with h
    # the face's distance to the centre, r cos(a) <= h <= r (a = half the angle a face spans).
    # Every sample of the outer surface is (s - 1) h from the parallel inner face, and no
    # sample of either is farther than (s - 1) r from the other surface.
    r, s = 0.4, 1.05
    v, f = sphere(r, center=(0.0, 0.0, 1.0), subdivisions=3)
    centre = np.array([0.0, 0.0, 1.0])
    outer = centre + (v - centre) * s
    h = np.abs(
        np.einsum(
            "ij,ij->i",
            np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
            v[f[:, 0]] - centre,
        )
    ) / np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    sd = g.surface_distance(outer, f, v, f, n_samples=4000, rng=np.random.default_rng(1))
    assert sd.a_to_b.min() >= (s - 1) * h.min() - 1e-12
    assert sd.a_to_b.max() <= (s - 1) * r + 1e-12
    assert sd.b_to_a.max() <= (s - 1) * r + 1e-12
    assert (s - 1) * h.min() <= sd.symmetric_mean <= (s - 1) * r
    self_sd = g.surface_distance(v, f, v, f, n_samples=2000, rng=np.random.default_rng(2))
    assert self_sd.hausdorff < 1e-12


def test_sampling_is_area_uniform_and_seeded():
    # a unit square split in a 1:3 area ratio: samples follow the areas
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.25, 0, 0]], float)
    f = np.array([[0, 4, 3], [4, 1, 2], [4, 2, 3]])
    a = g.sample_surface(v, f, 20000, rng=np.random.default_rng(5))
    b = g.sample_surface(v, f, 20000, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    # the left triangle (x <= 0.25 part below the diagonal to (0, 1)) holds 1/8 of the area
    left = a[:, 0] < 0.25 * (1 - a[:, 1])
    assert abs(left.mean() - 0.125) < 0.01  # 4 sigma of a binomial with n = 20000


def test_subject_height_is_z_extent():
    truth, _ = _sequence()
    assert g.subject_height(truth[0]) == pytest.approx(0.6 * (1 + 0.05 * np.sin(0)), abs=1e-9)


def test_jitter_of_truth_is_zero_excess_and_noise_shows():
    truth, f = _sequence(T=12)
    idx = np.arange(truth.shape[1])
    j = g.jitter(truth, truth, idx)
    assert np.all(j.excess == 0.0)
    np.testing.assert_allclose(j.tracked, j.truth)
    # iid noise of sigma per coordinate: the second difference has variance 6 sigma^2 per
    # coordinate, so |a_noise| has mean sqrt(6) sigma * E[chi_3] = sqrt(6) sigma * 2 sqrt(2 / pi)
    sigma = 0.002
    noisy = truth + sigma * np.random.default_rng(0).standard_normal(truth.shape)
    jn = g.jitter(noisy, truth, idx)
    expected = np.sqrt(6) * sigma * 2 * np.sqrt(2 / np.pi)
    # 10 frames x 162 vertices; the mean of |a| has a relative spread < 1%, 5% is safe
    assert jn.excess.mean() == pytest.approx(expected, rel=0.05)
    assert np.all(jn.tracked > jn.truth)


def test_acceleration_of_constant_velocity_is_zero():
    v0, _ = sphere(0.3, subdivisions=1)
    seq = v0 + np.arange(5)[:, None, None] * np.array([0.1, -0.2, 0.05])
    np.testing.assert_allclose(g.acceleration(seq), 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="3 frames"):
        g.acceleration(seq[:2])


def test_degenerate_triangles_measure_to_their_segment():
    # a zero-area (collinear) triangle is a segment: distance to its closest point on it
    v = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [5, 5, 5]])
    f = np.array([[0, 1, 2], [3, 3, 3]])
    d = g.point_mesh_distance(np.array([[1.0, 1.0, 0.0], [3.0, 0.0, 0.0], [-1.0, 0.0, 2.0]]), v, f)
    np.testing.assert_allclose(d, [1.0, 1.0, np.sqrt(5.0)], atol=1e-12)
