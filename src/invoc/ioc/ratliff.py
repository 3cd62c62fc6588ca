"""Maximum margin planning of Ratliff, Bagnell and Zinkevich (section 2.1.3, fig. 2.3).

Subgradient descent on the regularized max-margin objective, eq. (2.20) with
its slacks eliminated (eq. 2.22):

.. math::

    J(c) = \\frac{\\lambda}{2} \\|c\\|^2 + \\frac{1}{M} \\sum_{i=1}^M
    \\Big( c^T \\mu^{*(i)} - \\min_{x, u} \\big\\{ c^T \\mu(x, u) - L_i(x) \\big\\} \\Big)

where the inner minimum is the *loss-augmented* forward problem: the forward
problem (1.1) from observation i's boundary conditions with the loss

.. math::

    L_i(x) = w_L \\int_{t_0}^{t_f} 1 - \\exp\\!\\big(-\\|x(t) - x^{*(i)}(t)\\|^2 / \\sigma^2\\big)\\, dt

subtracted from the cost: 0 along the observed states and rising smoothly to
``w_L (tf - t0)`` away from them (with ``loss_channels="state_input"`` the
distance is that of ``[x; u]`` from ``[x*; u*]``, as the dissertation's
"state-input trajectories"; ``w_L = 1 / (tf - t0)`` then makes the loss rise
to 1, the scale the dissertation gives), so that the learned cost must beat every
other trajectory by a margin that grows with its distance from the
observation.  A subgradient (eq. 2.24) is ``lambda c + (1/M) sum_i (mu*_i -
mu_i)`` with ``mu_i`` the feature vector of the loss-augmented solution; each
step is followed by the projection onto the feasible weights
``{c >= 0, ||c||_2 = 1}`` (clip, then scale), which keeps every forward
problem bounded and well scaled.

The loss-augmented problem is an :class:`~invoc.OptimalControlProblem` of its
own, whose basis is the original one plus the time-varying loss feature: the
observed states enter it through a cubic B-spline ``casadi.interpolant`` in
``t``, built from the observation's own interpolant on ``loss_samples`` times.
Its weights are ``[c, -w_L]``.  One such problem is built per observation and
its NLP is cached on it, so the iterations rebuild nothing.

Eq. (2.22) writes ``lambda ||c||^2``, eq. (2.20) ``lambda/2 ||c||^2`` and eq.
(2.24) its gradient ``lambda c``; this module uses (2.20)'s form throughout.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..problem import OptimalControlProblem
from ..trajectory import Trajectory
from .._validate import check_index, check_int, check_positive, renamed_option
from ._bilevel import ForwardSolves, bilevel_result, check_normalization, initial_guess, prepare
from .result import IOCResult

__all__ = ["fit_ratliff", "loss_augmented_problem", "project_weights"]

STEP_RULES = ("constant", "diminishing")
LOSS_CHANNELS = ("state", "state_input")


def project_weights(c: np.ndarray) -> np.ndarray:
    """Euclidean projection onto ``{c >= 0, ||c||_2 = 1}``.

    Clipping the negative components and rescaling is the exact projection
    whenever some component is positive; otherwise the nearest point of the
    set is the unit vector of the largest component.
    """
    c = np.asarray(c, dtype=float)
    p = np.maximum(c, 0.0)
    norm = np.linalg.norm(p)
    if norm > 0:
        return p / norm
    out = np.zeros_like(c)
    out[int(np.argmax(c))] = 1.0
    return out


def loss_augmented_problem(problem: OptimalControlProblem, observation: Trajectory, *,
                           sigma: float = 1.0, samples: int = 201,
                           channels: str = "state") -> OptimalControlProblem:
    """The problem whose basis is ``problem``'s plus the loss feature of an observation.

    Parameters
    ----------
    problem : OptimalControlProblem
    observation : Trajectory
        Spanning ``[problem.t0, problem.tf]`` (for a free final time, ending
        inside ``tf_bounds``).
    sigma : float
        Width of the loss: ``ell(t, x) = 1 - exp(-||x - x*(t)||^2 / sigma^2)``.
    samples : int
        Equally spaced times at which the observed states are taken from the
        observation's interpolant to build the B-spline ``x*(t)``.
    channels : {"state", "state_input"}
        The loss measures the distance of the state from the observed state
        (default), or of ``[x; u]`` from ``[x*; u*]``.

    Returns
    -------
    OptimalControlProblem
        Same dynamics, horizon (fixed or free), terminal condition and input bounds; basis
        ``[phi(t, x, u); ell(t, x)]`` (``k + 1`` functions).
    """
    if channels not in LOSS_CHANNELS:
        raise ValueError(f"loss_channels must be one of {LOSS_CHANNELS}, got {channels!r}")
    # With a free final time the loss is defined up to the largest final
    # time; beyond the observation's end it measures the distance from the
    # observation's final state.
    end = problem.tf if problem.tf is not None else max(problem.tf_bounds[1], observation.tf)
    tg = np.linspace(problem.t0, end, int(samples))
    inside = np.clip(tg, observation.t0, observation.tf)
    xs = observation.state_at(inside)                                   # (S, n)
    with_input = channels == "state_input"
    if with_input:
        xs = np.hstack([xs, observation.input_at(inside)])              # (S, n + m)
    # interpolant() wants the values flattened with the output index fastest,
    # which is the row-major order of (S, n).
    spline = ca.interpolant(f"xobs_{id(observation)}", "bspline", [tg], xs.ravel())
    inv_s2 = 1.0 / float(sigma) ** 2
    f, phi = problem.f, problem.phi
    lb, ub = problem.input_bounds

    def basis(t, x, u):
        d = (ca.vertcat(x, u) if with_input else x) - spline(t)
        return ca.vertcat(phi(t, x, u), 1.0 - ca.exp(-ca.sumsqr(d) * inv_s2))

    return OptimalControlProblem(
        dynamics=lambda t, x, u: f(t, x, u), basis=basis,
        n_states=problem.n_states, n_inputs=problem.n_inputs,
        tf="free" if problem.tf is None else problem.tf, tf_bounds=problem.tf_bounds,
        t0=problem.t0, terminal=problem.terminal,
        input_bounds=(lb, ub) if problem.has_input_bounds else None,
        state_names=problem.state_names, input_names=problem.input_names,
        basis_names=tuple(problem.basis_names) + ("loss",),
        name=f"{problem.name}+loss")


def fit_ratliff(problem: OptimalControlProblem, observations, *,
                initial_weights=None, seed=0, regularization: float = 1e-3,
                step_rule: str = "diminishing", step_size: float | None = None,
                max_iterations: int = 50, tol: float = 1e-4, loss_weight: float = 0.1,
                loss_sigma: float = 1.0, loss_samples: int = 201,
                loss_channels: str = "state", step_reduction: float = 0.5,
                forward_warm_start: str = "observation",
                forward_stall_iterations: "int | str | None" = "adaptive",
                forward_options: dict | None = None, normalization: str = "first",
                normalization_index: int = 0, warm_start: str | None = None) -> IOCResult:
    """Learn weights by maximum margin planning (Ratliff et al.), subgradient method.

    Parameters
    ----------
    problem : OptimalControlProblem
    observations : Trajectory or list of Trajectory
        Their subgradients are averaged (eq. 2.24).
    initial_weights : array_like, shape (k,), optional
        Nonnegative, not all zero; projected onto the feasible set.
        Default: uniform random on [0.1, 1] from ``seed``.
    seed : int or numpy.random.Generator
        Seed of the random initial weights.  Default 0.
    regularization : float
        ``lambda`` of eq. (2.20).  Default 1e-3.
    step_rule : {"diminishing", "constant"}
        ``alpha_j = step_size / j`` (default; converges to the minimum,
        sub-linearly) or ``alpha_j = step_size`` (linear convergence to a
        neighbourhood, Theorem 3).
    step_size : float, optional
        ``alpha``.  Default: ``1 / lambda`` for the constant rule (Theorem 3);
        for the diminishing rule ``0.5 / ||g_0||``, half the first
        subgradient's length in reciprocal, so that the first step moves the
        unit-norm weights by about 0.5 whatever the scale of the features.
    max_iterations : int
        ``N`` of figure 2.3: the number of subgradient steps.  Default 50.
    tol : float
        Stop early when a step changes the (unit-norm) weights by less than
        ``tol`` in Euclidean norm.  Default 1e-4.
    loss_weight : float
        ``w_L``, the loss's height per unit time.  Default 0.1.  The weights
        have unit norm, so ``w_L`` alone sets the loss against the cost
        (how 0.1 was chosen: ``docs/measured-choices.md``).
    loss_sigma : float
        ``sigma``, its width in state units.  Default 1.
    loss_samples : int
        Samples of the observed states in the loss's B-spline.  Default 201.
    loss_channels : {"state", "state_input"}
        What the loss compares with the observation: the state (default) or
        state and input (the dissertation's wording; see the module
        docstring).
    step_reduction : float
        When the loss-augmented forward solve fails at a candidate (also
        after its retry from the other initial guess), the weights
        stay where they were and every later step is scaled by this factor.
        Default 0.5.
    forward_warm_start : {"observation", "previous", "none"}
        Initial guess of each forward solve: the observation itself
        (default), the last successful solution for the same observation,
        or none.  A failed solve is retried once from the other of the first
        two.  The default keeps the objective a function of the weights
        alone: on a nonconvex forward problem (the unicycle) a start from
        the previous candidate's solution makes the local minimum found, and
        so the objective, depend on the path of the search.
    forward_stall_iterations : None, "adaptive" or int
        When a forward solve that makes no progress is given up (and counted
        as failed, status ``"Stalled (no progress)"``): ``"adaptive"``
        (default) after ``max(200, 2 s)`` consecutive IPOPT iterations
        without progress, ``s`` the longest such run of this fit's successful
        solves so far, or once 50 consecutive iterates had an objective
        below ``-100 (1 + F)``, ``F`` the largest ``|objective|`` of those
        solves (a forward problem unbounded below; status ``"Objective below
        floor (unbounded below)"``); an int: after that many iterations without progress;
        None: only at IPOPT's ``max_iter``.  Collocation and indirect forward solves only.
    forward_options : dict, optional
        Passed to :func:`invoc.solve_forward`.
    normalization : {"first", "unit"}
        Scaling of the returned weights (``"first"`` falls back to
        ``"unit"`` when the first weight is zero).
    normalization_index : int
        The weight set to 1 by ``normalization="first"``.  Default 0.
    warm_start
        Deprecated spelling of ``forward_warm_start``.

    Returns
    -------
    IOCResult
        ``weights``: the last iterate (figure 2.3); ``residual``: its
        feature-vector error; ``history``: one dict per subgradient
        evaluation with ``iteration``, ``weights`` (unit norm),
        ``feature_error`` (``(1/M) sum_i ||mu_i - mu*_i||^2`` of the
        loss-augmented solutions, ``nan`` if a solve failed), ``objective``
        (``J(c)`` of eq. 2.20), ``step_size`` (the step taken from these
        weights) and ``n_forward_solves`` (cumulative).  ``extra`` has the
        per-observation ``losses`` of the last iterate and ``failures``.

    Raises
    ------
    IOCSolveError
        The loss-augmented forward solve failed at the initial weights.

    Notes
    -----
    The progress measure is the loss-augmented solutions' feature error,
    which is what the method computes; it stays above zero at the optimum
    because the loss keeps those solutions off the observation.  The
    metrics of :mod:`invoc.metrics` instead solve the plain forward problem.

    References
    ----------
    N. Ratliff, J. A. Bagnell, M. Zinkevich, "Maximum margin planning",
    ICML 2006.
    """
    from ..errors import IOCSolveError

    start = time.perf_counter()
    obs, fwd = prepare(problem, observations, forward_options)
    if step_rule not in STEP_RULES:
        raise ValueError(f"step_rule must be one of {STEP_RULES}, got {step_rule!r}")
    lam = check_positive(regularization, "regularization", allow_zero=step_rule != "constant")
    if step_size is not None:
        step_size = check_positive(step_size, "step_size")
    max_iterations = check_int(max_iterations, "max_iterations", 1)
    tol = check_positive(tol, "tol", allow_zero=True)
    loss_weight = check_positive(loss_weight, "loss_weight", allow_zero=True)
    loss_sigma = check_positive(loss_sigma, "loss_sigma")
    loss_samples = check_int(loss_samples, "loss_samples", minimum=4)
    step_reduction = check_positive(step_reduction, "step_reduction")
    if step_reduction >= 1:
        raise ValueError(f"step_reduction must lie in (0, 1), got {step_reduction}")
    normalization = check_normalization(normalization)
    normalization_index = check_index(normalization_index, "normalization_index",
                                      problem.n_basis)
    forward_warm_start = renamed_option("warm_start", warm_start, "forward_warm_start",
                                        forward_warm_start, "observation", "fit_ratliff")
    c = project_weights(initial_guess(problem, initial_weights, seed, positive=False))
    c_init = c.copy()
    k = problem.n_basis

    mu_star = np.array([o.feature_vector(problem) for o in obs])          # (M, k)
    if loss_channels not in LOSS_CHANNELS:
        raise ValueError(f"loss_channels must be one of {LOSS_CHANNELS}, got "
                         f"{loss_channels!r}")
    augmented = [loss_augmented_problem(problem, o, sigma=loss_sigma, samples=loss_samples,
                                        channels=loss_channels) for o in obs]
    solves = ForwardSolves(problem, obs, fwd, warm_start=forward_warm_start, problems=augmented,
                           stall=forward_stall_iterations)

    def evaluate(c, iteration):
        """Loss-augmented solves: (subgradient, feature error, J, losses) or None."""
        trajs = solves.solve_all(np.concatenate([c, [-loss_weight]]), iteration)
        if trajs is None:
            return None
        mu_aug = np.array([tr.feature_vector(aug) for tr, aug in zip(trajs, augmented)])
        mu, losses = mu_aug[:, :k], loss_weight * mu_aug[:, k]
        g = lam * c + np.mean(mu_star - mu, axis=0)
        inner = mu @ c - losses                         # the inner minima of (2.21)
        J = 0.5 * lam * float(c @ c) + float(np.mean(mu_star @ c - inner))
        ferr = float(np.mean(np.sum((mu - mu_star) ** 2, axis=1)))
        return g, ferr, J, losses

    first = evaluate(c, 0)
    if first is None:
        raise IOCSolveError(f"the loss-augmented forward solve for the initial weights {c} "
                            f"failed: {solves.failures[-1].status}")
    g, ferr, J, losses = first
    if step_size is None:
        gnorm = float(np.linalg.norm(g))
        alpha = 1.0 / lam if step_rule == "constant" else (0.5 / gnorm if gnorm > 0 else 1.0)
    else:
        alpha = step_size
    history = [{"iteration": 0, "weights": c.copy(), "feature_error": ferr, "objective": J,
                "step_size": np.nan, "n_forward_solves": solves.n_solves}]
    success, message = False, f"reached max_iterations={max_iterations}"
    scale = 1.0
    j = 0
    for j in range(1, max_iterations + 1):
        a = (alpha if step_rule == "constant" else alpha / j) * scale
        history[-1]["step_size"] = a
        c_new = project_weights(c - a * g)
        step = float(np.linalg.norm(c_new - c))
        out = evaluate(c_new, j)
        if out is None:
            # A bad candidate: keep the weights and shorten the step.
            scale *= step_reduction
            history.append({"iteration": j, "weights": c_new, "feature_error": np.nan,
                            "objective": np.nan, "step_size": np.nan,
                            "n_forward_solves": solves.n_solves})
            continue
        c = c_new
        g, ferr, J, losses = out
        history.append({"iteration": j, "weights": c.copy(), "feature_error": ferr,
                        "objective": J, "step_size": np.nan,
                        "n_forward_solves": solves.n_solves})
        if step < tol:
            success = True
            message = f"weights changed by {step:.3g} < tol {tol:.3g} at iteration {j}"
            break
    else:
        success = True
        message = f"completed the N={max_iterations} subgradient steps of figure 2.3"
    return bilevel_result(
        "ratliff", problem, c, solves, start, success=success, message=message,
        residual=ferr, residual_measure="feature_error", history=history,
        progress="feature_error", n_iterations=j, normalization=normalization,
        normalization_index=normalization_index,
        options={"initial_weights": c_init, "seed": seed
                 if not isinstance(seed, np.random.Generator) else "Generator",
                 "regularization": lam, "step_rule": step_rule, "step_size": alpha,
                 "max_iterations": max_iterations, "tol": tol, "loss_weight": loss_weight,
                 "loss_sigma": loss_sigma, "loss_samples": loss_samples,
                 "loss_channels": loss_channels,
                 "step_reduction": step_reduction, "forward_warm_start": forward_warm_start,
                 "forward_stall_iterations": forward_stall_iterations,
                 "forward_options": fwd, "normalization": normalization},
        extra={"losses": losses, "objective": J})
