"""``mvtrack eval``: silhouette reprojection error, ground-truth metrics, plots and a report."""

from __future__ import annotations

import argparse
from pathlib import Path

from mvtrack.checks import InputError
from mvtrack.config import load_config_with
from mvtrack.eval.config import CORRESPONDENCES
from mvtrack.eval.io import WHATS
from mvtrack.rundir import RunDir
from mvtrack.stages import eval_stage

EPILOG = """examples:
  mvtrack eval runs/dancer                  the track against the input silhouettes
  mvtrack eval runs/dancer --scene scenes/dancer   when run.json records no scene
  mvtrack eval runs/dancer --what recon     the per-frame visual hulls (-> eval/recon/)
  mvtrack eval runs/dancer --what gt        the ground truth: a check of masks and cameras
  mvtrack eval runs/dancer --no-video       skip the overlay videos (faster)
  mvtrack eval runs/dancer --preset quality 40000 surface samples per frame

outputs (run/eval/ for track, run/eval/<what>/ otherwise):
  silhouette_error.csv, metrics.json, silhouette_error.png, vertex_error.png (with ground
  truth), histogram.png, overlay/<camera>.mp4 and .webm, contact_sheet.png, report.html
"""


def add_parser(subparsers, parents):
    p = subparsers.add_parser(
        "eval",
        parents=parents,
        help="silhouette error, ground-truth metrics, plots, overlay videos, HTML report",
        description="Render a mesh sequence (tracked, reconstructed or ground truth) through "
        "the input cameras and compare it with the input silhouettes: error = |rendered XOR "
        "input| / |input| per camera and frame. With ground truth (scene/gt/meshes), also "
        "per-vertex error, surface distance and temporal jitter. See docs/eval.md.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", metavar="RUN", help="run directory")
    p.add_argument("--scene", metavar="SCENE", help='scene directory (default: "scene" in RUN/run.json)')
    p.add_argument(
        "--what",
        choices=WHATS,
        default="track",
        help="meshes to evaluate: RUN/track, RUN/track_em (EM before silhouette refinement), RUN/recon "
        "or SCENE/gt/meshes (default: track)",
    )
    p.add_argument("--config", help="TOML/JSON config file (section [eval])")
    p.add_argument("--preset", choices=("fast", "default", "quality"), help="base preset (default: default)")
    p.add_argument("--no-video", action="store_true", help="do not write the overlay videos")
    p.add_argument(
        "--correspondence",
        choices=CORRESPONDENCES,
        help="tracked-to-truth vertex map (default auto: identity when the topology is the "
        "truth's, else nearest vertex at the first frame)",
    )
    p.add_argument(
        "--surface-samples",
        type=int,
        metavar="N",
        help="points sampled per surface and frame for the surface distance (default 5000)",
    )
    p.set_defaults(func=run)
    return p


def _pct(x) -> str:
    return "       -" if x is None else f"{100 * x:7.2f}%"


def _cm(x) -> str:
    return "       -" if x is None else f"{100 * x:6.2f}cm"


def format_summary(m: dict) -> str:
    """The one-screen terminal summary of a ``metrics.json`` dict."""
    pkey = f"p{m['config']['percentile']:g}"
    sil = m["silhouette"]
    lines = [
        f"eval {m['what']}: {m['n_frames']} frames ({m['frames'][0]}-{m['frames'][-1]}), "
        f"{len(m['cameras'])} cameras, input: {m['mask_source']}",
        "",
        "silhouette error = |rendered XOR input| / |input|",
        f"  {'camera':<12}{'mean':>8}{'median':>8}{pkey:>8}{'max':>8}  worst frame",
    ]
    for cam, s in sil["per_camera"].items():
        lines.append(
            f"  {cam:<12}{_pct(s['mean'])}{_pct(s['median'])}{_pct(s[pkey])}{_pct(s['max'])}  "
            f"{s['worst_frame'] if s['worst_frame'] is not None else '-'}"
        )
    e = sil["error"]
    lines.append(
        f"  {'all':<12}{_pct(e['mean'])}{_pct(e['median'])}{_pct(e[pkey])}{_pct(e['max'])}  "
        f"frame {sil['worst']['frame']}, {sil['worst']['camera']}"
    )
    lines.append(
        f"  mean IoU {100 * sil['iou']['mean']:.2f}%"
        + (
            f"; {len(sil['undefined'])} (frame, camera) pairs with an empty input silhouette left out"
            if sil["undefined"]
            else ""
        )
    )
    gt = m.get("ground_truth")
    if gt:
        h = gt["subject_height_m"]
        lines += [
            "",
            f"ground truth (subject height {h:.3f} m, correspondence: {gt['correspondence']})",
            f"  {'':<18}{'mean':>8}{'median':>8}{pkey:>8}{'max':>8}   mean % of height",
        ]
        rows = [("surface distance", gt["surface_distance_m"])]
        if gt.get("vertex_error_m"):
            rows.insert(0, ("vertex error", gt["vertex_error_m"]))
        for name, s in rows:
            lines.append(
                f"  {name:<18}{_cm(s['mean'])}{_cm(s['median'])}{_cm(s[pkey])}{_cm(s['max'])}   "
                f"{100 * s['mean'] / h:.2f}%"
            )
        j = gt.get("jitter")
        if j:
            lines.append(
                f"  jitter: mean |acceleration| {1000 * j['tracked_mean']:.2f} mm/frame² (truth "
                f"{1000 * j['truth_mean']:.2f}), excess {1000 * j['excess_mean']:.2f} mm/frame²"
            )
    lines += ["", f"report: {m['output_dir']}/report.html   ({m['seconds']:.1f} s)"]
    return "\n".join(lines)


def resolve(args):
    """The pipeline config of a command line, eval options applied (preset < file < flags)."""
    flags = {
        "correspondence": args.correspondence,
        "surface_samples": args.surface_samples,
        "overlay_videos": False if args.no_video else None,
    }
    return load_config_with(args.config, args.preset, {"eval": flags}, what="eval options")


def run(args) -> int:
    if not Path(args.run).is_dir():
        raise InputError(f"{args.run}: no such run directory")
    cfg = resolve(args)
    with RunDir(args.run) as rd:
        metrics = eval_stage(rd, cfg, scene_dir=args.scene, what=args.what)
    if not args.quiet:
        print(format_summary(metrics))
    return 0
