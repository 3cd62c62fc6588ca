"""Learning the flight task's cost (section 5.2.2) and what the data determine.

A 2 m translation along ``x`` barely moves the vehicle sideways or in yaw, so
the weights of the lateral and heading features (``(y-yg)^2, vy^2, phi^2,
p^2, u1^2`` and ``psi^2, r^2, u3^2``) are determined weakly or not at all by
a single maneuver: the residual's curvature along them is tiny.
:func:`identifiability_report` says which, weight by weight, from the
residual method's reduced form ``H = sum_i H_i`` (section 2.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...ioc.residual import IDENTIFIABILITY_RTOL, reduced_forms

__all__ = ["IdentifiabilityReport", "identifiability_report", "complete_weights", "fit_tied",
           "mocap_record", "fit_eiv_positions_yaw", "EIV_MESH"]


@dataclass
class IdentifiabilityReport:
    """How well observations determine each weight (normalization ``c[index] = 1``).

    Attributes
    ----------
    basis_names : tuple of str
    weights : (k,) ndarray
        The residual method's estimate.
    strength : (k,) ndarray
        Curvature of the residual along each weight's *relative* change,
        after the other weights adjust (``1 / (D H D)^{-1}_jj`` with
        ``D = diag(|c|)``), divided by the largest: 1 for the best
        determined weight, 0 for one in the null space; NaN for the
        normalized weight.
    status : tuple of str
        ``"fixed"`` (the normalization), ``"determined"``, ``"weak"``
        (strength below ``weak``) or ``"undetermined"`` (in the null space of
        ``H``).
    eigenvalues : (k-1,) ndarray
        Of the reduced ``H`` with the normalized weight removed.
    """

    basis_names: tuple
    weights: np.ndarray
    strength: np.ndarray
    status: tuple
    eigenvalues: np.ndarray

    def names(self, status: str) -> list[str]:
        return [n for n, s in zip(self.basis_names, self.status) if s == status]

    def markdown(self) -> str:
        rows = ["| feature | weight | strength | status |", "| --- | --- | --- | --- |"]
        for n, w, s, st in zip(self.basis_names, self.weights, self.strength, self.status):
            rows.append(f"| `{n}` | {w:.4g} | {s:.2g} | {st} |")
        return "\n".join(rows)


def identifiability_report(problem, observations, weights=None, *, index: int = 0,
                           weak: float = 1e-4, rtol: float = IDENTIFIABILITY_RTOL,
                           **residual_options) -> IdentifiabilityReport:
    """Which weights the observations determine, weakly, or not at all.

    Parameters
    ----------
    problem : OptimalControlProblem
    observations : list of Trajectory
        Full-state observations (e.g. flatness reconstructions).
    weights : (k,) array_like, optional
        The estimate to scale by; default the residual method's, computed here.
    index : int
        The normalized weight.
    weak : float
        Strength below which a weight is called weakly determined.
    rtol : float
        Relative eigenvalue of ``H`` below which a direction is undetermined.
    **residual_options
        Passed to :func:`invoc.ioc.residual.reduced_forms`.
    """
    red, _ = reduced_forms(problem, observations, **residual_options)
    H = sum(r.H for r in red)
    k = H.shape[0]
    keep = np.array([j for j in range(k) if j != index])
    Hrr = H[np.ix_(keep, keep)]
    lam, V = np.linalg.eigh(Hrr)
    scale = max(float(np.abs(np.linalg.eigvalsh(H)).max()), 1e-300)
    null = V[:, lam < rtol * scale]
    if weights is None:
        c = np.zeros(k)
        c[index] = 1.0
        # Minimum-norm minimizer of c^T H c with c[index] = 1.
        c[keep] = -np.linalg.pinv(Hrr, rcond=rtol) @ H[keep, index]
    else:
        c = np.asarray(weights, float).copy()
    in_null = np.linalg.norm(null, axis=1) > 1e-3 if null.size else np.zeros(k - 1, bool)
    strength = np.full(k, np.nan)
    det = ~in_null
    if np.any(det):
        D = np.abs(c[keep][det])
        D = np.where(D > 0, D, 1.0)
        Hs = (D[:, None] * Hrr[np.ix_(det, det)]) * D[None, :]
        curv = 1.0 / np.diag(np.linalg.pinv(Hs, rcond=1e-14))
        strength_det = np.clip(curv / curv.max(), 0.0, 1.0)
        s = np.zeros(k - 1)
        s[det] = strength_det
        strength[keep] = s
    status = []
    for j in range(k):
        if j == index:
            status.append("fixed")
            continue
        i = int(np.flatnonzero(keep == j)[0])
        status.append("undetermined" if in_null[i] else
                      "weak" if strength[j] < weak else "determined")
    return IdentifiabilityReport(tuple(problem.basis_names), c, strength, tuple(status), lam)


#: Feature pairs exchanged by the vehicle's symmetry about its vertical axis
#: (x <-> y, roll <-> pitch), by index in BASIS_NAMES.
SYMMETRIC_PAIRS = ((0, 1), (3, 4), (6, 7), (9, 10), (12, 13))


def complete_weights(weights, report: IdentifiabilityReport, *, floor: float = 1e-3):
    """Weights usable for forward solves where the data left some undetermined.

    An undetermined or weak weight takes its symmetric partner's value
    (:data:`SYMMETRIC_PAIRS`: the vehicle is the same along ``x`` and ``y``);
    one without a partner, or whose partner is not determined either, and any
    negative weight, is raised to ``floor`` times the median of the determined
    weights.  Returns ``(weights, notes)`` with a note per change.
    """
    c = np.asarray(weights, float).copy()
    ok = np.array([s in ("determined", "fixed") for s in report.status])
    partner = {}
    for a, b in SYMMETRIC_PAIRS:
        partner[a], partner[b] = b, a
    notes = []
    base = float(np.median(np.abs(c[ok & (c > 0)]))) if np.any(ok & (c > 0)) else 1.0
    for j in range(c.size):
        name = report.basis_names[j]
        if not ok[j] or c[j] <= 0:
            p = partner.get(j)
            if p is not None and ok[p] and c[p] > 0:
                notes.append(f"{name}: {report.status[j]} ({c[j]:.3g}), set to its symmetric "
                             f"partner {report.basis_names[p]} = {c[p]:.3g}")
                c[j] = c[p]
            else:
                notes.append(f"{name}: {report.status[j]} ({c[j]:.3g}), set to the floor "
                             f"{floor * base:.3g}")
                c[j] = floor * base
    return c, notes


#: The vehicle's symmetry about its vertical axis ties the weights of these
#: feature groups (x~y, vx~vy, roll~pitch, p~q, u1~u2): 11 free weights.
SYMMETRIC_GROUPS = ((0, 1), (2,), (3, 4), (5,), (6, 7), (8,), (9, 10), (11,), (12, 13), (14,),
                    (15,))


def fit_tied(problem, observations, groups=SYMMETRIC_GROUPS, *, index: int = 0,
             nonnegative: bool = False, **residual_options):
    """The residual method with weights tied in groups (``c = T theta``).

    Minimizes ``theta^T (T^T H T) theta`` with ``theta[group of index] = 1``
    (or over ``theta >= 0, sum theta = 1`` when ``nonnegative``), ``H`` the
    residual's reduced form.  Tying the weights the vehicle's symmetry makes
    equal removes the directions a planar maneuver cannot see.

    Returns
    -------
    weights : (k,) ndarray
        ``T theta``, scaled so that ``weights[index] = 1``.
    eigenvalues : ndarray
        Of ``T^T H T``.
    """
    red, _ = reduced_forms(problem, observations, **residual_options)
    H = sum(r.H for r in red)
    k = H.shape[0]
    T = np.zeros((k, len(groups)))
    for g, members in enumerate(groups):
        T[list(members), g] = 1.0
    if not np.allclose(T.sum(axis=1), 1.0):
        raise ValueError("groups must cover every weight exactly once")
    Ht = T.T @ H @ T
    g0 = int(np.flatnonzero(T[index])[0])
    if nonnegative:
        from ...ioc.normalize import factor_of, normalize_reduced_form
        theta = normalize_reduced_form(factor_of(Ht), "nonnegative").weights
    else:
        keep = [g for g in range(len(groups)) if g != g0]
        theta = np.zeros(len(groups))
        theta[g0] = 1.0
        theta[keep] = -np.linalg.pinv(Ht[np.ix_(keep, keep)], rcond=1e-12) @ Ht[keep, g0]
    c = T @ theta
    return c / c[index], np.linalg.eigvalsh(Ht)


#: Mesh of the errors-in-variables fit of one 3 s manoeuvre: sized to the
#: manoeuvre's bandwidth (10 intervals of degree 4, 40 collocation points per
#: state and costate; on an exactly optimal flight recorded at 50 Hz the
#: estimates lie within their standard errors of the truth), not to the 150
#: samples (the default ``samples / 4`` intervals of degree 6 makes an NLP of
#: about 7000 variables).
EIV_MESH = (10, 4)


def mocap_record(flight, x0, xf, *, rate: float = 50.0, margin: float = 0.5,
                 noise=None, rng: np.random.Generator | None = None):
    """Positions and yaw of ``flight`` sampled like a motion-capture system.

    ``flight`` (a Trajectory on ``[0, tf]``) is held at hover ``x0`` for
    ``margin`` seconds before and at ``xf`` after (a take starts and ends in
    hover); samples at ``rate`` Hz with Gaussian noise ``noise = (position m,
    yaw rad)`` (default :data:`~.demonstrations.MOCAP_NOISE`).  Returns the
    :class:`~invoc.Samples` of channels ``x1, x2, x3, x9`` on
    ``[-margin, tf + margin]``.
    """
    from ...observe.samples import Samples
    from .demonstrations import MOCAP_NOISE
    noise = MOCAP_NOISE if noise is None else noise
    rng = np.random.default_rng(0) if rng is None else rng
    t0, tf = float(flight.t[0]), float(flight.t[-1])
    t = np.arange(round((t0 - margin) * rate), round((tf + margin) * rate) + 1) / rate
    x = flight.state_at(np.clip(t, t0, tf))
    x = np.where(t[:, None] < t0, np.asarray(x0, float), x)
    x = np.where(t[:, None] > tf, np.asarray(xf, float), x)
    values = np.hstack([x[:, :3], x[:, 8:9]])
    values = values + rng.normal(size=values.shape) * np.array([noise[0]] * 3 + [noise[1]])
    return Samples(t, values, ("x1", "x2", "x3", "x9"))


def fit_eiv_positions_yaw(problem, record, *, horizon: float, noise=None, mesh=EIV_MESH,
                          ipopt_options: dict | None = None):
    """Errors-in-variables IOC on the positions and yaw of one record.

    The NLP starts from the flatness reconstruction of the whole record (its
    states and inputs; :func:`~.flatness.flat_trajectory`) and from unit
    weights with zero costates: the residual method's weights on a
    reconstruction are a poor start (the attitude and rate weights are
    weakly determined and come out negative), and the measured channels
    alone leave the thrust at zero, a free fall far from any flight.
    Unmeasured channels carry no misfit (their noise level is irrelevant).

    Returns the :class:`~invoc.IOCResult` (weights, ``standard_errors``) of
    :func:`invoc.ioc.eiv.fit_eiv` on the samples in ``[0, horizon]``.
    """
    from ...ioc.eiv import fit_eiv
    from ...observe.samples import Samples
    from .demonstrations import MOCAP_NOISE
    from .flatness import flat_trajectory
    noise = MOCAP_NOISE if noise is None else noise
    t, v = np.asarray(record.t, float), np.asarray(record.values, float)
    recon = flat_trajectory(t, v[:, :3], v[:, 3], noise=(noise[0],) * 3 + (noise[1],),
                            params=problem.quadrotor["params"], window=(0.0, horizon))
    sel = (t >= -1e-9) & (t <= horizon + 1e-9)
    maneuver = Samples(t[sel], v[sel], record.channels)
    levels = np.ones(problem.n_states + problem.n_inputs)
    levels[:3], levels[8] = noise[0], noise[1]
    return fit_eiv(problem, [maneuver], noise_levels=levels, intervals=mesh[0],
                   degree=mesh[1], initial_trajectories=[recon],
                   initial_weights=np.ones(problem.n_basis), initial_costates="zero",
                   ipopt_options=dict({"max_iter": 300}, **(ipopt_options or {})),
                   raise_on_failure=False)
