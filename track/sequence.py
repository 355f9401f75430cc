"""``SequenceTracker``: the per-sequence policy around the per-frame EM.

``Tracker`` fits one frame; a sequence needs more, and all of it lives here so that a Python
user reproduces what ``mvtrack track`` writes from arrays alone:

- the reference (``build_reference``: the first frame's hull decimated, the best-suited hull,
  or a template fitted to the first frame; a hull carved by a first tracking pass,
  ``track.carving``) and the tracking order (forward from the reference
  frame to the last, then backward from it to the first);
- what a frame starts from, what is carried to the next one (``SequenceState``, a small
  dataclass of arrays that round-trips through ``.npz``: a killed run resumes from the state
  saved with its last complete frame);
- the motion prediction each frame may start from, the coarse patch level solved first, the
  test that tells a diverged fit from a large legitimate deformation, and the recovery of a
  hard frame before its pose is held (``FrameStatus``);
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
from mvtrack.geometry import (
    axis_angle_from_rotations,
    rigid_fits,
    rotations_from_axis_angle,
    vertex_normals,
)
from mvtrack.track._kdtree import KDTree, in_halves
from mvtrack.track.anchors import Anchors
from mvtrack.track.config import TrackConfig
from mvtrack.track.deform import Motions
from mvtrack.track.detail import DetailConfig, SurfaceDetail
from mvtrack.track.em import FrameResult, Tracker
from mvtrack.track.mesh import Reference
from mvtrack.track.refine import Rasterize, RefineConfig, SilhouetteCamera, refine_silhouettes
from mvtrack.track.temporal import smooth_by_speed
from threadpoolctl import threadpool_limits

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
    reference_carving : bool
        Carve a hull reference by a first tracking pass before tracking (``build_reference``,
        ``track.carving``): where the reference's tracked vertices lie outside other frames'
        hulls, its phantom volume is moved inward. Costs one more EM pass over the sequence
        (no surface detail); off for a template reference, which has no phantom volume.
    max_outlier_fraction : float
        A fit whose mean outlier posterior exceeds this is a failed fit whatever the recent
        frames did (the relative test of a hard frame is in ``SequenceTracker``).
    temporal_smoothing : float
        Standard deviation, in seconds, of the Gaussian window of the local quadratic that
        smooths the output vertices over time once the sequence is tracked: along the surface
        (half of it along the normals; ``SequenceTracker.smoothed``, ``track.temporal``).
        0.1 s is 2.5 frames at 25 fps; seconds, not frames, because the motion a window may
        average over is a matter of time (at 12.5 fps 2 frames cut the arms' swing). The window
        shrinks for a fast vertex (halved at 2 m/s). 0 keeps each frame's own result.
    """

    reference: str = "frame0"
    reference_vertices: int = 5000
    reference_carving: bool = True
    max_outlier_fraction: float = 0.6
    temporal_smoothing: float = 0.1

    def __post_init__(self) -> None:
        if not isinstance(self.reference, str) or not self.reference:
            raise ValueError(f"reference: expected 'auto', 'frame0' or a mesh path, got {self.reference!r}")
        if isinstance(self.reference_vertices, bool) or not isinstance(self.reference_vertices, int) \
                or self.reference_vertices < 100:
            raise ValueError(f"reference_vertices: expected an integer >= 100, got {self.reference_vertices!r}")
        if not isinstance(self.reference_carving, bool):
            raise ValueError(f"reference_carving: expected true or false, got {self.reference_carving!r}")
        check_positive(self.max_outlier_fraction, "max_outlier_fraction")
        check_positive(self.temporal_smoothing, "temporal_smoothing", allow_zero=True)


