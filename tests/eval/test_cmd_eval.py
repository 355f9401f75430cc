import json

from mvtrack.cli import main
from tests.eval.conftest import write_tiny_scene


def test_cli_writes_outputs_and_prints_summary(tmp_path, capsys):
    scene, run, cams, *_ = write_tiny_scene(tmp_path)
    rc = main(["eval", str(run.root), "--no-video", "--surface-samples", "300"])
    out = capsys.readouterr().out
    assert rc == 0
    for name in (
        "silhouette_error.csv",
        "metrics.json",
        "silhouette_error.png",
        "vertex_error.png",
        "histogram.png",
        "contact_sheet.png",
        "report.html",
    ):
        assert (run.eval_dir / name).is_file(), name
    lines = out.splitlines()
    assert len(lines) <= 40  # one screen
    assert any(line.split()[:1] == ["cam02"] for line in lines) and "vertex error" in out
    m = json.loads((run.eval_dir / "metrics.json").read_text())
    assert f"{100 * m['silhouette']['error']['mean']:.2f}%" in out
    state = json.loads(run.run_json.read_text())
    assert state["eval"]["track"]["config"]["overlay_videos"] is False


def test_cli_what_gt_writes_to_its_own_folder(tmp_path, capsys):
    scene, run, *_ = write_tiny_scene(tmp_path)
    rc = main(
        [
            "eval",
            str(run.root),
            "--scene",
            str(scene.root),
            "--what",
            "gt",
            "--no-video",
            "-q",
            "--surface-samples",
            "200",
        ]
    )
    assert rc == 0 and capsys.readouterr().out == ""  # --quiet prints nothing
    assert (run.eval_dir / "gt" / "report.html").is_file()
    assert not (run.eval_dir / "report.html").exists()


def test_cli_user_errors_exit_2_with_one_line(tmp_path, capsys):
    assert main(["eval", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert "no such run directory" in err and len(err.strip().splitlines()) == 1
    scene, run, *_ = write_tiny_scene(tmp_path)
    assert main(["eval", str(run.root), "--what", "recon"]) == 2
    assert "recon" in capsys.readouterr().err
    assert main(["eval", str(run.root), "--surface-samples", "0"]) == 2
    assert "surface_samples" in capsys.readouterr().err


def test_cli_options_layer_preset_then_file_then_flags(tmp_path, capsys):
    scene, run, *_ = write_tiny_scene(tmp_path)
    cfg_file = tmp_path / "eval.toml"
    cfg_file.write_text("[eval]\nsurface_samples = 321\ncorrespondence = 'nearest'\ncontact_frames = 2\n")
    rc = main(
        ["eval", str(run.root), "--preset", "fast", "--config", str(cfg_file), "--correspondence", "identity", "-q"]
    )
    assert rc == 0
    used = json.loads(run.run_json.read_text())["eval"]["track"]["config"]
    # fast preset: no videos; the file: 321 samples; the flag beats the file's correspondence
    assert used["overlay_videos"] is False and used["surface_samples"] == 321
    assert used["correspondence"] == "identity" and used["contact_frames"] == 2
    m = json.loads((run.eval_dir / "metrics.json").read_text())
    assert m["ground_truth"]["correspondence"] == "identity"
