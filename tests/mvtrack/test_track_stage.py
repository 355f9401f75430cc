"""The track stage at the file edge: hard frames are flagged and survived, not fatal."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from mvtrack.checks import InputError
from mvtrack.recon.layout import RunLayout
from mvtrack.recon.meshio import read_mesh, write_mesh, write_points
from mvtrack.track.config import TrackConfig

from mvtrack.track_stage import SequenceConfig, run_track_stage


def _sphere_sequence(n_frames=6, step=0.02):
    s = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    v0 = np.asarray(s.vertices) + [0, 0, 1.0]
    f = np.asarray(s.faces, dtype=np.int64)
    return [v0 + [step * t, 0, 0] for t in range(n_frames)], f


def _write_recon(run, verts, faces, *, skip=(), garbage=(), seed=0):
    lay = RunLayout(run)
    rng = np.random.default_rng(seed)
    for t, v in enumerate(verts):
        if t in skip:
            continue
        m = trimesh.Trimesh(v, faces, process=False)
        if t in garbage:  # the "subject" is replaced by clutter far from where it was
            pts = rng.uniform(-3, 3, size=(2000, 3)) + [10, 10, 0]
            nrm = rng.normal(size=(2000, 3))
        else:
            pts, fid = trimesh.sample.sample_surface_even(m, 2000, seed=seed + t)
            nrm = m.face_normals[fid]
        write_mesh(lay.recon_mesh(t), v, faces)
        write_points(lay.recon_points(t), np.asarray(pts), np.asarray(nrm))
    return lay


SEQ = SequenceConfig(reference_vertices=5000)
TRACK = TrackConfig(max_iters=15)


def _own_vertices(lay: RunLayout, t: int) -> np.ndarray:
    """Frame t's own result (before the temporal smoothing), from its saved state."""
    from mvtrack.recon.fileio import load_npz

    return load_npz(lay.track_state(t))["vertices"]


def test_frame_without_observations_holds_pose_and_recovers(tmp_path):
    verts, faces = _sphere_sequence()
    lay = _write_recon(tmp_path, verts, faces, skip=(3,))
    # frame 3 has no recon output at all: the frame range has a hole
    with pytest.raises(InputError, match=r"frames \[3\] missing"):
        run_track_stage(tmp_path, TRACK, SEQ)
    # an empty points file (empty visual hull) is a hard frame, not a hole
    write_points(lay.recon_points(3), np.zeros((0, 3)), np.zeros((0, 3)))
    out = run_track_stage(tmp_path, TRACK, SEQ)
    status = {k: r["status"] for k, r in out["frames"].items()}
    assert status["000003"] == "no_data" and all(s == "ok" for k, s in status.items() if k != "000003")
    v2 = _own_vertices(lay, 2)
    v3, _ = read_mesh(lay.track_mesh(3))
    # held the last good pose (frame 2's own result: its mesh is then smoothed with its
    # neighbours, the held frame is not; float32 PLY)
    assert np.abs(v3 - v2).max() < 1e-6
    # and recovers: frame 5 follows the data again (sphere centre within 5 mm of the truth)
    v5, _ = read_mesh(lay.track_mesh(5))
    assert np.linalg.norm(v5.mean(0) - verts[5].mean(0)) < 5e-3


def test_diverging_frame_is_flagged_and_the_last_good_pose_kept(tmp_path):
    verts, faces = _sphere_sequence()
    lay = _write_recon(tmp_path, verts, faces, garbage=(2,))
    out = run_track_stage(tmp_path, TRACK, SEQ)
    rec = out["frames"]["000002"]
    assert rec["status"] == "diverged" and "outlier fraction" in rec["reason"]
    v1 = _own_vertices(lay, 1)
    v2, _ = read_mesh(lay.track_mesh(2))
    assert np.abs(v2 - v1).max() < 1e-6
    v5, _ = read_mesh(lay.track_mesh(5))
    assert np.linalg.norm(v5.mean(0) - verts[5].mean(0)) < 5e-3


