"""The track stage at the file edge: run/recon -> run/track, resumable frame by frame.

``track/`` knows no files; this module reads the recon outputs, builds (once) the reference,
runs the tracker frame after frame, and writes, atomically:

- ``track/reference.ply`` / ``reference.obj``: the reference mesh (rest pose), written first so
  that a resumed run tracks the very same mesh;
- ``track/state/NNNNNN.npz``: the patch motions and the frame's statistics (the warm start of
  frame t+1, read back on resume);
- ``track/NNNNNN.ply``: the tracked mesh (same faces every frame), written last per frame:
  its existence marks the frame complete;
- with silhouette refinement on (``RefineConfig.enabled``): ``track/NNNNNN.ply`` is the refined
  mesh and ``track_em/NNNNNN.ply`` the EM mesh before refinement (so both can be evaluated);
  refinement reads the scene's cameras (``scene/calibration.json``, the scene path from
  run.json) and the run's silhouettes ``silhouettes/<camera>/NNNNNN.png``;
- when every frame is done: ``sequence.npz``, ``sequence.pc2`` and ``sequence.glb``.

Hard frames are flagged, not fatal: a frame without observations (empty visual hull, no points)
or one where EM diverges (outlier fraction or rigidity energy beyond the guard) holds the last
good pose, and tracking resumes from it when data returns.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mvtrack.checks import EmptyResultError, InputError, check_positive
from mvtrack.exports import write_glb, write_pc2
from mvtrack.recon.calibration import read_calibration
from mvtrack.recon.fileio import load_npz, read_json, read_mask, save_npz, write_json
from mvtrack.recon.layout import RunLayout, SceneLayout, frame_name
from mvtrack.recon.meshio import read_mesh, read_points, write_mesh
from mvtrack.recon.raster import rasterize
from mvtrack.track.config import TrackConfig
from mvtrack.track.deform import Motions
from mvtrack.track.detail import DetailConfig, SurfaceDetail, carry_offsets
from mvtrack.track.em import Tracker
from mvtrack.track.mesh import Reference, vertex_normals
from mvtrack.track.refine import RefineConfig, refine_silhouettes

__all__ = ["SequenceConfig", "run_track_stage", "recon_frames"]

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class SequenceConfig:
    """How a sequence is tracked around the per-frame EM.

    Parameters
    ----------
    reference : str
        ``"frame0"`` (default): the first frame's hull, decimated to ``reference_vertices``.
        ``"auto"``: the visual hull of the frame that makes the best reference (most separate
        objects, fewest handles, least phantom volume: ``track.reference.choose_reference_frame``),
        decimated to ``reference_vertices``; tracking runs forward from that frame to the end,
        then backward from it to the first frame (better on the 30-frame demo, worse on the
        60-frame dancer bench: see docs/tracking.md). Otherwise the path of a template mesh
        (fitted to the first frame first).
    reference_vertices : int
        Target vertex count of the decimated reference.
    max_outlier_fraction : float
        A frame whose mean outlier posterior exceeds this is flagged ``diverged``.
    max_rigidity_jump : float
        ... or whose rigidity energy exceeds this many times the median of the good frames so far.
    """

    reference: str = "frame0"
    reference_vertices: int = 5000
    max_outlier_fraction: float = 0.6
    max_rigidity_jump: float = 25.0

    def __post_init__(self) -> None:
        if not isinstance(self.reference, str) or not self.reference:
            raise ValueError(f"reference: expected 'auto', 'frame0' or a mesh path, got {self.reference!r}")
        if isinstance(self.reference_vertices, bool) or not isinstance(self.reference_vertices, int) \
                or self.reference_vertices < 100:
            raise ValueError(f"reference_vertices: expected an integer >= 100, got {self.reference_vertices!r}")
        check_positive(self.max_outlier_fraction, "max_outlier_fraction")
        check_positive(self.max_rigidity_jump, "max_rigidity_jump")


def recon_frames(layout: RunLayout) -> list[int]:
    """Frames that have recon outputs (a mesh or a points file) in ``run/recon``."""
    names = {p.name.split(".")[0] for p in (layout.root / "recon").glob("[0-9]" * 6 + ".*ply")}
    return sorted(int(n) for n in names)


def _state_path(layout: RunLayout, t: int) -> Path:
    return layout.track_dir / "state" / frame_name(t, ".npz")


_MAX_CANDIDATES = 60  # hulls examined by the "auto" reference choice (evenly spaced)


def _pick_reference_frame(layout: RunLayout, frames: list[int]) -> tuple[int, dict]:
    """The frame whose hull becomes the reference, and why (run.json record)."""
    from mvtrack.track.reference import choose_reference_frame

    with_mesh = [t for t in frames if layout.recon_mesh(t).is_file()]
    if not with_mesh:
        raise InputError(f"{layout.root}/recon: every frame's visual hull is empty; nothing to track")
    step = max(1, -(-len(with_mesh) // _MAX_CANDIDATES))
    cand = with_mesh[::step]
    i, stats = choose_reference_frame([read_mesh(layout.recon_mesh(t)) for t in cand])
    return cand[i], {"frame": cand[i], "candidates": len(cand), "handles": stats[i].handles,
                     "components": stats[i].components, "volume_m3": stats[i].volume}


def _build_reference(layout: RunLayout, seq: SequenceConfig, frames: list[int]) -> tuple[Reference, dict]:
    """Load the saved reference, or make it (hull of the chosen frame, or the template) and save it.

    Returns the reference and its record (``frame``: where tracking starts).
    """
    from mvtrack.track.reference import reference_from_mesh, template_reference

    saved, meta_path = layout.track_dir / "reference.ply", layout.track_dir / "reference.json"
    if saved.is_file() and meta_path.is_file():
        return Reference(*read_mesh(saved)), read_json(meta_path)
    if seq.reference in ("auto", "frame0"):
        if seq.reference == "auto":
            k, meta = _pick_reference_frame(layout, frames)
        else:
            k = next((t for t in frames if layout.recon_mesh(t).is_file()), None)
            if k is None:
                raise InputError(f"{layout.root}/recon: every frame's visual hull is empty; nothing to track")
            meta = {"frame": k}
        v, f = read_mesh(layout.recon_mesh(k))
        ref = reference_from_mesh(v, f, target_vertices=seq.reference_vertices)
        meta["source"] = f"recon/{frame_name(k, '.ply')}"
    else:
        path = Path(seq.reference)
        tv, tf = read_mesh(path)
        pts, nrm = read_points(layout.recon_points(frames[0]))
        try:
            ref = template_reference(tv, tf, pts, nrm)
        except ValueError as exc:
            raise InputError(f"{path}: template unusable: {exc}") from None
        meta = {"frame": frames[0], "source": str(path)}
    write_mesh(layout.track_dir / "reference.obj", ref.vertices, ref.faces)
    write_json(meta_path, meta)
    write_mesh(saved, ref.vertices, ref.faces)  # last: its existence means the reference is final
    # track what the file holds (float32 PLY), so a resumed run tracks exactly the same reference
    return Reference(*read_mesh(saved)), meta


def tracking_order(frames: list[int], start: int) -> list[int]:
    """Forward from ``start`` to the last frame, then backward from ``start - 1`` to the first."""
    i = frames.index(start)
    return frames[i:] + frames[:i][::-1]


def _load_observations(layout: RunLayout, t: int):
    path = layout.recon_points(t)
    if not path.is_file():
        return None
    pts, nrm = read_points(path)
    return (pts, nrm) if len(pts) else None


def _em_mesh_path(layout: RunLayout, t: int) -> Path:
    return layout.root / "track_em" / frame_name(t, ".ply")


class _Silhouettes:
    """The scene's cameras and the run's input silhouettes, for the refinement."""

    def __init__(self, layout: RunLayout) -> None:
        from mvtrack.eval.io import resolve_scene

        self.layout = layout
        scene = resolve_scene(layout.root, None)
        self.cameras = read_calibration(SceneLayout(scene).calibration)

    def masks(self, t: int) -> list[np.ndarray]:
        return [read_mask(self.layout.silhouette(c.name, t), shape=(c.height, c.width))
                for c in self.cameras]


def _stats(errors: np.ndarray) -> dict:
    """Median and max over cameras of per-camera silhouette errors (NaN: empty input mask)."""
    return {"median": float(np.nanmedian(errors)), "max": float(np.nanmax(errors))}


def _refine(sil: _Silhouettes, tracker: Tracker, motions: Motions, t: int, cfg: RefineConfig
            ) -> tuple[Motions, dict]:
    """Refine one frame's EM motions; the refined motions and the frame record's ``refine``."""
    t0 = time.perf_counter()
    res = refine_silhouettes(tracker, motions, sil.cameras, sil.masks(t),
                             rasterize=lambda c, v, f: rasterize(c, v, f).face, config=cfg)
    rec = {"silhouette_error_before": _stats(res.error_before),
           "silhouette_error_after": _stats(res.error_after),
           "camera_weights": {c.name: round(float(w), 4) for c, w in zip(sil.cameras, res.camera_weights)},
           "mask_noise_px": {c.name: round(float(w), 4) for c, w in zip(sil.cameras, res.mask_noise)},
           "iterations": res.iterations, "accepted": res.accepted,
           "seconds": round(time.perf_counter() - t0, 4)}
    return res.motions, rec


def _detail(layout: RunLayout, t: int, vertices: np.ndarray, step: SurfaceDetail, prior: np.ndarray | None
            ) -> tuple[np.ndarray, dict]:
    """One frame's surface detail onto its hull mesh; the vertices and the frame record's ``detail``."""
    t0 = time.perf_counter()
    hull_v, hull_f = read_mesh(layout.recon_mesh(t))
    out = step(vertices, hull_v, vertex_normals(hull_v, hull_f), prior=prior)
    moved = np.linalg.norm(out - vertices, axis=1)
    return out, {"mean_offset_m": round(float(moved.mean()), 6), "max_offset_m": round(float(moved.max()), 6),
                 "seconds": round(time.perf_counter() - t0, 4)}


def run_track_stage(run_root: str | Path, track: TrackConfig, seq: SequenceConfig, *,
                    progress: Callable | None = None, fps: float | None = None,
                    refine: RefineConfig | None = None, detail: DetailConfig | None = None,
                    bounds: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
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
        Playback rate of ``sequence.glb`` (default 25).
    bounds : ((3,), (3,)) float64, optional
        The scene's box (metres, world), support of the EM's uniform outlier component; by
        default each frame's observations' box.
    refine : RefineConfig, optional
        Silhouette refinement after each frame's EM when ``enabled`` (off by default); the
        refined motions start the next frame when ``seed_next_frame``.
    detail : DetailConfig, optional
        Per-frame surface detail onto the frame's hull when ``enabled`` (the default); the
        output meshes carry it, the next frame starts from the motions without it.

    Returns
    -------
    dict
        ``frames``: per-frame records (status ``ok``/``no_data``/``diverged``/``skipped``, sigma,
        iterations, converged, outlier fraction, energies, seconds), ``reference`` (vertex and
        face counts, patches), ``outputs``.

    Raises
    ------
    InputError
        No recon frames, or an unusable template.
    """
    layout = RunLayout(run_root)
    frames = recon_frames(layout)
    if not frames:
        raise InputError(f"{layout.root}/recon: no reconstructed frames; run `mvtrack recon` first")
    expected = list(range(frames[0], frames[-1] + 1))
    if frames != expected:
        missing = sorted(set(expected) - set(frames))
        raise InputError(f"{layout.root}/recon: frames {missing[:5]} missing; rerun `mvtrack recon`")
    ref, ref_meta = _build_reference(layout, seq, frames)
    start = ref_meta["frame"]
    tracker = Tracker(ref, track, bounds=bounds)
    refine = refine or RefineConfig()
    sil = _Silhouettes(layout) if refine.enabled else None
    detail = detail if detail is not None else DetailConfig()
    detail_step = SurfaceDetail(ref.faces, len(ref.vertices), tracker.mean_edge, config=detail) \
        if detail.enabled else None
    good = tracker.rest_motions()
    rigidity_history: list[float] = []
    records: dict[str, dict] = {}
    order = tracking_order(frames, start)
    backward_from = start - 1 if start > frames[0] else None
    start_motions = None
    held = start_held = None  # the last good frame's output vertices (detail included), held by hard frames
    carried = start_carried = None  # the last good frame's detail displacements and patch rotations
    bar = progress(order, total=len(order), desc="track") if progress else order
    for t in bar:
        key = f"{t:06d}"
        if t == backward_from:  # the backward pass starts from the reference frame's pose
            good, held, carried = start_motions, start_held, start_carried
        mesh_path = layout.track_mesh(t)
        if mesh_path.is_file() and _state_path(layout, t).is_file():
            st = load_npz(_state_path(layout, t))
            if st["status"].item() in ("ok",):
                if refine.enabled and not refine.seed_next_frame and "em_rotations" in st:
                    good = Motions(st["em_rotations"], st["em_centres"])
                else:
                    good = Motions(st["rotations"], st["centres"])
                held = st["vertices"]
                carried = (st["detail_offsets"], st["rotations"]) if "detail_offsets" in st else None
                rigidity_history.append(float(st["energy_rigidity"]))
            records[key] = {"status": "skipped", "was": str(st["status"].item())}
            if t == start:
                start_motions, start_held, start_carried = good, held, carried
            continue
        t0 = time.perf_counter()
        obs = _load_observations(layout, t)
        rec: dict = {}
        if obs is None:
            status, motions = "no_data", good
        else:
            try:
                res = tracker.track_frame(obs[0], obs[1], good)
            except EmptyResultError:
                res = None
            if res is None:
                status, motions = "no_data", good
            else:
                rec = {"sigma": float(res.sigma), "iterations": int(res.iterations),
                       "converged": bool(res.converged), "outlier_fraction": float(res.outlier_fraction),
                       "energy_data": float(np.sum(res.energy_data)),
                       "energy_rigidity": float(np.sum(res.energy_rigidity))}
                med = float(np.median(rigidity_history)) if len(rigidity_history) >= 3 else None
                if res.outlier_fraction > seq.max_outlier_fraction:
                    status, motions = "diverged", good
                    rec["reason"] = f"outlier fraction {res.outlier_fraction:.2f} > {seq.max_outlier_fraction}"
                elif med is not None and res.energy_rigidity > seq.max_rigidity_jump * max(med, 1e-12):
                    status, motions = "diverged", good
                    rec["reason"] = f"rigidity energy {res.energy_rigidity:.3g} > {seq.max_rigidity_jump} x median"
                else:
                    status, motions = "ok", res.motions
                    good = res.motions
                    rigidity_history.append(rec["energy_rigidity"])
        extra = {}
        if sil is not None:  # the EM mesh is kept beside the refined one, for the evaluation
            write_mesh(_em_mesh_path(layout, t), tracker.vertices_of(motions), ref.faces)
            extra = {"em_rotations": motions.rotations, "em_centres": motions.centres}
            if status == "ok":
                motions, rec["refine"] = _refine(sil, tracker, motions, t, refine)
                if refine.seed_next_frame:
                    good = motions
        vertices = tracker.vertices_of(motions)
        if status == "ok":
            if detail_step is not None:
                prior = None if carried is None else carry_offsets(
                    carried[0], carried[1], motions.rotations, tracker.patches.labels.astype(np.int64))
                em_vertices = vertices
                vertices, rec["detail"] = _detail(layout, t, em_vertices, detail_step, prior)
                if detail.temporal_weight > 0:  # the next frame's prior (and the resume's)
                    carried = (vertices - em_vertices, motions.rotations)
                    extra["detail_offsets"] = carried[0]
            held = vertices
        elif held is not None:
            vertices = held
        save_npz(_state_path(layout, t), rotations=motions.rotations, centres=motions.centres,
                 vertices=vertices, status=np.array(status),
                 energy_rigidity=np.array(float(np.sum(rec.get("energy_rigidity", np.nan)))), **extra)
        write_mesh(mesh_path, vertices, ref.faces)  # last: marks the frame complete
        rec.update(status=status, seconds=round(time.perf_counter() - t0, 4))
        records[key] = rec
        if t == start:
            start_motions, start_held, start_carried = good, held, carried
        if status != "ok":
            why = rec.get("reason", "no observations")
            log.warning("frame %d: %s (%s); holding the last good pose", t, status, why)
        if hasattr(bar, "set_postfix") and "sigma" in rec:
            bar.set_postfix(sigma=f"{1000 * rec['sigma']:.1f}mm", iters=rec["iterations"], status=status)
    outputs = _write_sequence(layout, tracker, frames, ref, fps=fps or 25.0)
    records = dict(sorted(records.items()))
    return {"frames": records, "outputs": outputs,
            "reference": {"vertices": len(ref.vertices), "faces": len(ref.faces),
                          "patches": tracker.n_patches, "mean_edge_m": tracker.mean_edge, **ref_meta}}


def _write_sequence(layout: RunLayout, tracker: Tracker, frames: list[int], ref: Reference, *,
                    fps: float) -> list[str]:
    """The whole-sequence files, from the per-frame states (float64, exact on resume)."""
    verts = np.stack([load_npz(_state_path(layout, t))["vertices"] for t in frames])
    d = layout.track_dir
    save_npz(d / "sequence.npz", vertices=verts.astype(np.float32), faces=ref.faces,
             patch_labels=tracker.patches.labels.astype(np.int64), frames=np.asarray(frames, dtype=np.int64))
    write_pc2(d / "sequence.pc2", verts, start_frame=float(frames[0]))
    write_glb(d / "sequence.glb", verts, ref.faces, fps=fps)
    return [str(d / n) for n in ("reference.obj", "sequence.npz", "sequence.pc2", "sequence.glb")]
