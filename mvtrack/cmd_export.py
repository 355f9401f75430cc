"""``mvtrack export RUN --format usd|glb|ply``: the tracked sequence, coloured from the videos, for DCC tools.

The colour of each vertex is the visibility-weighted median over the cameras that see it
(``recon.colour``), per frame and as one static colour; it is computed from the scene's colour
frames once and cached in ``RUN/export/colour.npz``. See docs/view.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mvtrack.checks import InputError
from mvtrack.exports import load_run_sequence, parse_frame_range, run_colour
from mvtrack.progress import progress
from mvtrack.recon.colour import srgb_to_linear, to_uint8
from mvtrack.recon.layout import frame_name
from mvtrack.recon.sequenceio import write_colour_ply, write_glb, write_usd

FORMATS = ("usd", "glb", "ply")

EPILOG = """examples:
  mvtrack export runs/dancer                      RUN/export/sequence.usdc (mesh, cameras, colours)
  mvtrack export runs/dancer --format glb ply     RUN/export/sequence.glb, RUN/export/ply/NNNNNN.ply
  mvtrack export runs/dancer --frames 0:30 --out /tmp/clip
  mvtrack export runs/dancer --no-colour          geometry and cameras only (no video decoding)

outputs (in --out, default RUN/export/):
  sequence.usdc    UsdGeomMesh with time-sampled points + UsdGeomCamera per camera, metres, z up
  sequence.glb     morph-target animation with the static colour as COLOR_0
  ply/NNNNNN.ply   one mesh per frame with that frame's vertex colours; albedo.ply: the static colour
  colour.npz       (in RUN/export/) the cached colours
"""


def add_parser(subparsers, parents):
    p = subparsers.add_parser(
        "export",
        parents=parents,
        help="export the tracked sequence as USD, glTF or PLY, coloured from the videos",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", metavar="RUN", help="run directory (with track/sequence.npz)")
    p.add_argument("--format", nargs="+", choices=FORMATS, default=["usd"], help="one or more (default: usd)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: RUN/export)")
    p.add_argument("--scene", metavar="SCENE", help='scene directory (default: "scene" in RUN/run.json)')
    p.add_argument("--frames", metavar="A:B", help="frames A <= t < B only (default: all tracked frames)")
    p.add_argument("--no-colour", action="store_true", help="no vertex colours (skips decoding the videos)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    export_run(args.run, args.format, out=args.out, scene=args.scene, frames=args.frames,
               colour=not args.no_colour, quiet=args.quiet)
    return 0


def export_run(run, formats, *, out=None, scene=None, frames: str | None = None, colour: bool = True,
               quiet: bool = False) -> list[Path]:
    """Export a run's tracked sequence in ``formats`` (of ``FORMATS``) into ``out`` (default
    ``RUN/export``); what ``mvtrack export`` and ``mvtrack run --export`` do. Returns the paths written."""
    from mvtrack.eval.io import resolve_scene
    from mvtrack.recon.scene import Scene

    run_root = Path(run)
    if not run_root.is_dir():
        raise InputError(f"{run_root}: no such run directory")
    if "usd" in formats:
        try:
            import pxr  # noqa: F401
        except ModuleNotFoundError:
            raise InputError("--format usd needs the USD library: pip install 'mvtrack[usd]'") from None
    seq = load_run_sequence(run_root, parse_frame_range(frames))
    scene = Scene.open(resolve_scene(run_root, scene))
    out = Path(out) if out else run_root / "export"
    fps = float(scene.fps or 25.0)
    want_colour, colour = colour, None
    if want_colour:
        bar = progress(total=len(seq.frames), desc="colour", unit="frame")
        colour = run_colour(run_root, seq, scene, bar=bar)
        bar.close()
    written = []
    if "usd" in formats:
        path = out / "sequence.usdc"
        write_usd(path, seq.vertices, seq.faces, frames=seq.frames, fps=fps, cameras=scene.cameras,
                  albedo=None if colour is None else srgb_to_linear(colour.albedo),
                  colours=None if colour is None else srgb_to_linear(colour.colours))
        written.append(path)
    if "glb" in formats:
        path = out / "sequence.glb"
        write_glb(path, seq.vertices, seq.faces, fps=fps,
                  colours=None if colour is None else srgb_to_linear(colour.albedo))
        written.append(path)
    if "ply" in formats:
        for i, t in enumerate(progress(seq.frames, desc="ply", unit="frame")):
            rgb = to_uint8(colour.colours[i]) if colour is not None else None
            path = out / "ply" / frame_name(int(t), ".ply")
            if rgb is None:
                from mvtrack.recon.meshio import write_mesh

                write_mesh(path, seq.vertices[i], seq.faces)
            else:
                write_colour_ply(path, seq.vertices[i], seq.faces, rgb)
        written.append(out / "ply")
        if colour is not None:
            write_colour_ply(out / "albedo.ply", seq.vertices[0], seq.faces, to_uint8(colour.albedo))
            written.append(out / "albedo.ply")
    scene.close()
    if not quiet:
        n = len(seq.frames)
        print(f"export: {n} frames ({seq.frames[0]}-{seq.frames[-1]}), {seq.vertices.shape[1]} vertices, "
              f"{len(scene.cameras)} cameras, {fps:g} fps" + ("" if colour is None else
              f", colour seen for {100 * colour.seen.mean():.1f}% of vertex-frames"))
        for p in written:
            print(f"  {p}")
    return written
