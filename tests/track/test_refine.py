"""Silhouette refinement on the synthetic dancer: tracked (EM) frames pulled onto the
silhouettes of 8 cameras, without and with bad masks (boundary noise everywhere, an occluder
hiding a shoulder in one camera).

Size: 8 ring cameras at 320x240 framing the scene volume, so the dancer is ~135 px tall (one
reference edge ~1.5 px, 1 px ~ 1.3 cm at the subject). That is the smallest image where the
forearm is several pixels wide; the silhouette error of a given metric error halves at 640x480,
so 320x240 is the harder case for the 1.5% target.
"""

from __future__ import annotations

import numpy as np
import pytest
from mvtrack.checks import EmptyResultError, config_from_dict, config_to_dict
from mvtrack.data_synth.degrade import apply_occluder_mask, make_occluder, mask_noise
from mvtrack.data_synth.rigs import ring_rig
from mvtrack.data_synth.scenes import make_scene
from mvtrack.recon.camera import Camera
from mvtrack.recon.raster import rasterize, silhouette
from mvtrack.track import Motions, Reference, Tracker
from mvtrack.track.refine import RefineConfig, SilhouetteCamera, refine_silhouettes

from tests.track.synth import sample_points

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


def face_ids(camera, vertices, faces):
    """The rasteriser refinement is given: the exact z-buffer's per-pixel face index."""
    return rasterize(camera, vertices, faces).face


def em_start(tracker: Tracker, scene, t: int) -> Motions:
    """A tracked result: one EM frame on 10k noisy truth samples, started from frame t-4."""
    pts, nrm = sample_points(scene.vertices[t], scene.faces, 10000, noise=0.002, seed=t)
    return tracker.track_frame(pts, nrm, fit_motions(tracker, scene.vertices[t - 4])).motions


def silhouette_errors(cameras, vertices, faces, masks) -> np.ndarray:
    """(C,) |rendered XOR reference mask| / |reference mask| with the exact rasteriser."""
    return np.array([np.count_nonzero(silhouette(c, vertices, faces) ^ m) / np.count_nonzero(m)
                     for c, m in zip(cameras, masks)])


def mean_vertex_error(vertices: np.ndarray, truth: np.ndarray) -> float:
    return float(np.linalg.norm(vertices - truth, axis=1).mean())


def test_recon_camera_satisfies_the_protocol(setup):
    _, _, cameras = setup
    assert isinstance(cameras[0], Camera) and isinstance(cameras[0], SilhouetteCamera)


