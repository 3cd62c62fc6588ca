"""A lab-like synthetic steel cable (section 3.4): gravity, marker noise, sparse sampling.

The dissertation's hardware rod was a 33 cm steel cable clamped to a table
at one end and held by an industrial arm at the other, observed by motion
capture.  This module generates such data in simulation, with every source
of error the IOC model ignores switchable:

* **gravity**: the cable's weight, a distributed load the IOC model
  (eq. 3.2) leaves out.  With the weight the spatial force is no longer
  constant: ``F' = gamma e_up`` (dimensionless load
  ``gamma = rho A g L^3 / (E I)``), so the body force obeys
  ``f' = f x u + gamma R^T e_up`` while ``m' = m x u + f x e1`` is
  unchanged.  The loaded rod is solved by shooting to the same gripper
  placement as the unloaded one (Newton, the Jacobi matrix from the loaded
  rod's variational equations), and kept only if it is stable (same test);
* **noise**: Gaussian marker-position noise ``sigma_p`` (in rod lengths)
  and orientation noise ``sigma_R`` (radians, a random rotation vector);
* **sparsity**: ``n_markers`` markers and orientations at a few arc
  lengths (default the two ends and two interior points), instead of
  dense frames.

Defaults: ``c = (1 / (1 + nu), 1, 1)`` with ``nu = 0.3`` (eq. 3.11);
``gamma = 0.5`` (a 33 cm stranded steel cable of about 1.5 mm: the weight
``rho A g L^3`` against a bending stiffness well below the solid wire's);
``sigma_p = 1.5e-3`` (0.5 mm on 33 cm, motion capture), ``sigma_R = 0.02``
rad (about one degree); 12 markers; frames at 0, 1/3, 2/3, 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from ...errors import ForwardSolveError
from ._observe import RodMarkers, markers
from ._se3 import log_se3
from ._shape import (RodShape, buffered_call, check_costate, check_stiffness, is_stable,
                     solve_shape)

__all__ = ["CableSetup", "CABLE_STIFFNESS", "loaded_shape", "shoot_loaded", "cable_trial",
           "random_placement"]

NU_STEEL = 0.3
#: The ideal model's stiffnesses, eq. (3.11): torsion 1 / (1 + nu), bending 1.
CABLE_STIFFNESS = np.array([1.0 / (1.0 + NU_STEEL), 1.0, 1.0])


@dataclass(frozen=True)
class CableSetup:
    """What the synthetic lab does; switch a source of error off by zeroing it."""

    gravity: float = 0.5
    up: tuple = (0.0, 0.0, 1.0)
    sigma_p: float = 1.5e-3
    sigma_R: float = 0.02
    n_markers: int = 12
    frame_s: tuple = (0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0)
    dense: bool = False
    dense_samples: int = 101

    def label(self) -> str:
        return (f"gravity {self.gravity:g}, noise ({self.sigma_p:g}, {self.sigma_R:g}), "
                + ("dense" if self.dense else f"{self.n_markers} markers, "
                   f"{len(self.frame_s)} frames"))


@lru_cache(maxsize=2)
def _loaded_rhs(variational: bool):
    """The loaded rod's 18 ambient ODEs (and their variational equations in ``a``) compiled.

    State ``y = (m, f, R (row-major), p)``; with ``variational`` also
    ``S = dy / da`` (18 x 6, row-major), ``S' = (dF / dy) S``.
    """
    y = ca.SX.sym("y", 18)
    c = ca.SX.sym("c", 3)
    g = ca.SX.sym("g", 3)                     # gravity * e_up
    m, f, R, p = y[:3], y[3:6], ca.reshape(y[6:15], 3, 3).T, y[15:]
    u = m / c
    e1 = ca.DM([1.0, 0.0, 0.0])
    W = ca.vertcat(ca.horzcat(0, -u[2], u[1]), ca.horzcat(u[2], 0, -u[0]),
                   ca.horzcat(-u[1], u[0], 0))
    F = ca.vertcat(ca.cross(m, u) + ca.cross(f, e1), ca.cross(f, u) + ca.mtimes(R.T, g),
                   ca.reshape(ca.mtimes(R, W).T, 9, 1), R[:, 0])
    if not variational:
        return ca.Function("loaded_rod", [y, c, g], [F])
    S = ca.reshape(ca.SX.sym("S", 108), 6, 18).T
    dS = ca.mtimes(ca.jacobian(F, y), S)
    return ca.Function("loaded_rod_variational", [ca.vertcat(y, ca.reshape(S.T, 108, 1)), c, g],
                       [ca.vertcat(F, ca.reshape(dS.T, 108, 1))])


def _integrate_loaded(c, a, s, gravity, up, variational):
    call, (y_in, c_in, g_in) = buffered_call(_loaded_rhs(variational))
    c_in[:], g_in[:] = c, gravity * np.asarray(up, float)
    y0 = np.concatenate([a, np.eye(3).ravel(), np.zeros(3)])
    if variational:
        S0 = np.zeros((18, 6))
        S0[:6] = np.eye(6)
        y0 = np.concatenate([y0, S0.ravel()])

    def rhs(t, y):
        y_in[:] = y
        return call()
    sol = solve_ivp(rhs, (0.0, 1.0), y0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=s)
    if not sol.success:
        raise ForwardSolveError(f"loaded rod integration failed: {sol.message}")
    return sol.y.T


def loaded_shape(c, a, s, gravity: float, up=(0.0, 0.0, 1.0), *,
                 jacobi: bool = False) -> RodShape:
    """The rod under its own weight, from ``a = mu(0)``: 18 ambient ODEs by DOP853.

    ``R`` is integrated as 9 entries (not on the group); its drift from
    SO(3) at these tolerances is below 1e-11 and is recorded in
    ``stats["orthogonality_error"]``.  With ``jacobi`` the variational
    equations give the Jacobi matrix ``J = d(body log q) / da`` exactly
    (``omega = vee(R^T dR)``, ``v = R^T dp``), ``shape.jacobi: (N, 6, 6)``.
    The right-hand side is compiled by CasADi (its Jacobian symbolic).
    """
    c = check_stiffness(c)
    a = check_costate(a)
    s = np.asarray(s, float)
    Y = _integrate_loaded(c, a, s, gravity, up, jacobi)
    R = Y[:, 6:15].reshape(-1, 3, 3)
    orth = float(np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max())
    J = None
    if jacobi:
        S = Y[:, 18:].reshape(-1, 18, 6)
        dR = S[:, 6:15].reshape(-1, 3, 3, 6)
        RtdR = np.einsum("nki,nkjl->nijl", R, dR)            # R^T dR: skew, (N, 3, 3, 6)
        J = np.concatenate([np.stack([RtdR[:, 2, 1], RtdR[:, 0, 2], RtdR[:, 1, 0]], 1),
                            np.einsum("nki,nkl->nil", R, S[:, 15:18])], 1)
    return RodShape(s=s, R=R, p=Y[:, 15:18], u=Y[:, :3] / c, mu=Y[:, :6], c=c, a=a,
                    jacobi=J, stats={"orthogonality_error": orth, "gravity": gravity})


def _placement_error(shape, b):
    q = np.eye(4)
    q[:3, :3], q[:3, 3] = shape.R[-1], shape.p[-1]
    return log_se3(np.linalg.inv(q) @ b)[0]


def _fd_jacobi(c, a, s, gravity, up, eps=1e-6):
    """``d(body log q(s)) / da`` by central differences: (len(s), 6, 6).

    The slow twin of ``loaded_shape(..., jacobi=True)`` (tests hold the two together).
    """
    base = loaded_shape(c, a, s, gravity, up)
    q0inv = np.linalg.inv(_q(base))
    J = np.zeros((s.size, 6, 6))
    for j in range(6):
        d = np.zeros(6)
        d[j] = eps
        qp, qm = _q(loaded_shape(c, a + d, s, gravity, up)), _q(loaded_shape(c, a - d, s,
                                                                          gravity, up))
        J[:, :, j] = (log_se3(q0inv @ qp) - log_se3(q0inv @ qm)) / (2 * eps)
    return base, J


def _q(shape):
    q = np.zeros((shape.s.size, 4, 4))
    q[:, :3, :3], q[:, :3, 3], q[:, 3, 3] = shape.R, shape.p, 1.0
    return q


def shoot_loaded(c, b, a0, gravity: float, up=(0.0, 0.0, 1.0), *, tol: float = 1e-10,
                 max_iterations: int = 40) -> np.ndarray:
    """The initial costate of the loaded rod ending at ``b`` (Newton, exact Jacobi matrix)."""
    a = np.asarray(a0, float).copy()
    ends = np.array([0.0, 1.0])
    for _ in range(max_iterations):
        sh = loaded_shape(c, a, ends, gravity, up, jacobi=True)
        err = _placement_error(sh, b)
        if np.linalg.norm(err) < tol:
            return a
        step = np.linalg.solve(sh.jacobi[-1], err)
        lam = 1.0
        while lam > 1e-4:
            cand = a + lam * step
            if np.linalg.norm(_placement_error(loaded_shape(c, cand, ends, gravity, up), b)) \
                    < np.linalg.norm(err):
                a = cand
                break
            lam *= 0.5
        else:
            break
    raise ForwardSolveError(f"loaded rod shooting did not reach the placement (error "
                            f"{np.linalg.norm(err):.3g})")


def random_placement(rng: np.random.Generator, c=CABLE_STIFFNESS, *, box: float = 4.0,
                     max_tries: int = 200):
    """A stable unloaded equilibrium from ``a`` uniform in ``[-box, box]^6``: ``(a, shape)``."""
    for _ in range(max_tries):
        a = rng.uniform(-box, box, 6)
        try:
            shape = solve_shape(c, a, jacobi=True)
        except (ValueError, ForwardSolveError):
            continue
        if is_stable(shape):
            return a, shape
    raise RuntimeError(f"no stable equilibrium in {max_tries} draws")


@dataclass
class CableTrial:
    """One held cable: the truth, the markers, and what generated them."""

    a_ideal: np.ndarray         # the unloaded rod's costate at this placement
    b: np.ndarray               # gripper placement q(1)
    truth: RodShape             # the (loaded) cable, dense
    markers: RodMarkers
    setup: CableSetup
    extra: dict = field(default_factory=dict)


def cable_trial(rng: np.random.Generator, setup: CableSetup = CableSetup(), *,
                c=CABLE_STIFFNESS, box: float = 4.0, noise_rng=None) -> CableTrial:
    """A gripper placement, the cable held there, and its markers.

    The placement comes from a stable unloaded equilibrium (``rng``); the
    loaded cable is shot to the same placement and must be stable too; the
    noise is drawn from ``noise_rng`` (default ``rng``), so that the same
    placement can be observed with fresh noise.
    """
    noise_rng = rng if noise_rng is None else noise_rng
    for _ in range(50):
        a, shape = random_placement(rng, c, box=box)
        b = shape.b
        s = np.linspace(0.0, 1.0, 201)
        if setup.gravity == 0:
            truth = solve_shape(c, a, s)
            a_true = a
        else:
            try:
                a_true = shoot_loaded(c, b, a, setup.gravity, setup.up)
            except (ForwardSolveError, np.linalg.LinAlgError):
                continue
            truth = loaded_shape(c, a_true, s, setup.gravity, setup.up, jacobi=True)
            if not is_stable(truth):
                continue
        break
    else:
        raise RuntimeError("no stable loaded cable found in 50 placements")
    if setup.dense:
        ms = np.linspace(0.0, 1.0, setup.dense_samples)
        fs = ms
    else:
        ms = np.linspace(1.0 / setup.n_markers, 1.0, setup.n_markers)
        fs = np.asarray(setup.frame_s, float)
    sm = solve_shape(c, a_true, ms) if setup.gravity == 0 else \
        loaded_shape(c, a_true, np.union1d([0.0], ms), setup.gravity, setup.up)
    sf = solve_shape(c, a_true, np.union1d([0.0], fs)) if setup.gravity == 0 else \
        loaded_shape(c, a_true, np.union1d([0.0], fs), setup.gravity, setup.up)
    im = np.searchsorted(sm.s, ms)
    jf = np.searchsorted(sf.s, fs)
    pos = sm.p[im] + noise_rng.normal(size=(ms.size, 3)) * setup.sigma_p
    rots = sf.R[jf] @ Rotation.from_rotvec(noise_rng.normal(size=(fs.size, 3))
                                          * setup.sigma_R).as_matrix()
    # Rotation matrices from a loaded ambient integration drift by < 1e-11:
    # project them so that the data are exact rotations.
    rots = Rotation.from_matrix(rots).as_matrix()
    m = markers(ms, pos, {float(s): R for s, R in zip(fs, rots)})
    return CableTrial(a, b, truth, m, setup, {"a_loaded": a_true})
