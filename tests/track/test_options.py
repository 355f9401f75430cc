"""Every option of the tracking configs changes the output (issue 14: no option that does not).

Each test runs the default and one changed value on the same small problem and asserts the
outputs differ by more than a micrometre (far above float round-off, far below any effect the
option is for): an option whose change leaves the output untouched would fail here.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from mvtrack.data_synth.rigs import ring_rig
from mvtrack.recon.raster import rasterize, silhouette
from mvtrack.track import Reference, SequenceConfig, SequenceTracker, TrackConfig, Tracker
from mvtrack.track.detail import DetailConfig, surface_detail
from mvtrack.track.mesh import vertex_normals
from mvtrack.track.refine import RefineConfig, refine_silhouettes

from tests.track.synth import add_outliers, sample_points

CHANGED = 1e-6  # metres

CENTRE = np.array([0.0, 0.0, 1.0])


def _sphere(radius=0.3, subdivisions=3):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(s.vertices) + CENTRE, np.asarray(s.faces, dtype=np.int64)


def _all_fields(cls):
    return [f.name for f in dataclasses.fields(cls)]


# one changed value per option (the default's neighbourhood, where a user would tune)
TRACK_CHANGES = {
    "patch_size": 3, "blend_width": 0.6, "normal_threshold": 0.9, "sigma0": 2.5, "sigma_min": 0.5,
    "max_iters": 2, "convergence": 0.5, "search_sigmas": 1.5, "max_candidates": 4, "requery": 0.05,
    "outlier_proportion": 0.8, "bbox_margin": 40.0, "data_weight": 0.5, "rigidity_weight": 20.0,
    "damping": 5.0, "appearance_weight": 1.0,
}


def test_every_track_option_is_listed():
    assert sorted(TRACK_CHANGES) == sorted(_all_fields(TrackConfig))


@pytest.fixture(scope="module")
def track_problem():
    v, f = _sphere()
    moved = (v - CENTRE) * [1.08, 1.0, 0.95] + CENTRE + [0.03, -0.01, 0.0]  # 3 cm and squashed
    pts, nrm = sample_points(moved, f, 3000, noise=0.002, seed=1)
    pts, nrm = add_outliers(pts, nrm, 0.2, seed=2, floor_z=0.6)
    return Reference(v, f), pts, nrm


def _anchors(ref):
    """Anchor rows asking every vertex's projection (a camera 3 m away along -y, f = 600 px) to
    move 1 px sideways: what appearance_weight weighs (0, the default, ignores them)."""
    from mvtrack.track.anchors import Anchors

    n = len(ref.vertices)
    jac = np.zeros((n, 2, 3))
    jac[:, 0, 0] = jac[:, 1, 2] = 200.0  # px per metre
    return Anchors(vertex=np.arange(n), origin=ref.vertices, jacobian=jac,
                   target=np.tile([1.0, 0.0], (n, 1)), weight=np.ones(n))


@pytest.mark.parametrize("name", sorted(TRACK_CHANGES))
def test_track_option_changes_the_output(track_problem, name):
    ref, pts, nrm = track_problem
    kw = {"anchors": _anchors(ref)} if name == "appearance_weight" else {}
    base = Tracker(ref).track_frame(pts, nrm, **kw).vertices
    other = Tracker(ref, TrackConfig(**{name: TRACK_CHANGES[name]})).track_frame(pts, nrm, **kw).vertices
    assert np.abs(other - base).max() > CHANGED


DETAIL_CHANGES = {"enabled": False, "iterations": 1, "smoothness": 3.0, "max_distance": 0.5,
                  "normal_threshold": 0.9995}


def test_every_detail_option_is_listed():
    assert sorted(DETAIL_CHANGES) == sorted(_all_fields(DetailConfig))


@pytest.mark.parametrize("name", sorted(DETAIL_CHANGES))
def test_detail_option_changes_the_output(name):
    v, f = _sphere()
    tv, tf = _sphere(0.315, 5)
    tv = (tv - CENTRE) * [1.0, 1.0, 1.06] + CENTRE  # 1.5-3 cm off, normals tilted at the poles
    tn = vertex_normals(tv, tf)

    def run(cfg):
        return v.copy() if not cfg.enabled else surface_detail(v, f, tv, tn, config=cfg)

    base = run(DetailConfig())
    assert np.abs(run(DetailConfig(**{name: DETAIL_CHANGES[name]})) - base).max() > CHANGED


REFINE_CHANGES = {
    "enabled": False, "iterations": 1, "search_range": 3.0, "search_step": 2.0, "rim_cosine": 0.1,
    "rim_band": 0.5, "edge_agreement": 0.9, "outside_margin": 4.0, "mask_smoothing": 0.0,
    "noise_scale": 0.0, "robust": "tukey", "robust_scale": 0.3, "camera_outlier_ratio": 1.0,
    "silhouette_weight": 5.0, "rigidity_weight": 20.0, "anchor_weight": 20.0, "damping": 30.0,
    "convergence": 0.5, "seed_next_frame": False,
}


def test_every_refine_option_is_listed():
    assert sorted(REFINE_CHANGES) == sorted(_all_fields(RefineConfig))


@pytest.fixture(scope="module")
def refine_problem():
    """A sphere tracked onto a stretched sphere seen by 4 cameras at 160x120; one camera's mask
    has a bite taken out (so the per-camera weights matter) and a noisy boundary."""
    v, f = _sphere()
    truth = (v - CENTRE) * [1.1, 0.95, 1.05] + CENTRE
    volume = (CENTRE - 0.6, CENTRE + 0.6)
    cams = ring_rig(4, width=160, height=120, volume=volume)
    masks = [silhouette(c, truth, f) for c in cams]
    masks[0] = masks[0].copy()
    rows, cols = np.nonzero(masks[0])
    masks[0][rows.min():rows.min() + (rows.max() - rows.min()) // 3, :] = False
    rng = np.random.default_rng(0)
    edge = masks[1] ^ np.roll(masks[1], 1, axis=0)
    masks[1] = masks[1] ^ (edge & (rng.random(edge.shape) < 0.3))
    return Tracker(Reference(v, f)), cams, masks


def _refine_vertices(problem, cfg, seq_frames=2):
    """Refined vertices of the second frame of a two-frame sequence (so ``seed_next_frame``
    shows: frame 2 starts from frame 1's refined or EM motions)."""
    tracker, cams, masks = problem
    if not cfg.enabled:
        return tracker.vertices_of(tracker.rest_motions())
    motions = tracker.rest_motions()
    for _ in range(seq_frames):
        res = refine_silhouettes(tracker, motions, cams, masks,
                                 rasterize=lambda c, x, ff: rasterize(c, x, ff).face, config=cfg)
        motions = res.motions if cfg.seed_next_frame else motions
    return res.vertices


@pytest.mark.parametrize("name", sorted(REFINE_CHANGES))
def test_refine_option_changes_the_output(refine_problem, name):
    base = _refine_vertices(refine_problem, RefineConfig(enabled=True, iterations=4))
    kw = {"enabled": True, "iterations": 4, name: REFINE_CHANGES[name]}
    other = _refine_vertices(refine_problem, RefineConfig(**kw))
    assert np.abs(other - base).max() > CHANGED


def test_every_sequence_option_is_listed():
    assert sorted(SEQUENCE_CHANGES) == sorted(_all_fields(SequenceConfig))


SEQUENCE_CHANGES = {"reference": "auto", "reference_vertices": 300, "reference_carving": False,
                    "max_outlier_fraction": 1e-4, "temporal_smoothing": 0.0}


def _hull_sequence(n=5):
    v, f = _sphere(0.3, 3)
    frames = []
    for t in range(n):  # grows then wobbles: frame sizes differ, so "auto" picks another frame
        s = 1.0 + 0.02 * np.sin(1.3 * t) + (0.1 if t == 3 else 0.0)
        frames.append(((v - CENTRE) * [s, 1.0, 1.0 / s] + CENTRE + [0.02 * t, 0.0, 0.0], f))
    return frames


@pytest.mark.parametrize("name", sorted(SEQUENCE_CHANGES))
def test_sequence_option_changes_the_output(name):
    from mvtrack.track import build_reference

    frames = _hull_sequence()
    obs = [sample_points(v, f, 2000, noise=0.002, seed=t) for t, (v, f) in enumerate(frames)]

    def run(cfg):
        ref, meta = build_reference(cfg, range(len(frames)), hull=lambda t: frames[t],
                                    points=lambda t: obs[t])
        st = SequenceTracker(ref, range(len(frames)), start=meta["frame"], sequence=cfg,
                             track=TrackConfig(max_iters=10), detail=DetailConfig(enabled=False))
        outs = {t: st.step(*obs[t], frame=t) for t in st.order}
        return list(st.smoothed(np.stack([outs[t].vertices for t in sorted(outs)]),
                                [outs[t].status for t in sorted(outs)], fps=25.0))

    base = run(SequenceConfig(reference_vertices=600))
    other = run(SequenceConfig(**{"reference_vertices": 600, name: SEQUENCE_CHANGES[name]}))
    diffs = [np.inf if a.shape != b.shape else np.abs(a - b).max() for a, b in zip(base, other)]
    assert max(diffs) > CHANGED
