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

from ...errors import ForwardSolveError, IOCSolveError
from ...ioc._uncertainty import constrained_least_squares_covariance
from ...ioc.result import IOCResult
from ._ioc import as_observations, costate_for, fit_residual
from ._observe import RodMarkers, RodObservation, markers, reconstruct
from ._shape import MAX_NFEV, solve_shape

__all__ = ["fit_eiv", "design_standard_errors", "eiv_profiler"]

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


class _LogChart:
    """The unknowns ``x = (log(c_free / c_fixed), a_1..a_M)`` of the joint fit and their map to theta.

    Stiffness ratios beyond ``e^{+-5}`` (150) are not a cable's, and a
    torsion stiffness of 1e-6 makes the costate equations so stiff that one
    integration takes minutes: the search stays inside (the map clips, and
    :meth:`jacobian` is that of the clipped map, zero beyond the bound).
    """

    def __init__(self, misfit: _Misfit, normalization_index: int, normalization_value: float):
        self.misfit = misfit
        self.cfree = np.array([j for j in range(3) if j != normalization_index])
        self.value = float(normalization_value)
        self.c_fixed = np.zeros(3)
        self.c_fixed[normalization_index] = normalization_value

    def theta(self, x):
        th = np.concatenate([self.c_fixed, x[2:]])
        th[self.cfree] = self.value * np.exp(np.clip(x[:2], -_LOG_RATIO, _LOG_RATIO))
        return th

    def x(self, theta):
        return np.concatenate([np.log(np.asarray(theta[:3], float)[self.cfree] / self.value),
                               theta[3:]])

    def residuals(self, x):
        return self.misfit._eval(self.theta(x))[0]

    def jacobian(self, x):
        th = self.theta(x)
        J = self.misfit._eval(th)[1]
        inside = np.abs(x[:2]) < _LOG_RATIO
        return np.hstack([J[:, self.cfree] * th[self.cfree] * inside, J[:, 3:]])


#: Free-stiffness ratios ``c_j / c_fixed`` scanned for starting values (a 3 x 3
#: grid in the two free stiffnesses, a factor 3 apart: wide enough to bracket a
#: cable's torsion/bending ratio, coarse enough to cost a few seconds).
START_RATIOS = (1.0 / 3.0, 1.0, 3.0)


def _residual_start(data, problem, normalization_index, normalization_value):
    """Stiffnesses from the spline reconstruction and the residual method, and the reconstructions."""
    obs = [reconstruct(d) for d in data]
    res = fit_residual(problem, obs, normalization_index=normalization_index,
                       normalization_value=normalization_value)
    # A reconstruction from few markers can give a tiny or negative stiffness;
    # a start within a factor 5 of the fixed one keeps the first shapes tame
    # (a torsion stiffness of 1e-2 makes the costate equations stiff).
    c0 = np.clip(np.asarray(res.weights, float), 0.2 * normalization_value,
                 5.0 * normalization_value)
    c0[normalization_index] = normalization_value
    return c0, obs


#: Levenberg-Marquardt evaluations and Magnus steps of a start's score: a
#: ranking, not a fit (200 sixth-order steps agree with 1000 to 1e-11).
_SCORE_NFEV, _SCORE_STEPS = 20, 200


def _profile(c, data, misfit, a_starts, max_nfev: int = _SCORE_NFEV):
    """Each placement's costate fitted for fixed stiffnesses ``c``: (costates, summed misfit).

    One small least-squares problem (6 unknowns) per placement, independent of
    the others: the misfit profiled over the costates, the score of a start.
    """
    costates, total = [], 0.0
    for i, a0 in enumerate(a_starts):
        one = _Misfit([data[i]], min(misfit.steps, _SCORE_STEPS))
        one.sigma = misfit.sigma

        def fun(a, one=one):
            return one._eval(np.concatenate([c, a]))[0]

        def jac(a, one=one):
            return one._eval(np.concatenate([c, a]))[1][:, 3:]
        try:
            sol = least_squares(fun, np.asarray(a0, float), jac=jac, method="lm",
                                x_scale="jac", xtol=1e-8, ftol=1e-8, max_nfev=max_nfev)
        except (ValueError, ForwardSolveError):
            # A start outside the chart or a shape the integrator refuses: this
            # candidate is scored as hopeless, the others decide.
            return None, np.inf
        costates.append(sol.x)
        total += 2.0 * float(sol.cost)
    return costates, total


