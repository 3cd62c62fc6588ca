"""Errors-in-variables stiffness estimation directly on markers and frames.

The unknowns are the stiffnesses ``c`` and every observation's initial
costate ``a_i``; the shape they generate satisfies the necessary conditions
of eq. (3.4) exactly (it is integrated from them), so the constrained
errors-in-variables problem of :mod:`invoc.ioc.eiv` reduces, in the rod's
global chart, to the nonlinear least-squares problem

.. math::

    \\min_{c, a_1..a_M} \\sum_i \\sum_j \\frac{|p(s_j; c, a_i) - y_{ij}|^2}{\\sigma_p^2}
    + \\sum_l \\frac{|\\log(\\hat R_{il}^T R(s_l; c, a_i))|^2}{\\sigma_R^2},
    \\qquad c_{\\text{index}} = \\text{value},

solved by Levenberg-Marquardt (SciPy / MINPACK) in the logarithms of the
free stiffnesses (so ``c > 0``) and the costates, with the exact
Jacobian from the variational equations in ``(a, c)``.  The standard errors
are the Gauss-Newton covariance at the solution
(:func:`invoc.ioc._uncertainty.constrained_least_squares_covariance`), with
the fixed stiffness held by the normalization.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ...errors import IOCSolveError
from ...ioc._uncertainty import constrained_least_squares_covariance
from ...ioc.result import IOCResult
from ._ioc import as_observations, fit_residual
from ._observe import RodMarkers, RodObservation, markers, reconstruct
from ._shape import MAX_NFEV, solve_shape

__all__ = ["fit_eiv", "design_standard_errors"]

#: Bound on |log(c_j / c_fixed)| during the search.
_LOG_RATIO = 5.0


def _as_markers(o) -> RodMarkers:
    if isinstance(o, RodMarkers):
        return o
    return markers(o.s, o.p, {float(s): R for s, R in zip(o.s, o.R)})


def _noise(noise_levels):
    if noise_levels is None:
        return None
    if isinstance(noise_levels, dict):
        unknown = set(noise_levels) - {"position", "orientation"}
        if unknown:
            raise ValueError(f"noise_levels keys must be 'position' and 'orientation', got "
                             f"{sorted(unknown)}")
        sp, sr = noise_levels.get("position"), noise_levels.get("orientation")
    else:
        raise ValueError("noise_levels must be a dict {'position': sigma_p, "
                         "'orientation': sigma_R} (metres-per-length and radians)")
    for name, v in (("position", sp), ("orientation", sr)):
        if v is None or not np.isfinite(v) or v <= 0:
            raise ValueError(f"noise_levels[{name!r}] must be positive and finite, got {v!r}")
    return float(sp), float(sr)


class _Misfit:
    """Normalized residuals and their Jacobian in ``theta = (c, a_1, ..., a_M)``."""

    def __init__(self, data: list[RodMarkers], steps: int):
        self.data, self.steps = data, steps
        self.grids = [np.union1d(d.marker_s, d.frame_s) for d in data]
        self._key, self._val = None, None
        self.sigma = (1.0, 1.0)

    def _eval(self, theta):
        key = theta.tobytes()
        if key == self._key:
            return self._val
        c = theta[:3]
        res, jac = [], []
        M = len(self.data)
        sp, sr = self.sigma
        for i, (d, grid) in enumerate(zip(self.data, self.grids)):
            a = theta[3 + 6 * i: 9 + 6 * i]
            # The search keeps stiffness ratios within e^{+-5}, so the integration
            # effort is bounded; allow it (a torsion stiffness of 1/150 needs
            # about 30,000 evaluations, past the default guard).
            sh = solve_shape(c, a, grid, steps=self.steps, sensitivity=True,
                             max_nfev=10 * MAX_NFEV)
            S = sh.sensitivity                                     # (G, 6, 9): (a, c)
            im = np.searchsorted(grid, d.marker_s)
            rp = (sh.p[im] - d.positions) / sp
            Jp = np.einsum("gij,gjk->gik", sh.R[im], S[im, 3:6, :]) / sp
            rows = [rp.ravel()]
            blocks = [Jp.reshape(-1, 9)]
            if d.frame_s.size:
                jf = np.searchsorted(grid, d.frame_s)
                rot = Rotation.from_matrix(np.einsum("nji,njk->nik", d.frames, sh.R[jf]))
                rows.append(rot.as_rotvec().ravel() / sr)
                blocks.append((S[jf, 0:3, :] / sr).reshape(-1, 9))
            B = np.vstack(blocks)
            J = np.zeros((B.shape[0], 3 + 6 * M))
            J[:, :3] = B[:, 6:]
            J[:, 3 + 6 * i: 9 + 6 * i] = B[:, :6]
            res.append(np.concatenate(rows))
            jac.append(J)
        self._key, self._val = key, (np.concatenate(res), np.vstack(jac))
        return self._val

    def groups(self):
        """Boolean masks of position and orientation rows."""
        pos = []
        for d in self.data:
            pos += [True] * (3 * d.marker_s.size) + [False] * (3 * d.frame_s.size)
        pos = np.array(pos)
        return pos, ~pos


def _initial_values(data, problem, normalization_index, normalization_value):
    """Stiffnesses and costates from the spline reconstruction and the residual method."""
    obs = [reconstruct(d) for d in data]
    res = fit_residual(problem, obs, normalization_index=normalization_index,
                       normalization_value=normalization_value)
    # A reconstruction from few markers can give a tiny or negative stiffness;
    # a start within a factor 5 of the fixed one keeps the first shapes tame
    # (a torsion stiffness of 1e-2 makes the costate equations stiff).
    c0 = np.clip(np.asarray(res.weights, float), 0.2 * normalization_value,
                 5.0 * normalization_value)
    # The residual method's costates (no shooting to the measured placement:
    # from a poor start that can take many Newton steps, and the least
    # squares below fits the placement anyway).
    a0 = [np.asarray(a, float) for a in res.extra["initial_costates"]]
    return c0, a0


def fit_eiv(problem, observations, *, noise_levels=None, normalization_index: int = 1,
            normalization_value: float = 1.0, initial_weights=None, initial_costates=None,
            least_squares_options: dict | None = None,
            raise_on_failure: bool = True) -> IOCResult:
    """Learn the rod's stiffnesses from raw markers and frames, with standard errors.

    Called as ``invoc.fit(rod.problem(), markers, method="eiv")``.

    Parameters
    ----------
    problem : RodProblem
    observations : RodMarkers, RodObservation, or a list of them
        Each a rod held at its own placement; all share the stiffnesses.
    noise_levels : dict, optional
        ``{"position": sigma_p, "orientation": sigma_R}`` (length units of
        the normalized rod, radians).  Default: estimated from the residuals
        of a first fit, per group, and the fit repeated once with them.
    normalization_index, normalization_value
        The fixed stiffness (default ``c2 = 1``).
    initial_weights : array_like (3,), optional
    initial_costates : list of array_like (6,), optional
        Starting values; default from :func:`~invoc.systems.rod.reconstruct`
        and the residual method.
    least_squares_options : dict, optional
        Passed to :func:`scipy.optimize.least_squares` (method ``"lm"``;
        defaults ``xtol = ftol = gtol = 1e-12``, ``max_nfev = 100``).
    raise_on_failure : bool

    Returns
    -------
    IOCResult
        ``weights``, ``standard_errors`` (0 for the fixed stiffness),
        ``covariance``, ``goodness_of_fit`` (mean squared normalized residual:
        about 1 when the model explains the data), ``noise_levels``,
        ``extra["initial_costates"]`` and ``extra["costate_standard_errors"]``.
    """
    start = time.perf_counter()
    obs = as_observations(observations, kinds=(RodMarkers, RodObservation), method="eiv")
    data = [_as_markers(o) for o in obs]
    for i, d in enumerate(data):
        if 3 * (d.marker_s.size + d.frame_s.size) < 9:
            raise ValueError(f"observation {i} has too few measurements to determine its "
                             "shape (at least 3 markers or frames)")
    if isinstance(normalization_index, bool) or normalization_index not in range(3):
        raise ValueError(f"normalization_index must be 0, 1 or 2, got {normalization_index!r}")
    if not np.isfinite(normalization_value) or normalization_value <= 0:
        raise ValueError(f"normalization_value must be positive, got {normalization_value!r}")
    sig = _noise(noise_levels)
    M = len(data)
    if initial_weights is None or initial_costates is None:
        c0, a0 = _initial_values(data, problem, normalization_index, normalization_value)
    if initial_weights is not None:
        c0 = problem.check_weights(initial_weights, "initial_weights")
    if initial_costates is not None:
        a0 = [np.asarray(a, float) for a in initial_costates]
        if len(a0) != M or any(a.shape != (6,) for a in a0):
            raise ValueError(f"initial_costates must be {M} 6-vectors")
    c0 = np.array(c0, float)
    c0[normalization_index] = normalization_value
    theta0 = np.concatenate([c0] + list(a0))
    # Unknowns: log of the two free stiffnesses (positive without bounds, and
    # scale-free) and the costates; Levenberg-Marquardt (MINPACK).
    cfree = np.array([j for j in range(3) if j != normalization_index])
    misfit = _Misfit(data, problem.steps)
    pos_rows, rot_rows = misfit.groups()
    opts = {"xtol": 1e-12, "ftol": 1e-12, "gtol": 1e-12, "max_nfev": 100}
    opts.update(least_squares_options or {})

    def full(x):
        th = theta0.copy()
        # Stiffness ratios beyond e^{+-5} (150) are not a cable's, and a torsion
        # stiffness of 1e-6 makes the costate equations so stiff that one
        # integration takes minutes: the search stays inside.
        th[cfree] = np.exp(np.clip(x[:2], -_LOG_RATIO, _LOG_RATIO))
        th[3:] = x[2:]
        return th

    def jac(x):
        th = full(x)
        J = misfit._eval(th)[1]
        return np.hstack([J[:, cfree] * th[cfree], J[:, 3:]])

    def solve(x0):
        return least_squares(lambda x: misfit._eval(full(x))[0], x0, jac=jac, method="lm",
                             x_scale="jac", **opts)

    x0 = np.concatenate([np.log(theta0[cfree]), theta0[3:]])
    if sig is None:
        misfit.sigma = (1e-3, 1e-2)          # a first pass: relative weights only
        sol = solve(x0)
        r = sol.fun
        dof = max(r.size - x0.size, 1) / r.size

        def group_sigma(mask, scale):
            if not mask.any():
                return scale
            return scale * float(np.sqrt(np.sum(r[mask] ** 2) / (mask.sum() * dof)))
        sig = (group_sigma(pos_rows, 1e-3), group_sigma(rot_rows, 1e-2))
        sig = tuple(max(v, 1e-14) for v in sig)
        x0 = sol.x
        estimated = True
    else:
        estimated = False
    misfit.sigma = sig
    sol = solve(x0)
    success = bool(sol.success)
    if not success and raise_on_failure:
        raise IOCSolveError(f"rod errors-in-variables fit did not converge: {sol.message}")
    theta = full(sol.x)
    r, J = misfit._eval(theta)
    unc = constrained_least_squares_covariance(J, np.zeros((0, theta.size)),
                                               [normalization_index], range(theta.size))
    se = unc.standard_errors
    gof = float(np.mean(r ** 2))
    return IOCResult(
        weights=theta[:3].copy(), method="eiv", success=success,
        message=f"least squares: {sol.message}",
        normalization=f"c[{normalization_index}] = {normalization_value:g}",
        residual=gof, n_forward_solves=0, n_iterations=int(sol.nfev),
        elapsed=time.perf_counter() - start, basis_names=problem.basis_names,
        noise_levels={"position": sig[0], "orientation": sig[1]}, goodness_of_fit=gof,
        standard_errors=se[:3].copy(), covariance=unc.covariance[:3, :3].copy(),
        options={"noise_levels": noise_levels, "normalization_index": normalization_index,
                 "normalization_value": normalization_value},
        extra={"initial_costates": [theta[3 + 6 * i: 9 + 6 * i].copy() for i in range(M)],
               "costate_standard_errors": [se[3 + 6 * i: 9 + 6 * i] for i in range(M)],
               "noise_estimated": estimated, "initial_weights": c0,
               "standard_errors_message": unc.message, "n_measurements": int(r.size)})


def design_standard_errors(c, costates, marker_s, frame_s, noise_levels: dict, *,
                           normalization_index: int = 1, steps: int = 1000) -> np.ndarray:
    """Standard errors of the EIV stiffnesses that a marker and frame layout buys.

    The Gauss-Newton covariance of :func:`fit_eiv` evaluated at the true
    stiffnesses ``c`` and costates (one 6-vector per placement) instead of
    at a fit: the inverse Fisher information of the design.  It depends on
    the layout, the shapes and the noise levels only (not on a noise
    draw), scales linearly with the noise, and is what a converged fit
    reports to first order.  Returns ``(3,)``, 0 for the fixed stiffness.

    Parameters
    ----------
    c : array_like (3,)
    costates : sequence of array_like (6,)
        ``a = mu(0)`` of each held placement.
    marker_s, frame_s : array_like
        Arc lengths of the markers (positions) and of the measured frames.
    noise_levels : dict
        ``{"position": sigma_p, "orientation": sigma_R}``.
    """
    c = np.asarray(c, float)
    sp, sr = _noise(noise_levels)
    data = []
    for a in costates:
        grid = np.union1d(np.asarray(marker_s, float), np.asarray(frame_s, float))
        sh = solve_shape(c, a, np.union1d([0.0], grid), steps=steps)
        im = np.searchsorted(sh.s, marker_s)
        jf = np.searchsorted(sh.s, frame_s)
        data.append(markers(marker_s, sh.p[im], {float(x): R for x, R in zip(frame_s, sh.R[jf])}))
    misfit = _Misfit(data, steps)
    misfit.sigma = (sp, sr)
    theta = np.concatenate([c] + [np.asarray(a, float) for a in costates])
    J = misfit._eval(theta)[1]
    unc = constrained_least_squares_covariance(J, np.zeros((0, theta.size)),
                                               [normalization_index], range(theta.size))
    return unc.standard_errors[:3].copy()

