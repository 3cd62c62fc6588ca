"""Differential flatness of the quadrotor (section 5.2.1, eqs. 5.3-5.10).

The flat outputs ``y = (x, y, z, psi)`` and their derivatives determine the
full state and input: position and velocity are ``y[:3]`` and ``y'[:3]``; the
thrust direction is that of ``g e3 - a`` (``a`` the acceleration), so with
``n = g e3 - a``

* ``u4 = m |n|`` and the body ``z`` axis is ``R e3 = n / |n|`` (z down,
  thrust along ``-z`` of the body; eq. 5.4 writes the opposite vector);
* with ``n' = Rz(-psi) n / |n| = (sin th cos ph, -sin ph, cos th cos ph)``,
  the ZYX angles are ``phi = -asin(n'_y)``, ``theta = atan2(n'_x, n'_z)``
  (the construction 5.5-5.7 in closed form);
* the body rates come from the Euler rates, ``omega = S^{-1} etadot``
  (equivalent to 5.9-5.10), which need the jerk; the torques
  ``u_{1..3} = J omega' + omega x J omega`` need the snap and ``psi''``.

The derivative chain is built symbolically once (CasADi forward-mode
directional derivatives of the closed-form angles), so the reconstruction is
exact for given derivatives and vectorized along time.

From samples, each flat output is smoothed by a spline of degree 7 (the
fourth derivative of position is then still C2) or 5, fitted with FITPACK's
smoothing condition ``sum (y_i - s(t_i))^2 <= N sigma^2`` for a noise level
``sigma`` given or estimated from the data, or interpolating when the data are
noise-free.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np
from scipy.interpolate import make_interp_spline, make_splrep

from ..._validate import check_times
from ...trajectory import SolverStats, Trajectory
from .model import NOMINAL, QuadrotorParameters

__all__ = ["from_flat_outputs", "flat_trajectory", "FlatOutputSplines", "flat_map"]


@functools.lru_cache(maxsize=8)
def _flat_function(params: QuadrotorParameters) -> ca.Function:
    """``(a, j, s, psi, psid, psidd) -> (eta (3), omega (3), u (4))``, one sample."""
    m, g = params.mass, params.gravity
    J = ca.DM(params.J)
    a, j, s = ca.SX.sym("a", 3), ca.SX.sym("j", 3), ca.SX.sym("s", 3)
    psi, psid, psidd = ca.SX.sym("psi"), ca.SX.sym("psid"), ca.SX.sym("psidd")
    nvec = ca.vertcat(-a[0], -a[1], g - a[2])
    thrust = ca.norm_2(nvec)
    zb = nvec / thrust
    c, sn = ca.cos(psi), ca.sin(psi)
    zx, zy, zz = c * zb[0] + sn * zb[1], -sn * zb[0] + c * zb[1], zb[2]
    phi = -ca.asin(zy)
    theta = ca.atan2(zx, zz)
    eta = ca.vertcat(phi, theta, psi)
    Y, Yd, Ydd = ca.vertcat(a, psi), ca.vertcat(j, psid), ca.vertcat(s, psidd)
    etad = ca.jtimes(eta, Y, Yd)
    # omega = S^{-1} etadot for ZYX angles.
    omega = ca.vertcat(etad[0] - ca.sin(theta) * etad[2],
                       ca.cos(phi) * etad[1] + ca.sin(phi) * ca.cos(theta) * etad[2],
                       -ca.sin(phi) * etad[1] + ca.cos(phi) * ca.cos(theta) * etad[2])
    omegad = ca.jtimes(omega, ca.vertcat(Y, Yd), ca.vertcat(Yd, Ydd))
    torque = J * omegad + ca.cross(omega, J * omega)
    u = ca.vertcat(torque, m * thrust)
    return ca.Function("flat", [a, j, s, psi, psid, psidd], [eta, omega, u],
                       ["a", "j", "s", "psi", "psid", "psidd"], ["eta", "omega", "u"])


def flat_map(derivatives: np.ndarray, yaw_derivatives: np.ndarray,
             params: QuadrotorParameters = NOMINAL) -> tuple[np.ndarray, np.ndarray]:
    """State and input from derivatives of the flat outputs.

    Parameters
    ----------
    derivatives : array_like, shape (5, N, 3)
        Position and its first four time derivatives.
    yaw_derivatives : array_like, shape (3, N)
        Yaw and its first two derivatives.
    params : QuadrotorParameters

    Returns
    -------
    x : (N, 12), u : (N, 4)
    """
    d = np.asarray(derivatives, float)
    yd = np.asarray(yaw_derivatives, float)
    if d.ndim != 3 or d.shape[0] != 5 or d.shape[2] != 3:
        raise ValueError(f"derivatives must have shape (5, N, 3), got {d.shape}")
    N = d.shape[1]
    if yd.shape != (3, N):
        raise ValueError(f"yaw_derivatives must have shape (3, {N}), got {yd.shape}")
    fn = _flat_function(params).map(N)
    eta, omega, u = fn(d[2].T, d[3].T, d[4].T, yd[0][None], yd[1][None], yd[2][None])
    x = np.hstack([d[0], d[1], np.asarray(eta).T, np.asarray(omega).T])
    return x, np.asarray(u).T


def _noise_estimate(t: np.ndarray, y: np.ndarray) -> float:
    """Noise standard deviation from sixth differences (smooth signals cancel)."""
    from ...ioc.eiv import estimate_noise_levels
    return float(estimate_noise_levels(t, y[:, None])[0])


class FlatOutputSplines:
    """Smoothing splines of the flat outputs ``(x, y, z, psi)``.

    Parameters
    ----------
    t : (N,) increasing sample times
    position : (N, 3) positions, world frame (z down), m
    yaw : (N,) heading, rad (unwrapped here, so jumps of 2 pi are harmless)
    degree : {5, 7}
        Spline degree; 7 (default) keeps the snap, hence the torques, C2.
    noise : "auto", 0, float or (4,) sequence
        Noise standard deviation per flat output (x, y, z, psi): ``"auto"``
        estimates it from the data, ``0`` interpolates.
    """

    def __init__(self, t, position, yaw, *, degree: int = 7, noise="auto"):
        t = check_times(t, "t", min_samples=degree + 2)
        N = t.shape[0]
        position = np.asarray(position, float)
        yaw = np.asarray(yaw, float)
        if position.shape != (N, 3):
            raise ValueError(f"position must have shape ({N}, 3) like t, got {position.shape}")
        if yaw.shape != (N,):
            raise ValueError(f"yaw must have shape ({N},) like t, got {yaw.shape}")
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(yaw))):
            raise ValueError("position and yaw must be finite")
        if degree not in (5, 7):
            raise ValueError(f"degree must be 5 or 7 (fourth derivative needed), got {degree}")
        ys = np.column_stack([position, np.unwrap(yaw)])
        if isinstance(noise, str):
            if noise != "auto":
                raise ValueError(f"noise must be 'auto', a float or four floats, got {noise!r}")
            sig = np.array([_noise_estimate(t, ys[:, i]) for i in range(4)])
        else:
            sig = np.broadcast_to(np.asarray(noise, float), (4,)).copy()
            if np.any(~np.isfinite(sig)) or np.any(sig < 0):
                raise ValueError(f"noise must be nonnegative, got {noise}")
        self.noise = sig
        self.t, self.degree = t, degree
        self._splines = []
        for i in range(4):
            # FITPACK's smoothing bound; a noise level far below the signal's
            # resolution is interpolation (FITPACK's s = 0 is also exact).
            if sig[i] == 0.0:
                spl = make_interp_spline(t, ys[:, i], k=degree)
            else:
                spl = make_splrep(t, ys[:, i], k=degree, s=N * sig[i] ** 2)
            self._splines.append(spl)

    def __call__(self, tq, nu: int = 0) -> np.ndarray:
        """Flat outputs (or their ``nu``-th derivative) at ``tq``: (len(tq), 4)."""
        tq = np.atleast_1d(np.asarray(tq, float))
        return np.column_stack([s(tq, nu) for s in self._splines])

    def state_input(self, tq, params: QuadrotorParameters = NOMINAL):
        """``x (len(tq), 12), u (len(tq), 4)`` by the flatness map at ``tq``."""
        tq = np.atleast_1d(np.asarray(tq, float))
        d = np.stack([self(tq, nu)[:, :3] for nu in range(5)])
        yd = np.stack([self(tq, nu)[:, 3] for nu in range(3)])
        return flat_map(d, yd, params)


def from_flat_outputs(t, position, yaw, *, params: QuadrotorParameters = NOMINAL,
                      degree: int = 7, noise="auto") -> tuple[np.ndarray, np.ndarray]:
    """Full state and input from samples of the flat outputs (section 5.2.1).

    Parameters
    ----------
    t : array_like, shape (N,)
        Increasing sample times, s.
    position : array_like, shape (N, 3)
        Centre-of-mass positions in the world frame of eq. (A.6) (z down), m,
        as a motion-capture system records them.
    yaw : array_like, shape (N,)
        Heading ``psi``, rad.
    params : QuadrotorParameters
        The model whose thrust and torques are reconstructed.
    degree : {7, 5}
        Degree of the smoothing splines.
    noise : "auto", float or (4,) sequence
        Measurement noise standard deviation of ``(x, y, z, psi)``; ``"auto"``
        estimates it, ``0`` interpolates.

    Returns
    -------
    x : ndarray, shape (N, 12)
        States in A.9 order at ``t``.
    u : ndarray, shape (N, 4)
        Inputs in A.10 order at ``t``.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2, 101)
    >>> pos = np.column_stack([np.sin(t), 0 * t, 0 * t])
    >>> x, u = from_flat_outputs(t, pos, 0 * t, noise=0)
    >>> x.shape, u.shape
    ((101, 12), (101, 4))
    """
    spl = FlatOutputSplines(t, position, yaw, degree=degree, noise=noise)
    return spl.state_input(spl.t, params)


def flat_trajectory(t, position, yaw, *, params: QuadrotorParameters = NOMINAL,
                    degree: int = 7, noise="auto", window=None) -> Trajectory:
    """Like :func:`from_flat_outputs`, as a continuous :class:`~invoc.Trajectory`.

    Its ``state_at`` and ``input_at`` evaluate the flatness map of the
    smoothing splines at any time (``nu=1`` for the state is ``f(x, u)``,
    exact for a flat reconstruction); this is the observation the residual
    method takes.  ``window=(t0, tf)`` keeps the trajectory on that part of
    the record (samples outside it still shape the splines, so the
    reconstruction has no spline ends inside the window).
    """
    spl = FlatOutputSplines(t, position, yaw, degree=degree, noise=noise)
    from .model import dynamics

    def state(tq, nu=0):
        x, u = spl.state_input(tq, params)
        if nu == 0:
            return x
        if nu == 1:
            return dynamics(x, u, params)
        raise ValueError("a flat reconstruction offers the state and its first derivative")

    def inputs(tq, nu=0):
        if nu != 0:
            raise ValueError("a flat reconstruction offers the input values only")
        return spl.state_input(tq, params)[1]

    tt = spl.t
    if window is not None:
        a, b = (float(v) for v in window)
        inside = tt[(tt > a + 1e-9) & (tt < b - 1e-9)]
        if not (spl.t[0] <= a + 1e-9 and b - 1e-9 <= spl.t[-1] and b > a):
            raise ValueError(f"window {window} must lie within the samples' span "
                             f"[{spl.t[0]}, {spl.t[-1]}]")
        tt = np.r_[a, inside, b]
    x, u = spl.state_input(tt, params)
    stats = SolverStats(method="flatness", success=True, status="ok", iterations=None,
                        wall_time=0.0, objective=None,
                        extra={"degree": degree, "noise": spl.noise.tolist()})
    return Trajectory.from_interpolants(tt, x, u, None, state, inputs, None, stats=stats,
                                        quad_points=4, breaks=tt)
