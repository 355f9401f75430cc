"""``mvtrack view RUN``: the run in the Rerun viewer, or saved as a ``.rrd`` recording.

On a ``frame`` timeline: every camera as a frustum with its video frame and silhouette, the
visual hull, the tracked mesh coloured from the videos, the ground truth when the scene has one,
and the per-camera silhouette error as time series. Needs the ``view`` extra
(``pip install 'mvtrack[view]'``). See docs/view.md.
"""

from __future__ import annotations

import argparse
import uuid
from pathlib import Path

from mvtrack.checks import InputError

EPILOG = """examples:
  mvtrack view runs/dancer                          open the Rerun viewer (spawns it)
  mvtrack view runs/dancer --save dancer.rrd        write a recording, no window; `rerun dancer.rrd` opens it
  mvtrack view runs/dancer --frames 10:40 --save clip.rrd
  mvtrack view runs/dancer --no-colour              skip colouring the mesh (no per-vertex colour pass)
"""


def add_parser(subparsers, parents):
    p = subparsers.add_parser(
        "view",
        parents=parents,
        help="show cameras, videos, silhouettes, hulls and the coloured tracked mesh in Rerun",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", metavar="RUN", help="run directory")
    p.add_argument("--save", metavar="FILE.rrd", help="write the recording to FILE.rrd instead of opening a viewer")
    p.add_argument("--frames", metavar="A:B", help="frames A <= t < B only (default: all)")
    p.add_argument("--scene", metavar="SCENE", help='scene directory (default: "scene" in RUN/run.json)')
    p.add_argument("--no-colour", action="store_true", help="show the tracked mesh without colours from the videos")
    p.set_defaults(func=run)
    return p


def _import_rerun():
    try:
        import rerun as rr
    except ModuleNotFoundError:
        raise InputError("mvtrack view needs the Rerun SDK: pip install 'mvtrack[view]'") from None
    return rr


def run(args) -> int:
    from mvtrack.eval.io import mesh_frames, resolve_scene
    from mvtrack.exports import load_run_sequence, parse_frame_range
    from mvtrack.progress import progress
    from mvtrack.recon.fileio import atomic_path
    from mvtrack.recon.layout import RunLayout
    from mvtrack.recon.scene import Scene
    from mvtrack.viewer import record_run

    rr = _import_rerun()
    run_root = Path(args.run)
    if not run_root.is_dir():
        raise InputError(f"{run_root}: no such run directory")
    if args.save and not args.save.endswith(".rrd"):
        raise InputError(f"--save {args.save}: expected a .rrd file name")
    lo, hi = parse_frame_range(args.frames)
    layout = RunLayout(run_root)
    seq = load_run_sequence(run_root, (lo, hi)) if layout.sequence_npz.is_file() else None
    recon_dir = layout.recon_mesh(0).parent
    hull_frames = [t for t in (mesh_frames(recon_dir) if recon_dir.is_dir() else [])
                   if (lo is None or t >= lo) and (hi is None or t < hi)]
    scene = Scene.open(resolve_scene(run_root, args.scene))
    rec = rr.RecordingStream("mvtrack", recording_id=str(uuid.uuid4()))
    n = len(seq.frames) if seq is not None else len(hull_frames)
    bar = progress(total=n, desc="view", unit="frame")
    try:
        if args.save:
            with atomic_path(args.save) as tmp:
                rec.save(str(tmp))
                summary = record_run(rec, run_root, scene, seq=seq, hull_frames=hull_frames,
                                     colour=not args.no_colour, bar=bar)
                rec.flush()
                rec.disconnect()
        else:
            rec.spawn()
            summary = record_run(rec, run_root, scene, seq=seq, hull_frames=hull_frames,
                                 colour=not args.no_colour, bar=bar)
            rec.flush()
    finally:
        bar.close()
        scene.close()
    if not args.quiet:
        where = f"saved {args.save} (open with: rerun {args.save})" if args.save else "sent to the Rerun viewer"
        print(f"view: {len(summary.frames)} frames ({summary.frames[0]}-{summary.frames[-1]}), "
              f"{len(summary.entities)} entities, {where}")
        for note in summary.notes:
            print(f"  note: {note}")
    return 0
