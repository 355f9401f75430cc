"""CPU seconds of the whole track stage (`mvtrack track`), per part: the EM, the surface
detail, the temporal smoothing, the file reads and the writes (issue 15's target: track stage
end to end <= 0.5 s/frame, 5k-vertex reference, 10k-vertex hulls, 2 cores).

The scene and recon run are ``bench_realmotion``'s (same arguments, same ``--work``, reused);
the recon run's ``recon/`` and ``run.json`` are copied to a temporary run directory and
``mvtrack track RUN -q`` runs there in this process with the default configs, its functions
wrapped by CPU-time counters (``time.process_time``: every thread of the process, so it
survives a loaded machine better than wall time): ``SequenceTracker.step`` (EM, recovery and
surface detail; the detail's share is ``_surface_detail``), ``SequenceTracker.smoothed``,
``build_reference``, the stage's mesh/point/state reads and its writes (the per-frame state
``.npz`` and mesh ``.ply``, then the smoothed meshes, ``sequence.npz``, ``.pc2``, ``.glb``).
``em_s`` is the step without the detail. Everything else of the stage (configs, run.json,
logging) is ``other_s``.

Usage: ``python bench/bench_track_stage.py [SOURCE] [--frames 60] [--degrade shadows=0.5]
[--segmentation given] [--work DIR]``; prints one JSON object (``run_all --only
bench_track_stage`` stores it in bench/out/bench_track_stage.json). Without arguments: the
built-in dancer, 60 frames, as ``bench_realmotion``'s default.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_realmotion import prepare, scene_arguments  # noqa: E402

from bench.common import code_version  # noqa: E402

PARTS = {"writes": ("save_npz", "write_mesh", "write_pc2", "write_glb"),
         "reads": ("read_points", "read_mesh", "load_npz")}


def timed_stage(run: Path) -> dict:
    """Run ``mvtrack track run -q`` in this process; CPU seconds of each part (see the module doc)."""
    from mvtrack.track.sequence import SequenceTracker

    import mvtrack.track_stage as stage
    from mvtrack.cli import main

    spent: dict[str, float] = {}

    def wrap(owner, name: str, key: str) -> None:
        f = getattr(owner, name)

        def counted(*args, **kwargs):
            c0 = time.process_time()
            try:
                return f(*args, **kwargs)
            finally:
                spent[key] = spent.get(key, 0.0) + time.process_time() - c0

        setattr(owner, name, counted)

    for key, names in PARTS.items():
        for name in names:
            wrap(stage, name, key)
    wrap(SequenceTracker, "step", "step")
    wrap(SequenceTracker, "_surface_detail", "detail")
    wrap(SequenceTracker, "smoothed", "smoothing")
    wrap(stage, "build_reference", "reference")
    w0, c0 = time.perf_counter(), time.process_time()
    if main(["track", str(run), "-q"]) != 0:
        raise SystemExit(f"mvtrack track {run} failed")
    spent["total"] = time.process_time() - c0
    spent["wall"] = time.perf_counter() - w0
    return spent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    scene_arguments(ap)
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    version = code_version()  # before the run: the code it imported, whatever is committed meanwhile
    scene, run = prepare(args.source, work, args.frames, args.degrade, args.segmentation)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench_track_stage_") as tmp:
        copy = Path(tmp) / run.name
        copy.mkdir()
        shutil.copytree(run / "recon", copy / "recon")
        shutil.copy2(run / "run.json", copy / "run.json")
        spent = timed_stage(copy)
        state = json.loads((copy / "run.json").read_text())["track"]
    frames = len(state["frames"])
    per = lambda key: round(spent.get(key, 0.0) / frames, 4)  # noqa: E731
    listed = sum(spent.get(k, 0.0) for k in ("step", "smoothing", "reference", "reads", "writes"))
    result = {
        "source": args.source, "frames": args.frames, "degrade": args.degrade, "segmentation": args.segmentation,
        "scene": str(scene), "run": str(run), "code": version,
        "reference_vertices": state["reference"]["vertices"], "patches": state["reference"]["patches"],
        "cpu_s_per_frame": {
            "em_s": round((spent["step"] - spent.get("detail", 0.0)) / frames, 4), "detail_s": per("detail"),
            "smoothing_s": per("smoothing"), "writes_s": per("writes"), "reads_s": per("reads"),
            "reference_s": per("reference"), "other_s": round((spent["total"] - listed) / frames, 4),
            "total_s": per("total")},
        "wall_s_per_frame": per("wall"),
        "load_average_1min": [round(load0, 2), round(os.getloadavg()[0], 2)],
        "target_s_per_frame": 0.5,
    }
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
