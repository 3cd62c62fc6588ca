"""What the figure experiments share: matplotlib, log axes, the store, atomic PNGs."""

from __future__ import annotations

import os

from .._files import atomic_write
from .runner import run_units
from .store import ResultStore

__all__ = ["pyplot", "log_axes", "run_in", "save_png"]


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend, or a clear ImportError."""
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover
        raise ImportError("the figures need matplotlib: pip install 'invoc[plot]'") from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def log_axes(ax):
    """Grid, and no minor tick labels (they collide on short log ranges)."""
    from matplotlib.ticker import NullFormatter
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.grid(True, which="both", alpha=0.3)


def run_in(name, out, config, units, worker, jobs, progress):
    """Run (or read back) ``units`` with the store ``out/results.sqlite``."""
    os.makedirs(out, exist_ok=True)
    with ResultStore(os.path.join(out, "results.sqlite")) as store:
        return run_units(name, config, units, worker, store=store, jobs=jobs, progress=progress)


def save_png(fig, out, name, df):
    """``name``.png, written atomically (an interrupted save leaves the old file)."""
    path = os.path.join(out, f"{name}.png")
    with atomic_write(path) as fh:
        fig.savefig(fh, format="png", dpi=130, bbox_inches="tight")
    df.attrs.setdefault("artifacts", []).append(path)
    return path
