"""Second-order (Legendre, conjugate point) test along extremals.

References used here, none of them the code under test:

* LQ problems, where the Jacobi equations are the Hamiltonian system itself:
  its matrix exponential (``scipy.linalg.expm``), and for ``xdot = u`` with
  cost ``q x^2 + u^2`` closed forms: free endpoint, the Riccati equation
  ``P' = P^2 - q``, ``P(tf) = 0``, which for ``q = -1`` is
  ``P(t) = -tan(tf - t)`` and escapes at ``tf - pi/2`` (and every ``pi``
  before); fixed endpoint, ``delta x(t) = -sin(t) / 2``, conjugate at
  ``pi`` (Bryson & Ho, sec. 6.3);
* finite differences of the exponential map ``p(0) -> x(t)`` computed by
  integrating perturbed extremals (Bretl & McCarthy's determinant test is
  on exactly this Jacobian);
* a collocation solve from a naive initial guess: a strictly cheaper curve
  with the same endpoints proves an extremal is not a minimum.
"""

import numpy as np
import pytest
from scipy.linalg import expm

from invoc import Trajectory, solve_forward
from invoc.forward import SecondOrderCheck, check_second_order, integrate_extremal
from invoc.forward.second_order import jacobi_test_function
from invoc.systems import double_integrator, elastica, linear_quadratic

ELASTICA_C = np.array([1.0, 0.3, 0.5, 0.2, 0.4])


