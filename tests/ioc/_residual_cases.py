"""Perfect observations for the residual-method tests, and where they come from.

* LQR and the walk-through: ``solve_forward(..., method="riccati")``, the
  exact Riccati solution (DOP853 at 1e-12, quintic splines through 2001
  samples).
* Unicycle: ``solve_forward(..., method="indirect")``, the Pontryagin BVP by
  ``solve_bvp`` at tolerance 1e-10, seeded by collocation.
* Elastica: the Pontryagin equations integrated here by ``solve_ivp``
  (DOP853, rtol 1e-13) from a chosen initial costate, ``u = -p3 / (2 c^T
  sigma(t))`` (fixed endpoint ``b = x(1)``).
* Fixed-endpoint double integrator with a constant feature: the linear
  Hamiltonian system solved in closed form by the matrix exponential.

None of them uses the residual method.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from invoc import OptimalControlProblem, Trajectory, solve_forward
from invoc.systems import elastica
from invoc.systems.classic import elastica_fourier_basis
from invoc.systems.trials import lqr_trial


def first(w):
    w = np.asarray(w, float)
    return w / w[0]


def sq_err(w_hat, w_true):
    """``sum (w_hat - w_true)^2`` with both normalized so that ``w[0] == 1``."""
    return float(np.sum((first(w_hat) - first(w_true)) ** 2))


def lqr_case(seed: int, n: int = 5, m: int = 3, count: int = 1):
    """A random stable LQR trial (section 2.3 distributions) and ``count`` observations
    from independent initial states."""
    rng = np.random.default_rng(seed)
    trial = lqr_trial(rng, n, m)
    x0s = [trial.x0] + [rng.normal(0.0, np.sqrt(5.0), n) for _ in range(count - 1)]
    obs = [solve_forward(trial.problem, trial.weights, x0, method="riccati") for x0 in x0s]
    return trial, obs


def elastica_observation(weights, p0, samples: int = 1001, k: int = 5):
    """The elastica extremal from ``x(0) = 0``, ``p(0) = p0``: (problem, Trajectory)."""
    sigma_fn, _ = elastica_fourier_basis(k)
    c = np.asarray(weights, float)

    def sigma(t):
        return np.array([float(v) for v in sigma_fn(t)])

    def rhs(t, y):
        x3, p1, p2, p3 = y[2], y[3], y[4], y[5]
        u = -p3 / (2.0 * c @ sigma(t))
        return [np.cos(x3), np.sin(x3), u, 0.0, 0.0, p1 * np.sin(x3) - p2 * np.cos(x3)]

    t = np.linspace(0.0, 1.0, samples)
    sol = solve_ivp(rhs, (0.0, 1.0), np.concatenate([np.zeros(3), p0]), method="DOP853",
                    rtol=1e-13, atol=1e-13, t_eval=t)
    assert sol.success, sol.message
    X, Pc = sol.y[:3].T, sol.y[3:].T
    S = np.array([sigma(s) for s in t])
    U = -Pc[:, 2] / (2.0 * S @ c)
    return elastica(k), Trajectory(t, X, U[:, None], costate=Pc)


def time_weighted_double_integrator(tf: float = 2.0, samples: int = 2001):
    """Fixed-endpoint double integrator with basis ``[1, x1^2, x2^2, u^2]``.

    The trajectory is optimal for weights ``[c0, q1, q2, r]`` with the
    final time *fixed* at ``tf``; with ``c0 = -H`` (``H`` the constant
    Hamiltonian of the quadratic part) it is also optimal for a *free* final
    time.  Closed form: ``[x; p]' = M [x; p]`` with the Hamiltonian matrix
    ``M`` of ``H = x'Qx + r u^2 + p'(Ax + Bu)``, ``u = -B'p / (2r)``.

    Returns (problem, observation, true weights).
    """
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    q1, q2, r = 0.4, 0.2, 1.0
    Q = np.diag([q1, q2])
    M = np.block([[A, -B @ B.T / (2.0 * r)], [-2.0 * Q, -A.T]])
    x0, xf = np.array([2.0, 0.0]), np.array([0.0, 0.0])
    Phi = expm(M * tf)
    p0 = np.linalg.solve(Phi[:2, 2:], xf - Phi[:2, :2] @ x0)
    z0 = np.concatenate([x0, p0])
    t = np.linspace(0.0, tf, samples)
    Z = np.array([expm(M * s) @ z0 for s in t])
    X, P = Z[:, :2], Z[:, 2:]
    U = -(P @ B) / (2.0 * r)
    Hq = (np.einsum("ni,ij,nj->n", X, Q, X) + r * U[:, 0] ** 2
          + np.einsum("ni,ni->n", P, X @ A.T + U @ B.T))
    assert np.ptp(Hq) < 1e-9 * max(1.0, abs(Hq[0])), "Hamiltonian not constant"
    c0 = -float(Hq[0])
    assert c0 > 0, "the constant feature's weight should be a positive time cost"
    problem = OptimalControlProblem(
        dynamics=lambda t_, x, u: [x[1], u[0]],
        basis=lambda t_, x, u: [1.0 + 0 * x[0], x[0] ** 2, x[1] ** 2, u[0] ** 2],
        n_states=2, n_inputs=1, tf=tf, terminal="fixed",
        basis_names=["1", "x1^2", "x2^2", "u^2"], name="timed_double_integrator")
    return problem, Trajectory(t, X, U, costate=P), np.array([c0, q1, q2, r])
