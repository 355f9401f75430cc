"""The report's figures (matplotlib, Agg backend, PNG written atomically)."""

from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
from mvtrack.eval.metrics import GroundTruthMetrics  # noqa: E402
from mvtrack.eval.silhouette import SilhouetteTable  # noqa: E402
from mvtrack.recon.fileio import atomic_path  # noqa: E402

__all__ = ["plot_silhouette_error", "plot_vertex_error", "plot_histograms"]

_DPI = 100


def _save(fig, path: str | Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=_DPI, format="png")
    plt.close(fig)


def _frame_axis(ax) -> None:
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def _top(ax, floor: float, *, headroom: float = 1.0) -> None:
    """y from 0 to the data (at least ``floor``, so float noise never fills the axes), with
    ``headroom`` times the data's top to keep an upper-left legend off the lines."""
    ax.set_ylim(0, max(floor, headroom * ax.get_ylim()[1]))


def _markers(n_frames: int) -> str | None:
    return "o" if n_frames <= 30 else None  # a few frames are unreadable as bare lines


def plot_silhouette_error(table: SilhouetteTable, path: str | Path, *, title: str = "") -> None:
    """Silhouette error per camera over time, in % of the input silhouette area (paper Fig. 7).

    Parameters
    ----------
    table : SilhouetteTable
        T frames by C cameras.
    path : str or Path
        PNG to write.
    title : str
        Added to the figure title (e.g. what was evaluated).
    """
    fig, ax = plt.subplots(figsize=(10, 4.5))
    cmap = plt.get_cmap("tab10" if len(table.cameras) <= 10 else "tab20")
    marker = _markers(table.frames.size)
    for c, name in enumerate(table.cameras):
        ax.plot(
            table.frames,
            100.0 * table.error[:, c],
            lw=1.2,
            marker=marker,
            ms=3,
            color=cmap(c % cmap.N),
            label=name,
        )
    with warnings.catch_warnings():  # a frame where every input silhouette is empty has no mean
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(table.error, axis=1) if table.error.size else np.zeros(0)
    ax.plot(table.frames, 100.0 * mean, "k--", lw=2, label="mean")
    ax.set_xlabel("frame")
    ax.set_ylabel("error  |rendered XOR input| / |input|  (%)")
    ax.set_title("Silhouette reprojection error per camera" + (f" — {title}" if title else ""))
    _top(ax, 1.0)
    _frame_axis(ax)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    _save(fig, path)


def plot_vertex_error(
    frames: np.ndarray,
    gt: GroundTruthMetrics,
    path: str | Path,
    *,
    percentile: float = 95.0,
) -> None:
    """Ground-truth error over time: per-vertex error (mean, percentile, max), surface distance,
    and the tracked vs true acceleration (jitter) in a second panel when there is one.

    Parameters
    ----------
    frames : (T,) int64
    gt : GroundTruthMetrics
        Its ``vertex_error`` (T, V) and ``surface_distance`` (T,) series (metres) and its jitter
        (metres per frame², on the inner frames); the right axis shows % of the subject height.
    path : str or Path
    percentile : float
    """
    vertex, surface = gt.get("vertex_error"), gt.get("surface_distance")
    errors_m = None if vertex is None else vertex.values
    surface_m = None if surface is None else surface.values
    height_m = gt.subject_height_m
    j = gt.jitter
    jitter_frames = np.asarray(frames)[1:-1] if j is not None else None
    jitter_tracked, jitter_truth = (j.tracked, j.truth) if j is not None else (None, None)
    with_jitter = jitter_frames is not None and jitter_frames.size > 0
    fig, axes = plt.subplots(
        2 if with_jitter else 1,
        1,
        figsize=(10, 7 if with_jitter else 4.5),
        squeeze=False,
        sharex=True,
    )
    ax = axes[0, 0]
    marker = _markers(frames.size)
    cm = 100.0
    if errors_m is not None:
        ax.fill_between(
            frames,
            cm * np.percentile(errors_m, percentile, axis=1),
            cm * errors_m.min(axis=1),
            color="tab:blue",
            alpha=0.15,
            label=f"vertex error, min to p{percentile:g}",
        )
        ax.plot(
            frames,
            cm * errors_m.mean(axis=1),
            color="tab:blue",
            lw=2,
            marker=marker,
            ms=3,
            label="vertex error, mean",
        )
        ax.plot(
            frames,
            cm * errors_m.max(axis=1),
            color="tab:blue",
            lw=0.8,
            ls=":",
            label="vertex error, max",
        )
    if surface_m is not None:
        ax.plot(
            frames,
            cm * surface_m,
            color="tab:orange",
            lw=2,
            marker=marker,
            ms=3,
            label="surface distance (symmetric mean)",
        )
    ax.set_ylabel("error (cm)")
    _top(ax, 0.1, headroom=1.45)
    ax.grid(alpha=0.3)
    sec = ax.secondary_yaxis(
        "right",
        functions=(lambda y: y / (cm * height_m) * 100.0, lambda p: p * cm * height_m / 100.0),
    )
    sec.set_ylabel("% of subject height")
    ax.set_title(f"Error against the ground truth (subject height {height_m:.2f} m)")
    ax.legend(fontsize=8, loc="upper left")
    if with_jitter:
        ax2 = axes[1, 0]
        mm = 1000.0
        ax2.plot(jitter_frames, mm * jitter_truth, color="tab:green", lw=3, alpha=0.7, label="truth")
        ax2.plot(jitter_frames, mm * jitter_tracked, color="tab:red", lw=1.2, ls="--", label="evaluated")
        ax2.set_ylabel("mean |acceleration| (mm / frame²)")
        _top(ax2, 0.1, headroom=1.3)
        ax2.grid(alpha=0.3)
        ax2.set_title("Temporal jitter: frame-to-frame vertex acceleration")
        ax2.legend(fontsize=8, loc="upper left")
    axes[-1, 0].set_xlabel("frame")
    _frame_axis(axes[-1, 0])
    fig.tight_layout()
    _save(fig, path)


def plot_histograms(
    silhouette_error: np.ndarray,
    path: str | Path,
    *,
    vertex_errors_m: np.ndarray | None = None,
    height_m: float | None = None,
) -> None:
    """Histograms: silhouette error of every (frame, camera), and per-vertex error if given.

    Parameters
    ----------
    silhouette_error : (T, C) float64
        Fractions (NaN entries are left out).
    path : str or Path
    vertex_errors_m : (T, V) float64, optional
        Metres.
    height_m : float, optional
        Subject height, to mark 1% of it.
    """
    panels = 2 if vertex_errors_m is not None else 1
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels + 1, 4), squeeze=False)
    e = np.asarray(silhouette_error, dtype=np.float64).ravel()
    e = 100.0 * e[np.isfinite(e)]
    ax = axes[0, 0]
    ax.hist(e, bins=min(50, max(10, e.size // 5)), color="tab:purple", alpha=0.8)
    ax.set_xlabel("silhouette error (%)")
    ax.set_ylabel("(frame, camera) pairs")
    ax.set_title("Silhouette error distribution")
    ax.grid(alpha=0.3)
    if vertex_errors_m is not None:
        ax = axes[0, 1]
        ax.hist(100.0 * np.asarray(vertex_errors_m).ravel(), bins=60, color="tab:blue", alpha=0.8)
        if height_m:
            ax.axvline(height_m, color="k", ls="--", lw=1, label="1% of height")
            ax.legend(fontsize=8)
        ax.set_xlabel("vertex error (cm)")
        ax.set_ylabel("(frame, vertex) pairs")
        ax.set_title("Per-vertex error distribution")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)
