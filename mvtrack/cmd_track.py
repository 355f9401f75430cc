"""``mvtrack track RUN``: track the reference mesh through run/recon, writing run/track/."""

from __future__ import annotations

import argparse
from pathlib import Path

from mvtrack.checks import InputError
from mvtrack.config import load_config_with
from mvtrack.rundir import RunDir
from mvtrack.stages import track_stage

EXAMPLES = """examples:
  mvtrack track runs/dancer                         frame 0's hull (decimated to ~5k vertices) as reference
  mvtrack track runs/dancer --reference body.obj    a template mesh, fitted to frame 0 first
  mvtrack track runs/dancer --patch-size 3 --max-iters 20
  mvtrack track runs/dancer --refine-silhouettes     pull each frame onto the silhouettes after EM
  mvtrack track runs/dancer --no-surface-detail --force   the EM meshes without the per-frame detail
Rerunning continues after the last complete frame.
"""


def add_parser(sub, parents):
    p = sub.add_parser("track", parents=parents, help="track one mesh through the reconstructed frames",
                       description="Deform one reference mesh of fixed topology through every frame of "
                       "run/recon with the probabilistic patch-based EM of Cagniart, Boyer and Ilic (2010).",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", help="run directory holding recon/")
    p.add_argument("--config", help="TOML/JSON config file (sections [track], [sequence], [refine], [detail])")
    p.add_argument("--force", action="store_true",
                   help="recompute track/ (and eval/) when they were made with a different config")
    p.add_argument("--preset", choices=("fast", "default", "quality"), help="base preset (default: default)")
    p.add_argument("--reference", help="'frame0' (default) or the path of a template mesh")
    p.add_argument("--reference-vertices", type=int, help="vertex count of the decimated frame-0 reference")
    p.add_argument("--patch-size", type=int, help="maximal patch radius S in edge hops (default 4)")
    p.add_argument("--max-iters", type=int, help="maximal EM iterations per frame (default 30)")
    p.add_argument("--refine-silhouettes", action="store_true",
                   help="after each frame's EM, fit the mesh to the input silhouettes ([refine] section; "
                   "the EM meshes are kept in RUN/track_em/)")
    p.add_argument("--no-surface-detail", action="store_true",
                   help="write the EM (or refined) meshes as they are; by default each is displaced onto its "
                   "frame's hull ([detail] section; the next frame starts from the motions)")
    p.set_defaults(func=run)
    return p


def resolve(args):
    """The pipeline config of a command line, track options applied (preset < file < flags)."""
    cfg = load_config_with(args.config, args.preset, {
        "track": {"patch_size": args.patch_size, "max_iters": args.max_iters},
        "sequence": {"reference": args.reference, "reference_vertices": args.reference_vertices},
        "refine": {"enabled": True if args.refine_silhouettes else None},
        "detail": {"enabled": False if args.no_surface_detail else None},
    }, what="track options")
    ref = cfg.sequence.reference
    if ref not in ("frame0", "auto") and not Path(ref).is_file():
        raise InputError(f"--reference {ref}: no such mesh file")
    return cfg


def run(args) -> int:
    if not Path(args.run).is_dir():
        raise InputError(f"{args.run}: no such run directory")
    cfg = resolve(args)
    with RunDir(args.run) as rd:
        result = track_stage(rd, cfg, force=args.force)
    if not args.quiet:
        recs = result["frames"].values()
        bad = [k for k, r in result["frames"].items() if r["status"] in ("no_data", "diverged")]
        done = [r for r in recs if r["status"] == "ok"]
        mean = sum(r["seconds"] for r in done) / max(len(done), 1)
        print(f"track: {len(done)} frames tracked ({mean:.2f} s/frame), reference "
              f"{result['reference']['vertices']} vertices / {result['reference']['patches']} patches"
              + (f", {len(bad)} flagged: {bad[:8]}" if bad else "") + f" -> {args.run}/track/")
    return 0
