"""Write a synthetic scene directory (DESIGN.md §3, docs/formats.md) from truth, cameras and
degradations.

Truth is rendered with the true cameras; degradations are applied afterwards to what a user
would receive (colour frames, given masks, calibration). Cameras render independently, in a
process pool when ``workers > 1``. Every file is written atomically.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import cv2
import numpy as np
from mvtrack.checks import InputError
from mvtrack.data_synth import degrade as dg
from mvtrack.data_synth.render import Light, plate_colours, render_view, studio
from mvtrack.data_synth.scenes import SceneTruth
from mvtrack.recon.calibration import write_calibration
from mvtrack.recon.camera import Camera
from mvtrack.recon.fileio import atomic_path, write_json, write_png
from mvtrack.recon.layout import SceneLayout
from mvtrack.recon.meshio import write_mesh

__all__ = ["write_scene", "FORMATS"]

FORMATS = ("mp4", "png")
_LIGHT = Light()


def _rng(seed: int, camera_index: int, stream: int) -> np.random.Generator:
    """Independent, reproducible random streams per (seed, camera, degradation)."""
    return np.random.default_rng([int(seed), camera_index, stream])


def _camera_job(job: dict) -> dict:
    """Render and write everything of one camera; returns what scene.json records of it."""
    cam: Camera = job["camera"]
    truth: SceneTruth = job["truth"]
    deg: dg.Degradations = job["degrade"]
    layout = SceneLayout(job["out_dir"])
    seed, ci = job["seed"], job["index"]
    plate, floor = studio(cam, seed=seed, clutter=deg.clutter)
    colours = plate_colours(deg.clutter)
    rest = truth.vertices[0]
    light = _LIGHT.unit()
    occ = None
    if job["occluded"]:
        first = render_view(cam, rest, truth.faces, rest, truth.object_id, plate)[1]
        occ = dg.make_occluder(cam, first, _rng(seed, ci, 1))
    if occ is not None:
        plate = dg.apply_occluder_image(plate, occ)
    write_png(layout.background_image(cam.name), plate)
    noise_rng, holes_rng = _rng(seed, ci, 2), _rng(seed, ci, 3)
    with contextlib.ExitStack() as stack:
        writer = None
        if "mp4" in job["formats"]:
            tmp = stack.enter_context(atomic_path(layout.video(cam.name)))
            writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(truth.fps),
                                     (cam.width, cam.height))
            stack.callback(writer.release)  # runs before the temporary file is renamed
            if not writer.isOpened():
                raise OSError(f"{layout.video(cam.name)}: cv2.VideoWriter (mp4v) could not be opened")
        for t in range(truth.n_frames):
            img, mask = render_view(cam, truth.vertices[t], truth.faces, rest, truth.object_id, plate,
                                    light=_LIGHT, bodies=truth.bodies, seed=seed, camouflage=deg.camouflage,
                                    camouflage_colours=colours)
            if deg.shadows > 0:
                shadow = dg.shadow_region(cam, truth.vertices[t], truth.faces, light)
                img = dg.apply_shadow(img, shadow, floor, mask, deg.shadows)
            given = mask
            if occ is not None:
                img = dg.apply_occluder_image(img, occ)
                given = dg.apply_occluder_mask(given, occ)
            if deg.mask_noise > 0:
                given = dg.mask_noise(given, deg.mask_noise, noise_rng)
            if deg.mask_holes > 0:
                given = dg.mask_holes(given, deg.mask_holes, holes_rng)
            miss = dg.view_miss(truth.vertices[t], job["n_cameras"], deg.view_miss, seed, t)
            if miss is not None and miss.camera == ci:
                given = dg.apply_view_miss(given, cam, miss)
            img = dg.compress(img, deg.compression)
            if writer is not None:
                writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
            if "png" in job["formats"]:
                write_png(layout.image(cam.name, t), img)
            write_png(layout.gt_mask(cam.name, t), mask)
            write_png(layout.mask(cam.name, t), given)
    out = {"camera": cam.name}
    if occ is not None:
        out["occluder"] = {"u0": occ.u0, "u1": occ.u1, "v1": occ.v1}
    return out


_OWN_DIRS = ("videos", "images", "background", "masks", "gt")


def _prepare(layout: SceneLayout) -> None:
    """Create ``layout.root``; clear an earlier synthetic scene there, refuse anything else.

    A previous ``mvtrack synth`` output (its scene.json says so) is replaced whole, so no stale
    frames or cameras survive; a non-empty directory of other origin is never touched.
    """
    root = layout.root
    if root.exists() and not root.is_dir():
        raise InputError(f"{root}: exists and is not a directory")
    if root.is_dir() and any(root.iterdir()):
        try:
            meta = json.loads(layout.scene_json.read_text(encoding="utf-8"))
            ours = meta.get("provenance", {}).get("generator") == "mvtrack synth"
        except (OSError, ValueError, AttributeError):
            ours = False
        if not ours:
            raise InputError(f"{root}: directory is not empty and not a synthetic scene; "
                             "choose a new or empty OUT_DIR")
        for name in _OWN_DIRS:
            shutil.rmtree(root / name, ignore_errors=True)
        for path in (layout.calibration, layout.scene_json):
            path.unlink(missing_ok=True)
    root.mkdir(parents=True, exist_ok=True)


def write_scene(out_dir: str | Path, truth: SceneTruth, cameras: list[Camera], *,
                degrade: dg.Degradations | dict | str | None = None, formats: Iterable[str] = FORMATS,
                seed: int = 0, workers: int = 1,
                progress: Callable[[Iterable], Iterable] | None = None) -> Path:
    """Write the scene directory of ``truth`` seen by ``cameras``.

    Parameters
    ----------
    out_dir : path
        Created if needed. An earlier synthetic scene there is replaced whole; any other
        non-empty directory is refused (``InputError``).
    truth : SceneTruth
    cameras : list of Camera
        The true cameras (C of them); renders use them, ``calibration.json`` gets them with
        ``calib_jitter`` applied.
    degrade : Degradations, dict or str, optional
        Strengths, e.g. ``"shadows=0.5,occluders=0.2"`` (see ``data_synth.degrade``).
    formats : iterable of {"mp4", "png"}
        Colour frames as ``videos/<cam>.mp4`` and/or ``images/<cam>/NNNNNN.png``.
    seed : int
        Seeds the textures and every degradation.
    workers : int
        Processes rendering cameras in parallel (1 = in this process).
    progress : callable, optional
        Wraps an iterable (e.g. a tqdm bar); advanced once per finished camera.

    Returns
    -------
    Path
        ``out_dir``.
    """
    deg = dg.parse_degradations(degrade)
    formats = tuple(formats)
    bad = sorted(set(formats) - set(FORMATS))
    if bad or not formats:
        raise ValueError(f"formats: expected a non-empty subset of {list(FORMATS)}, got {list(formats)}")
    if not cameras:
        raise ValueError("cameras: need at least one camera")
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise ValueError(f"cameras: names must be unique, got {names}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    layout = SceneLayout(out_dir)
    _prepare(layout)

    # which cameras get a pillar: a fraction `occluders` of them, at least one when > 0
    occ_rng = np.random.default_rng([int(seed), 99])
    n_occ = int(np.ceil(deg.occluders * len(cameras))) if deg.occluders > 0 else 0
    occluded = set(occ_rng.choice(len(cameras), size=n_occ, replace=False).tolist()) if n_occ else set()
    jobs = [dict(camera=c, truth=truth, degrade=deg, out_dir=str(layout.root), seed=int(seed), index=i,
                 formats=formats, occluded=i in occluded, n_cameras=len(cameras)) for i, c in enumerate(cameras)]
    wrap = progress or (lambda it: it)
    if workers == 1 or len(jobs) == 1:
        results = list(wrap(map(_camera_job, jobs)))
    else:
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
            results = list(wrap(pool.map(_camera_job, jobs)))

    for t in range(truth.n_frames):
        write_mesh(layout.gt_mesh(t), truth.vertices[t], truth.faces)
    jitter_rng = np.random.default_rng([int(seed), 98])
    given_cams = [dg.jitter_camera(c, deg.calib_jitter, jitter_rng) for c in cameras]
    write_calibration(layout.calibration, given_cams)
    lo, hi = truth.volume
    write_json(layout.scene_json, {
        "fps": truth.fps,
        "n_frames": truth.n_frames,
        "volume": {"min": [float(x) for x in lo], "max": [float(x) for x in hi]},
        "up": "z",
        "provenance": {
            "generator": "mvtrack synth",
            "scene": truth.name,
            "seed": int(seed),
            "scene_seed": int(truth.seed),
            "height_m": truth.height,
            "n_objects": truth.n_objects,
            "formats": list(formats),
            "degradations": deg.active(),
            "occluders": [r for r in results if "occluder" in r],
        },
    })
    return layout.root


def default_workers() -> int:
    """Processes to use by default: the CPUs available to this process (at most 8)."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(n, 8))
