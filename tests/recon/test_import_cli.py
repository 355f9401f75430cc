import json

import numpy as np
from mvtrack.recon.calibration import read_calibration
from mvtrack.recon.importers import FORMATS

from mvtrack.cli import main
from tests.recon.test_import_helpers import assert_same_camera, frame_image, rig, write_png


def test_list_names_every_format_with_a_description(capsys):
    assert main(["import", "--list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == list(FORMATS)
    assert all(len(ln.split()) > 3 for ln in lines)


def test_import_command_writes_scene_and_reports_user_errors(tmp_path, capsys):
    cams = rig(2)
    src = tmp_path / "set"
    lines = [str(len(cams))]
    for c in cams:
        vals = np.concatenate([c.K.ravel(), c.R.ravel(), c.t * 1000])  # written in millimetres
        lines.append(f"{c.name}.png " + " ".join(f"{v:.17g}" for v in vals))
        write_png(src / f"{c.name}.png", frame_image(c.width, c.height, 0))
    (src / "x_par.txt").write_text("\n".join(lines) + "\n")
    out = tmp_path / "scene"
    assert main(["import", "-q", "middlebury", str(src), str(out), "--units", "mm", "--link"]) == 0
    for a, b in zip(cams, read_calibration(out / "calibration.json"), strict=True):
        assert_same_camera(a, b)
    assert json.loads((out / "scene.json").read_text())["provenance"]["units"]["source"] == "mm"
    assert (out / "images" / "cam1" / "000000.png").is_symlink()
    capsys.readouterr()
    # a second import into the same scene is refused in one line (exit 2), not a traceback
    assert main(["import", "-q", "middlebury", str(src), str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--force" in err[0]
    assert main(["import", "-q", "nerf", str(src), str(tmp_path / "other")]) == 2
    assert "transforms.json" in capsys.readouterr().err


def test_volume_option_is_recorded_and_validated(tmp_path, capsys):
    cams = rig(1)
    src = tmp_path / "set"
    vals = np.concatenate([cams[0].K.ravel(), cams[0].R.ravel(), cams[0].t])
    src.mkdir()
    (src / "x_par.txt").write_text("1\nc.png " + " ".join(f"{v:.17g}" for v in vals) + "\n")
    write_png(src / "c.png", frame_image(cams[0].width, cams[0].height, 0))
    out = tmp_path / "scene"
    # negative numbers need the '=' form so argparse does not read them as options
    assert main(["import", "-q", "middlebury", str(src), str(out), "--volume=-1,-2,0,1,2,2.5"]) == 0
    meta = json.loads((out / "scene.json").read_text())
    assert meta["volume"] == {"min": [-1.0, -2.0, 0.0], "max": [1.0, 2.0, 2.5]}
    capsys.readouterr()
    bad = ["import", "-q", "middlebury", str(src), str(tmp_path / "s2"), "--volume=0,0,0,1,1,0"]
    assert main(bad) == 2
    assert "z1 > z0" in capsys.readouterr().err
    assert not (tmp_path / "s2").exists()
