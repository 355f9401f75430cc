"""Evaluate a run directory: read meshes, masks and frames, compute every measure, write every
output (CSV, metrics.json, plots, overlay videos, contact sheet, report.html).

Outputs go to ``run/eval/`` for ``what="track"`` and to ``run/eval/<what>/`` otherwise, so
evaluating the reconstruction or the truth never overwrites the tracking's report.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
from mvtrack.checks import InputError, config_to_dict
from mvtrack.eval import geometry, io, overlay, plots, report
from mvtrack.eval.config import EvalConfig
from mvtrack.eval.metrics import FrameSeries, GroundTruthMetrics, SequenceMetrics, write_metrics
from mvtrack.eval.silhouette import SilhouetteTable, compare_masks
from mvtrack.recon.fileio import write_png
from mvtrack.recon.layout import RunLayout, SceneLayout
from mvtrack.recon.meshio import read_mesh
from mvtrack.recon.raster import silhouette
from mvtrack.recon.scene import Scene

__all__ = ["evaluate_run"]

_DEFAULT_FPS = 25.0


def _identity(it: Iterable, **_kw) -> Iterable:
    return it


def _contact_frames(frames: list[int], n: int) -> list[int]:
    idx = np.unique(np.rint(np.linspace(0, len(frames) - 1, min(n, len(frames)))).astype(int))
    return [frames[i] for i in idx]


def _load_meshes(directory: Path, frames: list[int], progress) -> list[tuple[np.ndarray, np.ndarray]]:
    return [read_mesh(directory / f"{f:06d}.ply") for f in progress(frames, desc="reading meshes", unit="frame")]


def _ground_truth(frames: list[int], meshes, scene: Path, what: str, cfg: EvalConfig, progress
                  ) -> GroundTruthMetrics | None:
    """Vertex, surface and jitter metrics against scene/gt/meshes (None without ground truth)."""
    layout = SceneLayout(scene)
    gt_dir = layout.gt_meshes_dir
    if not gt_dir.is_dir():
        return None
    missing = [f for f in frames if not layout.gt_mesh(f).is_file()]
    if missing:
        raise InputError(
            f"{gt_dir}: ground truth missing for frame(s) {missing[:5]}{' ...' if len(missing) > 5 else ''}"
        )
    truth = _load_meshes(gt_dir, frames, progress) if what != "gt" else meshes
    # the subject's height is the truth's frame-0 z extent, whatever frames are evaluated
    first = truth[0][0] if frames[0] == 0 or not layout.gt_mesh(0).is_file() else read_mesh(layout.gt_mesh(0))[0]
    height = geometry.subject_height(first)
    series: list[FrameSeries] = []
    jitter = None
    fixed = all(m[1].shape == meshes[0][1].shape and np.array_equal(m[1], meshes[0][1]) for m in meshes)
    if fixed:
        index, correspondence = geometry.vertex_correspondence(
            meshes[0][0], meshes[0][1], truth[0][0], truth[0][1], method=cfg.correspondence
        )
        tracked = np.stack([m[0] for m in meshes])
        true_v = np.stack([t[0] for t in truth])
        series.append(FrameSeries("vertex_error", geometry.vertex_errors(tracked, true_v, index), worst="vertex"))
        if len(frames) >= 3 and np.all(np.diff(frames) == 1):  # acceleration: three consecutive frames
            jitter = geometry.jitter(tracked, true_v, index)
    else:
        correspondence = "none (topology changes between frames)"
    sym, haus = [], []
    for t, frame in enumerate(progress(frames, desc="surface distance", unit="frame")):
        rng = np.random.default_rng([cfg.seed, frame])
        sd = geometry.surface_distance(
            meshes[t][0],
            meshes[t][1],
            truth[t][0],
            truth[t][1],
            n_samples=cfg.surface_samples,
            rng=rng,
        )
        sym.append(sd.symmetric_mean)
        haus.append(sd.hausdorff)
    series.append(FrameSeries("surface_distance", np.array(sym)))
    series.append(FrameSeries("hausdorff", np.array(haus), relative=False, per_frame=False))
    return GroundTruthMetrics(height, correspondence, tuple(series), jitter)


def _score_frames(cameras, frames, meshes, masks, image, cfg, out_dir, fps, sheet_frames, progress):
    """Score every (frame, camera), write the overlay videos, keep the contact-sheet overlays.

    Returns ``scores[t][c]``, ``tiles {(camera, frame): overlay}``, ``shown {camera: [mask]}``
    (rendered or input silhouettes of the tiles) and ``videos {camera: {fmt: rel}}``.
    """
    tiles: dict[tuple[str, int], np.ndarray] = {}
    shown: dict[str, list[np.ndarray]] = {}  # silhouettes on the sheet, to crop it to the subject
    videos: dict[str, dict[str, str]] = {}
    scores = []
    with contextlib.ExitStack() as stack:  # an exception removes every half-written video
        writers: dict[str, list] = {}
        if cfg.overlay_videos:
            for cam in cameras:
                for fmt in cfg.video_formats:
                    rel = f"overlay/{cam.name}.{fmt}"
                    video = overlay.OverlayVideo(out_dir / rel, fps=fps, size=(cam.width, cam.height), fmt=fmt)
                    writers.setdefault(cam.name, []).append(stack.enter_context(video))
                    videos.setdefault(cam.name, {})[fmt] = rel
        for t, frame in enumerate(progress(frames, desc="eval", unit="frame")):
            vertices, faces = meshes[t]
            row = []
            for cam in cameras:
                observed = masks.read(cam, frame)
                if not writers and frame not in sheet_frames:
                    where = f"frame {frame}, camera {cam.name!r}"
                    row.append(compare_masks(silhouette(cam, vertices, faces), observed, where=where))
                    continue
                img, score, rendered = overlay.overlay_frame(
                    cam, vertices, faces, observed, image=image(cam, frame), wireframe=cfg.wireframe
                )
                row.append(score)
                if frame in sheet_frames:
                    tiles[(cam.name, frame)] = img
                    shown.setdefault(cam.name, []).append(rendered | observed)
                if writers:
                    err = f"{100 * score.error:.2f}%" if np.isfinite(score.error) else "undefined"
                    captioned = overlay.draw_caption(img, f"{cam.name} frame {frame} error {err}")
                    for w in writers[cam.name]:
                        w.write(captioned)
            scores.append(row)
    return scores, tiles, shown, videos


def _write_figures(out_dir: Path, table, gt: GroundTruthMetrics | None, frames, cfg: EvalConfig, what: str) -> dict:
    """The plots; returns {caption: file name} in report order."""
    figures = {"Silhouette error per camera over time": "silhouette_error.png"}
    plots.plot_silhouette_error(table, out_dir / "silhouette_error.png", title=what)
    if gt:
        figures["Error against the ground truth over time"] = "vertex_error.png"
        plots.plot_vertex_error(np.asarray(frames), gt, out_dir / "vertex_error.png", percentile=cfg.percentile)
    figures["Error distributions"] = "histogram.png"
    vertex = gt.get("vertex_error") if gt else None
    plots.plot_histograms(
        table.error,
        out_dir / "histogram.png",
        vertex_errors_m=vertex.values if vertex else None,
        height_m=gt.subject_height_m if gt else None,
    )
    return figures


def _write_contact_sheet(out_dir: Path, table, tiles, crops, frames, sheet_frames, worst_frame, cfg) -> None:
    def note(cam_index: int, frame: int) -> str:
        e = table.error[frames.index(frame), cam_index]
        return f"{100 * e:.2f}%" if np.isfinite(e) else "empty input"

    notes = {(c, f): note(k, f) for k, c in enumerate(table.cameras) for f in sheet_frames}
    sheet = overlay.contact_sheet(
        tiles,
        table.cameras,
        sheet_frames,
        width=cfg.contact_width,
        notes=notes,
        headers={worst_frame: f"frame {worst_frame} (worst)"},
        crops=crops,
    )
    write_png(out_dir / "contact_sheet.png", sheet)


def evaluate_run(
    run_root: str | Path,
    *,
    scene: str | Path | None = None,
    what: str = "track",
    config: EvalConfig | None = None,
    progress: Callable[..., Iterable] | None = None,
) -> dict:
    """Evaluate one mesh sequence of a run and write every output.

    Parameters
    ----------
    run_root : str or Path
        The run directory.
    scene : str or Path, optional
        The scene directory; default: run.json's ``"scene"``.
    what : {"track", "recon", "gt"}
        Which meshes to evaluate.
    config : EvalConfig, optional
    progress : callable, optional
        ``progress(iterable, desc=..., unit=..., total=...)`` wrapper (a tqdm bar in the CLI).

    Returns
    -------
    dict
        The content of ``metrics.json`` (also written), with ``outputs`` naming every file.

    Raises
    ------
    InputError
        Missing scene, meshes, masks or ground-truth frames (the message names the path).
    """
    cfg = config or EvalConfig()
    progress = progress or _identity
    t_start = time.perf_counter()
    run_root = Path(run_root)
    scene = io.resolve_scene(run_root, scene)
    scene_data = Scene.open(scene)
    cameras = scene_data.cameras
    src_dir = io.mesh_dir(run_root, scene, what)
    frames = io.mesh_frames(src_dir)
    masks = io.find_mask_source(run_root, scene, cameras)
    meshes = _load_meshes(src_dir, frames, progress)
    layout = RunLayout(run_root)
    out_dir = layout.eval_output(what)
    out_dir.mkdir(parents=True, exist_ok=True)
    fps = cfg.fps or scene_data.fps or _DEFAULT_FPS

    def image(cam, frame):
        return scene_data.frame(cam.name, frame) if scene_data.has_frames else None

    sheet_frames = _contact_frames(frames, cfg.contact_frames)
    try:
        scores, tiles, shown, videos = _score_frames(
            cameras, frames, meshes, masks, image, cfg, out_dir, fps, sheet_frames, progress
        )
    finally:
        scene_data.close()

    table = SilhouetteTable.from_scores(frames, [c.name for c in cameras], scores)
    metrics = SequenceMetrics(
        what=what, run=str(run_root), scene=str(scene), mesh_dir=str(src_dir),
        mask_source=f"{masks.kind} ({masks.root})", frames=frames, config=config_to_dict(cfg), silhouette=table,
    )
    sil = metrics.silhouette_summary()
    if sil["error"]["n"] == 0:
        raise InputError(f"{masks.root}: every input silhouette is empty; the error is undefined")
    # the worst frame joins the contact sheet, so the sheet always shows the biggest failure
    worst = sil["worst"]
    if worst["frame"] not in sheet_frames:
        t = frames.index(worst["frame"])
        for cam in cameras:
            observed = masks.read(cam, worst["frame"])
            img, _, rendered = overlay.overlay_frame(
                cam, *meshes[t], observed, image=image(cam, worst["frame"]), wireframe=cfg.wireframe
            )
            tiles[(cam.name, worst["frame"])] = img
            shown.setdefault(cam.name, []).append(rendered | observed)
        scene_data.close()
        sheet_frames = sorted(sheet_frames + [worst["frame"]])

    metrics.ground_truth = gt = _ground_truth(frames, meshes, scene, what, cfg, progress)
    metrics.flagged_frames = io.flagged_frames(run_root)

    io.write_silhouette_csv(layout.silhouette_csv(what), table)
    figures = _write_figures(out_dir, table, gt, frames, cfg, what)
    crops = {cam: overlay.crop_box(m) for cam, m in shown.items()}
    _write_contact_sheet(out_dir, table, tiles, crops, frames, sheet_frames, worst["frame"], cfg)

    files = {
        "silhouette_error.csv (frame, camera, error, fp_px, fn_px, iou)": "silhouette_error.csv",
        "metrics.json": "metrics.json",
    }
    metrics.outputs = {
        "csv": "silhouette_error.csv",
        "figures": list(figures.values()),
        "contact_sheet": "contact_sheet.png",
        "videos": videos,
        "report": "report.html",
    }
    report.write_report(
        layout.report(what),
        metrics.to_json(),
        figures=figures,
        contact_sheet="contact_sheet.png",
        videos=videos,
        files=files,
        colours={
            "false_positive": overlay.FP_RGB,
            "false_negative": overlay.FN_RGB,
            "outline": overlay.OUTLINE_RGB,
            "wireframe": overlay.WIRE_RGB,
        },
    )
    metrics.seconds = time.perf_counter() - t_start
    out = write_metrics(layout.metrics_json(what), metrics)
    out["output_dir"] = str(out_dir)
    return out
