"""Per-frame surface detail (track.detail) against known truth: concentric spheres (the target
radius), a turned ellipsoid (the turned tip), a far target (no motion); bad input."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from mvtrack.track.detail import DetailConfig, SurfaceDetail, surface_detail
from mvtrack.track.mesh import mean_edge_length, vertex_normals

CENTRE = np.array([0.0, 0.0, 1.0])
CONVERGED = DetailConfig(iterations=12)


def _sphere(radius, subdivisions, centre=CENTRE):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(s.vertices) + centre, np.asarray(s.faces, dtype=np.int64)


def _target(radius, centre=CENTRE):
    v, f = _sphere(radius, 5, centre)  # ~10k vertices, 2.5 cm edges at 0.32 m: dense like a hull
    return v, vertex_normals(v, f)


def _radius(x):
    return np.linalg.norm(x - CENTRE, axis=1)


@pytest.mark.parametrize("target_radius", [0.32, 0.285])
def test_mesh_is_pulled_onto_a_concentric_sphere(target_radius):
    v, f = _sphere(0.30, 3)  # mean edge ~5 cm: the 1.5-2 cm gap is within max_distance
    tv, tn = _target(target_radius)
    out = surface_detail(v, f, tv, tn, config=CONVERGED)
    # point-to-plane onto a sphere tessellated at 2.5 cm: the chord sag is 0.3 mm; 1 mm is
    # well below the 15-20 mm gap closed
    assert np.abs(_radius(out) - target_radius).max() < 1e-3
    assert out.shape == v.shape and out.dtype == np.float64


def test_default_rounds_close_most_of_the_gap():
    v, f = _sphere(0.30, 3)
    tv, tn = _target(0.32)
    assert np.abs(_radius(surface_detail(v, f, tv, tn)) - 0.32).max() < 1e-3


def test_a_turned_feature_is_followed_along_the_surface():
    """An ellipsoid turned by 6 degrees about its short axis: its tips must move sideways,
    which no offset along the normals can do (at the tip the normal points along the axis)."""
    def ellipsoid(subdiv, angle):
        v, f = _sphere(1.0, subdiv, centre=np.zeros(3))
        v = v * [0.4, 0.12, 0.12]
        c, s = np.cos(angle), np.sin(angle)
        return v @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + CENTRE, f
    v, f = ellipsoid(3, 0.0)
    tv, tf = ellipsoid(5, np.radians(6.0))
    tip = int(np.argmax(v[:, 0]))
    truth_tip = tv[int(np.argmax((tv - CENTRE) @ [np.cos(np.radians(6)), np.sin(np.radians(6)), 0]))]
    out = surface_detail(v, f, tv, vertex_normals(tv, tf), config=CONVERGED)
    before = np.linalg.norm(v[tip] - truth_tip)  # 4.2 cm: the tip swings 0.4 m x 0.105 rad
    after = np.linalg.norm(out[tip] - truth_tip)
    # the tip's normal is x: a normal offset cannot move it in y at all. The hull rows pull it
    # sideways part of the way (8 mm of the 42; the Laplacian and the reach of 2 edges hold it):
    # a turned snout or ear is followed in part, the rest is the EM's job
    assert out[tip, 1] - v[tip, 1] > 5e-3 and after < 0.9 * before


def test_far_target_leaves_the_mesh_in_place():
    v, f = _sphere(0.30, 3)
    tv, tn = _target(0.30, centre=CENTRE + [2.0, 0.0, 0.0])  # 2 m away: beyond max_distance
    out = surface_detail(v, f, tv, tn)
    assert np.abs(out - v).max() < 1e-9


def test_unmatched_vertices_follow_their_neighbours():
    v, f = _sphere(0.30, 3)
    tv, tn = _target(0.32)
    keep = tv[:, 2] > 1.0 - 0.15  # the target lacks the bottom cap
    cfg = DetailConfig(iterations=12, smoothness=0.3)
    out = surface_detail(v, f, tv[keep], tn[keep], config=cfg)
    bottom = v[:, 2] < 1.0 - 0.29
    # the uncovered cap is carried outward by the Laplacian (not left at 0.30 with a step)
    assert _radius(out)[bottom].min() > 0.305


def test_smoothness_limits_a_single_vertex_spike():
    v, f = _sphere(0.30, 3)
    tv, tn = _target(0.30)
    i = int(np.argmax(v[:, 2]))  # top vertex: a 2 cm bump in the target right above it
    bump = np.linalg.norm(tv - v[i], axis=1) < 0.02
    tv = tv.copy()
    tv[bump] += (tv[bump] - CENTRE) * (0.02 / 0.30)
    smooth = surface_detail(v, f, tv, tn, config=DetailConfig(iterations=12, smoothness=10.0))
    sharp = surface_detail(v, f, tv, tn, config=DetailConfig(iterations=12, smoothness=0.001))
    rise = lambda o: np.linalg.norm(o[i] - CENTRE) - 0.30  # noqa: E731
    assert rise(sharp) > 0.01 and rise(smooth) < 0.5 * rise(sharp)


def test_the_reusable_step_lands_on_each_frames_own_sphere():
    """``SurfaceDetail`` keeps the mesh's Laplacian between frames: each call must still follow
    that call's target alone (known truth: the target radius), not the previous frame's."""
    v, f = _sphere(0.30, 3)
    step = SurfaceDetail(f, len(v), mean_edge_length(v, f), config=CONVERGED)
    for radius in (0.32, 0.285, 0.31):
        out = step(v, *_target(radius))
        assert np.abs(_radius(out) - radius).max() < 1e-3  # the chord sag bound of the test above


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
