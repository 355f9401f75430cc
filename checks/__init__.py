"""The project's one array checker, config (de)serialisation, and error types.

A leaf module: every package of ours may import it and it imports nothing of ours, so that
``track`` can validate its inputs without depending on ``recon``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np

__all__ = [
    "MvtrackError",
    "InputError",
    "EmptyResultError",
    "check_array",
    "check_int",
    "check_positive",
    "config_to_dict",
    "config_from_dict",
]


class MvtrackError(Exception):
    """Base class of the project's own errors (user-facing, printed without traceback)."""


class InputError(MvtrackError, ValueError):
    """A user's file or directory is malformed; the message names the file and the field."""


class EmptyResultError(MvtrackError):
    """A stage found nothing: an empty visual hull, no silhouette, no observations."""


def _shape_str(shape: Sequence[int | None]) -> str:
    return "(" + ", ".join("*" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def check_array(
    x: Any,
    name: str,
    *,
    shape: Sequence[int | None] | None = None,
    dtype: Any = np.float64,
    finite: bool = True,
    copy: bool = False,
) -> np.ndarray:
    """Convert ``x`` to an array and check its shape, dtype and finiteness.

    Parameters
    ----------
    x : array_like
        The value to check.
    name : str
        Name used in error messages (the parameter or field name).
    shape : sequence of int or None, optional
        Expected shape; ``None`` entries match any length. ``None`` skips the check.
    dtype : numpy dtype or None
        Target dtype. Floating targets accept any real numeric input (converted); integer
        targets accept integer input only; ``bool`` accepts bool only. ``None`` keeps the dtype.
    finite : bool
        Reject NaN and infinity (floating arrays only).
    copy : bool
        Always return a copy.

    Returns
    -------
    ndarray
        The checked array, of ``dtype``.

    Raises
    ------
    ValueError
        Naming ``name``, with the expected and actual shape or dtype.
    """
    try:
        arr = np.asarray(x)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(f"{name}: cannot be converted to an array ({exc})") from None
    if dtype is not None:
        target = np.dtype(dtype)
        kind = arr.dtype.kind
        if target.kind == "f" and kind not in "fiub":
            raise ValueError(f"{name}: expected a real numeric array, got dtype {arr.dtype}")
        if target.kind in "iu" and kind not in "iub" and not (kind == "f" and arr.size == 0):
            raise ValueError(f"{name}: expected an integer array, got dtype {arr.dtype}")
        if target.kind == "b" and kind != "b":
            raise ValueError(f"{name}: expected a bool array, got dtype {arr.dtype}")
        arr = arr.astype(target, copy=copy)
    elif copy:
        arr = arr.copy()
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
        if not ok:
            raise ValueError(f"{name}: expected shape {_shape_str(shape)}, got {arr.shape}")
    if finite and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        n_bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"{name}: contains {n_bad} non-finite value(s) (NaN or inf)")
    return arr


def check_positive(value: float, name: str, *, allow_zero: bool = False) -> None:
    """Raise ValueError naming ``name`` unless ``value`` is a finite number > 0 (or >= 0)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected a number, got {type(value).__name__}")
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}: expected a finite number {bound}, got {value!r}")


def check_int(value, name: str, *, minimum: int) -> None:
    """Raise ValueError naming ``name`` unless ``value`` is an int (not a bool) >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")


C = TypeVar("C")


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """A config dataclass (possibly nested) as a JSON-ready dict (tuples become lists)."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (tuple, list)):
            return [conv(e) for e in v]
        if isinstance(v, np.generic):
            return v.item()
        return v

    return conv(cfg)


def config_from_dict(cls: type[C], data: dict[str, Any] | None, *, where: str | None = None) -> C:
    """Build config dataclass ``cls`` from a dict, refusing unknown keys.

    Nested dataclass fields are built recursively; lists become tuples where the default is a
    tuple. ``where`` (e.g. the file name and section) prefixes error messages.
    """
    where = where or cls.__name__
    data = dict(data or {})
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"{where}: unknown option(s) {unknown}; known: {sorted(fields)}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        f = fields[key]
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        if dataclasses.is_dataclass(default) and isinstance(value, dict):
            value = config_from_dict(type(default), value, where=f"{where}.{key}")
        elif isinstance(default, tuple) and isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith(where) else f"{where}: {msg}") from None
