"""Equilibrium shapes of the Kirchhoff rod: costate, group integration, shooting, stability.

Conventions (Bretl and McCarthy): unit length, ``q(0) = I``,
``q' = q (u1 X1 + u2 X2 + u3 X3 + X4)``, costate ``mu = (m, f)`` (body
moment and force) with the Lie-Poisson equations

.. math::

    m' = m \\times u + f \\times e_1, \\qquad f' = f \\times u,
    \\qquad u_i = m_i / c_i,\\qquad \\mu(0) = a,

which are eq. 3.4 of the dissertation written out (its text is garbled; the
project's reference notes give it in full).  The spatial wrench
``(R m - p x R f, R f)`` is constant along an equilibrium: ``R f = F`` and
``R m = M_0 + F x p`` with ``(M_0, F) = a``.

The variational (Jacobi) equations along a solution give, for
``theta = (a, c)``, ``Mth = d mu / d theta`` and the body-frame sensitivity
``Jth`` of ``q`` (``dq = q hat(Jth dtheta)``):

.. math::

    M' = A(\\mu) M + E_c, \\qquad
    J' = -\\mathrm{ad}_\\xi J + \\begin{bmatrix} du/d\\theta \\\\ 0 \\end{bmatrix},
    \\qquad M(0) = [I_6\\; 0],\\; J(0) = 0.

Its ``a``-block ``J(t) = Jth[:, :, :6]`` is the 6x6 Jacobi matrix of Bretl and
McCarthy: the equilibrium is stable (a strict local minimum of the energy
for its end placement) iff ``det J(t) != 0`` on ``(0, 1]``; ``J(1)`` is also
the Jacobian of the placement ``q(1)`` in ``a`` used by Newton shooting.

References
----------
T. Bretl, Z. McCarthy, "Quasi-static manipulation of a Kirchhoff elastic rod
based on a geometric analysis of equilibrium configurations", IJRR 33(1), 2014.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from ..._casadi_buffers import BufferedFunction
from ...errors import ForwardSolveError
from ._se3 import GAUSS3, ad, exp_se3, hat3, log_se3, magnus6_steps, prefix_product

__all__ = ["RodShape", "solve_shape", "costate_rhs", "shoot", "is_stable", "check_costate",
           "check_stiffness", "conjugate_points", "DEFAULT_STEPS", "RTOL", "MAX_NFEV"]

#: Magnus steps on [0, 1] by default (sixth order: 1e-3 steps keep the
#: shape within 1e-13 of a 4x finer integration for |a| up to 20).
DEFAULT_STEPS = 1000
#: Relative tolerance of the costate (and variational) integration.
RTOL = 1e-12
#: Right-hand-side evaluations one integration may spend.  A rod with
#: ``|a| <= 20`` and stiffnesses within a factor 5 of each other needs at
#: most about 5,000; the count grows like the largest curvature
#: ``|m| / min(c)``, so a near-zero stiffness (the corners a max-margin cone
#: program proposes) would take hours at this tolerance and is refused.
MAX_NFEV = 20_000
_E1 = np.array([1.0, 0.0, 0.0])


def check_stiffness(c, arg: str = "c") -> np.ndarray:
    c = np.asarray(c, dtype=float)
    if c.shape != (3,) or not np.all(np.isfinite(c)) or np.any(c <= 0):
        raise ValueError(f"{arg} must be three positive finite stiffnesses, got {c!r}")
    return c


def check_costate(a, arg: str = "a") -> np.ndarray:
    """``a`` as a point of the chart ``A = {a in R^6 : (a2, a3, a5, a6) != 0}``."""
    a = np.asarray(a, dtype=float)
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{arg} must be a finite 6-vector mu(0) = (m(0), f(0)), got {a!r}")
    if not np.any(a[[1, 2, 4, 5]] != 0):
        raise ValueError(f"{arg} = {a} is outside the chart A: (a2, a3, a5, a6) must not all be "
                         "zero (a straight rod under pure twist and tension is abnormal)")
    return a


def costate_rhs(mu: np.ndarray, c: np.ndarray, u_off=0.0) -> np.ndarray:
    """Lie-Poisson right-hand side, ``mu: (..., 6) -> (..., 6)``, ``u = m / c + u_off``."""
    m, f = mu[..., :3], mu[..., 3:]
    u = m / c + u_off
    return np.concatenate([np.cross(m, u) + np.cross(f, _E1), np.cross(f, u)], -1)


def _sensitivity_rhs(mu, Mth, Jth, c, u):
    """Right-hand sides of the variational equations in ``theta = (a, c)``."""
    m, f = mu[:3], mu[3:]
    D = np.diag(1.0 / c)
    Uc = np.diag(-m / c ** 2)
    du = D @ Mth[:3]
    du[:, 6:] += Uc
    A = np.zeros((6, 6))
    A[:3, :3] = -hat3(u) + hat3(m) @ D
    A[:3, 3:] = -hat3(_E1)
    A[3:, :3] = hat3(f) @ D
    A[3:, 3:] = -hat3(u)
    dM = A @ Mth
    dM[:3, 6:] += hat3(m) @ Uc
    dM[3:, 6:] += hat3(f) @ Uc
    xi = np.concatenate([u, _E1])
    dJ = -ad(xi) @ Jth
    dJ[:3] += du
    return dM, dJ


@lru_cache(maxsize=2)
def _compiled_rhs(sensitivity: bool):
    """The costate (and variational) right-hand side as a compiled CasADi Function.

    Traced once through the NumPy-free twin :func:`_sensitivity_rhs` written
    with CasADi symbols: one call per integrator stage instead of dozens of
    small NumPy operations.
    """
    n = 114 if sensitivity else 6
    y = ca.SX.sym("y", n)
    c = ca.SX.sym("c", 3)
    uo = ca.SX.sym("uo", 3)
    m, f = y[:3], y[3:6]
    u = m / c + uo
    e1 = ca.DM([1.0, 0.0, 0.0])
    dmu = ca.vertcat(ca.cross(m, u) + ca.cross(f, e1), ca.cross(f, u))
    if not sensitivity:
        return ca.Function("rod_costate", [y, c, uo], [dmu])
    Mth = ca.reshape(y[6:60], 9, 6).T          # row-major (6, 9)
    Jth = ca.reshape(y[60:114], 9, 6).T

    def skew(w):
        return ca.vertcat(ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]),
                          ca.horzcat(-w[1], w[0], 0))
    D = ca.diag(1.0 / c)
    Uc = ca.diag(-m / c ** 2)
    du = ca.mtimes(D, Mth[:3, :]) + ca.horzcat(ca.SX.zeros(3, 6), Uc)
    A = ca.vertcat(ca.horzcat(-skew(u) + ca.mtimes(skew(m), D), -skew(e1)),
                   ca.horzcat(ca.mtimes(skew(f), D), -skew(u)))
    Ec = ca.vertcat(ca.mtimes(skew(m), Uc), ca.mtimes(skew(f), Uc))
    dM = ca.mtimes(A, Mth) + ca.horzcat(ca.SX.zeros(6, 6), Ec)
    W, V = skew(u), skew(e1)
    adx = ca.vertcat(ca.horzcat(W, ca.SX.zeros(3, 3)), ca.horzcat(V, W))
    dJ = -ca.mtimes(adx, Jth) + ca.vertcat(du, ca.SX.zeros(3, 9))
    out = ca.vertcat(dmu, ca.reshape(dM.T, 54, 1), ca.reshape(dJ.T, 54, 1))
    return ca.Function("rod_variational", [y, c, uo], [out])


class _BudgetExceeded(Exception):
    pass


def buffered_call(fn: ca.Function):
    """A CasADi Function of dense vectors, called through fixed NumPy buffers.

    Returns ``call`` and the input arrays: write the inputs in place, then
    ``call()`` returns a copy of the (single) output.  About 30 times less
    overhead per call than ``fn.call([...])`` (no DM conversions), which is
    what dominates an ODE right-hand side called thousands of times.
    """
    buffered = BufferedFunction(fn)
    out = buffered.res[0]

    def call() -> np.ndarray:
        buffered.evaluate()
        return out.copy()
    return call, buffered.args


def _integrate(c, y0, want, u_offset, rtol, scale, max_nfev=MAX_NFEV):
    """The costate (and variational) solution: its dense output and the evaluations count.

    DOP853 with dense output.  (CVODES through CasADi was 5 to 20 times
    faster but, at the same tolerances, its Jacobi matrix near s = 0 and
    its dense output were not accurate enough for the stability test and
    the 1e-8 stiffness recovery.)  More than ``max_nfev`` right-hand-side
    evaluations raise :class:`ForwardSolveError` (status ``"max_nfev"``).
    """
    call, (y_in, c_in, uo_in) = buffered_call(_compiled_rhs(want))
    c_in[:] = c
    calls = [0]

    def rhs(t, y):
        calls[0] += 1
        if calls[0] > max_nfev:
            raise _BudgetExceeded
        if u_offset is not None:
            uo_in[:] = np.asarray(u_offset(np.atleast_1d(t)), float)[0]
        y_in[:] = y
        return call()

    try:
        sol = solve_ivp(rhs, (0.0, 1.0), y0, method="DOP853", rtol=rtol, atol=rtol * scale,
                        dense_output=True)
    except _BudgetExceeded:
        raise ForwardSolveError(
            f"rod costate integration: more than {max_nfev} right-hand-side evaluations "
            f"(stiffnesses {c}, a = {y0[:6]}: curvatures too large to resolve at rtol "
            f"{rtol:g}; raise max_nfev to insist)", status="max_nfev") from None
    if not sol.success:
        raise ForwardSolveError(f"rod costate integration failed: {sol.message}",
                                status=str(sol.status))
    return sol.sol, int(sol.nfev)


def dense_values(sol, times: np.ndarray, cols: slice = slice(None)) -> np.ndarray:
    """``sol(times).T[:, cols]`` for a DOP853 ``OdeSolution``, all segments at once.

    SciPy evaluates its dense output segment by segment in a Python loop,
    every component; the Magnus nodes (thousands of times) need only the
    costate's six.  This evaluates the same interpolating polynomials
    (SciPy's ``Dop853DenseOutput``: ``y_old + x(1-x)x(1-x)...`` nested with
    the coefficients ``F``) for all times in one NumPy pass; it falls back
    to ``sol`` where SciPy's private layout is not the expected one.
    """
    times = np.asarray(times, float)
    interps = sol.interpolants
    if not interps or not all(hasattr(d, "F") and hasattr(d, "y_old") for d in interps):
        return sol(times).T[:, cols]
    t_old = np.array([d.t_old for d in interps])
    h = np.array([d.h for d in interps])
    seg = np.clip(np.searchsorted(sol.ts, times, side="left") - 1, 0, len(interps) - 1)
    F = np.stack([d.F[:, cols] for d in interps])[seg]          # (P, 7, k)
    x = ((times - t_old[seg]) / h[seg])[:, None]
    y = np.zeros((times.size, F.shape[-1]))
    for i in range(F.shape[1] - 1, -1, -1):
        y += F[:, i]
        y *= x if (F.shape[1] - 1 - i) % 2 == 0 else 1.0 - x
    return y + np.stack([d.y_old[cols] for d in interps])[seg]


@dataclass
class RodShape:
    """An equilibrium shape sampled along the rod.

    Attributes
    ----------
    s : ndarray, shape (N,)
        Arc length in [0, 1].
    R : ndarray, shape (N, 3, 3)
        Frames (rotation part of ``q``).
    p : ndarray, shape (N, 3)
        Positions of the centerline.
    u : ndarray, shape (N, 3)
        Curvatures and torsion ``u = m / c`` (``u1`` twist, ``u2, u3`` bending).
    mu : ndarray, shape (N, 6)
        Costate ``(m, f)``.
    c, a : ndarray
        Stiffnesses (3,) and initial costate (6,) that generated it.
    jacobi : ndarray, shape (N, 6, 6), or None
        The Jacobi matrix ``J(t) = d(body log q(t)) / da`` when computed.
    sensitivity : ndarray, shape (N, 6, 9), or None
        ``d(body log q(t)) / d(a, c)`` when computed.
    stats : dict
        Integrator details (``nfev``, ``steps``, ``orthogonality_error``).
    """

    s: np.ndarray
    R: np.ndarray
    p: np.ndarray
    u: np.ndarray
    mu: np.ndarray
    c: np.ndarray
    a: np.ndarray
    jacobi: np.ndarray | None = None
    sensitivity: np.ndarray | None = None
    stats: dict = field(default_factory=dict)

    @property
    def q(self) -> np.ndarray:
        """Homogeneous matrices ``(N, 4, 4)``."""
        q = np.zeros((self.s.size, 4, 4))
        q[:, :3, :3], q[:, :3, 3], q[:, 3, 3] = self.R, self.p, 1.0
        return q

    @property
    def b(self) -> np.ndarray:
        """The end placement ``q(1)``, ``(4, 4)``."""
        return self.q[-1]

    def energy(self) -> float:
        """``1/2 integral sum c_i u_i^2 ds`` (trapezoid on the samples)."""
        return 0.5 * float(np.trapezoid(self.u ** 2 @ self.c, self.s))


def _grid(s, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Integration grid (uniform ``steps`` merged with ``s``) and the output indices."""
    base = np.linspace(0.0, 1.0, int(steps) + 1)
    if s is None:
        return base, np.arange(base.size)
    s = np.asarray(s, dtype=float)
    if s.ndim != 1 or s.size < 2 or np.any(np.diff(s) <= 0) or s[0] < 0 or s[-1] > 1:
        raise ValueError("s must be a strictly increasing array of arc lengths in [0, 1]")
    grid = np.union1d(np.union1d(base, s), [0.0])
    return grid, np.searchsorted(grid, s)


