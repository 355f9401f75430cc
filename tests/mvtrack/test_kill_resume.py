"""A run killed with SIGKILL in the middle of each stage (recon, track, eval) resumes to
byte-identical outputs. Every kill is checked to have landed: the process was alive, died of
the signal, and left its stage's outputs partial."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.mvtrack.test_pipeline_smoke import write_tiny_scene

TINY_TOML = """
[carving]
resolution = 48
[meshing]
n_points = 3000
[sequence]
reference_vertices = 1500
[eval]
overlay_videos = false
surface_samples = 3000
"""

# outputs that must be identical; run.json (timings) and report.html (timings) are excluded
COMPARED = ("silhouettes", "recon", "track", "eval/silhouette_error.csv")


def _cmd(scene: Path, run: Path, cfg: Path) -> list[str]:
    return [sys.executable, "-m", "mvtrack.cli", "run", str(scene), str(run), "--preset", "fast",
            "--config", str(cfg), "--workers", "1", "-q"]


def _snapshot(run: Path) -> dict[str, bytes]:
    files = {}
    for rel in COMPARED:
        p = run / rel
        paths = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file())
        files.update({str(q.relative_to(run)): q.read_bytes() for q in paths})
    return files


@pytest.fixture(scope="module")
def scene_and_config(tmp_path_factory):
    root = tmp_path_factory.mktemp("kill")
    write_tiny_scene(root / "scene", n_frames=N_FRAMES)
    cfg = root / "tiny.toml"
    cfg.write_text(TINY_TOML)
    return root, cfg


def _frames(d: Path) -> int:
    return len(list(d.glob("[0-9]*.ply"))) if d.is_dir() else 0


# Kill points, each "mid-stage" as the run directory shows it: the stage has written some of its
# outputs and not the last one. Each is checked again after the kill, so a stage that finished
# between the poll and the signal fails the test instead of passing it unkilled.
KILL_POINTS = {
    "recon": lambda run: 1 <= _frames(run / "recon") < N_FRAMES,
    "track": lambda run: 1 <= _frames(run / "track") < N_FRAMES,
    "eval": lambda run: (run / "eval").is_dir() and not (run / "eval" / "metrics.json").exists(),
}
N_FRAMES = 6


def _kill_mid_stage(cmd, env, run: Path, stage: str, timeout: float = 240.0) -> None:
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    t0 = time.monotonic()
    try:
        while not KILL_POINTS[stage](run):
            assert proc.poll() is None, f"the run ended (code {proc.returncode}) before it was mid-{stage}"
            assert time.monotonic() - t0 < timeout, f"no mid-{stage} state within {timeout} s"
            time.sleep(0.005)
        assert proc.poll() is None, f"the run ended before the kill mid-{stage}"
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:  # a failed assertion above: do not leave the run behind
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, f"mid-{stage}: exit code {proc.returncode}, not killed"
    assert KILL_POINTS[stage](run), f"the {stage} stage completed before the kill landed"


def test_sigkill_mid_recon_track_and_eval_resumes_identically(scene_and_config):
    root, cfg = scene_and_config
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    ref_run = root / "uninterrupted"
    subprocess.run(_cmd(root / "scene", ref_run, cfg), check=True, env=env, capture_output=True)
    reference = _snapshot(ref_run)
    assert any(k.startswith("track/") for k in reference) and "eval/silhouette_error.csv" in reference

    run = root / "killed"
    for stage in ("recon", "track", "eval"):  # each run resumes the previous one's partial outputs
        _kill_mid_stage(_cmd(root / "scene", run, cfg), env, run, stage)
    subprocess.run(_cmd(root / "scene", run, cfg), check=True, env=env, capture_output=True)
    resumed = _snapshot(run)
    # temp files of killed writes are swept when the run directory is next opened
    assert not list(run.rglob(".*.tmp*"))
    assert sorted(resumed) == sorted(reference)
    different = [k for k in reference if resumed[k] != reference[k]]
    assert not different, f"differ after resume: {different[:5]}"
