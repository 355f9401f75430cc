"""Configs of the recon stages: segmentation, carving, meshing (frozen, validated, JSON-ready).

Every run saves them in ``run.json`` under ``"recon"`` (``checks.config_to_dict``) and reads them
back with ``checks.config_from_dict``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mvtrack.checks import check_int, check_positive

__all__ = ["SegmentationConfig", "CarvingConfig", "MeshingConfig"]

SEGMENTATION_METHODS = ("auto", "plate", "mog2", "given")
SEGMENTATION_REFINES = ("none", "grabcut")
CARVING_METHODS = ("exact", "probabilistic")


def _check_fraction(value, name: str, *, allow_zero: bool) -> None:
    is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not is_number or not 0 <= value <= 1 or (value == 0 and not allow_zero):
        interval = "[0, 1]" if allow_zero else "(0, 1]"
        raise ValueError(f"{name}: expected a number in {interval}, got {value!r}")


@dataclass(frozen=True)
class SegmentationConfig:
    """How colour frames become silhouettes.

    Parameters
    ----------
    method : {"auto", "plate", "mog2", "given"}
        ``plate``: per-pixel background model from the clean plate(s); ``mog2``: OpenCV MOG2
        trained on the plate frames then frozen; ``given``: the scene's ``masks/`` pass through;
        ``auto``: ``given`` when the scene has masks, else ``plate``.
    color_threshold : float
        A pixel is a foreground candidate when its RMS colour distance to the background mean,
        in units of the per-pixel standard deviation, exceeds this.
    min_std : float
        Floor on the per-pixel standard deviation (grey levels): a single plate image has no
        spread, and video noise is never zero.
    shadow_ratio : (float, float)
        Brightness ratio range ``[lo, hi]`` (pixel brightness / background brightness, along the
        background colour) of cast shadows.
    shadow_chroma : float
        Largest chromaticity change (colour distance orthogonal to the background colour, as a
        fraction of the background brightness) for a pixel to count as shadow.
    open_radius, close_radius : int
        Radii (pixels) of the opening (removes speckle) and closing (bridges gaps); 0 disables.
    max_hole_area : int
        Background holes inside the silhouette smaller than this (pixels) are filled.
    min_blob_area : int
        Foreground components smaller than this (pixels) are removed.
    refine : {"none", "grabcut"}
        ``grabcut`` (``plate`` only): after the threshold and its clean-up, an edge- and
        colour-aware cut (OpenCV GrabCut, initialised from the mask) removes dim regions the
        threshold let through that are attached to the subject across a strong edge (a lit fold
        of a dark backdrop touching a bright subject), which no component filter can drop
        (docs/recon.md). Off (``none``) by default; other methods with ``grabcut`` raise
        ``InputError``.
    refine_core_factor : float
        Sure foreground of the cut: mask pixels whose colour distance exceeds this multiple
        (> 1) of ``color_threshold``, eroded by 3 px; they keep their label whatever the cut.
    refine_band : int
        Pixels (>= 1) around the mask the cut may add to the silhouette (probable background,
        where the background colour model samples the surroundings); beyond them, sure
        background. Wider bands can keep a large dim region (docs/recon.md).
    refine_iterations : int
        GrabCut iterations (>= 1: colour model re-estimation and graph cut).
    refine_min_radius, refine_min_area : int
        The cut decides which regions are subject, the threshold where their outline is: the
        threshold mask loses a region the cut rejects only where that region contains a disk of
        ``refine_min_radius`` px (>= 1; opening, plus its fringe within that radius) and the
        region has at least ``refine_min_area`` pixels. The cut alone shaves a pixel or two off
        dim outlines and thin dim parts, which shrinks the hull seen by every other camera.
    mog2_var_threshold : float
        MOG2 ``varThreshold`` (squared Mahalanobis distance).
    plate_refit_frames : int
        ``plate`` only: the plate statistics are re-estimated from this many evenly spaced
        frames of the run where they are confidently background (outside the reprojected
        visual hull of their plate masks and not cast shadow, ``recon.segment``): a lossless
        plate beside lossy videos, a backdrop whose light drifted. 0 disables; scenes with
        fewer than 3 frames keep their plate.
    consistency : bool
        Multi-view consistency (``recon.consistency``, any method, given masks included):
        after carving, drop from each camera's mask the connected components the visual hull
        does not explain (objects missing from one camera's plate, lights that differ between
        plate and video), and carve again when a dropped component had supported voxels
        (phantom volume where its cone crossed the others). The cleaned masks are the run's
        silhouettes (what eval compares with).
    consistency_min_coverage : float
        A component is kept when at least this fraction (0, 1] of its pixels lies in the
        hull's reprojected footprint ...
    consistency_min_share : float
        ... or when it holds at least this fraction [0, 1] of that footprint (a hull that lost
        parts because another camera missed them still projects into the true silhouette).
    """

    method: str = "auto"
    color_threshold: float = 5.0
    min_std: float = 3.0
    shadow_ratio: tuple[float, float] = (0.4, 0.95)
    shadow_chroma: float = 0.035
    open_radius: int = 1
    close_radius: int = 2
    max_hole_area: int = 400
    min_blob_area: int = 150
    refine: str = "none"
    refine_core_factor: float = 3.0
    refine_band: int = 10
    refine_iterations: int = 5
    refine_min_radius: int = 3
    refine_min_area: int = 400
    mog2_var_threshold: float = 25.0
    plate_refit_frames: int = 8
    consistency: bool = True
    consistency_min_coverage: float = 0.5
    consistency_min_share: float = 0.05

    def __post_init__(self) -> None:
        if self.method not in SEGMENTATION_METHODS:
            raise ValueError(f"method: expected one of {SEGMENTATION_METHODS}, got {self.method!r}")
        check_positive(self.color_threshold, "color_threshold")
        check_positive(self.min_std, "min_std")
        check_positive(self.shadow_chroma, "shadow_chroma", allow_zero=True)
        check_positive(self.mog2_var_threshold, "mog2_var_threshold")
        lo_hi = tuple(self.shadow_ratio)
        if len(lo_hi) != 2 or not 0 <= lo_hi[0] < lo_hi[1] <= 1:
            raise ValueError(
                f"shadow_ratio: expected (lo, hi) with 0 <= lo < hi <= 1, got {self.shadow_ratio!r}"
            )
        object.__setattr__(self, "shadow_ratio", (float(lo_hi[0]), float(lo_hi[1])))
        for name in ("open_radius", "close_radius", "max_hole_area", "min_blob_area", "plate_refit_frames"):
            check_int(getattr(self, name), name, minimum=0)
        if self.refine not in SEGMENTATION_REFINES:
            raise ValueError(f"refine: expected one of {SEGMENTATION_REFINES}, got {self.refine!r}")
        is_number = isinstance(self.refine_core_factor, (int, float)) and not isinstance(
            self.refine_core_factor, bool
        )
        if not is_number or not 1 < self.refine_core_factor < math.inf:
            raise ValueError(
                f"refine_core_factor: expected a finite number > 1, got {self.refine_core_factor!r}"
            )
        check_int(self.refine_band, "refine_band", minimum=1)
        check_int(self.refine_iterations, "refine_iterations", minimum=1)
        check_int(self.refine_min_radius, "refine_min_radius", minimum=1)
        check_int(self.refine_min_area, "refine_min_area", minimum=0)
        if not isinstance(self.consistency, bool):
            raise ValueError(f"consistency: expected a bool, got {self.consistency!r}")
        _check_fraction(self.consistency_min_coverage, "consistency_min_coverage", allow_zero=False)
        _check_fraction(self.consistency_min_share, "consistency_min_share", allow_zero=True)


@dataclass(frozen=True)
class CarvingConfig:
    """Voxel carving of the visual hull.

    Parameters
    ----------
    resolution : int
        Voxels along the longest side of the volume of interest (cubic voxels).
    method : {"exact", "probabilistic"}
        ``exact`` (default): the visual hull of the binary silhouettes (with the ``max_outside``
        tolerance). ``probabilistic``: occupancy fusion of per-pixel foreground
        probabilities (``recon.fusion``, Franco & Boyer 2005): a view whose pixels are
        ambiguous (camouflage) is outvoted instead of carving the subject away for every view;
        a voxel outside two or more views' binary masks is carved (one view's miss is repaired,
        not two); the surface is at posterior 0.5; where no pixel is ambiguous it is the exact
        hull. The probabilities come from the plate model (``segmentation.method = "plate"``);
        given and MOG2 masks have none, and their hull is the exact one. With ``plate_check`` a
        view whose plate model fails on the frame (mp4 videos: the codec's smear of the moving
        outline) votes with its mask, and the mp4 dancer's fused hull is the exact one. On the
        uu studio (4 views) the fused hull's IoU is 0.834 against the exact hull's 0.828; on a
        4-camera render the repair of a camouflaged subject is smaller than on 8 (error 3.65%
        against exact 5.17% at camouflage 0.3; docs/recon.md, "The prior on small rigs",
        ``bench/bench_fusion.py``, ``bench/bench_fusion_studio.py``, ``bench/bench_realdata_dino.py``).
        Not the default: it meets every hull target of issue 16, but on the plain-plate mp4
        renders the plate check trusts every view and the fusion keeps the codec's outline
        smear, and the crane tracked from its videos goes from 1.93% to 2.50% of height (docs/recon.md,
        "Switching the default"). It costs 0.15-0.18 CPU s per frame of segmentation (8 x 640x480).
    false_negative : float
        Sensor prior of the probabilistic fusion, the same for every view: the probability
        that the subject's pixel reads as background, in (0, 1).
    false_positive : float or None
        The probability that an empty voxel's pixel reads as foreground (near the subject
        usually because another voxel on the ray is occupied, so foreground votes weigh
        little), in (0, 1) with ``false_negative < 1 - false_positive``. None (default): 0.5 (one
        view's certain foreground at most doubles a voxel's odds, ``log 2``) on rigs up to 8
        views, raised on larger ones so that all the other C - 1 views' certain foreground weighs
        at most ``7 log 2`` and a certain background pixel vetoes on any rig:
        ``(1 - false_negative) exp(-min(log 2, 7 log 2 / (C - 1)))`` (0.72 on 16 views;
        ``recon.fusion.rig_false_positive``).
    plate_check : bool
        With ``probabilistic``: fuse a view's probabilities only when its plate model passes the
        check on this frame (``recon.foreground.plate_check``: the background pixels 3-10 px off
        its mask follow the plate's noise model, a sign test at their median); a view that fails
        votes with its binary mask, so the fusion falls back to the exact hull view by view
        (every view failing: the exact hull). False fuses every view's probabilities.
    max_outside : int
        k-of-n tolerance of the exact hull: a voxel is carved when it projects outside the
        silhouette in more than this many of the cameras that see it (0 = classic visual hull).
    min_views : int
        A voxel seen (in front of the camera and inside the image) by fewer cameras is carved.
    tolerance_px : float
        Calibration/segmentation error allowed (pixels): a point is inside the hull when it
        projects within this distance of every silhouette (the distance images are raised by
        it, the carving masks grown by it). 0 = the exact visual hull of the masks; real rigs
        whose silhouettes disagree by about a pixel (the Middlebury dino) need ~1
        (docs/recon.md).
    lookup_table : bool
        Cache, per rig and grid, the pixel of every voxel centre in every camera (full grid);
        each frame is then gathers only. Pays off for long sequences; memory C x N^3 x 4 bytes.
    margin : float
        Metres added on every side of the volume of interest.
    floor_z : float or None
        Height of the floor (metres, world z): the volume of interest starts there, so the hull
        never grows below the floor (cast shadows, cones under the feet). A number clips every
        scene (``mvtrack recon --floor-z``, e.g. 0 for the studio set, z up). ``None``: the
        scene's own floor, z = 0 in scenes whose scene.json says ``"up": "z"`` (synthetic
        scenes, our convention); other scenes have no known floor and are not clipped.
    max_memory_gb : float
        Budget for the grids this stage allocates; a larger estimate raises ``MvtrackError``
        with the numbers before anything is allocated.
    """

    resolution: int = 128
    method: str = "exact"
    false_negative: float = 0.0001
    false_positive: float | None = None
    plate_check: bool = True
    max_outside: int = 0
    min_views: int = 2
    tolerance_px: float = 0.0
    lookup_table: bool = False
    margin: float = 0.02
    floor_z: float | None = None
    max_memory_gb: float = 4.0

    def __post_init__(self) -> None:
        check_int(self.resolution, "resolution", minimum=4)
        if self.method not in CARVING_METHODS:
            raise ValueError(f"method: expected one of {CARVING_METHODS}, got {self.method!r}")
        _check_fraction(self.false_negative, "false_negative", allow_zero=False)
        if self.false_positive is not None:
            _check_fraction(self.false_positive, "false_positive", allow_zero=False)
        if self.false_positive is not None and not self.false_negative < 1 - self.false_positive:
            raise ValueError(f"false_negative, false_positive: expected false_negative < 1 - false_positive, "
                             f"got {self.false_negative!r} and {self.false_positive!r}")
        check_int(self.max_outside, "max_outside", minimum=0)
        check_int(self.min_views, "min_views", minimum=1)
        if not isinstance(self.plate_check, bool):
            raise ValueError(f"plate_check: expected a bool, got {self.plate_check!r}")
        if not isinstance(self.lookup_table, bool):
            raise ValueError(f"lookup_table: expected a bool, got {self.lookup_table!r}")
        check_positive(self.margin, "margin", allow_zero=True)
        check_positive(self.tolerance_px, "tolerance_px", allow_zero=True)
        if self.floor_z is not None and (
            isinstance(self.floor_z, bool)
            or not isinstance(self.floor_z, (int, float))
            or not math.isfinite(self.floor_z)
        ):
            raise ValueError(f"floor_z: expected a finite number or None, got {self.floor_z!r}")
        check_positive(self.max_memory_gb, "max_memory_gb")


@dataclass(frozen=True)
class MeshingConfig:
    """Visual hull surface extraction and the tracker's observations.

    Parameters
    ----------
    band : int
        The fused signed distance is evaluated on voxels within this many voxels of the carved
        boundary; farther voxels take ``+-(band + 1)`` voxels (only their sign matters there).
    min_component_faces : int
        Connected components with fewer faces are removed (floaters).
    decimate_faces : int or None
        Target face count of a quadric edge-collapse decimation (pymeshlab); None = off.
    remesh_edge : float or None
        Target edge length (metres) of an isotropic remeshing (pymeshlab); None = off.
    n_points : int
        Oriented points sampled on the mesh for the tracker (area-uniform).
    seed : int
        Seed of the point sampling (combined with the frame index).
    """

    band: int = 2
    min_component_faces: int = 100
    decimate_faces: int | None = None
    remesh_edge: float | None = None
    n_points: int = 10_000
    seed: int = 0

    def __post_init__(self) -> None:
        check_int(self.band, "band", minimum=1)
        check_int(self.min_component_faces, "min_component_faces", minimum=0)
        check_int(self.n_points, "n_points", minimum=1)
        check_int(self.seed, "seed", minimum=0)
        if self.decimate_faces is not None:
            check_int(self.decimate_faces, "decimate_faces", minimum=4)
        if self.remesh_edge is not None:
            check_positive(self.remesh_edge, "remesh_edge")