def test_refinement_lowers_the_silhouette_error_of_tracked_frames(setup):
    scene, tracker, cameras = setup
    cfg = RefineConfig()
    medians = []
    for t in FRAMES:
        truth = scene.vertices[t]
        masks = [silhouette(c, truth, scene.faces) for c in cameras]
        start = em_start(tracker, scene, t)
        res = refine_silhouettes(tracker, start, cameras, masks, rasterize=face_ids, config=cfg)
        before = silhouette_errors(cameras, tracker.vertices_of(start), scene.faces, masks)
        after = silhouette_errors(cameras, res.vertices, scene.faces, masks)
        # the result reports the same errors the exact rasteriser measures
        assert np.allclose(res.error_before, before) and np.allclose(res.error_after, after)
        assert np.median(after) < np.median(before) and after.sum() < before.sum()
        medians.append(np.median(after))
        # the silhouettes say nothing of depth, so the vertex error only has to not get worse
        e0 = mean_vertex_error(tracker.vertices_of(start), truth)
        e1 = mean_vertex_error(res.vertices, truth)
        assert e1 <= e0, (t, e0, e1)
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
        # boundary noise: pixels within 2 px of the contour flipped with probability 0.075
        # (about 7% silhouette error at this size)
        masks = [mask_noise(m, 0.15, rng) for m in clean]
        masks[bad] = apply_occluder_mask(masks[bad], occluder)
        start = em_start(tracker, scene, t)
        res = refine_silhouettes(tracker, start, cameras, masks, rasterize=face_ids)
        e0 = mean_vertex_error(tracker.vertices_of(start), truth)
        e1 = mean_vertex_error(res.vertices, truth)
        assert e1 <= e0, (t, e0, e1)
        # the occluded camera is recognised and (nearly) ignored
        assert res.camera_weights[bad] < 0.1 and np.all(np.delete(res.camera_weights, bad) == 1.0)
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
    res = refine_silhouettes(tracker, start, cameras, masks, rasterize=face_ids,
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
        refine_silhouettes(tracker, start, cameras, masks[:3], rasterize=face_ids)
    with pytest.raises(ValueError, match=r"masks\[0\]"):
        refine_silhouettes(tracker, start, cameras, [np.zeros((10, 10), bool)] + masks[1:],
                           rasterize=face_ids)
    with pytest.raises(EmptyResultError):
        refine_silhouettes(tracker, start, cameras, masks, rasterize=face_ids)
    with pytest.raises(ValueError, match="patches"):
        refine_silhouettes(tracker, Motions.identity(np.zeros((3, 3))), cameras,
                           [silhouette(c, scene.vertices[0], scene.faces) for c in cameras],
                           rasterize=face_ids)


def test_track_stage_refines_keeps_the_em_meshes_and_eval_reads_both(tmp_path):
    """The pipeline wiring: ``[refine] enabled`` in the track stage writes the refined meshes to
    track/, the EM meshes to track_em/, per-frame before/after statistics, and seeds the next
    frame with the refined motions (4 cameras 160x120, 3 frames: the smoke test's scene; the
    surface detail and the temporal smoothing off, so track/ holds the refinement's own result)."""
    import dataclasses

    from mvtrack.eval.io import mesh_dir, mesh_frames
    from mvtrack.eval.silhouette import compare_masks
    from mvtrack.recon.calibration import read_calibration
    from mvtrack.recon.fileio import load_npz, read_mask
    from mvtrack.recon.layout import RunLayout, SceneLayout
    from mvtrack.recon.meshio import read_mesh

    from mvtrack.pipeline import run_pipeline
    from tests.mvtrack.test_pipeline_smoke import tiny_config, write_tiny_scene

    write_tiny_scene(tmp_path / "scene", n_frames=3)
    cfg = tiny_config()
    cfg = dataclasses.replace(cfg, refine=dataclasses.replace(cfg.refine, enabled=True),
                              detail=dataclasses.replace(cfg.detail, enabled=False),
                              sequence=dataclasses.replace(cfg.sequence, temporal_smoothing=0.0))
    out = run_pipeline(tmp_path / "scene", tmp_path / "run", cfg, workers=1, stages=("recon", "track"))
    frames = out["track"]["frames"]
    lay = RunLayout(tmp_path / "run")
    cams = read_calibration(SceneLayout(tmp_path / "scene").calibration)
    assert mesh_frames(mesh_dir(lay.root, tmp_path / "scene", "track_em")) == [0, 1, 2]

    def errors(v, f, t):  # eval's measure against the run's silhouettes, not the refinement's own
        return np.array([compare_masks(silhouette(c, v, f), read_mask(lay.silhouette(c.name, t),
                                                                     shape=(c.height, c.width))).error
                         for c in cams])

    total_em = total_refined = 0.0
    for t in range(3):
        rec = frames[f"{t:06d}"]["refine"]
        assert set(rec["camera_weights"]) == {"cam00", "cam01", "cam02", "cam03"}
        v_ref, f_ref = read_mesh(lay.track_mesh(t))
        v_em, f_em = read_mesh(lay.root / "track_em" / f"{t:06d}.ply")
        assert np.array_equal(f_ref, f_em)
        e_em, e_ref = errors(v_em, f_em, t), errors(v_ref, f_ref, t)
        # the files hold what the record says (float32 PLY vs float64 in the stage: a pixel or so)
        assert np.median(e_ref) == pytest.approx(rec["silhouette_error_after"]["median"], abs=0.01)
        assert np.median(e_em) == pytest.approx(rec["silhouette_error_before"]["median"], abs=0.01)
        assert np.median(e_ref) <= np.median(e_em) + 1e-9
        total_em, total_refined = total_em + e_em.sum(), total_refined + e_ref.sum()
        st = load_npz(lay.track_dir / "state" / f"{t:06d}.npz")
        assert np.allclose(st["vertices"], v_ref, atol=1e-5) and "em_rotations" in st
    # the refinement did something: the refined meshes fit the silhouettes better overall
    assert total_refined < total_em, (total_refined, total_em)
    assert out["track"]["config"]["refine"]["enabled"] is True