def solve_shape(c, a, s=None, *, steps: int = DEFAULT_STEPS, jacobi: bool = False,
                sensitivity: bool = False, rtol: float = RTOL, u_offset=None,
                max_nfev: int = MAX_NFEV) -> RodShape:
    """The equilibrium shape with stiffnesses ``c`` and initial costate ``a = mu(0)``.

    Parameters
    ----------
    c : array_like, shape (3,)
        Stiffnesses (torsion ``c1``, bending ``c2, c3``), positive.
    a : array_like, shape (6,)
        Initial costate in the chart ``A``.
    s : array_like, optional
        Arc lengths to return (default: the integration grid, ``steps + 1``
        points).
    steps : int
        Magnus steps on [0, 1] (merged with ``s``).
    jacobi, sensitivity : bool
        Also integrate the variational equations: the Jacobi matrix ``J(t)``
        (6x6, in ``a``) and the full sensitivity in ``(a, c)`` (6x9).
    rtol : float
        Relative tolerance of the DOP853 integration of the costate.
    u_offset : callable, optional
        ``s (P,) -> (P, 3)``: the inputs are ``u = m / c + u_offset(s)``
        instead of ``m / c`` (the loss-augmented rods of maximum margin
        planning); the sensitivity in ``c`` is then not meaningful.
    max_nfev : int
        Right-hand-side evaluations the integration may spend (default
        :data:`MAX_NFEV`).

    Returns
    -------
    RodShape

    Raises
    ------
    ForwardSolveError
        When the integration fails or needs more than ``max_nfev``
        evaluations (a near-zero stiffness).

    Notes
    -----
    The costate (an ODE of its own, independent of ``q``) is integrated by
    DOP853 with dense output, its right-hand side a compiled CasADi
    Function; ``q`` by sixth-order Magnus steps between grid points, each an
    exact SE(3) exponential, multiplied by a prefix scan.
    """
    c = check_stiffness(c)
    a = check_costate(a)
    grid, out = _grid(s, steps)
    scale = max(1.0, float(np.abs(a).max()))
    want = jacobi or sensitivity
    y0 = a.copy()
    if want:
        M0 = np.zeros((6, 9))
        M0[:, :6] = np.eye(6)
        y0 = np.concatenate([a, M0.ravel(), np.zeros(54)])

    def off(t):
        t = np.atleast_1d(t)
        return np.zeros((t.size, 3)) if u_offset is None else np.asarray(u_offset(t), float)

    h = np.diff(grid)
    nodes = (grid[:-1, None] + GAUSS3[None, :] * h[:, None]).ravel()      # (3 (N-1),)
    sol, nfev = _integrate(c, y0, want, u_offset, rtol, scale, max_nfev)
    mu_nodes = dense_values(sol, nodes, slice(0, 6)).reshape(-1, 3, 6)
    u_nodes = mu_nodes[..., :3] / c + off(nodes).reshape(-1, 3, 3)
    xi_nodes = np.concatenate([u_nodes, np.broadcast_to(_E1, mu_nodes.shape[:2] + (3,))], -1)
    q = prefix_product(exp_se3(magnus6_steps(xi_nodes, h)))[out]
    Y = dense_values(sol, grid[out])
    mu = Y[:, :6]
    R = q[:, :3, :3]
    orth = float(np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max())
    stats = {"nfev": nfev, "steps": int(grid.size - 1), "orthogonality_error": orth}
    sens = Y[:, 60:].reshape(-1, 6, 9) if want else None
    return RodShape(s=grid[out], R=R, p=q[:, :3, 3], u=mu[:, :3] / c + off(grid[out]), mu=mu,
                    c=c, a=a,
                    jacobi=None if sens is None else sens[:, :, :6].copy(),
                    sensitivity=sens if sensitivity else None, stats=stats)


