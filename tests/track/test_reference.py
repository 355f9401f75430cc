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
    outside_distances,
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


# -- carving the reference by a first pass (track.reference.carve_reference, track.carving) -----

def bumped_sphere(subdivisions, radius=0.5, height=0.05, half_angle=35.0, axis=2):
    """An icosphere and the same mesh with a smooth phantom bump (``height`` m at its top,
    cos^2 profile to 0 at ``half_angle`` degrees from ``axis``): frame 0's hull with phantom
    volume that the other frames' hulls (the plain sphere) carve away."""
    v, f = sphere(subdivisions, radius)
    u = v / np.linalg.norm(v, axis=1, keepdims=True)
    ang = np.arccos(np.clip(u[:, axis], -1.0, 1.0))
    a = np.radians(half_angle)
    bump = np.where(ang < a, height * np.cos(0.5 * np.pi * ang / a) ** 2, 0.0)
    return v, v + bump[:, None] * u, f, bump


def _rows(reference, frame0_surface, sphere_surface, frames=8):
    """Outside distances of a reference carried rigidly (a perfect tracker that keeps its shape)
    through frame 0 (the bumped hull) and frames 1.. (the true sphere, rotated and moved)."""
    rows = [outside_distances(reference, *frame0_surface)]
    for t in range(1, frames):
        r = Rotation.from_rotvec([0.0, 0.0, 0.4 * t]).as_matrix()
        shift = np.array([0.1 * t, 0.0, 0.0])
        pts, nrm = sphere_surface
        rows.append(outside_distances(reference @ r.T + shift, pts @ r.T + shift, nrm @ r.T))
    return np.stack(rows)


def test_carving_flattens_a_phantom_bump_and_leaves_a_correct_reference():
    from mvtrack.geometry import vertex_normals
    from mvtrack.track.reference import carve_reference

    v, vb, f, bump = bumped_sphere(4)  # 2562 vertices, edges 3.8 cm, bump 5 cm high
    hull0 = sample_points(vb, f, 40000, noise=0.0, seed=1)
    rng = np.random.default_rng(2)
    p = rng.normal(size=(40000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    true_surface = (0.5 * p, p)  # exact sphere samples, 4.4 mm apart
    carved, depth = carve_reference(vb, f, _rows(vb, hull0, true_surface))
    err = np.abs(np.linalg.norm(carved, axis=1) - 0.5)
    # the bump (5 cm) is gone to within a few mm: on average 3 mm, at worst 1 cm at its top,
    # where the Laplacian smoothing of the depth (one ring) rounds the peak off
    assert err[bump > 0].mean() < 0.004 and err[bump > 0].max() < 0.010
    assert err[bump == 0].max() < 0.003  # the smoothing's leak beyond the bump's edge: < 3 mm
    assert depth.max() <= 4.0 * 0.0378 + 1e-9  # capped at 4 meanEdge
    # control: the correct sphere as reference is inside every frame's hull and stays put
    # (to 1 mm: the samples' spacing puts it at most ~0.02 mm outside a sample's tangent plane)
    kept, kept_depth = carve_reference(v, f, _rows(v, hull0, true_surface))
    assert np.abs(kept - v).max() < 1e-3 and kept_depth.max() < 1e-3
    # and inward is along the reference's normals
    moved = vb - carved
    n = vertex_normals(vb, f)
    assert np.allclose(moved, depth[:, None] * n)


def test_carving_ignores_untracked_frames_and_validates():
    from mvtrack.track.reference import carve_reference

    v, vb, f, bump = bumped_sphere(3)
    rows = np.full((5, len(v)), np.nan)
    rows[2] = 0.02 * (bump > 0)  # one frame with data: its distances are the quantile
    carved, depth = carve_reference(vb, f, rows, smoothness=0.0)
    assert np.allclose(depth, 0.02 * (bump > 0))
    assert np.array_equal(carve_reference(vb, f, np.full((3, len(v)), np.nan))[0], vb)
    with pytest.raises(ValueError, match="outside"):
        carve_reference(vb, f, rows[:, :10])
    with pytest.raises(ValueError, match="quantile"):
        carve_reference(vb, f, rows, quantile=120)


def test_first_pass_carves_a_phantom_bump_through_the_tracker():
    from mvtrack.track.carving import ReferenceCarver

    v, vb, f, bump = bumped_sphere(3, axis=0)  # 642 vertices, edges 7.5 cm
    frames = list(range(6))
    obs = {0: sample_points(vb, f, 6000, noise=0.0, seed=0)}
    obs.update({t: sample_points(v, f, 6000, noise=0.0, seed=t) for t in frames[1:]})
    for start, name in ((vb, "bumped"), (v, "correct")):
        carver = ReferenceCarver(Reference(start, f), frames)
        rows = np.stack([carver.step(*obs[t], frame=t) for t in carver.order])
        ref, rec = carver.carved(rows)
        assert rows.shape == (6, len(v)) and np.array_equal(ref.faces, f)
        moved = np.linalg.norm(ref.vertices - start, axis=1)
        if name == "correct":  # a reference inside every hull is left alone (1 mm)
            assert moved.max() < 1e-3 and rec["moved_over_1cm"] == 0
        else:
            # the EM itself draws the bump's top 2 cm toward the sphere's data (rigidity keeps
            # the rest): the remaining ~3 cm outside frames 1-5 are carved, at least 1 cm at the
            # top (one-ring smoothing of 7.5 cm edges rounds the peak), nothing off the bump
            top = int(np.argmax(bump))
            assert moved[top] > 0.01 and rec["frames"] == 6
            assert moved[bump == 0].max() < 1e-3 + 0.3 * moved.max()
            assert np.all(np.linalg.norm(ref.vertices, axis=1)[bump > 0] > 0.5 - 0.01)  # never through the sphere


def test_carving_relative_to_patches_spares_a_lagging_patch():
    """A patch whose vertices are all outside by 3 cm in most frames (a limb the tracker lags
    behind) is tracking error, not phantom volume: relative to the patch's median it is not
    carved, while a bump inside a patch whose other vertices fit is carved as without groups."""
    from mvtrack.track.reference import carve_reference

    v, vb, f, bump = bumped_sphere(4, axis=2)  # bump around +z
    groups = (v[:, 0] > 0).astype(int) + 2 * (v[:, 1] > 0) + 4 * (v[:, 2] > 0)  # octants
    lag = groups == 1  # the octant x > 0, y < 0, z < 0: away from the bump
    rows = np.zeros((8, len(v)))
    rows[1:, :] = bump  # frames 1-7: the bump's vertices are outside by its height
    rows[2:, lag] += 0.03  # frames 2-7: the whole lagging octant 3 cm outside
    with_groups = carve_reference(vb, f, rows, groups=groups, smoothness=0.0)[1]
    without = carve_reference(vb, f, rows, smoothness=0.0)[1]
    assert np.allclose(without[lag], 0.03) and np.all(with_groups[lag] < 1e-9)
    top = bump > 0.03  # the bump's upper part: less than half of any octant, so the median fits
    assert np.allclose(with_groups[top], bump[top]) and np.allclose(without[top], bump[top])
    with pytest.raises(ValueError, match="groups"):
        carve_reference(vb, f, rows, groups=groups[:5])
