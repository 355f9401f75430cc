"""``TrackConfig``: every option of the EM patch tracker, with the authors' published defaults.

Lengths are given as multiples of the reference's mean edge length (``meanEdge``) so that one
config works for any mesh scale.
"""

from __future__ import annotations

from dataclasses import dataclass

from mvtrack.checks import check_positive

__all__ = ["TrackConfig"]

_CHOICES = {
    "priors": ("paper", "uniform"),
    "data_scaling": ("inv_sigma2", "constant"),
    "match_on": ("blended", "patch"),
    "mode": ("probabilistic", "deterministic"),
}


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
    sigma_ref : float
        With ``data_scaling="inv_sigma2"`` the data weight is ``data_weight`` at this sigma
        (meanEdge), a typical converged sigma.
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
        Prior of the uniform outlier component (``priors="paper"``).
    outlier_weight : float
        Constant added to the denominator of the posteriors (``priors="uniform"``), against
        unnormalised Gaussians exp(-d^2 / 2 sigma^2) of value 1 at d = 0.
    bbox_margin : float
        Without a scene box given to the tracker, the outlier component's box is the
        observations' box grown by this (meanEdge) each side.
    data_weight : float
        Weight of the data term against the unit rigidity term.
    rigidity_weight : float
        Weight of the rigidity term (Eq. 4).
    damping : float
        Levenberg damping per patch, per vertex of the patch (keeps patches without data still).
    priors : {"paper", "uniform"}
        ``paper``: Pi_k from patch areas and ``outlier_proportion``; ``uniform``: equal priors and
        a constant ``outlier_weight`` (the authors' code).
    data_scaling : {"inv_sigma2", "constant"}
        ``inv_sigma2``: the data weight is ``data_weight * (sigma_ref / sigma)^2`` (strict EM, up
        to a constant that makes it unit-free: stiff while sigma is large, as the Gaussians of
        Eq. 7 are flat); ``constant``: ``data_weight`` throughout (the authors' code).
    match_on : {"blended", "patch"}
        Gaussian of Eq. 7 on the blended vertex x(v) (paper) or on patch k's own prediction
        x_k(v).
    neighbor_predictions : bool
        Candidates of patch k include its neighbours' predictions of its vertices (the paper's
        key mechanism); ``False`` keeps only k's own prediction (ablation).
    appearance_weight : float
        Weight of the appearance anchors (``track.anchors``: optical flow at the visible
        vertices as a robust reprojection term) against the unit rigidity term; 0 is the
        paper's geometry-only tracker.
    mode : {"probabilistic", "deterministic"}
        ``deterministic``: ICP-like baseline, each observation hard-assigned to its nearest
        compatible candidate within ``search_sigmas * sigma0``, sigma fixed, no outlier model.
    """

    patch_size: int = 4
    blend_width: float = 1.0
    normal_threshold: float = 0.5
    sigma0: float = 4.0
    sigma_min: float = 0.1
    sigma_ref: float = 0.25
    max_iters: int = 30
    convergence: float = 0.07
    search_sigmas: float = 3.0
    max_candidates: int = 16
    requery: float = 0.5
    outlier_proportion: float = 0.3
    outlier_weight: float = 0.1
    bbox_margin: float = 2.0
    data_weight: float = 5.0
    rigidity_weight: float = 1.0
    damping: float = 1e-3
    priors: str = "paper"
    data_scaling: str = "constant"
    match_on: str = "blended"
    neighbor_predictions: bool = True
    appearance_weight: float = 0.0
    mode: str = "probabilistic"

    def __post_init__(self) -> None:
        for name in ("patch_size", "max_iters", "max_candidates"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"TrackConfig.{name}: expected an int >= 1, got {value!r}")
        for name in ("blend_width", "sigma0", "sigma_min", "sigma_ref", "convergence", "search_sigmas",
                     "outlier_weight", "data_weight", "rigidity_weight"):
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
        if not isinstance(self.neighbor_predictions, bool):
            raise ValueError(
                f"TrackConfig.neighbor_predictions: expected a bool, got "
                f"{self.neighbor_predictions!r}"
            )
        for name, choices in _CHOICES.items():
            if getattr(self, name) not in choices:
                raise ValueError(
                    f"TrackConfig.{name}: expected one of {choices}, got {getattr(self, name)!r}"
                )
