import json

import pytest
from mvtrack.checks import InputError

from mvtrack.cli import main
from mvtrack.config import PRESETS, PipelineConfig, load_config


@pytest.mark.parametrize("name", PRESETS)
def test_presets_load_and_round_trip(name):
    cfg = load_config(preset=name)
    assert PipelineConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_file_overrides_preset(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[carving]\nresolution = 96\n")
    cfg = load_config(p, preset="fast")
    assert cfg.carving.resolution == 96 and cfg.meshing.n_points == load_config(preset="fast").meshing.n_points


@pytest.mark.parametrize("text, match", [
    ("[carving]\nresolutio = 96\n", r"c.toml.carving: unknown option\(s\) \['resolutio'\]"),
    ("[carving]\nresolution = 2\n", r"c.toml.carving: resolution"),
    ("[nope]\nx = 1\n", r"unknown option\(s\) \['nope'\]"),
    ("[carving\n", "c.toml: cannot parse"),
])
def test_bad_config_names_file_section_option(tmp_path, text, match):
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(InputError, match=match):
        load_config(p)


def test_cli_config_show(capsys):
    assert main(["config", "show", "fast"]) == 0
    assert "[carving]" in capsys.readouterr().out
    assert main(["config", "show", "default", "--resolved"]) == 0
    assert json.loads(capsys.readouterr().out)["track"]["patch_size"] == 4


def test_cli_user_error_is_one_line_exit_2(tmp_path, capsys):
    p = tmp_path / "c.toml"
    p.write_text("[carving]\nresolution = -1\n")
    assert main(["config", "check", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mvtrack config: error:") and "Traceback" not in err


def test_track_flags_override_the_config_and_reference_choices(tmp_path):
    from mvtrack.cli import build_parser
    from mvtrack.cmd_track import resolve

    args = build_parser().parse_args(["track", str(tmp_path), "--reference", "auto", "--patch-size", "3",
                                      "--refine-silhouettes"])
    cfg = resolve(args)
    assert cfg.sequence.reference == "auto" and cfg.track.patch_size == 3 and cfg.refine.enabled
    assert cfg.detail.enabled  # the surface detail is on unless turned off
    assert not resolve(build_parser().parse_args(["track", str(tmp_path), "--no-surface-detail"])).detail.enabled
    args = build_parser().parse_args(["track", str(tmp_path), "--reference", str(tmp_path / "none.obj")])
    with pytest.raises(InputError, match="none.obj: no such mesh file"):
        resolve(args)
    args = build_parser().parse_args(["track", str(tmp_path), "--patch-size", "0"])
    with pytest.raises(InputError, match="track options: .*patch_size"):
        resolve(args)


def test_recon_and_run_tolerance_flag_reaches_the_carving_config(tmp_path):
    from mvtrack.cli import build_parser
    from mvtrack.cmd_recon import _configs

    args = build_parser().parse_args(["recon", str(tmp_path), str(tmp_path / "run"), "--tolerance-px", "1.5"])
    assert _configs(args).carving.tolerance_px == 1.5
    args = build_parser().parse_args(["recon", str(tmp_path), str(tmp_path / "run")])
    assert _configs(args).carving.tolerance_px == 0.0  # the exact visual hull by default
    args = build_parser().parse_args(["recon", str(tmp_path), str(tmp_path / "run"), "--tolerance-px", "-1"])
    with pytest.raises(InputError, match="tolerance_px"):
        _configs(args)


def test_user_options_are_what_a_file_and_flags_set(tmp_path):
    from mvtrack.config import user_options

    p = tmp_path / "c.toml"
    p.write_text("[carving]\ntolerance_px = 0.0\nresolution = 64\n")
    names = user_options(p, {"carving": {"floor_z": None, "lookup_table": False}})
    assert names == {"carving.tolerance_px", "carving.resolution", "carving.lookup_table"}


def test_data_chooses_only_what_the_user_left_unset():
    from types import SimpleNamespace

    from mvtrack.config import AUTO_OPTIONS, choose_from_data
    from tests.recon.test_auto import IMPORTED, ring

    scene = SimpleNamespace(cameras=ring(dist=(-0.4, 0, 0, 0, 0)), meta=IMPORTED, n_frames=100,
                            has_masks=True, has_background=True, has_frames=True)
    # the tolerance's probe reconstructs frames (tests/recon/test_auto.py): not this stand-in scene
    no_probe = tuple(o for o in AUTO_OPTIONS if o != "carving.tolerance_px")
    cfg, rec = choose_from_data(load_config(), scene, options=no_probe)
    assert (cfg.segmentation.method, cfg.carving.floor_z, cfg.carving.lookup_table) == ("plate", 0.0, True)
    assert set(rec) == set(AUTO_OPTIONS)
    assert all(r["reason"] != "set by the user" for k, r in rec.items() if k != "carving.tolerance_px")
    # a flag or file value (even the default 0) is kept; so is a non-default value set in code
    cfg, rec = choose_from_data(load_config().replace("carving", floor_z=0.5), scene,
                                fixed={"carving.tolerance_px"})
    assert cfg.carving.tolerance_px == 0.0 and cfg.carving.floor_z == 0.5
    assert rec["carving.tolerance_px"]["reason"] == rec["carving.floor_z"]["reason"] == "set by the user"
    # and nothing is chosen when asked not to
    same, _ = choose_from_data(load_config(), scene, options=())
    assert same == load_config()
