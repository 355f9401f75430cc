"""The "tracking did nothing" controls of the end-to-end tests.

Copies of a run (``bench.common.control_runs``, shared with the benches) whose every tracked
mesh is the reference mesh left where it is (``unmoved``), or that mesh with the product's
per-frame surface detail onto each frame's hull (``unmoved_detail``: what the output is when
the EM returns the rest pose and only the detail step works), evaluated by the same
``evaluate_run`` as the run itself (same masks, same ground truth, same correspondence rule).
A tracker that returns the rest pose scores them; one that follows the motion must do clearly
better.
"""

from __future__ import annotations

import json
from pathlib import Path

from mvtrack.eval.config import EvalConfig
from mvtrack.eval.evaluate import evaluate_run

from bench.common import control_runs


def control_metrics(run: Path, out: Path) -> dict[str, dict]:
    """metrics.json of each control copy of ``run`` (written under ``out``)."""
    # surface distance is not compared: a few samples keep the controls cheap
    cfg = EvalConfig(overlay_videos=False, surface_samples=200)
    return {name: evaluate_run(d, config=cfg) for name, d in control_runs(run, out).items()}


def unmoved_reference_metrics(run: Path, out: Path) -> dict:
    return control_metrics(run, out)["unmoved"]


def run_metrics(run: Path) -> dict:
    return json.loads((Path(run) / "eval" / "metrics.json").read_text())
