"""The "tracking did nothing" control of the end-to-end tests.

A copy of a run whose every tracked mesh is the reference mesh left where it is (the rest pose),
evaluated by the same ``evaluate_run`` as the run itself (same masks, same ground truth, same
vertex correspondence rule). A tracker that returns the rest pose scores exactly this; one that
follows the motion must score clearly better.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from mvtrack.eval.config import EvalConfig
from mvtrack.eval.evaluate import evaluate_run
from mvtrack.recon.meshio import read_mesh, write_mesh


def unmoved_reference_metrics(run: Path, out: Path) -> dict:
    """metrics.json of ``run``'s reference mesh written for every tracked frame (in ``out``)."""
    run, out = Path(run), Path(out)
    shutil.rmtree(out, ignore_errors=True)
    (out / "track").mkdir(parents=True)
    shutil.copy(run / "run.json", out / "run.json")
    shutil.copytree(run / "silhouettes", out / "silhouettes")  # the masks the run was scored against
    rv, rf = read_mesh(run / "track" / "reference.ply")
    for p in sorted((run / "track").glob("[0-9]*.ply")):
        write_mesh(out / "track" / p.name, rv, rf)
    # surface distance is not compared: a few samples keep the control cheap
    return evaluate_run(out, config=EvalConfig(overlay_videos=False, surface_samples=200))


def run_metrics(run: Path) -> dict:
    return json.loads((Path(run) / "eval" / "metrics.json").read_text())
