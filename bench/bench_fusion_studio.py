"""Occupancy fusion vs the exact hull on the real 4-camera studio video (uu-sitting-person, issue 16).

Imports the set as ``bench/bench_realdata_studio.py`` does (``mvtrack import opencv --units mm
--link``, the reference masks beside), takes every ``--every``-th frame (its ``subset_scene``),
and runs ``mvtrack recon`` with that bench's settings (default preset, ``--segmentation plate``
from the videos and plates, ``--floor-z 0``, ``--lookup-table``) once per carving method
(``[carving] method = "exact"`` and ``"probabilistic"``, ``METHODS``). Per method, against the set's
reference masks (per camera: mean and worst frame):

- IoU of our silhouettes (``run/silhouettes/``: the thresholded segmentation after the
  consistency step, what eval compares with);
- IoU of the hull's silhouette (the recon mesh rasterised through the camera), its coverage
  of the reference mask and its silhouette error (|rendered XOR reference| / |reference|);
- seconds per frame of the recon (wall, and CPU of the recon process).

Usage: ``python bench/bench_fusion_studio.py [DATA] [--every 40] [--work DIR]``. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_fusion import former_false_positive

ROOT = Path(__file__).resolve().parent.parent
# carving variants: [carving] keys written to the run's config file (probabilistic: with the plate
# check, a view whose plate model fails it fuses its binary mask; unchecked: every view's probabilities;
# former_prior: the default false-positive prior before c7e5262 on these 4 views, 0.20: the other three
# views' certain foreground weighs 7 log 2 together; the default now gives each at most log 2, fp = 0.5)
FORMER_FALSE_POSITIVE = round(former_false_positive(4), 6)
METHODS = {"exact": {"method": "exact"}, "probabilistic": {"method": "probabilistic"},
           "probabilistic_unchecked": {"method": "probabilistic", "plate_check": False},
           "probabilistic_former_prior": {"method": "probabilistic", "false_positive": FORMER_FALSE_POSITIVE}}


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def recon(scene: Path, run: Path, method: str) -> dict:
    """``mvtrack recon`` of ``scene`` into ``run`` with ``[carving] method``; its wall and CPU seconds."""
    run.mkdir(parents=True, exist_ok=True)
    cfg = run.parent / f"{run.name}.toml"
    keys = "".join(f"{k} = {json.dumps(v)}\n" for k, v in METHODS[method].items())
    cfg.write_text(f"[carving]\n{keys}")
    cmd = [sys.executable, "-m", "mvtrack.cli", "recon", str(scene), str(run), "-q", "--segmentation", "plate",
           "--floor-z", "0", "--lookup-table", "--config", str(cfg), "--workers", "1", "--force"]
    w0, c0 = time.perf_counter(), _children_cpu()
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{r.stderr[-2000:]}")
    return {"wall_s": time.perf_counter() - w0, "cpu_s": _children_cpu() - c0}


def plate_checks(run: Path) -> dict:
    """The recon records' plate checks (``plate_check`` per frame and camera): % of the views trusted."""
    recs = json.loads((run / "run.json").read_text()).get("recon", {}).get("frames", {})
    flags = [c["trusted"] for r in recs.values() for c in r.get("plate_check", {}).values()]
    shares = [c["share"] for r in recs.values() for c in r.get("plate_check", {}).values()]
    if not flags:
        return {}
    return {"plate_check_trusted_pct": round(100 * float(np.mean(flags)), 2),
            "plate_check_share_mean": round(float(np.mean(shares)), 4),
            "plate_check_share_min": round(float(np.min(shares)), 4)}