class FrameStatus(str, enum.Enum):
    """What became of a frame (the value is what run.json records)."""

    OK = "ok"  #: tracked (perhaps after a recovery); its pose starts the next frame
    NO_DATA = "no_data"  #: no observations: the last good pose is held
    DIVERGED = "diverged"  #: every recovery attempt failed the test: the last good pose is held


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
                    template: Mesh | None = None, track: TrackConfig | None = None,
                    bounds: tuple[np.ndarray, np.ndarray] | None = None,
                    progress: Callable | None = None) -> tuple[Reference, dict]:
    """The reference mesh of a sequence and where tracking starts.

    A hull reference is carved by a first pass when ``config.reference_carving``
    (``track.carving.ReferenceCarver``: the EM alone over every frame, ``points(t)`` loaded once
    more per frame).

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
    track : TrackConfig, optional
        The EM of the carving's first pass (the sequence's).
    bounds : ((3,), (3,)) float64, optional
        The scene's box, for the first pass (``Tracker``).
    progress : callable, optional
        ``progress(iterable, total=, desc=)`` for the first pass's frames.

    Returns
    -------
    reference : Reference
    record : dict
        ``frame`` (where tracking starts), how the reference was chosen and, when carved,
        ``carving`` (``ReferenceCarver.carved``'s record and the first pass's CPU seconds).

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
    ref = reference_from_mesh(v, f, target_vertices=config.reference_vertices)
    if config.reference_carving and len(frames) > 1:
        ref, meta["carving"] = _carved(ref, frames, k, points, config, track, bounds, progress)
    return ref, meta


def _carved(ref: Reference, frames: list[int], start: int, points, config: SequenceConfig,
            track: TrackConfig | None, bounds, progress) -> tuple[Reference, dict]:
    """``build_reference``'s carving: the first pass, then ``ReferenceCarver.carved``."""
    from mvtrack.track.carving import ReferenceCarver

    c0 = time.process_time()
    carver = ReferenceCarver(ref, frames, start=start, track=track, sequence=config, bounds=bounds)
    rows = {}
    for t in progress(carver.order, total=len(carver.order), desc="carve") if progress else carver.order:
        pts, nrm = points(t)
        rows[t] = carver.step(pts, nrm, frame=t)
    carved, rec = carver.carved(np.stack([rows[t] for t in frames]))
    rec["cpu_s"] = round(time.process_time() - c0, 2)
    return carved, rec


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


# The hard-frame test and the recovery (docs/tracking.md, "Real motion"). Constants, not
# options: one setting serves every sequence benchmarked.
_WINDOW = 10  # accepted frames the test compares a fit with
_OUTLIER_RISE = 0.10  # hard: outlier share above the recent level by more than this ...
_SUPPORT_RISE = 0.05  # ... or share of unsupported patches above it by this (level: the window's
# median, or the last accepted frame's share if higher; SequenceTracker._hard)
_SUPPORT_REACH = 2.0  # meanEdge: a vertex is supported when an observation lies this close
_PREDICTION_DAMPING = 0.7  # of the constant-velocity extrapolation, per frame
_COARSE_SIZE = 2  # the coarse level's patch radius in multiples of S (about 1/4 of the patches)
_COARSE_SIGMA0 = 2.0  # its sigma0 in multiples of the fine sigma0 (a reach of 8 meanEdge)
_RECOVERY_SIGMA0 = 2.5  # the "larger sigma0" attempt, in multiples of sigma0
_STALE = 2  # after this many held frames the window no longer tells what is normal
_DETAIL_BLEND = 0.5  # weight of the new frame's surface detail against the carried one
_NORMAL_SMOOTHING = 0.5  # the temporal smoothing's sigma along the normals, in multiples of the
# tangential one: the silhouettes fix the normal part frame by frame (bench/bench_temporal.py)
_SMOOTHING_SPEED = 2.0  # m/s: a vertex this fast gets half the window (a galloping leg: a fifth)
# The appearance anchors refine the geometry-only fit and never overrule the hulls
# (SequenceTracker._anchored; docs/tracking.md, "The anchors on a leash"):
_ANCHOR_LEASH = 2.0  # meanEdge: a row whose target the geometry-only pose misses by more is dropped
_ANCHOR_MARGIN = 0.02  # the anchored fit is kept unless its outlier + unsupported share is this higher

# ablation names for the benchmark (bench/bench_realmotion.py); not product options
PARTS = ("prediction", "coarse_to_fine", "recovery", "smooth_detail", "temporal_smoothing")


# ``SequenceTracker.anchors``' result: the frame's rows asked at its geometry-only fit
AnchorRows = Callable[[np.ndarray, np.ndarray], "Anchors | None"]


def _anchors_of(rows: dict | None) -> Anchors | None:
    return None if rows is None else Anchors(**rows)


def _opt(a: np.ndarray | None, shape: tuple) -> np.ndarray:
    return np.zeros((0,) + shape[1:]) if a is None else a


