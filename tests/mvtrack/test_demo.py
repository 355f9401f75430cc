"""``mvtrack demo``: what it prints is what it ran and what its run directory holds."""

import json
import re

from mvtrack.cli import build_parser, main
from mvtrack.cmd_demo import CROSSING, DEGRADE, FRAMES, demo_config, demo_header
from mvtrack.config import load_config


def test_demo_runs_the_default_preset_through_the_arm_crossing():
    cfg = demo_config()
    default = load_config(preset="default")
    # the only change from the default preset: segment the videos instead of using the scene's masks
    assert cfg.replace("segmentation", method=default.segmentation.method) == default
    assert cfg.segmentation.method == "plate" and FRAMES > CROSSING[1]


def test_make_demo_runs_what_the_readme_says_and_its_header_says_so():
    # `mvtrack demo` with no arguments (make demo): 80 frames, 8 cameras 640x480, full shadows
    args = build_parser().parse_args(["demo"])
    assert (args.frames, args.cameras, args.resolution) == (FRAMES, 8, "640x480") and DEGRADE == "shadows=1"
    head = demo_header(args.frames, args.cameras, (640, 480))
    assert f"frames 0-{FRAMES - 1}, 8 cameras 640x480, shadows=1, default preset" in head
    assert f"covers the arm crossing (frames {CROSSING[0]}-{CROSSING[1]})" in head and "before" not in head
    # the control: a run that ends inside the crossing says it stops before the arms uncross
    assert "before the arms uncross" in demo_header(CROSSING[1], 8, (640, 480))


def test_demo_summary_matches_its_run(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", str(out), "--frames", "4", "--cameras", "4", "--resolution", "160x120",
                 "--workers", "1"]) == 0
    text = capsys.readouterr().out
    # the header says what was run, and that 4 frames stop before the arms cross
    assert "frames 0-3, 4 cameras 160x120, shadows=1, default preset" in text
    assert "stops at frame 3, before the arms uncross" in text
    # every stage computed all 4 frames
    for stage in ("recon", "track", "eval"):
        assert re.search(rf"^{stage}\s+4\s", text, re.M), stage
    # the printed numbers are the run's metrics.json numbers
    m = json.loads((out / "run" / "eval" / "metrics.json").read_text())
    sil = m["silhouette"]["error"]
    row = re.search(r"^  all\s+([\d.]+)%\s+([\d.]+)%", text, re.M)
    assert row and abs(float(row.group(1)) - 100 * sil["mean"]) < 0.006 \
        and abs(float(row.group(2)) - 100 * sil["median"]) < 0.006
    vert = re.search(r"^  vertex error\s+([\d.]+)cm", text, re.M)
    assert vert and abs(float(vert.group(1)) - 100 * m["ground_truth"]["vertex_error_m"]["mean"]) < 0.006
    assert f"report: {out / 'run' / 'eval'}/report.html" in text and (out / "run" / "eval" / "report.html").is_file()
    # the data-chosen settings are printed with their reasons and recorded in run.json
    assert "carving.floor_z = 0.0" in text
    assert json.loads((out / "run" / "run.json").read_text())["auto"]["carving.floor_z"]["value"] == 0.0
