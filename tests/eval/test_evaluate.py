import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.eval.config import EvalConfig
from mvtrack.eval.evaluate import evaluate_run
from mvtrack.eval.io import read_silhouette_csv
from mvtrack.eval.silhouette import frame_scores
from mvtrack.recon.fileio import read_png

from tests.eval.conftest import N_FRAMES, TRACK_OFFSET


@pytest.fixture(scope="module")
def track_metrics(tiny):
    scene, run, *_ = tiny
    return evaluate_run(run.root, config=EvalConfig(surface_samples=2000))


def test_csv_matches_direct_scores(tiny, track_metrics):
    scene, run, cams, truth, f = tiny
    rows = read_silhouette_csv(run.eval_dir / "silhouette_error.csv")
    assert len(rows) == N_FRAMES * len(cams)
    by_key = {(r["frame"], r["camera"]): r for r in rows}
    for t in range(N_FRAMES):
        from mvtrack.recon.raster import silhouette

        masks = [silhouette(c, truth[t], f) for c in cams]
        for c, s in zip(cams, frame_scores(cams, truth[t] + TRACK_OFFSET, f, masks), strict=True):
            r = by_key[(t, c.name)]
            assert (r["fp_px"], r["fn_px"]) == (s.fp_px, s.fn_px)
            assert r["error"] == pytest.approx(s.error, abs=1e-8)  # 8 decimals in the file
            assert r["iou"] == pytest.approx(s.iou, abs=1e-8)


def test_metrics_json_has_the_summaries(tiny, track_metrics):
    scene, run, cams, truth, f = tiny
    m = json.loads((run.eval_dir / "metrics.json").read_text())
    assert m["what"] == "track" and m["n_frames"] == N_FRAMES and m["cameras"] == [c.name for c in cams]
    err = m["silhouette"]["error"]
    assert 0 < err["median"] <= err["p95"] <= err["max"] == m["silhouette"]["worst"]["error"]
    gt = m["ground_truth"]
    assert gt["correspondence"] == "identity"
    d = float(np.linalg.norm(TRACK_OFFSET))
    for key in ("mean", "median", "p95", "max"):
        assert gt["vertex_error_m"][key] == pytest.approx(d, abs=1e-6)  # PLY stores float32
    assert gt["subject_height_m"] == pytest.approx(0.7, abs=1e-6)
    assert gt["vertex_error_frac_height"]["mean"] == pytest.approx(d / 0.7, abs=1e-5)
    # a sphere shifted by d << r: a surface point at angle a from the shift is d |cos a| from the
    # other sphere, whose mean over the sphere is d / 2; 8% covers 2000 samples (1.3% spread),
    # the d^2 / r term (< 2%) and the facets
    assert gt["surface_distance_m"]["mean"] == pytest.approx(d / 2, rel=0.08)
    assert gt["jitter"]["excess_mean"] == pytest.approx(0.0, abs=1e-6)  # same motion as the truth


def test_ground_truth_against_its_masks_through_files_is_exact(tiny):
    scene, run, cams, *_ = tiny
    m = evaluate_run(run.root, what="gt", config=EvalConfig(overlay_videos=False, surface_samples=500))
    assert m["output_dir"].endswith("eval/gt")
    # PNG masks written and read back, meshes through float32 PLY: still within 0.5% everywhere
    assert m["silhouette"]["error"]["max"] <= 0.005
    assert m["ground_truth"]["vertex_error_m"]["max"] == 0.0
    assert not (Path(m["output_dir"]) / "overlay").exists()


def test_overlay_videos_have_every_frame_and_colour_disagreements(tiny, track_metrics):
    scene, run, cams, *_ = tiny
    for cam in cams:
        for fmt in ("mp4", "webm"):
            cap = cv2.VideoCapture(str(run.eval_dir / "overlay" / f"{cam.name}.{fmt}"))
            n = 0
            while cap.read()[0]:
                n += 1
            cap.release()
            assert n == N_FRAMES, (cam.name, fmt)
    sheet = read_png(run.eval_dir / "contact_sheet.png")
    assert sheet.shape[0] > 3 * 150 and sheet.shape[1] > 5 * 240  # 3 rows of cameras, 5 frames
    # the shifted track gives false positives (red) and false negatives (blue) on the sheet
    r, g, b = (sheet[..., i].astype(int) for i in range(3))
    assert np.count_nonzero((r > 150) & (g < 110) & (b < 110)) > 50
    assert np.count_nonzero((b > 150) & (r < 110)) > 50


