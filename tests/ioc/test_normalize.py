"""Normalizations of a reduced form ``c^T H c`` and the identifiability analysis.

Reference values: forms built with a known null space (so the answer is that
null vector, scaled), and a brute-force enumeration of the active sets of
the nonnegative QP (every support, its KKT system solved directly).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from invoc.ioc.normalize import describe_direction, factor_of, normalize_reduced_form


def _form_with_null_space(rng, null: np.ndarray, rows: int = 6) -> np.ndarray:
    """A factor ``R`` whose null space is exactly span(null) (columns)."""
    k = null.shape[0]
    Q, _ = np.linalg.qr(np.hstack([null, rng.normal(size=(k, k))]))
    complement = Q[:, null.shape[1]:k]
    return rng.normal(size=(rows, k - null.shape[1])) @ complement.T


def test_first_recovers_null_vector():
    rng = np.random.default_rng(0)
    v = np.array([0.5, 1.0, 2.0, 0.3, 0.7])
    R = _form_with_null_space(rng, v[:, None])
    res = normalize_reduced_form(R)
    np.testing.assert_allclose(res.weights, v / v[0], rtol=1e-12)
    assert res.unidentified == [] and res.detail == "weights[0] = 1"
    res = normalize_reduced_form(R, index=2, value=3.0)
    np.testing.assert_allclose(res.weights, 3.0 * v / v[2], rtol=1e-12)
    # Eigenvalues of H = R^T R, ascending; condition from H restricted to o.
    H = R.T @ R
    np.testing.assert_allclose(res.eigenvalues, np.linalg.eigvalsh(H), atol=1e-12)
    o = [0, 1, 3, 4]
    assert res.condition == pytest.approx(np.linalg.eigvalsh(H)[-1]
                                          / np.linalg.eigvalsh(H[np.ix_(o, o)])[0], rel=1e-9)


def test_unit_recovers_null_vector_with_positive_sum():
    rng = np.random.default_rng(1)
    v = np.array([0.5, 1.0, 2.0, 0.3])
    R = _form_with_null_space(rng, v[:, None])
    res = normalize_reduced_form(R, "unit")
    np.testing.assert_allclose(res.weights, v / np.linalg.norm(v), rtol=1e-12)
    H = R.T @ R
    lam = np.linalg.eigvalsh(H)
    assert res.condition == pytest.approx(lam[-1] / (lam[1] - lam[0]), rel=1e-9)


def _brute_force_simplex_qp(H):
    k = H.shape[0]
    best, arg = np.inf, None
    for size in range(1, k + 1):
        for S in itertools.combinations(range(k), size):
            S = list(S)
            KKT = np.zeros((size + 1, size + 1))
            KKT[:size, :size] = 2 * H[np.ix_(S, S)]
            KKT[:size, -1] = 1
            KKT[-1, :size] = 1
            rhs = np.zeros(size + 1)
            rhs[-1] = 1
            try:
                sol = np.linalg.solve(KKT, rhs)
            except np.linalg.LinAlgError:
                continue
            c = np.zeros(k)
            c[S] = sol[:size]
            if np.all(c >= -1e-14) and c @ H @ c < best:
                best, arg = c @ H @ c, c
    return arg


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_nonnegative_matches_active_set_enumeration(seed):
    rng = np.random.default_rng(seed)
    R = rng.normal(size=(6, 4))
    res = normalize_reduced_form(R, "nonnegative")
    ref = _brute_force_simplex_qp(R.T @ R)
    np.testing.assert_allclose(res.weights, ref, atol=1e-10)
    assert np.all(res.weights >= 0) and res.weights.sum() == pytest.approx(1.0, abs=1e-14)


def test_nonnegative_recovers_positive_null_vector():
    rng = np.random.default_rng(5)
    v = np.array([0.5, 1.0, 2.0, 0.3])
    res = normalize_reduced_form(_form_with_null_space(rng, v[:, None]), "nonnegative")
    np.testing.assert_allclose(res.weights, v / v.sum(), atol=1e-12)


def test_two_dimensional_null_space():
    rng = np.random.default_rng(2)
    N = np.array([[1.0, 0.0], [0.5, 1.0], [0.0, 2.0], [1.0, 1.0], [0.2, 0.0]])
    R = _form_with_null_space(rng, N)
    for norm in ("first", "unit", "nonnegative"):
        res = normalize_reduced_form(R, norm)
        assert len(res.unidentified) == 1, norm
        d = res.unidentified[0]
        # The direction lies in the null space (R d = 0) ...
        assert np.linalg.norm(R @ d) < 1e-10
        # ... and keeps the normalization: d[0] = 0, d orthogonal to c, or zero sum.
        if norm == "first":
            assert abs(d[0]) < 1e-12
        elif norm == "unit":
            assert abs(d @ res.weights) < 1e-10
        else:
            assert abs(d.sum()) < 1e-10
        assert np.linalg.norm(R @ res.weights) < 1e-10
        assert res.condition == np.inf or res.condition > 1e12
    # "first": the minimum-norm point of {c = N a : c[0] = 1}.
    res = normalize_reduced_form(R)
    # Parameterize c = N a with (N a)[0] = 1, minimize |c|^2 by a dense solve.
    M = N.T @ N
    a = np.linalg.solve(M, N[0]) / (N[0] @ np.linalg.solve(M, N[0]))
    np.testing.assert_allclose(res.weights, N @ a, atol=1e-10)


def test_factor_of():
    rng = np.random.default_rng(4)
    A = rng.normal(size=(3, 5))
    H = A.T @ A                              # rank 3, PSD
    R = factor_of(H)
    np.testing.assert_allclose(R.T @ R, H, atol=1e-12)


def test_describe_direction():
    names = ("x1^2", "x2^2", "u^2")
    assert describe_direction(np.array([0.6, 0.0, -0.8]), names) == \
        "0.6*c[0] (x1^2) - 0.8*c[2] (u^2)"
    assert describe_direction(np.array([0.0, -1.0, 0.0]), names) == "-1*c[1] (x2^2)"


def test_bad_arguments():
    R = np.eye(3)
    with pytest.raises(ValueError, match="normalization_index"):
        normalize_reduced_form(R, index=3)
    with pytest.raises(ValueError, match="normalization_value"):
        normalize_reduced_form(R, value=0.0)
    with pytest.raises(ValueError, match="normalization must be"):
        normalize_reduced_form(R, "l2")
    with pytest.raises(ValueError, match="not finite"):
        normalize_reduced_form(np.array([[np.nan, 1.0, 0.0]]))
