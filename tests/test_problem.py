"""OptimalControlProblem: compilation, vectorized evaluation, bad input.

References: the Jacobians are checked against hand-derived closed forms of
the unicycle (eq. 2.48) and against central finite differences of the user's
own callables for a time-varying problem.
"""

import casadi as ca
import numpy as np
import pytest

from invoc import OptimalControlProblem
from invoc.systems import elastica, unicycle


def test_unicycle_jacobians_match_closed_form():
    problem = unicycle()
    rng = np.random.default_rng(0)
    N = 50
    t = np.linspace(0, 10, N)
    x = rng.normal(size=(N, 3))
    u = rng.normal(size=(N, 1))
    J = problem.eval_jacobians(t, x, u)
    fx = np.zeros((N, 3, 3))
    fx[:, 0, 2] = -np.sin(x[:, 2])
    fx[:, 1, 2] = np.cos(x[:, 2])
    np.testing.assert_allclose(J["fx"], fx, atol=1e-15)
    np.testing.assert_allclose(J["fu"], np.broadcast_to([[0.0], [0.0], [1.0]], (N, 3, 1)))
    phix = np.zeros((N, 4, 3))
    for i in range(3):
        phix[:, i, i] = 2 * x[:, i]
    np.testing.assert_allclose(J["phix"], phix, atol=1e-15)
    np.testing.assert_allclose(J["phiu"][:, 3, 0], 2 * u[:, 0])
    f = problem.eval_dynamics(t, x, u)
    np.testing.assert_allclose(f, np.column_stack([np.cos(x[:, 2]), np.sin(x[:, 2]), u[:, 0]]))


def test_time_varying_basis_finite_differences():
    problem = elastica()
    rng = np.random.default_rng(1)
    N = 7
    t = rng.uniform(0, 1, N)
    x = rng.normal(size=(N, 3))
    u = rng.normal(size=(N, 1))
    J = problem.eval_jacobians(t, x, u)
    eps = 1e-6
    phi_p = problem.eval_basis(t, x, u + eps)
    phi_m = problem.eval_basis(t, x, u - eps)
    np.testing.assert_allclose(J["phiu"][:, :, 0], (phi_p - phi_m) / (2 * eps), rtol=1e-7)
    # sigma(t) of eq. (2.50) with k = 5, times u^2.
    s = np.column_stack([np.ones(N), 1 + np.sin(2 * np.pi * t), 1 + np.sin(4 * np.pi * t),
                         1 + np.cos(2 * np.pi * t), 1 + np.cos(4 * np.pi * t)])
    np.testing.assert_allclose(problem.eval_basis(t, x, u), s * u ** 2, rtol=1e-14)


def test_pontryagin_quantities_shapes_and_values():
    problem = unicycle()
    N = 5
    t = np.zeros(N)
    x = np.tile([0.1, 0.2, 0.3], (N, 1))
    u = np.full((N, 1), 0.4)
    p = np.tile([1.0, 2.0, 3.0], (N, 1))
    c = np.array([1.0, 2.0, 3.0, 4.0])
    P = problem.eval_pontryagin(t, x, u, p, c)
    assert P["Huu"].shape == (N, 1, 1)
    assert P["Hux"].shape == (N, 1, 3)
    # H_u = 2 c4 u + p3; H_uu = 2 c4; -H_x = -(2 c_i x_i) - p^T f_x
    np.testing.assert_allclose(P["Hu"][:, 0], 2 * 4 * 0.4 + 3.0)
    np.testing.assert_allclose(P["Huu"][:, 0, 0], 8.0)
    pdot3 = -(2 * 3 * 0.3) - (1.0 * -np.sin(0.3) + 2.0 * np.cos(0.3))
    np.testing.assert_allclose(P["pdot"][:, 2], pdot3)