@dataclasses.dataclass
class SequenceState:
    """What is carried from frame to frame (saved with every frame; a resumed run loads it).

    Attributes
    ----------
    rotations, centres : (P, 3, 3), (P, 3) float64
        The motions of the last good frame (the next frame starts from them or from the
        prediction).
    prev_rotations, prev_centres : (P, 3, 3), (P, 3) float64 or None
        The good frame before it (the motion prediction's velocity), None at the start.
    steps : int
        Frames between those two good frames (the velocity is per frame).
    held_run : int
        Consecutive frames just before the next one that held the pose (no data or failed).
    held : (V, 3) float64 or None
        The last good frame's output vertices, written for a frame that holds.
    window : (n, 2) float64
        Outlier share and unsupported-patch share of the last accepted frames (n <= 10).
    detail : (V, 3) float64 or None
        The smoothed surface-detail displacements in each vertex's own patch frame
        (R_k^T d), carried to the next frame.
    start : SequenceState or None
        The state after the reference frame (the backward pass starts from it).
    """

    rotations: np.ndarray
    centres: np.ndarray
    prev_rotations: np.ndarray | None = None
    prev_centres: np.ndarray | None = None
    steps: int = 1
    held_run: int = 0
    held: np.ndarray | None = None
    window: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    detail: np.ndarray | None = None
    start: SequenceState | None = None

    @property
    def motions(self) -> Motions:
        return Motions(self.rotations, self.centres)

    def to_arrays(self, prefix: str = "state_") -> dict[str, np.ndarray]:
        """Flat arrays for ``np.savez`` (no pickled objects); ``from_arrays`` reads them back."""
        out = {f"{prefix}rotations": self.rotations, f"{prefix}centres": self.centres,
               f"{prefix}prev_rotations": _opt(self.prev_rotations, (0, 3, 3)),
               f"{prefix}prev_centres": _opt(self.prev_centres, (0, 3)),
               f"{prefix}counts": np.array([self.steps, self.held_run], dtype=np.int64),
               f"{prefix}held": _opt(self.held, (0, 3)), f"{prefix}window": self.window,
               f"{prefix}detail": _opt(self.detail, (0, 3))}
        if self.start is not None:
            out.update(self.start.to_arrays(prefix + "start_"))
        return out

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "state_") -> SequenceState:
        """The state saved by ``to_arrays`` (a mapping such as a loaded ``.npz``)."""
        def get(name):
            a = np.asarray(arrays[prefix + name], dtype=np.float64)
            return a if len(a) else None

        start = cls.from_arrays(arrays, prefix + "start_") if f"{prefix}start_rotations" in arrays else None
        steps, held_run = (int(x) for x in np.asarray(arrays[f"{prefix}counts"]))
        return cls(get("rotations"), get("centres"), get("prev_rotations"), get("prev_centres"), steps,
                   held_run, get("held"), np.asarray(arrays[f"{prefix}window"], dtype=np.float64).reshape(-1, 2),
                   get("detail"), start)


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
        The accepted EM result (None without observations).
    record : dict
        JSON-ready statistics for run.json: sigma, iterations, energies, ``unsupported`` (share
        of patches without data), ``start`` (``previous`` or ``prediction``), ``recovery``
        (the attempts of a hard frame), ``reason`` (why a frame was hard), refine, detail.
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


@dataclasses.dataclass(frozen=True)
class _Begun:
    """A frame after ``SequenceTracker._begin``: its outcome with the EM (or held) vertices, the
    state it committed, the hull its surface detail still needs (None: no detail to apply) and
    the detail carried from the frame before."""

    outcome: FrameOutcome
    state: SequenceState
    hull: Mesh | None
    carried: np.ndarray | None


def _stats(errors: np.ndarray) -> dict:
    """Median and max over cameras of per-camera silhouette errors (NaN: empty input mask)."""
    return {"median": float(np.nanmedian(errors)), "max": float(np.nanmax(errors))}


