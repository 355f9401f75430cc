import json

import numpy as np
import pytest
from mvtrack.recon.config import CarvingConfig, MeshingConfig, SegmentationConfig
from mvtrack.recon.fileio import read_mask
from mvtrack.recon.frames import ReconJob, make_grid, run_frames
from mvtrack.recon.grid import VoxelGrid
from mvtrack.recon.hull import reconstruct
from mvtrack.recon.meshio import read_mesh, read_points
from mvtrack.recon.scene import Scene

from mvtrack.cli import main
from tests.recon.rigs import masks_of, ring, sphere, write_scene

N_FRAMES = 3


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    """Four cameras, a sphere moving along x, given masks, a volume in scene.json."""
    cams = ring(4, 96, 72)
    masks = [
        masks_of(cams, *sphere(center=(0.1 * t, 0.0, 0.8), radius=0.35)) for t in range(N_FRAMES)
    ]
    return write_scene(
        tmp_path_factory.mktemp("scene"),
        cams,
        masks,
        given_masks=True,
        volume=([-0.6, -0.6, 0.3], [0.8, 0.6, 1.3]),
    )


def _job(scene_dir, run_dir):
    carving = CarvingConfig(resolution=32)
    return ReconJob(
        str(scene_dir),
        str(run_dir),
        make_grid(Scene.open(scene_dir), carving),
        SegmentationConfig(),
        carving,
        MeshingConfig(n_points=500),
    )


def _outputs(run_dir):
    out = []
    for t in range(N_FRAMES):
        v, f, n = read_mesh(run_dir / "recon" / f"{t:06d}.ply", with_normals=True)
        p, pn = read_points(run_dir / "recon" / f"{t:06d}.points.ply")
        out.append((v, f, n, p, pn))
    return out


def _same(a, b):
    return all(
        np.array_equal(x, y)
        for fa, fb in zip(a, b, strict=True)
        for x, y in zip(fa, fb, strict=True)
    )


