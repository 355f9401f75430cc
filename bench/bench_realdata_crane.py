"""Real human motion with ground truth: the Vlasic et al. "crane" mesh sequence, side by side with
the synthetic dancer.

The crane (10002 vertices, fixed topology, y up, about 1.8 m) becomes a scene with
``mvtrack synth --from-meshes crane.npz --up y`` (8 cameras on a ring, 640x480, mp4 videos over
a textured clean plate), once clean and once with floor shadows (``--degrade shadows=0.6``);
the synthetic dancer (``mvtrack synth dancer``, about 1.75 m) is rendered the same way with the
same number of frames. Each scene goes through ``recon -> track -> eval`` with the default
preset and our segmentation from the videos and the plates (``segmentation.method = "plate"``,
not the exact masks). Per scene: mean and 95th-percentile vertex error of the tracked mesh
against the true vertices (correspondence at frame 0, as ``mvtrack eval``), as metres and %
of the subject's height, and its drift (mean error of the last tenth of the frames over the
first tenth); silhouette error of the hulls and of the tracked mesh (median, p95); the truth's
own motion (median and p99 vertex displacement per frame); seconds per frame per stage.

The crane moves fast (median 2.3 cm per frame over the whole sequence, but only 0.2-0.3 cm
over its first 15 frames): tracking needs consecutive frames, so the subset is the window of
``--frames`` consecutive frames from ``--start`` (default frames 30-59, median motion about
2.5 cm per frame, as the whole sequence; rendering and evaluating take several seconds per
frame for 8 cameras on this machine, four scenes). The window is written as an .npz into the
work directory (under /tmp), never into the repository.

Usage: ``python bench/bench_realdata_crane.py [DATA] [--start 30] [--frames 30] [--work DIR]``
(DATA default: ``../shared/realdata/vlasic-crane`` relative to the repo root). Prints one JSON
object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def synth(source: str, out: Path, *, frames: int, cameras: int, degrade: str | None, up: str | None) -> float:
    from mvtrack.cli import main as cli

    if (out / "scene.json").is_file():
        return 0.0
    cmd = ["synth", *(["--from-meshes", source, "--up", up] if up else [source]), str(out),
           "--frames", str(frames), "--cameras", str(cameras), "--format", "mp4", "-q", "--workers", "2"]
    if degrade:
        cmd += ["--degrade", degrade]
    t0 = time.perf_counter()
    rc = cli(cmd)
    if rc != 0:
        raise SystemExit(f"synth failed ({rc}): {' '.join(cmd)}")
    return time.perf_counter() - t0


def truth_motion(scene: Path, frames: int) -> dict:
    from mvtrack.recon.meshio import read_mesh

    v = np.stack([read_mesh(scene / "gt" / "meshes" / f"{t:06d}.ply")[0] for t in range(frames)])
    step = np.linalg.norm(np.diff(v, axis=0), axis=2)
    return {"vertices": int(v.shape[1]), "median_cm_per_frame": round(100 * float(np.median(step)), 2),
            "p99_cm_per_frame": round(100 * float(np.percentile(step, 99)), 2)}


def row(name: str, out: dict, hull: dict, motion: dict, t_synth: float) -> dict:
    from mvtrack.summary import stage_timings

    t = stage_timings(out)
    gt = out["eval"].get("ground_truth") or {}
    ve, h = gt.get("vertex_error_m") or {}, gt.get("subject_height_m")
    per_frame = np.asarray(gt.get("per_frame_mean_vertex_error_m") or [np.nan])
    k = max(1, len(per_frame) // 10)
    sil, sil_h = out["eval"]["silhouette"]["error"], hull["silhouette"]["error"]
    return {
        "scene": name, "frames": len(per_frame), "subject_height_m": round(h, 3) if h else None,
        "truth_motion_median_cm": motion["median_cm_per_frame"], "truth_motion_p99_cm": motion["p99_cm_per_frame"],
        "vertex_error_mean_cm": round(100 * ve["mean"], 2) if ve else None,
        "vertex_error_p95_cm": round(100 * ve["p95"], 2) if ve else None,
        "vertex_error_mean_pct_height": round(100 * ve["mean"] / h, 2) if ve else None,
        "vertex_error_p95_pct_height": round(100 * ve["p95"] / h, 2) if ve else None,
        "vertex_error_first_tenth_cm": round(100 * float(per_frame[:k].mean()), 2),
        "vertex_error_last_tenth_cm": round(100 * float(per_frame[-k:].mean()), 2),
        "hull_sil_error_median_pct": round(100 * sil_h["median"], 2),
        "tracked_sil_error_median_pct": round(100 * sil["median"], 2),
        "tracked_sil_error_p95_pct": round(100 * sil["p95"], 2),
        "recon_s_per_frame": round(t["recon"]["s_per_frame"], 3),
        "track_s_per_frame": round(t["track"]["s_per_frame"], 3),
        "eval_s_per_frame": round(t["eval"]["s_per_frame"], 3),
        "synth_s": round(t_synth, 1),
        "flagged_frames": sum(r.get("status") in ("no_data", "diverged") for r in out["track"]["frames"].values()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?", default=str(ROOT.parent / "shared" / "realdata" / "vlasic-crane"))
    ap.add_argument("--start", type=int, default=30, help="first crane frame of the window")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--cameras", type=int, default=8)
    ap.add_argument("--work", help="work directory (kept; rendered scenes are reused)")
    ap.add_argument("--only", choices=("crane", "dancer"), help="one subject only")
    args = ap.parse_args()

    from mvtrack.eval.evaluate import evaluate_run

    from mvtrack.config import load_config
    from mvtrack.pipeline import run_pipeline

    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_crane_", dir="/tmp"))
    work.mkdir(parents=True, exist_ok=True)
    crane = np.load(Path(args.data).resolve() / "crane.npz")
    window = crane["vertices"][args.start:args.start + args.frames]
    if len(window) < args.frames:
        raise SystemExit(f"--start {args.start} --frames {args.frames}: the crane has {len(crane['vertices'])} frames")
    npz = str(work / f"crane_{args.start}_{args.frames}.npz")
    np.savez(npz, vertices=window, faces=crane["faces"])
    cfg = load_config(preset="default")
    cfg = dataclasses.replace(cfg, segmentation=dataclasses.replace(cfg.segmentation, method="plate"),
                              eval=dataclasses.replace(cfg.eval, overlay_videos=False))
    cases = [("crane", npz, "y", None), ("crane+shadows", npz, "y", "shadows=0.6"),
             ("dancer", "dancer", None, None), ("dancer+shadows", "dancer", None, "shadows=0.6")]
    rows = []
    for name, source, up, degrade in cases:
        if args.only and not name.startswith(args.only):
            continue
        scene, run = work / name / "scene", work / name / "run"
        t_synth = synth(source, scene, frames=args.frames, cameras=args.cameras, degrade=degrade, up=up)
        if run.exists():
            shutil.rmtree(run)
        out = run_pipeline(scene, run, cfg)
        hull = evaluate_run(run, scene=scene, what="recon", config=cfg.eval)
        rows.append(row(name, out, hull, truth_motion(scene, args.frames), t_synth))
    print(json.dumps({
        "setup": f"{args.cameras} cameras 640x480 on a ring, {args.frames} frames (crane frames "
                 f"{args.start}-{args.start + args.frames - 1}; dancer frames 0-{args.frames - 1}), mp4 videos, "
                 "default preset, segmentation 'plate' from the videos + clean plates; crane from "
                 "mvtrack synth --from-meshes crane.npz --up y, dancer from mvtrack synth dancer",
        "results": rows, "work_dir": str(work),
    }, indent=2))


if __name__ == "__main__":
    main()
