"""End-to-end smoke test: the whole pipeline on a tiny synthetic scene (4 cameras, 160x120,
12 frames, coarse grid), asserting real properties of what it writes.

The scene moves for real: the dancer at half its frame rate (12.5 fps, 0.88 s) swings both arms
from the side to crossed in front of the chest; the hands travel ~1 m, the 90th percentile of the
vertices 0.43 m (about ten 4.5 cm voxels) by the last frame. The accuracy test compares the
tracked result with the reference mesh left unmoved (``tests/mvtrack/controls.py``), so a
tracker that returns the rest pose fails it.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.fileio import load_npz
from mvtrack.recon.meshio import read_mesh
from mvtrack.recon.sequenceio import read_glb_frames, read_pc2

from mvtrack.config import load_config
from mvtrack.pipeline import run_pipeline
from tests.mvtrack.controls import control_metrics, run_metrics

N_FRAMES = 12
MOTION_FPS = 12.5  # every other frame of the 25 fps dance: real motion in a few frames


def tiny_config():
    cfg = load_config(preset="fast")
    return dataclasses.replace(
        cfg,
        carving=dataclasses.replace(cfg.carving, resolution=48),
        meshing=dataclasses.replace(cfg.meshing, n_points=3000),
        sequence=dataclasses.replace(cfg.sequence, reference_vertices=1500),
        eval=dataclasses.replace(cfg.eval, overlay_videos=False, surface_samples=3000),
    )


def write_tiny_scene(path, *, n_frames=N_FRAMES, degrade=None, fps=MOTION_FPS):
    from mvtrack.data_synth.rigs import ring_rig
    from mvtrack.data_synth.scenes import make_scene
    from mvtrack.data_synth.writer import write_scene

    truth = make_scene("dancer", n_frames=n_frames, seed=0, fps=fps)
    rig = ring_rig(4, width=160, height=120, volume=truth.volume)
    write_scene(path, truth, rig, degrade=degrade, formats=("png",), seed=0, workers=1)
    return truth


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("smoke")
    truth = write_tiny_scene(root / "scene")
    out = run_pipeline(root / "scene", root / "run", tiny_config(), workers=1)
    return root, truth, out


def test_every_frame_has_the_reference_faces(tiny_run):
    root, _, _ = tiny_run
    ref_v, ref_f = read_mesh(root / "run" / "track" / "reference.ply")
    for t in range(N_FRAMES):
        v, f = read_mesh(root / "run" / "track" / f"{t:06d}.ply")
        assert np.array_equal(f, ref_f) and v.shape == ref_v.shape


def test_sequence_exports_agree(tiny_run):
    root, _, _ = tiny_run
    d = root / "run" / "track"
    seq = load_npz(d / "sequence.npz")
    V = seq["vertices"]
    assert V.shape[0] == N_FRAMES and V.dtype == np.float32
    # float32 storage everywhere: 1e-5 m agreement between the three exports
    assert np.abs(read_pc2(d / "sequence.pc2") - V).max() < 1e-5
    frames, faces = read_glb_frames(d / "sequence.glb")
    assert np.abs(frames - V).max() < 1e-5 and np.array_equal(faces, seq["faces"])
    ply_v, _ = read_mesh(d / f"{N_FRAMES - 1:06d}.ply")
    assert np.abs(ply_v - V[-1]).max() < 1e-5


def test_recon_settings_chosen_from_the_data_are_recorded(tiny_run):
    root, _, out = tiny_run
    state = json.loads((root / "run" / "run.json").read_text())
    auto = state["auto"]
    # a synthetic z-up scene with its rendered masks and no lens distortion, 12 frames
    assert auto["carving.floor_z"]["value"] == 0.0 and "up" in auto["carving.floor_z"]["reason"]
    assert auto["segmentation.method"]["value"] == "given" and auto["carving.tolerance_px"]["value"] == 0.0
    assert state["config"]["carving"]["floor_z"] == 0.0 and state["config"]["segmentation"]["method"] == "given"


def test_scene_moves_several_voxels(tiny_run):
    _, truth, out = tiny_run
    voxel = max(out["recon"]["grid"]["spacing"], 1e-9)
    moved = np.linalg.norm(truth.vertices[-1] - truth.vertices[0], axis=1)
    # what makes the control below meaningful: limbs move many voxels, not a fraction of one
    assert np.percentile(moved, 90) > 5 * voxel, (np.percentile(moved, 90), voxel)


def test_tracking_beats_the_unmoved_reference(tiny_run):
    """Tracked vs the reference left unmoved, and vs that reference with the per-frame surface
    detail onto each hull (measured: vertex error 3.3 vs 11.4 cm; median silhouette error 3.6%
    vs 36% unmoved and 10.2% when the EM returns the rest pose and only the detail snaps it
    towards the hulls: the snap alone earns most of a silhouette score, never a vertex score).

    Margins: the tracked vertex error at most half the unmoved reference's, and 3 cm (two thirds
    of a voxel) below it; the median silhouette error at most half of either control's. A
    tracker that follows the arms only part of the way fails them; one that follows them passes
    with room to spare.
    """
    root, truth, _ = tiny_run
    m = run_metrics(root / "run")
    controls = control_metrics(root / "run", root / "controls")
    ctl = controls["unmoved"]
    err, ctl_err = m["ground_truth"]["vertex_error_m"]["mean"], ctl["ground_truth"]["vertex_error_m"]["mean"]
    assert err <= 0.5 * ctl_err and err <= ctl_err - 0.03, (err, ctl_err)
    # the frames where the arms are far from the rest pose (the control's worst frame) too
    worst = int(np.argmax(ctl["ground_truth"]["per_frame_mean_vertex_error_m"]))
    assert m["ground_truth"]["per_frame_mean_vertex_error_m"][worst] <= \
        0.5 * ctl["ground_truth"]["per_frame_mean_vertex_error_m"][worst]
    sil, ctl_sil = m["silhouette"]["error"]["median"], ctl["silhouette"]["error"]["median"]
    assert sil <= 0.5 * ctl_sil, (sil, ctl_sil)
    detail_only = controls["unmoved_detail"]["silhouette"]["error"]["median"]
    assert sil <= 0.5 * detail_only, (sil, detail_only)
    # absolute bounds, independent of the control: at 160x120 one pixel is ~1.5 cm on the subject
    # and the 48^3 grid has 4.5 cm voxels; the tracked mesh overlaps the silhouettes to 10% (a
    # pixel of outline error is ~5%) and its vertices are within 5% of the subject's height of
    # the truth (9 cm, two voxels): a lost limb or a flipped frame exceeds either
    assert sil < 0.10
    assert err < 0.05 * truth.height


def test_rerun_resumes_and_changes_nothing(tiny_run):
    root, _, _ = tiny_run
    before = {p: p.read_bytes() for p in (root / "run" / "track").glob("*") if p.is_file()}
    out = run_pipeline(root / "scene", root / "run", tiny_config(), workers=1)
    assert all(r["status"] == "skipped" for r in out["track"]["frames"].values())
    after = {p: p.read_bytes() for p in before}
    assert before == after


def test_different_config_is_refused_without_force(tiny_run):
    root, _, _ = tiny_run
    cfg = tiny_config()
    other = dataclasses.replace(cfg, track=dataclasses.replace(cfg.track, max_iters=cfg.track.max_iters + 1))
    with pytest.raises(InputError, match="different config.*track.*--force"):
        run_pipeline(root / "scene", root / "run", other, workers=1, stages=("track",))