def conjugate_points(shape: RodShape, *, min_s: float = 1e-3) -> np.ndarray:
    """Arc lengths where ``det J`` changes sign (linearly interpolated between samples)."""
    if shape.jacobi is None:
        raise ValueError("shape has no Jacobi matrix: solve it with jacobi=True")
    keep = shape.s >= min_s
    s, det = shape.s[keep], np.linalg.det(shape.jacobi[keep])
    i = np.where(np.sign(det[1:]) != np.sign(det[:-1]))[0]
    return s[i] + (s[i + 1] - s[i]) * det[i] / (det[i] - det[i + 1])


def is_stable(shape: RodShape, *, min_s: float = 1e-3, dip_decades: float = 3.0) -> bool:
    """Bretl and McCarthy's test: ``det J(t) != 0`` on ``(0, 1]``.

    A conjugate point shows as a sign change of ``det J`` between samples
    or, where two bending planes buckle together (``c2 == c3``), as a double
    zero: a sharp local dip of ``log |det J|`` by more than ``dip_decades``
    below its values a twentieth of the length either side.  Either counts as
    unstable.  ``shape`` must carry ``jacobi`` (``solve_shape(..., jacobi=True)``).
    """
    if shape.jacobi is None:
        raise ValueError("shape has no Jacobi matrix: solve it with jacobi=True")
    keep = shape.s >= min_s
    det = np.linalg.det(shape.jacobi[keep])
    if np.any(det == 0) or np.any(np.sign(det[1:]) != np.sign(det[:-1])):
        return False
    ld = np.log10(np.abs(det))
    s = shape.s[keep]
    w = max(1, int(round(0.05 / max(np.median(np.diff(s)), 1e-12))))
    if ld.size > 2 * w + 1:
        core = ld[w:-w]
        interior = (core <= ld[w - 1:-w - 1]) & (core <= ld[w + 1:ld.size - w + 1])
        depth = np.minimum(ld[:-2 * w], ld[2 * w:]) - core
        if np.any(interior & (depth > dip_decades)):
            return False
    return True


