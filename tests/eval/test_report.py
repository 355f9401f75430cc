import os
import shutil
import subprocess

import numpy as np
import pytest
from mvtrack.eval.config import EvalConfig
from mvtrack.eval.evaluate import evaluate_run
from mvtrack.recon.fileio import read_png

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# matplotlib's tab10 line colours of the first cameras: pixels of these colours are plot lines
TAB10 = np.array([(31, 119, 180), (255, 127, 14), (44, 160, 44)])


def _screenshot(html, out_png, profile):
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={profile}",
        f"--screenshot={out_png}",
        "--window-size=1200,1600",
        html.resolve().as_uri(),
    ]
    subprocess.run(cmd, check=True, timeout=120, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return read_png(out_png)


def _plot_pixels(img):
    d = np.abs(img[:, :, None, :].astype(int) - TAB10[None, None]).max(axis=3)
    return int(np.count_nonzero(d.min(axis=2) <= 12))


# .ci/run sets MVTRACK_REQUIRE_CHROMIUM=1: there a missing browser is a failure, not a skip
REQUIRE_CHROMIUM = os.environ.get("MVTRACK_REQUIRE_CHROMIUM", "") not in ("", "0")


def _need_chromium():
    if CHROMIUM is not None:
        return
    msg = "Chromium not installed (Debian package 'chromium'); the report's browser rendering is not checked"
    if REQUIRE_CHROMIUM:
        pytest.fail(f"MVTRACK_REQUIRE_CHROMIUM=1 but {msg}")
    pytest.skip(msg)


def test_missing_chromium_fails_when_required(monkeypatch):
    """The CI switch really turns the skip into a failure (the browser hidden from the check)."""
    monkeypatch.setitem(globals(), "CHROMIUM", None)
    monkeypatch.setitem(globals(), "REQUIRE_CHROMIUM", True)
    with pytest.raises(pytest.fail.Exception, match="MVTRACK_REQUIRE_CHROMIUM"):
        _need_chromium()
    monkeypatch.setitem(globals(), "REQUIRE_CHROMIUM", False)
    with pytest.raises(pytest.skip.Exception):
        _need_chromium()


def test_report_renders_with_its_plots_in_headless_chromium(tiny, tmp_path):
    _need_chromium()
    scene, run, *_ = tiny
    m = evaluate_run(run.root, config=EvalConfig(overlay_videos=False, surface_samples=200))
    report_dir = tmp_path / "report"
    shutil.copytree(m["output_dir"], report_dir)  # opened from a different place: links are relative
    shot = _screenshot(report_dir / "report.html", tmp_path / "shot.png", tmp_path / "profile")
    assert shot.shape[:2] == (1600, 1200)
    assert shot.reshape(-1, 3).std(axis=0).max() > 20  # not a blank page
    n_plot = _plot_pixels(shot)
    # control: the same page with its figures removed has (almost) none of those pixels
    for png in report_dir.glob("*.png"):
        png.unlink()
    bare = _screenshot(report_dir / "report.html", tmp_path / "bare.png", tmp_path / "profile")
    n_bare = _plot_pixels(bare)
    assert n_plot > 500 and n_plot > 20 * max(n_bare, 1), (n_plot, n_bare)
