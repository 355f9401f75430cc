"""Tracking on real captured motion, from the first frame: ``track.SequenceTracker`` on the
visual hulls of a rendered mesh sequence, per-frame vertex error against the truth.

A fixed-topology sequence (``../shared/realdata``: crane, pdance, horse-gallop; or the built-in
``dancer``) is rendered by ``mvtrack synth`` (8 ring cameras, 640x480, ``--degrade``), carved by
``mvtrack recon`` (default preset, ``--segmentation given``: the exact silhouettes, or ``plate``:
our segmentation of the videos), then tracked with the default configs exactly as the track
stage does (``tests/mvtrack/test_track_stage.py`` checks that the arrays reproduce the stage),
once per variant: ``default`` and one ablation row per part of the real-motion policy switched
off (``--variants``). Scenes and recon runs live in ``--work`` and are reused.

Per variant: vertex error (each tracked vertex stands for its nearest truth vertex at the
reference frame, as ``mvtrack eval`` does) mean / p95 over all vertices and frames / worst
frame, in % of the subject's height; mean of the first and last tenth of the frames; jitter
ratio (mean |second difference| of the output vertices over the truth's); frames flagged and
recovered; seconds per frame of the track step (EM + recovery + detail); and for ``default``
the median silhouette error (|rendered XOR input| / |input| over cameras and frames, input =
the run's silhouettes) of the EM meshes and of the outputs. Writes ``--out`` JSON and
``--plot`` (per-frame error of every variant).

Usage: ``python bench/bench_realmotion.py SOURCE [--frames 90] [--degrade shadows=0.5]
[--segmentation given] [--variants default,no_recovery,...] [--work DIR] [--out J] [--plot P]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

VARIANTS = {"default": (), "no_prediction": ("prediction",), "no_coarse_to_fine": ("coarse_to_fine",),
            "no_recovery": ("recovery",), "no_smooth_detail": ("smooth_detail",),
            "no_temporal_smoothing": ("temporal_smoothing",),
            "em_only": ("prediction", "coarse_to_fine", "recovery", "smooth_detail", "temporal_smoothing")}


def cli(*args: str) -> None:
    cmd = [sys.executable, "-m", "mvtrack.cli", *args]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{r.stderr[-2000:]}")


def prepare(source: str, work: Path, frames: int, degrade: str, segmentation: str) -> tuple[Path, Path]:
    name = Path(source).stem if source.endswith(".npz") else source
    scene = work / f"{name}_{frames}_{degrade or 'clean'}".replace("=", "").replace(",", "_")
    if not (scene / "scene.json").is_file():
        args = ["synth", *(["--from-meshes", source, "--up", "y"] if source.endswith(".npz") else [source]),
                str(scene), "--frames", str(frames), "--format", "mp4", "-q", "--workers", "2"]
        cli(*args, *(["--degrade", degrade] if degrade else []))
    run = scene.parent / (scene.name + f"_recon_{segmentation}")
    if not (run / "run.json").is_file() or "recon" not in json.loads((run / "run.json").read_text()):
        cli("recon", str(scene), str(run), "--segmentation", segmentation, "-q", "--workers", "2")
    return scene, run


def load_run(scene: Path, run: Path):
    from mvtrack.recon.layout import RunLayout
    from mvtrack.recon.meshio import read_mesh, read_points

    lay = RunLayout(run)
    frames = lay.recon_frames()
    obs = {t: read_points(lay.recon_points(t)) if lay.recon_points(t).is_file() else (None, None) for t in frames}
    hulls = {t: read_mesh(lay.recon_mesh(t)) if lay.recon_mesh(t).is_file() else None for t in frames}
    truth = np.stack([read_mesh(scene / "gt" / "meshes" / f"{t:06d}.ply")[0] for t in frames])
    truth_faces = read_mesh(scene / "gt" / "meshes" / f"{frames[0]:06d}.ply")[1]
    grid = json.loads((run / "run.json").read_text())["recon"].get("grid")
    bounds = None
    if grid:
        lo = np.asarray(grid["origin"], dtype=float) - 0.5 * grid["spacing"]
        bounds = (lo, lo + grid["spacing"] * np.asarray(grid["shape"], dtype=float))
    return frames, obs, hulls, truth, truth_faces, bounds


def track(frames, obs, hulls, bounds, ablate, fps=25.0):
    from mvtrack.track import SequenceTracker, build_reference

    from mvtrack.config import load_config

    cfg = load_config(preset="default")
    ref, meta = build_reference(cfg.sequence, frames, hull=lambda t: hulls[t], points=lambda t: obs[t])
    st = SequenceTracker(ref, frames, start=meta["frame"], track=cfg.track, sequence=cfg.sequence,
                         refine=cfg.refine, detail=cfg.detail, bounds=bounds, ablate=ablate)
    out, em, recs, secs = {}, {}, {}, {}
    for t in st.order:
        p, n = obs[t]
        t0 = time.perf_counter()
        o = st.step(p, n, frame=t, hull=hulls[t] if p is not None and len(p) else None)
        secs[t] = time.perf_counter() - t0
        out[t], em[t], recs[t] = o.vertices, st.tracker.vertices_of(o.motions), dict(o.record, status=o.status.value)
    final = st.smoothed(np.stack([out[t] for t in frames]), [recs[t]["status"] for t in frames],
                        fps=fps)  # as the stage writes
    return ref, meta, final, np.stack([em[t] for t in frames]), \
        [recs[t] for t in frames], np.array([secs[t] for t in frames])


def silhouette_errors(scene: Path, run: Path, frames, vertices, faces) -> np.ndarray:
    from mvtrack.recon.calibration import read_calibration
    from mvtrack.recon.fileio import read_mask
    from mvtrack.recon.layout import RunLayout
    from mvtrack.recon.raster import silhouette

    lay = RunLayout(run)
    cams = read_calibration(scene / "calibration.json")
    err = np.full((len(frames), len(cams)), np.nan)
    for i, t in enumerate(frames):
        for c, cam in enumerate(cams):
            m = read_mask(lay.silhouette(cam.name, t), shape=(cam.height, cam.width))
            if m.any():
                err[i, c] = np.count_nonzero(silhouette(cam, vertices[i], faces) ^ m) / np.count_nonzero(m)
    return err


def metrics(ref, meta, out, recs, secs, truth, frames) -> dict:
    from mvtrack.eval.geometry import jitter

    k0 = frames.index(meta["frame"])
    _, index = cKDTree(truth[k0]).query(ref.vertices)
    err = np.linalg.norm(out - truth[:, index], axis=2)  # (T, V) metres
    height = float(np.ptp(truth[k0][:, 2]))  # scenes are z up after synth
    per_frame = err.mean(axis=1)
    k = max(1, len(frames) // 10)
    j = jitter(out, truth, index)
    flagged = [t for t, r in zip(frames, recs) if r["status"] in ("no_data", "diverged")]
    recovered = [t for t, r in zip(frames, recs) if r["status"] == "ok" and "recovery" in r]
    pct = lambda x: round(100 * float(x) / height, 3)  # noqa: E731
    return {
        "frames": len(frames), "reference_frame": meta["frame"], "reference_vertices": len(ref.vertices),
        "height_m": round(height, 3),
        "vertex_error_mean_pct_height": pct(err.mean()), "vertex_error_p95_pct_height": pct(np.percentile(err, 95)),
        "worst_frame_pct_height": pct(per_frame.max()), "worst_frame": int(frames[int(np.argmax(per_frame))]),
        "first_tenth_pct_height": pct(per_frame[:k].mean()), "last_tenth_pct_height": pct(per_frame[-k:].mean()),
        "jitter_ratio_to_truth": round(float(j.tracked.mean() / max(j.truth.mean(), 1e-12)), 3),
        "jitter_mm_per_frame2": round(1000 * float(j.tracked.mean()), 3),
        "truth_jitter_mm_per_frame2": round(1000 * float(j.truth.mean()), 3),
        "flagged_frames": len(flagged), "flagged": flagged[:20],
        "recovered_frames": len(recovered), "recovered": recovered[:20],
        "track_s_per_frame": round(float(secs.mean()), 3),
        "per_frame_error_pct_height": [pct(x) for x in per_frame],
    }


def run_variant(name: str, scene: str, run: str, silhouettes: bool, work: str) -> dict:
    """One row: track with the variant's parts off, save the vertices (so a crash in the
    metrics loses nothing), measure."""
    scene, run = Path(scene), Path(run)
    frames, obs, hulls, truth, truth_faces, bounds = load_run(scene, run)
    c0 = time.process_time()
    fps = float(json.loads((scene / "scene.json").read_text()).get("fps") or 25.0)
    ref, meta, out, em, recs, secs = track(frames, obs, hulls, bounds, VARIANTS[name], fps)
    cpu = (time.process_time() - c0) / len(frames)
    np.savez(Path(work) / f"{run.name}_{name}.npz", vertices=out, em_vertices=em, faces=ref.faces)
    (Path(work) / f"{run.name}_{name}_records.json").write_text(json.dumps(recs, default=str))
    row = metrics(ref, meta, out, recs, secs, truth, frames)
    row["track_cpu_s_per_frame"] = round(cpu, 3)
    row["recovery_attempt_frames"] = sum("recovery" in r for r in recs)
    if silhouettes:
        for what, v in (("em", em), ("output", out)):
            e = silhouette_errors(scene, run, frames, v, ref.faces)
            row[f"silhouette_error_{what}_median_pct"] = round(100 * float(np.nanmedian(e)), 2)
    return row


def measure(run: Path, frames, truth, scene, silhouettes: bool) -> dict:
    """The metrics of a finished ``mvtrack track`` run (its sequence.npz and run.json)."""
    from mvtrack.recon.fileio import load_npz, read_json
    from mvtrack.recon.meshio import read_mesh
    from mvtrack.track import Reference

    seq = load_npz(run / "track" / "sequence.npz")
    ref = Reference(*read_mesh(run / "track" / "reference.ply"))
    meta = read_json(run / "track" / "reference.json")
    state = read_json(run / "run.json")
    recs = [state["track"]["frames"][f"{t:06d}"] for t in frames]
    secs = np.array([r.get("seconds", np.nan) for r in recs])
    out = np.asarray(seq["vertices"], dtype=np.float64)
    row = metrics(ref, meta, out, recs, secs, truth, frames)
    row["commit"] = state.get("versions", {}).get("mvtrack")
    if silhouettes:
        e = silhouette_errors(scene, run, frames, out, ref.faces)
        row["silhouette_error_output_median_pct"] = round(100 * float(np.nanmedian(e)), 2)
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source", help="a (T, V, 3) mesh sequence .npz (y up) or 'dancer'")
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--degrade", default="shadows=0.5")
    ap.add_argument("--segmentation", default="given", choices=("given", "plate"))
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--work", default="/tmp/bench_realmotion")
    ap.add_argument("--out", help="JSON path (also printed)")
    ap.add_argument("--plot", help="PNG of the per-frame error of every variant")
    ap.add_argument("--no-silhouettes", action="store_true", help="skip the silhouette error")
    ap.add_argument("--jobs", type=int, default=3, help="variants tracked in parallel processes")
    ap.add_argument("--measure", metavar="RUN", help="only measure a run directory that `mvtrack track` "
                    "wrote (e.g. with older code: the 'before' row) against SOURCE's scene in --work")
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scene, run = prepare(args.source, work, args.frames, args.degrade, args.segmentation)
    recon = json.loads((run / "run.json").read_text())["recon"]
    frames, obs, hulls, truth, truth_faces, bounds = load_run(scene, run)
    result = {"source": args.source, "frames": args.frames, "degrade": args.degrade,
              "segmentation": args.segmentation, "cameras": "8 ring, 640x480",
              "recon_s_per_frame": round(recon["seconds"] / max(len(frames), 1), 3),
              "load_average_1min_at_start": round(os.getloadavg()[0], 2),
              "code": subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                     capture_output=True, text=True).stdout.strip(),
              "variants": {}}
    if args.measure:
        result["variants"]["measured_run"] = measure(Path(args.measure), frames, truth, scene,
                                                     not args.no_silhouettes)
        args.variants = ""
    names = [v for v in args.variants.split(",") if v]
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=get_context("spawn")) as pool:
        futures = {n: pool.submit(run_variant, n, str(scene), str(run), not args.no_silhouettes and n == "default",
                                  str(work)) for n in names}
        for name in names:
            row = futures[name].result()
            result["variants"][name] = row
            print(f"{name}: {row['vertex_error_mean_pct_height']}% mean, worst {row['worst_frame_pct_height']}%, "
                  f"flagged {row['flagged_frames']}, jitter x{row['jitter_ratio_to_truth']}, "
                  f"{row['track_s_per_frame']} s/frame", file=sys.stderr)
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    text = json.dumps(result, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 3.2))
        for name, row in result["variants"].items():
            ax.plot(frames, row["per_frame_error_pct_height"], label=name, lw=1.2)
        ax.set_xlabel("frame")
        ax.set_ylabel("mean vertex error, % of height")
        ax.set_title(f"{Path(args.source).stem}, {args.frames} frames, {args.degrade or 'clean'}, "
                     f"silhouettes {args.segmentation}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
