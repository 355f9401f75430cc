"""Per-frame surface detail (track.detail): smoke, shapes, bad input, correctness on spheres."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from track.detail import DetailConfig, surface_detail
from track.mesh import vertex_normals


def _sphere(radius, subdivisions, centre=(0.0, 0.0, 1.0)):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(s.vertices) + centre, np.asarray(s.faces, dtype=np.int64)


def _target(radius, centre=(0.0, 0.0, 1.0)):
    v, f = _sphere(radius, 5, centre)  # ~10k vertices, 2.5 cm edges at 0.32 m: dense like a hull
    return v, vertex_normals(v, f)


def test_mesh_is_pulled_onto_a_larger_sphere():
    v, f = _sphere(0.30, 3)  # mean edge ~5 cm: the 2 cm gap is within max_distance (1 edge)
    tv, tn = _target(0.32)
    out = surface_detail(v, f, tv, tn)
    r = np.linalg.norm(out - [0, 0, 1.0], axis=1)
    # point-to-plane onto a sphere tessellated at 2.5 cm: the chord sag is 0.3 mm; 1 mm is
    # well below the 20 mm gap closed
    assert np.abs(r - 0.32).max() < 1e-3
    assert out.shape == v.shape and out.dtype == np.float64


def test_mesh_is_pulled_in_onto_a_smaller_sphere():
    v, f = _sphere(0.30, 3)
    tv, tn = _target(0.285)
    out = surface_detail(v, f, tv, tn)
    r = np.linalg.norm(out - [0, 0, 1.0], axis=1)
    assert np.abs(r - 0.285).max() < 1e-3


def test_offsets_are_along_the_normals():
    v, f = _sphere(0.30, 3)
    tv, tn = _target(0.31)
    out = surface_detail(v, f, tv, tn)
    d = out - v
    radial = np.einsum("ij,ij->i", d, vertex_normals(v, f))
    tangential = np.linalg.norm(d - radial[:, None] * vertex_normals(v, f), axis=1)
    assert tangential.max() < 1e-3  # metres; radial moves are 10 mm


def test_far_target_leaves_the_mesh_in_place():
    v, f = _sphere(0.30, 3)
    tv, tn = _target(0.30, centre=(2.0, 0.0, 1.0))  # 2 m away: beyond max_distance everywhere
    out = surface_detail(v, f, tv, tn)
    assert np.abs(out - v).max() < 1e-9


def test_vertices_without_a_match_follow_their_neighbours():
    v, f = _sphere(0.30, 3)
    tv, tn = _target(0.32)
    keep = tv[:, 2] > 1.0 - 0.15  # the target lacks the bottom cap
    out = surface_detail(v, f, tv[keep], tn[keep])
    r = np.linalg.norm(out - [0, 0, 1.0], axis=1)
    bottom = v[:, 2] < 1.0 - 0.29
    # the uncovered cap is carried outward by the Laplacian (not left at 0.30 with a step)
    assert r[bottom].min() > 0.305


def test_smoothness_limits_a_single_vertex_spike():
    v, f = _sphere(0.30, 3)
    tv, tn = _target(0.30)
    i = int(np.argmax(v[:, 2]))  # top vertex: a 2 cm bump in the target right above it
    bump = np.linalg.norm(tv - v[i], axis=1) < 0.02
    tv = tv.copy()
    tv[bump] += (tv[bump] - [0, 0, 1.0]) * (0.02 / 0.30)
    out_smooth = surface_detail(v, f, tv, tn, config=DetailConfig(smoothness=10.0))
    out_sharp = surface_detail(v, f, tv, tn, config=DetailConfig(smoothness=0.01))
    rise = lambda o: np.linalg.norm(o[i] - [0, 0, 1.0]) - 0.30  # noqa: E731
    assert rise(out_sharp) > 0.015 and rise(out_smooth) < 0.5 * rise(out_sharp)


@pytest.mark.parametrize("kw, match", [
    ({"iterations": 0}, "iterations"), ({"iterations": 1.5}, "iterations"),
    ({"smoothness": -1.0}, "smoothness"), ({"max_distance": 0.0}, "max_distance"),
    ({"normal_threshold": 1.0}, "normal_threshold"), ({"enabled": "yes"}, "enabled"),
])
def test_bad_config_is_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        DetailConfig(**kw)


def test_bad_input_is_refused():
    v, f = _sphere(0.30, 2)
    tv, tn = _target(0.31)
    with pytest.raises(ValueError, match="target_normals"):
        surface_detail(v, f, tv, tn[:-1])
    with pytest.raises(ValueError, match="target_vertices"):
        surface_detail(v, f, np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="faces"):
        surface_detail(v, f + len(v), tv, tn)
    with pytest.raises(ValueError, match="vertices"):
        surface_detail(v[:, :2], f, tv, tn)
