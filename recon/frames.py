"""Per-frame reconstruction jobs on a ``concurrent.futures`` executor (local processes or Dask).

A job reads frame ``t`` of a scene, segments (or passes through) the silhouettes, calls the
frame's ``recon.hull.FrameReconstructor`` (carving, meshing, the empty-camera and consistency
policy: the same result as on arrays), and writes ``run/silhouettes/<camera>/NNNNNN.png``
(with ``carving.method = "probabilistic"`` also ``run/foreground/<camera>/NNNNNN.png``, the
foreground probability as uint8), ``run/recon/NNNNNN.points.ply`` and ``run/recon/NNNNNN.ply``.
Frames are independent and deterministic (the point sampling is seeded by
``(meshing.seed, t)``), so a local pool and a Dask cluster give identical files. Every write is
atomic, so an existing output is a complete one and a rerun skips it.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from mvtrack.checks import EmptyResultError, InputError
from mvtrack.recon.config import CarvingConfig, MeshingConfig, SegmentationConfig
from mvtrack.recon.fileio import read_mask, read_png, write_png
from mvtrack.recon.foreground import checked_probability
from mvtrack.recon.grid import VoxelGrid, check_volume_seen
from mvtrack.recon.hull import FrameReconstructor, empty_cameras
from mvtrack.recon.layout import RunLayout
from mvtrack.recon.meshio import write_mesh, write_points
from mvtrack.recon.scene import Scene
from mvtrack.recon.segment import Segmenter
from mvtrack.recon.volume import sample_frames, volume_from_silhouettes

__all__ = ["ReconJob", "make_grid", "reconstruct_frame", "frame_done", "run_frames"]


@dataclass(frozen=True, eq=False)
class ReconJob:
    """Everything a worker needs for any frame of one scene (picklable, small).

    Attributes
    ----------
    scene_dir, run_dir : str
    grid : VoxelGrid
        Shared by every frame (volume of interest at the configured resolution).
    segmentation, carving, meshing : configs
    """

    scene_dir: str
    run_dir: str
    grid: VoxelGrid
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    carving: CarvingConfig = field(default_factory=CarvingConfig)
    meshing: MeshingConfig = field(default_factory=MeshingConfig)


def make_grid(
    scene: Scene, carving: CarvingConfig, *, segmentation: SegmentationConfig | None = None
) -> VoxelGrid:
    """The scene's voxel grid.

    The volume is scene.json's, else the bounding box of the visual hull of a few evenly spaced
    frames' silhouettes (``recon.volume``; segmented with ``segmentation``, default config);
    it is grown by ``carving.margin``, clipped at the floor (``carving.floor_z``, else z = 0 in
    scenes whose scene.json says ``"up": "z"``) and divided into ``carving.resolution`` voxels
    along its longest side.
    """
    floor = carving.floor_z
    if floor is None and scene.meta.get("up") == "z":
        floor = 0.0
    if scene.volume is not None:
        lo, hi = scene.volume
        check_volume_seen(scene.cameras, np.asarray(lo, float), np.asarray(hi, float), min_views=carving.min_views,
                          where=f"{scene.root}/scene.json: volume")
    else:
        segmenter = Segmenter(scene, segmentation or SegmentationConfig())
        frames = sample_frames(scene.n_frames)
        masks = [np.stack([segmenter.mask(c.name, t) for t in frames]) for c in scene.cameras]
        lo, hi = volume_from_silhouettes(scene.cameras, masks, floor_z=floor)
    lo = np.array(lo, dtype=float) - carving.margin
    hi = np.array(hi, dtype=float) + carving.margin
    if floor is not None:
        if hi[2] <= floor:
            raise InputError(f"{scene.root}: the volume of interest lies below the floor z = {floor}")
        lo[2] = max(lo[2], floor)
    return VoxelGrid.from_volume(lo, hi, carving.resolution)


def frame_done(run_dir: str, frame: int) -> bool:
    """True when both outputs of ``frame`` exist (atomic writes: existing means complete)."""
    lay = RunLayout(run_dir)
    return lay.recon_mesh(frame).is_file() and lay.recon_points(frame).is_file()


# Per-process state: workers keep the scene (open videos), the background models and the frame
# reconstructor (with its lookup table) between the frames they are given.
_STATE: dict = {}


def _worker_state(job: ReconJob):
    key = (job.scene_dir, repr(job.segmentation))
    if _STATE.get("key") != key:
        scene = Scene.open(job.scene_dir)
        _STATE.clear()
        _STATE.update(key=key, scene=scene, segmenter=Segmenter(scene, job.segmentation))
    rec_key = (tuple(job.grid.origin), job.grid.spacing, job.grid.shape, repr(job.carving), repr(job.meshing))
    if _STATE.get("rec_key") != rec_key:
        _STATE.update(rec_key=rec_key, reconstructor=FrameReconstructor(
            _STATE["scene"].cameras, job.grid, segmentation=job.segmentation, carving=job.carving,
            meshing=job.meshing))
    return _STATE["scene"], _STATE["segmenter"], _STATE["reconstructor"]


def _silhouettes(job: ReconJob, scene: Scene, segmenter: Segmenter, frame: int):
    """Each camera's mask of ``frame`` (and, for the probabilistic fusion of plate masks, its
    foreground probability): read back when a previous run wrote them, else segmented.

    Returns the masks, the probabilities (None for the exact hull), the names of the cameras
    read back (not to be written again) and the plate check of each camera segmented here
    (``[carving] plate_check``: a view that fails it fuses its mask; what is written to
    ``run/foreground/`` is the probability fused).
    """
    lay = RunLayout(job.run_dir)
    # only the plate model has a colour model (given / MOG2 masks: the fusion is the exact hull)
    fused = job.carving.method == "probabilistic" and segmenter.method == "plate"
    masks, probs, on_disk, checks = [], [], set(), {}
    for cam in scene.cameras:
        path, ppath = lay.silhouette(cam.name, frame), lay.foreground(cam.name, frame)
        if path.is_file() and (not fused or ppath.is_file()):
            masks.append(read_mask(path, shape=(cam.height, cam.width)))
            if fused:
                probs.append(_read_probability(ppath, (cam.height, cam.width)))
            on_disk.add(cam.name)
        elif fused:
            m, p, check = segmenter.mask_probability_check(cam.name, frame)
            if check is not None:
                checks[cam.name] = check.record()
                if job.carving.plate_check:
                    p = checked_probability(m, p, check)
            masks.append(m)
            probs.append(p)
        else:
            masks.append(segmenter.mask(cam.name, frame))
    return masks, (probs if fused else None), on_disk, checks


def _read_probability(path, shape) -> np.ndarray:
    img = read_png(path, gray=True)
    if img.shape != tuple(shape):
        raise InputError(f"{path}: probability image has size {img.shape[1]}x{img.shape[0]}, "
                         f"expected {shape[1]}x{shape[0]}")
    return (img.astype(np.float32) / 255.0).astype(np.float32)


def _write_silhouettes(job: ReconJob, scene: Scene, frame: int, masks, on_disk: set, changed: set,
                       probs=None) -> None:
    lay = RunLayout(job.run_dir)
    for i, (cam, m) in enumerate(zip(scene.cameras, masks, strict=True)):
        if probs is not None and cam.name not in on_disk:  # before the silhouette: it marks both done
            write_png(lay.foreground(cam.name, frame), np.rint(probs[i] * 255.0).astype(np.uint8))
        if cam.name not in on_disk or cam.name in changed:
            write_png(lay.silhouette(cam.name, frame), m)


def reconstruct_frame(job: ReconJob, frame: int) -> dict:
    """Reconstruct one frame and write its outputs (skipped when they already exist).

    Segments each camera (or reads back the silhouettes a previous run wrote), calls the
    frame's ``FrameReconstructor`` (``recon.hull``: every decision is there) and writes the
    final silhouettes, then the points, then the mesh (which marks the frame done).

    Returns
    -------
    dict
        ``frame``, ``status`` (``"done"``, ``"skipped"`` or ``"empty"``), ``seconds`` per step
        (wall), ``cpu_seconds`` (this process's CPU time for the frame), ``vertices``,
        ``faces``, ``voxels``, ``empty_silhouettes``, ``dropped`` (camera -> components and
        pixels removed by the consistency step, ``recarved``), ``plate_check`` (with the
        probabilistic fusion of plate masks: per camera segmented in this call, its
        ``PlateCheck.record()``, ``trusted`` and the sign test's numbers; cameras read back from a
        previous run are not checked again) and ``message`` for an empty hull.
    """
    if frame_done(job.run_dir, frame):
        return {"frame": frame, "status": "skipped"}
    t0, cpu0 = time.perf_counter(), time.process_time()
    scene, segmenter, reconstructor = _worker_state(job)
    masks, probs, on_disk, checks = _silhouettes(job, scene, segmenter, frame)
    t1 = time.perf_counter()
    lay = RunLayout(job.run_dir)
    try:
        result = reconstructor(masks, probabilities=probs, frame=frame)
    except EmptyResultError as exc:
        _write_silhouettes(job, scene, frame, masks, on_disk, set(), probs)
        # an empty point file tells the tracker "no observations" (it holds the last pose)
        write_points(lay.recon_points(frame), np.zeros((0, 3)), np.zeros((0, 3)))
        return {"frame": frame, "status": "empty", "message": str(exc),
                "empty_silhouettes": list(empty_cameras(scene.cameras, masks)),
                **({"plate_check": checks} if checks else {})}
    hull = result.hull
    seconds = {"segment": t1 - t0, **result.seconds}
    t3 = time.perf_counter()
    _write_silhouettes(job, scene, frame, result.masks, on_disk, set(result.dropped), probs)
    write_points(lay.recon_points(frame), hull.points, hull.point_normals)
    write_mesh(lay.recon_mesh(frame), hull.vertices, hull.faces, normals=hull.normals)  # last: marks done
    seconds["write"] = time.perf_counter() - t3
    return {
        "frame": frame,
        "status": "done",
        "seconds": {k: round(v, 4) for k, v in seconds.items()},
        "cpu_seconds": round(time.process_time() - cpu0, 4),
        "vertices": int(len(hull.vertices)),
        "faces": int(len(hull.faces)),
        "empty_silhouettes": list(result.empty_cameras),
        "dropped": {k: {"components": r.components, "pixels": r.pixels} for k, r in result.dropped.items()},
        "recarved": result.recarved,
        "voxels": int(hull.occupancy.sum()),
        **({"plate_check": checks} if checks else {}),
    }


def _init_worker() -> None:
    import cv2

    cv2.setNumThreads(1)  # one frame per process: no nested thread pools


def run_frames(
    job: ReconJob,
    frames: Sequence[int],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable | None = None,
) -> list[dict]:
    """Reconstruct ``frames`` in parallel; results sorted by frame.

    Parameters
    ----------
    job : ReconJob
    frames : sequence of int
    workers : int, optional
        Local processes (default: CPU count); 1 runs in this process.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:port``); overrides ``workers``.
        Workers must see ``scene_dir`` and ``run_dir`` at the same paths.
    progress : callable, optional
        Wraps an iterable: ``progress(iterable, total=n)`` (e.g. a tqdm bar).

    Returns
    -------
    list of dict
        One ``reconstruct_frame`` result per frame.
    """
    frames = [int(t) for t in frames]
    wrap = progress or (lambda it, total=None: it)
    todo = [t for t in frames if not frame_done(job.run_dir, t)]
    pending = set(todo)
    results = [{"frame": t, "status": "skipped"} for t in frames if t not in pending]
    if not todo:
        return results
    if scheduler is None and (workers == 1 or len(todo) == 1):
        results += [reconstruct_frame(job, t) for t in wrap(todo, total=len(todo))]
        return sorted(results, key=lambda r: r["frame"])
    client = None
    if scheduler is not None:
        try:
            from distributed import Client
        except ImportError:
            raise InputError(
                "--scheduler needs dask distributed: pip install 'mvtrack[distributed]'"
            ) from None
        try:
            client = Client(scheduler, timeout=30)
        except (OSError, TimeoutError) as exc:
            raise InputError(
                f"cannot connect to the Dask scheduler at {scheduler}: {exc}"
            ) from None
        executor = client.get_executor()
    else:
        executor = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
        )
    try:
        futures = [executor.submit(reconstruct_frame, job, t) for t in todo]
        for fut in wrap(cf.as_completed(futures), total=len(futures)):
            results.append(fut.result())
    finally:
        if client is None:
            executor.shutdown(wait=True, cancel_futures=True)
        else:
            executor.shutdown(wait=False)
            client.close()
    return sorted(results, key=lambda r: r["frame"])
