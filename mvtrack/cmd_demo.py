"""``mvtrack demo [OUT]``: synthesise the built-in scene and run the whole pipeline on it.

The scene is the dancer with full-strength floor shadows (darker than the segmentation's shadow
test rejects, so some become false floor geometry), filmed by 8 cameras at 640x480 and written
as videos with clean plates; the pipeline segments those videos itself (the given masks are not
used), so the demo exercises every stage a user's footage would. 80 frames (3.2 s) cover the
dance's hard part: the arms swing in, cross in front of the chest (frames 40-60) and uncross.
The default preset, as ``mvtrack run`` uses it. About 5 minutes on 2 cores with the install (README).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from mvtrack.checks import InputError
from mvtrack.cmd_synth import parse_resolution
from mvtrack.config import load_config
from mvtrack.pipeline import run_pipeline
from mvtrack.progress import progress
from mvtrack.recon.fileio import read_json, write_json
from mvtrack.summary import pipeline_summary

EXAMPLES = """examples:
  mvtrack demo                  writes demo_run/scene and demo_run/run
  mvtrack demo /tmp/demo --frames 30 --resolution 320x240   quicker, stops before the arms cross
Run again to reuse the scene and resume the run.
"""

DEGRADE = "shadows=1"  # full strength: the shadow test no longer rejects them all
FRAMES = 80  # 3.2 s at 25 fps: arms crossed from 1.6 s to 2.4 s, uncrossed by 3.2 s
CROSSING = (40, 60)  # frames with the arms crossed in front of the chest


def add_parser(sub, parents):
    p = sub.add_parser("demo", parents=parents, help="synthesise the built-in dancer and run everything on it",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", nargs="?", default="demo_run", help="output directory (default demo_run)")
    p.add_argument("--frames", type=int, default=FRAMES,
                   help=f"frames (default {FRAMES}: through the arm crossing, frames {CROSSING[0]}-{CROSSING[1]})")
    p.add_argument("--cameras", type=int, default=8, help="cameras on a ring (default 8)")
    p.add_argument("--resolution", default="640x480", help="WxH of every camera (default 640x480)")
    p.add_argument("--workers", type=int, help="local processes (default: all cores)")
    p.set_defaults(func=run)
    return p


def demo_config():
    """The demo's pipeline config: the default preset, segmentation from the videos and plates
    (the only change: the synthetic scene's own masks would otherwise be used)."""
    cfg = load_config(preset="default")
    return dataclasses.replace(cfg, segmentation=dataclasses.replace(cfg.segmentation, method="plate"))


def demo_header(frames: int, cameras: int, size: tuple[int, int]) -> str:
    """What the demo ran, printed above the pipeline summary."""
    covers = (f"covers the arm crossing (frames {CROSSING[0]}-{CROSSING[1]})" if frames > CROSSING[1]
              else f"stops at frame {frames - 1}, before the arms uncross (frames {CROSSING[0]}-{CROSSING[1]} "
              f"crossed; {FRAMES} frames cover it)")
    return (f"demo: dancer, frames 0-{frames - 1}, {cameras} cameras {size[0]}x{size[1]}, {DEGRADE}, "
            f"default preset, segmentation from the videos and plates; {covers}.\n"
            "The silhouette error below is against our own segmentation, which keeps much of the "
            "full-strength floor shadows\nas foreground (false positives below the feet; the hull is "
            "clipped at the floor): judge the mesh by the ground-truth rows.")


def synth_demo_scene(scene_dir: Path, *, frames: int, cameras: int, size: tuple[int, int],
                     workers: int | None) -> None:
    """Write the demo scene, unless a complete one with the same parameters exists."""
    from mvtrack.data_synth.rigs import ring_rig
    from mvtrack.data_synth.scenes import make_scene
    from mvtrack.data_synth.writer import default_workers, write_scene

    params = {"scene": "dancer", "n_frames": frames, "cameras": cameras, "size": list(size), "degrade": DEGRADE}
    stamp = scene_dir / "demo.json"  # written after the scene is complete
    if stamp.is_file() and (scene_dir / "scene.json").is_file() and read_json(stamp) == params:
        return
    truth = make_scene("dancer", n_frames=frames, seed=0)
    rig = ring_rig(cameras, width=size[0], height=size[1], volume=truth.volume)
    bar = progress(total=cameras, desc="synth", unit="camera")

    def wrap(it):
        for x in it:
            bar.update()
            yield x

    write_scene(scene_dir, truth, rig, degrade=DEGRADE, formats=("mp4",), seed=0,
                workers=workers or default_workers(), progress=wrap)
    bar.close()
    write_json(stamp, params)


def run(args) -> int:
    if args.frames < 3:
        raise InputError(f"--frames: at least 3, got {args.frames}")
    if args.cameras < 3:
        raise InputError(f"--cameras: at least 3, got {args.cameras}")
    size = parse_resolution(args.resolution)
    out = Path(args.out)
    scene_dir, run_dir = out / "scene", out / "run"
    synth_demo_scene(scene_dir, frames=args.frames, cameras=args.cameras, size=size, workers=args.workers)
    result = run_pipeline(scene_dir, run_dir, demo_config(), workers=args.workers)
    if not args.quiet:
        print(demo_header(args.frames, args.cameras, size))
        print(pipeline_summary(result))
    return 0
