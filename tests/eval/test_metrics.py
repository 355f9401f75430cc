"""The metric records write docs/formats.md's metrics.json keys, derived from their fields: a
new per-frame measure is one more FrameSeries (its computation) and nothing else."""

import numpy as np
import pytest
from mvtrack.eval.geometry import Jitter
from mvtrack.eval.metrics import FrameSeries, GroundTruthMetrics, SequenceMetrics
from mvtrack.eval.silhouette import MaskScore, SilhouetteTable

FRAMES = [3, 4, 5]


def gt(with_vertices=True, jitter=True):
    series = []
    if with_vertices:  # (T, V): 3 frames of 2 vertices, metres
        series.append(FrameSeries("vertex_error", np.array([[0.01, 0.03], [0.02, 0.02], [0.0, 0.1]]), worst="vertex"))
    series += [FrameSeries("surface_distance", np.array([0.004, 0.005, 0.006])),
               FrameSeries("hausdorff", np.array([0.01, 0.02, 0.03]), relative=False, per_frame=False)]
    j = Jitter(np.array([0.002]), np.array([0.001]), np.array([0.0015])) if jitter else None
    return GroundTruthMetrics(2.0, "identity", tuple(series), j)


def test_ground_truth_json_keys_and_values():
    out = gt().to_json(FRAMES, 95.0)
    assert list(out) == ["subject_height_m", "correspondence", "vertex_error_m", "vertex_error_frac_height",
                         "per_frame_mean_vertex_error_m", "worst_vertex_frame", "surface_distance_m",
                         "surface_distance_frac_height", "per_frame_surface_distance_m", "hausdorff_m", "jitter"]
    assert out["vertex_error_m"]["mean"] == pytest.approx(0.03)  # over all 6 values
    assert out["vertex_error_frac_height"]["max"] == pytest.approx(0.05)  # 0.1 m of a 2 m subject
    assert out["per_frame_mean_vertex_error_m"] == pytest.approx([0.02, 0.02, 0.05])
    assert out["worst_vertex_frame"] == {"frame": 5, "mean_m": pytest.approx(0.05)}
    assert out["per_frame_surface_distance_m"] == pytest.approx([0.004, 0.005, 0.006])
    assert out["jitter"]["excess_mean"] == pytest.approx(0.0015) and out["jitter"]["unit"] == "m per frame^2"


def test_jitter_is_null_without_consecutive_frames_and_absent_without_correspondence():
    assert gt(jitter=False).to_json(FRAMES, 95.0)["jitter"] is None
    out = gt(with_vertices=False).to_json(FRAMES, 95.0)
    assert "jitter" not in out and "vertex_error_m" not in out


def test_a_new_series_needs_no_other_change():
    g = gt()
    extra = GroundTruthMetrics(g.subject_height_m, g.correspondence,
                               g.series + (FrameSeries("normal_error", np.array([0.1, 0.2, 0.3])),), g.jitter)
    out = extra.to_json(FRAMES, 95.0)
    assert out["normal_error_m"]["median"] == pytest.approx(0.2)
    assert out["per_frame_normal_error_m"] == pytest.approx([0.1, 0.2, 0.3])


def test_sequence_json_has_the_documented_top_level_keys():
    score = MaskScore(error=0.1, fp_px=5, fn_px=5, iou=0.9, input_px=100, rendered_px=100)
    table = SilhouetteTable.from_scores(FRAMES, ["cam00"], [[score]] * 3)
    m = SequenceMetrics(what="track", run="r", scene="s", mesh_dir="r/track", mask_source="scene masks (x)",
                        frames=FRAMES, config={"percentile": 95.0}, silhouette=table, ground_truth=gt())
    out = m.to_json()
    assert list(out) == ["what", "run", "scene", "mesh_dir", "mask_source", "n_frames", "frames", "cameras",
                         "config", "silhouette", "ground_truth", "flagged_frames", "outputs"]
    assert out["n_frames"] == 3 and out["frames"] == [3, 5] and out["cameras"] == ["cam00"]
    assert out["silhouette"]["error"]["mean"] == pytest.approx(0.1) and out["silhouette"]["fp_px"]["max"] == 5
    m.seconds = 1.5
    assert m.to_json()["seconds"] == 1.5
