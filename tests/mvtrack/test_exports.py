import json
import shutil
import struct

import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.sequenceio import read_glb_frames, read_pc2, write_glb, write_pc2

from tests.conftest import sphere


def _sequence(T=6):
    v, f = sphere(subdivisions=2)
    t = np.arange(T)[:, None, None]
    return v[None] + 0.05 * t * np.array([1.0, 0.0, 0.5]), f


def test_pc2_round_trip_and_header(tmp_path):
    V, _ = _sequence()
    write_pc2(tmp_path / "s.pc2", V)
    back = read_pc2(tmp_path / "s.pc2")
    # float32 storage: 1e-6 m on positions of a few metres
    assert back.shape == V.shape and np.abs(back - V).max() < 1e-6
    header = (tmp_path / "s.pc2").read_bytes()
    magic, version, n_points, start, rate, n_samples = struct.unpack_from("<12siiffi", header)
    assert (magic, version, n_points, n_samples) == (b"POINTCACHE2\0", 1, V.shape[1], V.shape[0])


def test_pc2_truncated_is_an_input_error(tmp_path):
    V, _ = _sequence()
    write_pc2(tmp_path / "s.pc2", V)
    data = (tmp_path / "s.pc2").read_bytes()
    (tmp_path / "s.pc2").write_bytes(data[:-7])
    with pytest.raises(InputError, match="s.pc2: size"):
        read_pc2(tmp_path / "s.pc2")


def test_glb_round_trip_frames_and_animation(tmp_path):
    V, f = _sequence(T=5)
    write_glb(tmp_path / "s.glb", V, f, fps=25.0)
    frames, faces = read_glb_frames(tmp_path / "s.glb")
    assert np.array_equal(faces, f)
    assert np.abs(frames - V).max() < 1e-6
    data = (tmp_path / "s.glb").read_bytes()
    jlen = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + jlen])
    anim = doc["animations"][0]
    assert anim["samplers"][0]["interpolation"] == "STEP"
    times = doc["accessors"][anim["samplers"][0]["input"]]
    assert times["count"] == 5 and times["max"][0] == pytest.approx(4 / 25.0)


def test_glb_loads_in_trimesh(tmp_path):
    import trimesh

    V, f = _sequence(T=3)
    write_glb(tmp_path / "s.glb", V, f)
    scene = trimesh.load(tmp_path / "s.glb", process=False)
    (mesh,) = scene.geometry.values()
    assert len(mesh.faces) == len(f) and len(mesh.vertices) == V.shape[1]


# ------------------------------------------------------------- mvtrack export on a run directory
N_FRAMES = 3


def make_truth_run(root):
    """A synthetic scene (4 cameras, 160x120, PNG frames) and a run directory whose tracked
    sequence, hulls and silhouettes are the scene's truth: the export and viewer tests check
    what is written and read back, not tracking accuracy (the smoke test does that)."""
    import shutil

    from mvtrack.data_synth.rigs import ring_rig
    from mvtrack.data_synth.scenes import make_scene
    from mvtrack.data_synth.writer import write_scene
    from mvtrack.recon.fileio import save_npz, write_json
    from mvtrack.recon.meshio import write_mesh

    truth = make_scene("dancer", n_frames=N_FRAMES, seed=0)
    rig = ring_rig(4, width=160, height=120, volume=truth.volume)
    write_scene(root / "scene", truth, rig, formats=("png",), seed=0, workers=1)
    run = root / "run"
    (run / "track").mkdir(parents=True)
    save_npz(run / "track" / "sequence.npz", vertices=truth.vertices.astype(np.float32), faces=truth.faces,
             patch_labels=np.zeros(truth.vertices.shape[1], np.int64), frames=np.arange(N_FRAMES))
    rows = ["frame,camera,error,fp_px,fn_px,iou"]
    for t in range(N_FRAMES):
        write_mesh(run / "recon" / f"{t:06d}.ply", truth.vertices[t], truth.faces)
        for i, cam in enumerate(rig):
            rows.append(f"{t},{cam.name},{0.01 * (t + i):.8f},1,2,0.9")
    for cam in rig:
        shutil.copytree(root / "scene" / "gt" / "masks" / cam.name, run / "silhouettes" / cam.name)
    (run / "eval").mkdir()
    (run / "eval" / "silhouette_error.csv").write_text("\n".join(rows) + "\n")
    write_json(run / "run.json", {"scene": str(root / "scene")})
    return truth, rig, run


