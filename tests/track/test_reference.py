"""Reference building: decimation of frame 0 and fitting a user template."""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from tests.track.synth import sample_points
from track.mesh import Reference, edges_of
from track.reference import align_similarity, decimate, fit_template, reference_from_mesh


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
    assert np.all(counts == 2) and len(edges_of(df)) == len(counts)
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
