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

computed by static condensation: each interval's interior nodes appear in
its own block only and are eliminated interval by interval (batched dense
Cholesky), and the interval end nodes that remain form a block-tridiagonal
system factored by one banded Cholesky (LAPACK ``pbtrf``).  Every block is
built for all intervals and quadrature nodes at once (batched products of
small contiguous blocks); nothing loops over samples.  Transversality
``p_i(t_f) = 0`` removes the last node's unknowns of the components it holds
for (all of them for a free terminal state; for a per-component terminal
condition the last node's unknowns are first reordered, kept before removed,
which keeps the condensed matrix banded because they couple only within the
last interval's dense block).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.polynomial import legendre as npleg
from scipy.interpolate import BSpline, PPoly
from numpy.linalg import LinAlgError
from scipy.linalg.lapack import dgeqrf, dpbtrf, dpbtrs

from ._residual_blocks import BlockEvaluator
from .normalize import factor_of

__all__ = ["DirectReduction", "reduce_direct", "reference_tables", "PIVOT_RTOL"]

#: A Cholesky pivot of the costate block below this fraction of its largest
#: diagonal entry means the residual does not determine the costate.  On
#: well-posed observations the ratio stays above 1e-9 even for 1e5 samples
#: (the diagonal grows like the squared inverse sample spacing).
PIVOT_RTOL = 1e-13
_TINY = float(np.finfo(float).tiny)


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
        nodes, n, k = self.costate_map.shape
        P = (self.costate_map.reshape(-1, k) @ weights).reshape(nodes, n)
        Ni = (nodes - 1) // d
        # Node values of every interval, local node first: (d+1, Ni n) (a
        # strided view of P, neighbours sharing their end node, then copied).
        st = P.strides
        vals = np.lib.stride_tricks.as_strided(P, shape=(d + 1, Ni, n),
                                               strides=(st[0], d * st[0], st[1]))
        vals = vals.reshape(d + 1, Ni * n)
        # Monomial coefficients in sigma = (t - b_i) / h_i on [0, 1] from one
        # shared inverse Vandermonde matrix (one product for all intervals),
        # then rescaled to powers of t - b_i (highest power first, as PPoly
        # wants).
        h = np.diff(self.breaks)
        coef = (_monomial_map(d) @ vals).reshape(d + 1, Ni, n)
        coef /= h[None, :, None] ** np.arange(d, -1, -1)[:, None, None]
        # The breaks are the (validated, increasing) mesh: skip PPoly's checks.
        return PPoly.construct_fast(coef, self.breaks)


def _assemble_banded(Kb: np.ndarray, step: int, size: int) -> np.ndarray:
    """Sum overlapping symmetric blocks into LAPACK upper banded storage.

    Block ``i`` (``Kb[i]``, shape ``(blk, blk)``) sits at rows and columns
    ``i * step .. i * step + blk - 1`` of a ``size x size`` matrix; the result
    ``ab`` has ``ab[blk - 1 + r - c, c] = K[r, c]`` for ``r <= c``.  Blocks of
    one parity never overlap (``2 step >= blk``), so ``ab`` is the sum of two
    gathers, the even blocks' entries and the odd blocks' (index tables
    cached per shape, a zero where a parity has no entry).
    """
    Ni, blk, _ = Kb.shape
    even, odd = _banded_gather(Ni, blk, step, size)
    flat = np.concatenate([Kb.reshape(-1), np.zeros(1)])
    return np.add(flat[even], flat[odd])


@lru_cache(maxsize=8)
def _banded_gather(Ni: int, blk: int, step: int, size: int):
    """Index tables of :func:`_assemble_banded`: for each parity, the entry of
    ``Kb.ravel()`` (``Ni blk^2``: a zero appended) at each place of ``ab``."""
    u = blk - 1
    r, c = np.triu_indices(blk)
    out = []
    for parity in (0, 1):
        idx = np.full((blk, size), Ni * blk * blk, dtype=np.intp)
        i = np.arange(parity, Ni, 2)[:, None]
        idx[u + r - c, i * step + c] = i * blk * blk + r * blk + c
        idx.setflags(write=False)
        out.append(idx)
    return tuple(out)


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


def _assemble_vector(Vb: np.ndarray, step: int, size: int, minus=None) -> np.ndarray:
    """Sum overlapping row blocks ``Vb[i]`` (``(blk, k)``, at row ``i * step``),
    less the blocks ``minus[i]`` if given."""
    Ni, blk, k = Vb.shape
    V = np.zeros((size + 2 * step, k))                       # spare rows, as above
    for parity in (0, 1):
        cnt = len(range(parity, Ni, 2))
        if cnt == 0:
            continue
        # Within one parity no two blocks share a row: += adds each once.
        start = parity * step
        view = V[start:start + 2 * step * cnt].reshape(cnt, 2 * step, k)[:, :blk]
        view += Vb[parity::2]
        if minus is not None:
            view -= minus[parity::2]
    return V[:size]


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
    n, m, k = evaluator.n, evaluator.m, evaluator.k
    quad = _quadrature(breaks, degree, points)
    abar, bbar, phi, f = _blocks_at(evaluator, obs, quad, hamiltonian_weight)
    At, A, b = _residual_rows(quad, abar, bbar, phi, f, n, m, k, hamiltonian_weight)
    blk = (quad.d + 1) * n
    K = At @ A
    G = At @ b                                               # (Ni, blk, k), At still in cache
    factor = _CondensedCholesky(K, quad.d, n, transversality)
    nodes, r = _costate_map(quad, factor, A, At, b, G, n, k, refinements)
    if form == "schur":
        Hcc = b.reshape(-1, k).T @ b.reshape(-1, k)
        local = nodes.reshape(-1, n * k)[quad.idx].reshape(quad.Ni, blk, k)
        H = Hcc + np.einsum("ibk,ibl->kl", G, local)
        R = factor_of(0.5 * (H + H.T))
    else:
        # H = sum_j w_j r_j^T r_j = R^T R.  J(c, P) is stationary in P at the
        # computed minimizer, so errors in P enter H only to second order,
        # while the Schur formula Hcc - G^T K^-1 G subtracts two O(|Abar|^2)
        # quantities to get one that vanishes for exact data.  The triangular
        # factor R (QR of the weighted residual rows) keeps c^T H c = |R c|^2
        # nonnegative and lets the weights be solved from R, at its condition
        # number rather than its square.
        R = _triangular_factor(r.reshape(-1, k), k)
    return DirectReduction(R=R, costate_map=nodes, breaks=quad.breaks, degree=quad.d)


# ---------------------------------------------------------------------------
# The stages of reduce_direct: quadrature, blocks, residual rows, costate map
# ---------------------------------------------------------------------------

@dataclass(eq=False)
class _Quadrature:
    """The costate mesh's quadrature nodes and node-basis tables.

    Everything here depends on the mesh and ``(d, q)`` only, so it is built
    once per mesh (:func:`_quadrature` caches it): a pooled fit of
    observations sampled on one grid, or repeated fits on new data at the
    same sample times, reuse it, like the forward solvers' cached NLPs.
    """

    d: int              # costate polynomial degree
    q: int              # Gauss-Legendre points per interval
    Ni: int             # intervals
    breaks: np.ndarray  # (Ni+1,) the mesh (read-only)
    L: np.ndarray       # (q, d+1) node basis at the points, local node order
    D: np.ndarray       # (q, d+1) its derivative in the reference variable
    half: np.ndarray    # (Ni,) half-lengths of the intervals
    tq: np.ndarray      # (Ni q,) quadrature times
    sw: np.ndarray      # (Ni, q) square roots of the quadrature weights
    sdT: np.ndarray     # (Ni, d+1, q) sqrt(w_j) D_a(xi_j) / half_i
    order: np.ndarray   # (d+1,) local node order
    idx: np.ndarray     # (Ni, d+1) global node of each interval's local node
    tables: dict        # per-use caches (row tables, interpolation matrices)


_QUADRATURES: OrderedDict = OrderedDict()
#: Meshes whose quadrature tables are kept (least recently used dropped).
QUADRATURE_CACHE_SIZE = 8
#: B-spline knot vectors whose design matrix at the nodes is kept per mesh.
BSPLINE_TABLES = 4
_CACHE_LOCK = threading.Lock()


def _quadrature(breaks: np.ndarray, d: int, q: int) -> _Quadrature:
    breaks = np.ascontiguousarray(breaks, dtype=float)
    key = (breaks.tobytes(), d, q)
    with _CACHE_LOCK:
        quad = _QUADRATURES.get(key)
        if quad is not None:
            _QUADRATURES.move_to_end(key)
            return quad
    quad = _build_quadrature(breaks, d, q)
    with _CACHE_LOCK:
        _QUADRATURES[key] = quad
        while len(_QUADRATURES) > QUADRATURE_CACHE_SIZE:
            _QUADRATURES.popitem(last=False)
    return quad


def _build_quadrature(breaks: np.ndarray, d: int, q: int) -> _Quadrature:
    Ni = breaks.shape[0] - 1
    xi, wq, _, L, D = reference_tables(d, q)
    # Local node order: the interval's two end nodes first, then its
    # interior nodes, so that every partition of the interval's blocks below
    # is a slice.
    order = np.r_[0, d, 1:d] if d > 1 else np.arange(2)
    L, D = L[:, order], D[:, order]
    half = 0.5 * np.diff(breaks)                             # (Ni,)
    tq = ((breaks[:-1] + half)[:, None] + half[:, None] * xi[None, :]).ravel()
    sw = np.sqrt(half[:, None] * wq[None, :])                # sqrt(quadrature weight)
    sdT = np.ascontiguousarray(((sw / half[:, None])[:, :, None] * D[None]).transpose(0, 2, 1))
    idx = np.arange(Ni)[:, None] * d + order[None, :]
    breaks = breaks.copy()
    for a in (breaks, L, D, half, tq, sw, sdT, idx):
        a.setflags(write=False)  # cached: shared by every call on this mesh
    return _Quadrature(d, q, Ni, breaks, L, D, half, tq, sw, sdT, order, idx, {})


def _samples_at(obs, quad: _Quadrature):
    """The observation's state and input at the quadrature nodes.

    Trajectories built from samples carry B-spline interpolants
    (``make_interp_spline``) on knots fixed by their sample times; their
    values at the nodes are then one sparse product with the B-spline
    design matrix, which depends on the knots and the mesh only and is
    cached with the mesh's tables once a second observation on the same
    knots shows that it will be reused.  Any other interpolant is evaluated
    as it is.
    """
    xs, us = obs.state_interpolant, obs.input_interpolant
    if (type(xs) is BSpline and type(us) is BSpline and xs.k == us.k and xs.axis == 0
            and us.axis == 0 and xs.c.ndim == 2 and us.c.ndim == 2
            and (xs.t is us.t or np.array_equal(xs.t, us.t))):
        key = ("bspline", xs.k, xs.t.tobytes())
        design = quad.tables.get(key)
        if isinstance(design, bool):
            # Second observation on these knots: worth building the matrix.
            design = BSpline.design_matrix(quad.tq, xs.t, xs.k).tocsr()
            quad.tables[key] = design
        elif design is None:
            # A few knot vectors per mesh (trajectories smoothed with their
            # own knots would otherwise grow the table without bound).
            seen = [kk for kk in quad.tables if kk[0] == "bspline"]
            for old in seen[:max(0, len(seen) - BSPLINE_TABLES + 1)]:
                quad.tables.pop(old, None)
            quad.tables[key] = True
        if design is not None and not isinstance(design, bool):
            n = xs.c.shape[1]
            values = design @ np.concatenate([xs.c, us.c], axis=1)
            return values[:, :n], values[:, n:]
    return obs.state_at(quad.tq), obs.input_at(quad.tq)


def _blocks_at(evaluator: BlockEvaluator, obs, quad: _Quadrature, hamiltonian_weight):
    """``Abar, Bbar`` (and ``phi, f`` for the Hamiltonian row) at the nodes, checked finite."""
    hamiltonian = hamiltonian_weight is not None
    tq = quad.tq
    xq, uq = _samples_at(obs, quad)
    abar, bbar, phi, f = evaluator(tq, xq, uq, hamiltonian=hamiltonian)
    _check_finite(tq, abar, "dphi/dx, dphi/du")
    _check_finite(tq, bbar, "df/dx, df/du")
    if hamiltonian and not (np.isfinite(phi).all() and np.isfinite(f).all()):
        raise ValueError("phi or f is not finite along the observation")
    return abar, bbar, phi, f


def _residual_rows(quad: _Quadrature, abar, bbar, phi, f, n: int, m: int, k: int,
                   hamiltonian_weight):
    """The weighted residual rows ``r_i = A_i P_i + b_i c`` of every interval.

    ``P_i`` are the interval's d + 1 node values (node-major) and the rows
    (quadrature node j, component of [costate equation; stationarity;
    Hamiltonian]).  A_i's column (a, y) is sqrt(w_j) (L_a(xi_j) Bbar + s
    D_a(xi_j) Cbar) e_y.  Everything after is a batched product of these
    small dense blocks.

    Returns ``At (Ni, (d+1) n, rows q)``, ``A (Ni, rows q, (d+1) n)`` (its
    transpose, contiguous) and ``b (Ni, rows q, k)``.
    """
    d, q, Ni, sw = quad.d, quad.q, quad.Ni, quad.sw
    hamiltonian = hamiltonian_weight is not None
    rows, d1, blk = n + m + hamiltonian, d + 1, (d + 1) * n
    # sqrt(w) Bbar^T per interval, laid out (component y, node j, row r), so
    # that A^T's columns (a, y) are this array times the table L_a(xi_j)
    # repeated over r: one product whose inner loop runs over all q rows
    # (broadcasting over the five small axes of A itself is several times
    # slower).
    BT = np.empty((Ni, n, q, rows))
    np.multiply(bbar.reshape(Ni, q, n + m, n).transpose(0, 3, 1, 2), sw[:, None, :, None],
                out=BT[..., :n + m])
    if hamiltonian:
        eta = float(hamiltonian_weight)
        np.multiply(f.reshape(Ni, q, n).transpose(0, 2, 1), eta * sw[:, None, :],
                    out=BT[..., -1])
    Lrep = quad.tables.get(("Lrep", n, rows))
    if Lrep is None:
        # L_a(xi_j) repeated over the rows r and the components y: (1, d+1,
        # n q rows), so that the product's inner loop runs over a whole
        # interval's n q rows entries (broadcasting over y as well leaves
        # loops of q rows, about 20% slower on the unicycle).
        Lrep = np.repeat(quad.L.T, rows, axis=1)[:, None, :]
        Lrep = np.ascontiguousarray(np.broadcast_to(Lrep, (d1, n, q * rows)))
        Lrep = Lrep.reshape(1, d1, n * q * rows)
        Lrep.setflags(write=False)
        quad.tables[("Lrep", n, rows)] = Lrep
    At = np.multiply(BT.reshape(Ni, 1, n * q * rows), Lrep).reshape(Ni, d1, n, q * rows)
    # p-dot enters row y (the costate equation) of component y only: the
    # entries (a, y, j, r = y) of A^T take sqrt(w_j) D_a(xi_j) / h_i.  One
    # pass per (y, j) over all intervals and nodes a: a single strided view
    # of the whole diagonal has inner loops of length q, several times
    # slower.
    sdT = quad.sdT
    for y in range(n):
        for j in range(q):
            At[:, :, y, j * rows + y] += sdT[:, :, j]
    At = At.reshape(Ni, blk, q * rows)
    A = np.ascontiguousarray(At.transpose(0, 2, 1))
    b = np.empty((Ni, q, rows, k))
    np.multiply(abar.reshape(Ni, q, n + m, k), sw[:, :, None, None], out=b[:, :, :n + m])
    if hamiltonian:
        np.multiply(phi.reshape(Ni, q, k), eta * sw[:, :, None], out=b[:, :, -1])
    return At, A, b.reshape(Ni, q * rows, k)


def _costate_map(quad: _Quadrature, factor, A, At, b, G, n: int, k: int, refinements: int):
    """The costate at the nodes for each unit weight vector, and its residual rows.

    Returns ``nodes (n_nodes, n, k)`` and the weighted residual ``r (Ni, rows
    q, k)`` of the costate ``nodes @ e`` for each unit weight vector ``e``.
    The iterations work on each interval's own node values ``(Ni, (d+1) n,
    k)`` (the shared end nodes held twice, equal), which is what the
    residual rows multiply; the global node array is assembled once at the
    end.
    """
    local = factor.solve_local(G)
    np.negative(local, out=local)
    r = np.matmul(A, local)
    r += b
    for _ in range(refinements):
        # Corrected semi-normal equations (Bjorck): the gradient of the
        # squared residual in P, from the residual itself rather than from
        # K and G, drives one correction solve with the same factor.  This
        # recovers the accuracy that forming K = A^T A loses.
        local -= factor.solve_local(At @ r)
        r = np.matmul(A, local)
        r += b
    return factor.nodes(local), r


def _check_finite(tq: np.ndarray, arr: np.ndarray, name: str) -> None:
    if arr.strides[0] == 0:           # a constant block, broadcast
        arr = arr[:1]
    # One reduction in the common case; the offending time only on failure.
    if np.isfinite(np.add.reduce(arr.reshape(-1))):
        return
    bad = ~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1)
    if bad.any():
        raise ValueError(f"{name} is not finite at t = {tq[np.argmax(bad)]:.6g}")


