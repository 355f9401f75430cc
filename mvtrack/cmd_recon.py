"""``mvtrack recon``: scene directory -> silhouettes -> visual hull meshes and oriented points."""

from __future__ import annotations

import argparse

from mvtrack.checks import InputError, MvtrackError
from mvtrack.config import PRESETS, load_config_with
from mvtrack.recon.config import SEGMENTATION_METHODS
from mvtrack.recon.frames import frame_done
from mvtrack.recon.scene import Scene
from mvtrack.rundir import RunDir
from mvtrack.stages import recon_stage

EPILOG = """examples:
  mvtrack recon scenes/dancer runs/dancer                      all frames, 128^3, local processes
  mvtrack recon scenes/dancer runs/dancer --resolution 192 --frames 0-49
  mvtrack recon scenes/studio runs/studio --segmentation mog2  footage + background/ plates
  mvtrack recon scenes/uu runs/uu --floor-z 0                  imported studio: floor at z = 0
  mvtrack recon scenes/dancer runs/dancer --scheduler tcp://10.0.0.5:8786   on a Dask cluster

A rerun skips frames whose outputs exist (writes are atomic); delete RUN/recon/NNNNNN.* to redo
a frame and RUN/silhouettes/ to segment again. Outputs: RUN/silhouettes/<camera>/NNNNNN.png,
RUN/recon/NNNNNN.ply (mesh, vertex normals), RUN/recon/NNNNNN.points.ply (the tracker's
observations); run.json gets the configs, the voxel grid and per-frame timings under "recon".
See docs/recon.md.
"""


def add_parser(subparsers, parents):
    p = subparsers.add_parser(
        "recon",
        parents=parents,
        help="silhouettes and per-frame visual hull meshes + oriented points",
        description="Segment every camera's frames (background plate, frozen MOG2, or given "
        "masks), carve the visual hull of each frame on a voxel grid, and mesh the fused signed "
        "distance to the silhouettes with marching cubes. Frames run in parallel (local processes "
        "or Dask).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "scene", metavar="SCENE", help="scene directory (calibration.json, videos/ or images/, ...)"
    )
    p.add_argument("run", metavar="RUN", help="run directory (created if missing)")
    p.add_argument(
        "--preset", choices=PRESETS, default="default", help="config preset (default: default)"
    )
    p.add_argument("--config", metavar="FILE", help="TOML/JSON config overriding the preset")
    p.add_argument("--force", action="store_true",
                   help="recompute recon/ (and every later stage) when it was made with a different config")
    p.add_argument(
        "--resolution", type=int, metavar="N", help="voxels along the longest side of the volume"
    )
    p.add_argument(
        "--segmentation",
        choices=SEGMENTATION_METHODS,
        help="auto (given masks if present, else plate), plate, mog2, given",
    )
    p.add_argument("--frames", metavar="A-B", help="frame range, inclusive (default: all)")
    p.add_argument(
        "--workers", type=int, metavar="N", help="local worker processes (default: CPU count)"
    )
    p.add_argument(
        "--scheduler", metavar="ADDR", help="Dask scheduler address, e.g. tcp://host:8786"
    )
    p.add_argument(
        "--n-points", type=int, metavar="M", help="oriented points per frame for the tracker"
    )
    p.add_argument(
        "--max-outside",
        type=int,
        metavar="K",
        help="k-of-n voting: carve a voxel only when outside in more than K cameras",
    )
    p.add_argument(
        "--lookup-table", action="store_true", help="cache voxel->pixel tables (long sequences)"
    )
    p.add_argument(
        "--tolerance-px",
        type=float,
        metavar="PX",
        help="silhouette tolerance: a point is inside when it projects within PX pixels of every "
        "silhouette (default 0; ~1 for real rigs whose masks and calibration disagree by a pixel)",
    )
    p.add_argument("--decimate", type=int, metavar="F", help="decimate each mesh to about F faces")
    p.add_argument(
        "--floor-z",
        type=float,
        metavar="Z",
        help="clip the volume at this floor height (metres, world z) in any scene "
        "(default: z = 0 in scenes whose scene.json says up = z, else no clip)",
    )
    p.set_defaults(func=run)
    return p


def _frame_range(text: str | None, n_frames: int) -> list[int]:
    if text is None:
        return list(range(n_frames))
    try:
        a, _, b = text.partition("-")
        lo, hi = int(a), int(b) if b else int(a)
    except ValueError:
        raise InputError(f"--frames: expected A-B or A, got {text!r}") from None
    if not 0 <= lo <= hi < n_frames:
        raise InputError(f"--frames {text}: outside the scene's frames 0-{n_frames - 1}")
    return list(range(lo, hi + 1))


def _configs(args):
    changes = {
        "segmentation": {"method": args.segmentation},
        "carving": {
            "resolution": args.resolution,
            "max_outside": args.max_outside,
            "lookup_table": True if args.lookup_table else None,
            "floor_z": args.floor_z,
            "tolerance_px": args.tolerance_px,
        },
        "meshing": {"n_points": args.n_points, "decimate_faces": args.decimate},
    }
    return load_config_with(args.config, args.preset, changes, what="recon options")


def run(args) -> int:
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    cfg = _configs(args)
    scene = Scene.open(args.scene)
    frames = _frame_range(args.frames, scene.n_frames)
    scene.close()
    already = sum(frame_done(args.run, t) for t in frames)
    with RunDir(args.run) as rd:
        section = recon_stage(rd, args.scene, cfg, frames=frames, workers=args.workers,
                              scheduler=args.scheduler, force=args.force)
    records = [section["frames"][f"{t:06d}"] for t in frames]
    empty = [r for r in records if r["status"] == "empty"]
    if not args.quiet:
        done = len(frames) - already - len(empty)
        shape, spacing = tuple(section["grid"]["shape"]), section["grid"]["spacing"]
        print(
            f"recon: {done} frames reconstructed, {already} already done, grid {shape} at "
            f"{1000 * spacing:.1f} mm, {section['seconds']:.1f} s -> {args.run}/recon/"
        )
    if empty:
        raise MvtrackError(
            f"empty visual hull in {len(empty)} frame(s) {[r['frame'] for r in empty]}: "
            f"{empty[0]['message']}; check the silhouettes in {args.run}/silhouettes/"
        )
    return 0