@pytest.fixture(scope="module")
def truth_run(tmp_path_factory):
    return make_truth_run(tmp_path_factory.mktemp("export"))


@pytest.fixture(scope="module")
def exported(truth_run):
    from mvtrack.cli import main

    truth, rig, run = truth_run
    assert main(["export", str(run), "--format", "usd", "glb", "ply", "-q"]) == 0
    return truth, rig, run


def _project_through_usd(ucam, points):
    """Pixels of world points through a UsdGeomCamera's own frustum (Gf), our pixel convention."""
    from pxr import Usd

    frustum = ucam.GetCamera(Usd.TimeCode.Default()).frustum
    m = np.array(frustum.ComputeViewMatrix()) @ np.array(frustum.ComputeProjectionMatrix())
    h = np.c_[points, np.ones(len(points))] @ m  # Gf: row vectors
    ndc = h[:, :2] / h[:, 3:4]
    w, hgt = ucam.GetPrim().GetAttribute("mvtrack:imageSize").Get()
    # NDC [-1, 1] spans the image edges; integer pixel coordinates are pixel centres
    return np.c_[(ndc[:, 0] + 1) / 2 * w - 0.5, (1 - ndc[:, 1]) / 2 * hgt - 0.5]


def test_usd_mesh_matches_sequence(exported):
    from mvtrack.recon.fileio import load_npz
    from pxr import Usd, UsdGeom

    truth, rig, run = exported
    seq = load_npz(run / "track" / "sequence.npz")
    stage = Usd.Stage.Open(str(run / "export" / "sequence.usdc"))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == truth.fps and stage.GetFramesPerSecond() == truth.fps
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, N_FRAMES - 1)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/tracked"))
    assert np.all(np.array(mesh.GetFaceVertexCountsAttr().Get()) == 3)
    assert np.array_equal(np.array(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3), seq["faces"])
    assert mesh.GetPointsAttr().GetTimeSamples() == list(range(N_FRAMES))
    for t in range(N_FRAMES):
        pts = np.array(mesh.GetPointsAttr().Get(Usd.TimeCode(t)))
        # both float32: 1 um is far below float32's 0.1 um resolution at 2 m, so this is exact storage
        assert np.abs(pts - seq["vertices"][t]).max() < 1e-6
    # between samples USD interpolates linearly: half way is the mean of the two frames
    mid = np.array(mesh.GetPointsAttr().Get(Usd.TimeCode(0.5)))
    assert np.abs(mid - 0.5 * (seq["vertices"][0] + seq["vertices"][1])).max() < 1e-6


def test_usd_cameras_project_like_ours(exported):
    """The cameras are checked through USD's own projection (Gf.Frustum), not our formulas: the
    mesh's vertices land on the same pixels within 1e-3 px (float32 lens attributes), and the
    camera sits at our camera centre within 1 um."""
    from pxr import Usd, UsdGeom

    truth, rig, run = exported
    stage = Usd.Stage.Open(str(run / "export" / "sequence.usdc"))
    for cam in rig:
        ucam = UsdGeom.Camera(stage.GetPrimAtPath(f"/World/cameras/{cam.name}"))
        assert ucam, cam.name
        uv = _project_through_usd(ucam, truth.vertices[0])
        assert np.abs(uv - cam.project(truth.vertices[0])).max() < 1e-3
        m = np.array(ucam.ComputeLocalToWorldTransform(Usd.TimeCode.Default()))
        assert np.abs(m[3, :3] - cam.center).max() < 1e-6
        # USD cameras look down their -z: towards the subject
        forward = -m[2, :3]
        to_subject = truth.vertices[0].mean(axis=0) - cam.center
        assert forward @ to_subject / np.linalg.norm(to_subject) > 0.95
        assert list(ucam.GetPrim().GetAttribute("mvtrack:distortion").Get()) == list(cam.dist)


