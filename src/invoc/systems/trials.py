"""Random trials of the chapter-2 experiments (section 2.3).

A trial is a problem, true weights and boundary conditions, drawn from a
seeded ``numpy.random.Generator``; :func:`perfect_observation` turns it into
the observation the experiments learn from, with the most exact generator
available for that system.  Distributions follow section 2.3 and the settings
fixed in the project's reference notes:

* ``x0 ~ N(0, 5 I)`` (variance 5), ``tf = 10``;
* ``Q = diag U[0, 1]``, ``R = diag U[eps, 1]`` with ``eps = 0.05``;
* LQR: ``A, B`` with N(0, 1) entries, ``A <- 0.9 A / rho(A)``, resampled
  until ``[B AB ... A^{n-1} B]`` has full rank (tolerance 1e-8 relative);
* elastica: weights U[0, 1] with the first set to 1; the initial costate
  ``p(0)`` uniform in the box ``[-p_box, p_box]^3``, the extremal integrated
  from it and kept only if it has no conjugate point on (0, 1]; ``b = x(1)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..problem import OptimalControlProblem
from ..trajectory import Trajectory
from .classic import double_integrator, elastica, linear_quadratic, unicycle

__all__ = ["Trial", "random_stable_lqr", "lqr_trial", "unicycle_trial", "elastica_trial",
           "walkthrough_trials", "perfect_observation", "TRIAL_GENERATORS", "EPS_R"]

#: Lower end of the input weights' distribution ``U[eps, 1]`` (reference notes).
EPS_R = 0.05
#: Standard deviation of the initial states: variance 5 (reference notes).
X0_STD = float(np.sqrt(5.0))


@dataclass
class Trial:
    """One random instance: a problem, its true weights and boundary conditions.

    Attributes
    ----------
    system : str
        ``"lqr"``, ``"unicycle"``, ``"elastica"`` or ``"walkthrough"``.
    problem : OptimalControlProblem
    weights : ndarray, shape (k,)
        True weights.
    x0 : ndarray, shape (n,)
    xf : ndarray, shape (n,), or None
        Final state for fixed-endpoint problems.
    extra : dict
        What else the generator drew (``A``, ``B``, the elastica's ``p0``...).
    """

    system: str
    problem: OptimalControlProblem
    weights: np.ndarray
    x0: np.ndarray
    xf: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def random_stable_lqr(rng: np.random.Generator, n: int = 5, m: int = 3, *,
                      radius: float = 0.9, max_tries: int = 1000):
    """``A, B`` with N(0,1) entries, ``A`` scaled to spectral radius ``radius``, controllable."""
    for _ in range(max_tries):
        A = rng.normal(size=(n, n))
        A *= radius / np.max(np.abs(np.linalg.eigvals(A)))
        B = rng.normal(size=(n, m))
        ctrb = np.hstack([np.linalg.matrix_power(A, i) @ B for i in range(n)])
        s = np.linalg.svd(ctrb, compute_uv=False)
        if s[-1] > 1e-8 * s[0]:
            return A, B
    raise RuntimeError(f"no controllable pair found in {max_tries} draws")


def _quadratic_weights(rng, n, m):
    return np.concatenate([rng.uniform(0.0, 1.0, n), rng.uniform(EPS_R, 1.0, m)])


def lqr_trial(rng: np.random.Generator, n: int = 5, m: int = 3, tf: float = 10.0) -> Trial:
    """Linear quadratic regulation, eq. (2.40)."""
    A, B = random_stable_lqr(rng, n, m)
    return Trial("lqr", linear_quadratic(A, B, tf), _quadratic_weights(rng, n, m),
                 rng.normal(0.0, X0_STD, n), extra={"A": A, "B": B})


def unicycle_trial(rng: np.random.Generator, tf: float = 10.0) -> Trial:
    """Quadratic regulation of the kinematic unicycle, eq. (2.48)."""
    return Trial("unicycle", unicycle(tf), _quadratic_weights(rng, 3, 1),
                 rng.normal(0.0, X0_STD, 3))


def elastica_trial(rng: np.random.Generator, k: int = 5, *, p_box: float = 5.0,
                   max_tries: int = 200, weight_draw: str = "first_one") -> Trial:
    """The planar elastica, eq. (2.49), with a verified locally minimal extremal.

    ``weight_draw``: each weight uniform on [0, 1], then the first set to 1
    (``"first_one"``, default) or the vector divided by its first component
    (``"divide_by_first"``, the dissertation's words: "sampling the uniform
    distribution U[0, 1] for each component, and normalize the parameter
    vector such that the first element is 1").  Both take the same random
    numbers, so the boundary conditions drawn after them are the same.
    """
    from ..forward import check_second_order, integrate_extremal
    if weight_draw not in ("first_one", "divide_by_first"):
        raise ValueError(f"weight_draw must be 'first_one' or 'divide_by_first', got "
                         f"{weight_draw!r}")
    problem = elastica(k)
    weights = rng.uniform(0.0, 1.0, k)
    if weight_draw == "divide_by_first":
        weights = weights / weights[0]
    else:
        weights[0] = 1.0
    x0 = np.zeros(3)
    for attempt in range(max_tries):
        p0 = rng.uniform(-p_box, p_box, 3)
        ext = integrate_extremal(problem, weights, x0, p0)
        if check_second_order(problem, weights, ext).is_local_minimum:
            return Trial("elastica", problem, weights, x0, ext.xf.copy(),
                         extra={"p0": p0, "extremal": ext, "attempts": attempt + 1})
    raise RuntimeError(f"no locally minimal elastica extremal in {max_tries} draws")


def walkthrough_trials() -> list[Trial]:
    """The three cost functions of the walk-through (eqs. 2.41-2.47, fig. 2.4).

    The dissertation's figure gives the three trajectories a shared initial
    condition and different costs; its numbers are not in the text, so these
    are chosen to give visibly different paths.
    """
    problem = double_integrator()
    x0 = np.array([2.0, 0.0])
    costs = [np.array([1.0, 0.5, 0.2]), np.array([1.0, 0.1, 2.0]), np.array([1.0, 2.0, 0.5])]
    return [Trial("walkthrough", problem, c, x0.copy()) for c in costs]


TRIAL_GENERATORS = {"lqr": lqr_trial, "unicycle": unicycle_trial, "elastica": elastica_trial}


def perfect_observation(trial: Trial) -> Trajectory:
    """The exact optimal trajectory of a trial, as an observation.

    LQR and walk-through: the Riccati solution.  Unicycle: collocation refined
    by the indirect method, verified free of conjugate points.  Elastica: the
    integrated extremal itself (verified when the trial was drawn).
    """
    from ..forward import check_second_order, solve_forward
    if trial.system in ("lqr", "walkthrough"):
        return solve_forward(trial.problem, trial.weights, trial.x0, method="riccati")
    if trial.system == "elastica":
        return trial.extra["extremal"]
    traj = solve_forward(trial.problem, trial.weights, trial.x0, trial.xf, method="indirect")
    if not check_second_order(trial.problem, trial.weights, traj).is_local_minimum:
        raise RuntimeError("the unicycle extremal found is not a local minimum")
    return traj
