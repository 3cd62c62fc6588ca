"""The Kirchhoff rod on SE(3) (issue 12): forward side and the residual method.

References, all independent of the code under test: an 18-dimensional DOP853
integration of ``(mu, R, p)`` in ambient coordinates (no group structure);
finite differences of the elastic energy and of the end placement; the
chapter-2 planar elastica with its own conjugate-point test
(:func:`invoc.check_second_order`) for planar rods; Euler's clamped buckling
length ``2 pi sqrt(c / P)``; the true stiffnesses that generated the data;
and the residual method written out in the 12 ambient coordinates of the
generic :class:`~invoc.OptimalControlProblem` (its costate eliminated by a
dense minimum-norm least squares).
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import invoc
from invoc.forward import check_second_order, integrate_extremal
from invoc.systems import elastica, rod
from invoc.systems.rod._se3 import hat3, log_se3

C = np.array([0.77, 1.0, 1.0])
A = np.array([0.5, -2.0, 3.0, -1.0, 4.0, -2.0])


def _ambient_reference(c, a, s):
    """(mu, R, p) by DOP853 on the 18 ambient equations, no group structure."""
    def rhs(t, y):
        m, f, R = y[:3], y[3:6], y[6:15].reshape(3, 3)
        u = m / c
        return np.concatenate([np.cross(m, u) + np.cross(f, [1, 0, 0]), np.cross(f, u),
                               (R @ hat3(u)).ravel(), R[:, 0]])
    y0 = np.concatenate([a, np.eye(3).ravel(), np.zeros(3)])
    sol = solve_ivp(rhs, (0, 1), y0, method="DOP853", rtol=1e-13, atol=1e-13, t_eval=s)
    return sol.y[6:15].T.reshape(-1, 3, 3), sol.y[15:].T


def test_group_integration_stays_in_se3_and_matches_ambient_integration():
    a = 3 * A                                    # strongly bent and twisted
    shape = rod.solve_shape(C, a)
    RtR = np.einsum("nji,njk->nik", shape.R, shape.R)
    assert np.abs(RtR - np.eye(3)).max() < 1e-12
    assert np.abs(np.linalg.det(shape.R) - 1).max() < 1e-12
    assert shape.stats["orthogonality_error"] < 1e-12
    R_ref, p_ref = _ambient_reference(C, a, shape.s)
    np.testing.assert_allclose(shape.p, p_ref, atol=1e-9)
    np.testing.assert_allclose(shape.R, R_ref, atol=1e-9)
    # Sixth order: 200 steps already agree with 1000.
    coarse = rod.solve_shape(C, a, shape.s[::5], steps=200)
    np.testing.assert_allclose(coarse.p, shape.p[::5], atol=1e-11)


def _energy(c, a):
    # Simpson on 2001 points: quadrature error ~1e-13 on these smooth shapes.
    from scipy.integrate import simpson
    sh = rod.solve_shape(c, a, steps=2000)
    return 0.5 * simpson(sh.u ** 2 @ c, x=sh.s)


def test_costate_is_the_gradient_of_the_energy_at_the_end():
    # E(a) = V(q(1; a)) and dV/db = mu(1) in body coordinates, so
    # dE/da = mu(1)^T J(1): the costate equations and the Jacobi matrix
    # against finite differences of the energy.
    shape = rod.solve_shape(C, A, jacobi=True)
    grad = shape.mu[-1] @ shape.jacobi[-1]
    eps = 1e-5
    fd = np.array([(_energy(C, A + eps * e) - _energy(C, A - eps * e)) / (2 * eps)
                   for e in np.eye(6)])
    np.testing.assert_allclose(fd, grad, rtol=1e-6, atol=1e-7)


def test_sensitivity_in_costate_and_stiffness_matches_finite_differences():
    s = np.array([0.3, 1.0])
    shape = rod.solve_shape(C, A, s, sensitivity=True)
    theta = np.concatenate([A, C])
    eps = 1e-6
    for j in (0, 4, 6, 8):
        d = np.zeros(9)
        d[j] = eps
        qp = rod.solve_shape((theta + d)[6:], (theta + d)[:6], s).q
        qm = rod.solve_shape((theta - d)[6:], (theta - d)[:6], s).q
        q0inv = np.linalg.inv(shape.q)
        fd = (log_se3(q0inv @ qp) - log_se3(q0inv @ qm)) / (2 * eps)
        np.testing.assert_allclose(fd, shape.sensitivity[:, :, j], atol=1e-8)


def test_shooting_reaches_a_given_placement():
    b = rod.solve_shape(C, A).b
    a, shape, info = rod.shoot(C, b, A + np.array([0.2, -0.1, 0.1, 0.3, -0.2, 0.1]))
    err = np.linalg.norm(log_se3(np.linalg.inv(shape.b) @ b))
    assert err < 1e-10 and info["error"] < 1e-10
    np.testing.assert_allclose(a, A, atol=1e-8)


@pytest.mark.parametrize("a3, a4, stable", [(0.3, -20.0, True), (0.3, -60.0, False)])
def test_stability_of_planar_rods_matches_the_elastica(a3, a4, stable):
    # In the plane (out-of-plane stiffnesses large), the rod is the chapter-2
    # elastica with p(0) = -(a4, a5, a3) and weight c3 / 2.
    c = np.array([100.0, 100.0, 1.0])
    a = np.array([0.0, 0.0, a3, a4, 0.0, 0.0])
    shape = rod.solve_shape(c, a, jacobi=True)
    ref = check_second_order(elastica(1), [0.5], integrate_extremal(
        elastica(1), [0.5], np.zeros(3), -a[[3, 4, 2]]))
    assert rod.is_stable(shape) is stable is ref.is_local_minimum
    found = rod.conjugate_points(shape)
    assert found.size == ref.conjugate_times.size
    np.testing.assert_allclose(found, ref.conjugate_times, atol=2e-3)


def test_out_of_plane_euler_buckling():
    # Nearly straight rod under end load P: the softer bending plane (c2 = 1)
    # buckles at Euler's clamped length 2 pi sqrt(c2 / P) = 0.937 < 1.
    P = 45.0
    shape = rod.solve_shape([1.3, 1.0, 1.0], [0.0, 0.0, 0.1, -P, 0.0, 0.0], jacobi=True)
    assert not rod.is_stable(shape)
    np.testing.assert_allclose(rod.conjugate_points(shape)[0], 2 * np.pi / np.sqrt(P), atol=5e-3)
    light = rod.solve_shape([1.3, 1.0, 1.0], [0.0, 0.0, 0.1, -20.0, 0.0, 0.0], jacobi=True)
    assert rod.is_stable(light)


def test_residual_on_perfect_frames_recovers_stiffnesses():
    shape = rod.solve_shape(C, A, np.linspace(0, 1, 501))
    obs = rod.observation(shape.s, shape.R, shape.p)          # u from the frames alone
    r = invoc.fit(rod.problem(), obs, method="residual", normalization_index=1)
    np.testing.assert_allclose(r.weights, C, atol=1e-8)
    np.testing.assert_allclose(r.extra["initial_costates"][0], A, atol=1e-6)
    assert r.n_forward_solves == 0 and not r.unidentified


def test_residual_pools_observations_in_a_world_frame():
    rng = np.random.default_rng(5)
    base = np.eye(4)
    base[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0] * [1, 1, 1]
    base[:3, :3] *= np.sign(np.linalg.det(base[:3, :3]))
    base[:3, 3] = [0.3, -1.0, 2.0]
    obs = []
    for a in (A, np.array([-1.0, 1.5, 0.5, 2.0, -1.0, 3.0])):
        sh = rod.solve_shape(C, a, np.linspace(0, 1, 301))
        q = base @ sh.q                                         # as a camera would see it
        obs.append(rod.observation(sh.s, q[:, :3, :3], q[:, :3, 3]))
    r = invoc.fit(rod.problem(), obs, method="residual", normalization_index=1)
    np.testing.assert_allclose(r.weights, C, atol=1e-8)


def test_markers_are_refused_by_the_residual_method():
    m = rod.markers(np.linspace(0.1, 1, 6), np.zeros((6, 3)))
    with pytest.raises(ValueError, match="reconstruct"):
        invoc.fit(rod.problem(), m, method="residual")


def _ambient_residual_weights(shape_fn, intervals=8, degree=6):
    """The residual method of section 2.2 on the generic 12-state problem.

    ``r = [phi_x^T c + f_x^T P + P'; phi_u^T c + f_u^T P]`` with ``P`` a
    continuous piecewise polynomial (Lobatto nodes), Gauss quadrature, and
    ``min_P |r|^2`` by a dense minimum-norm least squares: the six costate
    directions the invariants ``R^T R`` leave free cost nothing and change
    nothing.  Returns the weights with ``c2 = 1``.
    """
    from invoc.ioc._residual_direct import reference_tables
    problem = rod.ambient_problem()
    n, k = 12, 3
    xi, wq, _, L, D = reference_tables(degree, degree + 1)
    edges = np.linspace(0, 1, intervals + 1)
    h = np.diff(edges)
    t = (edges[:-1, None] + 0.5 * h[:, None] * (xi[None, :] + 1)).ravel()
    sh = shape_fn(t)
    traj = rod.ambient_trajectory(sh)
    jac = problem.eval_jacobians(t, traj.x, traj.u)
    nodes = intervals * degree + 1
    rows_c, rows_p = [], []
    for e in range(intervals):
        for g in range(xi.size):
            j = e * xi.size + g
            w = np.sqrt(0.5 * h[e] * wq[g])
            Bp = np.zeros((n + 3, n * nodes))
            for a in range(degree + 1):
                col = slice(n * (e * degree + a), n * (e * degree + a + 1))
                Bp[:n, col] += L[g, a] * jac["fx"][j].T + D[g, a] * 2 / h[e] * np.eye(n)
                Bp[n:, col] += L[g, a] * jac["fu"][j].T
            rows_p.append(w * Bp)
            rows_c.append(w * np.vstack([jac["phix"][j].T, jac["phiu"][j].T]))
    Ac, Ap = np.vstack(rows_c), np.vstack(rows_p)
    proj = Ac - Ap @ np.linalg.lstsq(Ap, Ac, rcond=1e-12)[0]
    Rf = np.linalg.qr(proj, mode="r")
    # c2 = 1: minimize |Rf[:, [0, 2]] c_free + Rf[:, 1]|.
    free = np.linalg.lstsq(Rf[:, [0, 2]], -Rf[:, 1], rcond=None)[0]
    return np.array([free[0], 1.0, free[1]])


def test_ambient_coordinate_twin_gives_the_same_stiffnesses():
    a = np.array([0.4, -1.0, 1.5, -0.5, 2.0, -1.0])
    twin = _ambient_residual_weights(lambda t: rod.solve_shape(C, a, t))
    fast = invoc.fit(rod.problem(), rod.observation(*_frames(C, a)), method="residual")
    np.testing.assert_allclose(twin, C, atol=1e-7)
    np.testing.assert_allclose(fast.weights, twin, atol=1e-7)


def _frames(c, a, n=401):
    sh = rod.solve_shape(c, a, np.linspace(0, 1, n))
    return sh.s, sh.R, sh.p
