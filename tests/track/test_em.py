"""EM tracker behaviour: rigid recovery, outliers, a vanished limb, separate objects, accuracy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from mvtrack.checks import EmptyResultError, config_from_dict, config_to_dict
from mvtrack.data_synth.body import body_mesh
from mvtrack.data_synth.scenes import make_scene
from mvtrack.data_synth.skeleton import JOINT_INDEX
from mvtrack.track import FrameResult, Reference, TrackConfig, Tracker, track_sequence
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from tests.track.synth import add_outliers, sample_points

NOISE = 0.002  # metres: a good visual hull's point noise


@pytest.fixture(scope="module")
def dancer():
    return make_scene("dancer", n_frames=60, seed=0)


def observe(scene, frames, n=10000, **kw):
    return [sample_points(scene.vertices[t], scene.faces, n, noise=NOISE, seed=t, **kw)
            for t in frames]


def run(reference, obs, config=None, bounds=None):
    return list(track_sequence(reference, obs, config, bounds=bounds))


def vertex_errors(results, truth):
    """(T, V) distance of each tracked vertex to the same truth vertex, metres."""
    return np.stack([np.linalg.norm(r.vertices - truth[t], axis=1) for t, r in enumerate(results)])


def test_rigid_motion_is_recovered():
    b = body_mesh()
    v, f = b.vertices, b.faces
    size = float(np.linalg.norm(np.ptp(v, axis=0)))  # bounding-box diagonal, ~2.2 m
    rot = Rotation.from_rotvec(np.radians(3.0) * np.array([0.3, -0.4, 0.87])).as_matrix()
    c = v.mean(axis=0)
    moved = (v - c) @ rot.T + c + np.array([0.012, -0.016, 0.0])
    pts, nrm = sample_points(moved, f, 20000, noise=0.0, seed=3)
    # run to convergence: point-to-point EM creeps along the surface, the default stops early
    res = Tracker(Reference(v, f), TrackConfig(max_iters=100, convergence=0.01)).track_frame(
        pts, nrm)
    # the rigid transform best fitting the tracked vertices (Kabsch)
    a, m = v - v.mean(axis=0), res.vertices - res.vertices.mean(axis=0)
    u, _, vt = np.linalg.svd(m.T @ a)
    r_fit = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    fitted = a @ r_fit.T + res.vertices.mean(axis=0)
    # the bound: the recovered motion within 0.1% of the mesh size at every vertex
    assert np.linalg.norm(fitted - moved, axis=1).max() <= 1e-3 * size
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(r_fit @ rot.T).as_rotvec())) < 0.2
    # per vertex the mesh also carries the sampling jitter of 2 points per vertex: 0.15%
    assert np.linalg.norm(res.vertices - moved, axis=1).mean() <= 1.5e-3 * size
    assert res.energy_rigidity >= 0 and res.outlier_fraction < 0.02


def test_sequence_api_and_warm_start(dancer):
    ref = Reference(dancer.vertices[0], dancer.faces)
    obs = observe(dancer, range(3))
    results = run(ref, obs)
    assert len(results) == 3 and all(isinstance(r, FrameResult) for r in results)
    tracker = Tracker(ref)
    manual, motions = [], None
    for p, n in obs:
        manual.append(tracker.track_frame(p, n, motions))
        motions = manual[-1].motions
    for a, b in zip(results, manual, strict=True):
        assert a.vertices.shape == ref.vertices.shape
        assert np.array_equal(a.vertices, b.vertices)  # deterministic, frame t-1 warm start
        assert np.allclose(np.linalg.norm(a.normals, axis=1), 1.0)
        assert 1 <= a.iterations <= TrackConfig().max_iters and a.sigma > 0
        rot = a.motions.rotations
        assert np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-9)


def test_outliers_barely_change_the_error(dancer):
    frames = range(8)
    ref = Reference(dancer.vertices[0], dancer.faces)
    clean = observe(dancer, frames, n=8000)
    dirty = [add_outliers(p, n, 0.3, seed=100 + t) for t, (p, n) in enumerate(clean)]
    # the outlier component lives on the scene's box (the paper's), the same for both runs
    e_clean = vertex_errors(run(ref, clean, bounds=dancer.volume), dancer.vertices).mean()
    results = run(ref, dirty, bounds=dancer.volume)
    e_dirty = vertex_errors(results, dancer.vertices).mean()
    # the bound: 30% outliers (uniform + floor slab) change the mean error by <= 10%
    assert e_dirty <= 1.10 * e_clean
    # the outlier component takes most of them (the added points are 23% of the total)
    assert np.mean([r.outlier_fraction for r in results]) > 0.15


def test_vanished_limb_follows_and_recovers(dancer):
    part = np.argmax(body_mesh().weights, axis=1)
    arm = np.isin(part, [JOINT_INDEX[j] for j in ("l_elbow", "l_wrist")])
    frames, gone = range(14), range(4, 9)
    obs = [sample_points(dancer.vertices[t], dancer.faces, 8000, noise=NOISE, seed=t,
                         keep_vertices=~arm if t in gone else None) for t in frames]
    e = vertex_errors(run(Reference(dancer.vertices[0], dancer.faces), obs, bounds=dancer.volume),
                      dancer.vertices)
    arm_err = e[:, arm].mean(axis=1)
    travel = np.linalg.norm(dancer.vertices[gone[-1], arm].mean(axis=0)
                            - dancer.vertices[gone[0] - 1, arm].mean(axis=0))
    assert travel > 0.2  # the forearm moves ~30 cm while unseen: standing still would fail
    # while unseen it follows the body (rigidity to the upper arm): within 4 cm
    assert arm_err[list(gone)].max() < 0.04
    # when its points return it is pulled back at once: half the error of the last unseen frame
    assert arm_err[gone[-1] + 1] < 0.5 * arm_err[gone[-1]]
    assert arm_err[gone[-1] + 1:].max() < 0.015
    # and the rest of the body tracks as usual (1 cm = 0.6% of the height)
    assert e[:, ~arm].mean(axis=1).max() < 0.01


def test_separate_objects_are_tracked_independently():
    scene = make_scene("balls", n_frames=10, seed=0)
    ref = Reference(scene.vertices[0], scene.faces)
    tracker = Tracker(ref)
    labels = tracker.patches.labels
    for k in range(tracker.n_patches):  # no patch spans two objects
        assert len(np.unique(scene.object_id[labels == k])) == 1
    obs = observe(scene, range(scene.n_frames), n=5000)
    results = run(ref, obs, bounds=scene.volume)
    for o in range(scene.n_objects):
        sel = scene.object_id == o
        size = np.linalg.norm(np.ptp(scene.vertices[0, sel], axis=0))
        faces = scene.faces[np.all(sel[scene.faces], axis=1)] - np.flatnonzero(sel)[0]
        for t, r in enumerate(results):
            truth = scene.vertices[t, sel]
            # each object follows its own motion: centroid within 5% of its size ...
            assert np.linalg.norm(r.vertices[sel].mean(axis=0) - truth.mean(axis=0)) < 0.05 * size
            # ... and lies on its own surface (mean distance to dense truth samples, 2.5%)
            dense, _ = sample_points(truth, faces, 4000, noise=0.0, seed=t)
            assert cKDTree(dense).query(r.vertices[sel])[0].mean() < 0.025 * size, f"object {o}"
    # the rigid tumbling box, whose vertices are identifiable, is followed vertex by vertex
    box = scene.object_id == 2
    size = np.linalg.norm(np.ptp(scene.vertices[0, box], axis=0))
    assert vertex_errors(results, scene.vertices)[:, box].mean() < 0.02 * size


@pytest.mark.slow
def test_dancer_accuracy_and_no_drift(dancer):
    ref = Reference(dancer.vertices[0], dancer.faces)
    per_frame = vertex_errors(run(ref, observe(dancer, range(dancer.n_frames))),
                              dancer.vertices).mean(axis=1)
    # the bound: mean vertex error <= 1% of the subject's height over 60 frames
    assert per_frame.mean() <= 0.01 * dancer.height
    # no upward drift: the last third is no worse than the worst pose in the middle
    third = len(per_frame) // 3
    assert per_frame[-third:].mean() <= per_frame[third:2 * third].max()
    assert per_frame.max() <= 0.02 * dancer.height


def test_bad_input_is_refused(dancer):
    tracker = Tracker(Reference(dancer.vertices[0], dancer.faces))
    p, n = observe(dancer, [0], n=500)[0]
    with pytest.raises(ValueError, match="points"):
        tracker.track_frame(p[:, :2], n)
    with pytest.raises(ValueError, match="normals"):
        tracker.track_frame(p, n[:-1])
    with pytest.raises(ValueError, match="normals"):
        tracker.track_frame(p, np.zeros_like(n))
    with pytest.raises(EmptyResultError):
        tracker.track_frame(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="frame 1"):
        list(track_sequence(tracker.reference, [(p, n), (p[:, :2], n)]))
    with pytest.raises(ValueError, match="reference.faces"):
        Reference(dancer.vertices[0], dancer.faces + 10**6)


def test_config_validation_and_round_trip():
    cfg = TrackConfig(patch_size=3, sigma0=5.0)
    assert config_from_dict(TrackConfig, config_to_dict(cfg)) == cfg
    for bad in ({"patch_size": 0}, {"normal_threshold": 1.5},
                {"sigma_min": 10.0}, {"outlier_proportion": 1.0}, {"data_weight": -1.0}):
        (name,) = bad
        with pytest.raises(ValueError, match=name):
            dataclasses.replace(cfg, **bad)
    # the variants measured and left off (docs/tracking.md) are not options any more
    for gone in ("priors", "data_scaling", "match_on", "neighbor_predictions", "mode", "sigma_ref",
                 "outlier_weight"):
        with pytest.raises(TypeError):
            TrackConfig(**{gone: None})
