"""The experiments of chapters 2 to 5 and appendix C, runnable and resumable.

Each experiment is a function ``(out, *, trials, systems, methods, jobs,
seed, quick, progress) -> pandas.DataFrame`` (one row per unit; Table 2.1
also takes ``protocol``) that writes
its tables and figures to ``out`` and keeps every finished unit in
``out/results.sqlite``, so an interrupted run resumes where it stopped.
Run them from the command line: ``invoc experiment --list``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import pandas as pd

from .common import COLORS, METHODS, SYSTEMS
from .discrete import fig_c_4, quadrotor_discrete, table_c_1
from .figures import NOISE_METHODS, fig_2_5, fig_2_6, noise_robustness, scaling
from .rod import fig_3_4, table_3_1, table_3_2
from .runner import backend as backend_context
from .sweeps import SWEEP_METHODS, fig_2_7, fig_2_8, fig_2_9
from .table21 import table_2_1
from .table41 import table_4_1
from .table51 import table_5_1

__all__ = ["EXPERIMENTS", "run_experiment", "COLORS", "METHODS", "SYSTEMS"]


@dataclass(frozen=True)
class _Spec:
    run: Callable        # (out, *, trials, systems, methods, jobs, seed, quick, progress)
    description: str
    trials: int          # default trials per system
    quick_trials: int
    methods: tuple = METHODS
    systems: tuple = SYSTEMS
    default_methods: tuple | None = None   # when not all of ``methods`` run by default
    protocols: bool = False   # takes protocol= (invoc.experiments.protocols)


EXPERIMENTS = {
    "table-2.1": _Spec(table_2_1, "perfect observations, known basis, all methods "
                       "(Table 2.1), under the dissertation's or our improved protocol", 50, 2,
                       protocols=True),
    "fig-2.5": _Spec(fig_2_5, "walk-through: three LQR trajectories and each "
                     "method's learned weights and predictions", 1, 1),
    "fig-2.6": _Spec(fig_2_6, "convergence histories of the iterative methods "
                     "(runs or reuses table-2.1's trials)", 50, 2),
    "fig-2.7": _Spec(fig_2_7, "cost perturbed by a Fourier basis (eq. 2.39), "
                     "magnitude swept; mean and min-max over trials (directions of d)", 10, 2),
    "fig-2.8": _Spec(fig_2_8, "inaccurate dynamics (A + A_p, speed 1 + eps, rod "
                     "length 1 + eps), swept; mean and min-max over trials", 10, 2),
    "fig-2.9": _Spec(fig_2_9, "sampled then noisy observations rebuilt by smoothing "
                     "splines; mean and min-max over trials", 10, 2, SWEEP_METHODS),
    "scaling": _Spec(scaling, "fit time against the number of observations", 1, 1),
    "noise-robustness": _Spec(noise_robustness, "parameter error against noise: "
                              "residual, errors-in-variables and bi-level methods (unicycle)",
                              10, 2, NOISE_METHODS),
    "table-4.1": _Spec(table_4_1, "walking paths of synthetic subjects, per-trajectory "
                       "and pooled fits (Table 4.1, figs. 4.2 / 4.3)", 3, 1,
                       ("mombaur", "abbeel", "ratliff", "residual", "eiv"), ("walking",)),
    "table-5.1": _Spec(table_5_1, "quadrotor: learning from demonstration against "
                       "time-optimal control (Table 5.1, figs. 5.2-5.6)", 1, 1,
                       ("residual", "eiv"), ("quadrotor",), ("residual",)),
    "table-C.1": _Spec(table_c_1, "LQR against DDP on a linear-quadratic problem "
                       "(eqs. C.42-C.45, Table C.1)", 1, 1, ("ddp",)),
    "fig-C.4": _Spec(fig_c_4, "DDP on the saturated double integrator for "
                     "decreasing R (eqs. C.46-C.62, fig. C.4)", 1, 1, ("ddp",)),
    "quadrotor-discrete": _Spec(quadrotor_discrete, "discrete residual and "
                                "errors-in-variables IOC on the 13-state discrete quadrotor",
                                5, 1, ("residual", "eiv")),
    "table-3.1": _Spec(table_3_1, "Kirchhoff rod, perfect observations, all four methods "
                       "(Table 3.1)", 50, 1, ("mombaur", "abbeel", "ratliff", "residual"),
                       ("rod",)),
    "table-3.2": _Spec(table_3_2, "lab-like steel cable: Tables 3.2 and 3.3, gravity / "
                       "noise / sparsity ablation, precision against markers", 2, 1,
                       ("mombaur", "abbeel", "ratliff", "residual", "eiv"), ("rod",)),
    "fig-3.4": _Spec(fig_3_4, "3-D plot: markers, reconstructed and predicted cable",
                     1, 1, ("residual", "eiv"), ("rod",)),
}


def run_experiment(name: str, *, out: str, trials: int | None = None, systems=None,
                   methods=None, jobs: int = 1, seed: int = 0, quick: bool = False,
                   progress: bool = True, backend: str = "local",
                   scheduler: str | None = None, client=None,
                   protocol: str | None = None) -> pd.DataFrame:
    """Run (or resume) experiment ``name``; see :data:`EXPERIMENTS`.

    ``protocol``: ``"dissertation"`` (the default where an experiment takes
    one) or ``"improved"``, for the experiments that take one (Table 2.1;
    :mod:`invoc.experiments.protocols`); a ValueError for the others.

    ``backend="dask"`` runs the units on a Dask cluster: the scheduler at
    ``scheduler`` (an address such as ``tcp://10.0.0.5:8786``), an existing
    ``client``, or else a loopback ``LocalCluster`` of ``jobs`` worker
    processes.  The table is the same as with the local backend; the store
    ``out/results.sqlite`` is written by this process only.
    """
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; choose from {sorted(EXPERIMENTS)}")
    spec = EXPERIMENTS[name]
    systems = tuple(systems) if systems else spec.systems
    methods = tuple(methods) if methods else (spec.default_methods or spec.methods)
    for s in systems:
        if s not in spec.systems:
            raise ValueError(f"unknown system {s!r} for {name}; choose from {spec.systems}")
    for m in methods:
        if m not in spec.methods:
            raise ValueError(f"unknown method {m!r} for {name}; choose from {spec.methods}")
    if trials is None:
        trials = spec.quick_trials if quick else spec.trials
    extra = {}
    if protocol is not None:
        if not spec.protocols:
            raise ValueError(f"experiment {name!r} takes no protocol (only "
                             f"{sorted(n for n, s in EXPERIMENTS.items() if s.protocols)} do)")
        from .protocols import get_protocol
        extra["protocol"] = get_protocol(protocol).name
    with backend_context(backend, scheduler=scheduler, jobs=jobs, client=client):
        return spec.run(out, trials=trials, systems=systems, methods=methods, jobs=jobs,
                        seed=seed, quick=quick, progress=progress, **extra)
