"""``mvtrack synth``: list, write a tiny scene, render a user sequence, refuse bad input."""

from __future__ import annotations

import json

import numpy as np
from mvtrack.data_synth.scenes import SCENES
from mvtrack.data_synth.shapes import icosphere
from mvtrack.recon.meshio import read_mesh

from mvtrack.cli import main

TINY = ["--cameras", "2", "--frames", "2", "--resolution", "80x60", "--format", "png",
        "--workers", "1", "-q"]


def test_list(capsys):
    assert main(["synth", "--list"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in SCENES)


def test_writes_scene(tmp_path):
    out = tmp_path / "balls"
    assert main(["synth", "balls", str(out), "--degrade", "mask_holes=0.5", *TINY]) == 0
    meta = json.loads((out / "scene.json").read_text())
    assert meta["n_frames"] == 2 and meta["provenance"]["degradations"] == {"mask_holes": 0.5}
    assert sorted(p.name for p in (out / "images").iterdir()) == ["cam00", "cam01"]
    assert not (out / "videos").exists()


def test_from_meshes_y_up(tmp_path):
    v, f = icosphere(0.3, subdivisions=2)
    seq = np.stack([v + [0.0, 1.0, 0.0], v + [0.1, 1.2, 0.0]])  # y up: rises by 0.2 m
    np.savez(tmp_path / "seq.npz", vertices=seq, faces=f)
    out = tmp_path / "seq"
    assert main(["synth", "--from-meshes", str(tmp_path / "seq.npz"), "--up", "y", str(out), *TINY]) == 0
    v0, f0 = read_mesh(out / "gt/meshes/000000.ply")
    v1, _ = read_mesh(out / "gt/meshes/000001.ply")
    assert np.array_equal(f0, f)
    # on the floor, centred, and the y-up rise became a z-up rise (1e-6 m: float32 files)
    assert abs(v0[:, 2].min()) < 1e-6 and np.allclose(v0.mean(axis=0)[:2], 0.0, atol=1e-6)
    assert np.isclose(v1[:, 2].mean() - v0[:, 2].mean(), 0.2, atol=1e-6)


def test_bad_input_exits_2(tmp_path, capsys):
    assert main(["synth", "nope", str(tmp_path / "x")]) == 2
    assert main(["synth", "dancer", str(tmp_path / "x"), "--degrade", "fog=1"]) == 2
    assert main(["synth", "dancer", str(tmp_path / "x"), "--resolution", "big"]) == 2
    assert main(["synth", "--from-meshes", str(tmp_path / "missing.npz"), str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "fog" in err and "resolution" in err and "missing.npz" in err
