"""``mvtrack synth``: write a synthetic scene directory (videos, masks, calibration, truth)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from mvtrack.checks import InputError

EPILOG = """examples:
  mvtrack synth --list                              the built-in scenes
  mvtrack synth dancer scenes/dancer                8 cameras, 640x480, 60 frames, mp4 + png
  mvtrack synth balls scenes/balls --cameras 4 --frames 20 --resolution 320x240
  mvtrack synth dancer scenes/dancer_hard --degrade shadows=0.6,occluders=0.25,mask_noise=0.3
  mvtrack synth skirt scenes/skirt --rig dome --format png --seed 3
  mvtrack synth --from-meshes seq.npz --up y scenes/seq   any fixed-topology sequence (.npz with
                                                          vertices (T, V, 3) and faces (F, 3))

degradations (strength 0..1, calib_jitter 0..10; see docs/synth.md):
  shadows, occluders, mask_noise, mask_holes, calib_jitter, compression
"""


def add_parser(subparsers, parents):
    p = subparsers.add_parser(
        "synth",
        parents=parents,
        help="write a synthetic multi-view scene with ground truth",
        description="Render a synthetic scene (animated ground-truth meshes) through a ring or "
        "dome of cameras and write the scene directory: calibration.json, videos/ and/or "
        "images/, background/, masks/, gt/meshes/, gt/masks/, scene.json. See docs/synth.md.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scene", nargs="?", metavar="SCENE", help="scene name (see --list)")
    p.add_argument("out_dir", nargs="?", metavar="OUT_DIR", help="scene directory to write")
    p.add_argument("--list", action="store_true", help="list the built-in scenes and exit")
    p.add_argument("--from-meshes", metavar="SEQ.npz",
                   help="render this mesh sequence instead of a built-in scene (then OUT_DIR is "
                   "the only positional argument)")
    p.add_argument("--up", choices=("z", "y"), default="z", help="up axis of --from-meshes data")
    p.add_argument("--scale", type=float, default=1.0, help="--from-meshes units to metres")
    p.add_argument("--cameras", type=int, default=8, metavar="N", help="number of cameras (8)")
    p.add_argument("--frames", type=int, default=None, metavar="T",
                   help="number of frames (60; all of a --from-meshes sequence)")
    p.add_argument("--fps", type=float, default=25.0, help="frames per second (25)")
    p.add_argument("--resolution", default="640x480", metavar="WxH", help="image size (640x480)")
    p.add_argument("--rig", choices=("ring", "dome"), default="ring", help="camera layout (ring)")
    p.add_argument("--distortion", metavar="K1,K2,K3",
                   help="radial lens distortion of every camera (write --distortion=-0.1,0.02,0 "
                   "when k1 is negative)")
    p.add_argument("--degrade", default="", metavar="NAME=S,...", help="degradations and strengths")
    p.add_argument("--format", default="mp4,png", metavar="LIST",
                   help="colour frames as mp4 and/or png (default mp4,png)")
    p.add_argument("--seed", type=int, default=0, help="seed of the motion, textures, degradations")
    p.add_argument("--workers", type=int, default=None,
                   help="processes rendering cameras in parallel (default: CPUs, at most 8)")
    p.set_defaults(func=run)
    return p


def parse_resolution(text: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)``; a user error names ``--resolution``."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--resolution: expected WxH such as 640x480, got {text!r}") from None
    if w < 8 or h < 8:
        raise InputError(f"--resolution: image too small ({w}x{h})")
    return w, h


def run(args) -> int:
    from mvtrack.data_synth.degrade import parse_degradations
    from mvtrack.data_synth.rigs import dome_rig, ring_rig
    from mvtrack.data_synth.scenes import SCENES, make_scene, scene_from_sequence
    from mvtrack.data_synth.writer import default_workers, write_scene
    from mvtrack.progress import progress

    if args.list:
        width = max(len(n) for n in SCENES)
        for name, (_, doc) in SCENES.items():
            print(f"{name:<{width}}  {doc}")
        return 0
    if args.from_meshes:
        if args.scene and args.out_dir:
            raise InputError("with --from-meshes give only OUT_DIR")
        out_dir = args.out_dir or args.scene
    else:
        if not args.scene or not args.out_dir:
            raise InputError("expected SCENE and OUT_DIR (or --list, or --from-meshes SEQ.npz OUT_DIR)")
        out_dir = args.out_dir
    if not out_dir:
        raise InputError("expected OUT_DIR")
    width, height = parse_resolution(args.resolution)
    formats = tuple(f.strip() for f in args.format.split(",") if f.strip())
    try:
        degrade = parse_degradations(args.degrade)
        distortion = None
        if args.distortion:
            distortion = [float(x) for x in args.distortion.split(",")]
        t0 = time.perf_counter()
        if args.from_meshes:
            truth = _load_sequence(Path(args.from_meshes), fps=args.fps, up=args.up, scale=args.scale,
                                   n_frames=args.frames, scene_from_sequence=scene_from_sequence)
        else:
            if args.scene not in SCENES:
                raise InputError(f"unknown scene {args.scene!r}; known: {', '.join(SCENES)} (see --list)")
            truth = make_scene(args.scene, n_frames=args.frames or 60, seed=args.seed, fps=args.fps)
        make_rig = ring_rig if args.rig == "ring" else dome_rig
        cameras = make_rig(args.cameras, width=width, height=height, volume=truth.volume,
                           distortion=distortion, seed=args.seed)
        workers = args.workers or default_workers()

        def bar(it):
            return progress(it, total=len(cameras), desc=f"synth {truth.name}", unit="camera")

        root = write_scene(out_dir, truth, cameras, degrade=degrade, formats=formats, seed=args.seed,
                           workers=workers, progress=bar)
    except ValueError as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(str(exc)) from None
    if not args.quiet:
        print(f"wrote {root}: {truth.name}, {len(cameras)} cameras {width}x{height}, "
              f"{truth.n_frames} frames, {truth.vertices.shape[1]} vertices "
              f"({time.perf_counter() - t0:.1f} s)")
    return 0


def _load_sequence(path: Path, *, fps: float, up: str, scale: float, n_frames, scene_from_sequence):
    from mvtrack.recon.fileio import load_npz

    data = load_npz(path)
    for key in ("vertices", "faces"):
        if key not in data:
            raise InputError(f"{path}: missing array {key!r} (have {sorted(data)})")
    try:
        return scene_from_sequence(data["vertices"], data["faces"], name=path.stem,
                                   fps=float(data["fps"]) if "fps" in data else fps, up=up, scale=scale,
                                   n_frames=n_frames)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from None
