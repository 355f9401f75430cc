"""Helpers shared by the bench scripts and ``bench/run_all.py``: the code version a JSON was
measured at, and the headline record every bench may add to its JSON.

Headline record (the first table of docs/benchmarks.md), a ``"headline"`` key of a bench's JSON:

    {"what": "tracking, synthetic dancer, 60 frames, 10k points",
     "metric": "mean vertex error, % of height",           # what "value" measures, with its unit
     "rows": [{"method": "ours", "value": 0.53, "s_per_frame": 0.26, "frames": "0-59"},
              {"method": "nricp_amberg", "value": 0.22, "s_per_frame": 3.8, "frames": "0-5"}],
     "controls": [{"method": "reference left unmoved", "value": 4.9}]}

``method`` starting with ``ours`` marks our rows; any other row is a peer; ``controls`` are what
ours must beat to mean anything (the reference left unmoved, the hull itself). ``s_per_frame``
and ``frames`` are optional. A bench without the key gets one from ``bench/headlines.py`` when a
function for its name exists there, else a row saying it has none.
"""

from __future__ import annotations

import datetime
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

__all__ = ["ROOT", "code_version", "headline"]


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()


def code_version() -> dict:
    """``{"commit", "dirty", "measured_at"}``: HEAD and the tracked files changed since it."""
    dirty = sorted(ln[3:] for ln in _git("status", "--porcelain", "--untracked-files=no").splitlines())
    return {"commit": _git("rev-parse", "--short", "HEAD"), "dirty": dirty,
            "measured_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}


def headline(what: str, metric: str, rows: list[dict], controls: list[dict] | None = None) -> dict:
    """A headline record (see the module docstring); rows need ``method`` and ``value``."""
    for r in [*rows, *(controls or [])]:
        if "method" not in r or "value" not in r:
            raise ValueError(f"headline row needs 'method' and 'value': {r}")
    return {"what": what, "metric": metric, "rows": rows, "controls": controls or []}
