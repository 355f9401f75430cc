"""Building the reference mesh: a frame's reconstruction decimated (by default frame 0, or the
frame ``choose_reference_frame`` picks), or a user template fitted to frame 0 (similarity
alignment, then one tracking pass)."""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import pymeshlab
import scipy.sparse as sp
from mvtrack.checks import check_array
from mvtrack.geometry import mesh_edges
from mvtrack.track._kdtree import KDTree
from mvtrack.track.config import TrackConfig
from mvtrack.track.em import Tracker
from mvtrack.track.mesh import Reference
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

__all__ = ["HullStats", "align_similarity", "check_manifold", "choose_reference_frame", "decimate",
           "fit_template", "hull_stats", "reference_from_mesh", "template_reference"]


def decimate(vertices: np.ndarray, faces: np.ndarray, *, target_vertices: int = 5000
             ) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge-collapse decimation (pymeshlab) to about ``target_vertices`` vertices.

    Parameters
    ----------
    vertices : (V, 3) float64
        Metres.
    faces : (F, 3) int64
    target_vertices : int
        Closed meshes have F ~ 2V, so the face target is twice this.

    Returns
    -------
    vertices : (V', 3) float64
    faces : (F', 3) int64
        Topology preserved, no unreferenced vertices; the input if it is already small enough.
    """
    vertices = check_array(vertices, "vertices", shape=(None, 3))
    faces = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    if isinstance(target_vertices, bool) or not isinstance(target_vertices, int) \
            or target_vertices < 4:
        raise ValueError(f"target_vertices: expected an int >= 4, got {target_vertices!r}")
    if len(vertices) <= target_vertices:
        return vertices, faces
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=faces.astype(np.int32)))
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=2 * target_vertices, preservetopology=True, preservenormal=True,
        optimalplacement=True, qualitythr=0.5)
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    return (np.asarray(m.vertex_matrix(), dtype=np.float64),
            np.asarray(m.face_matrix(), dtype=np.int64))


def reference_from_mesh(vertices: np.ndarray, faces: np.ndarray, *, target_vertices: int = 5000
                        ) -> Reference:
    """The reference from a reconstructed mesh (frame 0's visual hull), decimated."""
    v, f = decimate(vertices, faces, target_vertices=target_vertices)
    return Reference(v, f)


def align_similarity(vertices: np.ndarray, points: np.ndarray, *, iterations: int = 30
                     ) -> tuple[float, np.ndarray, np.ndarray]:
    """Scale, rotation and translation bringing ``vertices`` onto ``points``.

    Centroids and RMS radii are matched first, then an ICP on nearest points with Umeyama's
    closed-form similarity refines (the template must be roughly oriented like the subject).

    Parameters
    ----------
    vertices : (V, 3) float64
    points : (M, 3) float64

    Returns
    -------
    scale : float
    rotation : (3, 3) float64
    translation : (3,) float64
        ``scale * rotation @ x + translation`` maps a template vertex into the points' frame.
    """
    vertices = check_array(vertices, "vertices", shape=(None, 3))
    points = check_array(points, "points", shape=(None, 3))
    cv, cp = vertices.mean(axis=0), points.mean(axis=0)
    s = np.sqrt(np.mean(np.sum((points - cp) ** 2, axis=1))
                / max(np.mean(np.sum((vertices - cv) ** 2, axis=1)), 1e-300))
    r = np.eye(3)
    t = cp - s * cv
    tree = cKDTree(points)
    for _ in range(iterations):
        x = s * vertices @ r.T + t
        _, j = tree.query(x)
        y = points[j]
        mx, my = vertices.mean(axis=0), y.mean(axis=0)
        a, b = vertices - mx, y - my
        u, sig, vt = np.linalg.svd(b.T @ a)
        d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
        r = u @ d @ vt
        s = float(np.trace(np.diag(sig) @ d) / np.sum(a * a))
        t = my - s * r @ mx
    return s, r, t


def fit_template(template: Reference, points: np.ndarray, normals: np.ndarray, *,
                 config: TrackConfig | None = None) -> Reference:
    """A user template fitted to frame 0: similarity alignment, then one tracking pass.

    Parameters
    ----------
    template : Reference
        The user's mesh, any scale and position, roughly oriented like the subject.
    points, normals : (M, 3) float64
        Frame 0's observations, world frame, metres.
    config : TrackConfig, optional

    Returns
    -------
    Reference
        The template's topology with the fitted frame-0 vertices (the rest pose of tracking).
    """
    points = check_array(points, "points", shape=(None, 3))
    normals = check_array(normals, "normals", shape=(len(points), 3))
    s, r, t = align_similarity(template.vertices, points)
    aligned = Reference(s * template.vertices @ r.T + t, template.faces)
    result = Tracker(aligned, config).track_frame(points, normals)
    return Reference(result.vertices, template.faces)


def check_manifold(faces: np.ndarray, *, name: str = "mesh") -> None:
    """Raise ValueError unless every edge joins at most two faces with opposite windings."""
    f = check_array(faces, f"{name} faces", shape=(None, 3), dtype=np.int64)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    _, counts = np.unique(directed, axis=0, return_counts=True)
    if np.any(counts > 1):
        raise ValueError(f"{name}: not an oriented manifold ({int(np.sum(counts > 1))} directed edge(s) used "
                         "twice: non-manifold edges or inconsistent winding)")


def template_reference(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray,
                       normals: np.ndarray, *, config: TrackConfig | None = None,
                       max_offset: float = 1.0) -> Reference:
    """``fit_template`` on arrays, after checking the template is usable.

    Parameters
    ----------
    vertices, faces : (V, 3) float64, (F, 3) int64
        The template, in the scene's world frame (scale and pose are refined by the fit).
    points, normals : (M, 3) float64
        Frame 0's observations.
    max_offset : float
        Refuse a template whose centroid lies farther from the data's centroid than this many
        times the data's bounding-box diagonal: it is not where the subject is.

    Raises
    ------
    ValueError
        NaN/inf vertices, not an oriented manifold, or far from the frame-0 data.
    """
    v = check_array(vertices, "template vertices", shape=(None, 3))
    check_manifold(faces, name="template")
    p = check_array(points, "points", shape=(None, 3))
    diag = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    offset = float(np.linalg.norm(v.mean(axis=0) - p.mean(axis=0)))
    if offset > max_offset * diag:
        raise ValueError(f"template: its centre is {offset:.2f} m from the frame-0 data's centre, more than "
                         f"{max_offset:g} x the data's size ({diag:.2f} m); place the template where the subject is")
    return fit_template(Reference(v, faces), points, normals, config=config)


@dataclass(frozen=True)
class HullStats:
    """Topology and size of one reconstructed mesh, to choose the reference frame.

    Attributes
    ----------
    handles : int
        Total genus: sum over connected components of (2 - Euler characteristic) / 2 (a closed
        body surface has 0; a visual hull whose arm is fused to the torso has 1 per fusion).
    components : int
        Connected components (of the faces' vertices).
    volume : float
        Enclosed volume, cubic metres (divergence theorem, outward faces).
    """

    handles: int
    components: int
    volume: float


def hull_stats(vertices: np.ndarray, faces: np.ndarray) -> HullStats:
    """``HullStats`` of a closed triangle mesh.

    Parameters
    ----------
    vertices : (V, 3) float64
        Metres.
    faces : (F, 3) int64
        Counter-clockwise seen from outside.
    """
    vertices = check_array(vertices, "vertices", shape=(None, 3))
    faces = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    if len(faces) == 0:
        raise ValueError("hull_stats: mesh has no faces")
    used = np.unique(faces)
    edges = mesh_edges(faces)
    g = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])),
                      shape=(len(vertices), len(vertices)))
    _, labels = csgraph.connected_components(g, directed=False)
    comps = len(np.unique(labels[used]))
    euler = len(used) - len(edges) + len(faces)
    v0, v1, v2 = (vertices[faces[:, j]] for j in range(3))
    volume = float(np.sum(v0 * np.cross(v1, v2)) / 6.0)
    return HullStats(handles=max((2 * comps - euler) // 2, 0), components=comps, volume=volume)


def choose_reference_frame(meshes: Iterable[tuple[np.ndarray, np.ndarray]], *,
                           min_volume_ratio: float = 0.9) -> tuple[int, list[HullStats]]:
    """The frame whose visual hull makes the best reference: most components, fewest handles,
    then least volume.

    The paper asks for a topologically suitable reference. A visual hull contains the subject
    and adds phantom volume where limbs are close to the body (fused armpits and crotch: extra
    handles, fat webbing). The subject's own volume is constant, so among the frames with the
    fewest handles the smallest hull carries the least phantom volume. Frames whose hull is
    below ``min_volume_ratio`` times the median volume are passed over (a missed limb or a
    segmentation hole also makes a hull small).

    Parameters
    ----------
    meshes : iterable of ((V_t, 3) float64, (F_t, 3) int64)
        The reconstructed meshes of the candidate frames, in order.
    min_volume_ratio : float

    Returns
    -------
    index : int
        Position in ``meshes`` of the chosen frame.
    stats : list of HullStats
        One per mesh (None-free; frames without faces raise).
    """
    stats = [hull_stats(v, f) for v, f in meshes]
    if not stats:
        raise ValueError("choose_reference_frame: no meshes given")
    if not 0.0 <= min_volume_ratio <= 1.0:
        raise ValueError(f"min_volume_ratio: expected a value in [0, 1], got {min_volume_ratio!r}")
    volumes = np.array([s.volume for s in stats])
    ok = volumes >= min_volume_ratio * np.median(volumes)
    # objects that must be tracked separately must be separate in the reference (the paper's
    # "split wherever the surface might split"): most components first, then fewest handles
    comps = np.array([s.components for s in stats])
    ok &= comps == comps[ok].max()
    handles = np.array([s.handles for s in stats])
    best = ok & (handles == handles[ok].min())
    index = int(np.flatnonzero(best)[np.argmin(volumes[best])])
    return index, stats


def outside_distances(tracked: np.ndarray, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Signed distance of tracked vertices to one frame's observed surface, positive outside.

    Parameters
    ----------
    tracked : (V, 3) float64
        The reference's vertices as tracked into the frame (metres).
    points, normals : (M, 3) float64
        The frame's surface samples (the visual hull's points) and their outward unit normals.

    Returns
    -------
    (V,) float64
        ``(x - p) . n_p`` for the nearest sample p: a vertex outside the frame's hull (in space
        the cameras saw empty) is positive by about its distance to the hull.
    """
    tracked = check_array(tracked, "tracked", shape=(None, 3))
    points = check_array(points, "points", shape=(None, 3))
    normals = check_array(normals, "normals", shape=(len(points), 3))
    _, j = KDTree(points).query(tracked)
    return np.einsum("ij,ij->i", tracked - points[j], normals[j])


def carve_reference(vertices: np.ndarray, faces: np.ndarray, outside: np.ndarray, *,
                    groups: np.ndarray | None = None, quantile: float = 75.0, smoothness: float = 1.0,
                    max_carve: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """The reference moved inward to where the other frames' hulls put its tracked vertices.

    Shape from silhouette across time (Cheung, Baker, Kanade 2003), with the tracker as the
    alignment: a visual hull contains the subject, so a tracked vertex outside frame t's hull
    lies in space frame t's cameras saw empty. Where frame 0's hull carries phantom volume
    (concavities no camera sees into, webbing between limbs) the vertex leaves the hulls of
    the frames in which the limbs have moved apart, by about the phantom's depth. A tracking
    error also puts vertices outside: a limb that lags leaves the hull as a whole, so with
    ``groups`` (the tracker's patches) each frame's distances are taken relative to their
    group's median when that is outside (a phantom part of a patch stands out of the rest; a
    lagging patch does not). Per vertex the ``quantile`` of those distances over the frames,
    clipped to [0, ``max_carve`` meanEdge], smoothed over the mesh, is the inward move along
    the reference's normal.

    Parameters
    ----------
    vertices : (V, 3) float64
        The reference (metres).
    faces : (F, 3) int64
    outside : (T, V) float64
        Per frame, the signed distance of each tracked vertex to the frame's hull, positive
        outside (``outside_distances``); NaN rows or entries (frames not tracked) are ignored.
    groups : (V,) int, optional
        A label per vertex (the tracker's patch labels): distances relative to the group's
        median per frame, where that median is positive.
    quantile : float
        Percentile (0-100) of each vertex's distances over the frames.
    smoothness : float
        Weight of the graph Laplacian in ``(I + smoothness L) d = a`` (0: no smoothing).
    max_carve : float
        Largest inward move, in multiples of the reference's mean edge.

    Returns
    -------
    vertices : (V, 3) float64
        The carved reference, same topology.
    depth : (V,) float64
        The inward move of each vertex (metres, >= 0).
    """
    from mvtrack.geometry import graph_laplacian, vertex_normals
    from mvtrack.track.mesh import mean_edge_length
    from scipy.sparse.linalg import spsolve

    vertices = check_array(vertices, "vertices", shape=(None, 3))
    faces = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    outside = np.asarray(outside, dtype=np.float64)
    if outside.ndim != 2 or outside.shape[1] != len(vertices):
        raise ValueError(f"outside: expected (T, {len(vertices)}), got {outside.shape}")
    if not 0.0 <= quantile <= 100.0:
        raise ValueError(f"quantile: expected a percentile in [0, 100], got {quantile!r}")
    if smoothness < 0 or max_carve < 0:
        raise ValueError("smoothness, max_carve: expected values >= 0")
    if groups is not None:
        groups = np.asarray(groups)
        if groups.shape != (len(vertices),):
            raise ValueError(f"groups: expected ({len(vertices)},) labels, got {groups.shape}")
        outside = outside.copy()
        rows = np.isfinite(outside).any(axis=1)
        for g in np.unique(groups):
            cols = np.flatnonzero(groups == g)
            block = outside[np.ix_(rows, cols)]
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a group all NaN in a frame
                med = np.nanmedian(block, axis=1)
            outside[np.ix_(rows, cols)] = block - np.maximum(np.nan_to_num(med), 0.0)[:, None]
    seen = np.isfinite(outside).any(axis=0)
    a = np.zeros(len(vertices))
    if seen.any():
        a[seen] = np.nanpercentile(outside[:, seen], quantile, axis=0)
    a = np.clip(a, 0.0, max_carve * mean_edge_length(vertices, faces))
    if smoothness > 0 and a.any():
        lap = graph_laplacian(faces, len(vertices))
        a = np.maximum(spsolve((sp.identity(len(vertices)) + smoothness * lap).tocsc(), a), 0.0)
    return vertices - a[:, None] * vertex_normals(vertices, faces), a
