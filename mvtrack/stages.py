"""The three stages as functions of (scene, run, config), shared by the per-stage commands and
``mvtrack run``. Each records its config, timings and per-frame status in ``run.json``.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from mvtrack.checks import InputError, config_to_dict
from mvtrack.config import PipelineConfig
from mvtrack.eval.evaluate import evaluate_run
from mvtrack.progress import progress
from mvtrack.recon.frames import ReconJob, make_grid, run_frames
from mvtrack.recon.layout import RunLayout
from mvtrack.recon.scene import Scene
from mvtrack.rundir import RunDir, versions
from mvtrack.track_stage import run_track_stage

__all__ = ["STAGES", "STAGE_SECTIONS", "recon_stage", "remove_outputs", "track_stage", "eval_stage"]

STAGES = RunLayout.STAGES
# config sections each stage depends on (the run sub-directories it owns: RunLayout.stage_dirs)
STAGE_SECTIONS = {"recon": ("segmentation", "carving", "meshing"), "track": ("track", "sequence", "refine", "detail"),
                  "eval": ("eval",)}


def _section_config(cfg: PipelineConfig, stage: str) -> dict:
    # through JSON, as run.json holds it (tuples become lists)
    return json.loads(json.dumps({s: config_to_dict(getattr(cfg, s)) for s in STAGE_SECTIONS[stage]}))


def _check_resume(rd: RunDir, cfg: PipelineConfig, stage: str, force: bool) -> dict:
    """The stage's config sections; refuses to resume outputs made with other ones.

    A stage resumes frame by frame, so outputs of another config would be mixed in silently.
    With ``force`` they are removed, with every later stage's, and the stage recomputes.
    """
    current = _section_config(cfg, stage)
    previous = rd.layout.record().stage_config(stage)
    made = any(d.exists() for d in rd.layout.stage_dirs(stage))
    if previous is None or previous == current or not made:
        return current
    diff = sorted(s for s in current if previous.get(s) != current[s])
    if not force:
        raise InputError(f"{rd.root}: its {stage} outputs were made with a different config "
                         f"(sections {', '.join(diff)} differ); use --force to recompute them, "
                         "or another run directory")
    remove_outputs(rd, stage)
    return current


def remove_outputs(rd: RunDir, stage: str) -> None:
    """Delete the run sub-directories of ``stage`` and of every later stage."""
    for later in STAGES[STAGES.index(stage):]:
        for d in rd.layout.stage_dirs(later):
            shutil.rmtree(d, ignore_errors=True)


def _bar(desc: str, unit: str = "frame"):
    return lambda it, total=None: progress(it, total=total, desc=desc, unit=unit)


def recon_stage(rd: RunDir, scene_dir: str | Path, cfg: PipelineConfig, *, frames: list[int] | None = None,
                workers: int | None = None, scheduler: str | None = None, force: bool = False) -> dict:
    """Silhouettes, visual hulls and observations of every frame (skips finished frames).

    Returns the ``run.json`` ``recon`` section; frames whose hull is empty have status ``empty``.
    Outputs made with another recon config are refused, or recomputed with ``force``.
    """
    t0 = time.perf_counter()
    stage_config = _check_resume(rd, cfg, "recon", force)
    scene = Scene.open(scene_dir)
    try:
        frames = list(range(scene.n_frames)) if frames is None else frames
        grid = make_grid(scene, cfg.carving, segmentation=cfg.segmentation)
        scene_warnings = list(scene.warnings)
    finally:
        scene.close()
    job = ReconJob(str(Path(scene_dir).resolve()), str(rd.root.resolve()), grid,
                   cfg.segmentation, cfg.carving, cfg.meshing)
    results = run_frames(job, frames, workers=workers, scheduler=scheduler, progress=_bar("recon"))
    saved = rd.state().get("recon", {})
    per_frame = dict(saved.get("frames", {})) if saved.get("config") == stage_config else {}
    for r in results:  # a skipped frame keeps the record of the run that made it
        key = f"{r['frame']:06d}"
        if r["status"] != "skipped" or key not in per_frame:
            per_frame[key] = r
    section = {"config": stage_config,
               "grid": grid.to_dict(), "scheduler": scheduler, "seconds": round(time.perf_counter() - t0, 3),
               "scene_warnings": scene_warnings, "frames": per_frame}
    rd.update(scene=job.scene_dir, versions=versions(), recon=section)
    return section


def track_stage(rd: RunDir, cfg: PipelineConfig, *, fps: float | None = None, force: bool = False) -> dict:
    """Track the reference through run/recon (resumes after the last complete frame).

    The outlier component of the EM is spread over the recon grid's box (the scene's volume of
    interest), not over each frame's points: outliers must not enlarge their own support.
    Outputs made with another track config are refused, or recomputed with ``force``.
    """
    t0 = time.perf_counter()
    stage_config = _check_resume(rd, cfg, "track", force)
    result = run_track_stage(rd.root, cfg.track, cfg.sequence, progress=progress, fps=fps, refine=cfg.refine,
                             detail=cfg.detail, bounds=rd.layout.record().recon_box())
    section = {"config": stage_config,
               "seconds": round(time.perf_counter() - t0, 3), **result}
    rd.update(versions=versions(), track=section)
    return section


def eval_stage(rd: RunDir, cfg: PipelineConfig, *, scene_dir: str | Path | None = None, what: str = "track") -> dict:
    """Silhouette error (and ground-truth metrics when the scene has them) of one mesh sequence."""
    t0 = time.perf_counter()
    metrics = evaluate_run(rd.root, scene=scene_dir, what=what, config=cfg.eval, progress=progress)
    rd.update(eval={what: {"config": config_to_dict(cfg.eval), "seconds": round(time.perf_counter() - t0, 3),
                           "metrics": str(rd.layout.metrics_json(what))}})
    return metrics
