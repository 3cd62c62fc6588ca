"""The matrices of the residual function (eqs. 2.27, 2.30-2.32) along an observation.

For an observation ``(x, u)`` the necessary conditions of eq. (1.1) are, in
the convention ``H = c^T phi + p^T f``,

.. math::

    \\bar A(t) c + \\bar B(t) p(t) + \\bar C \\dot p(t) = 0, \\qquad
    \\bar A = \\begin{bmatrix} \\phi_x^T \\\\ \\phi_u^T \\end{bmatrix},\\;
    \\bar B = \\begin{bmatrix} f_x^T \\\\ f_u^T \\end{bmatrix},\\;
    \\bar C = \\begin{bmatrix} I \\\\ 0 \\end{bmatrix},

and, for a free final time, ``H = phi^T c + f^T p = 0``.  This module
compiles CasADi Functions ``(t, x, u) -> (Abar, Bbar)`` and
``(t, x, u) -> (Abar, Bbar, phi, f)`` with dense outputs and evaluates them on
many samples through CasADi's buffer interface, which reads and writes NumPy
memory directly: the usual ``DM`` conversions cost several times the
evaluation itself on thousands of samples.  ``phi`` and ``f`` are only
needed for the free-final-time row, and on a 5x3 LQR problem they are 60% of
the evaluation, hence two Functions.  A block that does not depend on
``(t, x, u)`` at all (``Bbar`` of a linear system) is evaluated once and
broadcast.

Each lane of the mapped call evaluates :data:`GROUP` consecutive samples (the
Function called on ``GROUP`` samples' symbols, its outputs concatenated), so
the outputs lie in memory exactly as with one sample per lane: CasADi's
serial map pays a fixed cost per lane (about 0.2 us, several times what a
small system's Jacobians cost to evaluate), and grouping eight samples per
lane halved the evaluation of the unicycle's and the 5x3 LQR's blocks on
3000 samples (issue 16; ``benchmarks/bench_residual.py``); sixteen took
another 5-12 % off (unicycle 0.41 -> 0.37 ms, elastica 0.69 -> 0.60, LQR
5x3 0.71 either way; 32 and 64 were no faster except on the unicycle, and
slower on the LQR).  The values are the same operations on the same
numbers as one sample per lane.

The evaluator pickles (it carries serialized CasADi Functions, not the
problem's symbolic expressions), so that joblib worker processes can use it.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ..problem import OptimalControlProblem

__all__ = ["BlockEvaluator"]

#: Most samples per mapped CasADi call.  Building ``Function.map(N)`` costs
#: time proportional to N, so a few chunk sizes are built once and reused for
#: any observation length (the last chunk is padded).
CHUNK = 2048
#: Samples per lane of the mapped call (a power of two: every chunk size is a
#: multiple of it).
GROUP = 16


class BlockEvaluator:
    """Evaluate ``Abar (N, n+m, k)``, ``Bbar (N, n+m, n)`` and optionally ``phi``, ``f``.

    Parameters
    ----------
    problem : OptimalControlProblem
        Only its compiled ``jacobians``, ``phi`` and ``f`` Functions are used.
    group : int
        Samples per lane of the mapped call (default :data:`GROUP`; 1 maps
        the Function over the samples one by one).  A power of two up to 64.
    """

    def __init__(self, problem: "OptimalControlProblem", group: int = GROUP):
        if (isinstance(group, bool) or not isinstance(group, (int, np.integer))
                or not 1 <= group <= 64 or group & (group - 1)):
            raise ValueError(f"group must be a power of two from 1 to 64, got {group!r}")
        self.group = int(group)
        n, m, k = problem.n_states, problem.n_inputs, problem.n_basis
        t = ca.SX.sym("t")
        x = ca.SX.sym("x", n)
        u = ca.SX.sym("u", m)
        fx, fu, phix, phiu = problem.jacobians(t, x, u)
        phi = problem.phi(t, x, u)
        f = problem.f(t, x, u)
        abar = ca.densify(ca.vertcat(phix.T, phiu.T))
        bbar = ca.densify(ca.vertcat(fx.T, fu.T))
        txu = ca.vertcat(t, x, u)
        self.n, self.m, self.k = n, m, k
        self.time_invariant = not (ca.depends_on(phi, t) or ca.depends_on(f, t))
        self.constant = (not ca.depends_on(abar, txu), not ca.depends_on(bbar, txu))
        # Transposed outputs: CasADi writes column-major, so the transpose of
        # each block lands in memory as the block itself in C order.
        blocks = [b.T for b, const in zip((abar, bbar), self.constant) if not const]
        self.functions = {
            False: ca.Function("residual_blocks", [t, x, u], blocks),
            True: ca.Function("residual_blocks_h", [t, x, u],
                              blocks + [ca.densify(phi), ca.densify(f)]),
            "all": ca.Function("residual_blocks_1", [t, x, u],
                               [abar.T, bbar.T, ca.densify(phi), ca.densify(f)]),
        }
        self._reset()

    def _reset(self):
        # The buffers hold one call's inputs and outputs, so each thread has
        # its own: an evaluator is cached on its problem, which threads may
        # share (a user's thread pool fitting observations of one problem).
        self._local = threading.local()
        self._constants = None

    def _thread_buffers(self) -> dict:
        buffers = getattr(self._local, "buffers", None)
        if buffers is None:
            buffers = self._local.buffers = {}
        return buffers

    def __getstate__(self):
        return {"n": self.n, "m": self.m, "k": self.k, "group": self.group,
                "time_invariant": self.time_invariant,
                "constant": self.constant,
                "functions": {key: fn.serialize() for key, fn in self.functions.items()}}

    def __setstate__(self, state):
        self.n, self.m, self.k = state["n"], state["m"], state["k"]
        self.group = state.get("group", GROUP)
        self.time_invariant = state["time_invariant"]
        self.constant = tuple(state["constant"])
        self.functions = {key: ca.Function.deserialize(s)
                          for key, s in state["functions"].items()}
        self._reset()

    def at(self, t: float, x: np.ndarray, u: np.ndarray):
        """Blocks at one sample: ``abar (n+m, k)``, ``bbar (n+m, n)``, ``phi (k,)``, ``f (n,)``.

        The arrays returned are overwritten by the next call (the Riccati
        right-hand side copies what it keeps).
        """
        buffers = self._thread_buffers()
        if "single" not in buffers:
            buffers["single"] = self._make_buffers(self.functions["all"], 1)
        evaluate, args, res = buffers["single"]
        args[0][0] = t
        args[1][:] = x
        args[2][:] = u
        evaluate()
        r = self.n + self.m
        return res[0].reshape(r, self.k), res[1].reshape(r, self.n), res[2], res[3]

    def _grouped(self, fn: ca.Function) -> ca.Function:
        """``fn`` on ``group`` samples at once: inputs ``t (g,)``, ``x (n, g)``,
        ``u (m, g)``; each output the samples' outputs side by side, which in
        CasADi's column-major memory is the samples' outputs one after the
        other, as a map over single samples writes them."""
        g = self.group
        if g == 1:
            return fn
        t = ca.SX.sym("t", g)
        x = ca.SX.sym("x", self.n, g)
        u = ca.SX.sym("u", self.m, g)
        outs = [fn(t[j], x[:, j], u[:, j]) for j in range(g)]
        outs = [o if isinstance(o, (list, tuple)) else [o] for o in outs]
        return ca.Function(f"{fn.name()}_x{g}", [t, x, u],
                           [ca.horzcat(*[o[i] for o in outs]) for i in range(fn.n_out())])

    def _make_buffers(self, fn: ca.Function, size: int):
        # The buffers of one mapped call, allocated once: the Function reads
        # its inputs from and writes its outputs into these arrays.
        if size == 1:
            fmap = fn
        else:
            lanes = size // self.group
            fmap = self._grouped(fn)
            fmap = fmap if lanes == 1 else fmap.map(lanes)
        buf, evaluate = fmap.buffer()
        args = [np.zeros(size), np.zeros(size * self.n), np.zeros(size * self.m)]
        res = [np.zeros(fmap.nnz_out(i)) for i in range(fmap.n_out())]
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a))
        for i, a in enumerate(res):
            buf.set_res(i, memoryview(a))
        # The buffer object must outlive every evaluate() call.
        return _Call(buf, evaluate), args, res

    @staticmethod
    def _chunk_size(N: int) -> int:
        # One full-size chunk, and power-of-two sizes for short observations
        # (so a 100-sample observation does not pay for 2048 lanes).
        return CHUNK if N >= CHUNK else max(64, 1 << (N - 1).bit_length())

    def _buffers_for(self, hamiltonian: bool, size: int):
        key = (hamiltonian, size)
        buffers = self._thread_buffers()
        if key not in buffers:
            buffers[key] = self._make_buffers(self.functions[hamiltonian], size)
        return buffers[key]

    def _constant_blocks(self):
        if self._constants is None:
            abar, bbar, _, _ = self.at(0.0, np.zeros(self.n), np.zeros(self.m))
            self._constants = (abar.copy(), bbar.copy())
        return self._constants

    def __call__(self, t: np.ndarray, x: np.ndarray, u: np.ndarray, hamiltonian: bool = False):
        """Blocks at samples ``t (N,)``, ``x (N, n)``, ``u (N, m)``.

        Returns
        -------
        abar : ndarray, shape (N, n+m, k)
        bbar : ndarray, shape (N, n+m, n)
        phi : ndarray, shape (N, k), or None
        f : ndarray, shape (N, n), or None
            Only with ``hamiltonian=True``.

        Notes
        -----
        A constant block is returned as a read-only broadcast view.
        """
        n, m, k = self.n, self.m, self.k
        r = n + m
        N = t.shape[0]
        const_a, const_b = self.constant
        if const_a or const_b:
            ca_, cb_ = self._constant_blocks()
        # The chunks, the last one padded; the outputs are allocated padded
        # to their total and the mapped call writes each chunk straight into
        # place (no copy out of the buffers).
        sizes, covered = [], 0
        while covered < N:
            sizes.append(self._chunk_size(N - covered))
            covered += sizes[-1]
        abar = np.broadcast_to(ca_, (N, r, k)) if const_a else np.empty((covered, r, k))
        bbar = np.broadcast_to(cb_, (N, r, n)) if const_b else np.empty((covered, r, n))
        outputs = [a for a, const in ((abar, const_a), (bbar, const_b)) if not const]
        phi = f = None
        if hamiltonian:
            phi, f = np.empty((covered, k)), np.empty((covered, n))
            outputs += [phi, f]
        start = 0
        for size in sizes:
            evaluate, args, res = self._buffers_for(hamiltonian, size)
            stop = min(start + size, N)
            L = stop - start
            args[0][:L] = t[start:stop]
            args[1][:L * n] = x[start:stop].ravel()
            args[2][:L * m] = u[start:stop].ravel()
            if L < size:
                # Pad with the last sample so the unused lanes stay finite.
                args[0][L:] = t[stop - 1]
                args[1][L * n:] = np.tile(x[stop - 1], size - L)
                args[2][L * m:] = np.tile(u[stop - 1], size - L)
            for i, a in enumerate(outputs):
                evaluate.buf.set_res(i, memoryview(a[start:start + size].reshape(-1)))
            evaluate()
            # Point the buffer back at its own arrays: it must never hold
            # the address of an array that may be freed.
            for i, a in enumerate(res):
                evaluate.buf.set_res(i, memoryview(a))
            start += size
        abar, bbar = (a if const else a[:N] for a, const in ((abar, const_a), (bbar, const_b)))
        if hamiltonian:
            phi, f = phi[:N], f[:N]
        return abar, bbar, phi, f


class _Call:
    """Keep a CasADi FunctionBuffer alive next to its evaluation handle."""

    __slots__ = ("buf", "evaluate")

    def __init__(self, buf, evaluate):
        self.buf, self.evaluate = buf, evaluate

    def __call__(self):
        self.evaluate()
