"""The lab-like cable's loaded rod and the integration guard (issue 12).

References, independent of the code under test: the unloaded rod of
:func:`invoc.systems.rod.solve_shape` (Magnus steps on the group, its own
variational equations) for the loaded rod with the load set to zero; central
finite differences of the loaded end placement (the slow twin ``_fd_jacobi``)
for its exact Jacobi matrix; SciPy's own dense output for the all-segments
evaluation of the costate.
"""

import time

import numpy as np
import pytest

from invoc.errors import ForwardSolveError
from invoc.systems import rod
from invoc.systems.rod import _cable, _shape

C = np.array([0.77, 1.0, 1.1])
A = np.array([0.5, -2.0, 3.0, -1.0, 4.0, -2.0])
S = np.linspace(0.0, 1.0, 21)


def test_loaded_rod_without_load_is_the_rod():
    loaded = _cable.loaded_shape(C, A, S, 0.0, jacobi=True)
    ref = rod.solve_shape(C, A, S, jacobi=True)
    np.testing.assert_allclose(loaded.p, ref.p, atol=1e-10)
    np.testing.assert_allclose(loaded.R, ref.R, atol=1e-10)
    np.testing.assert_allclose(loaded.jacobi, ref.jacobi, atol=1e-9)


def test_loaded_jacobi_matrix_matches_finite_differences():
    exact = _cable.loaded_shape(C, A, S, 0.5, jacobi=True)
    base, fd = _cable._fd_jacobi(C, A, S, 0.5, (0.0, 0.0, 1.0))
    np.testing.assert_allclose(exact.p, base.p, atol=1e-12)
    # Central differences with eps = 1e-6: error ~ eps^2 * |q'''| + rounding / eps.
    np.testing.assert_allclose(exact.jacobi, fd, atol=1e-7)
    assert exact.stats["orthogonality_error"] < 1e-10


def test_loaded_shooting_reaches_the_gripper_placement():
    b = rod.solve_shape(C, A).b
    a = _cable.shoot_loaded(C, b, A, 0.5)
    sh = _cable.loaded_shape(C, a, np.array([0.0, 1.0]), 0.5)
    assert np.linalg.norm(_cable._placement_error(sh, b)) < 1e-10
    assert np.linalg.norm(a - A) > 1e-2          # the weight changed the costate


def test_dense_values_equal_scipys_dense_output():
    y0 = np.concatenate([A, np.hstack([np.eye(6), np.zeros((6, 3))]).ravel(), np.zeros(54)])
    sol, _ = _shape._integrate(C, y0, True, None, 1e-12, 4.0)
    t = np.sort(np.r_[np.random.default_rng(0).uniform(0, 1, 500), 0.0, 1.0, sol.ts[3]])
    np.testing.assert_array_equal(_shape.dense_values(sol, t), sol(t).T)
    np.testing.assert_array_equal(_shape.dense_values(sol, t, slice(0, 6)), sol(t).T[:, :6])


def test_a_near_zero_stiffness_fails_fast_instead_of_integrating_for_hours():
    # The corner a max-margin cone program proposes: two stiffnesses 1e-6.
    start = time.process_time()
    with pytest.raises(ForwardSolveError, match="right-hand-side evaluations") as info:
        rod.solve_shape([1e-6, 1e-6, 1.0], A, jacobi=True)
    assert info.value.status == "max_nfev"
    assert time.process_time() - start < 30        # the guard's budget, not hours
    # A legitimate stiff rod within the budget still solves.
    assert rod.solve_shape([0.1, 0.1, 1.0], A).stats["nfev"] < _shape.MAX_NFEV
