"""``mvtrack import``: turn a calibrated data set made by others into a scene directory."""

from __future__ import annotations

import argparse
import logging
import re

from mvtrack.checks import InputError
from mvtrack.progress import progress
from mvtrack.recon.importers import FORMATS, import_scene
from mvtrack.recon.importers.base import UNITS

log = logging.getLogger("mvtrack.import")

EPILOG = """examples:
  mvtrack import --list                                   the formats and what they read
  mvtrack import opencv ../shared/realdata/uu-sitting-person scenes/uu --units mm \\
      --masks ../shared/realdata/uu-sitting-person/reference_silhouettes
  mvtrack import middlebury ../shared/realdata/middlebury-dino-sparse-ring scenes/dino \\
      --masks ../shared/realdata/middlebury-dino-sparse-ring/reference_silhouettes
  mvtrack import colmap my_colmap_project scenes/sfm --link
  mvtrack import nerf nerf_synthetic/lego scenes/lego
  mvtrack import pmat mit_capture/calibration scenes/mit --size 1600x1200

writes SCENE_DIR/calibration.json (metres), images/<cam>/NNNNNN.png or videos/<cam>.mp4,
background/<cam>.png|.mp4, masks/<cam>/NNNNNN.png and scene.json (fps, n_frames, provenance:
source files, units conversion, conventions applied). Name mappings and conventions: docs/import.md.
"""


def _size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"(\d+)[xX](\d+)", text)
    if not m or int(m.group(1)) <= 0 or int(m.group(2)) <= 0:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT (e.g. 1600x1200), got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _volume(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 6:
        raise argparse.ArgumentTypeError(f"expected six numbers x0,y0,z0,x1,y1,z1, got {text!r}")
    return vals


def add_parser(subparsers, parents):
    p = subparsers.add_parser(
        "import",
        parents=parents,
        help="import a calibration + footage made by others (OpenCV, projection matrices, "
        "Middlebury, COLMAP, NeRF) as a scene directory",
        description="Read a data set as distributed (SRC: its folder, or its calibration file) and "
        "write a scene directory: cameras converted to our conventions (metres, cam_from_world, "
        "integer pixel centres), frames, clean plates and given masks copied, converted or linked.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("format", metavar="FORMAT", nargs="?", help=f"one of: {', '.join(FORMATS)}")
    p.add_argument(
        "src", metavar="SRC", nargs="?", help="the data set's folder or calibration file"
    )
    p.add_argument("scene", metavar="SCENE_DIR", nargs="?", help="scene directory to write")
    p.add_argument("--list", action="store_true", help="list the formats and exit")
    p.add_argument(
        "--masks",
        metavar="DIR",
        help="given silhouettes: DIR/<cam>/ (one image per frame) or DIR/<image name>",
    )
    p.add_argument(
        "--units",
        choices=sorted(UNITS),
        help="length unit of the source (default: what the files say, else metres)",
    )
    how = p.add_mutually_exclusive_group()
    how.add_argument(
        "--copy",
        dest="link",
        action="store_false",
        default=False,
        help="copy frames, plates and masks into SCENE_DIR (default)",
    )
    how.add_argument(
        "--link",
        dest="link",
        action="store_true",
        help="symlink them instead (nothing decoded or copied)",
    )
    p.add_argument(
        "--video",
        choices=("frames", "mp4"),
        default="frames",
        help="copied non-mp4 videos become PNG frames (lossless, default) or are "
        "re-encoded to videos/<cam>.mp4 (lossy, smaller)",
    )
    p.add_argument(
        "--size",
        type=_size,
        metavar="WxH",
        help="image size for cameras whose calibration and frames give none",
    )
    p.add_argument(
        "--volume",
        type=_volume,
        metavar="X0,Y0,Z0,X1,Y1,Z1",
        help="volume of interest in metres (world frame) to record in scene.json",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="overwrite an existing scene in SCENE_DIR (its frames, masks and plates are removed)",
    )
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    if args.list:
        width = max(len(n) for n in FORMATS)
        for name, fmt in FORMATS.items():
            print(f"{name:<{width}}  {fmt.description}")
        return 0
    if not (args.format and args.src and args.scene):
        raise InputError("FORMAT, SRC and SCENE_DIR are required (or --list)")
    scene = import_scene(
        args.format,
        args.src,
        args.scene,
        units=args.units,
        masks_dir=args.masks,
        link=args.link,
        video=args.video,
        size=args.size,
        force=args.force,
        volume=args.volume,
        progress=progress,
    )
    for w in scene["warnings"]:
        log.warning(w)
    prov = scene["provenance"]
    u = prov["units"]
    frames = f", {scene['n_frames']} frame(s)" if "n_frames" in scene else ""
    print(
        f"{args.scene}: {len(prov['cameras'])} camera(s){frames} from {args.format} "
        f"({u['source']} -> m, {u['origin']})"
    )
    return 0
