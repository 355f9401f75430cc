import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.fileio import atomic_path, load_npz, read_json, read_mask, read_png, save_npz, write_json, write_png
from mvtrack.recon.meshio import read_mesh, read_points, write_mesh, write_points

from tests.conftest import sphere


def test_atomic_path_leaves_target_untouched_on_error(tmp_path):
    target = tmp_path / "out.json"
    write_json(target, {"a": 1})
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert read_json(target) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]  # no temp file left


def test_png_and_mask_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (12, 17, 3), dtype=np.uint8)
    write_png(tmp_path / "a.png", img)
    assert np.array_equal(read_png(tmp_path / "a.png"), img)
    mask = rng.random((12, 17)) > 0.5
    write_png(tmp_path / "m.png", mask)
    assert np.array_equal(read_mask(tmp_path / "m.png", shape=(12, 17)), mask)
    with pytest.raises(InputError, match=r"m.png: mask has size 17x12, expected 10x12"):
        read_mask(tmp_path / "m.png", shape=(12, 10))


def test_truncated_image_is_an_input_error(tmp_path):
    write_png(tmp_path / "a.png", np.zeros((8, 8), np.uint8))
    data = (tmp_path / "a.png").read_bytes()
    (tmp_path / "a.png").write_bytes(data[:20])
    with pytest.raises(InputError, match="a.png"):
        read_png(tmp_path / "a.png")


def test_npz_round_trip_and_no_pickles(tmp_path):
    save_npz(tmp_path / "s.npz", a=np.arange(5), b=np.eye(2))
    d = load_npz(tmp_path / "s.npz")
    assert np.array_equal(d["a"], np.arange(5)) and np.array_equal(d["b"], np.eye(2))
    with pytest.raises(ValueError, match="dtype object"):
        save_npz(tmp_path / "o.npz", a=np.array([{}], dtype=object))
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="bad.npz"):
        load_npz(tmp_path / "bad.npz")


def test_mesh_round_trip_keeps_vertex_order(tmp_path):
    v, f = sphere(subdivisions=2)
    perm = np.random.default_rng(1).permutation(len(v))  # an order trimesh's processing would change
    inv = np.argsort(perm)
    v2, f2 = v[perm], inv[f]
    write_mesh(tmp_path / "m.ply", v2, f2)
    rv, rf = read_mesh(tmp_path / "m.ply")
    # PLY stores float32: 1e-6 m is well below any tolerance we use
    assert np.abs(rv - v2).max() < 1e-6 and np.array_equal(rf, f2)


def test_points_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    p, n = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    write_points(tmp_path / "p.ply", p, n)
    rp, rn = read_points(tmp_path / "p.ply")
    assert np.array_equal(rp, p) and np.array_equal(rn, n)


def test_unreadable_mesh_names_file(tmp_path):
    (tmp_path / "x.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\n")
    with pytest.raises(InputError, match="x.ply"):
        read_mesh(tmp_path / "x.ply")


def test_npz_is_byte_reproducible(tmp_path):
    # resumed runs must write the same bytes as uninterrupted ones (no timestamps inside)
    x = np.arange(12.0).reshape(3, 4)
    save_npz(tmp_path / "a.npz", x=x)
    import time

    time.sleep(2.1)  # zip timestamps have 2 s resolution
    save_npz(tmp_path / "b.npz", x=np.asfortranarray(x))  # memory layout must not matter either
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()


def test_outputs_get_the_usual_file_mode(tmp_path):
    import os
    import stat

    write_json(tmp_path / "a.json", {})
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(tmp_path / "a.json").st_mode) == 0o666 & ~umask


def test_npz_keeps_zero_dimensional_arrays(tmp_path):
    save_npz(tmp_path / "s.npz", x=np.array(2.5), s=np.array("ok"))
    d = load_npz(tmp_path / "s.npz")
    assert d["x"].shape == () and float(d["x"]) == 2.5 and d["s"].item() == "ok"


def test_empty_and_truncated_point_clouds(tmp_path):
    write_points(tmp_path / "e.ply", np.zeros((0, 3)), np.zeros((0, 3)))
    p, n = read_points(tmp_path / "e.ply")
    assert p.shape == (0, 3) and n.shape == (0, 3)
    write_points(tmp_path / "t.ply", np.ones((5, 3)), np.ones((5, 3)))
    data = (tmp_path / "t.ply").read_bytes()
    (tmp_path / "t.ply").write_bytes(data[:-10])
    with pytest.raises(InputError, match="t.ply: 230 bytes of point data, header says 5 points"):
        read_points(tmp_path / "t.ply")


def test_non_binary_mask_is_refused_but_antialiased_edges_pass(tmp_path):
    rng = np.random.default_rng(4)
    photo = rng.integers(0, 256, (40, 50), dtype=np.uint8)
    write_png(tmp_path / "photo.png", photo)
    with pytest.raises(InputError, match=r"photo.png: not a binary mask \(\d+\.\d% of pixels"):
        read_mask(tmp_path / "photo.png")
    mask = np.zeros((40, 50), np.uint8)
    mask[10:30, 10:40] = 255
    mask[10, 10:40] = 128  # one anti-aliased edge row: 30 of 2000 pixels = 1.5%
    write_png(tmp_path / "aa.png", mask)
    assert read_mask(tmp_path / "aa.png").sum() == 20 * 30