def test_report_links_are_relative_and_exist(tiny, track_metrics):
    scene, run, *_ = tiny
    text = (run.eval_dir / "report.html").read_text()
    links = re.findall(r"(?:src|href)='([^']+)'", text) + re.findall(r'(?:src|href)="([^"]+)"', text)
    assert len(links) >= 8
    for link in links:
        assert "://" not in link and not link.startswith("/"), link
        assert (run.eval_dir / link).is_file(), link
    for fig in ("silhouette_error.png", "vertex_error.png", "histogram.png", "contact_sheet.png"):
        assert fig in links


def test_missing_masks_name_the_file(tmp_path):
    from tests.eval.conftest import write_tiny_scene

    scene, run, cams, *_ = write_tiny_scene(tmp_path)
    # run/silhouettes/ (what recon segmented) take precedence over the scene's masks
    for c in cams:
        shutil.copytree(scene.gt_mask_dir(c.name), run.root / "silhouettes" / c.name)
    (run.silhouette(cams[2].name, 3)).unlink()
    cfg = EvalConfig(overlay_videos=False, surface_samples=100)
    with pytest.raises(InputError, match=r"silhouettes/cam02/000003\.png: run silhouettes missing"):
        evaluate_run(run.root, config=cfg)
    assert not (run.eval_dir / "metrics.json").exists()  # no half-evaluated summary left behind
    shutil.rmtree(run.root / "silhouettes")
    (scene.gt_mask(cams[1].name, 2)).unlink()
    with pytest.raises(InputError, match=r"gt/masks/cam01.*frame 2 is missing"):
        evaluate_run(run.root, config=cfg)


def test_no_scene_recorded_is_a_clear_error(tmp_path):
    (tmp_path / "run").mkdir()
    with pytest.raises(InputError, match="--scene"):
        evaluate_run(tmp_path / "run")


def _facet_depth(v, f, centre, r):
    """How far a sphere mesh's faces sink below its circumscribed radius r (metres)."""
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    h = np.abs(np.einsum("ij,ij->i", n, v[f[:, 0]] - centre)) / np.linalg.norm(n, axis=1)
    return r - h.min()


def test_recon_meshes_of_changing_topology_get_surface_metrics_only(tiny, tmp_path):
    from mvtrack.recon.meshio import write_mesh, write_points

    from tests.conftest import sphere

    scene, run, cams, truth, f = tiny
    radii = 0.36 + 0.001 * np.arange(N_FRAMES)
    depth_recon = []
    for t in range(N_FRAMES):
        # a sphere of another radius and tessellation; the points file beside it is not a mesh
        centre = truth[t].mean(axis=0)
        v, faces = sphere(radii[t], center=centre, subdivisions=3 - t % 2)
        write_mesh(run.recon_mesh(t), v, faces)
        write_points(run.recon_points(t), v, v - centre)
        depth_recon.append(_facet_depth(v, faces, centre, radii[t]))
    m = evaluate_run(run.root, what="recon", config=EvalConfig(overlay_videos=False, surface_samples=2000))
    assert m["n_frames"] == N_FRAMES and m["output_dir"].endswith("eval/recon")
    gt = m["ground_truth"]
    assert "vertex_error_m" not in gt and gt["correspondence"].startswith("none")
    # Both meshes are convex, with vertices on concentric spheres (radii R > 0.35). Each lies
    # between its sphere and that sphere minus its facet depth, so every sample, either way, is
    # between R - 0.35 - depth_recon and R - 0.35 + depth_truth from the other surface.
    depth_truth = _facet_depth(truth[0], f, truth[0].mean(axis=0), 0.35)
    per_frame = np.array(gt["per_frame_surface_distance_m"])
    assert np.all(per_frame >= radii - 0.35 - np.array(depth_recon) - 1e-6)  # float32 PLY
    assert np.all(per_frame <= radii - 0.35 + depth_truth + 1e-6)
    assert 0 < m["silhouette"]["error"]["mean"] < 0.2
    assert (Path(m["output_dir"]) / "report.html").is_file()
