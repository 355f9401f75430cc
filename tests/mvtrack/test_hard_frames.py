"""Hard frames through the whole pipeline: an empty silhouette in one camera, and a frame where
the subject is gone from every camera, in the middle of the smoke scene's arm swing. Both are
flagged, neither is fatal, and tracking recovers after them: the sequence still beats the
reference left unmoved (``tests/mvtrack/controls.py``)."""

import numpy as np
from mvtrack.eval.io import flagged_frames
from mvtrack.recon.fileio import load_npz, write_png
from mvtrack.recon.layout import SceneLayout
from mvtrack.recon.meshio import read_mesh

from mvtrack.pipeline import run_pipeline
from tests.mvtrack.controls import run_metrics, unmoved_reference_metrics
from tests.mvtrack.test_pipeline_smoke import N_FRAMES, tiny_config, write_tiny_scene

GONE, ONE_LOST = 4, 5  # mid-swing: the hands move ~15 cm per frame here


def test_empty_silhouettes_are_flagged_not_fatal(tmp_path):
    write_tiny_scene(tmp_path / "scene", n_frames=N_FRAMES)
    lay = SceneLayout(tmp_path / "scene")
    empty = np.zeros((120, 160), bool)
    for cam in ("cam00", "cam01", "cam02", "cam03"):  # the subject left every view
        write_png(lay.mask(cam, GONE), empty)
    write_png(lay.mask("cam01", ONE_LOST), empty)  # one camera lost the subject
    out = run_pipeline(tmp_path / "scene", tmp_path / "run", tiny_config(), workers=1)
    rec, trk = out["recon"]["frames"], out["track"]["frames"]
    g, o = f"{GONE:06d}", f"{ONE_LOST:06d}"
    assert rec[g]["status"] == "empty" and trk[g]["status"] == "no_data"
    assert rec[o]["status"] == "done" and rec[o]["empty_silhouettes"] == ["cam01"]
    assert all(trk[f"{t:06d}"]["status"] == "ok" for t in range(ONE_LOST, N_FRAMES))
    # the last good pose is held through the empty frame: that of the frame tracked just before
    # it (tracking runs forward from the reference frame, then backward): its own result, from
    # its state (its mesh is then smoothed in time with its neighbours; the held frame is not)
    start = out["track"]["reference"]["frame"]
    before = GONE - 1 if start < GONE else GONE + 1
    v_before = load_npz(tmp_path / "run" / "track" / "state" / f"{before:06d}.npz")["vertices"]
    v_gone, _ = read_mesh(tmp_path / "run" / "track" / f"{GONE:06d}.ply")
    assert np.abs(v_gone - v_before).max() < 1e-6
    flags = {(r["frame"], r["status"]) for r in flagged_frames(tmp_path / "run")}
    assert flags == {(GONE, "empty"), (GONE, "no_data"), (ONE_LOST, "empty_silhouette")}
    assert "Flagged frames" in (tmp_path / "run" / "eval" / "report.html").read_text()

    # tracking picks the motion up again after the gap: over the frames after it, the vertex
    # error is at most half the unmoved reference's (same margin as the smoke test), and the
    # median silhouette error too (ignoring the camera keeps the hull of the one-lost frame)
    m = run_metrics(tmp_path / "run")
    ctl = unmoved_reference_metrics(tmp_path / "run", tmp_path / "control")
    after = slice(ONE_LOST, N_FRAMES)
    err = np.mean(m["ground_truth"]["per_frame_mean_vertex_error_m"][after])
    ctl_err = np.mean(ctl["ground_truth"]["per_frame_mean_vertex_error_m"][after])
    assert err <= 0.5 * ctl_err, (err, ctl_err)
    sil, ctl_sil = m["silhouette"]["error"]["median"], ctl["silhouette"]["error"]["median"]
    assert sil <= 0.5 * ctl_sil and sil < 0.10, (sil, ctl_sil)


def test_scene_reader_warnings_are_recorded_in_run_json(tmp_path):
    """A video whose header announces frames that do not decode (the studio set's AVIs) is read to
    its real length, and the run says so in ``recon.scene_warnings``."""
    from mvtrack.config import PipelineConfig
    from mvtrack.rundir import RunDir
    from mvtrack.stages import recon_stage
    from tests.recon.rigs import masks_of, ring, sphere, write_scene
    from tests.recon.test_import_helpers import lie_about_frame_count, write_video

    cams = ring(3, 64, 48)
    m = masks_of(cams, *sphere())
    root = write_scene(tmp_path / "s", cams, [m] * 3, given_masks=True, volume=([-1, -1, 0], [1, 1, 2]))
    for c in cams:
        path = root / "videos" / f"{c.name}.mp4"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_video(path.with_suffix(".avi"), 64, 48, 3).rename(path)
        lie_about_frame_count(path, 5)
    cfg = PipelineConfig.from_dict({"segmentation": {"method": "given"}, "carving": {"resolution": 24}})
    with RunDir(tmp_path / "run") as rd:
        section = recon_stage(rd, root, cfg, workers=1)
    assert len(section["frames"]) == 3  # the decodable frames, not the 5 announced
    assert len(section["scene_warnings"]) == 3 and "announces 5 frames but 3 decode" in section["scene_warnings"][0]
