"""The EM tracker: a ``Tracker`` that precomputes once per sequence and fits one frame at a
time, and the ``track_sequence`` generator (frame t starts from frame t-1's motions).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
from mvtrack.checks import EmptyResultError, check_array
from mvtrack.geometry import face_areas, nearest_rotation, vertex_normals
from mvtrack.track.anchors import Anchors, anchor_term
from mvtrack.track.config import TrackConfig
from mvtrack.track.deform import (
    Motions,
    blend_vertices,
    blending_weights,
    rigidity_terms,
)
from mvtrack.track.estep import CandidateSearch, posteriors, squared_distances
from mvtrack.track.mesh import Reference, mean_edge_length
from mvtrack.track.mstep import GaussNewton
from mvtrack.track.patches import grow_patches
from scipy.spatial import cKDTree

__all__ = ["FrameResult", "Tracker", "track_sequence"]


@dataclass(frozen=True)
class FrameResult:
    """The tracked mesh of one frame.

    Attributes
    ----------
    vertices : (V, 3) float64
        Blended vertices x(v) (Eq. 2), world frame, metres; faces are the reference's.
    normals : (V, 3) float64
        Unit area-weighted vertex normals of ``vertices``.
    motions : Motions
        Patch motions (R_k (P, 3, 3), c_k (P, 3)); the next frame starts from them.
    sigma : float
        Sigma of the last E-step, metres.
    iterations : int
        EM iterations run.
    converged : bool
        True if the last step moved no patch centre more than ``convergence * meanEdge``.
    outlier_fraction : float
        Mean posterior of the outlier component over the observations (last E-step).
    energy_data : float
        Posterior-weighted sum of squared data residuals, square metres (last iteration).
    energy_rigidity : float
        E_r (Eq. 4), square metres (last iteration).
    """

    vertices: np.ndarray
    normals: np.ndarray
    motions: Motions
    sigma: float
    iterations: int
    converged: bool
    outlier_fraction: float
    energy_data: float
    energy_rigidity: float


class Tracker:
    """Tracks a reference mesh through observed point clouds (the paper's EM, DESIGN.md §4).

    Parameters
    ----------
    reference : Reference
        The mesh to deform (its pose is the rest pose of the rigidity prior).
    config : TrackConfig, optional
    bounds : ((3,), (3,)) float64, optional
        Corners (min, max) of the scene's bounding box in metres, the support of the uniform
        outlier component (Eq. 6). By default each frame's observations' box grown by
        ``bbox_margin``; a fixed scene box keeps the outlier density independent of the
        outliers themselves.

    Attributes
    ----------
    patches : Patches
    blending : Blending
    mean_edge : float
        Mean edge length of the reference, metres; every config length is in this unit.
    """

    def __init__(self, reference: Reference, config: TrackConfig | None = None, *,
                 bounds: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.reference = reference
        if bounds is not None:
            lo = check_array(bounds[0], "bounds[0]", shape=(3,))
            hi = check_array(bounds[1], "bounds[1]", shape=(3,))
            if np.any(hi <= lo):
                raise ValueError(f"bounds: expected min < max on every axis, got {lo} and {hi}")
            bounds = (lo, hi)
        self.bounds = bounds
        self.config = cfg = config or TrackConfig()
        x0, faces = reference.vertices, reference.faces
        self.mean_edge = mean_edge_length(x0, faces)
        self.normals0 = vertex_normals(x0, faces)
        self.patches = grow_patches(x0, faces, size=cfg.patch_size)
        self.blending = blending_weights(
            x0, self.patches, width=cfg.blend_width * cfg.patch_size * self.mean_edge)
        self.terms = rigidity_terms(self.patches, self.blending)
        self.solver = GaussNewton(x0, self.patches, self.terms, damping=cfg.damping)
        b = self.blending
        self._own = np.flatnonzero(b.own)  # entries predicting a vertex by its own patch
        if not np.array_equal(b.vertex[self._own], np.arange(len(x0))):
            raise RuntimeError("Tracker: blending entries are not one own patch per vertex")
        # Candidates: every (vertex, predicting patch) entry (a vertex as predicted by its own
        # patch and by each neighbour: the paper's key mechanism).
        self._cand_vertex = b.vertex
        # Per entry (v, k): the reference offset x0(v) - c0_k and normal n0(v) as the two
        # columns of a (n, 3, 2) stack.
        self._entry_frame0 = np.stack([x0[b.vertex] - self.patches.centres[b.patch],
                                       self.normals0[b.vertex]], axis=2)
        # The same rows grouped by patch, zero-padded to (P, 2 W, 3) (offsets, then normals), so
        # that one (P, 2W, 3) @ (P, 3, 3) product rotates them all each iteration: 4x faster
        # than a (n, 3, 3) @ (n, 3, 2) product on gathered rotations, the same values.
        p = self.patches.n_patches
        count = np.bincount(b.patch, minlength=p)
        width = int(count.max())
        slot = np.empty(len(b.patch), dtype=np.int64)
        slot[np.argsort(b.patch, kind="stable")] = np.arange(len(b.patch)) - np.repeat(
            np.cumsum(count) - count, count)
        self._patch_frame0 = np.zeros((p, 2 * width, 3))
        self._patch_frame0[b.patch, slot] = self._entry_frame0[:, :, 0]
        self._patch_frame0[b.patch, width + slot] = self._entry_frame0[:, :, 1]
        self._row_offset = b.patch * (2 * width) + slot  # entry -> row of the flattened product
        self._row_normal = self._row_offset + width
        # Pi_k of the paper: patch areas (a third of each incident face) times (1 - Pi_out).
        farea = face_areas(x0, faces)
        varea = sum(np.bincount(faces[:, j], weights=farea / 3.0, minlength=len(x0))
                    for j in range(3))
        parea = np.bincount(self.patches.labels, weights=varea, minlength=self.patches.n_patches)
        parea = np.maximum(parea, 1e-12 * max(parea.sum(), 1e-300))
        self._log_priors = np.log((1.0 - cfg.outlier_proportion) * parea / parea.sum())

    @property
    def n_patches(self) -> int:
        """P, the number of patches."""
        return self.patches.n_patches

    def rest_motions(self) -> Motions:
        """Motions of the reference pose (identity rotations, reference centres)."""
        return Motions.identity(self.patches.centres)

    def vertices_of(self, motions: Motions) -> np.ndarray:
        """(V, 3) float64 blended vertices x(v) (Eq. 2) of ``motions``."""
        return blend_vertices(self.reference.vertices, self.patches.centres, motions,
                              self.blending)

    def track_frame(
        self, points: np.ndarray, normals: np.ndarray, init_motions: Motions | None = None,
        *, anchors: Anchors | None = None, sigma0: float | None = None,
    ) -> FrameResult:
        """Fit the mesh to one frame's observations by EM.

        Parameters
        ----------
        points : (M, 3) float64
            Observed points y_i, world frame, metres.
        normals : (M, 3) float64
            Their outward normals (normalised here).
        init_motions : Motions, optional
            Starting motions (the previous frame's); the rest pose by default.
        anchors : Anchors, optional
            Appearance constraints (``track.anchors``), weighted by ``appearance_weight``;
            ignored when that is 0.
        sigma0 : float, optional
            Initial sigma of this frame in meanEdge (default ``config.sigma0``): larger reaches
            farther (``SequenceTracker``'s recovery of a hard frame).

        Returns
        -------
        FrameResult
        """
        points = check_array(points, "points", shape=(None, 3))
        normals = check_array(normals, "normals", shape=(len(points), 3))
        if len(points) == 0:
            raise EmptyResultError("track_frame: no observed points")
        nlen = np.linalg.norm(normals, axis=1)
        if np.any(nlen < 1e-12):
            raise ValueError(f"normals: {int(np.sum(nlen < 1e-12))} zero-length normal(s)")
        normals = normals / nlen[:, None]
        # Spatially coherent order (a KD-tree's leaf order): faster neighbour queries and
        # gathers in the E-step; no result depends on the order of the observations.
        order = cKDTree(points, balanced_tree=False, compact_nodes=False).indices
        points, normals = points[order], normals[order]
        motions = init_motions if init_motions is not None else self.rest_motions()
        if motions.rotations.shape[0] != self.n_patches:
            raise ValueError(f"init_motions: expected {self.n_patches} patches, "
                             f"got {motions.rotations.shape[0]}")
        if anchors is not None:
            anchors.check_vertices(len(self.reference.vertices))
            if self.config.appearance_weight == 0 or len(anchors) == 0:
                anchors = None
        if sigma0 is not None and not sigma0 > self.config.sigma_min:
            raise ValueError(f"sigma0: expected a value > sigma_min ({self.config.sigma_min}), got {sigma0!r}")
        return self._em(points, normals, motions, anchors,
                        self.config.sigma0 if sigma0 is None else float(sigma0))

    def own_predictions(self, motions: Motions) -> np.ndarray:
        """(V, 3) float64 each vertex's prediction by its own patch, x_k(v) (Eq. 1): the
        positions an ``Anchors.origin`` refers to."""
        rot = motions.rotations[self.blending.patch[self._own]]
        return (np.einsum("nij,nj->ni", rot, self._entry_frame0[self._own, :, 0])
                + motions.centres[self.blending.patch[self._own]])

    def _em(self, points: np.ndarray, normals: np.ndarray, motions: Motions,
            anchors: Anchors | None, sigma0: float) -> FrameResult:
        cfg, me = self.config, self.mean_edge
        x0, b = self.reference.vertices, self.blending
        sigma0 = sigma0 * me
        sigma = sigma0
        if self.bounds is not None:
            lo, hi = self.bounds
        else:
            lo = points.min(axis=0) - cfg.bbox_margin * me
            hi = points.max(axis=0) + cfg.bbox_margin * me
        outlier_density = cfg.outlier_proportion / float(np.prod(hi - lo))
        search = CandidateSearch(
            points, normals, self._cand_vertex, self.patches.labels[self._cand_vertex],
            self.n_patches, max_candidates=cfg.max_candidates,
            query_radius=cfg.search_sigmas * sigma0, requery_distance=cfg.requery * me,
            normal_threshold=cfg.normal_threshold)
        post = pair_points = None
        converged = False
        step = None
        n_iter = 0
        for _ in range(cfg.max_iters):
            n_iter += 1
            rotated = (self._patch_frame0 @ motions.rotations.transpose(0, 2, 1)).reshape(-1, 3)
            offset = rotated.take(self._row_offset, axis=0)  # R_k (x0(v) - c0_k)
            cand_normals = rotated.take(self._row_normal, axis=0)  # R_k n0(v)
            pos = offset + motions.centres.take(b.patch, axis=0)  # x_k(v), Eq. 1
            # Eq. 7's Gaussians are centred on the blended vertices x(v)
            match = np.stack([np.bincount(b.vertex, weights=pos[:, a] * b.weight,
                                          minlength=len(x0)) for a in range(3)], axis=1)
            if post is not None:  # sigma after the previous M-step
                d2 = squared_distances(points, post.obs, match, post.vertex)
                sw = post.weight.sum()
                if sw > 0:
                    sigma = float(np.sqrt(np.sum(post.weight * d2) / (3.0 * sw)))
                sigma = min(max(sigma, cfg.sigma_min * me), sigma0)
            cands = search.find(pos, cand_normals, radius=cfg.search_sigmas * sigma)
            post = posteriors(cands, points, match, sigma, log_patch_priors=self._log_priors,
                              outlier_density=outlier_density)
            pair_points = points.take(post.obs, axis=0)
            extra = None
            if anchors is not None:
                extra = anchor_term(anchors, pos[self._own], offset[self._own],
                                    self.patches.labels, self.n_patches,
                                    weight=cfg.appearance_weight)
            step = self.solver.step(
                motions, pair_points, post.patch, post.vertex, post.weight,
                data_scale=cfg.data_weight, rigidity_scale=cfg.rigidity_weight,
                extra_blocks=None if extra is None else extra.blocks,
                extra_grad=None if extra is None else extra.grad)
            motions = step.motions
            if step.max_move < cfg.convergence * me:
                converged = True
                break
        motions = Motions(nearest_rotation(motions.rotations), motions.centres)
        vertices = self.vertices_of(motions)
        return FrameResult(
            vertices=vertices,
            normals=vertex_normals(vertices, self.reference.faces),
            motions=motions,
            sigma=sigma,
            iterations=n_iter,
            converged=converged,
            outlier_fraction=float(post.outlier.mean()),
            energy_data=step.energy_data,
            energy_rigidity=step.energy_rigidity,
        )


def track_sequence(
    reference: Reference,
    observations: Iterable[tuple[np.ndarray, np.ndarray]],
    config: TrackConfig | None = None,
    *,
    init_motions: Motions | None = None,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> Iterator[FrameResult]:
    """Track ``reference`` through a sequence of observed point clouds.

    Parameters
    ----------
    reference : Reference
    observations : iterable of ((M_t, 3) float64, (M_t, 3) float64)
        Points and normals of each frame, world frame, metres.
    config : TrackConfig, optional
    init_motions : Motions, optional
        Start of the first frame (the rest pose by default).
    bounds : ((3,), (3,)) float64, optional
        The scene's bounding box (see ``Tracker``).

    Yields
    ------
    FrameResult
        One per frame; frame t starts from frame t-1's motions, sigma reset every frame.
    """
    tracker = Tracker(reference, config, bounds=bounds)
    motions = init_motions
    for t, (points, normals) in enumerate(observations):
        try:
            result = tracker.track_frame(points, normals, motions)
        except (ValueError, EmptyResultError) as exc:
            raise type(exc)(f"frame {t}: {exc}") from None
        motions = result.motions
        yield result
