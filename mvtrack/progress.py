"""Progress bars that honour ``--quiet`` (tqdm to stderr)."""

from __future__ import annotations

from collections.abc import Iterable

from tqdm.auto import tqdm

__all__ = ["progress"]

_QUIET = False


def set_quiet(quiet: bool) -> None:
    global _QUIET
    _QUIET = bool(quiet)


def progress(iterable: Iterable | None = None, **kwargs) -> tqdm:
    """A tqdm bar, disabled under ``--quiet``."""
    kwargs.setdefault("dynamic_ncols", True)
    kwargs.setdefault("leave", False)
    return tqdm(iterable, disable=_QUIET, **kwargs)
