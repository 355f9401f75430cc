"""Reference building: decimation of frame 0 and fitting a user template."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from mvtrack.geometry import mesh_edges
from mvtrack.track.mesh import Reference
from mvtrack.track.reference import (
    align_similarity,
    choose_reference_frame,
    decimate,
    fit_template,
    hull_stats,
    reference_from_mesh,
)
from scipy.spatial.transform import Rotation

from tests.track.synth import sample_points


def sphere(subdivisions, radius=0.5):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)


def test_decimation_hits_the_target_and_stays_closed():
    v, f = sphere(5)  # 10242 vertices
    dv, df = decimate(v, f, target_vertices=2000)
    assert abs(len(dv) - 2000) <= 100  # quadric collapse lands within a few % of the target
    # still a closed 2-manifold on the sphere: every edge in exactly two faces, radius kept
    e = np.sort(np.concatenate([df[:, [0, 1]], df[:, [1, 2]], df[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    assert np.all(counts == 2) and len(mesh_edges(df)) == len(counts)
    assert np.allclose(np.linalg.norm(dv, axis=1), 0.5, atol=0.01)  # 1 cm on a 0.5 m sphere
    small = reference_from_mesh(dv, df, target_vertices=5000)
    assert np.array_equal(small.vertices, dv)  # already small enough: untouched


def test_template_is_fitted_to_frame0():
    v, f = sphere(3, radius=1.0)
    # the template: an ellipsoid of the wrong scale, position and (slightly) orientation
    target = v * [0.3, 0.2, 0.5]
    rot = Rotation.from_rotvec([0.0, 0.0, 0.2]).as_matrix()
    template = Reference((v * [0.3, 0.2, 0.5]) @ rot.T * 2.0 + [1.0, 2.0, 3.0], f)
    s, r, t = align_similarity(template.vertices, target)
    assert abs(s - 0.5) < 0.02  # scale within 4%
    pts, nrm = sample_points(target, f, 8000, noise=0.0, seed=0)
    fitted = fit_template(template, pts, nrm)
    assert np.array_equal(fitted.faces, f)
    # fitted onto the frame-0 ellipsoid: radial distance to it (10k samples, 1 cm apart, and
    # the tracker's rigidity leave a few mm), 2% of its 0.5 m half-axis at worst
    q = np.linalg.norm(fitted.vertices / [0.3, 0.2, 0.5], axis=1)
    d = np.linalg.norm(fitted.vertices, axis=1) * np.abs(1.0 - 1.0 / q)
    assert d.mean() < 0.003 and d.max() < 0.01


def test_hull_stats_count_handles_components_and_volume():
    v, f = sphere(3, radius=0.5)
    s = hull_stats(v, f)
    # an icosphere of 642 vertices holds ~1.5% less than the true ball: 2% tolerance
    assert s.handles == 0 and s.components == 1
    assert abs(s.volume - 4 / 3 * np.pi * 0.5**3) < 0.02 * 4 / 3 * np.pi * 0.5**3
    t = trimesh.creation.torus(major_radius=0.45, minor_radius=0.22, major_sections=48,
                               minor_sections=24)
    ts = hull_stats(np.asarray(t.vertices), np.asarray(t.faces, dtype=np.int64))
    assert ts.handles == 1 and ts.components == 1
    assert abs(ts.volume - 2 * np.pi**2 * 0.45 * 0.22**2) < 0.02 * ts.volume  # polygonal: 2%
    two = (np.concatenate([v, v + 3.0]), np.concatenate([f, f + len(v)]))
    assert hull_stats(*two).components == 2 and hull_stats(*two).handles == 0


def test_reference_frame_has_fewest_handles_then_least_volume():
    torus = trimesh.creation.torus(major_radius=0.45, minor_radius=0.22, major_sections=48,
                                   minor_sections=24)
    frames = [(np.asarray(torus.vertices), np.asarray(torus.faces, dtype=np.int64)),  # 0.43 m³
              sphere(3, radius=0.5),   # 0.52 m³
              sphere(3, radius=0.48),  # 0.46 m³: the smallest without a handle
              sphere(3, radius=0.3),   # 0.11 m³: far below the median, a hull missing parts
              sphere(3, radius=0.5)]
    k, stats = choose_reference_frame(frames)
    assert k == 2 and len(stats) == 5 and stats[0].handles == 1
    # without the volume guard the shrunken hull would win
    assert choose_reference_frame(frames, min_volume_ratio=0.0)[0] == 3
    with pytest.raises(ValueError, match="no meshes"):
        choose_reference_frame([])
