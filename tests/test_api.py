"""The public API: docs/api.md's example runs as written, and issue 14's Check — from Python
only, reconstruct every frame with the recon API, track with ``SequenceTracker`` and compare with
what ``mvtrack run`` wrote for the same scene: vertices equal to 1e-6 m, statuses equal.

The scene is ``mvtrack synth dancer`` with 6 frames and 4 cameras at 320x240 instead of the
issue's 12 frames, 8 cameras at 640x480: the Check runs recon and track three times over (the
command, the doc's example, the rounding-faithful replay), 90 s of CPU at 12 frames on 4
cameras, 34 s at 6; ``bench/bench_api.py`` runs the Check on the issue's full scene. Every
config is the default preset's.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import numpy as np
import pytest
from mvtrack.recon import RunLayout, anchor_source, read_mesh, read_points
from mvtrack.track import Reference, SequenceConfig, SequenceTracker, build_reference

from mvtrack.cli import main
from mvtrack.config import load_config

ROOT = Path(__file__).resolve().parents[1]
N_FRAMES = 6


def doc_example() -> str:
    text = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 1, "docs/api.md should hold exactly one Python example"
    return blocks[0]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """The scene (``mvtrack synth``), what ``mvtrack run`` wrote, and the doc example's namespace."""
    root = tmp_path_factory.mktemp("api")
    scene, run = root / "scene", root / "run"
    assert main(["synth", "dancer", str(scene), "--frames", str(N_FRAMES), "--cameras", "4",
                 "--resolution", "320x240", "--format", "png", "-q"]) == 0
    assert main(["run", str(scene), str(run), "--stages", "recon,track", "--workers", "1", "-q"]) == 0
    code = doc_example()
    assert code.count('"scenes/dancer"') == 1
    ns: dict = {"__name__": "docs_api_example"}
    exec(compile(code.replace('"scenes/dancer"', repr(str(scene))), "docs/api.md", "exec"), ns)
    return scene, RunLayout(run), ns


def test_every_package_exports_what_it_lists():
    for name in ("recon", "track", "eval", "data_synth", "geometry", "checks"):
        mod = importlib.import_module(f"mvtrack.{name}")
        missing = [n for n in mod.__all__ if not hasattr(mod, n)]
        assert mod.__all__ and not missing, (name, missing)


def test_the_doc_example_tracks_the_dancer(made):
    """Against the truth, the doc's own numbers (measured: 0.42% median silhouette error, 2.44 cm
    mean vertex error, most of it the fat 4-camera hull's bias already in frame 0). Bounds with
    margin: 2% of the silhouette area, 3.5 cm (2% of the 1.75 m subject). Control: a tracker
    that held frame 0's pose would be wrong by the whole true motion (3.4 cm mean by the last
    frame); the tracked motion must be within 40% of it (measured 0.6 cm)."""
    _, _, ns = made
    err, verr = ns["error"], ns["vertex_error"]
    assert err.shape == (N_FRAMES, 4) and verr.shape[0] == N_FRAMES
    assert np.nanmedian(err) < 0.02  # fraction of the input silhouette's area
    assert verr.mean() < 0.035  # metres
    truth = np.stack([v for v, _ in ns["truth"]])[:, ns["index"]]
    tracked = np.stack([ns["tracked"][t] for t in ns["frames"]])
    motion = np.linalg.norm(truth[-1] - truth[0], axis=1).mean()
    motion_err = np.linalg.norm((tracked[-1] - tracked[0]) - (truth[-1] - truth[0]), axis=1).mean()
    assert motion > 0.02 and motion_err < 0.4 * motion
    assert {s.value for s in ns["status"].values()} == {"ok"}


def test_check_recon_api_equals_mvtrack_run(made):
    """Per frame: the API's hull is what run/recon holds (float32 PLY: 1e-6 m), its points exactly
    the points file, its final masks the run's silhouettes."""
    _, lay, ns = made
    from mvtrack.recon.fileio import read_mask

    assert lay.recon_frames() == list(range(N_FRAMES))
    for t in range(N_FRAMES):
        h = ns["hulls"][t]
        v, f = read_mesh(lay.recon_mesh(t))
        assert np.array_equal(f, h.faces) and np.abs(v - h.vertices).max() < 1e-6
        p, n = read_points(lay.recon_points(t))
        assert np.array_equal(p, h.points) and np.array_equal(n, h.point_normals)
        for cam, m in zip(ns["scene"].cameras, ns["masks"][t], strict=True):
            assert np.array_equal(read_mask(lay.silhouette(cam.name, t)), m), (t, cam.name)


def test_check_sequence_tracker_equals_mvtrack_run(made):
    """The API's hulls, tracked by SequenceTracker as ``mvtrack track`` does (hull meshes and the
    reference rounded to float32 as the PLY files store them), give run/track's meshes to 1e-6 m
    and run.json's statuses. Control: the tracked frames are far from the reference pose (the
    dancer moves), so two trackers that returned the reference unmoved could not agree here."""
    _, lay, ns = made
    hulls, frames = ns["hulls"], ns["frames"]

    def stored(t):  # the hull as run/recon/NNNNNN.ply holds it
        h = hulls[t]
        return None if h is None else (h.vertices.astype(np.float32).astype(np.float64), h.faces)

    grid, scene, track = ns["grid"], ns["scene"], load_config(preset="default").track
    ref, info = build_reference(SequenceConfig(), frames, hull=stored,  # carved by a first pass, as the stage
                                points=lambda t: (hulls[t].points, hulls[t].point_normals),
                                bounds=(grid.volume_min, grid.volume_max))
    ref = Reference(ref.vertices.astype(np.float32).astype(np.float64), ref.faces)  # run/track/reference.ply
    tracker = SequenceTracker(ref, frames, start=info["frame"], track=track, bounds=(grid.volume_min, grid.volume_max))
    assert track.appearance_weight > 0  # the default preset's anchors, built as the stage builds them
    source = anchor_source(scene, ref.vertices, ref.faces, key_frame=info["frame"], masks=lambda t: ns["masks"][t])
    statuses, own = {}, {}
    for t in tracker.order:
        h = hulls[t]
        anchors = tracker.anchors(source, t) if h is not None else None
        out = tracker.step(None if h is None else h.points, None if h is None else h.point_normals,
                           frame=t, hull=stored(t), anchors=anchors)
        statuses[t], own[t] = out.status.value, out.vertices
    # what run/track/NNNNNN.ply holds: the frames' results smoothed in time
    final = tracker.smoothed(np.stack([own[t] for t in frames]), [statuses[t] for t in frames],
                             fps=ns["scene"].fps)
    moved = []
    for t, out_v in zip(frames, final):
        v, f = read_mesh(lay.track_mesh(t))
        assert np.array_equal(f, ref.faces)
        assert np.abs(v - out_v).max() < 1e-6, t  # metres (float32 PLY: ~1e-7 m rounding)
        moved.append(np.linalg.norm(out_v - ref.vertices, axis=1).max())
    assert {f.frame: f.status for f in lay.record().frames("track")} == statuses  # run.json's
    assert max(moved) > 0.05  # metres: some vertex moved 5 cm from the reference pose
