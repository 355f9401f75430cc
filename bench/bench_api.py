"""Issue 14's Check on the issue's own scene: ``mvtrack synth dancer --frames 12`` (8 cameras,
640x480), then ``mvtrack run`` (recon and track stages), then the same from Python only:
``recon.FrameReconstructor`` on every frame and ``track.SequenceTracker`` over them, hull meshes
and the reference rounded to float32 as the run's PLY files store them. Prints JSON: the largest
vertex difference against ``run/track/NNNNNN.ply`` (metres), whether every status equals
run.json's, the same difference without the float32 rounding, and wall/CPU seconds of each path.

Usage: ``python bench/bench_api.py [--frames 12] [--workdir DIR]``
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from common import code_version, headline
from mvtrack.checks import EmptyResultError
from mvtrack.recon import (
    CarvingConfig,
    FrameReconstructor,
    RunLayout,
    Scene,
    SegmentationConfig,
    Segmenter,
    make_grid,
    read_mesh,
)
from mvtrack.track import Reference, SequenceConfig, SequenceTracker, build_reference

from mvtrack.cli import main


def _clock():
    return time.perf_counter(), time.process_time()


def _since(t):
    return {"wall_s": round(time.perf_counter() - t[0], 2), "cpu_s": round(time.process_time() - t[1], 2)}


def _track(hulls, frames, grid, rounded: bool, fps: float):
    def as_stored(v):
        return v.astype(np.float32).astype(np.float64) if rounded else v

    def mesh(t):
        h = hulls[t]
        return None if h is None else (as_stored(h.vertices), h.faces)

    ref, info = build_reference(SequenceConfig(), frames, hull=mesh,
                                points=lambda t: (hulls[t].points, hulls[t].point_normals),
                                bounds=(grid.volume_min, grid.volume_max))
    ref = Reference(as_stored(ref.vertices), ref.faces)
    tracker = SequenceTracker(ref, frames, start=info["frame"], bounds=(grid.volume_min, grid.volume_max))
    out = {}
    for t in tracker.order:
        h = hulls[t]
        out[t] = tracker.step(None if h is None else h.points, None if h is None else h.point_normals,
                              frame=t, hull=mesh(t))
    # the meshes mvtrack run writes: the frames' results smoothed in time
    final = tracker.smoothed(np.stack([out[t].vertices for t in frames]), [out[t].status for t in frames],
                             fps=fps)
    return {t: dataclasses.replace(out[t], vertices=v) for t, v in zip(frames, final)}


def run(frames: int, workdir: Path) -> dict:
    scene_dir, run_dir = workdir / "scene", workdir / "run"
    t = _clock()
    assert main(["synth", "dancer", str(scene_dir), "--frames", str(frames), "-q"]) == 0
    synth = _since(t)
    t = _clock()
    assert main(["run", str(scene_dir), str(run_dir), "--stages", "recon,track", "--workers", "1", "-q"]) == 0
    cli = _since(t)

    t = _clock()
    scene = Scene.open(scene_dir)
    order = list(range(scene.n_frames))
    segment = Segmenter(scene, SegmentationConfig())
    grid = make_grid(scene, CarvingConfig())
    reconstruct = FrameReconstructor(scene.cameras, grid)
    hulls = {}
    for k in order:
        try:
            hulls[k] = reconstruct([segment.mask(c.name, k) for c in scene.cameras], frame=k).hull
        except EmptyResultError:
            hulls[k] = None
    fps = scene.fps or 25.0
    scene.close()
    outcomes = _track(hulls, order, grid, rounded=True, fps=fps)
    api = _since(t)
    raw = _track(hulls, order, grid, rounded=False, fps=fps)

    lay = RunLayout(run_dir)
    cli_v = {k: read_mesh(lay.track_mesh(k))[0] for k in order}
    statuses = {f.frame: f.status for f in lay.record().frames("track")}
    return {
        "scene": f"dancer, {frames} frames, 8 cameras 640x480, default preset",
        "max_vertex_diff_m": float(max(np.abs(cli_v[k] - outcomes[k].vertices).max() for k in order)),
        "statuses_equal": statuses == {k: o.status.value for k, o in outcomes.items()},
        "statuses": sorted(set(statuses.values())),
        "max_vertex_diff_unrounded_m": float(max(np.abs(cli_v[k] - raw[k].vertices).max() for k in order)),
        "max_motion_from_reference_m": float(max(np.linalg.norm(cli_v[k] - cli_v[order[0]], axis=1).max()
                                                 for k in order)),
        "synth": synth, "mvtrack_run_recon_track": cli, "python_api_recon_track": api,
    }


def with_headline(result: dict) -> dict:
    """The headline record: the Check's largest difference, with the unrounded replay as control."""
    return {**result, "headline": headline(
        f"issue 14 Check: Python API vs mvtrack run ({result['scene']})",
        "largest tracked-vertex difference, m (statuses equal: " + str(result["statuses_equal"]).lower() + ")",
        [{"method": "ours: FrameReconstructor + SequenceTracker, float32 like the files",
          "value": result["max_vertex_diff_m"]}],
        [{"method": "the same without the float32 rounding (another reference decimation)",
          "value": result["max_vertex_diff_unrounded_m"]}])}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--workdir", type=Path)
    args = ap.parse_args()
    version = code_version()
    if args.workdir:
        out = run(args.frames, args.workdir)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            out = run(args.frames, Path(tmp))
    print(json.dumps({**with_headline(out), "code": version}, indent=1))
