"""Direct transcription of the residual problem of one observation (solver ``"direct"``).

The costate ``p(t)`` of the observation is a continuous piecewise polynomial
of degree ``d`` on a mesh ``b_0 < ... < b_Ni`` (by default the observation's
own sample times), in the Lagrange basis of the ``d + 1`` Gauss-Lobatto
points of each interval, neighbouring intervals sharing their end node.  The
squared residual of eq. (2.33),

.. math::

    J(c, p) = \\int \\|\\bar A c + \\bar B p + \\bar C \\dot p\\|^2
              + \\eta^2 (\\phi^T c + f^T p)^2 \\, dt

(the second term only for a free final time), is integrated by ``q``-point
Gauss-Legendre quadrature on each interval.  With the node values ``P``
stacked into one vector, ``J`` is the quadratic form

.. math::

    J = c^T H_{cc} c + 2 c^T G^T P + P^T K P,

where ``K`` is banded (bandwidth ``(d + 1) n - 1``) and symmetric positive
definite whenever the residual determines the costate.  Minimising over
``P`` gives ``P = -K^{-1} G c`` and the observation's reduced form

.. math::

    H_i = H_{cc} - G^T K^{-1} G,

computed by a banded Cholesky factorization (LAPACK ``pbtrf``).  Every block
is built for all intervals and quadrature nodes at once (NumPy broadcasting);
nothing loops over samples.  Transversality ``p_i(t_f) = 0`` removes the last
node's unknowns of the components it holds for (all of them for a free
terminal state; for a per-component terminal condition the last node's
unknowns are first reordered, kept before removed, which keeps ``K`` banded
because they couple only within the last interval's dense block).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.polynomial import legendre as npleg
from scipy.interpolate import PPoly
from numpy.linalg import LinAlgError
from scipy.linalg import cho_solve_banded, cholesky_banded
from scipy.linalg.lapack import dgeqrf

from ._residual_blocks import BlockEvaluator
from .normalize import factor_of

__all__ = ["DirectReduction", "reduce_direct", "reference_tables", "PIVOT_RTOL"]

#: A Cholesky pivot of the costate block below this fraction of its largest
#: diagonal entry means the residual does not determine the costate.  On
#: well-posed observations the ratio stays above 1e-9 even for 1e5 samples
#: (the diagonal grows like the squared inverse sample spacing).
PIVOT_RTOL = 1e-13


def _gauss_lobatto(d: int) -> np.ndarray:
    """The ``d + 1`` Gauss-Lobatto-Legendre points on [-1, 1]."""
    if d == 1:
        return np.array([-1.0, 1.0])
    inner = npleg.Legendre.basis(d).deriv().roots()
    return np.concatenate([[-1.0], np.sort(inner.real), [1.0]])


@lru_cache(maxsize=32)
def reference_tables(d: int, q: int):
    """Lagrange basis through the Lobatto points, at the Gauss points of [-1, 1].

    Returns
    -------
    xi : ndarray, shape (q,)
        Gauss-Legendre points.
    wq : ndarray, shape (q,)
        Their weights.
    lob : ndarray, shape (d + 1,)
        Gauss-Lobatto points (the costate's nodes).
    L, D : ndarray, shape (q, d + 1)
        Basis values and derivatives (in the reference variable) at ``xi``.
    """
    xi, wq = npleg.leggauss(q)
    lob = _gauss_lobatto(d)
    # Barycentric-free construction is fine at these small degrees: each basis
    # polynomial from its roots, evaluated and differentiated exactly.
    L = np.empty((q, d + 1))
    D = np.empty((q, d + 1))
    for a in range(d + 1):
        others = np.delete(lob, a)
        poly = np.polynomial.Polynomial.fromroots(others)
        poly = poly / poly(lob[a])
        L[:, a] = poly(xi)
        D[:, a] = poly.deriv()(xi)
    for a in (xi, wq, lob, L, D):
        a.setflags(write=False)  # cached: shared by every call
    return xi, wq, lob, L, D


@lru_cache(maxsize=16)
def _monomial_map(d: int) -> np.ndarray:
    """Node values at the Lobatto points -> monomial coefficients on [0, 1].

    Row j of the result gives the coefficient of ``sigma^(d - j)``.
    """
    sigma = 0.5 * (_gauss_lobatto(d) + 1.0)
    out = np.linalg.inv(np.vander(sigma, d + 1))
    out.setflags(write=False)
    return out


@dataclass
class DirectReduction:
    """The reduced form of one observation and what it takes to recover its costate.

    Attributes
    ----------
    R : ndarray, shape (k, k)
        Upper triangular factor of ``H_i = R^T R``: the minimum over the
        costate of the squared residual is ``c^T H_i c = |R c|^2``.
    costate_map : ndarray, shape (n_nodes, n, k)
        Costate node values per unit weight: ``P = costate_map @ c``.
    breaks : ndarray, shape (Ni + 1,)
        Mesh of the costate polynomials.
    degree : int
    """

    R: np.ndarray
    costate_map: np.ndarray
    breaks: np.ndarray
    degree: int

    @property
    def H(self) -> np.ndarray:
        """``H_i = R^T R``, shape (k, k)."""
        return self.R.T @ self.R

    def costate_interpolant(self, weights: np.ndarray) -> PPoly:
        """The costate for ``weights`` as a piecewise polynomial (axis 0 = time)."""
        d = self.degree
        P = self.costate_map @ weights                       # (n_nodes, n)
        vals = np.lib.stride_tricks.sliding_window_view(P, d + 1, axis=0)[::d]  # (Ni, n, d+1)
        # Monomial coefficients in sigma = (t - b_i) / h_i on [0, 1] from one
        # shared inverse Vandermonde matrix, then rescaled to powers of t - b_i
        # (highest power first, as PPoly wants).
        h = np.diff(self.breaks)
        coef = np.einsum("ja,ina->jin", _monomial_map(d), vals)       # (d+1, Ni, n)
        coef /= h[None, :, None] ** np.arange(d, -1, -1)[:, None, None]
        return PPoly(coef, self.breaks)


def _assemble_banded(Kb: np.ndarray, step: int, size: int) -> np.ndarray:
    """Sum overlapping symmetric blocks into LAPACK upper banded storage.

    Block ``i`` (``Kb[i]``, shape ``(blk, blk)``) sits at rows and columns
    ``i * step .. i * step + blk - 1`` of a ``size x size`` matrix; the result
    ``ab`` has ``ab[blk - 1 + r - c, c] = K[r, c]`` for ``r <= c``.
    """
    Ni, blk, _ = Kb.shape
    u = blk - 1
    ab = np.zeros((blk, size))
    rs = ab.strides[1]
    for parity in (0, 1):
        cnt = len(range(parity, Ni, 2))
        if cnt == 0:
            continue
        sub = Kb[parity::2]
        for delta in range(blk):
            # Diagonal ``delta`` of each block goes to row u - delta, columns
            # i*step + delta ...; blocks of one parity never overlap
            # (2 * step >= blk), so a strided view adds each entry once.
            row = ab[u - delta]
            view = np.lib.stride_tricks.as_strided(
                row[parity * step + delta:], shape=(cnt, blk - delta),
                strides=(2 * step * rs, rs), writeable=True)
            view += np.diagonal(sub, offset=delta, axis1=1, axis2=2)
    return ab


def _permute_tail(ab: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Reorder the trailing ``blk`` unknowns of an upper banded matrix.

    ``ab`` is LAPACK upper banded storage with ``blk`` rows (bandwidth
    ``blk - 1``); ``local`` the new order of the last ``blk`` unknowns.  The
    trailing ``blk x blk`` block is dense and nothing before it couples to
    the unknowns that move, so the result has the same bandwidth.
    """
    blk, size = ab.shape
    u = blk - 1
    r, c = np.triu_indices(blk)
    dense = np.zeros((blk, blk))
    dense[r, c] = ab[u + r - c, size - blk + c]
    dense = dense + np.triu(dense, 1).T
    dense = dense[np.ix_(local, local)]
    out = ab.copy()
    out[u + r - c, size - blk + c] = dense[r, c]
    return out


def _triangular_factor(rows: np.ndarray, k: int) -> np.ndarray:
    """``R`` (k x k, upper triangular) with ``R^T R = rows^T rows``."""
    if rows.shape[0] < k:
        rows = np.vstack([rows, np.zeros((k - rows.shape[0], k))])
    # LAPACK's dgeqrf directly: numpy.linalg.qr(mode="r") spends four times
    # as long on the tall, narrow matrices met here (32000 x 8 for LQR 5x3).
    qr, _, _, info = dgeqrf(rows)
    if info != 0:  # pragma: no cover - only for invalid arguments
        raise ValueError(f"dgeqrf failed with info={info}")
    return np.triu(qr[:k, :k])


def _assemble_vector(Vb: np.ndarray, step: int, size: int) -> np.ndarray:
    """Sum overlapping row blocks ``Vb[i]`` (``(blk, k)``, at row ``i * step``)."""
    Ni, blk, k = Vb.shape
    V = np.zeros((size, k))
    for parity in (0, 1):
        cnt = len(range(parity, Ni, 2))
        if cnt == 0:
            continue
        # Within one parity no two blocks share a row: += adds each once.
        view = np.lib.stride_tricks.as_strided(
            V[parity * step:], shape=(cnt, blk, k),
            strides=(2 * step * V.strides[0], V.strides[0], V.strides[1]), writeable=True)
        view += Vb[parity::2]
    return V


def reduce_direct(evaluator: BlockEvaluator, obs, breaks: np.ndarray, degree: int,
                  points: int, transversality: bool, hamiltonian_weight: float | None,
                  form: str = "residual", refinements: int = 1) -> DirectReduction:
    """Eliminate one observation's costate; see the module docstring.

    Parameters
    ----------
    evaluator : BlockEvaluator
    obs : Trajectory
        The observation (its interpolants are evaluated at the quadrature nodes).
    breaks : ndarray, shape (Ni + 1,)
        Mesh of the costate polynomials, covering ``[obs.t0, obs.tf]``.
    degree : int
        Costate polynomial degree ``d >= 1``.
    points : int
        Gauss-Legendre points per interval ``q``.
    transversality : bool or ndarray of bool, shape (n,)
        Impose ``p(t_f) = 0`` (all components), or ``p_i(t_f) = 0`` where
        the mask is True.
    hamiltonian_weight : float or None
        ``eta`` of the free-final-time row; None leaves the row out.
    form : {"residual", "schur"}
        How ``H_i`` is evaluated once the costate map is known: as the
        quadrature of the squared residual of each unit weight vector
        (default; accurate to second order in the costate's rounding
        errors), or by the Schur complement ``H_cc - G^T K^{-1} G``.
    refinements : int
        Correction steps of the costate map by the corrected semi-normal
        equations (default 1).

    Raises
    ------
    numpy.linalg.LinAlgError
        ``K`` is not positive definite: the residual does not determine the
        costate of this observation.
    ValueError
        The blocks are not finite along the observation (message without the
        observation index, which the caller adds).
    """
    n, k = evaluator.n, evaluator.k
    d, q = degree, points
    Ni = breaks.shape[0] - 1
    xi, wq, _, L, D = reference_tables(d, q)
    half = 0.5 * np.diff(breaks)                             # (Ni,)
    tq = ((breaks[:-1] + half)[:, None] + half[:, None] * xi[None, :]).ravel()
    W = (half[:, None] * wq[None, :])                        # (Ni, q)
    s = 1.0 / half                                           # d(xi)/dt

    abar, bbar, phi, f = evaluator(tq, obs.state_at(tq), obs.input_at(tq),
                                   hamiltonian=hamiltonian_weight is not None)
    for name, arr in (("dphi/dx, dphi/du", abar), ("df/dx, df/du", bbar)):
        if arr.strides[0] == 0:           # a constant block, broadcast
            arr = arr[:1]
        bad = ~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1)
        if bad.any():
            raise ValueError(f"{name} is not finite at t = {tq[np.argmax(bad)]:.6g}")

    P = tq.shape[0]
    Wf = W.ravel()                                           # (P,)
    Ws = Wf * np.repeat(s, q)                                # quadrature weight x d(xi)/dt
    bbar_t = bbar.transpose(0, 2, 1)
    BtB = np.matmul(bbar_t, bbar)                            # (P, n, n)
    BtA = np.matmul(bbar_t, abar)                            # (P, n, k)
    if hamiltonian_weight is not None:
        if not (np.isfinite(phi).all() and np.isfinite(f).all()):
            raise ValueError("phi or f is not finite along the observation")
        eta2 = float(hamiltonian_weight) ** 2
        BtB += eta2 * f[:, :, None] * f[:, None, :]
        BtA += eta2 * f[:, :, None] * phi[:, None, :]
    E = bbar[:, :n, :]                                       # Cbar^T Bbar = fx^T, (P, n, n)
    Ax = abar[:, :n, :]                                      # Cbar^T Abar = phix^T, (P, n, k)

    # K blocks per interval, indices (i, a, b, x, y): the integral of
    # M_a^T M_b with M_a = L_a Bbar + s D_a Cbar (see the module docstring).
    nn = n * n
    d1 = d + 1
    LL = (L[:, :, None] * L[:, None, :]).reshape(q, -1)      # (q, (d+1)^2)
    LD = (L[:, :, None] * D[:, None, :]).reshape(q, -1)
    X1 = (Wf[:, None, None] * BtB).reshape(Ni, q, nn)
    X2 = (Ws[:, None, None] * E.transpose(0, 2, 1)).reshape(Ni, q, nn)
    K = (LL.T @ X1).reshape(Ni, d1, d1, n, n)
    T2 = (LD.T @ X2).reshape(Ni, d1, d1, n, n)               # L_a D_b E^T
    K += T2
    K += T2.transpose(0, 2, 1, 4, 3)                         # D_a L_b E
    DD = D.T @ (wq[:, None] * D)                             # (d+1, d+1)
    diag = np.arange(n)
    # The pdot^T pdot term is a multiple of the identity in (x, y).
    K[:, :, :, diag, diag] += ((s * s * half)[:, None, None] * DD[None])[..., None]
    blk = d1 * n
    Kb = K.transpose(0, 1, 3, 2, 4).reshape(Ni, blk, blk)

    # G blocks: (Ni, (d+1) n, k).
    Y1 = (Wf[:, None, None] * BtA).reshape(Ni, q, n * k)
    Y2 = (Ws[:, None, None] * Ax).reshape(Ni, q, n * k)
    Gb = (L.T @ Y1 + D.T @ Y2).reshape(Ni, blk, k)
    del P

    # Assemble: interval i's unknowns are rows i*d*n .. i*d*n + blk - 1, and
    # neighbouring intervals share n of them.
    n_nodes = Ni * d + 1
    Nn = n_nodes * n
    ab = _assemble_banded(Kb, d * n, Nn)
    G = _assemble_vector(Gb, d * n, Nn)

    mask = np.broadcast_to(np.asarray(transversality, bool), (n,))
    perm = None
    if mask.any() and not mask.all():
        # Kept last-node unknowns first, removed ones last.
        perm = np.arange(Nn)
        perm[Nn - n:] = Nn - n + np.concatenate([np.flatnonzero(~mask), np.flatnonzero(mask)])
        ab = _permute_tail(ab, perm[Nn - blk:] - (Nn - blk))
        G = G[perm]
    nfree = Nn - int(mask.sum())
    cb = cholesky_banded(ab[:, :nfree], lower=False, check_finite=False)
    # An exactly singular K (a costate direction the residual leaves free) can
    # survive the factorization with a rounding-size pivot instead of failing.
    pivots = cb[-1] ** 2
    if pivots.min() <= PIVOT_RTOL * ab[-1, :nfree].max():
        raise LinAlgError(f"pivot {pivots.min():.3e} of the costate block at unknown "
                          f"{int(np.argmin(pivots))} (node {int(np.argmin(pivots)) // n}) is "
                          "at rounding level")
    Y = cho_solve_banded((cb, False), G[:nfree], check_finite=False)
    kept = np.arange(nfree) if perm is None else perm[:nfree]
    cmap = np.zeros((Nn, k))
    cmap[kept] = -Y
    sqw = np.sqrt(Wf)[:, None, None]
    idx = np.arange(Ni)[:, None] * d + np.arange(d1)[None, :]

    def residuals(cm):
        # The residual at every quadrature node for each unit weight vector
        # (columns k), the costate being cm @ e.
        nodes = cm.reshape(n_nodes, n * k)[idx]              # (Ni, d+1, n*k), a copy
        pq = (L @ nodes).reshape(Ni * q, n, k)               # p at the Gauss points
        dpq = ((D @ nodes) * s[:, None, None]).reshape(Ni * q, n, k)
        r = abar + np.matmul(bbar, pq)                       # (P, n+m, k)
        r[:, :n, :] += dpq
        rh = None
        if hamiltonian_weight is not None:
            rh = phi + np.einsum("pn,pnk->pk", f, pq)
        return r, rh

    r, rh = residuals(cmap)
    for _ in range(refinements):
        # Corrected semi-normal equations (Bjorck): the gradient of the
        # squared residual in P, from the residual itself rather than from
        # K and G, drives one correction solve with the same factor.  This
        # recovers the accuracy that forming K = A^T A loses.
        U1 = np.matmul(bbar_t, r)                            # (P, n, k)
        if rh is not None:
            U1 += eta2 * f[:, :, None] * rh[:, None, :]
        V1 = (Wf[:, None, None] * U1).reshape(Ni, q, n * k)
        V2 = (Ws[:, None, None] * r[:, :n, :]).reshape(Ni, q, n * k)
        grad = _assemble_vector((L.T @ V1 + D.T @ V2).reshape(Ni, blk, k), d * n, Nn)
        cmap[kept] -= cho_solve_banded((cb, False), grad[kept], check_finite=False)
        r, rh = residuals(cmap)
    cmap = cmap.reshape(n_nodes, n, k)
    if form == "schur":
        Hcc = abar.reshape(-1, k).T @ (abar * Wf[:, None, None]).reshape(-1, k)
        if hamiltonian_weight is not None:
            Hcc += eta2 * (phi.T @ (Wf[:, None] * phi))
        H = Hcc - G[:nfree].T @ (-cmap.reshape(Nn, k)[kept])
        R = factor_of(0.5 * (H + H.T))
    else:
        # H = sum_j w_j r_j^T r_j = R^T R.  J(c, P) is stationary in P at the
        # computed minimizer, so errors in P enter H only to second order,
        # while the Schur formula Hcc - G^T K^-1 G subtracts two O(|Abar|^2)
        # quantities to get one that vanishes for exact data.  The triangular
        # factor R (QR of the weighted residual rows) keeps c^T H c = |R c|^2
        # nonnegative and lets the weights be solved from R, at its condition
        # number rather than its square.
        rows = [(r * sqw).reshape(-1, k)]
        if rh is not None:
            rows.append(rh * np.sqrt(eta2 * Wf)[:, None])
        R = _triangular_factor(np.vstack(rows) if len(rows) > 1 else rows[0], k)
    return DirectReduction(R=R, costate_map=cmap, breaks=np.asarray(breaks, float), degree=d)

