"""The matrices of the residual function (eqs. 2.27, 2.30-2.32) along an observation.

For an observation ``(x, u)`` the necessary conditions of eq. (1.1) are, in
the convention ``H = c^T phi + p^T f``,

.. math::

    \\bar A(t) c + \\bar B(t) p(t) + \\bar C \\dot p(t) = 0, \\qquad
    \\bar A = \\begin{bmatrix} \\phi_x^T \\\\ \\phi_u^T \\end{bmatrix},\\;
    \\bar B = \\begin{bmatrix} f_x^T \\\\ f_u^T \\end{bmatrix},\\;
    \\bar C = \\begin{bmatrix} I \\\\ 0 \\end{bmatrix},

and, for a free final time, ``H = phi^T c + f^T p = 0``.  This module
compiles one CasADi Function ``(t, x, u) -> (Abar, Bbar, phi, f)`` with dense
outputs and evaluates it on many samples through CasADi's buffer interface,
which reads and writes NumPy memory directly: the usual ``DM`` conversions
cost several times the evaluation itself on thousands of samples.

The evaluator pickles (it carries serialized CasADi Functions, not the
problem's symbolic expressions), so that joblib worker processes can use it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["BlockEvaluator"]

#: Samples per mapped CasADi call.  Building ``Function.map(N)`` costs time
#: proportional to N, so one fixed chunk is built once and reused for any
#: observation length (the last chunk is padded).
CHUNK = 2048


class BlockEvaluator:
    """Evaluate ``Abar (N, n+m, k)``, ``Bbar (N, n+m, n)``, ``phi (N, k)``, ``f (N, n)``.

    Parameters
    ----------
    problem : OptimalControlProblem
        Only its compiled ``jacobians``, ``phi`` and ``f`` Functions are used.
    """

    def __init__(self, problem: "OptimalControlProblem"):
        n, m, k = problem.n_states, problem.n_inputs, problem.n_basis
        t = ca.SX.sym("t")
        x = ca.SX.sym("x", n)
        u = ca.SX.sym("u", m)
        fx, fu, phix, phiu = problem.jacobians(t, x, u)
        phi = problem.phi(t, x, u)
        f = problem.f(t, x, u)
        abar = ca.densify(ca.vertcat(phix.T, phiu.T))
        bbar = ca.densify(ca.vertcat(fx.T, fu.T))
        self.n, self.m, self.k = n, m, k
        self.time_invariant = not (ca.depends_on(phi, t) or ca.depends_on(f, t))
        # Transposed outputs: CasADi writes column-major, so the transpose of
        # each block lands in memory as the block itself in C order.
        self.function = ca.Function("residual_blocks", [t, x, u],
                                    [abar.T, bbar.T, ca.densify(phi), ca.densify(f)])
        self._buffers = None
        self._single = None

    def __getstate__(self):
        return {"n": self.n, "m": self.m, "k": self.k, "time_invariant": self.time_invariant,
                "function": self.function.serialize()}

    def __setstate__(self, state):
        self.n, self.m, self.k = state["n"], state["m"], state["k"]
        self.time_invariant = state["time_invariant"]
        self.function = ca.Function.deserialize(state["function"])
        self._buffers = None
        self._single = None

    def at(self, t: float, x: np.ndarray, u: np.ndarray):
        """Blocks at one sample: ``abar (n+m, k)``, ``bbar (n+m, n)``, ``phi (k,)``, ``f (n,)``.

        The arrays returned are overwritten by the next call (the Riccati
        right-hand side copies what it keeps).
        """
        if self._single is None:
            n, m, k = self.n, self.m, self.k
            r = n + m
            buf, evaluate = self.function.buffer()
            args = [np.zeros(1), np.zeros(n), np.zeros(m)]
            res = [np.zeros(r * k), np.zeros(r * n), np.zeros(k), np.zeros(n)]
            for i, a in enumerate(args):
                buf.set_arg(i, memoryview(a))
            for i, a in enumerate(res):
                buf.set_res(i, memoryview(a))
            self._single = (buf, evaluate, args, res)
        _, evaluate, args, res = self._single
        args[0][0] = t
        args[1][:] = x
        args[2][:] = u
        evaluate()
        n, m, k = self.n, self.m, self.k
        r = n + m
        return res[0].reshape(r, k), res[1].reshape(r, n), res[2], res[3]

    def _chunk_buffers(self):
        # The buffers of one mapped call, allocated once: the Function reads
        # its inputs from and writes its outputs into these arrays.
        if self._buffers is None:
            n, m, k = self.n, self.m, self.k
            r = n + m
            fmap = self.function.map(CHUNK)
            buf, evaluate = fmap.buffer()
            args = [np.zeros(CHUNK), np.zeros(CHUNK * n), np.zeros(CHUNK * m)]
            res = [np.zeros(CHUNK * r * k), np.zeros(CHUNK * r * n), np.zeros(CHUNK * k),
                   np.zeros(CHUNK * n)]
            for i, a in enumerate(args):
                buf.set_arg(i, memoryview(a))
            for i, a in enumerate(res):
                buf.set_res(i, memoryview(a))
            self._buffers = (fmap, buf, evaluate, args, res)
        return self._buffers

    def __call__(self, t: np.ndarray, x: np.ndarray, u: np.ndarray):
        """Blocks at samples ``t (N,)``, ``x (N, n)``, ``u (N, m)``.

        Returns
        -------
        abar : ndarray, shape (N, n+m, k)
        bbar : ndarray, shape (N, n+m, n)
        phi : ndarray, shape (N, k)
        f : ndarray, shape (N, n)
        """
        n, m, k = self.n, self.m, self.k
        r = n + m
        N = t.shape[0]
        _, _, evaluate, args, res = self._chunk_buffers()
        abar = np.empty((N, r, k))
        bbar = np.empty((N, r, n))
        phi = np.empty((N, k))
        f = np.empty((N, n))
        for start in range(0, N, CHUNK):
            stop = min(start + CHUNK, N)
            L = stop - start
            args[0][:L] = t[start:stop]
            args[1][:L * n] = x[start:stop].ravel()
            args[2][:L * m] = u[start:stop].ravel()
            if L < CHUNK:
                # Pad with the last sample so the unused lanes stay finite.
                args[0][L:] = t[stop - 1]
                args[1][L * n:] = np.tile(x[stop - 1], CHUNK - L)
                args[2][L * m:] = np.tile(u[stop - 1], CHUNK - L)
            evaluate()
            abar[start:stop] = res[0][:L * r * k].reshape(L, r, k)
            bbar[start:stop] = res[1][:L * r * n].reshape(L, r, n)
            phi[start:stop] = res[2][:L * k].reshape(L, k)
            f[start:stop] = res[3][:L * n].reshape(L, n)
        return abar, bbar, phi, f
