"""Appearance anchors (track.anchors): a tangential slide the geometry cannot see is undone.

On a sphere the observed points are the same whether or not the mesh spun about its centre, so
the geometry-only EM has no reason to follow the spin; the anchors (each vertex's projection
must land where the flow says the material point went) must bring it along. (A flat sheet on a
larger observed plane is not a clean case: the points beyond its edges stretch it.)
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from mvtrack.geometry import rotations_from_axis_angle
from mvtrack.track import Reference, TrackConfig, Tracker
from mvtrack.track.anchors import HUBER_PX, Anchors, anchor_term
from mvtrack.track.deform import Motions
from scipy.spatial.transform import Rotation

from tests.track.synth import sample_points

FOCAL = 600.0  # pixels: 640x480-class cameras
# Within one M-step the data term holds each vertex to its matched points; only the E-steps let
# it creep along the surface. With 3 points per vertex (as on the dancer: 10k points, 5k
# vertices) this weight lets the anchors win within a few EM iterations.
WEIGHT = 30.0


class Pinhole:
    """A pinhole camera at ``centre`` looking at ``target`` (no distortion), pure numpy."""

    def __init__(self, centre, target):
        self.c = np.asarray(centre, float)
        z = np.asarray(target, float) - self.c
        z /= np.linalg.norm(z)
        up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(z, up)
        x /= np.linalg.norm(x)
        self.r = np.stack([x, np.cross(z, x), z])

    def project(self, p):
        q = (p - self.c) @ self.r.T
        return FOCAL * q[:, :2] / q[:, 2:]

    def jacobian(self, p):
        q = (p - self.c) @ self.r.T
        z = q[:, 2]
        j = np.zeros((len(p), 2, 3))
        j[:, 0, 0] = j[:, 1, 1] = FOCAL / z
        j[:, :, 2] = -FOCAL * q[:, :2] / z[:, None] ** 2
        return j @ self.r


def flow_anchors(cams, before, after, normals, *, vertex=None):
    """Rows of every camera that faces the vertex: the true projected motion before -> after."""
    rows = []
    idx = np.arange(len(before)) if vertex is None else vertex
    for cam in cams:
        facing = np.sum(normals[idx] * (cam.c - before[idx]), axis=1) > 0
        v = idx[facing]
        rows.append((v, before[v], cam.jacobian(before[v]),
                     cam.project(after[v]) - cam.project(before[v])))
    v, o, j, t = (np.concatenate(x) for x in zip(*rows))
    return Anchors(vertex=v, origin=o, jacobian=j, target=t, weight=np.ones(len(v)))


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.4)
    return np.asarray(m.vertices, float) + [0.0, 0.0, 1.0], np.asarray(m.faces, np.int64)


def _spun(v, degrees=4.0):
    """The vertices turned by ``degrees`` about the vertical axis through their centroid."""
    c = v.mean(axis=0)
    return (v - c) @ Rotation.from_rotvec([0, 0, np.radians(degrees)]).as_matrix().T + c


def _ring(n=6, radius=3.0, height=1.0):
    return [Pinhole([radius * np.cos(a), radius * np.sin(a), height + 0.5 * (i % 2)], [0, 0, 1.0])
            for i, a in enumerate(np.linspace(0, 2 * np.pi, n, endpoint=False))]


def test_sphere_spin_is_undone_by_the_anchors(sphere):
    """The sphere spun by 4 degrees about its axis (2.8 cm at the equator) looks the same to the
    geometry term; anchors from 6 cameras whose flow shows the spin bring the mesh along."""
    v, f = sphere
    ref = Reference(v, f)
    spun = _spun(v)
    pts, nrm = sample_points(spun, f, 2000, noise=0.001, seed=1)
    tracker = Tracker(ref, TrackConfig(appearance_weight=WEIGHT))
    normals = trimesh.Trimesh(v, f, process=False).vertex_normals
    anchors = flow_anchors(_ring(), v, spun, normals)
    geo = tracker.track_frame(pts, nrm)
    anc = tracker.track_frame(pts, nrm, anchors=anchors)
    slide = np.linalg.norm(spun - v, axis=1).mean()
    err_geo = np.linalg.norm(geo.vertices - spun, axis=1).mean()
    err_anc = np.linalg.norm(anc.vertices - spun, axis=1).mean()
    assert slide > 0.015 and err_geo > 0.8 * slide  # geometry alone does not see the spin
    # the projection is linearised at the start: its second-order error over 2.8 cm at 3 m is
    # about 0.1 px (0.5 mm at the surface); 2 mm is that plus the points' 1 mm noise
    assert err_anc < 0.002


def test_huber_keeps_gross_flow_errors_from_dragging_the_mesh(sphere):
    v, f = sphere
    spun = _spun(v)
    pts, nrm = sample_points(spun, f, 2000, noise=0.001, seed=1)
    normals = trimesh.Trimesh(v, f, process=False).vertex_normals
    good = flow_anchors(_ring(), v, spun, normals)
    rng = np.random.default_rng(4)
    bad = rng.random(len(good)) < 0.2  # 20% of the rows 15 px off, all the same way (as a
    target = good.target.copy()        # background texture moving under the limb would be)
    target[bad] += [15.0, 0.0]
    anchors = dataclasses.replace(good, target=target)
    res = Tracker(Reference(v, f), TrackConfig(appearance_weight=WEIGHT)).track_frame(
        pts, nrm, anchors=anchors)
    # 20% gross outliers at 15 px (7.5 cm at 3 m): a least-squares term is dragged by about
    # 0.2 * 15 = 3 px (1.5 cm; measured 1.5 cm with HUBER_PX = 1e6); the Huber term keeps the
    # error within 4 mm
    assert np.linalg.norm(res.vertices - spun, axis=1).mean() < 0.004


def test_zero_weight_is_the_geometry_only_tracker(sphere):
    v, f = sphere
    pts, nrm = sample_points(v + [0.01, 0, 0], f, 5000, noise=0.001, seed=2)
    normals = trimesh.Trimesh(v, f, process=False).vertex_normals
    anchors = flow_anchors(_ring(), v, v + [0.05, 0, 0], normals)
    a = Tracker(Reference(v, f), TrackConfig()).track_frame(pts, nrm)
    b = Tracker(Reference(v, f), TrackConfig()).track_frame(pts, nrm, anchors=anchors)
    assert np.array_equal(a.vertices, b.vertices)


def test_gradient_matches_finite_differences(sphere):
    """grad is half the derivative of the energy in the step's unknowns (the M-step's
    convention: blocks delta = -grad), in the quadratic (inlier) range of the Huber cost."""
    v, f = sphere
    tracker = Tracker(Reference(v, f), TrackConfig())
    normals = trimesh.Trimesh(v, f, process=False).vertex_normals
    spun = _spun(v, 0.2)
    anchors = flow_anchors(_ring(), v, spun, normals)
    rng = np.random.default_rng(0)
    motions = Motions(rotations_from_axis_angle(rng.normal(0, 1e-3, (tracker.n_patches, 3))),
                      tracker.patches.centres + rng.normal(0, 1e-3, (tracker.n_patches, 3)))
    labels = tracker.patches.labels.astype(np.int64)

    def term(m):
        pos = tracker.own_predictions(m)
        q = pos - m.centres[labels]
        return anchor_term(anchors, pos, q, labels, tracker.n_patches, weight=2.0)

    t0 = term(motions)
    assert t0.inlier_fraction == 1.0  # every residual below HUBER_PX: quadratic range
    assert np.max(np.linalg.norm(anchors.residuals(tracker.own_predictions(motions)), axis=1)) < HUBER_PX
    k, h = 3, 1e-6
    for j in range(6):
        d = np.zeros((tracker.n_patches, 6))
        d[k, j] = h
        plus = Motions(rotations_from_axis_angle(d[:, :3]) @ motions.rotations, motions.centres + d[:, 3:])
        minus = Motions(rotations_from_axis_angle(-d[:, :3]) @ motions.rotations, motions.centres - d[:, 3:])
        num = (term(plus).energy - term(minus).energy) / (2 * h)
        assert num / 2 == pytest.approx(t0.grad[k, j], rel=1e-4, abs=1e-9)
    # the blocks are symmetric positive semi-definite
    assert np.allclose(t0.blocks, t0.blocks.transpose(0, 2, 1))
    assert np.linalg.eigvalsh(t0.blocks).min() > -1e-9


def test_bad_anchors_are_refused(sphere):
    v, f = sphere
    n = 3
    ok = dict(vertex=np.arange(n), origin=np.zeros((n, 3)), jacobian=np.ones((n, 2, 3)),
              target=np.zeros((n, 2)), weight=np.ones(n))
    with pytest.raises(ValueError, match="anchors.jacobian"):
        Anchors(**{**ok, "jacobian": np.ones((n, 3, 2))})
    with pytest.raises(ValueError, match="anchors.weight"):
        Anchors(**{**ok, "weight": -np.ones(n)})
    with pytest.raises(ValueError, match="anchors.target"):
        Anchors(**{**ok, "target": np.full((n, 2), np.nan)})
    with pytest.raises(ValueError, match="zero Jacobian"):
        Anchors(**{**ok, "jacobian": np.zeros((n, 2, 3))})
    far = Anchors(**{**ok, "vertex": np.array([0, 1, len(v)])})
    pts, nrm = sample_points(v, f, 2000, noise=0.0, seed=0)
    with pytest.raises(ValueError, match="vertex count"):
        Tracker(Reference(v, f), TrackConfig(appearance_weight=WEIGHT)).track_frame(pts, nrm, anchors=far)
    with pytest.raises(ValueError, match="appearance_weight"):
        TrackConfig(appearance_weight=-1.0)


def _spin_sequence(sphere, weight, pull, region):
    """Frame 0 the sphere, frame 1 spun by 4 degrees; a SequenceTracker past frame 0 and the
    anchors of frame 1 (origins at the tracker's state), true except on ``region``, whose
    targets say its vertices moved by ``pull`` metres (as flow that locked onto another limb)."""
    from mvtrack.track import SequenceTracker
    from mvtrack.track.detail import DetailConfig

    v, f = sphere
    spun = _spun(v)
    obs = [sample_points(v, f, 2000, noise=0.001, seed=0), sample_points(spun, f, 2000, noise=0.001, seed=1)]
    st = SequenceTracker(Reference(v, f), range(2), track=TrackConfig(appearance_weight=weight),
                         detail=DetailConfig(enabled=False))
    st.step(*obs[0], frame=0)
    origin = st.tracker.own_predictions(st.state.motions)
    moved = spun.copy()
    moved[region] = origin[region] + pull
    anchors = flow_anchors(_ring(), origin, moved, trimesh.Trimesh(v, f, process=False).vertex_normals)
    return st, obs[1], anchors, spun


def test_the_sequence_drops_anchors_that_contradict_the_hulls(sphere):
    """Flow that locked onto the wrong surface (the cap's rows say it moved 20 cm, 3.3 mean
    edges; the hulls say it spun in place) is dropped by the leash (rows more than 2 mean edges
    from the geometry-only pose); the true rows still bring the spin the geometry cannot see."""
    v, _ = sphere
    cap = (v - v.mean(axis=0))[:, 2] > 0.25
    st, (pts, nrm), anchors, spun = _spin_sequence(sphere, WEIGHT, [0.2, 0.0, 0.0], cap)
    start = st.state.motions
    unleashed = st.tracker.track_frame(pts, nrm, start, anchors=anchors)
    geometry = st.tracker.track_frame(pts, nrm, start)
    out = st.step(pts, nrm, frame=1, anchors=anchors)

    def err(x, where=slice(None)):
        return np.linalg.norm(x[where] - spun[where], axis=1).mean()

    # only cap rows go, and not all of them: the leash is measured in the image plane, where a
    # camera looking along the pull sees little of it (216 of the cap's 325 rows, measured)
    cap_rows = np.isin(anchors.vertex, np.flatnonzero(cap)).sum()
    dropped = out.record["anchors"]["dropped"]
    assert 0.5 * cap_rows < dropped <= cap_rows and "rejected" not in out.record["anchors"]
    # controls: without anchors the spin is not followed (2.2 cm mean, 2.8 cm at the equator);
    # with every row the cap is dragged (measured 17 mm)
    assert err(geometry.vertices) > 0.015 and err(unleashed.vertices, cap) > 0.012
    # the leashed fit: the spin within 3 mm (the 2 mm of the single-frame test above, plus
    # the cap's lost rows), the cap within 8 mm
    assert err(out.vertices) < 0.003 and err(out.vertices, cap) < 0.008


def test_an_anchored_fit_that_leaves_the_data_is_rejected(sphere):
    """Every row says the sphere moved 11 cm (within the 2-mean-edge leash, 12 cm) and the
    weight is high enough to follow them: the anchored fit leaves the points (outlier share
    0.05 against 0.002), so the frame keeps the geometry-only fit."""
    v, _ = sphere
    st, (pts, nrm), anchors, spun = _spin_sequence(sphere, 1000.0, [0.11, 0.0, 0.0], np.ones(len(v), bool))
    geometry = st.tracker.track_frame(pts, nrm, st.state.motions)
    unleashed = st.tracker.track_frame(pts, nrm, st.state.motions, anchors=anchors)
    out = st.step(pts, nrm, frame=1, anchors=anchors)
    rec = out.record["anchors"]
    assert (rec["rows"], rec["dropped"], rec["rejected"]) == (len(anchors), 0, True)
    # control: the anchors alone would move it 11 cm; the frame is the geometry-only fit
    assert np.linalg.norm(unleashed.vertices - spun, axis=1).mean() > 0.08
    assert np.array_equal(out.vertices, geometry.vertices)