def shoot(c, b, a0, *, tol: float = 1e-12, max_iterations: int = 50,
          steps: int = DEFAULT_STEPS, u_offset=None,
          max_step: float = 1.0) -> tuple[np.ndarray, RodShape, dict]:
    """The initial costate ``a`` whose shape ends at placement ``b = q(1)``.

    Newton's method on ``log(q(1; a)^{-1} b) = 0`` (six equations) with the
    Jacobian ``J(1)`` of the variational equations, halving the step while
    the error does not decrease.

    Parameters
    ----------
    c : array_like (3,)
    b : array_like (4, 4)
        Target end placement.
    a0 : array_like (6,)
        Starting costate (e.g. a neighbouring solution).
    tol : float
        Stop when the placement error ``|log(q(1)^{-1} b)|`` is below ``tol``.
    u_offset : callable, optional
        As in :func:`solve_shape`.
    max_step : float
        Largest Newton step relative to ``max(1, |a|)`` (a trust-region-like
        cap: the full step is taken only within it), before the halving.

    Returns
    -------
    a, shape, info
        ``info``: ``iterations``, ``error`` (final placement error).

    Raises
    ------
    ForwardSolveError
        When Newton does not reach ``tol`` (singular Jacobian: a conjugate
        point at t = 1; or no decrease).
    """
    c = check_stiffness(c)
    b = np.asarray(b, dtype=float)
    if b.shape != (4, 4) or not np.all(np.isfinite(b)):
        raise ValueError(f"b must be a finite 4x4 homogeneous matrix, got shape {b.shape}")
    a = check_costate(a0, "a0")
    shape = solve_shape(c, a, steps=steps, jacobi=True, u_offset=u_offset)
    err = log_se3(np.linalg.inv(shape.b) @ b)[0]
    norm = float(np.linalg.norm(err))
    for it in range(max_iterations):
        if norm < tol:
            return a, shape, {"iterations": it, "error": norm}
        try:
            step = np.linalg.solve(shape.jacobi[-1], err)
        except np.linalg.LinAlgError as exc:
            raise ForwardSolveError(f"rod shooting: singular Jacobi matrix at t = 1 ({exc})",
                                    status="singular") from exc
        # A Newton step near a singular J(1) can be enormous (|a| in the
        # thousands, each trial integration then thousands of steps): the
        # step is kept within max_step * max(1, |a|) before the halving.
        lam = min(1.0, max_step * max(1.0, float(np.linalg.norm(a)))
                  / max(float(np.linalg.norm(step)), 1e-300))
        while lam > 1e-4:
            trial = a + lam * step
            try:
                cand = solve_shape(c, trial, steps=steps, jacobi=True, u_offset=u_offset)
            except (ValueError, ForwardSolveError):
                lam *= 0.5
                continue
            e2 = log_se3(np.linalg.inv(cand.b) @ b)[0]
            if np.linalg.norm(e2) < norm:
                a, shape, err, norm = trial, cand, e2, float(np.linalg.norm(e2))
                break
            lam *= 0.5
        else:
            raise ForwardSolveError(f"rod shooting: no decrease of the placement error "
                                    f"{norm:.3g} after {it} iterations", status="stalled")
    if norm < tol:
        return a, shape, {"iterations": max_iterations, "error": norm}
    raise ForwardSolveError(f"rod shooting: placement error {norm:.3g} after {max_iterations} "
                            "iterations", status="max_iterations")