@pytest.fixture(scope="module")
def local_run(scene_dir, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run_local")
    results = run_frames(_job(scene_dir, run_dir), range(N_FRAMES), workers=1)
    return run_dir, results


def test_frames_match_the_array_pipeline_and_reruns_skip(scene_dir, local_run):
    run_dir, results = local_run
    assert [r["status"] for r in results] == ["done"] * N_FRAMES
    job = _job(scene_dir, run_dir)
    scene = Scene.open(scene_dir)
    masks = [scene.given_mask(c.name, 1) for c in scene.cameras]
    hull = reconstruct(
        scene.cameras, masks, job.grid, carving=job.carving, meshing=job.meshing, frame=1
    )
    v, f, n, p, pn = _outputs(run_dir)[1]
    # PLY meshes store float32 positions: equal to the array pipeline to float32 rounding
    assert np.array_equal(f, hull.faces) and np.allclose(v, hull.vertices, atol=1e-6)
    assert np.array_equal(p, hull.points) and np.array_equal(pn, hull.point_normals)  # float64 PLY
    assert (run_dir / "silhouettes" / "cam03" / "000002.png").is_file()
    again = run_frames(job, range(N_FRAMES), workers=1)
    assert [r["status"] for r in again] == ["skipped"] * N_FRAMES


def test_process_pool_gives_identical_files(scene_dir, local_run, tmp_path):
    results = run_frames(_job(scene_dir, tmp_path), range(N_FRAMES), workers=2)
    assert [r["status"] for r in results] == ["done"] * N_FRAMES
    assert _same(_outputs(tmp_path), _outputs(local_run[0]))


def test_dask_cluster_on_localhost_gives_identical_files(scene_dir, local_run, tmp_path):
    import distributed  # the distributed extra, installed by make test

    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        results = run_frames(
            _job(scene_dir, tmp_path), range(N_FRAMES), scheduler=cluster.scheduler_address
        )
    assert [r["status"] for r in results] == ["done"] * N_FRAMES
    assert _same(_outputs(tmp_path), _outputs(local_run[0]))


def test_cli_recon_writes_outputs_and_keeps_run_json(scene_dir, tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "run.json").write_text(json.dumps({"track": {"note": "kept"}}))
    args = [
        "recon",
        str(scene_dir),
        str(run_dir),
        "--resolution",
        "32",
        "--workers",
        "1",
        "--n-points",
        "400",
        "--frames",
        "0-1",
    ]
    assert main(args) == 0
    state = json.loads((run_dir / "run.json").read_text())
    assert state["track"] == {"note": "kept"}
    rec = state["recon"]
    assert (
        rec["config"]["carving"]["resolution"] == 32 and rec["config"]["meshing"]["n_points"] == 400
    )
    assert (
        sorted(rec["frames"]) == ["000000", "000001"]
        and rec["frames"]["000001"]["status"] == "done"
    )
    assert rec["frames"]["000000"]["seconds"]["carve"] > 0
    assert read_points(run_dir / "recon" / "000001.points.ply")[0].shape == (400, 3)
    assert main(args) == 0  # rerun: nothing to do, records kept
    assert (
        json.loads((run_dir / "run.json").read_text())["recon"]["frames"]["000001"]["status"]
        == "done"
    )
    assert main(["recon", str(scene_dir), str(run_dir), "--frames", "5-9"]) == 2
    assert "outside the scene's frames 0-2" in capsys.readouterr().err


def test_empty_hull_is_reported_by_the_cli(tmp_path, capsys):
    cams = ring(3, 64, 48)
    root = write_scene(
        tmp_path / "s",
        cams,
        [[np.zeros((48, 64), bool)] * 3],
        given_masks=True,
        volume=([-0.5, -0.5, 0.3], [0.5, 0.5, 1.3]),
    )
    assert (
        main(["recon", str(root), str(tmp_path / "run"), "--resolution", "16", "--workers", "1"])
        == 2
    )
    assert "empty visual hull in 1 frame(s) [0]" in capsys.readouterr().err


def test_default_volume_comes_from_the_silhouettes_and_the_floor_clips(tmp_path):
    cams = ring(4, 96, 72)
    root = write_scene(tmp_path / "s", cams, [masks_of(cams, *sphere())], given_masks=True)
    grid = make_grid(Scene.open(root), CarvingConfig(resolution=40))
    assert isinstance(grid, VoxelGrid)
    # the sphere (radius 0.4 at z = 0.8) fits, and the box is not the cameras' whole common
    # view: 4 cameras' cones reach r (sqrt(2) - 1) = 0.17 m past the sphere between two views,
    # plus the 0.02 m margin and a few voxels
    assert np.all(grid.volume_min < [-0.4, -0.4, 0.4]) and np.all(grid.volume_max > [0.4, 0.4, 1.2])
    assert np.all(grid.volume_min > [-0.65, -0.65, 0.15]) and np.all(grid.volume_max < [0.65, 0.65, 1.45])
    # an explicit floor clips any scene; "up": "z" scenes clip at z = 0 by default (not binding here)
    grid = make_grid(Scene.open(root), CarvingConfig(resolution=40, floor_z=0.8))
    assert grid.volume_min[2] == 0.8 and grid.volume_max[2] > 1.2
    (root / "scene.json").unlink()  # a user scene: no known floor
    grid = make_grid(Scene.open(root), CarvingConfig(resolution=40))
    assert grid.volume_min[2] < 0.4


def test_consistency_recarves_when_a_dropped_blob_had_made_volume(tmp_path):
    # three views leave lobes beside a sphere; a blob in cam00 reaching into one carves
    # phantom voxels there (tests/recon/test_consistency.py builds the same case on arrays)
    cams = ring(3, 96, 72)
    clean = masks_of(cams, *sphere(center=(0.0, 0.0, 0.8), radius=0.35))
    dirty = [m.copy() for m in clean]
    dirty[0][34:36, 2:30] = True
    volume = ([-0.8, -0.8, 0.2], [0.8, 0.8, 1.4])
    roots = {k: write_scene(tmp_path / k, cams, [ms], given_masks=True, volume=volume)
             for k, ms in (("clean", clean), ("dirty", dirty))}
    carving, meshing = CarvingConfig(resolution=48), MeshingConfig(n_points=300)

    def run(name, **seg):
        root, out = roots["clean" if name == "clean" else "dirty"], tmp_path / f"run_{name}"
        job = ReconJob(str(root), str(out), make_grid(Scene.open(root), carving),
                       SegmentationConfig(**seg), carving, meshing)
        (result,) = run_frames(job, [0], workers=1)
        sil = read_mask(out / "silhouettes" / "cam00" / "000000.png", shape=(72, 96))
        return result, sil, read_mesh(out / "recon" / "000000.ply")

    ref, _, (v_ref, f_ref) = run("clean")
    rec, sil, (v, f) = run("recarve")
    assert rec["recarved"] and rec["dropped"]["cam00"]["components"] == 1
    assert np.array_equal(sil, clean[0])
    assert rec["voxels"] == ref["voxels"] and np.array_equal(f, f_ref) and np.allclose(v, v_ref)
    raw, sil, _ = run("off", consistency=False)
    assert np.array_equal(sil, dirty[0]) and raw["dropped"] == {}
    assert raw["voxels"] > ref["voxels"]  # without the step the hull keeps the phantom


@pytest.mark.parametrize("method", ["exact", "probabilistic"])
def test_cli_recon_writes_exactly_what_the_frame_reconstructor_computes(tmp_path, method):
    """``mvtrack recon`` on a rendered dancer (plate segmentation from the frames, floor shadows
    over a cluttered plate, a camouflaged subject: the consistency step has blobs to judge, the
    fusion ambiguous pixels) and ``FrameReconstructor`` on the segmenter's masks (and
    probabilities) give the same silhouettes, meshes and points (PLY stores vertex positions as
    float32); the probabilistic run writes the probabilities beside the silhouettes."""
    from mvtrack.recon.fileio import read_png
    from mvtrack.recon.hull import FrameReconstructor
    from mvtrack.recon.segment import Segmenter

    scene_dir, run_dir = tmp_path / "scene", tmp_path / "run"
    assert main(["synth", "dancer", str(scene_dir), "-q", "--frames", "2", "--cameras", "4",
                 "--resolution", "160x120", "--format", "png", "--degrade",
                 "shadows=0.6,clutter=1,camouflage=0.3", "--workers", "1"]) == 0
    (scene_dir / "masks").rename(tmp_path / "given")  # segment the colour frames, not given masks
    seg = SegmentationConfig(method="plate")
    carving, meshing = CarvingConfig(resolution=40, method=method), MeshingConfig(n_points=800)
    config = tmp_path / "recon.toml"
    config.write_text(f'[segmentation]\nmethod = "plate"\n[carving]\nresolution = 40\nmethod = "{method}"\n'
                      '[meshing]\nn_points = 800\n')
    assert main(["recon", str(scene_dir), str(run_dir), "-q", "--config", str(config), "--workers", "1"]) == 0
    scene = Scene.open(scene_dir)
    grid = make_grid(scene, carving, segmentation=seg)
    assert json.loads((run_dir / "run.json").read_text())["recon"]["grid"] == grid.to_dict()
    segmenter = Segmenter(scene, seg)
    reconstructor = FrameReconstructor(scene.cameras, grid, segmentation=seg, carving=carving, meshing=meshing)
    records = json.loads((run_dir / "run.json").read_text())["recon"]["frames"]
    for t in range(2):
        pairs = [segmenter.mask_and_probability(c.name, t) for c in scene.cameras]
        probs = [p for _, p in pairs] if method == "probabilistic" else None
        # the plate check of every view, recorded (the probabilistic run only); a view it does not
        # trust fused its mask, written as such to foreground/
        checks = records[f"{t:06d}"].get("plate_check", {})
        assert sorted(checks) == (sorted(c.name for c in scene.cameras) if method == "probabilistic" else [])
        for i, c in enumerate(scene.cameras):
            if c.name in checks:
                chk = segmenter.mask_probability_check(c.name, t)[2]
                assert checks[c.name] == chk.record()
                if not chk.trusted:
                    assert np.array_equal(probs[i], pairs[i][0].astype(np.float32))
        result = reconstructor([m for m, _ in pairs], probabilities=probs, frame=t)
        v, f, n = read_mesh(run_dir / "recon" / f"{t:06d}.ply", with_normals=True)
        p, pn = read_points(run_dir / "recon" / f"{t:06d}.points.ply")
        hull = result.hull
        assert np.array_equal(f, hull.faces)
        assert np.array_equal(v, hull.vertices.astype(np.float32))
        assert np.array_equal(p, hull.points) and np.array_equal(pn, hull.point_normals)
        for i, (c, m) in enumerate(zip(scene.cameras, result.masks, strict=True)):
            sil = read_mask(run_dir / "silhouettes" / c.name / f"{t:06d}.png", shape=(c.height, c.width))
            assert np.array_equal(sil, m)
            written = run_dir / "foreground" / c.name / f"{t:06d}.png"
            assert written.is_file() == (method == "probabilistic")
            if probs is not None:
                assert np.array_equal(read_png(written, gray=True), np.rint(probs[i] * 255).astype(np.uint8))
