"""Matplotlib helpers shared by ``cpesfa plot`` and ``cpesfa report``: headless figures, atomic PNGs,
mean curves with a band over runs."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Literal

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sb3_cpesfa.common.io import atomic_write

#: Resolution of every PNG.
DPI = 110


def new_figure(width: float, height: float) -> Figure:
    """
    A figure drawn by the Agg canvas (no display, no global pyplot state).

    :param width: Width in inches.
    :param height: Height in inches.
    :return: The figure.
    """
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: str | Path) -> Path:
    """
    Write a figure as PNG, atomically.

    :param fig: The figure.
    :param path: The PNG file.
    :return: Its path.
    """
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI))
    return Path(path)


def band(
    ax: Axes,
    x: np.ndarray,
    ys: list[np.ndarray],
    label: str,
    color: str,
    marker: str = "",
    spread: Literal["std", "minmax"] = "std",
) -> None:
    """
    Plot the mean of several runs' curves on a common x, with a band when there are several runs.
    NaN marks points outside a run's steps.

    :param ax: The axes.
    :param x: The common x values.
    :param ys: One curve per run, each on ``x``.
    :param label: The legend label.
    :param color: The colour.
    :param marker: The point marker.
    :param spread: The band: mean ± std, or min to max.
    """
    stacked = np.vstack(ys)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns outside a run's steps
        mean = np.nanmean(stacked, axis=0)
        if spread == "std":
            std = np.nanstd(stacked, axis=0)
            low, high = mean - std, mean + std
        else:
            low, high = np.nanmin(stacked, axis=0), np.nanmax(stacked, axis=0)
    ax.plot(x, mean, color=color, label=label, marker=marker, markersize=3)
    if len(ys) > 1:
        ax.fill_between(x, low, high, color=color, alpha=0.2, linewidth=0)
