from mvtrack.eval.io import flagged_frames
from mvtrack.recon.fileio import write_json


def test_flagged_frames_come_from_run_json(tmp_path):
    write_json(tmp_path / "run.json", {
        "recon": {"frames": {"000004": {"status": "empty", "message": "no voxel survives"},
                             "000001": {"status": "done"}}},
        "track": {"frames": {"000004": {"status": "no_data"}, "000002": {"status": "diverged", "reason": "outliers"},
                             "000003": {"status": "ok"}}}})
    got = flagged_frames(tmp_path)
    assert [(r["frame"], r["stage"], r["status"]) for r in got] == [
        (2, "track", "diverged"), (4, "recon", "empty"), (4, "track", "no_data")]
    assert got[0]["reason"] == "outliers" and got[1]["reason"] == "no voxel survives"
    assert flagged_frames(tmp_path / "nowhere") == []