def _fd_exponential_map(problem, c, p0, ts, h=1e-5):
    """d x(t) / d p(0) by central differences of integrated extremals, (len(ts), n, n)."""
    n = problem.n_states
    J = np.zeros((len(ts), n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        plus = integrate_extremal(problem, c, np.zeros(n), p0 + e).state_at(ts)
        minus = integrate_extremal(problem, c, np.zeros(n), p0 - e).state_at(ts)
        J[:, :, j] = (plus - minus) / (2 * h)
    return J


def test_test_function_is_the_normalized_determinant():
    rng = np.random.default_rng(0)
    dx = rng.normal(size=(25, 3, 3)) * rng.uniform(1e-6, 1e6, size=(25, 1, 3))
    ref = [np.linalg.det(M) / np.prod([np.linalg.norm(M[:, j]) for j in range(3)]) for M in dx]
    np.testing.assert_allclose(jacobi_test_function(dx), ref, rtol=1e-12)
    assert jacobi_test_function(np.zeros((1, 3, 3)))[0] == 0.0


def test_free_endpoint_lqr_passes_and_matches_expm():
    problem = double_integrator()
    c = np.array([1.0, 0.0, 1.0])  # Q = diag(1, 0) >= 0: the Riccati solution exists
    traj = solve_forward(problem, c, [1.0, -1.0], method="indirect")
    chk = check_second_order(problem, c, traj, n_check=400)
    assert isinstance(chk, SecondOrderCheck)
    assert chk.is_local_minimum and chk.legendre and chk.conjugate_times.size == 0
    assert chk.min_eig_Huu == pytest.approx(2.0, rel=1e-12)
    assert chk.terminal == "free" and chk.times[0] == 0.0 and chk.times[-1] < problem.tf
    # Jacobi equations of an LQ problem = its Hamiltonian system, backward from
    # (dx, dp)(tf) = (I, 0).
    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    M = np.block([[A, -0.5 * B @ B.T / c[2]], [-2 * np.diag(c[:2]), -A.T]])
    Z0 = np.vstack([np.eye(2), np.zeros((2, 2))])
    dx = np.array([(expm(M * (t - problem.tf)) @ Z0)[:2] for t in chk.times])
    np.testing.assert_allclose(chk.test_function, jacobi_test_function(dx), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("tf, expected", [
    (1.2, []),                                        # shorter than pi/2: no escape
    (3.0, [3.0 - np.pi / 2]),
    (5.0, [5.0 - 3 * np.pi / 2, 5.0 - np.pi / 2]),   # P = -tan(tf - t) escapes every pi
])
def test_free_endpoint_negative_state_weight_finds_the_riccati_escape(tf, expected):
    # xdot = u, cost -x^2 + u^2: u = -p/2, x'' = -x.  The extremal with
    # p(tf) = 0: x = a (cos t + tan(tf) sin t), p = -2 x'.
    problem = linear_quadratic([[0.0]], [[1.0]], tf=tf)
    c = [-1.0, 1.0]
    x0 = 0.7
    p0 = -2 * x0 * np.tan(tf)
    ext = integrate_extremal(problem, c, [x0], [p0])
    assert abs(ext.costate[-1, 0]) < 1e-9   # the closed form's p(tf) = 0
    chk = check_second_order(problem, c, ext)
    assert chk.legendre
    np.testing.assert_allclose(chk.conjugate_times, expected, atol=1e-8)
    assert chk.is_local_minimum == (len(expected) == 0)
    # The test function is the normalized dx = cos(tf - t), i.e. its sign.
    far = np.abs(np.cos(tf - chk.times)) > 1e-6
    np.testing.assert_array_equal(np.sign(chk.test_function[far]),
                                  np.sign(np.cos(tf - chk.times[far])))


def test_fixed_endpoint_conjugate_point_closed_form():
    # Fixed endpoint, xdot = u, cost -x^2 + u^2: dx(t) = -sin(t)/2 from
    # dx(0) = 0, dp(0) = 1, so the first conjugate point is at pi.
    problem = linear_quadratic([[0.0]], [[1.0]], tf=4.0, terminal="fixed")
    c = [-1.0, 1.0]
    ext = integrate_extremal(problem, c, [0.3], [0.5])
    chk = check_second_order(problem, c, ext)
    assert chk.legendre and not chk.is_local_minimum
    np.testing.assert_allclose(chk.conjugate_times, [np.pi], atol=1e-9)
    short = linear_quadratic([[0.0]], [[1.0]], tf=3.0, terminal="fixed")
    ext = integrate_extremal(short, c, [0.3], [0.5])
    assert check_second_order(short, c, ext).is_local_minimum


def test_legendre_failure_is_detected():
    # Negative weight on u^2: H_uu = 2 * (-1) < 0 along any extremal.
    problem = linear_quadratic([[0.0]], [[1.0]], tf=1.0)
    ext = integrate_extremal(problem, [1.0, -1.0], [1.0], [0.4])
    chk = check_second_order(problem, [1.0, -1.0], ext)
    assert not chk.legendre and not chk.is_local_minimum
    assert chk.min_eig_Huu == pytest.approx(-2.0, rel=1e-12)
    assert "Legendre" in chk.message


def test_elastica_inflectional_extremal_fails_and_a_cheaper_curve_exists():
    problem, c = elastica(), ELASTICA_C
    # Non-inflectional: the curvature keeps its sign; passes.
    good = integrate_extremal(problem, c, np.zeros(3), np.array([1.0, -2.0, 1.5]))
    assert np.all(good.u < 0)
    chk_good = check_second_order(problem, c, good)
    assert chk_good.is_local_minimum, chk_good.message
    # Large initial costate: three inflections; fails.
    p0 = np.array([500.0, 0.0, 30.0])
    bad = integrate_extremal(problem, c, np.zeros(3), p0)
    u = bad.u[:, 0]
    assert np.count_nonzero(np.sign(u[1:]) != np.sign(u[:-1])) == 3
    chk = check_second_order(problem, c, bad)
    assert chk.legendre and not chk.is_local_minimum
    assert chk.conjugate_times.size >= 1
    t1 = chk.conjugate_times[0]
    # Independent reference: the exponential map's Jacobian by finite
    # differences of integrated extremals; its normalized determinant changes
    # sign across t1 and agrees with the Jacobi solution elsewhere.
    ts = np.array([0.3, 0.5, t1 - 0.02, t1 + 0.02, 0.95])
    D_fd = jacobi_test_function(_fd_exponential_map(problem, c, p0, ts))
    assert np.sign(D_fd[2]) == -np.sign(D_fd[3]) != 0
    np.testing.assert_allclose(D_fd, np.interp(ts, chk.times, chk.test_function), atol=1e-4)
    # Proof it is not a minimum: a strictly cheaper curve with the same ends.
    other = solve_forward(problem, c, np.zeros(3), bad.xf)
    np.testing.assert_allclose(other.xf, bad.xf, atol=1e-12)
    assert other.stats.objective < 0.9 * bad.stats.objective
    assert check_second_order(problem, c, other).is_local_minimum


def test_elastica_straight_line_is_inconclusive():
    # p = (5, 0, 0): the straight line, along which the costate direction p1
    # moves nothing (dx never gets full rank); the test must not claim a minimum.
    problem, c = elastica(), ELASTICA_C
    line = integrate_extremal(problem, c, np.zeros(3), [5.0, 0.0, 0.0])
    np.testing.assert_allclose(line.xf, [1.0, 0.0, 0.0], atol=1e-12)
    chk = check_second_order(problem, c, line, n_check=200)
    assert chk.legendre and not chk.is_local_minimum
    assert "inconclusive" in chk.message


def test_bad_inputs():
    problem = linear_quadratic([[0.0]], [[1.0]], tf=1.0)
    ext = integrate_extremal(problem, [1.0, 1.0], [1.0], [0.4])
    with pytest.raises(ValueError, match="costate"):
        check_second_order(problem, [1.0, 1.0], Trajectory(ext.t, ext.x, ext.u))
    with pytest.raises(ValueError, match="horizon"):
        check_second_order(linear_quadratic([[0.0]], [[1.0]], tf=2.0), [1.0, 1.0], ext)
    with pytest.raises(ValueError, match="n_check"):
        check_second_order(problem, [1.0, 1.0], ext, n_check=1)
    with pytest.raises(ValueError, match="det_floor"):
        check_second_order(problem, [1.0, 1.0], ext, det_floor=2.0)
    with pytest.raises(ValueError, match="weights"):
        check_second_order(problem, [1.0], ext)
    with pytest.raises(ValueError, match="trajectory must be a Trajectory"):
        check_second_order(problem, [1.0, 1.0], ext.x)
    with pytest.raises(ValueError, match="has n=1 states"):
        check_second_order(double_integrator(tf=1.0), [1.0, 1.0, 1.0], ext)
    with pytest.raises(ValueError, match=r"solve_ivp_kwargs may not set \['events'\]"):
        check_second_order(problem, [1.0, 1.0], ext, solve_ivp_kwargs={"events": None})