def _spd_inverse(K: np.ndarray, scale: float) -> np.ndarray:
    """Inverses of symmetric positive definite blocks ``K (B, s, s)`` by Cholesky.

    Raises LinAlgError when a block has a pivot at or below ``PIVOT_RTOL *
    scale`` (not positive definite, or singular to rounding).

    The blocks are small (``s = (d - 1) n``) and many, so the factorization
    runs one matrix entry at a time over all blocks at once, the block index
    last in memory: NumPy's batched ``cholesky`` and ``inv`` pay a LAPACK
    call per block.
    """
    s = K.shape[1]
    KT = np.ascontiguousarray(K.transpose(1, 2, 0))          # (s, s, B)
    C = np.zeros_like(KT)                                    # K = C C^T, C lower
    threshold = PIVOT_RTOL * scale
    floor = max(threshold, _TINY)
    pivots = np.empty((s, KT.shape[2]))
    for j in range(s):
        piv = pivots[j]
        if j:
            np.subtract(KT[j, j], np.einsum("pb,pb->b", C[j, :j], C[j, :j]), out=piv)
        else:
            piv[:] = KT[0, 0]
        # Pivots are checked once after the loop; one at or below the
        # threshold is clamped here (above zero even for a zero scale) so
        # that the loop stays finite and silent.
        cjj = C[j, j]
        np.sqrt(np.maximum(piv, floor, out=cjj), out=cjj)
        if j + 1 < s:
            rest = KT[j + 1:, j] - np.einsum("ipb,pb->ib", C[j + 1:, :j], C[j, :j]) if j \
                else KT[j + 1:, j]
            np.divide(rest, cjj, out=C[j + 1:, j])
    bad = ~(pivots > threshold)
    if bad.any():
        j = int(np.argmax(bad.any(axis=1)))                  # the first failing pivot
        blk = int(np.argmax(bad[j]))
        raise LinAlgError(f"pivot {pivots[j, blk]:.3e} of the costate block of interval {blk} "
                          "is at rounding level")
    # C^-1 (lower triangular), row by row.
    Ci = np.zeros_like(C)
    for i in range(s):
        np.divide(1.0, C[i, i], out=Ci[i, i])
        if i:
            np.multiply(np.einsum("pb,pqb->qb", C[i, :i], Ci[:i, :i]), -Ci[i, i], out=Ci[i, :i])
    # K^-1 = C^-T C^-1, back in (B, s, s) layout for the batched products.
    Cb = np.ascontiguousarray(Ci.transpose(2, 0, 1))
    return np.matmul(np.ascontiguousarray(Ci.transpose(2, 1, 0)), Cb)


