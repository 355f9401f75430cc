"""Hard frames through the whole pipeline: an empty silhouette in one camera, and a frame where
the subject is gone from every camera. Both are flagged, neither is fatal."""

import numpy as np
from mvtrack.eval.io import flagged_frames
from mvtrack.recon.fileio import write_png
from mvtrack.recon.layout import SceneLayout
from mvtrack.recon.meshio import read_mesh

from mvtrack.pipeline import run_pipeline
from tests.mvtrack.test_pipeline_smoke import tiny_config, write_tiny_scene


def test_empty_silhouettes_are_flagged_not_fatal(tmp_path):
    write_tiny_scene(tmp_path / "scene", n_frames=5)
    lay = SceneLayout(tmp_path / "scene")
    empty = np.zeros((120, 160), bool)
    for cam in ("cam00", "cam01", "cam02", "cam03"):  # frame 2: the subject left every view
        write_png(lay.mask(cam, 2), empty)
    write_png(lay.mask("cam01", 3), empty)  # frame 3: one camera lost the subject
    out = run_pipeline(tmp_path / "scene", tmp_path / "run", tiny_config(), workers=1)
    rec, trk = out["recon"]["frames"], out["track"]["frames"]
    assert rec["000002"]["status"] == "empty" and trk["000002"]["status"] == "no_data"
    assert rec["000003"]["status"] == "done" and rec["000003"]["empty_silhouettes"] == ["cam01"]
    assert trk["000003"]["status"] == "ok" and trk["000004"]["status"] == "ok"
    # the last good pose is held through the empty frame: that of the frame tracked just before
    # it (tracking runs forward from the reference frame, then backward)
    start = out["track"]["reference"]["frame"]
    before = 1 if start < 2 else 3
    v_before, _ = read_mesh(tmp_path / "run" / "track" / f"{before:06d}.ply")
    v2, _ = read_mesh(tmp_path / "run" / "track" / "000002.ply")
    assert np.abs(v2 - v_before).max() < 1e-6
    flags = {(r["frame"], r["status"]) for r in flagged_frames(tmp_path / "run")}
    assert flags == {(2, "empty"), (2, "no_data"), (3, "empty_silhouette")}
    assert "Flagged frames" in (tmp_path / "run" / "eval" / "report.html").read_text()
    # ignoring the camera keeps the frame-3 hull: the error there stays within the smoke bound
    assert out["eval"]["silhouette"]["error"]["median"] < 0.25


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
