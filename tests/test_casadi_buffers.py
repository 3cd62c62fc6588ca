"""invoc._casadi_buffers.BufferedFunction against CasADi's own call (the slow, obvious twin)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from invoc._casadi_buffers import BufferedFunction


def test_buffered_call_gives_exactly_the_numbers_of_a_plain_call():
    t, x, c = ca.SX.sym("t"), ca.SX.sym("x", 3), ca.SX.sym("c", 2)
    out = ca.densify(ca.vertcat(c[0] * ca.sin(t) * x, ca.dot(x, x) * c[1], ca.vec(ca.jacobian(x * t, x))))
    fn = ca.Function("f", [t, x, c], [out, c[1] * x]).map(7)
    rng = np.random.default_rng(0)
    T, X, C = rng.normal(size=7), rng.normal(size=(7, 3)), rng.normal(size=2)
    plain = fn.call([T[None, :], X.T, np.repeat(C[:, None], 7, axis=1)])
    buffered = BufferedFunction(fn)
    first = [r.copy() for r in buffered(T, X, C)]       # c given once: repeated per sample
    for got, ref in zip(first, plain):
        # The flat buffer is the column-major (rows, 7) output.
        np.testing.assert_array_equal(got.reshape(7, -1).T, np.asarray(ref))
    # A second call overwrites the results in place.
    again = buffered(T + 1.0, X, C)
    ref = np.asarray(fn.call([T[None, :] + 1.0, X.T, np.repeat(C[:, None], 7, axis=1)])[0])
    np.testing.assert_array_equal(again[0].reshape(7, -1).T, ref)
    assert not np.array_equal(again[0], first[0])
