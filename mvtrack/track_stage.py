"""The track stage at the file edge: run/recon -> run/track, resumable frame by frame.

Every decision is ``track.SequenceTracker``'s and the loop (order, pipelining, resume, timing) is
``track.run_frames``'s; this module loads each frame's observations (and, when asked, its hull
mesh and silhouettes) for it and writes, atomically:

- ``track/reference.ply`` / ``reference.obj``: the reference mesh (rest pose; by default frame
  0's hull carved by a first EM pass, ``SequenceConfig.reference_carving``, the carving's record
  in ``reference.json``), written before any frame so that a resumed run tracks the very same
  mesh (a run killed during the first pass redoes it);
- ``track/state/NNNNNN.npz``: the frame's patch motions and statistics, and the tracker's
  ``SequenceState`` after it (``state_*`` arrays: what a resumed run starts the next frame from);
- ``track/NNNNNN.ply``: the tracked mesh (same faces every frame), written last per frame:
  its existence marks the frame complete; once every frame is done it is replaced by the
  frame's final mesh, smoothed in time (``SequenceTracker.smoothed``: it needs the frames on
  both sides), while ``state/NNNNNN.npz`` keeps the frame's own result;
- with silhouette refinement on (``RefineConfig.enabled``): ``track/NNNNNN.ply`` is the refined
  mesh and ``track_em/NNNNNN.ply`` the EM mesh before refinement (so both can be evaluated);
  refinement reads the scene's cameras (``scene/calibration.json``, the scene path from
  run.json) and the run's silhouettes ``silhouettes/<camera>/NNNNNN.png``;
- when every frame is done: the smoothed meshes, ``sequence.npz``, ``sequence.pc2`` and
  ``sequence.glb`` (a run killed in that pass redoes it from the states).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from mvtrack.checks import InputError
from mvtrack.recon.calibration import read_calibration
from mvtrack.recon.fileio import load_npz, read_json, read_mask, save_npz, write_json
from mvtrack.recon.layout import RunLayout, SceneLayout, frame_name
from mvtrack.recon.meshio import read_mesh, read_points, write_mesh
from mvtrack.recon.raster import rasterize
from mvtrack.recon.sequenceio import write_glb, write_pc2
from mvtrack.track import DetailConfig, Reference, RefineConfig, Silhouettes, TrackConfig
from mvtrack.track.pipeline import FrameInputs, run_frames, split_queries
from mvtrack.track.sequence import SequenceConfig, SequenceState, SequenceTracker, build_reference, tracking_order

__all__ = ["SequenceConfig", "run_track_stage", "tracking_order"]


def _load_hull(layout: RunLayout, t: int):
    path = layout.recon_mesh(t)
    return read_mesh(path) if path.is_file() else None


def _load_reference(layout: RunLayout, seq: SequenceConfig, frames: list[int], *, track: TrackConfig,
                    bounds=None, progress: Callable | None = None, threads: int = 2) -> tuple[Reference, dict]:
    """Load the saved reference, or build it (``track.build_reference``, carved by a first pass
    when ``seq.reference_carving``) and save it: a resumed run reuses the carved reference."""
    saved, meta_path = layout.reference_mesh, layout.reference_json
    if saved.is_file() and meta_path.is_file():
        return Reference(*read_mesh(saved)), read_json(meta_path)
    template = None
    if seq.reference not in ("auto", "frame0"):
        template = read_mesh(Path(seq.reference))
    try:
        with split_queries(threads):  # the first pass has no detail to overlap: split its queries
            ref, meta = build_reference(seq, frames, hull=lambda t: _load_hull(layout, t),
                                        points=lambda t: _load_observations(layout, t), template=template,
                                        track=track, bounds=bounds, progress=progress)
    except InputError as exc:
        raise InputError(f"{layout.root}/recon: {exc}") from None
    except ValueError as exc:
        raise InputError(f"{seq.reference}: template unusable: {exc}") from None
    meta["source"] = f"recon/{frame_name(meta['frame'], '.ply')}" if template is None else seq.reference
    write_mesh(layout.reference_obj, ref.vertices, ref.faces)
    write_json(meta_path, meta)
    write_mesh(saved, ref.vertices, ref.faces)  # last: its existence means the reference is final
    # track what the file holds (float32 PLY), so a resumed run tracks exactly the same reference
    return Reference(*read_mesh(saved)), meta


def _load_observations(layout: RunLayout, t: int):
    path = layout.recon_points(t)
    return read_points(path) if path.is_file() else (None, None)


class _SilhouetteFiles:
    """The scene's cameras and the run's input silhouettes, for the refinement."""

    def __init__(self, layout: RunLayout) -> None:
        from mvtrack.eval.io import resolve_scene

        self.layout = layout
        scene = resolve_scene(layout.root, None)
        self.cameras = read_calibration(SceneLayout(scene).calibration)

    def frame(self, t: int) -> Silhouettes:
        masks = [read_mask(self.layout.silhouette(c.name, t), shape=(c.height, c.width)) for c in self.cameras]
        return Silhouettes(self.cameras, masks, lambda c, v, f: rasterize(c, v, f).face)


def run_track_stage(run_root: str | Path, track: TrackConfig, seq: SequenceConfig, *,
                    progress: Callable | None = None, fps: float | None = None,
                    refine: RefineConfig | None = None, detail: DetailConfig | None = None,
                    bounds: tuple[np.ndarray, np.ndarray] | None = None, threads: int = 2) -> dict:
    """Track every recon frame of a run; resumes from the last complete frame.

    Parameters
    ----------
    run_root : path
        The run directory (``recon/`` must hold at least the first frame).
    track : TrackConfig
    seq : SequenceConfig
    progress : callable, optional
        ``progress(iterable, total=, desc=)`` returning a tqdm-like bar (``set_postfix`` used).
    fps : float, optional
        The sequence's frame rate: the temporal smoothing's (``SequenceConfig``, in seconds)
        and ``sequence.glb``'s playback rate (default: the scene's scene.json, else 25).
    bounds : ((3,), (3,)) float64, optional
        The scene's box (metres, world), support of the EM's uniform outlier component; by
        default each frame's observations' box.
    refine, detail : RefineConfig, DetailConfig, optional
        Silhouette refinement (off by default), per-frame surface detail (on), when ``enabled``.
    threads : int
        ``track.pipeline.run_frames``'s (2: frame t's detail and writes overlap frame t+1's EM;
        the same output to the bit).

    Returns
    -------
    dict
        ``frames``: per-frame records (status ``ok``/``no_data``/``diverged``/``skipped``, sigma,
        iterations, converged, outlier fraction, energies, seconds), ``reference`` (vertex and
        face counts, patches), ``outputs``, ``fps`` and ``temporal_smoothing_frames`` (the
        smoothing's sigma in frames at that rate).

    Raises
    ------
    InputError
        No recon frames, or an unusable template.
    """
    layout = RunLayout(run_root)
    frames = layout.recon_frames()
    if not frames:
        raise InputError(f"{layout.root}/recon: no reconstructed frames; run `mvtrack recon` first")
    expected = list(range(frames[0], frames[-1] + 1))
    if frames != expected:
        missing = sorted(set(expected) - set(frames))
        raise InputError(f"{layout.root}/recon: frames {missing[:5]} missing; rerun `mvtrack recon`")
    ref, ref_meta = _load_reference(layout, seq, frames, track=track, bounds=bounds, progress=progress,
                                    threads=threads)
    seqt = SequenceTracker(ref, frames, start=ref_meta["frame"], track=track, sequence=seq, refine=refine,
                           detail=detail, bounds=bounds)
    sil = _SilhouetteFiles(layout) if seqt.needs_silhouettes else None
    source = None
    if seqt.tracker.config.appearance_weight > 0:  # the scene's colour frames, the run's silhouettes
        from mvtrack.eval.io import resolve_scene
        from mvtrack.recon.scene import Scene
        from mvtrack.recon.synthflow import anchor_source

        source = anchor_source(Scene.open(resolve_scene(layout.root, None)), ref.vertices, ref.faces,
                               key_frame=ref_meta["frame"], masks=layout)

    def save(out, state: SequenceState) -> None:  # frame t's files (the pipeline's worker thread)
        t = out.frame
        extra = {}
        if sil is not None:  # the EM mesh is kept beside the refined one, for the evaluation
            write_mesh(layout.track_em_mesh(t), seqt.tracker.vertices_of(out.em_motions), ref.faces)
            extra = {"em_rotations": out.em_motions.rotations, "em_centres": out.em_motions.centres}
        save_npz(layout.track_state(t), rotations=out.motions.rotations, centres=out.motions.centres,
                 vertices=out.vertices, status=np.array(out.status.value),
                 energy_rigidity=np.array(out.energy_rigidity), **extra, **state.to_arrays())
        write_mesh(layout.track_mesh(t), out.vertices, ref.faces)  # last: marks the frame complete

    def resume(t: int) -> dict | None:  # a complete frame's state: the tracker's after it
        if not (layout.track_mesh(t).is_file() and layout.track_state(t).is_file()):
            return None
        st = load_npz(layout.track_state(t))
        if "state_rotations" not in st:  # not a complete frame's
            return None
        return st

    def inputs(t: int) -> FrameInputs:
        points, normals = _load_observations(layout, t)
        has_data = points is not None and len(points) > 0
        anchors = seqt.anchors(source, t) if source is not None and has_data else None
        return FrameInputs(points, normals, anchors=anchors,
                           hull=_load_hull(layout, t) if seqt.needs_hull and has_data else None,
                           silhouettes=sil.frame(t) if sil is not None and has_data else None)

    done = run_frames(seqt, inputs, save, resume=resume, threads=threads, progress=progress)
    records = {f"{t:06d}": rec for t, rec in done.items()}
    fps = fps or _scene_fps(layout)
    outputs = _write_sequence(layout, seqt, frames, ref, fps=fps)
    return {"frames": records, "outputs": outputs, "fps": fps,
            "temporal_smoothing_frames": round(seq.temporal_smoothing * fps, 4),
            "reference": {"vertices": len(ref.vertices), "faces": len(ref.faces),
                          "patches": seqt.tracker.n_patches, "mean_edge_m": seqt.tracker.mean_edge, **ref_meta}}


def _scene_fps(layout: RunLayout) -> float:
    """The run's scene's frame rate (scene.json), 25 when it says none."""
    from mvtrack.eval.io import resolve_scene

    try:
        meta = read_json(SceneLayout(resolve_scene(layout.root, None)).scene_json)
    except (InputError, OSError, ValueError):
        return _DEFAULT_FPS
    return float(meta.get("fps") or _DEFAULT_FPS)


_DEFAULT_FPS = 25.0


def _write_sequence(layout: RunLayout, seqt: SequenceTracker, frames: list[int], ref: Reference, *,
                    fps: float) -> list[str]:
    """The final meshes and the whole-sequence files, from the per-frame states (float64,
    exact on resume)."""
    states = [load_npz(layout.track_state(t)) for t in frames]
    verts = seqt.smoothed(np.stack([s["vertices"] for s in states]), [str(s["status"].item()) for s in states],
                          fps=fps)
    if seqt.sequence.temporal_smoothing > 0:
        for t, v in zip(frames, verts):
            write_mesh(layout.track_mesh(t), v, ref.faces)
    save_npz(layout.sequence_npz, vertices=verts.astype(np.float32), faces=ref.faces,
             patch_labels=seqt.tracker.patches.labels.astype(np.int64), frames=np.asarray(frames, dtype=np.int64))
    write_pc2(layout.sequence_pc2, verts, start_frame=float(frames[0]))
    write_glb(layout.sequence_glb, verts, ref.faces, fps=fps)
    return [str(p) for p in (layout.reference_obj, layout.sequence_npz, layout.sequence_pc2, layout.sequence_glb)]