def test_no_recon_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="no reconstructed frames; run `mvtrack recon` first"):
        run_track_stage(tmp_path, TRACK, SEQ)


def test_template_far_from_data_is_refused(tmp_path):
    verts, faces = _sphere_sequence(n_frames=2)
    _write_recon(tmp_path, verts, faces)
    far = tmp_path / "far.ply"
    write_mesh(far, verts[0] + [5.0, 0, 0], faces)
    with pytest.raises(InputError, match="far.ply: template unusable: .*place the template where the subject is"):
        run_track_stage(tmp_path, TRACK, SequenceConfig(reference=str(far)))


def test_template_with_bad_topology_is_refused(tmp_path):
    verts, faces = _sphere_sequence(n_frames=2)
    _write_recon(tmp_path, verts, faces)
    bad = tmp_path / "flipped.ply"
    f = faces.copy()
    f[:10] = f[:10, ::-1]  # inconsistent winding
    write_mesh(bad, verts[0], f)
    with pytest.raises(InputError, match="flipped.ply: template unusable: .*not an oriented manifold"):
        run_track_stage(tmp_path, TRACK, SequenceConfig(reference=str(bad)))


def test_tracking_order_runs_forward_then_backward_from_the_reference():
    from mvtrack.track_stage import tracking_order

    assert tracking_order([0, 1, 2, 3, 4], 2) == [2, 3, 4, 1, 0]
    assert tracking_order([0, 1, 2], 0) == [0, 1, 2]


def test_backward_pass_follows_the_data(tmp_path):
    # the sphere moves along x; whichever frame is the reference, every frame must follow it
    verts, faces = _sphere_sequence(n_frames=6)
    lay = _write_recon(tmp_path, verts, faces)
    out = run_track_stage(tmp_path, TrackConfig(max_iters=30), SequenceConfig(reference="auto"))
    assert all(r["status"] == "ok" for r in out["frames"].values())
    for t in range(6):
        v, _ = read_mesh(lay.track_mesh(t))
        # within a third of the 2 cm step: EM stops with a few mm of lag; starting the backward
        # pass from the wrong pose would leave a whole step (2 cm) or more
        assert np.linalg.norm(v.mean(0) - verts[t].mean(0)) < 7e-3


def test_track_stage_refuses_to_resume_with_another_config_unless_forced(tmp_path):
    """Resuming frame by frame with changed options would mix two configs' frames silently."""
    from mvtrack.config import PipelineConfig
    from mvtrack.rundir import RunDir
    from mvtrack.stages import track_stage

    verts, faces = _sphere_sequence(n_frames=3)
    _write_recon(tmp_path, verts, faces)
    cfg = PipelineConfig.from_dict({"track": {"max_iters": 5}})
    with RunDir(tmp_path) as rd:
        first = track_stage(rd, cfg)
        assert track_stage(rd, cfg)["frames"]["000002"]["status"] == "skipped"  # same config: resumes
        other = PipelineConfig.from_dict({"track": {"max_iters": 5, "patch_size": 2}})
        with pytest.raises(InputError, match="track outputs were made with a different config .*track"):
            track_stage(rd, other)
        again = track_stage(rd, other, force=True)
    assert all(r["status"] == "ok" for r in again["frames"].values())  # recomputed, none skipped
    assert again["reference"]["patches"] > first["reference"]["patches"]  # smaller patches: more of them


def _larger_hulls(lay, verts, radius=0.31):
    """Hull meshes of frames >= 1 replaced by spheres 1 cm larger than the points the EM fits."""
    for t in range(1, len(verts)):
        s = trimesh.creation.icosphere(subdivisions=5, radius=radius)
        write_mesh(lay.recon_mesh(t), np.asarray(s.vertices) + verts[t].mean(0), np.asarray(s.faces))


