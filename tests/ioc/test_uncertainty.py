"""Standard errors of errors-in-variables weights (issue 12, item 4).

References: the dense null-space formula ``N (N^T J^T J N)^{-1} N^T`` of
constrained linear least squares (Seber and Wild, section 3.4) for the sparse
KKT computation; for the estimates, the spread over repeated noise draws
(Monte Carlo) of a damped oscillator's LQR weights, exact trajectory from the
Riccati solution.  The larger Monte Carlo is ``benchmarks/bench_uncertainty.py``.
"""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

import invoc
from invoc.ioc._uncertainty import constrained_least_squares_covariance
from invoc.observe import sample_trajectory
from invoc.systems import linear_quadratic


def test_kkt_covariance_matches_dense_null_space_formula():
    rng = np.random.default_rng(3)
    R, W, ng = 40, 12, 5
    J = rng.normal(size=(R, W)) * rng.uniform(0.1, 100, W)     # badly scaled columns
    G = rng.normal(size=(ng, W))
    fixed, wanted = [2], [0, 1, 2, 3]
    A = np.vstack([G, np.eye(W)[fixed]])
    N = sla.null_space(A)
    ref = N @ np.linalg.inv(N.T @ J.T @ J @ N) @ N.T
    out = constrained_least_squares_covariance(sp.csc_matrix(J), sp.csc_matrix(G), fixed, wanted)
    assert out.message == ""
    np.testing.assert_allclose(out.covariance, ref[np.ix_(wanted, wanted)],
                               rtol=1e-9, atol=1e-12 * np.abs(ref).max())
    assert out.standard_errors[2] == 0.0


def test_undetermined_variable_gives_nan_and_says_why():
    rng = np.random.default_rng(4)
    J = rng.normal(size=(30, 6))
    J[:, 4] = 0.0                      # variable 4 never seen and not constrained
    out = constrained_least_squares_covariance(sp.csc_matrix(J), sp.csc_matrix((0, 6)), [0],
                                               range(6))
    assert np.all(np.isnan(out.standard_errors)) and "determine" in out.message


@pytest.fixture(scope="module")
def monte_carlo():
    problem = linear_quadratic([[0.0, 1.0], [-1.0, -0.2]], [[0.0], [1.0]], tf=5.0)
    truth = np.array([1.0, 0.5, 0.3])
    exact = invoc.solve_forward(problem, truth, [2.0, -1.0], method="riccati")
    sigma = 0.02
    fits = [invoc.fit(problem, sample_trajectory(exact, 0.1, noise_std=sigma, seed=i),
                      method="eiv", noise_levels=sigma) for i in range(40)]
    return truth, fits


def test_standard_errors_match_monte_carlo_spread(monte_carlo):
    truth, fits = monte_carlo
    est = np.array([r.weights for r in fits])
    se = np.array([r.standard_errors for r in fits])
    assert np.all(se[:, 0] == 0.0)                     # the normalized weight
    assert np.all(np.isfinite(se)) and np.all(se[:, 1:] > 0)
    ratio = est[:, 1:].std(axis=0, ddof=1) / se[:, 1:].mean(axis=0)
    assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), ratio
    cov = fits[0].covariance
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), fits[0].standard_errors, rtol=1e-12)


def test_95_percent_intervals_cover_the_truth(monte_carlo):
    truth, fits = monte_carlo
    inside = np.array([(lo <= truth) & (truth <= hi)
                       for lo, hi in (r.confidence_intervals(0.95).T for r in fits)])
    coverage = inside[:, 1:].mean(axis=0)
    # 40 draws at p = 0.95: 34 or fewer covered has probability below 1%.
    assert np.all(coverage >= 0.85), coverage
    assert np.all(coverage <= 1.0)


def test_methods_without_standard_errors_say_so():
    r = invoc.IOCResult(weights=np.ones(2), method="residual")
    with pytest.raises(ValueError, match="no standard errors"):
        r.confidence_intervals()