def score(scene_dir: Path, run: Path, frames_src: list[int]) -> dict:
    from mvtrack.recon.fileio import read_mask
    from mvtrack.recon.layout import RunLayout
    from mvtrack.recon.meshio import read_mesh
    from mvtrack.recon.raster import silhouette
    from mvtrack.recon.scene import Scene

    scene = Scene.open(scene_dir)
    lay = RunLayout(run)
    n, c = scene.n_frames, len(scene.cameras)
    sil_iou, hull_iou, hull_cov, hull_err = (np.full((n, c), np.nan) for _ in range(4))
    for t in range(n):
        v, f = read_mesh(lay.recon_mesh(t))
        for k, cam in enumerate(scene.cameras):
            ref = scene.given_mask(cam.name, t)
            ours = read_mask(lay.silhouette(cam.name, t), shape=(cam.height, cam.width))
            hull = silhouette(cam, v, f)
            sil_iou[t, k] = (ours & ref).sum() / max((ours | ref).sum(), 1)
            hull_iou[t, k] = (hull & ref).sum() / max((hull | ref).sum(), 1)
            hull_cov[t, k] = (hull & ref).sum() / max(ref.sum(), 1)
            hull_err[t, k] = (hull ^ ref).sum() / max(ref.sum(), 1)
    scene.close()
    r4 = lambda x: round(float(x), 4)  # noqa: E731
    per_cam = [{"camera": cam.name,
                "silhouette_iou_mean": r4(sil_iou[:, k].mean()), "silhouette_iou_min": r4(sil_iou[:, k].min()),
                "hull_iou_mean": r4(hull_iou[:, k].mean()), "hull_iou_min": r4(hull_iou[:, k].min()),
                "hull_coverage_pct_mean": round(100 * float(hull_cov[:, k].mean()), 2),
                "hull_error_pct_mean": round(100 * float(hull_err[:, k].mean()), 2)}
               for k, cam in enumerate(scene.cameras)]
    return {"per_camera": per_cam,
            "silhouette_iou_mean": r4(sil_iou.mean()), "hull_iou_mean": r4(hull_iou.mean()),
            "hull_iou_worst_camera": r4(hull_iou.mean(0).min()),
            "hull_coverage_pct_mean": round(100 * float(hull_cov.mean()), 2),
            "hull_error_pct_mean": round(100 * float(hull_err.mean()), 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?", default=str(ROOT.parent / "shared" / "realdata" / "uu-sitting-person"))
    ap.add_argument("--every", type=int, default=40, help="every K-th frame of the 426")
    ap.add_argument("--work", help="work directory (kept; default a new one under /tmp: with a fixed default two "
                                   "concurrent runs overwrite each other's run directories)")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from bench.bench_realdata_studio import import_scene, subset_scene
    from bench.common import code_version

    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_fusion_studio_"))
    work.mkdir(parents=True, exist_ok=True)
    load = round(os.getloadavg()[0], 2)
    full = work / "scene"
    import_scene(Path(args.data), full, link=True)
    sub = work / f"every{args.every}"
    frames_src = subset_scene(full, sub, args.every)
    results = {}
    for method in METHODS:
        secs = recon(sub, work / f"run_{method}", method)
        results[method] = {**score(sub, work / f"run_{method}", frames_src),
                           "recon_s_per_frame": round(secs["wall_s"] / len(frames_src), 3),
                           "recon_cpu_s_per_frame": round(secs["cpu_s"] / len(frames_src), 3),
                           **plate_checks(work / f"run_{method}")}
    print(json.dumps({
        "setup": (f"uu-sitting-person, 4 cameras 644x486, {len(frames_src)} of 426 frames (every {args.every}th), "
                  "mvtrack recon: preset default, segmentation plate from the videos + plates, floor_z = 0, "
                  "lookup table; carving exact / probabilistic (plate check) / probabilistic_unchecked / "
                  f"probabilistic_former_prior (false_positive {FORMER_FALSE_POSITIVE}); "
                  "against the reference masks"),
        "git": code_version(), "load_average_at_start": load, "source_frames": frames_src, "results": results,
    }, indent=2))


if __name__ == "__main__":
    main()
