"""Summary statistics shared by the metrics: mean, median, a high percentile, max."""

from __future__ import annotations

import numpy as np

__all__ = ["summary"]


def summary(values: np.ndarray, *, percentile: float = 95.0) -> dict[str, float | int]:
    """Mean, median, ``p<percentile>``, max and count of the finite entries of ``values``.

    Parameters
    ----------
    values : array_like of float
        Any shape; NaN entries (undefined measurements) are left out and counted as ``n_undefined``.

    Returns
    -------
    dict
        ``{"mean", "median", "p95" (named after the percentile), "max", "n", "n_undefined"}``;
        the statistics are ``None`` when no entry is finite (JSON ``null``, never NaN).
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    finite = v[np.isfinite(v)]
    key = f"p{percentile:g}"
    out: dict[str, float | int | None] = {
        "n": int(finite.size),
        "n_undefined": int(v.size - finite.size),
    }
    if finite.size == 0:
        out.update(mean=None, median=None, max=None)
        out[key] = None
        return out
    out.update(mean=float(finite.mean()), median=float(np.median(finite)), max=float(finite.max()))
    out[key] = float(np.percentile(finite, percentile))
    return out