class SequenceTracker:
    """Tracks one reference through a sequence, frame by frame, in ``order``.

    Per frame (docs/tracking.md, "Real motion"):

    1. **Start**: the last good pose, or a damped constant-velocity prediction of every patch's
       motion (rotation by ``0.7 x`` the axis-angle of R(t-1) R(t-2)^T per frame, centre likewise),
       whichever lies closer to the observations.
    2. **Coarse to fine**, in the recovery only: the EM on a coarse patch level (patch radius
       2 S, about a quarter of the patches, sigma0 doubled) moves the start; each fine patch
       takes the rigid motion of its vertices under that coarse step, then the fine EM runs
       (on every frame it cost the crane 10% more error and 2x the jitter: docs/tracking.md).
    3. **Test**: a fit is hard when its outlier share or its share of patches without data
       nearby (no observation within 2 meanEdge of most of its vertices) rises above the
       median of the last 10 accepted frames (or the last one's share, if higher) by 0.10 or
       0.05, or its outlier share exceeds
       ``max_outlier_fraction``. A large deformation that the fit follows keeps both low; a
       fit that lost a limb does not. After two held frames the window is stale and only the
       absolute bound applies.
    4. **Recovery** of a hard frame: the other start, the coarse level first, a larger sigma0
       (2.5x), and a re-fit from the reference placed on the observations' centroid (coarse to
       fine), until one passes; that attempt is kept. When none passes the frame holds the
       last good pose (``DIVERGED``). Every hard frame runs the recovery, so no frame starts
       from a held pose without one.
    5. **Appearance anchors**, when ``step`` is handed them (``appearance_weight`` > 0): an
       anchored EM refines the accepted geometry-only fit, without the rows that fit misses by
       more than 2 meanEdge, and is kept unless it explains the data worse (``_anchored``).

    Once every frame is tracked, ``smoothed`` gives the sequence's output: the frames' vertices
    smoothed in time (``SequenceConfig.temporal_smoothing``; the track stage writes these).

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
    ablate : iterable of str, optional
        Parts switched off for the benchmark's ablation rows (``PARTS``); not a product option.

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
                 bounds: tuple[np.ndarray, np.ndarray] | None = None, ablate=()) -> None:
        frames = list(frames)
        if not frames:
            raise ValueError("frames: expected at least one frame")
        start = frames[0] if start is None else start
        if start not in frames:
            raise ValueError(f"start: frame {start} is not one of the sequence's frames")
        self.ablate = frozenset(ablate)
        if self.ablate - set(PARTS):
            raise ValueError(f"ablate: unknown parts {sorted(self.ablate - set(PARTS))}; choose from {PARTS}")
        self.frames, self.start = frames, start
        self.sequence = sequence or SequenceConfig()
        self.refine = refine or RefineConfig()
        self.detail = detail if detail is not None else DetailConfig()
        track = track or TrackConfig()
        self.tracker = Tracker(reference, track, bounds=bounds)
        self.coarse = None
        if "coarse_to_fine" not in self.ablate:
            self.coarse = Tracker(reference, dataclasses.replace(track, patch_size=_COARSE_SIZE * track.patch_size),
                                  bounds=bounds)
        self.reference = reference
        self.order = tracking_order(frames, start)
        self._backward_from = start - 1 if start > frames[0] else None
        self._detail = SurfaceDetail(reference.faces, len(reference.vertices), self.tracker.mean_edge,
                                     config=self.detail) if self.detail.enabled else None
        rest = self.tracker.rest_motions()
        self.state = SequenceState(rest.rotations, rest.centres)

    @property
    def needs_silhouettes(self) -> bool:
        """True when ``step`` wants the frame's ``silhouettes`` (refinement on)."""
        return self.refine.enabled

    @property
    def needs_hull(self) -> bool:
        """True when ``step`` wants the frame's ``hull`` mesh (surface detail on)."""
        return self._detail is not None

    def anchors(self, source, frame: int) -> AnchorRows:
        """The appearance anchors of ``frame``, measured at its geometry-only fit when ``step``
        asks: ``step`` hands ``source`` that fit's mesh, so the flow only has to find how far
        the material points slid along the surface, and the rows do not wait for the previous
        frame's output (its surface detail overlaps this frame's fit, ``track.pipeline``).

        Parameters
        ----------
        source : recon.synthflow.SynthFlowAnchorSource
            What ``recon.synthflow.anchor_source`` returns, or any object with ``rows(frame,
            vertices, origin) -> dict`` of ``Anchors`` fields. With ``n_cameras`` (C) it must
            also take ``cameras=range(i, j)`` (those cameras' rows, in camera order): within
            the track stage's pipeline the two halves are measured side by side.
        frame : int

        Returns
        -------
        callable
            For ``step(anchors=)``: ``rows(vertices, origin) -> Anchors``, given the frame's
            geometry-only fit (its (V, 3) mesh and own-patch predictions).
        """
        n = getattr(source, "n_cameras", 0)

        def rows(vertices: np.ndarray, origin: np.ndarray) -> Anchors | None:
            if n < 2:
                return _anchors_of(source.rows(frame, vertices, origin))
            # a camera's rows do not depend on the others': the second half of the cameras to
            # the pipeline's helper thread when it is idle (the same rows, track._kdtree)
            parts = in_halves(lambda i, j: source.rows(frame, vertices, origin, cameras=range(i, j)), n, min_n=2)
            if len(parts) == 1:
                return _anchors_of(parts[0])
            return _anchors_of({k: np.concatenate([p[k] for p in parts]) for k in parts[0]})
        return rows

    def step(self, points: np.ndarray | None, normals: np.ndarray | None, *, frame: int,
             hull: Mesh | None = None, silhouettes: Silhouettes | None = None,
             anchors: Anchors | AnchorRows | None = None) -> FrameOutcome:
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
        anchors : Anchors or callable, optional
            Appearance anchors of this frame (``track.anchors``; used when ``appearance_weight``
            > 0): rows with their origins at ``tracker.own_predictions(state.motions)``, or
            ``anchors(source, frame)``'s callable, asked for the rows once the
            geometry-only fit is done (``record["appearance"]``: rows and seconds; not asked
            on a hard frame). They refine the frame's geometry-only fit: its rows more than
            two mean edges from that pose are dropped, and the anchored fit is kept only if it
            explains the data as well (``record["anchors"]``: rows kept, dropped, the anchored
            fit's ``unsupported`` share, ``rejected``; the record's ``unsupported`` is the
            geometry-only fit's).

        Returns
        -------
        FrameOutcome
        """
        if frame not in self.frames:
            raise ValueError(f"frame: {frame} is not one of the sequence's frames")
        # One BLAS thread: the step's linear algebra is vectors of ~15k entries and 3x3 or 6x6
        # blocks, where OpenBLAS's threads only spin (the track step took 1.76 CPU s per crane
        # frame with them, 0.79 without, the same result to the bit: docs/tracking.md)
        with threadpool_limits(limits=1, user_api="blas"):
            return self._finish(self._begin(points, normals, frame, hull, silhouettes, anchors))

    # -- a step in two parts: ``_begin`` (the fit; commits the state) and ``_finish`` (the
    # surface detail of the output mesh). The next frame's fit reads nothing ``_finish`` writes,
    # so ``track.pipeline`` runs frame t's ``_finish`` in a worker thread during frame t+1's fit
    # and calls ``wait`` (joining it) before frame t+1 commits its state.

    def _begin(self, points, normals, frame: int, hull: Mesh | None, silhouettes: Silhouettes | None,
               anchors: Anchors | AnchorRows | None, wait: Callable[[], None] | None = None) -> _Begun:
        if frame == self._backward_from:  # the backward pass starts from the reference frame's pose
            self.state = dataclasses.replace(self.state.start, start=self.state.start)
        st = self.state
        good = st.motions
        res = None
        rec: dict = {}
        status = FrameStatus.NO_DATA
        if points is not None and len(points):
            try:
                res, quality, rec = self._fit(points, normals, anchors)
            except EmptyResultError:
                res = None
            if res is not None:
                status = FrameStatus.DIVERGED if rec.get("reason") else FrameStatus.OK
                rec.update(sigma=float(res.sigma), iterations=int(res.iterations), converged=bool(res.converged),
                           outlier_fraction=float(res.outlier_fraction), energy_data=float(res.energy_data),
                           energy_rigidity=float(res.energy_rigidity), unsupported=round(float(quality[1]), 4))
        ok = status is FrameStatus.OK
        motions = res.motions if ok else good
        em_motions, next_motions = motions, motions
        if ok and self.refine.enabled:
            if silhouettes is None:
                raise ValueError("silhouettes: refinement is on; the frame's cameras and masks are needed")
            motions, rec["refine"] = self._refine(motions, silhouettes)
            if self.refine.seed_next_frame:
                next_motions = motions
        with_detail = ok and self._detail is not None
        if with_detail and hull is None:
            raise ValueError("hull: the surface detail is on; the frame's hull mesh is needed")
        vertices = self.tracker.vertices_of(motions)
        if wait is not None:
            wait()  # the previous frame's _finish: its held vertices and detail complete the state
            if frame == self._backward_from:  # the same start, now complete
                self.state = dataclasses.replace(self.state.start, start=self.state.start)
            st = self.state
        if ok:
            window = np.concatenate([st.window, [quality]])[-_WINDOW:]
            # held (the output vertices) and detail: filled in by _finish when the detail is on
            self.state = SequenceState(next_motions.rotations, next_motions.centres, st.rotations, st.centres,
                                       st.held_run + 1, 0, None if with_detail else vertices, window, None,
                                       st.start)
        else:
            if st.held is not None:
                vertices = st.held
            self.state = dataclasses.replace(st, held_run=st.held_run + 1)
        if frame == self.start:
            self.state.start = dataclasses.replace(self.state, start=None)
        out = FrameOutcome(frame, status, vertices, motions, em_motions, res if ok else None, rec)
        return _Begun(out, self.state, hull if with_detail else None, st.detail)

    def _finish(self, begun: _Begun) -> FrameOutcome:
        """The frame's output mesh (with the surface detail, when on); completes its state."""
        out = begun.outcome
        if begun.hull is None:
            return out
        detailed, out.record["detail"] = self._surface_detail(out.vertices, begun.hull)
        vertices, detail = self._smooth_detail(out.vertices, detailed, out.motions, begun.carried)
        for s in (begun.state, begun.state.start if out.frame == self.start else None):
            if s is not None:
                s.held, s.detail = vertices, detail
        return dataclasses.replace(out, vertices=vertices)

    def smoothed(self, vertices: np.ndarray, statuses: Sequence[FrameStatus | str], *, fps: float) -> np.ndarray:
        """The sequence's final output: every frame's ``FrameOutcome.vertices``, stacked in
        frame order (``frames``, not ``order``), smoothed in time by
        ``sequence.temporal_smoothing`` over the frames tracked ``ok``, along the surface, and with
        half that sigma along the normals (the silhouettes fix the normal part frame by frame),
        the window shrinking where a vertex moves fast (halved at 2 m/s;
        ``track.temporal.smooth_by_speed``); a held frame keeps the held pose and stays out of
        its neighbours' windows.

        Parameters
        ----------
        vertices : (T, V, 3) float64
            ``FrameOutcome.vertices`` of all T frames, in frame order.
        statuses : sequence of T FrameStatus (or their values)
            ``FrameOutcome.status`` of those frames.
        fps : float
            The sequence's frame rate (``temporal_smoothing`` is in seconds).

        Returns
        -------
        (T, V, 3) float64
        """
        if len(vertices) != len(self.frames) or len(statuses) != len(self.frames):
            raise ValueError(f"vertices, statuses: expected {len(self.frames)} frames (the sequence's), "
                             f"got {len(vertices)} and {len(statuses)}")
        ok = np.array([FrameStatus(s) is FrameStatus.OK for s in statuses])
        if "temporal_smoothing" in self.ablate:
            return np.array(vertices, dtype=np.float64)
        check_positive(fps, "fps")
        return smooth_by_speed(vertices, self.reference.faces, self.sequence.temporal_smoothing * fps,
                               speed_scale=_SMOOTHING_SPEED / fps, normal_share=_NORMAL_SMOOTHING, valid=ok)

    # -- one frame's fit: start, coarse to fine, test, recovery ------------------------------

    def _prediction(self) -> Motions | None:
        st = self.state
        if "prediction" in self.ablate or st.prev_rotations is None:
            return None
        ahead = _PREDICTION_DAMPING * (st.held_run + 1) / st.steps  # frames to extrapolate, damped
        w = axis_angle_from_rotations(st.rotations @ st.prev_rotations.transpose(0, 2, 1))
        rot = rotations_from_axis_angle(ahead * w) @ st.rotations
        return Motions(rot, st.centres + ahead * (st.centres - st.prev_centres))

    def _distance_score(self, motions: Motions, tree: KDTree, points: np.ndarray) -> float:
        """Symmetric mean distance (truncated at sigma0) between a pose and the observations."""
        cap = self.tracker.config.sigma0 * self.tracker.mean_edge
        v = self.tracker.vertices_of(motions)
        d_v, _ = tree.query(v, distance_upper_bound=cap, workers=-1)
        d_p, _ = KDTree(v).query(points, distance_upper_bound=cap, workers=-1)
        return float(np.minimum(d_v, cap).mean() + np.minimum(d_p, cap).mean())

    def _quality(self, res: FrameResult, tree: KDTree) -> tuple[float, float]:
        """What the hard-frame test and the anchors' fallback judge a fit by: its outlier share
        and its share of patches without data."""
        return float(res.outlier_fraction), self._unsupported(res.vertices, tree)

    def _unsupported(self, vertices: np.ndarray, tree: KDTree) -> float:
        """Share of patches most of whose vertices have no observation within reach."""
        reach = _SUPPORT_REACH * self.tracker.mean_edge
        d, _ = tree.query(vertices, distance_upper_bound=reach, workers=-1)
        p = self.tracker.patches
        far = np.bincount(p.labels, weights=~np.isfinite(d), minlength=p.n_patches) / p.sizes
        return float(np.mean(far > 0.5))

    def _em(self, points, normals, start: Motions, sigma0: float | None = None,
            coarse: bool = False) -> FrameResult:
        """Coarse level first (when on), then the fine EM from the coarse-moved start. The
        coarse start is not tested against the data: the recovery keeps its best attempt (when
        the coarse level ran on every frame, such a test saved the smoke scene's arms; measured
        redundant since)."""
        fine_sigma0 = self.tracker.config.sigma0 if sigma0 is None else sigma0
        if coarse and self.coarse is not None:
            x_start = self.tracker.vertices_of(start)
            c_start = self._coarse_from(x_start)
            c_res = self.coarse.track_frame(points, normals, c_start, sigma0=_COARSE_SIGMA0 * fine_sigma0)
            # each fine patch moves as its vertices do under the coarse step
            p = self.tracker.patches
            r, m_from, m_to = rigid_fits(p.labels, p.n_patches, self.coarse.vertices_of(c_start), c_res.vertices)
            moved = Motions(r @ start.rotations, np.einsum("pij,pj->pi", r, start.centres - m_from) + m_to)
            start = moved
        return self.tracker.track_frame(points, normals, start, sigma0=sigma0)

    def _coarse_from(self, vertices: np.ndarray) -> Motions:
        """Coarse patch motions that best place each coarse patch's reference vertices onto
        ``vertices`` (Kabsch per coarse patch)."""
        r, _, m_to = rigid_fits(self.coarse.patches.labels, self.coarse.patches.n_patches, self.reference.vertices,
                                vertices)
        return Motions(r, m_to)

    def _hard(self, quality: tuple[float, float]) -> str:
        outlier, unsupported = quality
        seq, st = self.sequence, self.state
        if outlier > seq.max_outlier_fraction:
            return f"outlier fraction {outlier:.2f} > {seq.max_outlier_fraction}"
        if len(st.window) >= 3 and st.held_run < _STALE:
            # the level a fit is compared with: the window's median, or the last accepted frame's
            # if higher, so that a pose that gradually loses data (a limb pressed to the body)
            # is followed and only a jump is hard (crane 175, frames 66-71: 0.03 -> 0.11 in five
            # frames, every recovery attempt at the same score, two frames held at the median)
            lvl_o, lvl_u = np.maximum(np.median(st.window, axis=0), st.window[-1])
            if outlier > lvl_o + _OUTLIER_RISE:
                return f"outlier fraction {outlier:.2f} > recent level {lvl_o:.2f} + {_OUTLIER_RISE}"
            if unsupported > lvl_u + _SUPPORT_RISE:
                return f"patches without data {unsupported:.2f} > recent level {lvl_u:.2f} + {_SUPPORT_RISE}"
        return ""

    def _fit(self, points, normals,
             anchors: Anchors | AnchorRows | None = None) -> tuple[FrameResult, tuple[float, float], dict]:
        """The geometry-only fit (start, test, recovery), then the anchors' refinement of it.
        The quality returned, which the state's window keeps, is the geometry-only fit's: the
        hard-frame test judges that fit, so its window holds the same kind of fit (with the
        anchored fits' there, the horse's frames 42-43 were held: 0.060 of the patches
        unsupported against a level of 0.005 + 0.05 set by anchored frames)."""
        points = np.asarray(points, dtype=np.float64)
        tree = KDTree(points)
        res, quality, rec = self._geometry_fit(points, normals, tree)
        if anchors is not None and self.tracker.config.appearance_weight > 0 and not rec.get("reason"):
            if not isinstance(anchors, Anchors):
                anchors, rec["appearance"] = self._anchor_rows(anchors, res)
            if anchors is not None:
                res, rec["anchors"] = self._anchored(points, normals, tree, res, quality, anchors)
        return res, quality, rec

    def _anchor_rows(self, rows: AnchorRows, fit: FrameResult) -> tuple[Anchors | None, dict]:
        """``rows`` asked at the geometry-only fit; their count and seconds for the record."""
        t0 = time.perf_counter()
        anchors = rows(fit.vertices, self.tracker.own_predictions(fit.motions))  # fit.vertices: its blended mesh
        n = 0 if anchors is None else len(anchors)
        return anchors, {"rows": n, "seconds": round(time.perf_counter() - t0, 4)}

    def _anchored(self, points, normals, tree: KDTree, geometry: FrameResult, quality: tuple[float, float],
                  anchors: Anchors) -> tuple[FrameResult, dict]:
        """The anchored EM, started from the geometry-only fit, with the rows its pose misses
        by more than ``_ANCHOR_LEASH`` mean edges (in metres at the vertex) dropped; kept unless
        it explains the data worse than that fit (outlier + unsupported share more than
        ``_ANCHOR_MARGIN`` higher). Flow fails where the pose it was synthesized at has gone
        wrong, and its targets then drag a limb off the hulls or hold it in a wrong pose (session
        11, rows at the previous output: the crane's arm, frames 69-76; pdance's, 140-155): the
        hulls say where the surface is, the anchors only where on it a vertex sits."""
        x = self.tracker.own_predictions(geometry.motions)
        miss = np.linalg.norm(anchors.residuals(x), axis=1) / np.sqrt(anchors.px2_per_m2)
        keep = miss <= _ANCHOR_LEASH * self.tracker.mean_edge
        rec = {"rows": int(keep.sum()), "dropped": int(len(keep) - keep.sum())}
        if not keep.any():
            return geometry, rec
        res = self.tracker.track_frame(points, normals, geometry.motions, anchors=anchors.subset(keep))
        q = self._quality(res, tree)
        rec["unsupported"] = round(q[1], 4)
        if sum(q) > sum(quality) + _ANCHOR_MARGIN:
            return geometry, dict(rec, rejected=True)
        return res, rec

    def _geometry_fit(self, points: np.ndarray, normals, tree: KDTree) -> tuple[FrameResult, tuple[float, float], dict]:
        good, pred = self.state.motions, self._prediction()
        starts = {"previous": good}
        if pred is not None:
            starts["prediction"] = pred
        scores = {k: self._distance_score(m, tree, points) for k, m in starts.items()}
        first = min(scores, key=scores.get)
        rec: dict = {"start": first}

        def attempt(start: Motions, sigma0=None, coarse=False):
            res = self._em(points, normals, start, sigma0, coarse)
            return res, self._quality(res, tree)

        res, quality = attempt(starts[first])
        reason = self._hard(quality)
        if not reason or "recovery" in self.ablate:
            if reason:
                rec["reason"] = reason
            return res, quality, rec
        tried = [(first, res, quality, reason)]
        centroid = points.mean(axis=0) - self.reference.vertices.mean(axis=0)
        rest = self.tracker.rest_motions()
        ladder = [(k, lambda k=k: attempt(starts[k])) for k in starts if k != first]
        ladder += [("coarse", lambda: attempt(starts[first], coarse=True)),
                   ("sigma0", lambda: attempt(starts[first], _RECOVERY_SIGMA0 * self.tracker.config.sigma0)),
                   ("reference", lambda: attempt(Motions(rest.rotations, rest.centres + centroid),
                                                 _RECOVERY_SIGMA0 * self.tracker.config.sigma0, coarse=True))]
        for name, run in ladder:
            r, q = run()
            why = self._hard(q)
            tried.append((name, r, q, why))
            if not why:
                break
        # the ladder stops at the first attempt that passes: it is kept, even when it scores
        # within noise of the failed first fit (keeping that fit as ok instead, 71737be, lost
        # pdance's leg from frame 99: docs/tracking.md, "The keep rule measured and removed");
        # when none passes, the best score is recorded and the frame holds
        best = min(tried, key=lambda a: (bool(a[3]), a[2][0] + a[2][1]))
        rec["recovery"] = {"tried": [a[0] for a in tried], "kept": best[0],
                           "scores": [round(a[2][0] + a[2][1], 4) for a in tried]}
        if best[3]:
            rec["reason"] = best[3]
        else:
            rec["first_attempt"] = reason
        return best[1], best[2], rec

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

    def _smooth_detail(self, em: np.ndarray, detailed: np.ndarray, motions: Motions,
                       carried: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The output vertices and the displacements carried on: each frame's detail (solved
        from its own hull alone, so nothing accumulates) blended with the previous frame's,
        carried in the frame of the vertex's patch (it moves with the patch, not with the
        world): a low-pass filter in time of the hull's frame-to-frame noise."""
        r = motions.rotations[self.tracker.patches.labels]
        local = np.einsum("vji,vj->vi", r, detailed - em)  # R_k^T d
        if carried is not None and "smooth_detail" not in self.ablate:
            local = _DETAIL_BLEND * local + (1.0 - _DETAIL_BLEND) * carried
        return em + np.einsum("vij,vj->vi", r, local), local

    def _surface_detail(self, vertices: np.ndarray, hull: Mesh) -> tuple[np.ndarray, dict]:
        t0 = time.perf_counter()
        hull_v, hull_f = hull
        out = self._detail(vertices, hull_v, vertex_normals(hull_v, hull_f))
        moved = np.linalg.norm(out - vertices, axis=1)
        return out, {"mean_offset_m": round(float(moved.mean()), 6), "max_offset_m": round(float(moved.max()), 6),
                     "seconds": round(time.perf_counter() - t0, 4)}
