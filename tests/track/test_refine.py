"""Silhouette refinement on the synthetic dancer: a displaced forearm pulled back onto the
silhouettes of 8 cameras, without and with bad masks (boundary noise everywhere, an occluder
hiding the shoulder in one camera).

Size: 8 ring cameras at 320x240 framing the scene volume, so the dancer is ~135 px tall (one
reference edge ~1.5 px, 1 px ~ 1.3 cm at the subject). That is the smallest image where the
forearm is several pixels wide; the silhouette error of a given metric error halves at 640x480,
so 320x240 is the harder case for the 1.5% target.
"""

from __future__ import annotations

import numpy as np
import pytest

from checks import EmptyResultError, config_from_dict, config_to_dict
from data_synth.body import body_mesh
from data_synth.degrade import apply_occluder_mask, make_occluder, mask_noise
from data_synth.rigs import ring_rig
from data_synth.scenes import make_scene
from data_synth.skeleton import JOINT_INDEX
from recon.camera import Camera
from recon.raster import silhouette
from track import Motions, Reference, Tracker
from track.refine import RefineConfig, SilhouetteCamera, refine_silhouettes, signed_distance

FRAMES = (10, 25)


@pytest.fixture(scope="module")
def setup():
    scene = make_scene("dancer", n_frames=max(FRAMES) + 1, seed=0)
    tracker = Tracker(Reference(scene.vertices[0], scene.faces))
    cameras = ring_rig(8, width=320, height=240, volume=scene.volume)
    return scene, tracker, cameras


def fit_motions(tracker: Tracker, truth: np.ndarray) -> Motions:
    """Per-patch Kabsch fit of the reference patches onto the truth vertices."""
    p = tracker.patches
    rot = np.empty((p.n_patches, 3, 3))
    cen = np.empty((p.n_patches, 3))
    for k in range(p.n_patches):
        idx = p.members[p.members_ptr[k]:p.members_ptr[k + 1]]
        a = tracker.reference.vertices[idx] - p.centres[k]
        b = truth[idx] - truth[idx].mean(axis=0)
        u, _, vt = np.linalg.svd(b.T @ a)
        rot[k] = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
        cen[k] = truth[idx].mean(axis=0)
    return Motions(rot, cen)


def displaced_forearm(tracker: Tracker, truth: np.ndarray, degrees: float = 12.0) -> Motions:
    """The truth fit with the left forearm's patches turned about the elbow (hand ~7 cm off)."""
    m = fit_motions(tracker, truth)
    weights = body_mesh().weights
    part = np.argmax(weights, axis=1)
    forearm = np.isin(part, [JOINT_INDEX[j] for j in ("l_elbow", "l_wrist", "l_hand")])
    elbow_region = (weights[:, JOINT_INDEX["l_shoulder"]] > 0.3) & (weights[:, JOINT_INDEX["l_elbow"]] > 0.3)
    pivot = truth[elbow_region].mean(axis=0)
    labels = tracker.patches.labels
    share = np.bincount(labels, weights=forearm, minlength=tracker.n_patches) / tracker.patches.sizes
    moved = share > 0.5
    direction = truth[forearm].mean(axis=0) - pivot
    axis = np.cross(direction, [0.0, 0.0, 1.0])
    axis *= np.radians(degrees) / np.linalg.norm(axis)
    r = _rodrigues(axis)
    rot = m.rotations.copy()
    cen = m.centres.copy()
    rot[moved] = r @ rot[moved]
    cen[moved] = (cen[moved] - pivot) @ r.T + pivot
    return Motions(rot, cen)


def _rodrigues(w: np.ndarray) -> np.ndarray:
    t = np.linalg.norm(w)
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / t
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


def silhouette_errors(cameras, vertices, faces, masks) -> np.ndarray:
    """(C,) |rendered XOR reference mask| / |reference mask| with the exact rasteriser."""
    return np.array([np.count_nonzero(silhouette(c, vertices, faces) ^ m) / np.count_nonzero(m)
                     for c, m in zip(cameras, masks)])


def mean_vertex_error(vertices: np.ndarray, truth: np.ndarray) -> float:
    return float(np.linalg.norm(vertices - truth, axis=1).mean())


def test_recon_camera_satisfies_the_protocol(setup):
    _, _, cameras = setup
    assert isinstance(cameras[0], Camera) and isinstance(cameras[0], SilhouetteCamera)


def test_signed_distance_has_its_zero_level_on_the_boundary():
    mask = np.zeros((40, 60), bool)
    mask[10:30, 20:45] = True
    sdf = signed_distance(mask)
    # the boundary lies half a pixel beyond the outermost foreground pixel centres
    assert sdf[20, 20] == pytest.approx(-0.5) and sdf[20, 19] == pytest.approx(0.5)
    assert sdf[20, 32] == pytest.approx(-9.5, abs=1e-3)  # the bottom edge (row 29.5) is nearest
    assert sdf[20, 0] == pytest.approx(19.5, abs=1e-3)


