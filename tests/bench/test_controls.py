"""bench.common.control_runs: the "tracking did nothing" controls of the silhouette headlines."""

import json

import numpy as np
import pytest
import trimesh
from mvtrack.recon.meshio import read_mesh, write_mesh

from bench.common import control_runs, set_blas_threads


def _sphere_run(tmp_path, shifts):
    """A run directory whose reference is a sphere of radius 0.5 m and whose frame-t hull is that
    sphere moved by ``shifts[t]`` (None: an empty frame, no hull)."""
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    v, f = np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)
    run = tmp_path / "run"
    (run / "track").mkdir(parents=True)
    (run / "recon").mkdir()
    (run / "silhouettes" / "cam0").mkdir(parents=True)
    (run / "run.json").write_text(json.dumps({"scene": "x"}))
    write_mesh(run / "track" / "reference.ply", v, f)
    for t, shift in enumerate(shifts):
        write_mesh(run / "track" / f"{t:06d}.ply", v, f)  # the tracked output: not read by the controls
        if shift is not None:
            write_mesh(run / "recon" / f"{t:06d}.ply", v + shift, f)
    return run, v, f


def _distance_to_sphere(points, centre):
    return np.abs(np.linalg.norm(points - centre, axis=1) - 0.5)


def test_controls_leave_the_reference_and_snap_it_to_each_hull(tmp_path):
    # 2 cm along x: well within the detail's reach (2 mean edges = 11 cm on this sphere)
    shifts = [np.array([0.0, 0.0, 0.0]), np.array([0.02, 0.0, 0.0]), None]
    run, v, f = _sphere_run(tmp_path, shifts)
    dirs = control_runs(run, tmp_path / "controls")
    for t in range(3):
        uv, uf = read_mesh(dirs["unmoved"] / "track" / f"{t:06d}.ply")
        np.testing.assert_allclose(uv, v, atol=1e-6)  # float32 PLY: a micrometre
        assert np.array_equal(uf, f)
    # the snapped reference lies on frame 1's hull: mean distance under 1 mm, from 10 mm (a 2 cm
    # shift is 2 cm x mean |cos| = 1 cm from the moved sphere on average)
    dv, _ = read_mesh(dirs["unmoved_detail"] / "track" / "000001.ply")
    before = _distance_to_sphere(v, shifts[1]).mean()
    after = _distance_to_sphere(dv, shifts[1]).mean()
    assert before > 0.009 and after < 0.001, (before, after)
    # no hull: nothing to snap onto, the reference stays
    ev, _ = read_mesh(dirs["unmoved_detail"] / "track" / "000002.ply")
    np.testing.assert_allclose(ev, v, atol=1e-6)
    for d in dirs.values():  # scored like the run: its run.json and silhouettes
        assert (d / "run.json").read_text() == (run / "run.json").read_text()
        assert (d / "silhouettes" / "cam0").is_dir()


def test_controls_on_worker_processes_write_the_same_meshes(tmp_path):
    shifts = [np.array([0.01 * t, 0.0, 0.005 * t]) for t in range(4)]
    run, _, _ = _sphere_run(tmp_path, shifts)
    one = control_runs(run, tmp_path / "one")["unmoved_detail"]
    two = control_runs(run, tmp_path / "two", workers=2)["unmoved_detail"]
    for t in range(4):
        name = f"{t:06d}.ply"
        assert (one / "track" / name).read_bytes() == (two / "track" / name).read_bytes()


def test_blas_threads_cannot_be_set_after_numpy_loaded():
    assert set_blas_threads(0) == "library default"
    with pytest.raises(RuntimeError, match="numpy was imported"):
        set_blas_threads(1)
