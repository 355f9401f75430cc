"""``SequenceTracker``: the per-sequence policy around the per-frame EM.

``Tracker`` fits one frame; a sequence needs more, and all of it lives here so that a Python
user reproduces what ``mvtrack track`` writes from arrays alone:

- the reference (``build_reference``: the first frame's hull decimated, the best-suited hull,
  or a template fitted to the first frame) and the tracking order (forward from the reference
  frame to the last, then backward from it to the first);
- what a frame starts from, what is carried to the next one (``SequenceState``, a small
  dataclass of arrays that round-trips through ``.npz``: a killed run resumes from the state
  saved with its last complete frame);
- the guards on a hard frame and what happens then (``FrameStatus``);
- the silhouette refinement and the per-frame surface detail of the output mesh.

Pure arrays in, arrays out: cameras, silhouettes and hull meshes are handed in by the caller.
"""

from __future__ import annotations

import dataclasses
import enum
import time
from collections.abc import Callable, Sequence

import numpy as np
from mvtrack.checks import EmptyResultError, InputError, check_positive
from mvtrack.track.anchors import Anchors
from mvtrack.track.config import TrackConfig
from mvtrack.track.deform import Motions
from mvtrack.track.detail import DetailConfig, SurfaceDetail
from mvtrack.track.em import FrameResult, Tracker
from mvtrack.track.mesh import Reference, vertex_normals
from mvtrack.track.refine import Rasterize, RefineConfig, SilhouetteCamera, refine_silhouettes

__all__ = ["FrameOutcome", "FrameStatus", "SequenceConfig", "SequenceState", "SequenceTracker",
           "Silhouettes", "build_reference", "tracking_order"]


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


class FrameStatus(str, enum.Enum):
    """What became of a frame (the value is what run.json records)."""

    OK = "ok"  #: tracked; its pose starts the next frame
    NO_DATA = "no_data"  #: no observations: the last good pose is held
    DIVERGED = "diverged"  #: the fit failed the guards: the last good pose is held


def tracking_order(frames: Sequence[int], start: int) -> list[int]:
    """Forward from ``start`` to the last frame, then backward from ``start - 1`` to the first."""
    frames = list(frames)
    i = frames.index(start)
    return frames[i:] + frames[:i][::-1]


_MAX_CANDIDATES = 60  # hulls examined by the "auto" reference choice (evenly spaced)

Mesh = tuple[np.ndarray, np.ndarray]