def _starting_points(data, problem, misfit, normalization_index, normalization_value,
                     initial_weights, initial_costates, start_ratios):
    """Candidate starts ``(score, c, costates)``, best (smallest profiled misfit) first.

    Candidates: the given ``initial_weights`` (else the residual method on the
    spline reconstruction) and the grid of ``start_ratios``; each with every
    placement's costate fitted for its stiffnesses (from ``initial_costates``
    where given, else the residual method's costate for those stiffnesses).
    """
    c_res, recon = _residual_start(data, problem, normalization_index, normalization_value)
    first = c_res if initial_weights is None else np.array(initial_weights, float)
    first[normalization_index] = normalization_value
    cands = [first]
    free = [j for j in range(3) if j != normalization_index]
    for r1 in start_ratios:
        for r2 in start_ratios:
            c = np.full(3, float(normalization_value))
            c[free] = normalization_value * np.array([r1, r2])
            cands.append(c)
    out = []
    for k, c in enumerate(cands):
        if k == 0 and initial_costates is not None:
            costates, score = _profile(c, data, misfit, initial_costates)
            out.append((score, k, c, costates if costates is not None else initial_costates))
            continue
        # Two costate starts per placement: the residual method's, and its moment
        # with zero force.  The force is the reconstruction's least reliable
        # part (it comes from the derivative of the curvature, that is the third
        # of the smoothed positions), and a wrong one can lead the fit to
        # another equilibrium at the same placement; the misfit picks.
        costates, score = [], 0.0
        for i, o in enumerate(recon):
            a_res = costate_for(o, c)
            best = (np.inf, a_res)
            for a0 in (a_res, np.concatenate([a_res[:3], np.zeros(3)])):
                if not np.any(a0[[1, 2, 4, 5]] != 0):
                    continue                       # outside the chart
                got, sc = _profile(c, [data[i]], misfit, [a0])
                if got is not None and sc < best[0]:
                    best = (sc, got[0])
            score += best[0]
            costates.append(best[1])
        out.append((score, k, c, costates))
    out.sort(key=lambda t: (t[0], t[1]))
    return [(score, c, a) for score, _, c, a in out]


