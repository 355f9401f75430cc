"""``mvtrack run SCENE RUN``: recon -> track -> eval in one command, resumable."""

from __future__ import annotations

import argparse
from pathlib import Path

from mvtrack import cmd_export
from mvtrack.checks import InputError
from mvtrack.config import PRESETS, load_config_with, user_options
from mvtrack.pipeline import STAGES, run_pipeline
from mvtrack.summary import pipeline_summary

EXPORT_FORMATS = cmd_export.FORMATS

EXAMPLES = """examples:
  mvtrack run scenes/dancer runs/dancer                   the default preset
  mvtrack run scenes/dancer runs/fast --preset fast       coarser and quicker
  mvtrack run scenes/dancer runs/dancer --config my.toml  your options over the default preset
  mvtrack run scenes/dancer runs/dancer --stages recon,track
  mvtrack run scenes/dancer runs/refined --refine-silhouettes   EM, then fit the silhouettes
  mvtrack run scenes/dancer runs/dancer --export usd glb  then the coloured sequence into runs/dancer/export
  mvtrack config show default > my.toml                   a config file to start from
Killed or interrupted, the same command continues where it stopped. A different config on an
existing run directory is refused unless --force (which recomputes from the first changed stage).
"""


def add_parser(sub, parents):
    p = sub.add_parser("run", parents=parents, help="the whole pipeline: recon -> track -> eval",
                       description="Reconstruct every frame, track one mesh through them and evaluate it "
                       "against the input silhouettes (and the ground truth when the scene has it).",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", help="scene directory (calibration.json + videos or images)")
    p.add_argument("run", help="run directory (created; reused to resume)")
    p.add_argument("--config", help="TOML/JSON file with [segmentation] [carving] [meshing] [track] [sequence] "
                   "[refine] [detail] [eval]")
    p.add_argument("--preset", choices=PRESETS, help="base preset (default: default)")
    p.add_argument("--force", action="store_true", help="accept a config that differs from the run's")
    p.add_argument("--workers", type=int, help="local processes for recon (default: all cores)")
    p.add_argument("--scheduler", help="Dask scheduler address tcp://host:port for recon")
    p.add_argument("--stages", default=",".join(STAGES), help="comma-separated subset of recon,track,eval")
    p.add_argument("--export", nargs="+", choices=EXPORT_FORMATS, metavar="FORMAT",
                   help="after the stages, export the tracked sequence as FORMAT (usd, glb, ply) into RUN/export, "
                        "coloured from the videos, as `mvtrack export` does")
    p.add_argument("--refine-silhouettes", action="store_true",
                   help="after EM, pull the mesh onto the input silhouettes (sets [refine] enabled = true)")
    p.add_argument("--no-surface-detail", action="store_true",
                   help="write the EM meshes as they are, not offset onto each frame's hull "
                   "(sets [detail] enabled = false)")
    p.add_argument("--floor-z", type=float, metavar="Z",
                   help="clip the volume at this floor height (metres, world z); "
                   "default: chosen from the data (z = 0 when scene.json says up = z or the "
                   "cameras' up is +z with the origin below them; run.json 'auto' says which)")
    p.add_argument("--tolerance-px", type=float, metavar="PX",
                   help="silhouette tolerance in pixels for carving (sets [carving] tolerance_px; "
                   "default: 1 when a probe of 3 frames finds that it recovers enough silhouette the exact hull "
                   "misses, else 0; run.json 'auto' says why)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    if not Path(args.scene).is_dir():
        raise InputError(f"{args.scene}: no such scene directory")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    stages = tuple(s.strip() for s in args.stages.split(",") if s.strip())
    flags = {
        "refine": {"enabled": True if args.refine_silhouettes else None},
        "detail": {"enabled": False if args.no_surface_detail else None},
        "carving": {"floor_z": args.floor_z, "tolerance_px": args.tolerance_px},
    }
    cfg = load_config_with(args.config, args.preset, flags, what="run options")
    # floor, lookup table, tolerance and segmentation method: from the data unless set here
    out = run_pipeline(args.scene, args.run, cfg, force=args.force, workers=args.workers,
                       scheduler=args.scheduler, stages=stages, fixed=user_options(args.config, flags))
    if not args.quiet:
        print(pipeline_summary(out))
    if args.export:
        cmd_export.export_run(args.run, args.export, scene=args.scene, quiet=args.quiet)
    return 0
