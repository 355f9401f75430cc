"""RunLayout knows every path of docs/formats.md's run tree; RunRecord reads run.json's
statuses so no other module parses them."""

import numpy as np
import pytest
from mvtrack.eval.io import flagged_frames
from mvtrack.recon.fileio import write_json
from mvtrack.recon.layout import FrameStatus, RunLayout, RunRecord


def test_every_run_path_of_the_formats_doc(tmp_path):
    lay = RunLayout(tmp_path)
    rel = lambda p: p.relative_to(tmp_path).as_posix()  # noqa: E731
    assert rel(lay.run_json) == "run.json"
    assert rel(lay.silhouette("cam03", 7)) == "silhouettes/cam03/000007.png"
    assert rel(lay.recon_mesh(7)) == "recon/000007.ply"
    assert rel(lay.recon_points(7)) == "recon/000007.points.ply"
    assert rel(lay.track_mesh(7)) == "track/000007.ply"
    assert rel(lay.track_state(7)) == "track/state/000007.npz"
    assert rel(lay.track_em_mesh(7)) == "track_em/000007.ply"
    assert [rel(p) for p in (lay.reference_mesh, lay.reference_obj, lay.reference_json)] == [
        "track/reference.ply", "track/reference.obj", "track/reference.json"]
    assert [rel(p) for p in (lay.sequence_npz, lay.sequence_pc2, lay.sequence_glb)] == [
        "track/sequence.npz", "track/sequence.pc2", "track/sequence.glb"]
    assert rel(lay.metrics_json()) == "eval/metrics.json"
    assert rel(lay.silhouette_csv("recon")) == "eval/recon/silhouette_error.csv"
    assert rel(lay.report("gt")) == "eval/gt/report.html"
    assert [rel(p) for p in lay.stage_dirs("track")] == ["track", "track_em"]
    assert [rel(p) for p in lay.stage_dirs("recon")] == ["silhouettes", "foreground", "recon"]
    assert rel(lay.foreground("cam03", 7)) == "foreground/cam03/000007.png"
    assert rel(lay.mesh_dir("track_em")) == "track_em"
    with pytest.raises(ValueError, match="what"):
        lay.mesh_dir("gt")  # the truth is in the scene, not the run
    with pytest.raises(ValueError, match="stage"):
        lay.stage_dirs("render")


def test_recon_frames_are_those_with_a_mesh_or_points(tmp_path):
    lay = RunLayout(tmp_path)
    lay.recon_dir.mkdir()
    for name in ("000000.ply", "000000.points.ply", "000002.points.ply", "notes.txt"):
        (lay.recon_dir / name).write_bytes(b"")
    assert lay.recon_frames() == [0, 2]


def test_run_record_reads_statuses_config_and_box(tmp_path):
    lay = RunLayout(tmp_path)
    assert lay.record().frames("track") == [] and lay.record().scene is None  # no run.json yet
    write_json(lay.run_json, {
        "scene": "/data/scene",
        "recon": {"config": {"carving": {"resolution": 64}},
                  "grid": {"origin": [0.0, 0.0, 0.0], "spacing": 0.5, "shape": [2, 4, 6]},
                  "frames": {"000001": {"status": "done", "empty_silhouettes": ["cam02"]},
                             "000000": {"status": "empty", "message": "no voxel"}}},
        "track": {"frames": {"000003": {"status": "skipped", "was": "diverged"},
                             "000004": {"status": "skipped"}}}})
    rec = RunRecord.read(lay.run_json)
    assert rec.scene == "/data/scene"
    assert rec.stage_config("recon") == {"carving": {"resolution": 64}} and rec.stage_config("track") is None
    lo, hi = rec.recon_box()
    assert np.allclose(lo, -0.25) and np.allclose(hi, [0.75, 1.75, 2.75])  # voxel centres +- half a voxel
    assert rec.frames("recon") == [FrameStatus(0, "recon", "empty", "no voxel"),
                                   FrameStatus(1, "recon", "done", "", ("cam02",))]
    # a resumed run keeps the status of the run that made the frame
    assert [f.status for f in rec.frames("track")] == ["diverged", "skipped"]


def test_a_resumed_diverged_frame_stays_flagged(tmp_path):
    """Before RunRecord, eval read only ``status``: a diverged frame skipped by a resumed run
    (``{"status": "skipped", "was": "diverged"}``) vanished from the report's flagged frames."""
    write_json(tmp_path / "run.json", {"track": {"frames": {"000005": {"status": "skipped", "was": "diverged"},
                                                            "000006": {"status": "skipped", "was": "ok"}}}})
    assert [(r["frame"], r["status"]) for r in flagged_frames(tmp_path)] == [(5, "diverged")]
