"""Where a tracked sequence's error lives: along the surface or off it, and per body part, how
much of it is the part turning about its own long axis (twist), the motion a visual hull
cannot show for a near-cylindrical limb.

Reads a ``bench/bench_realmotion.py`` run (same SOURCE / --frames / --degrade /
--segmentation / --work; the saved ``<run>_<variant>.npz`` of each ``--variants``, tracked by
``bench_realmotion.run_variant`` first when missing, so this bench runs on its own) and the
scene's truth. Scored as ``mvtrack eval`` does: each tracked vertex stands for its nearest truth
vertex at the reference frame.

Per variant:

- the error split in the truth vertex's frame: |normal| and |tangential| parts (mean over
  vertices and frames, % of the subject's height);
- ``--parts`` body parts (k-means of the truth trajectories of the tracked vertices, seeded):
  per part and frame the rigid motions (Kabsch) from the reference frame to the truth and to the
  tracked vertices; their difference ``R_err = R_track R_truth^T`` as an angle, how well its
  axis lines up with the part's long axis at that frame (|cos|: 1 = a pure twist), the twist
  of the truth and of the track about that axis (swing-twist decomposition) and the part's
  centroid error;
- ``within_parts``: the error left when each part's tracked vertices are moved rigidly onto
  its truth (Kabsch): what is not the parts' rigid motion;
- the counterfactual ``error_without_twist``: each part's tracked vertices turned back by
  its twist error about its own axis through its centroid (what a tracker would score that
  erred in nothing but twist), per part, over all vertices and over the limb segments (parts
  at least ``LIMB_ELONGATION`` times longer than wide);
- ``--em-from-truth A-B``: for frames A..B, the geometry-only EM of the frame started from the
  truth's own pose at that frame (the ``default`` run's reference, each patch moved by the
  rigid fit of its truth vertices): if the EM's optimum on these observations were the truth,
  it would stay there; the error and the limbs' twist error before and after say how far it
  moves. ``em_from_truth_perfect_data``: the same with the truth's own mesh as the reference and
  points sampled on the truth's meshes as the observations (nothing of the recon).

Usage: ``python bench/bench_error_modes.py SOURCE --frames N --work DIR [--variants default,...]
[--parts 12] [--reference-frame 0] [--em-from-truth A-B] --out J --plot P``. Prints JSON.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from common import code_version, headline, write_result  # noqa: E402
from scipy.cluster.vq import kmeans2
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent.parent
# a part whose first principal extent is at least this times its second is a limb segment
LIMB_ELONGATION = 1.7
sys.path.insert(0, str(ROOT))

from bench_realmotion import load_run, prepare, run_variant, scene_arguments  # noqa: E402


def _quat_w_xyz(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T,) w and (T, 3) xyz of the unit quaternions of rotations (T, 3, 3), w >= 0."""
    from mvtrack.geometry import axis_angle_from_rotations

    aa = axis_angle_from_rotations(r)
    ang = np.linalg.norm(aa, axis=1)
    axis = aa / np.maximum(ang, 1e-12)[:, None]
    return np.cos(ang / 2), np.sin(ang / 2)[:, None] * axis


