"""Per-view false negatives and false positives of recon runs' silhouettes against the truth.

For each ``LABEL=RUN`` (a ``mvtrack recon`` run directory of SCENE, e.g. a ``bench_realmotion.py``
``_recon_plate`` run), at the frames ``--frames``: per camera, the pixels of ``gt/masks`` the
run's ``silhouettes/`` miss (fn) and the pixels they add (fp), as % of the true silhouette area
summed over those frames. Written for the plate refit's lower-leg losses on the horse from the
videos (docs/recon.md, the plate refit): which views lose what at frame 0, the tracking reference.
The runs do not record the commit that made them: the caller names it in LABEL. Not a
``bench_*`` script: it measures runs made elsewhere, so ``make bench`` has nothing to run (its
JSONs, ``bench/out/bench_silhouette_errors_*.json``, were written under that name at 70a9da9).

Usage: ``python bench/silhouette_errors.py SCENE LABEL=RUN [LABEL=RUN ...] [--frames 0] [--out J]``.
Prints one JSON object.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
from common import code_version, write_result


def errors(scene: Path, run: Path, frames: list[int]) -> dict:
    out = {}
    for cam in sorted(p.name for p in (run / "silhouettes").iterdir()):
        fn = fp = area = 0
        for t in frames:
            g = cv2.imread(str(scene / "gt" / "masks" / cam / f"{t:06d}.png"), cv2.IMREAD_GRAYSCALE) > 127
            m = cv2.imread(str(run / "silhouettes" / cam / f"{t:06d}.png"), cv2.IMREAD_GRAYSCALE) > 127
            fn += int(np.count_nonzero(g & ~m))
            fp += int(np.count_nonzero(m & ~g))
            area += int(np.count_nonzero(g))
        out[cam] = {"fn_pct": round(100 * fn / area, 3), "fp_pct": round(100 * fp / area, 3),
                    "fn_px": fn, "true_area_px": area}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("runs", nargs="+", metavar="LABEL=RUN")
    ap.add_argument("--frames", default="0", help="comma-separated frame indices")
    ap.add_argument("--out")
    args = ap.parse_args()
    frames = [int(x) for x in args.frames.split(",")]
    result = {"scene": args.scene, "frames": frames, "git": code_version(), "runs": {}}
    for item in args.runs:
        label, _, run = item.partition("=")
        result["runs"][label] = {"run": run, "per_camera": errors(Path(args.scene), Path(run), frames)}
    write_result(result, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
