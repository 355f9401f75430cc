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
- ``forward_truth_reference``: the forward pass from the *truth's* frame-0 mesh decimated to the
  same vertex count instead of frame 0's hull (a control: what the hulls as data allow a
  perfect reference; error of a vertex against its own truth vertex).

Per row: mean / worst-frame vertex error in % of height (frame-0 correspondence), first and last
tenth, jitter over the truth's; and the CPU seconds of each pass per frame.

The scene and recon run are made in ``--work`` when missing (``bench_realmotion.prepare``).

Usage: ``python bench/bench_both_ways.py [SOURCE] [--frames 60] [--work DIR] [--out J]`` (the scene
arguments of ``bench_realmotion.py``: the built-in dancer, 60 frames, by default).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import bench_realmotion as br  # noqa: E402
from common import headline  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    br.scene_arguments(ap)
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
    cfg = load_config(preset="default")
    detail = dataclasses.replace(cfg.detail, enabled=False)
    ref, meta = build_reference(cfg.sequence, frames, hull=lambda t: hulls[t], points=lambda t: obs[t])

    def one_pass(start, state=None, reference=ref):
        st = SequenceTracker(reference, frames, start=start, track=cfg.track, sequence=cfg.sequence,
                             refine=cfg.refine, detail=detail, bounds=bounds)
        if state is not None:
            st.state = state
        c0 = time.process_time()
        motions = {t: st.step(*obs[t], frame=t).motions for t in st.order}
        return st, motions, (time.process_time() - c0) / len(frames)

    from mvtrack.recon.meshio import read_mesh
    from mvtrack.track.reference import reference_from_mesh

    fst, fwd, cpu_f = one_pass(meta["frame"])
    truth_faces = read_mesh(scene / "gt" / "meshes" / f"{frames[0]:06d}.ply")[1]
    true_ref = reference_from_mesh(np.asarray(truth[0], dtype=np.float64), np.asarray(truth_faces, dtype=np.int64),
                                   target_vertices=cfg.sequence.reference_vertices)
    tst, tru, _ = one_pass(frames[0], reference=true_ref)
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
    _, index = cKDTree(truth[k0]).query(ref.vertices)
    height = float(np.ptp(truth[k0][:, 2]))
    pct = lambda x: round(100 * float(x) / height, 3)  # noqa: E731
    q = max(1, len(frames) // 10)
    _, true_index = cKDTree(truth[0]).query(true_ref.vertices)
    v_true = np.stack([tst.tracker.vertices_of(tru[t]) for t in frames])
    control = np.linalg.norm(v_true - truth[:, true_index], axis=2).mean(axis=1)
    result = {"source": args.source, "frames": args.frames, "degrade": args.degrade,
              "segmentation": args.segmentation, "what": "EM only (no surface detail, no temporal smoothing)",
              "code": subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                     capture_output=True, text=True).stdout.strip(),
              "cpu_s_per_frame": {"forward": round(cpu_f, 3), "backward": round(cpu_b, 3)},
              "backward_patch_share_mean": round(float(np.mean(backward_share)), 3), "rows": []}
    for name, vs in rows.items():
        v = np.stack(vs)
        per_frame = np.linalg.norm(v - truth[:, index], axis=2).mean(axis=1)
        j = jitter(v, truth, index)
        result["rows"].append({"pass": name, "vertex_error_mean_pct_height": pct(per_frame.mean()),
                               "worst_frame_pct_height": pct(per_frame.max()),
                               "first_tenth_pct_height": pct(per_frame[:q].mean()),
                               "last_tenth_pct_height": pct(per_frame[-q:].mean()),
                               "jitter_ratio_to_truth": round(float(j.tracked.mean() / j.truth.mean()), 3)})
    j = jitter(v_true, truth, true_index)
    result["rows"].append({"pass": "forward_truth_reference", "vertex_error_mean_pct_height": pct(control.mean()),
                           "worst_frame_pct_height": pct(control.max()),
                           "first_tenth_pct_height": pct(control[:q].mean()),
                           "last_tenth_pct_height": pct(control[-q:].mean()),
                           "jitter_ratio_to_truth": round(float(j.tracked.mean() / j.truth.mean()), 3)})
    by = {r["pass"]: r for r in result["rows"]}

    def row(name, method):
        return {"method": method, "value": by[name]["vertex_error_mean_pct_height"],
                "last_tenth_pct_height": by[name]["last_tenth_pct_height"]}

    result["headline"] = headline(
        f"tracking both ways ({Path(args.source).stem}, {args.frames} frames, EM only)",
        "mean vertex error, % of height",
        [row("forward", "forward (shipped)"), row("fused_by_fit", "forward + backward fused by fit")],
        [row("average", "mean of the two passes (control)"),
         row("forward_truth_reference", "forward from the truth's frame-0 mesh (control)")])
    text = json.dumps(result, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
