"""``recon -> track -> eval`` on one scene, resumable, with the config pinned to the run.

The resolved config is saved in ``run.json`` on the first run. A later run with a different
config is refused (it would mix results of two configs) unless ``force``: then the outputs of
the first changed stage and of every stage after it are deleted and recomputed.

Four recon options are chosen from the scene unless the user set them (``recon.auto``: the
floor from the calibration's up axis, the lookup table from distortion and memory, a 1 px
tolerance when probe frames show it recovers enough missed silhouette, plate segmentation when
an imported scene has plates); the
choices and their reasons are saved in ``run.json`` as ``"auto"``.
"""

from __future__ import annotations

import time
from pathlib import Path

from mvtrack.checks import InputError
from mvtrack.config import AUTO_OPTIONS, PipelineConfig, choose_from_data
from mvtrack.recon.scene import Scene
from mvtrack.rundir import RunDir
from mvtrack.stages import STAGE_SECTIONS, STAGES, eval_stage, recon_stage, remove_outputs, track_stage

__all__ = ["STAGES", "run_pipeline", "changed_stage"]

def changed_stage(saved: dict, current: dict) -> str | None:
    """The first stage whose config sections differ between two config dicts, else None."""
    for stage in STAGES:
        if any(saved.get(s) != current.get(s) for s in STAGE_SECTIONS[stage]):
            return stage
    return None


def _pin_config(rd: RunDir, cfg: PipelineConfig, force: bool) -> None:
    current = cfg.to_dict()
    saved = rd.state().get("config")
    if saved is None:
        rd.update(config=current)
        return
    stage = changed_stage(saved, current)
    if stage is None:
        return
    diff = sorted(s for s in current if saved.get(s) != current.get(s))
    if not force:
        raise InputError(f"{rd.root}: made with a different config (sections {', '.join(diff)} differ); "
                         "use another run directory, or --force to recompute from the "
                         f"{stage} stage on")
    remove_outputs(rd, stage)
    rd.update(config=current, forced={"from_stage": stage, "sections": diff})


def run_pipeline(scene_dir: str | Path, run_dir: str | Path, cfg: PipelineConfig, *, force: bool = False,
                 workers: int | None = None, scheduler: str | None = None,
                 stages: tuple[str, ...] = STAGES, auto=AUTO_OPTIONS, fixed=frozenset()) -> dict:
    """Run the stages on a scene; a rerun continues where the previous one stopped.

    Parameters
    ----------
    auto : collection of str
        Options the data may choose (``config.AUTO_OPTIONS``) when still at their defaults;
        ``()`` runs ``cfg`` exactly as given.
    fixed : collection of str
        Options the user set (``config.user_options``): kept even at their default value.

    Returns
    -------
    dict
        ``recon``, ``track``, ``eval`` sections (as in ``run.json``) and ``seconds`` per stage.
    """
    unknown = set(stages) - set(STAGES)
    if unknown:
        raise InputError(f"stages: unknown {sorted(unknown)}; choose from {STAGES}")
    scene = Scene.open(scene_dir)
    try:
        fps = scene.fps
        cfg, chosen = choose_from_data(cfg, scene, options=auto, fixed=fixed)
    finally:
        scene.close()
    out: dict = {"seconds": {}, "auto": chosen}
    with RunDir(run_dir) as rd:
        _pin_config(rd, cfg, force)
        rd.update(auto=chosen)
        for stage in STAGES:
            if stage not in stages:
                continue
            t0 = time.perf_counter()
            if stage == "recon":
                out["recon"] = recon_stage(rd, scene_dir, cfg, workers=workers, scheduler=scheduler, force=force)
            elif stage == "track":
                out["track"] = track_stage(rd, cfg, fps=fps, force=force)
            else:
                out["eval"] = eval_stage(rd, cfg, scene_dir=scene_dir)
            out["seconds"][stage] = round(time.perf_counter() - t0, 3)
        rd.update(pipeline={"seconds": out["seconds"], "stages": list(stages)})
    return out
