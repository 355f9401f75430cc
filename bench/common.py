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
import json
import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

__all__ = ["ROOT", "code_version", "headline", "control_runs", "set_blas_threads"]

BLAS_THREADS_HELP = ("BLAS threads per process, set before numpy loads (0: the library's default, one per core; "
                     "1 by default: bench/bench_pipeline.py's docstring says why)")


def set_blas_threads(n: int) -> int | str:
    """Limit BLAS to ``n`` threads in this process and the processes it spawns; call it before
    numpy is imported. ``n = 0`` leaves the library's default. Returns what a JSON records."""
    import os
    import sys

    if n <= 0:
        return "library default"
    if "numpy" in sys.modules:
        raise RuntimeError("numpy was imported before the BLAS thread count was set")
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(n)
    return n


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout


def code_version() -> dict:
    """``{"commit", "dirty", "measured_at"}``: HEAD and the tracked files changed since it."""
    # porcelain lines keep their leading status column (" M path"): not stripped
    status = _git("status", "--porcelain", "--untracked-files=no")
    dirty = sorted(ln[3:] for ln in status.splitlines() if ln.strip())
    return {"commit": _git("rev-parse", "--short", "HEAD").strip(), "dirty": dirty,
            "measured_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}


def write_result(result: dict, out: str | Path | None, *, echo: bool = True) -> str:
    """The bench's JSON text; written to ``out`` atomically (a crash never leaves half a JSON
    where the last run's was) and printed when ``echo``."""
    text = json.dumps(result, indent=1)
    if out:
        tmp = Path(out).with_suffix(".json.tmp")
        tmp.write_text(text + "\n")
        os.replace(tmp, out)
    if echo:
        print(text)
    return text


def headline(what: str, metric: str, rows: list[dict], controls: list[dict] | None = None) -> dict:
    """A headline record (see the module docstring); rows need ``method`` and ``value``."""
    for r in [*rows, *(controls or [])]:
        if "method" not in r or "value" not in r:
            raise ValueError(f"headline row needs 'method' and 'value': {r}")
    return {"what": what, "metric": metric, "rows": rows, "controls": controls or []}


def _detail_frames(reference: str, run: str, out: str, names: list[str]) -> None:
    """Worker of ``control_runs``: the unmoved reference with the surface detail onto the hull
    of each frame in ``names`` (one ``SurfaceDetail``, its Laplacian built once)."""
    from mvtrack.recon.meshio import read_mesh, write_mesh
    from mvtrack.track.detail import DetailConfig, SurfaceDetail
    from mvtrack.track.mesh import mean_edge_length, vertex_normals

    rv, rf = read_mesh(Path(reference))
    step = SurfaceDetail(rf, len(rv), mean_edge_length(rv, rf), config=DetailConfig())
    for name in names:
        hull = Path(run) / "recon" / name
        if hull.is_file():
            hv, hf = read_mesh(hull)
            dv = step(rv, hv, vertex_normals(hv, hf))
        else:  # an empty frame: nothing to snap onto
            dv = rv
        write_mesh(Path(out) / "track" / name, dv, rf)


def control_runs(run: Path, out: Path, *, workers: int = 1) -> dict[str, Path]:
    """Two "tracking did nothing" copies of a run, for the silhouette headline's controls.

    ``unmoved``: the tracker's reference mesh written for every frame. ``unmoved_detail``: the
    same with the product's per-frame surface detail (``track.detail``, default config) onto
    each frame's hull, i.e. what the output would be if the EM returned the rest pose: the part
    of a silhouette error the per-frame snap to the hull earns without any tracking. Both reuse
    the run's recon (hulls) and silhouettes: each copy holds run.json and a link to the run's
    silhouettes, so ``evaluate_run`` scores it like the run. The detail runs on ``workers``
    processes (frames split evenly).
    """
    import os
    import shutil
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from mvtrack.recon.meshio import read_mesh, write_mesh

    run, out = Path(run).resolve(), Path(out)
    reference = run / "track" / "reference.ply"
    rv, rf = read_mesh(reference)
    dirs = {"unmoved": out / "unmoved", "unmoved_detail": out / "unmoved_detail"}
    for d in dirs.values():
        shutil.rmtree(d, ignore_errors=True)
        (d / "track").mkdir(parents=True)
        shutil.copy(run / "run.json", d / "run.json")
        os.symlink(run / "silhouettes", d / "silhouettes")
    names = [p.name for p in sorted((run / "track").glob("[0-9]*.ply"))]
    for name in names:
        write_mesh(dirs["unmoved"] / "track" / name, rv, rf)
    chunks = [names[i::workers] for i in range(workers)]
    if workers == 1:
        _detail_frames(str(reference), str(run), str(dirs["unmoved_detail"]), names)
    else:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            for f in [pool.submit(_detail_frames, str(reference), str(run), str(dirs["unmoved_detail"]), c)
                      for c in chunks if c]:
                f.result()
    return dirs