def test_refinement_pulls_a_displaced_forearm_back(setup):
    scene, tracker, cameras = setup
    cfg = RefineConfig()
    medians = []
    for t in FRAMES:
        truth = scene.vertices[t]
        masks = [silhouette(c, truth, scene.faces) for c in cameras]
        start = displaced_forearm(tracker, truth)
        res = refine_silhouettes(tracker, start, cameras, masks, rasterize=silhouette, config=cfg)
        before = silhouette_errors(cameras, tracker.vertices_of(start), scene.faces, masks)
        after = silhouette_errors(cameras, res.vertices, scene.faces, masks)
        # the result reports the same errors the exact rasteriser measures
        assert np.allclose(res.error_before, before) and np.allclose(res.error_after, after)
        assert np.median(after) < np.median(before) and after.sum() < before.sum()
        medians.append(np.median(after))
        # the silhouettes say nothing of depth, so the vertex error only has to not get worse
        # (0.5 mm slack: a sixtieth of a pixel here, below what the masks can resolve)
        e0 = mean_vertex_error(tracker.vertices_of(start), truth)
        e1 = mean_vertex_error(res.vertices, truth)
        assert e1 <= e0 + 5e-4, (t, e0, e1)
        rot = res.motions.rotations
        assert np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-9)
    # the target: median over frames and cameras at most 1.5% of the silhouette area
    assert np.median(medians) <= 0.015, medians


def test_one_bad_camera_and_noisy_masks_do_not_drag_the_mesh(setup):
    scene, tracker, cameras = setup
    rng = np.random.default_rng(5)
    bad = 2
    occluder = make_occluder(cameras[bad], silhouette(cameras[bad], scene.vertices[0], scene.faces), rng)
    for t in FRAMES:
        truth = scene.vertices[t]
        clean = [silhouette(c, truth, scene.faces) for c in cameras]
        # boundary noise: pixels within 2 px of the contour flipped with probability 0.15
        masks = [mask_noise(m, 0.3, rng) for m in clean]
        masks[bad] = apply_occluder_mask(masks[bad], occluder)
        start = displaced_forearm(tracker, truth)
        res = refine_silhouettes(tracker, start, cameras, masks, rasterize=silhouette)
        e0 = mean_vertex_error(tracker.vertices_of(start), truth)
        e1 = mean_vertex_error(res.vertices, truth)
        assert e1 <= e0, (t, e0, e1)
        # the occluded camera is recognised and (nearly) ignored
        assert res.camera_weights[bad] < 0.2 and np.all(np.delete(res.camera_weights, bad) == 1.0)
        # against the clean silhouettes the other cameras improve
        good = np.arange(len(cameras)) != bad
        before = silhouette_errors(cameras, tracker.vertices_of(start), scene.faces, clean)
        after = silhouette_errors(cameras, res.vertices, scene.faces, clean)
        assert np.median(after[good]) < np.median(before[good])


def test_an_exact_fit_stays_put(setup):
    scene, tracker, cameras = setup
    # masks rendered from the mesh itself: refinement must not move it (fixed point)
    start = fit_motions(tracker, scene.vertices[FRAMES[0]])
    x = tracker.vertices_of(start)
    masks = [silhouette(c, x, scene.faces) for c in cameras]
    res = refine_silhouettes(tracker, start, cameras, masks, rasterize=silhouette,
                             config=RefineConfig(iterations=3))
    assert np.all(res.error_after <= res.error_before)
    # 0.1 mm: far below a pixel (13 mm); it only absorbs the solver's damping of nothing
    assert np.abs(res.vertices - x).max() < 1e-4


def test_config_is_validated_and_serialisable():
    cfg = RefineConfig(iterations=5, robust="tukey", enabled=True)
    assert config_from_dict(RefineConfig, config_to_dict(cfg)) == cfg
    assert RefineConfig().enabled is False and RefineConfig().seed_next_frame is True
    for bad in ({"iterations": 0}, {"search_range": -1.0}, {"robust": "cauchy"},
                {"rim_cosine": 1.5}, {"enabled": "yes"}, {"camera_outlier_ratio": 0.5},
                {"search_step": 30.0}):
        name = next(iter(bad))
        with pytest.raises(ValueError, match=name):
            RefineConfig(**bad)


def test_bad_inputs_are_refused(setup):
    scene, tracker, cameras = setup
    start = tracker.rest_motions()
    masks = [np.zeros((240, 320), bool) for _ in cameras]
    with pytest.raises(ValueError, match="masks"):
        refine_silhouettes(tracker, start, cameras, masks[:3], rasterize=silhouette)
    with pytest.raises(ValueError, match=r"masks\[0\]"):
        refine_silhouettes(tracker, start, cameras, [np.zeros((10, 10), bool)] + masks[1:],
                           rasterize=silhouette)
    with pytest.raises(EmptyResultError):
        refine_silhouettes(tracker, start, cameras, masks, rasterize=silhouette)
    with pytest.raises(ValueError, match="patches"):
        refine_silhouettes(tracker, Motions.identity(np.zeros((3, 3))), cameras,
                           [silhouette(c, scene.vertices[0], scene.faces) for c in cameras],
                           rasterize=silhouette)
