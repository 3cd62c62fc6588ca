"""Plots of observations against predictions, one panel per state and input.

Matplotlib is optional (``pip install 'invoc[plot]'``) and imported only when
a plot is made.  Figures are drawn on the Agg canvas directly, without
``pyplot``, so plotting never changes the caller's matplotlib backend.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .._files import atomic_write
from ..trajectory import Trajectory
from .samples import Samples, channel_names

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["plot_observations", "save_figure"]


def require_matplotlib():
    """matplotlib's ``Figure`` and ``FigureCanvasAgg``, or an ImportError saying how to install it."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("plotting needs matplotlib, which is not installed; install it "
                          "with: pip install 'invoc[plot]'") from exc
    return Figure, FigureCanvasAgg


def save_figure(fig, path: str | os.PathLike, dpi: int = 120) -> None:
    """Save a figure as PNG through a temporary file renamed into place."""
    path = os.fspath(path)
    if not path.lower().endswith(".png"):
        raise ValueError(f"plot path must end in .png, got {path!r}")
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=dpi)


def plot_observations(problem: "OptimalControlProblem", observations,
                      predictions: Sequence[Trajectory | None] | None = None, *,
                      labels: Sequence[str] | None = None, path: str | None = None,
                      title: str | None = None, points: int = 400):
    """Overlay observed samples, smoothed observations and predictions.

    Parameters
    ----------
    problem : OptimalControlProblem
        Names the panels (``state_names``, ``input_names``).
    observations : Trajectory or list of Trajectory
        Observations; for those built by :func:`invoc.observe.from_samples`
        the raw samples (``stats.extra["samples"]``) are drawn as dots and the
        smoothing spline as a line.
    predictions : list of (Trajectory or None), optional
        One per observation (None where a prediction failed), drawn dashed.
    labels : list of str, optional
        Legend labels, one per observation.
    path : str, optional
        Write the figure to this ``.png`` file (atomically).
    title : str, optional
    points : int
        Evaluation points per curve.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ImportError
        matplotlib is not installed.
    """
    Figure, FigureCanvasAgg = require_matplotlib()
    if isinstance(observations, Trajectory):
        observations = [observations]
    observations = list(observations)
    if predictions is not None:
        predictions = list(predictions)
        if len(predictions) != len(observations):
            raise ValueError(f"predictions has {len(predictions)} entries for "
                             f"{len(observations)} observations")
    labels = list(labels) if labels is not None else [f"observation {i}" for i in
                                                      range(len(observations))]
    n, m = problem.n_states, problem.n_inputs
    names = list(problem.state_names) + list(problem.input_names)
    rows = n + m
    channels = channel_names(n, m)
    fig = Figure(figsize=(8.0, 1.9 * rows + 0.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    colors = [f"C{i % 10}" for i in range(len(observations))]
    drawn_prediction = False
    for i, obs in enumerate(observations):
        obs.check_problem(problem, f"observation {i}")
        tq = np.linspace(obs.t0, obs.tf, points)
        smooth = np.hstack([obs.state_at(tq), obs.input_at(tq)])
        raw = obs.stats.extra.get("samples") if obs.stats is not None else None
        pred = None if predictions is None else predictions[i]
        if pred is not None:
            tp = np.linspace(pred.t0, pred.tf, points)
            pv = np.hstack([pred.state_at(tp), pred.input_at(tp)])
        for j in range(rows):
            ax = axes[j]
            channel = channels[j]
            if isinstance(raw, Samples) and raw.has(channel):
                ax.plot(raw.t, raw.channel(channel), ".", ms=3, color=colors[i], alpha=0.5,
                        label=f"{labels[i]}: samples" if j == 0 else None)
            ax.plot(tq, smooth[:, j], "-", lw=2.0, color=colors[i], alpha=0.75,
                    label=f"{labels[i]}: smoothed" if j == 0 else None)
            if pred is not None:
                # thin and black on top, so that a good fit still shows both curves
                ax.plot(tp, pv[:, j], "--", lw=1.0, color="k", zorder=3,
                        label="prediction" if j == 0 and not drawn_prediction else None)
                drawn_prediction = drawn_prediction or j == 0
            ax.set_ylabel(names[j])
            ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t")
    if title:
        fig.suptitle(title)
    # Outside the panels, so that no data are hidden behind it.
    handles, texts = axes[0].get_legend_handles_labels()
    fig.legend(handles, texts, loc="outside lower center", fontsize="small",
               ncol=min(3, len(handles)))
    if path is not None:
        save_figure(fig, path)
    return fig
