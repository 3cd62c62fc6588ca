"""The experiments of chapter 2, runnable and resumable.

Each experiment is a function ``(out, *, trials, systems, methods, jobs,
seed, quick, progress) -> pandas.DataFrame`` (one row per unit) that writes
its tables and figures to ``out`` and keeps every finished unit in
``out/results.sqlite``, so an interrupted run resumes where it stopped.
Run them from the command line: ``invoc experiment --list``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

import pandas as pd

from .common import COLORS, METHODS, SYSTEMS
from .figures import NOISE_METHODS

__all__ = ["EXPERIMENTS", "run_experiment", "COLORS", "METHODS", "SYSTEMS"]


@dataclass(frozen=True)
class _Spec:
    target: str          # "module:function"
    description: str
    trials: int          # default trials per system
    quick_trials: int
    methods: tuple = METHODS


EXPERIMENTS = {
    "table-2.1": _Spec("table21:table_2_1", "perfect observations, known basis, all methods "
                       "(Table 2.1)", 50, 2),
    "fig-2.5": _Spec("figures:fig_2_5", "walk-through: three LQR trajectories and each "
                     "method's learned weights and predictions", 1, 1),
    "fig-2.6": _Spec("figures:fig_2_6", "convergence histories of the iterative methods "
                     "(runs or reuses table-2.1's trials)", 50, 2),
    "fig-2.7": _Spec("figures:fig_2_7", "cost perturbed by a Fourier basis (eq. 2.39), "
                     "magnitude swept", 1, 1),
    "fig-2.8": _Spec("figures:fig_2_8", "inaccurate dynamics (A + A_p, speed 1 + eps, "
                     "length 1 + eps), swept", 1, 1),
    "fig-2.9": _Spec("figures:fig_2_9", "sampled then noisy observations rebuilt by smoothing "
                     "splines", 1, 1),
    "scaling": _Spec("figures:scaling", "fit time against the number of observations", 1, 1),
    "noise-robustness": _Spec("figures:noise_robustness", "parameter error against noise: "
                              "residual, errors-in-variables and bi-level methods (unicycle)",
                              10, 2, NOISE_METHODS),
    "table-4.1": _Spec("table41:table_4_1", "walking paths of synthetic subjects, per-trajectory "
                       "and pooled fits, all methods (Table 4.1, figs. 4.2 / 4.3)", 3, 1,
                       ("mombaur", "abbeel", "ratliff", "residual", "eiv")),
}


def run_experiment(name: str, *, out: str, trials: int | None = None, systems=None,
                   methods=None, jobs: int = 1, seed: int = 0, quick: bool = False,
                   progress: bool = True) -> pd.DataFrame:
    """Run (or resume) experiment ``name``; see :data:`EXPERIMENTS`."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; choose from {sorted(EXPERIMENTS)}")
    spec = EXPERIMENTS[name]
    systems = tuple(systems) if systems else SYSTEMS
    methods = tuple(methods) if methods else spec.methods
    for s in systems:
        if s not in SYSTEMS:
            raise ValueError(f"unknown system {s!r}; choose from {SYSTEMS}")
    for m in methods:
        if m not in spec.methods:
            raise ValueError(f"unknown method {m!r} for {name}; choose from {spec.methods}")
    if trials is None:
        trials = spec.quick_trials if quick else spec.trials
    module, func = spec.target.split(":")
    fn = getattr(importlib.import_module(f".{module}", __name__), func)
    return fn(out, trials=trials, systems=systems, methods=methods, jobs=jobs, seed=seed,
              quick=quick, progress=progress)
