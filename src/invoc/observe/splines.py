"""Cubic smoothing splines: the smoothing behind :func:`invoc.observe.from_samples`.

The residual method needs every state and input as a continuous, twice
differentiable function of time (section 2.4.3).
:func:`invoc.observe.from_samples` (in :mod:`invoc.observe.samples`) builds
one from samples, channel by channel, with :func:`smooth_channels`:

``smoothing="auto"`` (default)
    The cubic smoothing spline of SciPy's :func:`scipy.interpolate.make_smoothing_spline`,
    which minimizes ``sum_i (y_i - s(t_i))^2 + lam * integral s''(t)^2 dt``,
    with ``lam`` chosen per channel by generalized cross-validation (GCV;
    Craven and Wahba 1979), or, when the channel's noise standard deviation
    is given (``noise_scale=``), by the unbiased risk estimate (UBRE, Mallows'
    C_p) that uses it.  Where the criterion's minimum is interpolation (the
    data look noise-free), the channel is interpolated as with
    ``smoothing=0``: the smoothing spline's natural ends (``s'' = 0``)
    would add an O(h^2) error there.
``smoothing=0``
    Exact interpolation by a not-a-knot cubic spline
    (:func:`scipy.interpolate.make_interp_spline`), fourth-order accurate in
    the sample period; for noise-free data.
``smoothing=lam`` (a positive float)
    The smoothing spline with that ``lam`` (units time^3, whatever the
    channel's units): ``lam`` weighs ``integral s''^2 dt`` against the plain
    sum of squared residuals.

Either way each channel is a cubic spline with knots at the sample times, C2
in time, with derivatives (``Trajectory.state_at(t, nu=1)``) available.

Why not SciPy's own GCV: ``make_smoothing_spline(lam=None)`` searches ``lam``
on the linear interval ``(0, N)`` whatever the time units, which misses the
optimum by orders of magnitude for fine or noise-free samples (``lam`` scales
with time^3).  The criterion here is minimized over ``log lam`` across the
whole range from interpolation to a straight line, and evaluated exactly in
O(N) per ``lam`` from the Reinsch form (Green and Silverman 1994, sec. 2.3 and
3.3) with the band of the inverse computed by the recursion of Hutchinson and
de Hoog (1985); SciPy then builds the spline for the chosen ``lam``.

References
----------
P. Craven, G. Wahba, "Smoothing noisy data with spline functions",
Numerische Mathematik 31, 1979.

P. J. Green, B. W. Silverman, *Nonparametric Regression and Generalized Linear
Models: A Roughness Penalty Approach*, Chapman & Hall, 1994.

M. F. Hutchinson, F. R. de Hoog, "Smoothing noisy data with spline functions",
Numerische Mathematik 47, 1985.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline, make_smoothing_spline
from scipy.linalg import cho_solve_banded, cholesky_banded

__all__ = ["smooth_channels", "smoothing_scores", "ChannelSplines",
           "MIN_SAMPLES_SMOOTHING", "MIN_SAMPLES_INTERPOLATION"]

#: Samples a smoothing spline needs (SciPy's ``make_smoothing_spline``).
MIN_SAMPLES_SMOOTHING = 5
#: Samples a not-a-knot cubic interpolant needs.
MIN_SAMPLES_INTERPOLATION = 4

# Range of the smoothing search, in time scaled by the mean sample spacing
# hbar (lam_scaled = lam / hbar^3).  The smoothing spline's bandwidth is about
# (lam_scaled)^(1/4) spacings: 1e-3 spacings is interpolation for any purpose,
# and a bandwidth of the whole record is a straight line.
_LOG_LAM_LO = np.log(1e-12)
_GRID_PER_DECADE = 4
_REFINE_POINTS = 25


class ChannelSplines:
    """Several scalar cubic splines evaluated together as one vector function.

    Parameters
    ----------
    pieces : list of (BSpline, array of int)
        Each BSpline (``axis=0``, values of shape ``(len(t), len(columns))``)
        supplies the output columns listed with it.
    dim : int
        Total number of output columns.

    Notes
    -----
    Calling ``spl(t, nu)`` returns an array ``(len(t), dim)``, the signature
    :class:`~invoc.Trajectory` expects of an interpolant.
    """

    def __init__(self, pieces: list[tuple[BSpline, np.ndarray]], dim: int):
        self.pieces = [(spl, np.asarray(cols, dtype=int)) for spl, cols in pieces]
        self.dim = int(dim)

    def __call__(self, t, nu: int = 0) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.empty((t.shape[0], self.dim))
        for spl, cols in self.pieces:
            out[:, cols] = np.asarray(spl(t, nu)).reshape(t.shape[0], -1)
        return out


# ---------------------------------------------------------------- criterion
class _Reinsch:
    """The banded matrices of a smoothing spline in Reinsch form on times ``s``.

    For values ``g`` at the knots and second derivatives ``gamma`` at the
    interior knots of a natural cubic spline, ``Q^T g = R gamma`` and
    ``integral g''^2 = gamma^T R gamma``.  The smoothing spline's residual
    is ``y - g = lam Q gamma`` with ``(R + lam Q^T Q) gamma = Q^T y``, and the
    trace of its hat matrix ``A`` satisfies
    ``N - tr A = lam tr((R + lam Q^T Q)^-1 Q^T Q)``; computing ``N - tr A``
    this way (rather than ``N`` minus ``tr A``) keeps its precision near
    interpolation, where GCV's denominator vanishes.
    """

    def __init__(self, s: np.ndarray):
        h = np.diff(s)
        self.N = s.shape[0]
        # Q (N, N-2): column j holds 1/h_j, -(1/h_j + 1/h_{j+1}), 1/h_{j+1} in rows j..j+2.
        self.q = np.stack([1.0 / h[:-1], -(1.0 / h[:-1] + 1.0 / h[1:]), 1.0 / h[1:]])
        self.r0 = (h[:-1] + h[1:]) / 3.0
        self.r1 = h[1:-1] / 6.0
        q0, q1, q2 = self.q
        # Bands of B = Q^T Q (pentadiagonal).
        self.b0 = q0 ** 2 + q1 ** 2 + q2 ** 2
        self.b1 = q1[:-1] * q0[1:] + q2[:-1] * q1[1:]
        self.b2 = q2[:-2] * q0[2:]

    def qt(self, y: np.ndarray) -> np.ndarray:
        q0, q1, q2 = self.q
        return q0[:, None] * y[:-2] + q1[:, None] * y[1:-1] + q2[:, None] * y[2:]

    def qmul(self, g: np.ndarray) -> np.ndarray:
        q0, q1, q2 = self.q
        out = np.zeros((self.N, g.shape[1]))
        out[:-2] += q0[:, None] * g
        out[1:-1] += q1[:, None] * g
        out[2:] += q2[:, None] * g
        return out

    def evaluate(self, lams: np.ndarray, Y: np.ndarray):
        """Residual sums of squares ``(L, c)`` and ``N - tr A`` ``(L,)`` for each lam."""
        M = self.N - 2
        L = lams.shape[0]
        chol = np.empty((L, 3, M))
        rss = np.empty((L, Y.shape[1]))
        qty = self.qt(Y)
        for a, lam in enumerate(lams):
            ab = np.zeros((3, M))
            ab[0] = self.r0 + lam * self.b0
            ab[1, :-1] = self.r1 + lam * self.b1
            ab[2, :-2] = lam * self.b2
            c = cholesky_banded(ab, lower=True)
            chol[a] = c
            gamma = cho_solve_banded((c, True), qty)
            rss[a] = np.sum((lam * self.qmul(gamma)) ** 2, axis=0)
        # Central bands of Z = M^-1 from M = L D L^T (Hutchinson and de Hoog):
        # Z_ij = delta_ij / d_i - sum_{k=i+1}^{i+2} L_ki Z_kj for j >= i, swept from
        # the last row up, vectorized over the L values of lam.
        d = chol[:, 0, :] ** 2
        l1 = np.zeros((L, M + 2))
        l2 = np.zeros((L, M + 2))
        l1[:, :M - 1] = chol[:, 1, :M - 1] / chol[:, 0, :M - 1]
        l2[:, :M - 2] = chol[:, 2, :M - 2] / chol[:, 0, :M - 2]
        z0 = np.zeros((M + 2, L))
        z1 = np.zeros((M + 2, L))
        z2 = np.zeros((M + 2, L))
        l1t, l2t, dinv = l1.T.copy(), l2.T.copy(), (1.0 / d).T.copy()
        for i in range(M - 1, -1, -1):
            a1, a2 = l1t[i], l2t[i]
            z2[i] = -a1 * z1[i + 1] - a2 * z0[i + 2]
            z1[i] = -a1 * z0[i + 1] - a2 * z1[i + 1]
            z0[i] = dinv[i] - a1 * z1[i] - a2 * z2[i]
        tr_zb = (self.b0 @ z0[:M] + 2.0 * (self.b1 @ z1[:M - 1])
                 + 2.0 * (self.b2 @ z2[:M - 2]))
        return rss, lams * tr_zb


def smoothing_scores(t, y, lam, noise_scale=None) -> dict[str, np.ndarray]:
    """Selection criteria of the cubic smoothing spline, for given ``lam``.

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing sample times, N >= 5.
    y : array_like, shape (N,) or (N, c)
        Samples, one column per channel.
    lam : array_like, shape (L,)
        Smoothing parameters (time^3 units, as in ``make_smoothing_spline``).
    noise_scale : float or array_like, shape (c,), optional
        Noise standard deviation per channel, for the UBRE score.

    Returns
    -------
    dict
        ``rss (L, c)``: residual sum of squares; ``dof_residual (L,)``:
        ``N - tr A`` (the hat matrix's trace subtracted from N);
        ``gcv (L, c)``: ``N rss / (N - tr A)^2``; ``ubre (L, c)`` (only with
        ``noise_scale``): ``rss / N - 2 sigma^2 (N - tr A) / N + sigma^2``.
    """
    t = np.asarray(t, dtype=float)
    Y = np.asarray(y, dtype=float)
    Y = Y[:, None] if Y.ndim == 1 else Y
    lam = np.atleast_1d(np.asarray(lam, dtype=float))
    hbar = (t[-1] - t[0]) / (t.shape[0] - 1)
    rss, dof = _Reinsch((t - t[0]) / hbar).evaluate(lam / hbar ** 3, Y)
    N = t.shape[0]
    out = {"rss": rss, "dof_residual": dof, "gcv": N * rss / dof[:, None] ** 2}
    if noise_scale is not None:
        s2 = np.broadcast_to(np.asarray(noise_scale, dtype=float) ** 2, (Y.shape[1],))
        out["ubre"] = rss / N - 2.0 * s2[None, :] * dof[:, None] / N + s2[None, :]
    return out


def _select_lam(t: np.ndarray, Y: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, dict]:
    """Minimize GCV (channels with ``sigma`` NaN) or UBRE (the others) over log lam."""
    N, c = Y.shape
    hbar = (t[-1] - t[0]) / (N - 1)
    reinsch = _Reinsch((t - t[0]) / hbar)
    s2 = np.where(np.isnan(sigma), 0.0, sigma) ** 2
    use_gcv = np.isnan(sigma)
    log_hi = 4.0 * np.log(N - 1.0)  # bandwidth of the whole record
    n_grid = int(np.ceil((log_hi - _LOG_LAM_LO) / np.log(10.0) * _GRID_PER_DECADE)) + 1
    step = (log_hi - _LOG_LAM_LO) / (n_grid - 1)

    def score(log_lams, Ysub, s2sub, gcv_sub):
        rss, dof = reinsch.evaluate(np.exp(log_lams), Ysub)
        gcv = N * rss / dof[:, None] ** 2
        ubre = rss / N - 2.0 * s2sub[None, :] * dof[:, None] / N + s2sub[None, :]
        return np.where(gcv_sub[None, :], gcv, ubre), dof

    grid = np.linspace(_LOG_LAM_LO, log_hi, n_grid)
    sc, _ = score(grid, Y, s2, use_gcv)
    best = np.argmin(sc, axis=0)
    # Refine each channel between its best grid point's neighbours, all in one sweep.
    fine = np.concatenate([np.linspace(grid[b] - step, grid[b] + step, _REFINE_POINTS)
                           for b in best])
    fine = np.clip(fine, _LOG_LAM_LO, log_hi)
    sc_fine, dof_fine = score(fine, Y, s2, use_gcv)
    log_lam = np.empty(c)
    dof = np.empty(c)
    for j in range(c):
        block = slice(j * _REFINE_POINTS, (j + 1) * _REFINE_POINTS)
        k = int(np.argmin(sc_fine[block, j]))
        log_lam[j] = fine[block][k]
        dof[j] = dof_fine[block][k]
    lam = np.exp(log_lam) * hbar ** 3
    info = {"dof_residual": dof, "at_interpolation": log_lam <= _LOG_LAM_LO + step,
            "at_straight_line": log_lam >= log_hi - step}
    return lam, info


# ---------------------------------------------------------------- smoothing
def _per_channel(value, count: int, arg: str) -> list:
    if isinstance(value, (str, int, float, np.integer, np.floating)) or value is None:
        return [value] * count
    if isinstance(value, Mapping):
        raise ValueError(f"{arg} must be a scalar or a sequence with one entry per "
                         "channel, not a mapping")
    try:
        items = list(value)
    except TypeError:
        raise ValueError(f"{arg} must be a scalar or a sequence, got "
                         f"{type(value).__name__}") from None
    if len(items) != count:
        raise ValueError(f"{arg} has {len(items)} entries, expected one per smoothed "
                         f"channel ({count})")
    return items


def smoothing_spec(value, count: int) -> list:
    """The ``smoothing=`` argument as one validated entry per channel (``"auto"`` or a float)."""
    spec = []
    for j, v in enumerate(_per_channel(value, count, "smoothing")):
        if isinstance(v, str):
            if v != "auto":
                raise ValueError(f"smoothing entries must be 'auto' or a number >= 0, got "
                                 f"{v!r} (channel {j})")
            spec.append("auto")
            continue
        if isinstance(v, bool) or v is None:
            raise ValueError(f"smoothing entries must be 'auto' or a number >= 0, got "
                             f"{v!r} (channel {j})")
        try:
            lam = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"smoothing entries must be 'auto' or a number >= 0, got "
                             f"{v!r} (channel {j})") from None
        if not (np.isfinite(lam) and lam >= 0):
            raise ValueError(f"smoothing must be >= 0 and finite, got {lam} (channel {j})")
        spec.append(lam)
    return spec


def _noise_spec(value, count: int) -> np.ndarray:
    if value is None:
        return np.full(count, np.nan)
    out = np.empty(count)
    for j, v in enumerate(_per_channel(value, count, "noise_scale")):
        if v is None:
            out[j] = np.nan
            continue
        try:
            s = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"noise_scale entries must be positive numbers or None, got "
                             f"{v!r} (channel {j})") from None
        if not (np.isfinite(s) and s > 0):
            raise ValueError(f"noise_scale must be positive and finite, got {s} "
                             f"(channel {j})")
        out[j] = s
    return out


def smooth_channels(t, y, smoothing="auto", noise_scale=None) -> tuple[ChannelSplines, dict]:
    """Fit one cubic spline per column of ``y``.

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing sample times.
    y : array_like, shape (N, c)
        Samples.
    smoothing : "auto", float >= 0, or sequence of those (length c)
        See the module docstring.
    noise_scale : float, or sequence of float or None (length c), optional
        Noise standard deviation per channel; where given, ``"auto"`` uses
        the UBRE criterion instead of GCV.

    Returns
    -------
    splines : ChannelSplines
        ``splines(t, nu) -> (len(t), c)``.
    info : dict
        Per channel: ``smoothing`` (the ``lam`` used, 0 for interpolation),
        ``criterion`` (``"gcv"``, ``"ubre"``, ``"given"``,
        ``"interpolation"``; ``"gcv: interpolation"`` where GCV chose
        interpolation, which is then done with not-a-knot ends),
        ``residual_rms`` (RMS of samples minus spline),
        ``noise_estimate`` (``sqrt(rss / (N - tr A))`` for smoothed channels,
        NaN for interpolated ones).
    """
    t = np.asarray(t, dtype=float)
    Y = np.asarray(y, dtype=float)
    Y = Y[:, None] if Y.ndim == 1 else Y
    N, c = Y.shape
    spec = smoothing_spec(smoothing, c)
    sigma = _noise_spec(noise_scale, c)
    need = (MIN_SAMPLES_INTERPOLATION if all(s == 0 for s in spec)
            else MIN_SAMPLES_SMOOTHING)
    if N < need:
        raise ValueError(f"{N} samples are too few for a cubic "
                         f"{'interpolating' if need == 4 else 'smoothing'} spline; "
                         f"at least {need} are needed")
    lam = np.zeros(c)
    criterion = []
    auto = [j for j, s in enumerate(spec) if s == "auto"]
    for j, s in enumerate(spec):
        if s == "auto":
            criterion.append("gcv" if np.isnan(sigma[j]) else "ubre")
        else:
            lam[j] = s
            criterion.append("interpolation" if s == 0 else "given")
    sel_info = {}
    interpolate = [s == 0 for s in spec]
    if auto:
        lam_auto, sel_info = _select_lam(t, Y[:, auto], sigma[auto])
        lam[auto] = lam_auto
        # Where the criterion picks interpolation the data look noise-free:
        # interpolate with not-a-knot ends rather than the smoothing spline's
        # natural ends, whose s'' = 0 would add an O(h^2) error there.
        for k, j in enumerate(auto):
            if sel_info["at_interpolation"][k]:
                interpolate[j] = True
                lam[j] = 0.0
                criterion[j] += ": interpolation"
    pieces = []
    interp_cols = np.array([j for j in range(c) if interpolate[j]], dtype=int)
    smooth_cols = np.array([j for j in range(c) if not interpolate[j]], dtype=int)
    if interp_cols.size:
        pieces.append((make_interp_spline(t, Y[:, interp_cols], k=3, axis=0), interp_cols))
    if smooth_cols.size:
        # All smoothing splines on the same times share their knots: fit each
        # channel with its own lam, then stack the coefficients into one BSpline.
        fits = [make_smoothing_spline(t, Y[:, j], lam=float(lam[j])) for j in smooth_cols]
        coef = np.column_stack([f.c for f in fits])
        pieces.append((BSpline(fits[0].t, coef, 3, axis=0), smooth_cols))
    splines = ChannelSplines(pieces, c)
    resid = Y - splines(t)
    rms = np.sqrt(np.mean(resid ** 2, axis=0))
    noise = np.full(c, np.nan)
    if smooth_cols.size:
        # N - tr A depends on lam only, one value per channel's lam.
        dof = smoothing_scores(t, Y[:, :1], lam[smooth_cols])["dof_residual"]
        noise[smooth_cols] = np.sqrt(np.sum(resid[:, smooth_cols] ** 2, axis=0) / dof)
    info = {"smoothing": lam, "criterion": criterion, "residual_rms": rms,
            "noise_estimate": noise}
    if sel_info:
        info["auto_channels"] = np.asarray(auto)
        info["at_interpolation"] = sel_info["at_interpolation"]
        info["at_straight_line"] = sel_info["at_straight_line"]
    return splines, info
