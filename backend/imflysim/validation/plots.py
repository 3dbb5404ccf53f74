"""The validation figures, as PNG files (matplotlib, no display needed).

Like the paper's Figs. 7–8: a quantity simulated and measured over time, and a
histogram of the error (simulation − measurement). Every function writes one file and
returns its path.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, whatever the environment's backend
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DPI = 110


def time_series(path: Path, title: str, ylabel: str, curves: list[tuple[str, np.ndarray, np.ndarray, str]]) -> Path:
    """One panel of curves ``(label, time_s, values, style)`` over time."""
    fig, ax = plt.subplots(figsize=(10, 3.6))
    for label, t, y, style in curves:
        ax.plot(t, y, style, label=label, lw=1.2, ms=3)
    ax.set_title(title)
    ax.set_xlabel("time in the log (s)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def histogram(path: Path, title: str, xlabel: str, errors: np.ndarray, bins: int = 30) -> Path:
    """Histogram of an error series with its mean marked."""
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    ax.hist(errors, bins=bins, color="#4477aa", edgecolor="white")
    ax.axvline(float(np.mean(errors)), color="#cc3311", lw=1.2, label=f"mean {np.mean(errors):+.3f}")
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("samples")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def bars(
    path: Path,
    title: str,
    ylabel: str,
    groups: list[str],
    series: dict[str, list[float]],
    reference: tuple[str, float] | None = None,
) -> Path:
    """Grouped bars (e.g. horizon errors per replay), with an optional reference line."""
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    width = 0.8 / max(len(series), 1)
    x = np.arange(len(groups))
    for j, (label, values) in enumerate(series.items()):
        ax.bar(x + (j - (len(series) - 1) / 2) * width, values, width, label=label)
    if reference is not None:
        ax.axhline(reference[1], color="#cc3311", ls="--", lw=1.2, label=reference[0])
    ax.set_xticks(x, groups)
    ax.set_title(title)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