def build_reference(config: SequenceConfig, frames: Sequence[int], *,
                    hull: Callable[[int], Mesh | None],
                    points: Callable[[int], tuple[np.ndarray, np.ndarray]],
                    template: Mesh | None = None) -> tuple[Reference, dict]:
    """The reference mesh of a sequence and where tracking starts.

    Parameters
    ----------
    config : SequenceConfig
    frames : sequence of int
        The sequence's frame numbers, ascending.
    hull : callable
        ``hull(t)`` -> frame t's visual hull ``((N, 3) float64, (F, 3) int64)``, or None if empty.
    points : callable
        ``points(t)`` -> frame t's observations ``((M, 3), (M, 3))`` (for a template's fit).
    template : ((V, 3) float64, (F, 3) int64), optional
        The template mesh when ``config.reference`` is a path (the caller reads it).

    Returns
    -------
    reference : Reference
    record : dict
        ``frame`` (where tracking starts) and how the reference was chosen.

    Raises
    ------
    InputError
        Every hull empty; ValueError from an unusable template.
    """
    from mvtrack.track.reference import choose_reference_frame, reference_from_mesh, template_reference

    frames = list(frames)
    if config.reference not in ("auto", "frame0"):
        if template is None:
            raise ValueError(f"reference {config.reference!r}: a template mesh is needed")
        pts, nrm = points(frames[0])
        return template_reference(template[0], template[1], pts, nrm), {"frame": frames[0]}
    hulls: dict[int, Mesh] = {}

    def get(t: int) -> Mesh | None:
        if t not in hulls:
            hulls[t] = hull(t)
        return hulls[t]

    if config.reference == "auto":
        with_mesh = [t for t in frames if get(t) is not None]
        if not with_mesh:
            raise InputError("every frame's visual hull is empty; nothing to track")
        step = max(1, -(-len(with_mesh) // _MAX_CANDIDATES))
        cand = with_mesh[::step]
        i, stats = choose_reference_frame([get(t) for t in cand])
        k = cand[i]
        meta = {"frame": k, "candidates": len(cand), "handles": stats[i].handles,
                "components": stats[i].components, "volume_m3": stats[i].volume}
    else:
        k = next((t for t in frames if get(t) is not None), None)
        if k is None:
            raise InputError("every frame's visual hull is empty; nothing to track")
        meta = {"frame": k}
    v, f = get(k)
    return reference_from_mesh(v, f, target_vertices=config.reference_vertices), meta


@dataclasses.dataclass(frozen=True)
class Silhouettes:
    """One frame's input silhouettes for the refinement.

    Attributes
    ----------
    cameras : sequence of C SilhouetteCamera
    masks : sequence of C (H, W) bool
    rasterize : callable
        ``rasterize(camera, vertices, faces) -> (H, W) int64`` face index per pixel, -1 where none.
    """

    cameras: Sequence[SilhouetteCamera]
    masks: Sequence[np.ndarray]
    rasterize: Rasterize


def _opt(a: np.ndarray | None, shape: tuple) -> np.ndarray:
    return np.zeros((0,) + shape[1:]) if a is None else a


@dataclasses.dataclass
class SequenceState:
    """What is carried from frame to frame (saved with every frame; a resumed run loads it).

    Attributes
    ----------
    rotations, centres : (P, 3, 3), (P, 3) float64
        The motions the next frame starts from (the last good frame's).
    held : (V, 3) float64 or None
        The last good frame's output vertices, written for a frame that holds.
    rigidity : (n,) float64
        Rigidity energies (square metres) of the good frames so far.
    start : SequenceState or None
        The state after the reference frame (the backward pass starts from it).
    """

    rotations: np.ndarray
    centres: np.ndarray
    held: np.ndarray | None = None
    rigidity: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    start: SequenceState | None = None

    @property
    def motions(self) -> Motions:
        return Motions(self.rotations, self.centres)

    def copy(self) -> SequenceState:
        return SequenceState(self.rotations.copy(), self.centres.copy(),
                             None if self.held is None else self.held.copy(), self.rigidity.copy(),
                             None if self.start is None else self.start.copy())

    def to_arrays(self, prefix: str = "state_") -> dict[str, np.ndarray]:
        """Flat arrays for ``np.savez`` (no pickled objects); ``from_arrays`` reads them back."""
        out = {f"{prefix}rotations": self.rotations, f"{prefix}centres": self.centres,
               f"{prefix}held": _opt(self.held, (0, 3)), f"{prefix}rigidity": self.rigidity}
        if self.start is not None:
            out.update(self.start.to_arrays(prefix + "start_"))
        return out

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "state_") -> SequenceState:
        """The state saved by ``to_arrays`` (a mapping such as a loaded ``.npz``)."""
        held = np.asarray(arrays[f"{prefix}held"], dtype=np.float64)
        start = cls.from_arrays(arrays, prefix + "start_") if f"{prefix}start_rotations" in arrays else None
        return cls(np.asarray(arrays[f"{prefix}rotations"], dtype=np.float64),
                   np.asarray(arrays[f"{prefix}centres"], dtype=np.float64),
                   held if len(held) else None,
                   np.asarray(arrays[f"{prefix}rigidity"], dtype=np.float64), start)


@dataclasses.dataclass(frozen=True)
class FrameOutcome:
    """One tracked frame.

    Attributes
    ----------
    frame : int
    status : FrameStatus
    vertices : (V, 3) float64
        The output mesh (refined, with the surface detail; the held pose for a hard frame).
    motions : Motions
        The frame's patch motions (refined, or the EM's, or the held ones).
    em_motions : Motions
        The EM's motions before refinement (equal to ``motions`` without refinement).
    em : FrameResult or None
        The EM's result (None without observations).
    record : dict
        JSON-ready statistics for run.json (sigma, iterations, energies, refine, detail, reason).
    """

    frame: int
    status: FrameStatus
    vertices: np.ndarray
    motions: Motions
    em_motions: Motions
    em: FrameResult | None
    record: dict

    @property
    def energy_rigidity(self) -> float:
        return float(self.em.energy_rigidity) if self.em is not None else float("nan")


def _stats(errors: np.ndarray) -> dict:
    """Median and max over cameras of per-camera silhouette errors (NaN: empty input mask)."""
    return {"median": float(np.nanmedian(errors)), "max": float(np.nanmax(errors))}


class SequenceTracker:
    """Tracks one reference through a sequence, frame by frame, in ``order``.

    Parameters
    ----------
    reference : Reference
    frames : sequence of int
        Every frame number of the sequence, ascending.
    start : int
        The reference frame (tracking starts there; ``build_reference`` says which).
    track, sequence, refine, detail : configs, optional
        The EM, the sequence policy, the silhouette refinement (off by default) and the surface
        detail (on by default).
    bounds : ((3,), (3,)) float64, optional
        The scene's box, support of the EM's outlier component (see ``Tracker``).

    Attributes
    ----------
    tracker : Tracker
        The per-frame EM (patches, blending, solver).
    order : list of int
        The order frames are given to ``step``.
    state : SequenceState
        Replace it by a saved one to resume.
    """

    def __init__(self, reference: Reference, frames: Sequence[int], *, start: int | None = None,
                 track: TrackConfig | None = None, sequence: SequenceConfig | None = None,
                 refine: RefineConfig | None = None, detail: DetailConfig | None = None,
                 bounds: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        frames = list(frames)
        if not frames:
            raise ValueError("frames: expected at least one frame")
        start = frames[0] if start is None else start
        if start not in frames:
            raise ValueError(f"start: frame {start} is not one of the sequence's frames")
        self.frames, self.start = frames, start
        self.sequence = sequence or SequenceConfig()
        self.refine = refine or RefineConfig()
        self.detail = detail if detail is not None else DetailConfig()
        self.tracker = Tracker(reference, track, bounds=bounds)
        self.reference = reference
        self.order = tracking_order(frames, start)
        self._backward_from = start - 1 if start > frames[0] else None
        self._detail = SurfaceDetail(reference.faces, len(reference.vertices), self.tracker.mean_edge,
                                     config=self.detail) if self.detail.enabled else None
        self.state = SequenceState(*self._rest())

    def _rest(self) -> tuple[np.ndarray, np.ndarray]:
        m = self.tracker.rest_motions()
        return m.rotations, m.centres

    @property
    def needs_silhouettes(self) -> bool:
        """True when ``step`` wants the frame's ``silhouettes`` (refinement on)."""
        return self.refine.enabled

    @property
    def needs_hull(self) -> bool:
        """True when ``step`` wants the frame's ``hull`` mesh (surface detail on)."""
        return self._detail is not None

    def step(self, points: np.ndarray | None, normals: np.ndarray | None, *, frame: int,
             hull: Mesh | None = None, silhouettes: Silhouettes | None = None,
             anchors: Anchors | None = None) -> FrameOutcome:
        """Track the next frame of ``order``.

        Parameters
        ----------
        points, normals : (M, 3) float64 or None
            The frame's observed points and outward normals (world, metres); None or empty:
            no observations.
        frame : int
            The frame number (``order`` gives the sequence).
        hull : ((N, 3) float64, (F, 3) int64), optional
            The frame's visual hull mesh, target of the surface detail (``needs_hull``).
        silhouettes : Silhouettes, optional
            The frame's cameras and input masks (``needs_silhouettes``).
        anchors : Anchors, optional
            Appearance anchors of this frame (``track.anchors``; used when ``appearance_weight``
            > 0), their origins at ``tracker.own_predictions(state.motions)``.

        Returns
        -------
        FrameOutcome
        """
        if frame not in self.frames:
            raise ValueError(f"frame: {frame} is not one of the sequence's frames")
        if frame == self._backward_from:  # the backward pass starts from the reference frame's pose
            st = self.state.start
            self.state = SequenceState(st.rotations, st.centres, st.held, self.state.rigidity, st)
        st = self.state
        good = st.motions
        res = None
        rec: dict = {}
        if points is None or len(points) == 0:
            status, motions = FrameStatus.NO_DATA, good
        else:
            try:
                res = self.tracker.track_frame(points, normals, good, anchors=anchors)
            except EmptyResultError:
                res = None
            if res is None:
                status, motions = FrameStatus.NO_DATA, good
            else:
                status, motions, reason = self._judge(res)
                rec = {"sigma": float(res.sigma), "iterations": int(res.iterations),
                       "converged": bool(res.converged), "outlier_fraction": float(res.outlier_fraction),
                       "energy_data": float(np.sum(res.energy_data)),
                       "energy_rigidity": float(np.sum(res.energy_rigidity))}
                if reason:
                    rec["reason"] = reason
        em_motions = motions
        next_motions = motions if status is FrameStatus.OK else good
        if status is FrameStatus.OK and self.refine.enabled:
            if silhouettes is None:
                raise ValueError("silhouettes: refinement is on; the frame's cameras and masks are needed")
            motions, rec["refine"] = self._refine(motions, silhouettes)
            if self.refine.seed_next_frame:
                next_motions = motions
        vertices = self.tracker.vertices_of(motions)
        held = st.held
        if status is FrameStatus.OK:
            if self._detail is not None:
                if hull is None:
                    raise ValueError("hull: the surface detail is on; the frame's hull mesh is needed")
                vertices, rec["detail"] = self._surface_detail(vertices, hull)
            held = vertices
        elif held is not None:
            vertices = held
        rigidity = st.rigidity
        if status is FrameStatus.OK:
            rigidity = np.append(rigidity, rec["energy_rigidity"])
        self.state = SequenceState(next_motions.rotations, next_motions.centres, held, rigidity, st.start)
        if frame == self.start:
            self.state.start = SequenceState(self.state.rotations, self.state.centres, self.state.held,
                                             np.zeros(0))
        return FrameOutcome(frame, status, vertices, motions, em_motions, res, rec)

    def _judge(self, res: FrameResult) -> tuple[FrameStatus, Motions, str]:
        seq, good = self.sequence, self.state.motions
        hist = self.state.rigidity
        med = float(np.median(hist)) if len(hist) >= 3 else None
        if res.outlier_fraction > seq.max_outlier_fraction:
            return (FrameStatus.DIVERGED, good,
                    f"outlier fraction {res.outlier_fraction:.2f} > {seq.max_outlier_fraction}")
        if med is not None and res.energy_rigidity > seq.max_rigidity_jump * max(med, 1e-12):
            return (FrameStatus.DIVERGED, good,
                    f"rigidity energy {res.energy_rigidity:.3g} > {seq.max_rigidity_jump} x median")
        return FrameStatus.OK, res.motions, ""

    def _refine(self, motions: Motions, sil: Silhouettes) -> tuple[Motions, dict]:
        t0 = time.perf_counter()
        res = refine_silhouettes(self.tracker, motions, sil.cameras, sil.masks, rasterize=sil.rasterize,
                                 config=self.refine)
        names = [getattr(c, "name", str(i)) for i, c in enumerate(sil.cameras)]
        rec = {"silhouette_error_before": _stats(res.error_before),
               "silhouette_error_after": _stats(res.error_after),
               "camera_weights": {n: round(float(w), 4) for n, w in zip(names, res.camera_weights)},
               "mask_noise_px": {n: round(float(w), 4) for n, w in zip(names, res.mask_noise)},
               "iterations": res.iterations, "accepted": res.accepted,
               "seconds": round(time.perf_counter() - t0, 4)}
        return res.motions, rec

    def _surface_detail(self, vertices: np.ndarray, hull: Mesh) -> tuple[np.ndarray, dict]:
        t0 = time.perf_counter()
        hull_v, hull_f = hull
        out = self._detail(vertices, hull_v, vertex_normals(hull_v, hull_f))
        moved = np.linalg.norm(out - vertices, axis=1)
        return out, {"mean_offset_m": round(float(moved.mean()), 6), "max_offset_m": round(float(moved.max()), 6),
                     "seconds": round(time.perf_counter() - t0, 4)}