def fit_eiv(problem, observations, *, noise_levels=None, normalization_index: int = 1,
            normalization_value: float = 1.0, initial_weights=None, initial_costates=None,
            start_ratios=START_RATIOS, n_starts: int = 3,
            least_squares_options: dict | None = None,
            raise_on_failure: bool = True, profile: bool = False) -> IOCResult:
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
        A starting stiffness (default: the residual method on the spline
        reconstruction, :func:`~invoc.systems.rod.reconstruct`); it competes
        with the ``start_ratios`` grid (Notes).
    initial_costates : list of array_like (6,), optional
        Starting costates for ``initial_weights`` (default: the residual
        method's costate for each candidate stiffness).
    start_ratios : sequence of float
        Ratios ``c_j / c_fixed`` of the two free stiffnesses whose grid
        (``len(start_ratios)**2`` points) also supplies candidate starts;
        ``()`` for the given (or residual) start only.
    n_starts : int
        Joint fits run from the best ``n_starts`` candidates; the smallest
        misfit decides.
    least_squares_options : dict, optional
        Passed to :func:`scipy.optimize.least_squares` for the joint fits
        (method ``"lm"``; defaults ``xtol = ftol = gtol = 1e-12``,
        ``max_nfev = 200``).
    raise_on_failure : bool
    profile : bool
        Also compute the free stiffnesses' profile-likelihood intervals and
        identifiability flags (:func:`invoc.ioc.profile.profile_intervals`,
        95%) into ``extra["profile_intervals"]``: the honest uncertainty
        where the standard errors' linearization fails (one placement with
        frames at the ends only leaves the torsion undetermined).  Each
        profile point is a Levenberg-Marquardt re-fit with that stiffness
        held; default False.

    Returns
    -------
    IOCResult
        ``weights``, ``standard_errors`` (0 for the fixed stiffness),
        ``covariance``, ``goodness_of_fit`` (mean squared normalized residual:
        about 1 when the model explains the data), ``noise_levels``,
        ``extra["initial_costates"]`` and ``extra["costate_standard_errors"]``,
        ``extra["starts"]`` (each joint fit's start, final misfit and
        status) and, with ``profile``, ``extra["profile_intervals"]``.

    Notes
    -----
    The misfit is not convex in the stiffnesses: sparse noisy markers give
    the spline reconstruction (and so the residual method's start) a poor
    torsion stiffness, and Levenberg-Marquardt from there can end in a
    wrong local minimum or wander.  The start is therefore chosen by the
    data: every candidate stiffness (the given or residual one and the
    grid) is scored by the misfit with each placement's costate fitted for
    it (six unknowns per placement, a few evaluations), and the joint fit
    in ``(c, a_1..a_M)`` is run from the ``n_starts`` best.  The joint fit
    is Levenberg-Marquardt in the logarithms of the free stiffnesses,
    bounded to ratios within ``e^{+-5}``; from a scored start it converges
    in a few dozen evaluations, and ``max_nfev = 200`` is a guard.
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
    if isinstance(n_starts, bool) or not isinstance(n_starts, (int, np.integer)) or n_starts < 1:
        raise ValueError(f"n_starts must be a positive integer, got {n_starts!r}")
    start_ratios = tuple(float(r) for r in start_ratios)
    if any(not np.isfinite(r) or r <= 0 for r in start_ratios):
        raise ValueError(f"start_ratios must be positive and finite, got {start_ratios!r}")
    sig = _noise(noise_levels)
    M = len(data)
    if initial_weights is not None:
        initial_weights = problem.check_weights(initial_weights, "initial_weights")
    if initial_costates is not None:
        initial_costates = [np.asarray(a, float) for a in initial_costates]
        if len(initial_costates) != M or any(a.shape != (6,) for a in initial_costates):
            raise ValueError(f"initial_costates must be {M} 6-vectors")
    # Unknowns: log of the two free stiffnesses (positive without bounds, and
    # scale-free) and the costates; Levenberg-Marquardt (MINPACK).
    misfit = _Misfit(data, problem.steps)
    pos_rows, rot_rows = misfit.groups()
    opts = {"xtol": 1e-12, "ftol": 1e-12, "gtol": 1e-12, "max_nfev": 200}
    opts.update(least_squares_options or {})
    chart = _LogChart(misfit, normalization_index, normalization_value)

    def solve(c, costates):
        x0 = chart.x(np.concatenate([np.asarray(c, float)[:3], *costates]))
        x0[:2] = np.clip(x0[:2], -_LOG_RATIO, _LOG_RATIO)
        try:
            return least_squares(chart.residuals, x0, jac=chart.jacobian,
                                 method="lm", x_scale="jac", **opts)
        except ForwardSolveError as exc:        # a shape the integrator refuses
            return exc

    misfit.sigma = (1e-3, 1e-2) if sig is None else sig    # a first pass: relative weights
    cands = _starting_points(data, problem, misfit, normalization_index, normalization_value,
                             initial_weights, initial_costates, start_ratios)
    tried = []
    for score, c, costates in cands[:n_starts]:
        sol = solve(c, costates)
        ok = not isinstance(sol, Exception)
        tried.append({"weights": np.array(c), "profiled_misfit": score,
                      "misfit": 2.0 * float(sol.cost) if ok else np.inf,
                      "status": (sol.message if ok else f"failed: {sol}"),
                      "success": bool(ok and sol.success), "sol": sol if ok else None})
    finite = [t for t in tried if t["sol"] is not None]
    if not finite:
        raise IOCSolveError("rod errors-in-variables fit: every start failed: "
                            + "; ".join(t["status"] for t in tried))
    # The misfit decides; a converged fit beats an unconverged one of equal misfit.
    best = min(finite, key=lambda t: (t["misfit"], not t["success"]))
    sol = best["sol"]
    if sig is None:
        r = sol.fun
        dof = max(r.size - sol.x.size, 1) / r.size

        def group_sigma(mask, scale):
            if not mask.any():
                return scale
            return scale * float(np.sqrt(np.sum(r[mask] ** 2) / (mask.sum() * dof)))
        sig = (group_sigma(pos_rows, 1e-3), group_sigma(rot_rows, 1e-2))
        sig = tuple(max(v, 1e-14) for v in sig)
        estimated = True
        misfit.sigma = sig
        th = chart.theta(sol.x)
        sol = solve(th[:3], [th[3 + 6 * i: 9 + 6 * i] for i in range(M)])
        if isinstance(sol, Exception):
            raise IOCSolveError(f"rod errors-in-variables fit: the reweighted fit failed: {sol}")
    else:
        estimated = False
    success = bool(sol.success)
    message = f"least squares: {sol.message}"
    if np.any(np.abs(sol.x[:2]) >= _LOG_RATIO):
        success = False
        message += (f" (a stiffness ratio at the search bound e^+-{_LOG_RATIO:g}: no "
                    "interior minimum)")
    if not success and raise_on_failure:
        raise IOCSolveError(f"rod errors-in-variables fit did not converge: {message}")
    theta = chart.theta(sol.x)
    r, J = misfit._eval(theta)
    unc = constrained_least_squares_covariance(J, np.zeros((0, theta.size)),
                                               [normalization_index], range(theta.size))
    se = unc.standard_errors
    gof = float(np.mean(r ** 2))
    result = IOCResult(
        weights=theta[:3].copy(), method="eiv", success=success,
        message=message, normalization=f"c[{normalization_index}] = {normalization_value:g}",
        residual=gof, n_forward_solves=0, n_iterations=int(sol.nfev),
        elapsed=time.perf_counter() - start, basis_names=problem.basis_names,
        noise_levels={"position": sig[0], "orientation": sig[1]}, goodness_of_fit=gof,
        standard_errors=se[:3].copy(), covariance=unc.covariance[:3, :3].copy(),
        options={"noise_levels": noise_levels, "normalization_index": normalization_index,
                 "normalization_value": normalization_value, "start_ratios": start_ratios,
                 "n_starts": n_starts},
        extra={"initial_costates": [theta[3 + 6 * i: 9 + 6 * i].copy() for i in range(M)],
               "costate_standard_errors": [se[3 + 6 * i: 9 + 6 * i] for i in range(M)],
               "noise_estimated": estimated, "initial_weights": best["weights"],
               "starts": [{k: v for k, v in t.items() if k != "sol"} for t in tried],
               "standard_errors_message": unc.message, "n_measurements": int(r.size)})
    if profile:
        from ...ioc.profile import profile_intervals
        result.extra["profile_intervals"] = profile_intervals(problem, observations, result)
        result.elapsed = time.perf_counter() - start
    return result


#: Levenberg-Marquardt evaluations of one profile re-fit (from a neighbouring
#: profile point it converges in a few).
_PROFILE_NFEV = 40


class _RodProfiler:
    """The rod's misfit re-fitted with one stiffness held: :class:`invoc.ioc.profile.Profiler`.

    The other free stiffness (in its logarithm) and every placement's
    costate are re-fitted by Levenberg-Marquardt at the result's noise
    levels; the search range is the fit's, ratios within ``e^{+-5}``.
    """

    def __init__(self, problem, observations, result):
        obs = as_observations(observations, kinds=(RodMarkers, RodObservation), method="eiv")
        data = [_as_markers(o) for o in obs]
        index = int(result.options["normalization_index"])
        value = float(result.options["normalization_value"])
        costates = result.extra.get("initial_costates")
        if costates is None or len(costates) != len(data):
            raise ValueError(f"observations: {len(data)} placements, but the result has "
                             f"{0 if costates is None else len(costates)} costates; profile "
                             "the observations the result was fitted on")
        # A ranking-grade integration is exact enough here (200 sixth-order
        # steps agree with 1000 to 1e-11) and five times cheaper.
        rod_misfit = _Misfit(data, min(problem.steps, _SCORE_STEPS))
        rod_misfit.sigma = (result.noise_levels["position"], result.noise_levels["orientation"])
        self.chart = _LogChart(rod_misfit, index, value)
        theta = np.concatenate([result.weights] + [np.asarray(a, float) for a in costates])
        self.warm = self.chart.x(theta)
        r = rod_misfit._eval(theta)[0]
        self.s0 = float(r @ r)
        if not np.isclose(np.mean(r ** 2), result.goodness_of_fit, rtol=1e-6, atol=1e-12):
            raise ValueError(f"observations: the misfit at the result's solution is "
                             f"{np.mean(r ** 2):.6g}, not the fit's {result.goodness_of_fit:.6g}; "
                             "profile the observations the result was fitted on")
        self.weights = np.asarray(result.weights, float).copy()
        self.fixed = (index,)
        self.names = tuple(problem.basis_names)
        self.standard_errors = np.asarray(result.standard_errors, float)
        self.limits = np.array([[value * np.exp(-_LOG_RATIO), value * np.exp(_LOG_RATIO)]] * 3)

    def misfit(self, j, value, warm):
        pos = int(np.flatnonzero(self.chart.cfree == j)[0])
        held = float(np.log(value / self.chart.value))

        def x_of(z):
            return np.insert(z, pos, held)
        try:
            sol = least_squares(lambda z: self.chart.residuals(x_of(z)),
                                np.delete(np.asarray(warm, float), pos),
                                jac=lambda z: np.delete(self.chart.jacobian(x_of(z)), pos, axis=1),
                                method="lm", x_scale="jac", xtol=1e-10, ftol=1e-10, gtol=1e-10,
                                max_nfev=_PROFILE_NFEV)
        except (ForwardSolveError, ValueError):
            return np.inf, None
        return 2.0 * float(sol.cost) - self.s0, x_of(sol.x)


def eiv_profiler(problem, observations, result) -> _RodProfiler:
    """The profiler of :func:`invoc.ioc.profile.profile_intervals` for a rod :func:`fit_eiv` result."""
    return _RodProfiler(problem, observations, result)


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