def test_usd_glb_ply_carry_the_colours(exported):
    import trimesh
    from mvtrack.recon.colour import srgb_to_linear
    from mvtrack.recon.fileio import load_npz
    from mvtrack.recon.sequenceio import read_glb_colours
    from pxr import Usd, UsdGeom

    truth, rig, run = exported
    c = load_npz(run / "export" / "colour.npz")
    V = truth.vertices.shape[1]
    assert c["colours"].shape == (N_FRAMES, V, 3) and c["albedo"].shape == (V, 3)
    # at 160x120 the limbs are 2-3 px wide and the 1-px rim of every view is left out: 4 cameras
    # still colour more than half of the vertex-frames (the 8-camera 320x240 demo: 90%)
    assert c["colours"].dtype == np.uint8 and c["seen"].mean() > 0.5
    linear = srgb_to_linear(c["albedo"] / 255.0)
    stage = Usd.Stage.Open(str(run / "export" / "sequence.usdc"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/tracked"))
    display = mesh.GetDisplayColorPrimvar()
    assert display.GetInterpolation() == UsdGeom.Tokens.vertex
    assert np.abs(np.array(display.Get()) - linear).max() < 1e-6  # float32 storage of [0, 1]
    frame_colour = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("mvtrack:frameColor")
    assert np.abs(np.array(frame_colour.Get(Usd.TimeCode(2))) - srgb_to_linear(c["colours"][2] / 255.0)).max() < 1e-6
    assert np.abs(read_glb_colours(run / "export" / "sequence.glb") - linear).max() < 1e-6
    for t in range(N_FRAMES):
        ply = trimesh.load(run / "export" / "ply" / f"{t:06d}.ply", process=False)
        assert np.abs(np.asarray(ply.vertices) - truth.vertices[t]).max() < 1e-6  # order kept
        assert np.array_equal(np.asarray(ply.visual.vertex_colors)[:, :3], c["colours"][t])
    albedo = trimesh.load(run / "export" / "albedo.ply", process=False)
    assert np.array_equal(np.asarray(albedo.visual.vertex_colors)[:, :3], c["albedo"])


def test_colour_cache_is_reused_and_frames_select(exported, tmp_path):
    from pxr import Usd, UsdGeom

    from mvtrack.cli import main

    truth, rig, run = exported
    cache = run / "export" / "colour.npz"
    before = cache.stat().st_mtime_ns
    assert main(["export", str(run), "--format", "glb", "-q"]) == 0
    assert cache.stat().st_mtime_ns == before  # same frames, sequence unchanged: not recomputed
    assert main(["export", str(run), "--frames", "1:3", "--no-colour", "--out", str(tmp_path), "-q"]) == 0
    stage = Usd.Stage.Open(str(tmp_path / "sequence.usdc"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/tracked"))
    assert mesh.GetPointsAttr().GetTimeSamples() == [1.0, 2.0]
    assert not mesh.GetDisplayColorPrimvar().HasValue()


def test_export_errors_name_the_problem(truth_run, tmp_path, capsys):
    from mvtrack.cli import main

    _, _, run = truth_run
    assert main(["export", str(run), "--frames", "5:2"]) == 2
    assert "--frames 5:2" in capsys.readouterr().err
    assert main(["export", str(run), "--frames", "7:9"]) == 2
    assert "no tracked frame in [7, 9)" in capsys.readouterr().err
    (tmp_path / "empty_run").mkdir()
    assert main(["export", str(tmp_path / "empty_run")]) == 2
    assert "sequence.npz: no tracked sequence" in capsys.readouterr().err


def test_run_exports_its_outputs_when_asked(truth_run, tmp_path, monkeypatch):
    """``mvtrack run ... --export glb`` writes what ``mvtrack export`` writes, after the stages
    (the stages themselves are the smoke test's business: here they are already done)."""
    from mvtrack.recon.sequenceio import read_glb_frames

    from mvtrack import cmd_run
    from mvtrack.cli import main

    truth, _, run = truth_run
    out = tmp_path / "run"
    shutil.copytree(run, out)
    monkeypatch.setattr(cmd_run, "run_pipeline", lambda *a, **k: {})
    assert main(["run", str(run.parent / "scene"), str(out), "--export", "glb", "-q"]) == 0
    frames, faces = read_glb_frames(out / "export" / "sequence.glb")
    assert frames.shape == truth.vertices.shape and np.array_equal(faces, truth.faces)
    assert np.abs(frames - truth.vertices).max() < 1e-5  # float32 storage of metre coordinates