def test_surface_detail_shapes_the_output_only(tmp_path):
    """The detail moves the written meshes onto each frame's hull; the motions (the next frame's
    start) are the EM's, bit for bit, so the detail cannot enter the tracking."""
    from mvtrack.recon.fileio import load_npz
    from mvtrack.track.detail import DetailConfig

    n = 6
    verts, faces = _sphere_sequence(n_frames=n)
    runs = {}
    for name, detail in (("plain", DetailConfig(enabled=False)), ("detail", DetailConfig())):
        lay = _write_recon(tmp_path / name, verts, faces)
        _larger_hulls(lay, verts)
        runs[name] = (lay, run_track_stage(lay.root, TRACK, SEQ, detail=detail))
    radius = {name: [] for name in runs}
    for t in range(1, n):
        states = {k: load_npz(lay.root / "track" / "state" / f"{t:06d}.npz") for k, (lay, _) in runs.items()}
        assert np.array_equal(states["plain"]["rotations"], states["detail"]["rotations"])
        assert np.array_equal(states["plain"]["centres"], states["detail"]["centres"])
        assert runs["detail"][1]["frames"][f"{t:06d}"]["detail"]["mean_offset_m"] > 3e-3
        for k, (lay, _) in runs.items():
            v, _ = read_mesh(lay.track_mesh(t))
            radius[k].append(np.median(np.linalg.norm(v - verts[t].mean(0), axis=1)))
    # EM on the 0.30 m points; the detail onto the 0.31 m hulls in every frame (1.5 mm: a
    # fifth of the 1 cm offset, well above the sphere's 0.3 mm chord sag)
    assert np.all(np.abs(np.array(radius["plain"]) - 0.30) < 2e-3)
    # the detail is smoothed in time (each frame's blended half and half with the one carried
    # from the previous frame): the 1 cm jump of the hulls at frame 1 is followed without
    # overshoot, half the remaining gap per frame, within 1.5 mm from frame 3 on
    r = np.array(radius["detail"])
    assert np.all(np.diff(r) > -2e-4) and np.all(r < 0.31 + 1e-3)
    assert abs(r[0] - 0.305) < 1.5e-3 and np.all(np.abs(r[2:] - 0.31) < 1.5e-3)


def test_a_resumed_run_writes_what_a_run_through_writes(tmp_path):
    """A run stopped after frame 2 and resumed writes the same frames 3-4 as one that ran
    through: the tracker's state comes back from the frame states."""
    from mvtrack.track.detail import DetailConfig

    temporal = DetailConfig()
    verts, faces = _sphere_sequence(n_frames=5)
    full = _write_recon(tmp_path / "full", verts, faces)
    part = _write_recon(tmp_path / "part", verts, faces)
    for lay in (full, part):
        _larger_hulls(lay, verts)
    run_track_stage(full.root, TRACK, SEQ, detail=temporal)
    run_track_stage(part.root, TRACK, SEQ, detail=temporal)
    for t in (3, 4):  # as if the first run had stopped after frame 2
        part.track_mesh(t).unlink()
    out = run_track_stage(part.root, TRACK, SEQ, detail=temporal)
    assert out["frames"]["000002"]["status"] == "skipped" and out["frames"]["000003"]["status"] == "ok"
    for t in (3, 4):
        a, _ = read_mesh(full.track_mesh(t))
        b, _ = read_mesh(part.track_mesh(t))
        assert np.abs(a - b).max() < 1e-6  # metres (float32 PLY)


