"""The track stage with appearance anchors: flow from the scene's own frames pins a spin.

A textured sphere spinning about its vertical axis has the same silhouettes, hence the same
visual hull, in every frame: the geometry-only tracker cannot follow the spin and stays put (the
control), while the anchors, computed by the stage from the rendered colour frames, must carry
the mesh along.
"""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest
import trimesh
from mvtrack.data_synth.rigs import ring_rig
from mvtrack.data_synth.scenes import scene_from_sequence
from mvtrack.data_synth.writer import write_scene
from mvtrack.recon.fileio import load_npz
from mvtrack.recon.layout import RunLayout
from mvtrack.recon.meshio import read_mesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from mvtrack.config import load_config
from mvtrack.pipeline import run_pipeline

N_FRAMES = 6
SPIN_DEG = 3.0  # per frame: 1.6 cm per frame at the sphere's equator, 8 cm over the sequence


@pytest.fixture(scope="module")
def spinning_scene(tmp_path_factory):
    s = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    v0 = np.asarray(s.vertices) + [0.0, 0.0, 0.5]
    rot = [Rotation.from_rotvec([0, 0, np.radians(SPIN_DEG * t)]).as_matrix() for t in range(N_FRAMES)]
    truth = scene_from_sequence(np.stack([v0 @ r.T for r in rot]), np.asarray(s.faces, np.int64))
    root = tmp_path_factory.mktemp("spin")
    rig = ring_rig(4, width=320, height=240, volume=truth.volume)
    write_scene(root / "scene", truth, rig, formats=("png",), seed=0)
    run_pipeline(root / "scene", root / "recon", _config(0.0), stages=("recon",), workers=1)
    return root, truth


def _config(weight):
    cfg = load_config(preset="default")
    return dataclasses.replace(
        cfg, segmentation=dataclasses.replace(cfg.segmentation, method="given"),
        carving=dataclasses.replace(cfg.carving, resolution=64),
        track=dataclasses.replace(cfg.track, appearance_weight=weight))


def _run(root, truth, weight):
    run = root / f"run_w{weight:g}"
    if run.exists():  # the geometry-only control, shared by the tests
        shutil.rmtree(run)
    shutil.copytree(root / "recon", run)  # the same hulls for both runs
    # force: the copied run.json pins the recon run's track config; only the track stage reruns
    out = run_pipeline(root / "scene", run, _config(weight), stages=("track",), workers=1, force=True)
    lay = RunLayout(run)
    tracked = np.stack([read_mesh(lay.track_mesh(t))[0] for t in range(N_FRAMES)])
    index = cKDTree(truth.vertices[0]).query(tracked[0])[1]  # as eval: nearest at frame 0
    err = np.linalg.norm(tracked - truth.vertices[:, index], axis=2).mean(axis=1)
    return out, err, lay, _tangential(tracked[-1], truth.vertices[-1, index])


def _tangential(tracked, truth):
    """Mean error along the sphere's surface (the normal component removed), metres: the slide
    the hulls cannot see."""
    n = truth - truth.mean(axis=0)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    e = tracked - truth
    return float(np.linalg.norm(e - np.sum(e * n, axis=1, keepdims=True) * n, axis=1).mean())


def test_synthesized_targets_carry_the_spin_through_the_stage(spinning_scene):
    """The stage builds the anchors (the reference's frame-0 texture rendered at each frame's
    geometry-only fit, flow to the frame's images): the mesh follows the spin. Control: geometry
    alone misses most of it. Tolerance: the error grows by at most a quarter of the control's
    growth over the sequence (measured: 0.35 cm against the control's 5.2 cm; frame 0's error,
    1.8 cm, is the 4-camera hull's and the nearest-vertex correspondence's, the same for both)."""
    root, truth = spinning_scene
    _, err_geo, _, tan_geo = _run(root, truth, 0.0)
    out, err_syn, lay, tan_syn = _run(root, truth, 30.0)
    recs = out["track"]["frames"]
    assert all(r["status"] == "ok" for r in recs.values())
    assert all(recs[f"{t:06d}"]["appearance"]["rows"] > 500 for t in range(1, N_FRAMES))
    slide = np.linalg.norm(truth.vertices[-1] - truth.vertices[0], axis=1).mean()
    assert err_geo[-1] > 0.7 * slide
    assert err_syn[-1] - err_syn[0] < 0.25 * (err_geo[-1] - err_geo[0])
    print(f"tangential error at the last frame: geometry {tan_geo:.4f} m, anchors {tan_syn:.4f} m")
    st = load_npz(lay.track_dir / "state" / f"{N_FRAMES - 1:06d}.npz")
    assert "appearance_index" not in st  # nothing to save: the targets depend on the key frame only


def test_retired_appearance_source_is_refused(tmp_path):
    """``[track] appearance_source`` (point tracks or synthesized targets) is gone, one source
    left: a config file that still sets it is refused with its file and option named."""
    from mvtrack.checks import InputError

    cfg = tmp_path / "old.toml"
    cfg.write_text('[track]\nappearance_source = "tracks"\n')
    with pytest.raises(InputError, match=r"old\.toml\.track: unknown option.*appearance_source"):
        load_config(cfg)


def test_synthesized_anchors_keep_the_stage_threaded_and_bit_identical(spinning_scene, monkeypatch):
    """With the rows measured at each frame's own fit, the stage overlaps frame t's surface
    detail with frame t+1's fit (``run_track_stage(threads=2)`` reaches ``run_frames`` with two
    threads); the frames' states and the sequence equal the one-thread run's to the bit, and the
    anchors did act (rows every frame)."""
    import mvtrack.track_stage as stage

    used = []
    run_frames = stage.run_frames

    def counted(*args, threads, **kwargs):
        used.append(threads)
        return run_frames(*args, threads=threads, **kwargs)

    monkeypatch.setattr(stage, "run_frames", counted)
    run_track_stage = stage.run_track_stage
    root, _ = spinning_scene
    cfg = _config(30.0)
    runs = {}
    for threads in (1, 2):
        run = root / f"run_synth_threads{threads}"
        if run.exists():
            shutil.rmtree(run)
        shutil.copytree(root / "recon", run)
        out = run_track_stage(run, cfg.track, cfg.sequence, detail=cfg.detail, threads=threads, fps=25.0)
        assert all(r["status"] == "ok" and r["appearance"]["rows"] > 500 for r in out["frames"].values())
        runs[threads] = RunLayout(run)
    for t in range(N_FRAMES):
        a, b = load_npz(runs[1].track_state(t)), load_npz(runs[2].track_state(t))
        assert sorted(a) == sorted(b) and all(np.array_equal(a[k], b[k]) for k in a), t
    assert np.array_equal(load_npz(runs[1].sequence_npz)["vertices"], load_npz(runs[2].sequence_npz)["vertices"])
    assert used == [1, 2]