def twist_about(r: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(T,) signed twist angle (radians) of rotations (T, 3, 3) about unit axes (T, 3): the
    twist of the swing-twist decomposition r = swing * twist."""
    w, v = _quat_w_xyz(r)
    return 2 * np.arctan2(np.sum(v * axis, axis=1), w)


def rotate_about(points: np.ndarray, centre: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """(n, 3) points turned by ``angle`` about the line through ``centre`` along unit ``axis``."""
    from mvtrack.geometry import rotations_from_axis_angle

    r = rotations_from_axis_angle((axis * angle)[None])[0]
    return (points - centre) @ r.T + centre


def trajectory_parts(truth_at: np.ndarray, n_parts: int) -> np.ndarray:
    """(V,) int part labels: k-means (seeded) of the vertices' truth trajectories (T, V, 3)."""
    _, labels = kmeans2(truth_at.transpose(1, 0, 2).reshape(truth_at.shape[1], -1), n_parts, seed=0, minit="++")
    return labels


def decompose(tracked: np.ndarray, truth_at: np.ndarray, truth_normals: np.ndarray, k0: int,
              n_parts: int, height: float, labels: np.ndarray | None = None) -> dict:
    """The record above for tracked (T, V, 3) against truth_at (T, V, 3), its vertex normals
    (T, V, 3), reference frame index k0; ``labels`` (V,) the parts (``trajectory_parts`` of
    ``truth_at`` when None)."""
    from mvtrack.geometry import axis_angle_from_rotations, rigid_fits

    pct = lambda x: round(100 * float(x) / height, 3)  # noqa: E731
    err = tracked - truth_at
    normal = np.abs(np.sum(err * truth_normals, axis=2))
    tangential = np.linalg.norm(err - np.sum(err * truth_normals, axis=2)[..., None] * truth_normals, axis=2)
    n_t = len(tracked)
    if labels is None:
        labels = trajectory_parts(truth_at, n_parts)
    untwisted, registered = tracked.copy(), tracked.copy()
    kept = [p for p in range(n_parts) if np.count_nonzero(labels == p) >= 10]
    in_kept = np.isin(labels, kept)
    groups = np.searchsorted(kept, labels[in_kept])
    # per frame, every kept part's rigid fit at once (Kabsch): reference frame -> truth, -> track,
    # and track -> truth (the registration of the error within the parts)
    fits = {key: [rigid_fits(groups, len(kept), x0, x1) for x0, x1 in pairs] for key, pairs in (
        ("truth", [(truth_at[k0, in_kept], truth_at[t, in_kept]) for t in range(n_t)]),
        ("track", [(truth_at[k0, in_kept], tracked[t, in_kept]) for t in range(n_t)]),
        ("register", [(tracked[t, in_kept], truth_at[t, in_kept]) for t in range(n_t)]))}
    rows = []
    for g, p in enumerate(kept):
        sel = labels == p
        a = truth_at[k0, sel]
        # long axis at the reference frame: the first principal direction of the part
        _, s, vt = np.linalg.svd(a - a.mean(axis=0), full_matrices=False)
        vt[0] *= np.sign(vt[0][np.argmax(np.abs(vt[0]))])  # signed twists: the axis's largest component > 0
        elongation = float(s[0] / max(s[1], 1e-12))
        r_truth = np.stack([f[0][g] for f in fits["truth"]])
        r_track = np.stack([f[0][g] for f in fits["track"]])
        c_truth = np.stack([f[2][g] for f in fits["truth"]])
        c_track = np.stack([f[2][g] for f in fits["track"]])
        axis_t = np.einsum("tij,j->ti", r_truth, vt[0])  # the long axis where the truth has it
        r_err = r_track @ r_truth.transpose(0, 2, 1)
        aa = axis_angle_from_rotations(r_err)
        ang = np.linalg.norm(aa, axis=1)
        align = np.abs(np.sum(aa / np.maximum(ang, 1e-12)[:, None] * axis_t, axis=1))
        tw_truth = twist_about(r_truth, np.broadcast_to(vt[0], (n_t, 3)))
        tw_track = twist_about(r_track, np.broadcast_to(vt[0], (n_t, 3)))
        tw_err = twist_about(r_err, axis_t)
        for t, (r_reg, m_from, m_to) in enumerate(fits["register"]):
            registered[t, sel] = (tracked[t, sel] - m_from[g]) @ r_reg[g].T + m_to[g]
            # the counterfactual: the tracked part turned back by its twist error about its own axis
            untwisted[t, sel] = rotate_about(tracked[t, sel], c_track[t], axis_t[t], -tw_err[t])
        part_err = np.linalg.norm(err[:, sel], axis=2)
        w = int(np.argmax(ang))
        rows.append({
            "part": p, "vertices": int(sel.sum()), "elongation": round(elongation, 2),
            "height_of_centroid_pct": round(100 * float(a[:, 2].mean() - truth_at[k0][:, 2].min()) / height, 1),
            "error_mean_pct_height": pct(part_err.mean()),
            "centroid_error_mean_cm": round(100 * float(np.linalg.norm(c_track - c_truth, axis=1).mean()), 2),
            "rotation_error_mean_deg": round(float(np.degrees(ang).mean()), 1),
            "rotation_error_max_deg": round(float(np.degrees(ang[w])), 1), "worst_frame_index": w,
            "axis_alignment_at_worst": round(float(align[w]), 3),
            "axis_alignment_mean": round(float(np.sum(align * ang) / max(ang.sum(), 1e-12)), 3),
            "twist_truth_at_worst_deg": round(float(np.degrees(tw_truth[w])), 1),
            "twist_track_at_worst_deg": round(float(np.degrees(tw_track[w])), 1),
            "error_without_twist_pct_height": pct(np.linalg.norm(untwisted[:, sel] - truth_at[:, sel], axis=2).mean()),
            "limb": elongation >= LIMB_ELONGATION,
            "per_frame_twist_truth_deg": [round(float(x), 1) for x in np.degrees(np.unwrap(tw_truth))],
            "per_frame_twist_track_deg": [round(float(x), 1) for x in np.degrees(np.unwrap(tw_track))],
            "per_frame_twist_error_deg": [round(float(x), 1) for x in np.degrees(tw_err)],
        })
    limb = np.isin(labels, [r["part"] for r in rows if r["limb"]])
    e_untwisted = np.linalg.norm(untwisted - truth_at, axis=2)
    return {
        "vertex_error_mean_pct_height": pct(np.linalg.norm(err, axis=2).mean()),
        "normal_error_mean_pct_height": pct(normal.mean()),
        "tangential_error_mean_pct_height": pct(tangential.mean()),
        "per_frame_normal_pct_height": [pct(x) for x in normal.mean(axis=1)],
        "per_frame_tangential_pct_height": [pct(x) for x in tangential.mean(axis=1)],
        "vertex_error_without_twist_mean_pct_height": pct(e_untwisted.mean()),
        # each part's tracked vertices moved rigidly onto its truth (Kabsch): the error within the parts
        "vertex_error_within_parts_mean_pct_height": pct(np.linalg.norm(registered - truth_at, axis=2).mean()),
        "limb_vertex_fraction": round(float(limb.mean()), 3),
        "limb_error_mean_pct_height": pct(np.linalg.norm(err[:, limb], axis=2).mean()) if limb.any() else None,
        "limb_error_without_twist_mean_pct_height": pct(e_untwisted[:, limb].mean()) if limb.any() else None,
        "per_frame_error_without_twist_pct_height": [pct(x) for x in e_untwisted.mean(axis=1)],
        "parts": sorted(rows, key=lambda r: -r["error_mean_pct_height"]),
    }


def em_from_truth(reference, obs: dict, frames: list, truth_at: np.ndarray, k0: int, which: list,
                  labels: np.ndarray, height: float, bounds) -> list[dict]:
    """Per frame t in ``which``: the geometry-only EM of frame t (``Tracker.track_frame``, the
    preset's [track] without the anchors) started from the truth's pose at t (each patch moved by the rigid fit of
    its truth vertices from the reference frame to t); the mean vertex error and the limb parts'
    twist error at the start and after the EM."""
    from mvtrack.geometry import rigid_fits
    from mvtrack.track.deform import Motions
    from mvtrack.track.em import Tracker

    from mvtrack.config import load_config

    # the data term's own optimum: the geometry-only EM (no anchors are given to it)
    tracker = Tracker(reference, load_config(preset="default").replace("track", appearance_weight=0.0).track,
                      bounds=bounds)
    rest = tracker.rest_motions()
    starts, ends, iters = [], [], []
    for t in which:
        i = frames.index(t)
        r, m_from, m_to = rigid_fits(tracker.patches.labels, tracker.patches.n_patches, truth_at[k0], truth_at[i])
        start = Motions(r, np.einsum("pij,pj->pi", r, rest.centres - m_from) + m_to)
        res = tracker.track_frame(*obs[t], start)
        starts.append(tracker.vertices_of(start)), ends.append(res.vertices), iters.append(res.iterations)
    truth_rows = np.stack([truth_at[k0]] + [truth_at[frames.index(t)] for t in which])
    split = {}
    for name, rows in (("start", starts), ("after_em", ends)):
        rec = decompose(np.stack([truth_at[k0]] + rows), truth_rows, np.zeros_like(truth_rows), 0,
                        int(labels.max()) + 1, height, labels=labels)
        split[name] = {p["part"]: p["per_frame_twist_error_deg"][1:] for p in rec["parts"] if p["limb"]}
    pct = lambda x: round(100 * float(x) / height, 3)  # noqa: E731
    return [{"frame": t, "iterations": iters[j],
             "start_error_pct_height": pct(np.linalg.norm(starts[j] - truth_rows[j + 1], axis=1).mean()),
             "after_em_error_pct_height": pct(np.linalg.norm(ends[j] - truth_rows[j + 1], axis=1).mean()),
             "limb_twist_error_start_deg": {p: v[j] for p, v in split["start"].items()},
             "limb_twist_error_after_em_deg": {p: v[j] for p, v in split["after_em"].items()}}
            for j, t in enumerate(which)]


def perfect_data_probe(truth: np.ndarray, truth_faces: np.ndarray, frames: list, k0: int, which: list,
                       n_parts: int, height: float, bounds) -> list[dict]:
    """``em_from_truth`` with nothing of the recon: the truth's reference-frame mesh as the
    reference (``reference_from_mesh``, the preset's vertex count) and 10k points sampled on the
    truth's mesh of each frame as the observations."""
    from mvtrack.geometry import vertex_normals
    from mvtrack.recon.mesh import sample_points
    from mvtrack.track.reference import reference_from_mesh

    from mvtrack.config import load_config

    n_ref = load_config(preset="default").sequence.reference_vertices
    ref = reference_from_mesh(truth[k0], truth_faces, target_vertices=n_ref)
    _, index = cKDTree(truth[k0]).query(ref.vertices)
    obs = {}
    for t in which:
        x = truth[frames.index(t)]
        obs[t] = sample_points(x, truth_faces, vertex_normals(x, truth_faces), 10_000, np.random.default_rng([0, t]))
    return em_from_truth(ref, obs, frames, truth[:, index], k0, which,
                         trajectory_parts(truth[:, index], n_parts), height, bounds)


def plot(result: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    variants = result["variants"]
    fig, axes = plt.subplots(len(variants), 1, figsize=(9, 3.2 * len(variants)), squeeze=False)
    for ax, (name, rec) in zip(axes[:, 0], variants.items()):
        for part in (p for p in rec["parts"] if p["limb"]):
            ax.plot(part["per_frame_twist_error_deg"],
                    label=f"part {part['part']} ({part['height_of_centroid_pct']:.0f}% up, "
                          f"{part['error_mean_pct_height']:.2f}%)")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_title(f"{result['sequence']} {name}: twist error of the limb parts about their long axis")
        ax.set_xlabel("frame index")
        ax.set_ylabel("tracked minus truth, deg")
        ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main() -> int:
    from mvtrack.geometry import vertex_normals

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    scene_arguments(ap)
    ap.add_argument("--variants", default="default")
    ap.add_argument("--parts", type=int, default=12)
    ap.add_argument("--reference-frame", type=int, default=0,
                    help="the run's reference frame (bench_realmotion's reference_frame; 0 on every sequence)")
    ap.add_argument("--em-from-truth", metavar="A-B",
                    help="frames A..B: the geometry-only EM started from the truth's pose, with the default run's "
                         "reference")
    ap.add_argument("--out")
    ap.add_argument("--plot")
    args = ap.parse_args()
    work = Path(args.work)
    scene, run = prepare(args.source, work, args.frames, args.degrade, args.segmentation)
    frames, obs, _, truth, truth_faces, bounds = load_run(scene, run)
    if args.reference_frame not in frames:
        raise SystemExit(f"--reference-frame {args.reference_frame}: not a frame of {run}")
    k0 = frames.index(args.reference_frame)
    result = {"bench": "error_modes", "sequence": scene.name, "segmentation": args.segmentation,
              "parts": args.parts, "code": code_version(), "variants": {}}
    for name in args.variants.split(","):
        path = work / f"{run.name}_{name}.npz"
        saved = np.load(path) if path.is_file() else None
        if saved is None or (args.em_from_truth and name == "default" and "reference_vertices" not in saved):
            print(f"no {path.name} (with its reference) in {work}: tracking bench_realmotion's {name!r} variant",
                  file=sys.stderr)
            run_variant(name, str(scene), str(run), False, str(work))
            saved = np.load(path)
        tracked = saved["vertices"]
        if tracked.shape[0] != len(frames):
            raise SystemExit(f"{path}: {tracked.shape[0]} frames, the run has {len(frames)}")
        _, index = cKDTree(truth[k0]).query(tracked[k0])
        normals = np.stack([vertex_normals(truth[i], truth_faces)[index] for i in range(len(frames))])
        height = float(np.ptp(truth[k0][:, 2]))
        labels = trajectory_parts(truth[:, index], args.parts)
        result["variants"][name] = decompose(tracked, truth[:, index], normals, k0, args.parts, height, labels=labels)
        result["variants"][name]["reference_frame_index"] = k0
        if args.em_from_truth and name == "default":
            from mvtrack.track.mesh import Reference

            a, b = (int(x) for x in args.em_from_truth.split("-"))
            result["em_from_truth"] = em_from_truth(
                Reference(saved["reference_vertices"], saved["faces"]), obs, frames, truth[:, index], k0,
                [t for t in frames if a <= t <= b], labels, height, bounds)
            result["em_from_truth_perfect_data"] = perfect_data_probe(
                truth, truth_faces, frames, k0, [t for t in frames if a <= t <= b], args.parts, height, bounds)
    d = result["variants"].get("default")
    if d is not None:
        rows = [{"method": "ours (default)", "value": d["vertex_error_mean_pct_height"]},
                {"method": "ours, the parts' twist removed (counterfactual)",
                 "value": d["vertex_error_without_twist_mean_pct_height"]},
                {"method": f"ours, the error within {args.parts} rigid parts",
                 "value": d["vertex_error_within_parts_mean_pct_height"]}]
        for key, label in (("em_from_truth", "the run's hulls"), ("em_from_truth_perfect_data", "perfect data")):
            if key in result:
                worst = max(result[key], key=lambda r: r["after_em_error_pct_height"])
                rows.append({"method": f"one EM from the truth's own pose, {label}, worst frame",
                             "value": worst["after_em_error_pct_height"], "frames": str(worst["frame"])})
        silhouettes = "exact silhouettes" if args.segmentation == "given" else "from the videos"
        result["headline"] = headline(f"where the default tracker's error lives, {scene.name}, {silhouettes}",
                                      "mean vertex error, % of height", rows)
    write_result(result, args.out)
    if args.plot:
        plot(result, args.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
