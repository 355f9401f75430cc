"""``TrackConfig``: every option of the EM patch tracker, with the authors' published defaults.

Lengths are given as multiples of the reference's mean edge length (``meanEdge``) so that one
config works for any mesh scale.
"""

from __future__ import annotations

from dataclasses import dataclass

from mvtrack.checks import check_positive

__all__ = ["TrackConfig"]

@dataclass(frozen=True)
class TrackConfig:
    """Options of the patch-based EM tracker (DESIGN.md section 4, track).

    Attributes
    ----------
    patch_size : int
        S, the maximal patch radius in edge hops.
    blend_width : float
        Width of the Gaussian blending weights (Eq. 2) in units of S * meanEdge.
    normal_threshold : float
        An observation and a candidate are compatible when their normals' dot product exceeds it.
    sigma0 : float
        Initial sigma of every frame, in meanEdge.
    sigma_min : float
        Floor of the re-estimated sigma, in meanEdge (keeps the Gaussians from collapsing).
    max_iters : int
        Maximal EM iterations per frame.
    convergence : float
        Stop when no patch centre moved more than this (meanEdge) in one iteration.
    search_sigmas : float
        The E-step looks for candidates within ``search_sigmas * sigma`` of an observation.
    max_candidates : int
        ... and among its ``max_candidates`` nearest candidates (KD-tree k).
    requery : float
        The KD-tree is queried again when a candidate moved more than this (meanEdge) since the
        last query; otherwise the stored nearest candidates are re-measured.
    outlier_proportion : float
        Prior Pi_out of the uniform outlier component; patch priors Pi_k are the patch areas'
        shares of 1 - Pi_out (the paper's priors).
    bbox_margin : float
        Without a scene box given to the tracker, the outlier component's box is the
        observations' box grown by this (meanEdge) each side.
    data_weight : float
        Weight of the data term against the unit rigidity term.
    rigidity_weight : float
        Weight of the rigidity term (Eq. 4).
    damping : float
        Levenberg damping per patch, per vertex of the patch (keeps patches without data still).
    appearance_weight : float
        Weight of the appearance anchors (``track.anchors``: the flow from the frame's
        geometry-only fit, rendered with the reference frame's texture, to the frame's images,
        ``recon.synthflow``, as a robust reprojection term) against the unit rigidity term; 0
        (this class's default) is the paper's geometry-only tracker. The ``default`` and
        ``quality`` presets set 100 (docs/tracking.md, "Rows at the frame's own fit"). Point
        tracks between consecutive frames as the targets' source were measured weaker and
        left out (``bench/point_tracks.py``).

    The variants where the paper and the authors' code differ (uniform priors, a 1/sigma^2 data
    term, Eq. 7 on x_k(v)), candidates without the neighbours' predictions and the ICP-like
    deterministic mode were measured and left off; their numbers are in docs/tracking.md.
    """

    patch_size: int = 4
    blend_width: float = 1.0
    normal_threshold: float = 0.5
    sigma0: float = 4.0
    sigma_min: float = 0.1
    max_iters: int = 30
    convergence: float = 0.07
    search_sigmas: float = 3.0
    max_candidates: int = 16
    requery: float = 0.5
    outlier_proportion: float = 0.3
    bbox_margin: float = 2.0
    data_weight: float = 5.0
    rigidity_weight: float = 1.0
    damping: float = 1e-3
    appearance_weight: float = 0.0

    def __post_init__(self) -> None:
        for name in ("patch_size", "max_iters", "max_candidates"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"TrackConfig.{name}: expected an int >= 1, got {value!r}")
        for name in ("blend_width", "sigma0", "sigma_min", "convergence", "search_sigmas",
                     "data_weight", "rigidity_weight"):
            check_positive(getattr(self, name), f"TrackConfig.{name}")
        for name in ("bbox_margin", "damping", "requery", "appearance_weight"):
            check_positive(getattr(self, name), f"TrackConfig.{name}", allow_zero=True)
        if not -1.0 <= self.normal_threshold < 1.0:
            raise ValueError(
                f"TrackConfig.normal_threshold: expected a value in [-1, 1), got "
                f"{self.normal_threshold!r}"
            )
        if not 0.0 < self.outlier_proportion < 1.0:
            raise ValueError(
                f"TrackConfig.outlier_proportion: expected a value in (0, 1), got "
                f"{self.outlier_proportion!r}"
            )
        if self.sigma_min >= self.sigma0:
            raise ValueError(
                f"TrackConfig.sigma_min: must be < sigma0 ({self.sigma0}), got {self.sigma_min}"
            )
