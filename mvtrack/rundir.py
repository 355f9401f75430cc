"""The run directory's bookkeeping: an exclusive lock and ``run.json``.

``run.json`` holds the configs, versions, per-stage timings and per-frame status. It is rewritten
atomically on every update (read-modify-write under the run lock), so a killed run leaves either
the old or the new file, never half of one.
"""

from __future__ import annotations

import fcntl
import os
import platform
import time
from pathlib import Path
from typing import Any

from mvtrack.checks import MvtrackError
from mvtrack.recon.fileio import read_json, write_json
from mvtrack.recon.layout import RunLayout

__all__ = ["RunDir", "RunLockedError", "versions"]


class RunLockedError(MvtrackError):
    """Another mvtrack process holds the run directory."""


def versions() -> dict[str, str]:
    """Versions of mvtrack and the libraries whose behaviour shapes results."""
    import cv2
    import numpy
    import scipy
    import skimage
    import trimesh

    from mvtrack import __version__

    return {"mvtrack": __version__, "python": platform.python_version(), "numpy": numpy.__version__,
            "scipy": scipy.__version__, "opencv": cv2.__version__, "scikit-image": skimage.__version__,
            "trimesh": trimesh.__version__}


class RunDir:
    """A run directory opened for writing: holds the lock until ``close()`` (or ``with`` exit).

    Parameters
    ----------
    root : path
        The run directory (created if missing).

    Raises
    ------
    RunLockedError
        When another process holds the lock (concurrent runs on one directory are refused).
    """

    def __init__(self, root: str | Path):
        self.layout = RunLayout(root)
        self.root = self.layout.root
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock_path = self.layout.lock
        self._fd = os.open(self._lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(self._fd, 64).decode(errors="replace").strip() or "?"
            os.close(self._fd)
            raise RunLockedError(f"{self.root}: another mvtrack process (pid {holder}) is using this "
                                 "run directory; wait for it or stop it") from None
        os.ftruncate(self._fd, 0)
        os.write(self._fd, str(os.getpid()).encode())
        self._sweep_temp_files()

    def _sweep_temp_files(self) -> None:
        """Remove temp files left by writes that a kill interrupted (we hold the lock: none is live)."""
        for p in self.root.rglob(".*.tmp*"):
            if p.is_file():
                p.unlink(missing_ok=True)

    # the lock dies with the process (flock), so a SIGKILLed run never leaves a stale lock
    def close(self) -> None:
        if self._fd >= 0:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> RunDir:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ run.json
    def state(self) -> dict[str, Any]:
        """The parsed ``run.json`` (empty dict for a new run)."""
        path = self.layout.run_json
        return read_json(path) if path.exists() else {}

    def update(self, **sections: Any) -> dict[str, Any]:
        """Merge top-level sections into ``run.json`` (dicts merged one level deep), atomically."""
        state = self.state()
        for key, value in sections.items():
            if isinstance(value, dict) and isinstance(state.get(key), dict):
                state[key] = {**state[key], **value}
            else:
                state[key] = value
        state["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        write_json(self.layout.run_json, state)
        return state