class _CondensedCholesky:
    """Solve ``K X = G`` for the banded costate matrix ``K`` assembled from interval blocks.

    ``K`` is the sum of the intervals' blocks ``Kb[i] ((d+1) n, (d+1) n)``,
    neighbours sharing one node; each block's unknowns are ordered first
    node, last node, interior nodes.  The ``d - 1`` interior nodes of each
    interval appear in its block only, so they are eliminated interval by
    interval (static condensation: batched dense inverses of
    ``((d-1) n)``-square blocks); what remains couples the interval end
    nodes only, a block-tridiagonal matrix of bandwidth ``2n - 1`` factored
    by one banded Cholesky (LAPACK ``pbtrf``).  That is a third of the
    unknowns and half the bandwidth of the whole system, and LAPACK's
    unblocked banded code pays per column.  With transversality the last
    node is fixed at zero (``transversality`` True), or those of its
    components where the mask ``transversality (n,)`` is True.
    """

    def __init__(self, Kb: np.ndarray, d: int, n: int, transversality):
        Ni, blk, _ = Kb.shape
        self.d, self.n, self.Ni = d, n, Ni
        diag = np.diagonal(Kb, axis1=1, axis2=2)
        # Largest diagonal entry of the assembled K (end nodes get two blocks).
        shared = diag[:-1, n:2 * n] + diag[1:, :n]
        scale = max(diag.max(), shared.max()) if Ni > 1 else diag.max()
        e = 2 * n
        if d > 1:
            Kei = Kb[:, :e, e:]                               # (Ni, 2n, (d-1) n)
            Kinv = _spd_inverse(Kb[:, e:, e:], scale)
            self.Z = np.matmul(Kinv, Kb[:, e:, :e])           # Kii^-1 Kie
            # [Kii^-1; Kei Kii^-1]: both halves of a solve's condensation in
            # one product.
            ni = Kinv.shape[1]
            self.V = np.empty((Ni, ni + 2 * n, ni))
            self.V[:, :ni] = Kinv
            np.matmul(Kei, Kinv, out=self.V[:, ni:])
            S = Kb[:, :e, :e] - np.matmul(Kei, self.Z)
        else:
            S = Kb
        size = (Ni + 1) * n
        ab = _assemble_banded(S, n, size)
        mask = (np.full(n, bool(transversality)) if isinstance(transversality, (bool, np.bool_))
                else np.asarray(transversality, bool).reshape(n))
        self.tail = None
        if mask.any() and not mask.all():
            # The last node's kept components first, the removed ones last.
            self.tail = np.concatenate([np.flatnonzero(~mask), np.flatnonzero(mask)])
            ab = _permute_tail(ab, np.concatenate([np.arange(n), n + self.tail]))
        self.nfree = size - int(mask.sum())
        self.cb, info = dpbtrf(ab[:, :self.nfree])
        if info != 0:
            raise LinAlgError(f"the costate block is not positive definite (leading minor "
                              f"{info} of the condensed system)")
        # An exactly singular K (a costate direction the residual leaves free)
        # can survive the factorization with a rounding-size pivot instead of
        # failing.
        pivots = self.cb[-1] ** 2
        if pivots.min() <= PIVOT_RTOL * scale:
            j = int(np.argmin(pivots))
            raise LinAlgError(f"pivot {pivots.min():.3e} of the costate block at node "
                              f"{j // n * d} is at rounding level")

    def solve_local(self, Gb: np.ndarray) -> np.ndarray:
        """``X`` with ``K X = G`` as each interval's node values ``(Ni, blk, k)``.

        ``G`` is given per interval ``(Ni, blk, k)``; the result is in the
        blocks' local node order (first node, last node, interior nodes),
        neighbours sharing their end node holding the same values.
        """
        d, n, Ni = self.d, self.n, self.Ni
        k = Gb.shape[2]
        minus = None
        if d > 1:
            ni = self.V.shape[2]
            YW = np.matmul(self.V, Gb[:, 2 * n:])
            Y = YW[:, :ni]                                    # interior part, end nodes at 0
            minus = YW[:, ni:]                                # Kei Kii^-1 G_i
        rhs = _assemble_vector(Gb[:, :2 * n], n, (Ni + 1) * n, minus)
        if self.tail is not None:
            rhs[-n:] = rhs[-n:][self.tail]
        Xe = np.zeros(((Ni + 1) * n, k))
        Xe[:self.nfree], info = dpbtrs(self.cb, rhs[:self.nfree])
        if info != 0:  # pragma: no cover - only for invalid arguments
            raise ValueError(f"dpbtrs failed with info={info}")
        if self.tail is not None:
            Xe[-n:][self.tail] = Xe[-n:].copy()
        # Each interval's two end nodes: a view (consecutive in memory).
        st = Xe.strides
        pairs = np.lib.stride_tricks.as_strided(Xe, shape=(Ni, 2 * n, k),
                                                strides=(n * st[0], st[0], st[1]))
        if d == 1:
            return pairs.copy()
        # Interior nodes Y - Z X_e, in a contiguous temporary (a product
        # written into a strided slice goes through a buffer).
        interior = np.matmul(self.Z, pairs)
        np.subtract(Y, interior, out=interior)
        return np.concatenate([pairs, interior], axis=1)

    def nodes(self, local: np.ndarray) -> np.ndarray:
        """Node values ``(Ni d + 1, n, k)`` from the intervals' ``(Ni, blk, k)``."""
        d, n, Ni = self.d, self.n, self.Ni
        k = local.shape[2]
        out = np.empty((Ni * d + 1, n, k))
        out[:-1:d] = local[:, :n].reshape(Ni, n, k)
        out[-1] = local[-1, n:2 * n]
        if d > 1:
            out[:-1].reshape(Ni, d, n, k)[:, 1:] = local[:, 2 * n:].reshape(Ni, d - 1, n, k)
        return out
