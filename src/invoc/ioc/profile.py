"""Profile-likelihood intervals and an identifiability flag for errors-in-variables weights.

The standard errors of an errors-in-variables fit
(:attr:`IOCResult.standard_errors <invoc.ioc.result.IOCResult>`) come from
the curvature of the misfit at the solution: they are exact for a misfit
that is quadratic in the weights and meaningless where it is not, above all
where the data leave a weight undetermined and the fit slides along a
valley (a rod with frames at its ends only: the torsion stiffness).  The
profile likelihood does not linearize.  For weight ``j`` and a value ``v``,

.. math::

    S_j(v) = \\min_{\\theta:\\; c_j = v} \\sum_l r_l(\\theta)^2,

every other unknown ``theta`` (the other free weights, the trajectories and
costates, the rod's initial costates) re-fitted, the normalization kept,
``r`` the misfit normalized by the noise levels (unit variance per entry).

Threshold.  With Gaussian noise of the given (or estimated) standard
deviations the negative log-likelihood is ``S / 2`` plus a constant, so
Wilks' likelihood-ratio statistic for ``c_j = v`` is
``2 (NLL_j(v) - NLL_min) = S_j(v) - S_min``, asymptotically chi-square with
one degree of freedom.  The interval at ``level`` is therefore

.. math::

    \\{ v : S_j(v) - S_{\\min} \\le \\chi^2_{1}(\\text{level}) \\}

(3.84 at 95%: 1.92 in the negative-log-likelihood scale).  The generic
method's objective is the *mean* ``S / R`` over the ``R`` measured values;
its profile is multiplied by ``R`` first.  The noise levels are held at the
values the fit used, as its standard errors hold them; where they were
estimated (from the data before the fit, or from the rod fit's residuals
with ``S_min`` close to its degrees of freedom) the interval is conditional
on them, like the standard errors, and an F quantile ``F_{1,R-p}`` instead
of the chi-square would widen it by a factor ``1 + O(1/R)``.  For a misfit
quadratic in the weights the profile is exactly
``(v - c_j)^2 / se_j^2``, and the interval is the Gauss-Newton interval
``c_j -/+ z se_j``; comparing the two is the identifiability test below.

Search.  From the estimate outward on each side, on a grid whose steps grow
fourfold from the Gauss-Newton half-width (or a tenth of the weight's scale
where that is not finite), in the weight's logarithm where its range is
positive (the rod's stiffnesses), to the search limit (the method's bound
on the weight, 0 for a nonnegative one).  Each re-fit is warm-started from
the previous grid point (continuation along the profile); where that lands
outside the threshold it is repeated from the fit's own solution and the
lower misfit kept, since continuation can follow a branch of local minima
that ends.  A point inside the threshold beyond one outside is another part
of the confidence set (several minima along the weight): the interval is
the hull of the parts, and the weight is flagged (the scan past the first
crossing ends where the profile exceeds ``scan`` thresholds, 25 by
default).  The outermost crossing is
located by a regula falsi on ``sqrt(S_j - S_min)``, which is linear in
``v`` where the profile is quadratic; a crossing that closes on a step of
more than the threshold is a jump (the branch followed ends) and is
flagged too.  A profile still inside the threshold
at the search limit makes that side *unbounded*.  A re-fit that does not
converge gives an upper bound on ``S_j(v)``: it can hide a part of the set,
never add one; so can the grid, which can step over a part narrower than
its step (the steps grow fourfold: a minimum far from the estimate must be
wide to be seen).

References
----------
D. J. Venzon, S. H. Moolgavkar, "A method for computing
profile-likelihood-based confidence intervals", Applied Statistics 37(1),
1988.  A. Raue et al., "Structural and practical identifiability analysis
of partially observed dynamical models by exploiting the profile
likelihood", Bioinformatics 25(15), 2009 (the unbounded profile as the
sign of a practically non-identifiable parameter).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field

import numpy as np

__all__ = ["ProfileInterval", "profile_intervals", "WIDTH_TOLERANCE"]

#: A bounded profile interval wider than this many Gauss-Newton intervals
#: flags its weight as poorly determined (the curvature misstates it).
WIDTH_TOLERANCE = 2.0

#: Profiled misfit this far below the fit's (in units of the threshold) means
#: the fit was not the minimum along that weight.
_LOWER_TOLERANCE = 0.05


@dataclass
class ProfileInterval:
    """The profile-likelihood interval of one weight and what it says.

    Attributes
    ----------
    index : int
        The weight's position in ``weights``.
    name : str
        Its basis function's name.
    estimate : float
        The fitted weight.
    lower, upper : float
        The interval's ends; where the profile stays under the threshold up
        to the search limit, that limit (and ``lower_bounded`` or
        ``upper_bounded`` is False).
    lower_bounded, upper_bounded : bool
        Whether the data exclude the values beyond ``lower`` / ``upper``.
    gauss_newton : tuple of float
        The normal-approximation interval ``estimate -/+ z * standard_error``
        at the same level, for comparison.
    width_ratio : float
        Width of the profile interval over that of the Gauss-Newton one
        (``inf`` when unbounded or the standard error is not finite).
    status : str
        ``"determined"`` (bounded on both sides and at most
        :data:`WIDTH_TOLERANCE` times the Gauss-Newton width, or bounded
        where the standard error is not finite), ``"poorly determined"``
        (unbounded on a side, much wider than the Gauss-Newton interval, a
        confidence set of several parts, a profile that jumps, or one that
        found a lower misfit than the fit), or ``"fixed"`` (the normalized
        weight).
    points : ndarray, shape (P, 2)
        The profile evaluated: weight value and ``S_j(v) - S_min``, sorted by
        value (``inf`` where the re-fit failed).
    level : float
        The confidence level.
    threshold : float
        ``chi2_1(level)``, the bound on ``S_j(v) - S_min``.
    message : str
        Why a side is unbounded or a re-fit failed; empty otherwise.
    """

    index: int
    name: str
    estimate: float
    lower: float
    upper: float
    lower_bounded: bool
    upper_bounded: bool
    gauss_newton: tuple
    width_ratio: float
    status: str
    points: np.ndarray = field(repr=False)
    level: float = 0.95
    threshold: float = 3.841458820694124
    message: str = ""

    @property
    def determined(self) -> bool:
        """True when the status is ``"determined"``."""
        return self.status == "determined"


class Profiler:
    """The interface a method offers: its misfit re-fitted with one weight held.

    Attributes
    ----------
    weights : ndarray, shape (k,)
        The fit's weights.
    fixed : sequence of int
        Weights held by the normalization (not profiled).
    names : sequence of str
    standard_errors : ndarray, shape (k,)
    limits : ndarray, shape (k, 2)
        The search range of each weight (the method's bounds).
    warm : object
        The fit's solution, in the form :meth:`misfit` takes as a start.
    """

    weights: np.ndarray
    fixed: tuple
    names: tuple
    standard_errors: np.ndarray
    limits: np.ndarray
    warm: object

    def misfit(self, j: int, value: float, warm) -> tuple:
        """``(S_j(value) - S_min, solution)``, ``(inf, None)`` where the re-fit fails."""
        raise NotImplementedError


#: The generic method's profiler, named like a problem's ``ioc_profilers``
#: entries (looked up on use: :mod:`invoc.ioc.eiv` calls this module for its
#: ``profile=True``).
_EIV_PROFILER = "invoc.ioc.eiv:eiv_profiler"


def _load(entry: str):
    module, func = entry.split(":")
    return getattr(importlib.import_module(module), func)


def _profiler(problem, observations, result):
    """The method's :class:`Profiler` for ``result``."""
    custom = getattr(problem, "ioc_profilers", None)
    if custom is not None:
        return _load(custom["eiv"])(problem, observations, result)
    from ..discrete import DiscreteOptimalControlProblem
    if isinstance(problem, DiscreteOptimalControlProblem):
        raise ValueError("profile intervals are not available for the discrete-time "
                         "errors-in-variables method (fit_discrete_eiv)")
    return _load(_EIV_PROFILER)(problem, observations, result)


def profile_intervals(problem, observations, result, *, level: float = 0.95,
                      weights=None, limits=None, max_fits: int = 12,
                      rtol: float = 0.05, scan: float = 25.0) -> list[ProfileInterval]:
    """Profile-likelihood intervals of the weights of an errors-in-variables fit.

    Each profile point is a re-fit of every other unknown with the weight
    held, warm-started from its neighbour: a few to a few dozen re-fits per
    weight.  Also available as ``invoc.fit(..., method="eiv",
    profile=True)``, which stores the list in
    ``result.extra["profile_intervals"]``.

    Parameters
    ----------
    problem : OptimalControlProblem or RodProblem
        The problem ``result`` was fitted on.
    observations : Trajectory, Samples, RodMarkers, or a list of them
        The observations it was fitted on (checked: the misfit at the
        fitted solution must be the fit's).
    result : IOCResult
        A ``method="eiv"`` result.
    level : float
        Confidence level (default 0.95).
    weights : sequence of int, optional
        Which weights to profile (default: every one but the normalized
        one, which is reported with status ``"fixed"``).
    limits : array_like, shape (k, 2), optional
        Search range per weight; beyond it a side is reported unbounded.
        Default: the method's own range (the rod's stiffness ratios within
        ``e^{+-5}``; for the generic method ``c_j -/+ 100 max(|c_j|, |c_n|)``,
        clipped at 0 for ``nonnegative`` fits).
    max_fits : int
        Re-fits per side at most while searching outward; a side that has
        not left the threshold by then is reported unbounded (the message
        says so).
    rtol : float
        The crossing is located to ``rtol`` of the threshold's square root
        (5% of a Gauss-Newton half-width where the profile is quadratic).
    scan : float
        Go on past the first point outside the threshold, on the same
        coarse grid, while the profile stays below ``scan`` times the
        threshold (default 25, a rise of 96 at 95%; ``inf``: to the search
        limit): a misfit with several minima along the weight (a rod's
        torsion seen through end frames only: one per winding of the twist)
        has a confidence set of several parts, and the interval is then
        their hull, flagged.  0 stops at the first crossing (cheapest; a
        local answer).

    Returns
    -------
    list of ProfileInterval
        One per weight, in the order of ``weights``: ``lower``, ``upper``,
        whether each side is bounded, the Gauss-Newton interval beside it,
        the ``status`` flag (``"determined"`` / ``"poorly determined"`` /
        ``"fixed"``) and the profile points.

    Notes
    -----
    The interval is ``{v : S_j(v) - S_min <= chi2_1(level)}`` with ``S`` the
    sum of squared normalized residuals (the negative log-likelihood times 2
    for Gaussian noise at the fit's noise levels); the derivation, and why
    it equals the Gauss-Newton interval for a misfit quadratic in the
    weights, are in :mod:`invoc.ioc.profile`.  A weight is flagged
    ``"poorly determined"`` when its interval is unbounded on a side, more
    than :data:`WIDTH_TOLERANCE` times as wide as the Gauss-Newton
    interval, its confidence set has several parts, its profile jumps (the
    re-fits followed a branch of local minima to its end), or the profile
    found a misfit below the fit's (the fit was not the minimum along it).  Where the Gauss-Newton covariance is singular
    (NaN standard errors: some combination of weights is undetermined) a
    weight whose profile is bounded on both sides is still determined.

    Examples
    --------
    >>> r = invoc.fit(problem, samples, method="eiv", profile=True)   # doctest: +SKIP
    >>> [(p.name, p.lower, p.upper, p.status)
    ...  for p in r.extra["profile_intervals"]]                      # doctest: +SKIP
    """
    from scipy.stats import chi2, norm

    if result.method != "eiv":
        raise ValueError(f"profile intervals are computed for errors-in-variables fits "
                         f"(method='eiv'), got a {result.method!r} result")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    if isinstance(max_fits, bool) or not isinstance(max_fits, (int, np.integer)) or max_fits < 1:
        raise ValueError(f"max_fits must be a positive integer, got {max_fits!r}")
    if not 0 < rtol < 1:
        raise ValueError(f"rtol must be in (0, 1), got {rtol!r}")
    if not scan >= 0:
        raise ValueError(f"scan must be a nonnegative number (inf allowed), got {scan!r}")
    prof = _profiler(problem, observations, result)
    k = len(prof.weights)
    lim = np.array(prof.limits, float)
    if limits is not None:
        lim = np.asarray(limits, float)
        if lim.shape != (k, 2) or np.any(~(lim[:, 0] <= prof.weights))\
                or np.any(~(prof.weights <= lim[:, 1])):
            raise ValueError(f"limits must have shape ({k}, 2) and contain the estimates "
                             f"{prof.weights}, got {limits!r}")
    if weights is None:
        weights = range(k)
    weights = [int(j) for j in weights]
    for j in weights:
        if not 0 <= j < k:
            raise ValueError(f"weights must index the {k} weights, got {j}")
    q = float(chi2.ppf(level, 1))
    z = float(norm.ppf(0.5 + 0.5 * level))
    return [_interval(prof, j, lim[j], q, z, level, max_fits, rtol, scan) for j in weights]


def _interval(prof, j, lim, q, z, level, max_fits, rtol, scan) -> ProfileInterval:
    est = float(prof.weights[j])
    se = float(prof.standard_errors[j])
    gn = (est - z * se, est + z * se)
    name = str(prof.names[j]) if j < len(prof.names) else f"c{j + 1}"
    if j in set(prof.fixed):
        return ProfileInterval(j, name, est, est, est, True, True, (est, est), 1.0, "fixed",
                               np.array([[est, 0.0]]), level, q, "held by the normalization")
    finite_gn = bool(np.isfinite(se) and se > 0)
    # A weight whose range is positive is searched in its logarithm: the grid
    # then reaches from a Gauss-Newton half-width to the limits in a few steps.
    log = bool(lim[0] > 0 and est > 0)
    if log:
        h0 = z * se / est if finite_gn else 0.1
    else:
        scale = max(abs(est), float(np.max(np.abs(prof.weights))), 1e-12)
        h0 = z * se if finite_gn else 0.1 * scale
    search = _Search(prof, j, q, log)
    messages, ends = [], []
    for direction, limit in ((-1, lim[0]), (1, lim[1])):
        end, bounded, msg = search.side(est, direction, h0, float(limit), max_fits, rtol, scan)
        ends.append((end, bounded))
        if msg:
            messages.append(msg)
    (lower, lo_ok), (upper, hi_ok) = ends
    pts = np.array(search.points + [(est, 0.0)], float)
    pts = pts[np.argsort(pts[:, 0], kind="stable")]
    ratio = (upper - lower) / (gn[1] - gn[0]) if lo_ok and hi_ok and finite_gn else np.inf
    finite = pts[np.isfinite(pts[:, 1]), 1]
    below = float(finite.min()) if finite.size else 0.0
    if below < -_LOWER_TOLERANCE * q:
        messages.append(f"the profile reached a misfit {-below:.3g} below the fit's: the fit "
                        "is not the minimum along this weight")
    if search.jumps:
        messages.append("the profile jumps at " + ", ".join(f"{v:.6g}" for v in search.jumps)
                        + " (a branch of local minima ends there: the misfit has several "
                        "minima, and the re-fits may miss the lowest)")
    if not finite_gn:
        messages.append("the Gauss-Newton standard error is not finite: the profile alone "
                        "decides")
    # Without a finite standard error the profile alone decides.
    ok = lo_ok and hi_ok and (ratio <= WIDTH_TOLERANCE or not finite_gn) \
        and not below < -_LOWER_TOLERANCE * q and not search.gaps and not search.jumps
    return ProfileInterval(j, name, est, float(lower), float(upper), bool(lo_ok), bool(hi_ok),
                           gn, float(ratio), "determined" if ok else "poorly determined",
                           pts, level, q, "; ".join(messages))


class _Search:
    """The profile of one weight, evaluated on demand, in the search coordinate.

    The coordinate is the weight or, for a weight searched in its logarithm,
    ``log`` of it.  Every evaluation is recorded in :attr:`points` (weight,
    ``S_j - S_min``).
    """

    def __init__(self, prof, j, q, log):
        self.prof, self.j, self.q, self.log = prof, j, q, log
        self.points: list = []
        self.gaps: list = []
        self.jumps: list = []

    def value(self, u):
        return float(np.exp(u)) if self.log else float(u)

    def coord(self, v):
        return float(np.log(v)) if self.log else float(v)

    def refit(self, u, warm):
        """``(d, solution)`` at ``u`` from ``warm``; where that lands outside the
        threshold (or fails), also from the fit's solution, the lower kept."""
        v = self.value(u)
        d, sol = self.prof.misfit(self.j, v, warm)
        if not d <= self.q and warm is not self.prof.warm:
            d2, sol2 = self.prof.misfit(self.j, v, self.prof.warm)
            if d2 < d or not np.isfinite(d):
                d, sol = d2, sol2
        self.points.append((v, d))
        return d, sol

    def side(self, est, direction, h0, limit, max_fits, rtol, scan):
        """One side's end: ``(weight, bounded, message)``.

        Outward on a grid whose steps grow fourfold, to the limit or until
        the profile exceeds ``scan`` thresholds (a later point inside the
        threshold, beyond one outside, is another part of the confidence
        set: the interval is their hull).  Then the outermost crossing
        located by regula falsi.
        """
        side = "lower" if direction < 0 else "upper"
        ue, ul = self.coord(est), self.coord(limit)
        if direction * (ul - ue) <= 0:
            return est, False, f"the estimate is at the {side} search limit {limit:.6g}"
        inside, outside = (ue, 0.0, self.prof.warm), None
        warm, h, at_limit = self.prof.warm, h0, False
        gaps_before = len(self.gaps)
        for _ in range(max_fits):
            u = ue + direction * h
            at_limit = direction * (u - ul) >= 0
            if at_limit:
                u = ul
            d, sol = self.refit(u, warm)
            if d <= self.q:
                if outside is not None:
                    self.gaps.append((self.value(outside[0]), self.value(u)))
                inside, outside = (u, d, sol), None
            else:
                if outside is None:
                    outside = (u, d, sol)
                if not d <= scan * self.q:   # no further part this far up (or a failure)
                    break
            if sol is not None:
                warm = sol
            if at_limit:
                break
            h *= 4.0
        gap = ""
        if len(self.gaps) > gaps_before:     # found on this side
            lo, hi = self.gaps[-1]
            gap = (f"; the confidence set has another part on the {side} side (inside again "
                   f"at {hi:.6g} beyond {lo:.6g}: several minima along this weight), the "
                   "interval is the hull")
        if outside is None:
            if at_limit:
                return limit, False, (f"the profile stays within the threshold up to the "
                                      f"{side} search limit {limit:.6g}" + gap)
            return self.value(inside[0]), False, (
                f"the profile stays within the threshold on the {side} side after "
                f"{max_fits} re-fits (up to {self.value(inside[0]):.6g})" + gap)
        u, bounded = self._crossing(inside, outside, direction, max_fits, rtol)
        if not bounded:
            return self.value(u), False, (f"the {side} side's re-fits failed beyond "
                                          f"{self.value(u):.6g}" + gap)
        return self.value(u), True, gap[2:]

    def _crossing(self, a, b, direction, max_fits, rtol):
        """Regula falsi (Illinois) on ``sqrt(max(d, 0)) - sqrt(q)`` between an inside
        point ``a`` and an outside one ``b``: linear in the weight where the
        profile is quadratic, so one step usually suffices.  A failed re-fit
        (``b`` infinite) is bisected towards ``a``.  Returns ``(u, bounded)``."""
        sq = np.sqrt(self.q)

        def g(d):
            return np.sqrt(max(d, 0.0)) - sq if np.isfinite(d) else np.inf
        ga, gb = g(a[1]), g(b[1])
        if abs(gb) <= rtol * sq:      # a grid point already on the crossing
            return b[0], True
        if abs(ga) <= rtol * sq and a[1] > 0:
            return a[0], True
        last = 0
        xtol = 1e-2 * abs(b[0] - a[0])
        for _ in range(max_fits):
            if abs(b[0] - a[0]) <= xtol:
                break
            if np.isfinite(gb):
                u = b[0] - gb * (b[0] - a[0]) / (gb - ga)
                if not direction * (u - a[0]) > 0 or not direction * (b[0] - u) > 0:
                    u = 0.5 * (a[0] + b[0])
            else:
                u = 0.5 * (a[0] + b[0])
            start = a[2] if abs(u - a[0]) <= abs(b[0] - u) or b[2] is None else b[2]
            d, sol = self.refit(u, start)
            gu = g(d)
            if abs(gu) <= rtol * sq:
                return u, True
            if gu < 0:
                a, ga = (u, d, sol), gu
                if last == -1 and np.isfinite(gb):
                    gb *= 0.5
                last = -1
            else:
                b, gb = (u, d, sol), gu
                if last == 1:
                    ga *= 0.5
                last = 1
        if not np.isfinite(gb):
            return a[0], False
        if abs(b[0] - a[0]) <= xtol and b[1] - a[1] > self.q:
            # The profile rises by more than the threshold across a bracket
            # 1% of the grid step wide: a jump, where the branch of local
            # minima that the re-fits followed ends.
            self.jumps.append(self.value(0.5 * (a[0] + b[0])))
        # Out of re-fits (or at a jump): the interpolated crossing.
        return float(b[0] - gb * (b[0] - a[0]) / (gb - ga)), True
