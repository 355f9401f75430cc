"""Issue 15 part 5, evaluated: track forward from the reference, then backward from the last
frame, and fuse the two passes per patch by fit.

On a ``bench_realmotion`` scene and recon (``--work``, the same SOURCE / --frames arguments),
with the default configs but no surface detail and no temporal smoothing (the EM's own result,
so the passes are compared before anything is added on top):

- ``forward``: ``track.SequenceTracker`` from frame 0's reference to the last frame (what ships);
- ``backward``: a second ``SequenceTracker`` started at the last frame from the forward pass's
  final state, tracking back to frame 0;
- ``fused_by_fit``: per frame and patch, the motion of the pass whose patch vertices lie closer
  to the frame's observations (mean distance truncated at sigma0 meanEdge, as the tracker's
  start choice);
- ``average``: the mean of the two passes' vertices (a control: no fit used);
- ``forward_carved_reference``: the reference carved by the forward pass (shape from silhouette
  across time, ``track.reference.carve_reference``: each vertex moved inward by the 75th
  percentile over the frames of how far outside each frame's hull its tracked position lies,
  relative to its patch's median there: what ``track.carving.ReferenceCarver`` does),
  then a second forward pass from it; its CPU seconds are the second pass's plus the carving;
- ``forward_carved_reference_absolute``: the same with each frame's distances as they are, not
  relative to their patch's median (ablation);
- ``forward_projected_reference``: the forward pass from frame 0's hull reference with every
  vertex moved to its closest point on the truth's frame-0 surface (a control: what a perfect
  carving of this reference, same vertices and faces, would reach);
- ``forward_truth_reference``: the forward pass from the *truth's* frame-0 mesh decimated to the
  same vertex count instead of frame 0's hull (a control: what the hulls as data allow a
  perfect reference; error of a vertex against its own truth vertex). Its vertices *are* truth
  vertices, so the nearest-vertex metric gives it no frame-0 offset at all, while any other
  reference's vertices lie between the truth's (edges ~2 cm: about 7 mm tangential offset on
  these meshes); hence the second metric.

Per row: mean / worst-frame vertex error in % of height (frame-0 correspondence: each vertex
stands for its nearest truth vertex at frame 0, as ``mvtrack eval``), first and last tenth,
frame 0's, jitter over the truth's; the same mean / worst / tenths / frame 0 with the
*surface-point* correspondence (each vertex stands for its closest point on the truth's frame-0
surface, carried by its barycentric coordinates: no vertex-spacing floor); and the CPU seconds
of each pass per frame. ``--first N`` tracks the first N frames of the scene only (the crane's
175-frame scene, 90 frames).

The scene and recon run are made in ``--work`` when missing (``bench_realmotion.prepare``).

Usage: ``python bench/bench_both_ways.py [SOURCE] [--frames 60] [--work DIR] [--out J]`` (the scene
arguments of ``bench_realmotion.py``: the built-in dancer, 60 frames, by default).
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import bench_realmotion as br  # noqa: E402
from common import headline, write_result  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    br.scene_arguments(ap)
    ap.add_argument("--first", type=int, default=0, help="track only the scene's first N frames (0: all)")
    ap.add_argument("--out")
    args = ap.parse_args()
    from mvtrack.eval.geometry import jitter
    from mvtrack.track import SequenceTracker, build_reference
    from mvtrack.track.deform import Motions
    from mvtrack.track.sequence import SequenceState

    from mvtrack.config import load_config

    Path(args.work).mkdir(parents=True, exist_ok=True)
    scene, run = br.prepare(args.source, Path(args.work), args.frames, args.degrade, args.segmentation)
    frames, obs, hulls, truth, _, bounds = br.load_run(scene, run)
    if args.first:
        frames, truth = frames[:args.first], truth[:args.first]
    # the geometry-only tracker, explicitly: the passes get no appearance anchors (the study
    # predates them; both passes' fusion is measured on the hulls alone)
    cfg = load_config(preset="default").replace("track", appearance_weight=0.0)
    detail = dataclasses.replace(cfg.detail, enabled=False)
    # the uncarved hull reference (the carving is measured below, from this forward pass)
    ref, meta = build_reference(dataclasses.replace(cfg.sequence, reference_carving=False), frames,
                                hull=lambda t: hulls[t], points=lambda t: obs[t])

    def one_pass(start, state=None, reference=ref):
        st = SequenceTracker(reference, frames, start=start, track=cfg.track, sequence=cfg.sequence,
                             refine=cfg.refine, detail=detail, bounds=bounds)
        if state is not None:
            st.state = state
        c0 = time.process_time()
        outcomes = {t: st.step(*obs[t], frame=t) for t in st.order}
        st.ok = {t: o.status.value == "ok" for t, o in outcomes.items()}
        return st, {t: o.motions for t, o in outcomes.items()}, (time.process_time() - c0) / len(frames)

    from mvtrack.recon.meshio import read_mesh
    from mvtrack.track.reference import reference_from_mesh

    fst, fwd, cpu_f = one_pass(meta["frame"])
    truth_faces = read_mesh(scene / "gt" / "meshes" / f"{frames[0]:06d}.ply")[1]
    true_ref = reference_from_mesh(np.asarray(truth[0], dtype=np.float64), np.asarray(truth_faces, dtype=np.int64),
                                   target_vertices=cfg.sequence.reference_vertices)
    tst, tru, _ = one_pass(frames[0], reference=true_ref)
    from mvtrack.track import Reference
    from mvtrack.track.carving import CARVE_QUANTILE
    from mvtrack.track.reference import carve_reference, outside_distances

    # what track.carving.ReferenceCarver does with its own first pass (the same EM-only
    # forward pass as this one): outside distances of the frames tracked ok, then the carving
    c0 = time.process_time()
    nan = np.full(len(ref.vertices), np.nan)
    outside = np.stack([outside_distances(fst.tracker.vertices_of(fwd[t]), *obs[t]) if fst.ok[t] else nan
                        for t in frames])
    carved_v, depth = carve_reference(ref.vertices, ref.faces, outside, groups=fst.tracker.patches.labels,
                                      quantile=CARVE_QUANTILE)
    carve_s = time.process_time() - c0
    carved = Reference(carved_v, ref.faces)
    cst, car, cpu_c = one_pass(meta["frame"], reference=carved)
    # ablation: the distances as they are, not relative to their patch's
    absolute = Reference(carve_reference(ref.vertices, ref.faces, outside, quantile=CARVE_QUANTILE)[0], ref.faces)
    ast, ab, _ = one_pass(meta["frame"], reference=absolute)
    projected = Reference(closest_on_surface(truth[0], truth_faces, ref.vertices)[2], ref.faces)
    pst, pro, _ = one_pass(meta["frame"], reference=projected)
    last = fwd[frames[-1]]
    _, bwd, cpu_b = one_pass(frames[-1], SequenceState(last.rotations.copy(), last.centres.copy()))
    tr = fst.tracker
    lab, n_p = tr.patches.labels, tr.patches.n_patches
    cap = tr.config.sigma0 * tr.mean_edge
    rows = {k: [] for k in ("forward", "backward", "fused_by_fit", "average")}
    backward_share = []
    for t in frames:
        vf, vb = tr.vertices_of(fwd[t]), tr.vertices_of(bwd[t])
        tree = cKDTree(obs[t][0])
        score = [np.bincount(lab, np.minimum(tree.query(v, distance_upper_bound=cap)[0], cap), n_p) for v in (vf, vb)]
        pick = score[1] < score[0]
        backward_share.append(float(pick.mean()))
        fused = Motions(np.where(pick[:, None, None], bwd[t].rotations, fwd[t].rotations),
                        np.where(pick[:, None], bwd[t].centres, fwd[t].centres))
        for k, v in (("forward", vf), ("backward", vb), ("fused_by_fit", tr.vertices_of(fused)),
                     ("average", 0.5 * (vf + vb))):
            rows[k].append(v)
    k0 = frames.index(meta["frame"])
    height = float(np.ptp(truth[k0][:, 2]))
    pct = lambda x: round(100 * float(x) / height, 3)  # noqa: E731
    q = max(1, len(frames) // 10)
    result = {"source": args.source, "frames": args.frames, "first": args.first or len(frames), "degrade": args.degrade,
              "segmentation": args.segmentation, "what": "EM only (no surface detail, no temporal smoothing)",
              "code": subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                     capture_output=True, text=True).stdout.strip(),
              "cpu_s_per_frame": {"forward": round(cpu_f, 3), "backward": round(cpu_b, 3),
                                  "carved_second_pass": round(cpu_c, 3),
                                  "carving": round(carve_s / len(frames), 4)},
              "carving": {"quantile": CARVE_QUANTILE, "depth_mean_mm": round(1000 * float(depth.mean()), 2),
                          "depth_max_mm": round(1000 * float(depth.max()), 2),
                          "vertices_moved_over_1cm": round(float(np.mean(depth > 0.01)), 4)},
              "backward_patch_share_mean": round(float(np.mean(backward_share)), 3), "rows": []}
    truth_faces_k0 = read_mesh(scene / "gt" / "meshes" / f"{frames[k0]:06d}.ply")[1]

    def row_of(name, v, rest):
        """Both correspondences of a row: tracked vertices v (T, V, 3) of the reference ``rest``."""
        _, index = cKDTree(truth[k0]).query(rest)
        nearest = np.linalg.norm(v - truth[:, index], axis=2).mean(axis=1)
        tri, bary, _ = closest_on_surface(truth[k0], truth_faces_k0, rest)
        points = np.einsum("vk,tvkd->tvd", bary, truth[:, truth_faces_k0[tri]])
        surface = np.linalg.norm(v - points, axis=2).mean(axis=1)
        j = jitter(v, truth, index)
        r = {"pass": name}
        for tag, pf in (("", nearest), ("surface_point_", surface)):
            r.update({f"{tag}vertex_error_mean_pct_height": pct(pf.mean()),
                      f"{tag}worst_frame_pct_height": pct(pf.max()),
                      f"{tag}first_tenth_pct_height": pct(pf[:q].mean()),
                      f"{tag}last_tenth_pct_height": pct(pf[-q:].mean()),
                      f"{tag}frame0_pct_height": pct(pf[k0])})
        r["worst_frame"] = int(frames[int(np.argmax(nearest))])
        r["jitter_ratio_to_truth"] = round(float(j.tracked.mean() / j.truth.mean()), 3)
        r["per_frame_error_pct_height"] = [pct(x) for x in nearest]
        return r

    for name, vs in rows.items():
        result["rows"].append(row_of(name, np.stack(vs), ref.vertices))
    for name, st_, motions, rest in (("forward_carved_reference", cst, car, carved.vertices),
                                     ("forward_carved_reference_absolute", ast, ab, absolute.vertices),
                                     ("forward_projected_reference", pst, pro, projected.vertices),
                                     ("forward_truth_reference", tst, tru, true_ref.vertices)):
        result["rows"].append(row_of(name, np.stack([st_.tracker.vertices_of(motions[t]) for t in frames]), rest))
    by = {r["pass"]: r for r in result["rows"]}

    def row(name, method):
        return {"method": method, "value": by[name]["vertex_error_mean_pct_height"],
                "last_tenth_pct_height": by[name]["last_tenth_pct_height"]}

    result["headline"] = headline(
        f"tracking both ways ({Path(args.source).stem}, {len(frames)} frames, EM only)",
        "mean vertex error, % of height",
        [row("forward", "forward (shipped)"), row("fused_by_fit", "forward + backward fused by fit"),
         row("forward_carved_reference", "forward from the reference carved by a first pass")],
        [row("average", "mean of the two passes (control)"),
         row("forward_projected_reference", "forward from the reference projected onto the truth (control)"),
         row("forward_truth_reference", "forward from the truth's frame-0 mesh (control)")])
    write_result(result, args.out)
    return 0


def closest_on_surface(vertices: np.ndarray, faces: np.ndarray, x: np.ndarray, k: int = 8):
    """Closest point of each ``x`` on the mesh (among the faces around its k nearest vertices):
    ``(face, barycentrics (N, 3), point (N, 3))``."""
    from trimesh.triangles import closest_point, points_to_barycentric

    faces = np.asarray(faces, dtype=np.int64)
    owner = np.argsort(faces.ravel(), kind="stable") // 3  # faces sorted by vertex
    counts = np.bincount(faces.ravel(), minlength=len(vertices))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    around = np.full((len(vertices), counts.max()), -1)
    for c in range(counts.max()):
        has = counts > c
        around[has, c] = owner[starts[has] + c]
    _, nn = cKDTree(vertices).query(x, k=k)
    cand = around[nn].reshape(len(x), -1)
    cand = np.where(cand >= 0, cand, cand.max(axis=1, keepdims=True))
    cp = closest_point(vertices[faces[cand.ravel()]], np.repeat(x, cand.shape[1], axis=0)).reshape(len(x), -1, 3)
    b = np.linalg.norm(cp - x[:, None], axis=2).argmin(axis=1)
    face, point = cand[np.arange(len(x)), b], cp[np.arange(len(x)), b]
    return face, points_to_barycentric(vertices[faces[face]], point), point


if __name__ == "__main__":
    raise SystemExit(main())