def test_sequence_tracker_on_arrays_reproduces_the_stage(tmp_path):
    """The stage is load -> SequenceTracker.step -> save: the same tracker fed the same arrays
    from Python gives the very vertices and statuses the stage wrote (float32 PLY: 1e-6 m)."""
    from mvtrack.recon.fileio import load_npz
    from mvtrack.recon.meshio import read_points
    from mvtrack.track import SequenceTracker
    from mvtrack.track.mesh import Reference

    verts, faces = _sphere_sequence(n_frames=5)
    lay = _write_recon(tmp_path, verts, faces, skip=(), garbage=(3,))
    out = run_track_stage(tmp_path, TRACK, SEQ)
    ref = Reference(*read_mesh(lay.track_dir / "reference.ply"))
    st = SequenceTracker(ref, range(5), track=TRACK, sequence=SEQ)
    own, statuses = {}, {}
    for t in st.order:
        p, n = read_points(lay.recon_points(t))
        o = st.step(p, n, frame=t, hull=read_mesh(lay.recon_mesh(t)))
        assert o.status.value == out["frames"][f"{t:06d}"]["status"]
        assert np.abs(o.vertices - load_npz(lay.track_state(t))["vertices"]).max() < 1e-12  # the frame's own
        own[t], statuses[t] = o.vertices, o.status
    # the meshes: smoothed in time
    final = st.smoothed(np.stack([own[t] for t in range(5)]), [statuses[t] for t in range(5)], fps=25.0)  # no scene: 25
    assert SEQ.temporal_smoothing > 0 and np.abs(final - np.stack([own[t] for t in range(5)])).max() > 1e-4
    for t in range(5):
        v, _ = read_mesh(lay.track_mesh(t))
        assert np.abs(final[t] - v).max() < 1e-6


def test_the_carved_reference_is_saved_and_reused_on_resume(tmp_path, monkeypatch):
    """Frame 0's hull carries a 4 cm phantom bump that frames 1-4 (the plain sphere, moving)
    do not: the stage's reference is carved by the first pass (reference.json says so), and a
    resumed run tracks that saved reference without a second first pass."""
    import mvtrack.track.carving as carving
    from mvtrack.recon.fileio import read_json

    verts, faces = _sphere_sequence(n_frames=5)
    centre = np.array([0.0, 0.0, 1.0])
    u = (verts[0] - centre) / 0.3
    ang = np.arccos(np.clip(u[:, 0], -1.0, 1.0))
    bump = np.where(ang < np.radians(35), 0.04 * np.cos(0.5 * np.pi * ang / np.radians(35)) ** 2, 0.0)
    verts[0] = verts[0] + bump[:, None] * u
    lay = _write_recon(tmp_path, verts, faces)
    # the first pass as the test's TRACK says (15 iterations), not capped at 10: what is tested
    # here is the saving and reuse; with the cap (the product's default) the bump's top is carved
    # 4.96 mm, under this test's 5 mm (docs/tracking.md, "Carving the reference by a first pass";
    # tests/track/test_reference.py carves a bump through the capped first pass)
    monkeypatch.setattr(carving, "FIRST_PASS_MAX_ITERS", TRACK.max_iters)
    out = run_track_stage(tmp_path, TRACK, SEQ)
    meta = read_json(lay.reference_json)
    assert meta["carving"]["frames"] == 5 and out["reference"]["carving"] == meta["carving"]
    ref, _ = read_mesh(lay.reference_mesh)
    top = int(np.argmax(bump))

    assert np.linalg.norm(ref[top] - centre) < 0.34 - 0.005  # the bump's top carved by > 5 mm
    assert np.abs(np.linalg.norm(ref[bump == 0] - centre, axis=1) - 0.3).max() < 0.01  # the rest kept (1 cm)

    def no_first_pass(*a, **k):
        raise AssertionError("the saved reference should be reused")

    monkeypatch.setattr(carving.ReferenceCarver, "__init__", no_first_pass)
    for t in (3, 4):
        lay.track_mesh(t).unlink()
    again = run_track_stage(tmp_path, TRACK, SEQ)
    assert again["frames"]["000004"]["status"] == "ok"
    assert np.array_equal(read_mesh(lay.reference_mesh)[0], ref)
    # a template or reference_carving = false: no first pass at all
    import dataclasses
    other = _write_recon(tmp_path / "off", verts, faces)
    run_track_stage(other.root, TRACK, dataclasses.replace(SEQ, reference_carving=False))
    assert "carving" not in read_json(other.reference_json)
