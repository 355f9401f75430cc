import numpy as np
import pytest
from mvtrack.checks import InputError, config_from_dict, config_to_dict
from mvtrack.eval.config import EvalConfig
from mvtrack.eval.io import mesh_frames, read_silhouette_csv, resolve_scene, write_silhouette_csv
from mvtrack.eval.silhouette import MaskScore, SilhouetteTable
from mvtrack.eval.stats import summary
from mvtrack.recon.fileio import write_json


def test_config_round_trips_and_names_bad_parameters():
    cfg = EvalConfig(correspondence="nearest", video_formats=("webm",), fps=12.5)
    assert config_from_dict(EvalConfig, config_to_dict(cfg)) == cfg
    for kwargs, name in [
        ({"correspondence": "closest"}, "correspondence"),
        ({"surface_samples": 0}, "surface_samples"),
        ({"percentile": 100.0}, "percentile"),
        ({"video_formats": ("avi",)}, "video_formats"),
        ({"fps": -1.0}, "fps"),
        ({"overlay_videos": "yes"}, "overlay_videos"),
    ]:
        with pytest.raises(ValueError, match=name):
            EvalConfig(**kwargs)


def test_summary_statistics_leave_out_undefined_values():
    s = summary(np.array([1.0, 2.0, 3.0, 4.0, np.nan]), percentile=50.0)
    assert s == {"n": 4, "n_undefined": 1, "mean": 2.5, "median": 2.5, "max": 4.0, "p50": 2.5}
    empty = summary(np.array([np.nan]))
    assert empty["mean"] is None and empty["p95"] is None and empty["n_undefined"] == 1


def test_mesh_frames_ignore_point_clouds_and_need_meshes(tmp_path):
    for name in ("000000.ply", "000000.points.ply", "000002.ply", "notes.txt"):
        (tmp_path / name).write_text("x")
    assert mesh_frames(tmp_path) == [0, 2]
    with pytest.raises(InputError, match="no such directory"):
        mesh_frames(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no NNNNNN.ply"):
        mesh_frames(tmp_path / "empty")


def test_scene_path_relative_to_the_run_directory(tmp_path):
    run = tmp_path / "runs" / "a"
    scene = tmp_path / "runs" / "scene"
    scene.mkdir(parents=True)
    run.mkdir()
    (scene / "calibration.json").write_text("{}")
    write_json(run / "run.json", {"scene": "../scene"})
    assert resolve_scene(run, None).resolve() == scene.resolve()
    with pytest.raises(InputError, match="not a scene directory"):
        resolve_scene(run, tmp_path)


def test_csv_round_trip_keeps_undefined_errors(tmp_path):
    table = SilhouetteTable.from_scores(
        [0, 1], ["a"], [[MaskScore(0.125, 3, 2, 0.9, 40, 41)], [MaskScore(float("nan"), 5, 0, 0.0, 0, 5)]]
    )
    write_silhouette_csv(tmp_path / "s.csv", table)
    rows = read_silhouette_csv(tmp_path / "s.csv")
    assert rows[0] == {"frame": 0, "camera": "a", "error": 0.125, "fp_px": 3, "fn_px": 2, "iou": 0.9}
    assert np.isnan(rows[1]["error"]) and rows[1]["fp_px"] == 5
