"""End-to-end smoke test: the whole pipeline on a tiny synthetic scene (4 cameras, 160x120,
5 frames, coarse grid), asserting real properties of what it writes."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.fileio import load_npz
from mvtrack.recon.meshio import read_mesh

from mvtrack.config import load_config
from mvtrack.exports import read_glb_frames, read_pc2
from mvtrack.pipeline import run_pipeline

N_FRAMES = 5


def tiny_config():
    cfg = load_config(preset="fast")
    return dataclasses.replace(
        cfg,
        carving=dataclasses.replace(cfg.carving, resolution=48),
        meshing=dataclasses.replace(cfg.meshing, n_points=3000),
        sequence=dataclasses.replace(cfg.sequence, reference_vertices=1500),
        eval=dataclasses.replace(cfg.eval, overlay_videos=False, surface_samples=3000),
    )


def write_tiny_scene(path, *, n_frames=N_FRAMES, degrade=None):
    from mvtrack.data_synth.rigs import ring_rig
    from mvtrack.data_synth.scenes import make_scene
    from mvtrack.data_synth.writer import write_scene

    truth = make_scene("dancer", n_frames=n_frames, seed=0)
    rig = ring_rig(4, width=160, height=120, volume=truth.volume)
    write_scene(path, truth, rig, degrade=degrade, formats=("png",), seed=0, workers=1)
    return truth


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("smoke")
    truth = write_tiny_scene(root / "scene")
    out = run_pipeline(root / "scene", root / "run", tiny_config(), workers=1)
    return root, truth, out


def test_every_frame_has_the_reference_faces(tiny_run):
    root, _, _ = tiny_run
    ref_v, ref_f = read_mesh(root / "run" / "track" / "reference.ply")
    for t in range(N_FRAMES):
        v, f = read_mesh(root / "run" / "track" / f"{t:06d}.ply")
        assert np.array_equal(f, ref_f) and v.shape == ref_v.shape


def test_sequence_exports_agree(tiny_run):
    root, _, _ = tiny_run
    d = root / "run" / "track"
    seq = load_npz(d / "sequence.npz")
    V = seq["vertices"]
    assert V.shape[0] == N_FRAMES and V.dtype == np.float32
    # float32 storage everywhere: 1e-5 m agreement between the three exports
    assert np.abs(read_pc2(d / "sequence.pc2") - V).max() < 1e-5
    frames, faces = read_glb_frames(d / "sequence.glb")
    assert np.abs(frames - V).max() < 1e-5 and np.array_equal(faces, seq["faces"])
    ply_v, _ = read_mesh(d / f"{N_FRAMES - 1:06d}.ply")
    assert np.abs(ply_v - V[-1]).max() < 1e-5


def test_errors_are_bounded(tiny_run):
    root, truth, _ = tiny_run
    m = json.loads((root / "run" / "eval" / "metrics.json").read_text())
    # at 160x120 one pixel is ~1.5 cm on the subject and the 48^3 grid has 4 cm voxels: a hull
    # this coarse and a tracked mesh over it still overlap the silhouettes to within 25%
    assert m["silhouette"]["error"]["median"] < 0.25
    # tracked vertices within 5% of the subject's height of the truth (1.75 m -> 9 cm), i.e.
    # about two voxels: a gross tracking failure (lost limb, flipped frame) exceeds it
    assert m["ground_truth"]["vertex_error_m"]["mean"] < 0.05 * truth.height


def test_rerun_resumes_and_changes_nothing(tiny_run):
    root, _, _ = tiny_run
    before = {p: p.read_bytes() for p in (root / "run" / "track").glob("*") if p.is_file()}
    out = run_pipeline(root / "scene", root / "run", tiny_config(), workers=1)
    assert all(r["status"] == "skipped" for r in out["track"]["frames"].values())
    after = {p: p.read_bytes() for p in before}
    assert before == after


def test_different_config_is_refused_without_force(tiny_run):
    root, _, _ = tiny_run
    cfg = tiny_config()
    other = dataclasses.replace(cfg, track=dataclasses.replace(cfg.track, max_iters=cfg.track.max_iters + 1))
    with pytest.raises(InputError, match="different config.*track.*--force"):
        run_pipeline(root / "scene", root / "run", other, workers=1, stages=("track",))
