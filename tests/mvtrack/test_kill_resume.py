"""A run killed with SIGKILL at several moments resumes to byte-identical outputs."""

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
    write_tiny_scene(root / "scene", n_frames=6)
    cfg = root / "tiny.toml"
    cfg.write_text(TINY_TOML)
    return root, cfg


def test_sigkill_at_several_moments_resumes_identically(scene_and_config):
    root, cfg = scene_and_config
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    ref_run = root / "uninterrupted"
    subprocess.run(_cmd(root / "scene", ref_run, cfg), check=True, env=env, capture_output=True)
    reference = _snapshot(ref_run)
    assert any(k.startswith("track/") for k in reference) and "eval/silhouette_error.csv" in reference

    run = root / "killed"
    # kill points spread over the stages (process start-up takes ~2 s on the test machine)
    for delay in (2.5, 4.0, 6.0, 8.0):
        proc = subprocess.Popen(_cmd(root / "scene", run, cfg), env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
        time.sleep(delay)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    subprocess.run(_cmd(root / "scene", run, cfg), check=True, env=env, capture_output=True)
    resumed = _snapshot(run)
    # temp files of killed writes are swept when the run directory is next opened
    assert not list(run.rglob(".*.tmp*"))
    assert sorted(resumed) == sorted(reference)
    different = [k for k in reference if resumed[k] != reference[k]]
    assert not different, f"differ after resume: {different[:5]}"
