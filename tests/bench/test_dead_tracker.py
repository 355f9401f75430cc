"""The end-to-end accuracy tests fail when the tracker does nothing (issue 19 part 1).

Runs the smoke test's and the hard-frame test's accuracy checks in a child pytest with the
tracker killed (``tests/bench/dead_tracker.py``) and asserts both fail:

- ``output``: every output mesh is the rest pose. Both must fail *on their control margins*
  (the assertion that compares with the reference left unmoved), not on some other check: the
  run then scores what the control scores (hard frames, measured: mean vertex error over the
  frames after the gap 16.5 cm, the control's 16.5 cm; every frame tracked ``ok``);
- ``em``: every EM fit returns the rest pose, the surface detail still on. Both must fail
  (the smoke test on its margin: vertex error 9.9 cm against the unmoved reference's 11.4 cm;
  the hard-frame test already on its guard, the rest pose's frames flagged ``diverged``).

The control of this test is the suite itself: the same two tests pass with the tracker alive.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TESTS = {"tests/mvtrack/test_pipeline_smoke.py": "test_tracking_beats_the_unmoved_reference",
         "tests/mvtrack/test_hard_frames.py": "test_empty_silhouettes_are_flagged_not_fatal"}


def _run_dead(mode: str) -> tuple[int, str]:
    env = dict(os.environ, MVTRACK_DEAD_TRACKER=mode, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "pytest", "-p", "tests.bench.dead_tracker", "-p", "no:cacheprovider",
           "-q", "--tb=line", "-n", "0", *[f"{f}::{t}" for f, t in TESTS.items()]]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1200)
    return proc.returncode, proc.stdout + proc.stderr


def _failed_lines(text: str) -> dict[str, str]:
    """Per test file, the source line of its failing assertion (``--tb=line`` prints
    ``path:line: AssertionError: ...``, or ``path:line: assert ...`` for a bare assert)."""
    out = {}
    where = r"^(?:\S*/)?(tests/mvtrack/test_\w+\.py):(\d+): (?:AssertionError|assert )"
    for path, line in re.findall(where, text, re.M):
        out[path] = (ROOT / path).read_text().splitlines()[int(line) - 1].strip()
    return out


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["output", "em"])
def test_the_accuracy_tests_fail_with_a_dead_tracker(mode):
    rc, text = _run_dead(mode)
    assert rc == 1, text[-3000:]  # 1: tests failed (not 2-4: an error or a usage problem)
    assert re.search(r"\b2 failed\b", text) and not re.search(r"\d+ (passed|error)", text), text[-3000:]
    for f, t in TESTS.items():
        assert f"FAILED {f}::{t}" in text, text[-3000:]
    lines = _failed_lines(text)
    assert set(lines) == set(TESTS), text[-3000:]
    if mode == "output":  # the rest pose scores the control exactly: the margins are what fails
        assert all("ctl" in line for line in lines.values()), lines
    else:
        assert "ctl_err" in lines["tests/mvtrack/test_pipeline_smoke.py"], lines