@pytest.mark.parametrize("kwargs, match", [
    (dict(n_states=0), "n_states"),
    (dict(n_inputs=1.5), "n_inputs"),
    (dict(tf=-1.0), "tf must be greater"),
    (dict(tf=np.inf), "finite"),
    (dict(terminal="open"), "terminal"),
    (dict(state_names=["a", "b"]), "state_names"),
    (dict(input_bounds=([1.0], [0.0])), "input_bounds"),
])
def test_bad_arguments(kwargs, match):
    base = dict(dynamics=lambda t, x, u: [u[0]], basis=lambda t, x, u: [x[0] ** 2, u[0] ** 2],
                n_states=1, n_inputs=1, tf=1.0)
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        OptimalControlProblem(**base)


def test_bad_callables():
    with pytest.raises(ValueError, match="dynamics returned 2 components"):
        OptimalControlProblem(lambda t, x, u: [u[0], u[0]], lambda t, x, u: [u[0] ** 2], 1, 1, 1.0)
    with pytest.raises(ValueError, match="basis must return a vector"):
        OptimalControlProblem(lambda t, x, u: [u[0]],
                              lambda t, x, u: ca.vertcat(ca.horzcat(u, u), ca.horzcat(u, u)),
                              1, 1, 1.0)
    free = ca.SX.sym("a")
    with pytest.raises(ValueError, match="depend only on their arguments"):
        OptimalControlProblem(lambda t, x, u: [u[0] * free], lambda t, x, u: [u[0] ** 2],
                              1, 1, 1.0)
    problem = unicycle()
    with pytest.raises(ValueError, match="weights must have length n_basis=4"):
        problem.check_weights([1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        problem.check_state([np.nan, 0, 0], "x0")


def test_with_basis_keeps_everything_but_the_basis():
    # The perturbed costs of section 2.4.3 extend the basis this way.
    problem = OptimalControlProblem(
        lambda t, x, u: [x[1], u[0]], lambda t, x, u: [x[0] ** 2, u[0] ** 2], 2, 1, "free",
        tf_bounds=(1.0, 5.0), terminal=("fixed", "free"), input_bounds=([-2.0], [3.0]),
        state_names=["q", "v"], name="cart")
    wider = problem.with_basis(lambda t, x, u: [*problem.basis_function(t, x, u), x[1] ** 2])
    assert wider.n_basis == 3 and wider.name == "cart"
    assert (wider.tf, wider.tf_bounds, wider.terminal) == (None, (1.0, 5.0), ("fixed", "free"))
    assert wider.state_names == ("q", "v")
    np.testing.assert_array_equal(wider.input_bounds[0], [-2.0])
    np.testing.assert_array_equal(wider.input_bounds[1], [3.0])
    t, x, u = np.array([0.5]), np.array([[2.0, -1.0]]), np.array([[0.5]])
    np.testing.assert_allclose(wider.eval_basis(t, x, u), [[4.0, 0.25, 1.0]])
    np.testing.assert_allclose(wider.eval_dynamics(t, x, u), problem.eval_dynamics(t, x, u))
    # The compile layer: one bounded cache per problem, shared by mapped().
    assert wider.mapped("phi", 7) is wider.mapped("phi", 7)
    assert wider.cache_count("mapped") >= 1 and problem.cache_count("mapped") >= 1
    assert set(wider.symbols) == {"t", "x", "u", "p", "c", "f", "phi"}
    with pytest.warns(DeprecationWarning, match="use .mapped"):
        assert wider._mapped("phi", 7) is wider.mapped("phi", 7)


def test_cache_is_bounded_per_group_least_recently_used_out():
    from invoc.problem import CACHE_SIZE
    problem = unicycle()
    builds = []

    def build(i):
        builds.append(i)
        return i
    problem.cache(("keep", 0), lambda: "nlp")
    for i in range(CACHE_SIZE + 5):
        assert problem.cache(("churn", i), lambda i=i: build(i)) == i
        problem.cache(("churn", 0), lambda: build("again"))    # 0 stays most recent
    assert problem.cache_count("churn") == CACHE_SIZE
    assert "again" not in builds                     # never evicted, never rebuilt
    problem.cache(("churn", 1), lambda: build("rebuilt"))   # evicted long ago
    assert builds[-1] == "rebuilt"
    assert problem.cache(("keep", 0), lambda: "other") == "nlp"   # another group: untouched
