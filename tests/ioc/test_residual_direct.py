"""The direct transcription of the residual problem against a slow, explicit NumPy twin.

The twin builds the weighted residual matrix ``[A_c | A_p]`` of the same
discretization row by row (one ``problem.eval_jacobians`` call per quadrature
node, the costate basis written out by hand), eliminates the costate by a
dense QR factorization (``H = |(I - Q Q^T) A_c|^2``) and solves the costate
by back substitution.  The fast path (vectorized blocks, banded Cholesky,
corrected semi-normal equations) must agree with it to 1e-9.
"""

from __future__ import annotations

import numpy as np
import pytest
from _residual_cases import elastica_observation

from invoc import Trajectory, solve_forward
from invoc.ioc._residual_blocks import GROUP, BlockEvaluator
from invoc.ioc._residual_direct import (_assemble_banded, _spd_inverse, reduce_direct,
                                        reference_tables)
from invoc.systems import linear_quadratic, unicycle


def dense_twin(problem, obs, breaks, d, q, transversality, eta=None):
    n, m, k = problem.n_states, problem.n_inputs, problem.n_basis
    xi, wq, lob, L, D = reference_tables(d, q)
    Ni = len(breaks) - 1
    n_nodes = Ni * d + 1
    Cbar = np.vstack([np.eye(n), np.zeros((m, n))])
    rows_c, rows_p = [], []
    for i in range(Ni):
        a, b = breaks[i], breaks[i + 1]
        half = 0.5 * (b - a)
        for j in range(q):
            t = np.array([a + half * (xi[j] + 1.0)])
            x, u = obs.state_at(t), obs.input_at(t)
            J = problem.eval_jacobians(t, x, u)
            Abar = np.vstack([J["phix"][0].T, J["phiu"][0].T])
            Bbar = np.vstack([J["fx"][0].T, J["fu"][0].T])
            sw = np.sqrt(half * wq[j])
            Rp = np.zeros((n + m, n_nodes * n))
            for node in range(d + 1):
                g = i * d + node
                Rp[:, g * n:(g + 1) * n] += sw * (L[j, node] * Bbar + D[j, node] / half * Cbar)
            rows_c.append(sw * Abar)
            rows_p.append(Rp)
            if eta is not None:
                phi = problem.eval_basis(t, x, u)[0]
                f = problem.eval_dynamics(t, x, u)[0]
                rp = np.zeros((1, n_nodes * n))
                for node in range(d + 1):
                    g = i * d + node
                    rp[0, g * n:(g + 1) * n] += sw * eta * L[j, node] * f
                rows_c.append(sw * eta * phi[None, :])
                rows_p.append(rp)
    Ac, Ap = np.vstack(rows_c), np.vstack(rows_p)
    # p_i(tf) = 0 for the masked components: drop their last-node columns.
    mask = np.broadcast_to(np.asarray(transversality, bool), (n,))
    keep = np.ones(n_nodes * n, bool)
    keep[(n_nodes - 1) * n + np.flatnonzero(mask)] = False
    Q, R = np.linalg.qr(Ap[:, keep])
    res = Ac - Q @ (Q.T @ Ac)
    P = np.zeros((n_nodes * n, k))
    P[keep] = -np.linalg.solve(R, Q.T @ Ac)
    return res.T @ res, P.reshape(n_nodes, n, k)


@pytest.fixture(scope="module")
def unicycle_short():
    problem = unicycle()
    traj = solve_forward(problem, [1.0, 0.6, 0.3, 0.8], [1.5, -2.0, 0.7])
    t = np.linspace(0.0, 10.0, 16)
    return problem, Trajectory(t, traj.state_at(t), traj.input_at(t))


@pytest.mark.parametrize("transversality", [False, True, np.array([True, False, True])])
@pytest.mark.parametrize("d,q", [(1, 2), (3, 4), (4, 6)])
def test_matches_dense_twin(unicycle_short, d, q, transversality):
    problem, obs = unicycle_short
    red = reduce_direct(BlockEvaluator(problem), obs, obs.t, d, q, transversality, None)
    H, P = dense_twin(problem, obs, obs.t, d, q, transversality)
    np.testing.assert_allclose(red.H, H, rtol=0, atol=1e-9 * np.abs(H).max())
    np.testing.assert_allclose(red.costate_map, P, rtol=0, atol=1e-9 * np.abs(P).max())


def test_matches_dense_twin_with_hamiltonian_row(unicycle_short):
    problem, obs = unicycle_short
    red = reduce_direct(BlockEvaluator(problem), obs, obs.t, 3, 4, False, 0.7)
    H, P = dense_twin(problem, obs, obs.t, 3, 4, False, eta=0.7)
    np.testing.assert_allclose(red.H, H, rtol=0, atol=1e-9 * np.abs(H).max())
    np.testing.assert_allclose(red.costate_map, P, rtol=0, atol=1e-9 * np.abs(P).max())


def test_matches_dense_twin_time_varying_nonuniform():
    """Time-varying basis (elastica) on an irregular mesh."""
    problem, obs = elastica_observation([1.0, 0.3, 0.5, 0.2, 0.7], np.array([1.0, -0.5, 2.0]),
                                        samples=41)
    rng = np.random.default_rng(0)
    breaks = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 9)]))
    red = reduce_direct(BlockEvaluator(problem), obs, breaks, 3, 5, False, None)
    H, P = dense_twin(problem, obs, breaks, 3, 5, False)
    np.testing.assert_allclose(red.H, H, rtol=0, atol=1e-9 * np.abs(H).max())
    np.testing.assert_allclose(red.costate_map, P, rtol=0, atol=1e-9 * np.abs(P).max())


def test_schur_and_residual_forms_agree(unicycle_short):
    problem, obs = unicycle_short
    ev = BlockEvaluator(problem)
    a = reduce_direct(ev, obs, obs.t, 3, 4, True, None, form="schur", refinements=0)
    b = reduce_direct(ev, obs, obs.t, 3, 4, True, None, form="residual", refinements=2)
    np.testing.assert_allclose(a.H, b.H, rtol=0, atol=1e-9 * np.abs(b.H).max())
    # The factor is a factor.
    np.testing.assert_allclose(b.R.T @ b.R, b.H, rtol=1e-14, atol=1e-14 * np.abs(b.H).max())
    assert np.allclose(b.R, np.triu(b.R))


def test_costate_interpolant_reproduces_nodes(unicycle_short):
    problem, obs = unicycle_short
    red = reduce_direct(BlockEvaluator(problem), obs, obs.t, 4, 5, True, None)
    c = np.array([1.0, 0.6, 0.3, 0.8])
    pp = red.costate_interpolant(c)
    _, _, lob, _, _ = reference_tables(4, 5)
    P = red.costate_map @ c
    # Node g = i*d + a sits at the Lobatto point a of interval i.
    i, a = 7, 2
    b0, b1 = obs.t[i], obs.t[i + 1]
    t_node = b0 + 0.5 * (b1 - b0) * (lob[a] + 1.0)
    np.testing.assert_allclose(pp(t_node), P[i * 4 + a], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(pp(obs.t), P[::4], rtol=1e-12, atol=1e-13)


def test_spd_inverse_matches_numpy_and_names_the_first_failing_pivot():
    """The entry-by-entry batched inverse against numpy.linalg.inv block by block,
    and its error: the interval of the first pivot (in elimination order) at
    rounding level, as a block-by-block Cholesky would stop there first."""
    rng = np.random.default_rng(11)
    for s in (1, 3, 6, 9):
        X = rng.standard_normal((40, s, s + 3)) * 10.0 ** rng.uniform(-2, 3, (40, 1, 1))
        K = X @ X.transpose(0, 2, 1)
        ref = np.linalg.inv(K)
        inv = _spd_inverse(K, float(np.abs(K).max()))
        np.testing.assert_allclose(inv, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
    K = K[:, :6, :6].copy()
    # Block 3 loses rank in its last pivot, block 10 has a negative first pivot:
    # elimination meets block 10's first.
    Y = rng.standard_normal((6, 5))
    K[3] = Y @ Y.T
    K[10, 0, 0] = -1.0
    with pytest.raises(np.linalg.LinAlgError, match="interval 10 "):
        _spd_inverse(K, float(np.abs(K).max()))
    K[10] = K[11]
    with pytest.raises(np.linalg.LinAlgError, match="interval 3 "):
        _spd_inverse(K, float(np.abs(K).max()))


def test_banded_assembly_matches_dense():
    rng = np.random.default_rng(3)
    Ni, blk, step = 5, 8, 6          # d = 3, n = 2: blocks overlap in 2 rows
    Kb = rng.normal(size=(Ni, blk, blk))
    Kb = Kb + Kb.transpose(0, 2, 1)
    size = Ni * step + (blk - step)
    dense = np.zeros((size, size))
    for i in range(Ni):
        dense[i * step:i * step + blk, i * step:i * step + blk] += Kb[i]
    ab = _assemble_banded(Kb, step, size)
    u = blk - 1
    for r in range(size):
        for c in range(r, min(size, r + u + 1)):
            assert ab[u + r - c, c] == dense[r, c]


@pytest.mark.parametrize("system", ["lqr", "unicycle"])
@pytest.mark.parametrize("N", [1, 37, 2500])
@pytest.mark.parametrize("group", [1, GROUP, 64])
def test_blocks_match_problem_jacobians(system, N, group):
    """Against ``problem.eval_jacobians`` (CasADi's own mapped call, one sample
    per lane): LQR has a constant Bbar (broadcast), the unicycle none; 2500
    samples span two chunks; 1, 37 and 2500 samples leave the last lanes of a
    group padded."""
    rng = np.random.default_rng(2)
    if system == "lqr":
        problem = linear_quadratic(rng.normal(size=(3, 3)), rng.normal(size=(3, 2)))
    else:
        problem = unicycle()
    n, m = problem.n_states, problem.n_inputs
    ev = BlockEvaluator(problem, group=group)
    assert ev.constant == ((False, True) if system == "lqr" else (False, False))
    t = rng.uniform(0, 10, N)
    x, u = rng.normal(size=(N, n)), rng.normal(size=(N, m))
    J = problem.eval_jacobians(t, x, u)
    for hamiltonian in (False, True):
        abar, bbar, phi, f = ev(t, x, u, hamiltonian=hamiltonian)
        np.testing.assert_array_equal(abar[:, :n], J["phix"].transpose(0, 2, 1))
        np.testing.assert_array_equal(abar[:, n:], J["phiu"].transpose(0, 2, 1))
        np.testing.assert_array_equal(bbar[:, :n], J["fx"].transpose(0, 2, 1))
        np.testing.assert_array_equal(bbar[:, n:], J["fu"].transpose(0, 2, 1))
        if hamiltonian:
            np.testing.assert_array_equal(phi, problem.eval_basis(t, x, u))
            np.testing.assert_array_equal(f, problem.eval_dynamics(t, x, u))
        else:
            assert phi is None and f is None
    j = N // 2
    a1, b1, p1, f1 = ev.at(t[j], x[j], u[j])
    np.testing.assert_array_equal(a1, abar[j])
    np.testing.assert_array_equal(b1, bbar[j])
    np.testing.assert_array_equal(p1, phi[j])
    import pickle
    ev2 = pickle.loads(pickle.dumps(ev))
    assert ev2.group == group
    np.testing.assert_array_equal(ev2(t, x, u)[0], abar)
    # The outputs are fresh arrays: a later call does not overwrite them.
    before = abar.copy()
    ev(t + 1.0, x + 1.0, u + 1.0)
    np.testing.assert_array_equal(abar, before)


@pytest.mark.parametrize("group", [0, 3, 128, 2.5])
def test_block_evaluator_rejects_bad_group(group):
    with pytest.raises(ValueError, match="group"):
        BlockEvaluator(unicycle(), group=group)


def test_mesh_tables_cached_and_reused_exactly(unicycle_short):
    """The quadrature and B-spline tables cached per mesh give the values the
    trajectory's own interpolants give, and a fit with them equals one that
    builds everything afresh."""
    from invoc.ioc import _residual_direct as rd
    problem, obs = unicycle_short
    rd._QUADRATURES.clear()
    quad = rd._quadrature(obs.t, 3, 3)
    assert rd._quadrature(obs.t.copy(), 3, 3) is quad          # keyed by value
    assert rd._quadrature(obs.t, 3, 4) is not quad
    # Another observation on the same sample times, different values.
    other = Trajectory(obs.t, obs.x[::-1].copy(), obs.u + 0.3)
    for traj in (obs, other, obs):
        xq, uq = rd._samples_at(traj, quad)
        np.testing.assert_allclose(xq, traj.state_at(quad.tq), rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(uq, traj.input_at(quad.tq), rtol=1e-14, atol=1e-14)
    assert any(not isinstance(v, bool) and hasattr(v, "tocsr") for v in quad.tables.values())
    ev = BlockEvaluator(problem)
    warm = reduce_direct(ev, other, other.t, 3, 3, True, None)
    rd._QUADRATURES.clear()
    cold = reduce_direct(ev, other, other.t, 3, 3, True, None)
    np.testing.assert_allclose(warm.H, cold.H, rtol=0, atol=1e-12 * np.abs(cold.H).max())
    np.testing.assert_allclose(warm.costate_map, cold.costate_map, rtol=0,
                               atol=1e-12 * np.abs(cold.costate_map).max())
    # A solver's trajectory keeps its own (non-B-spline) interpolant.
    solved = solve_forward(problem, [1.0, 0.6, 0.3, 0.8], [1.5, -2.0, 0.7])
    q2 = rd._quadrature(solved.t, 3, 3)
    for _ in range(2):
        xq, _ = rd._samples_at(solved, q2)
        np.testing.assert_array_equal(xq, solved.state_at(q2.tq))
    assert all(isinstance(v, bool) or not hasattr(v, "tocsr") for v in q2.tables.values())


def test_bspline_tables_per_mesh_are_bounded(unicycle_short):
    """Trajectories on one mesh but with their own knots keep at most
    BSPLINE_TABLES entries, and each is still evaluated exactly."""
    from scipy.interpolate import BSpline

    from invoc.ioc import _residual_direct as rd
    _, obs = unicycle_short
    quad = rd._quadrature(obs.t, 3, 3)
    rng = np.random.default_rng(1)
    for _ in range(3 * rd.BSPLINE_TABLES):
        inner = np.sort(rng.uniform(obs.t0, obs.tf, 6))
        knots = np.r_[[obs.t0] * 4, inner, [obs.tf] * 4]
        xs = BSpline(knots, rng.normal(size=(10, 3)), 3)
        us = BSpline(knots, rng.normal(size=(10, 1)), 3)
        traj = Trajectory.from_interpolants(obs.t, xs(obs.t), us(obs.t), None, xs, us, None,
                                            quad_points=4, breaks=obs.t)
        for _ in range(2):
            xq, uq = rd._samples_at(traj, quad)
            np.testing.assert_allclose(xq, xs(quad.tq), rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(uq, us(quad.tq), rtol=1e-13, atol=1e-13)
        assert sum(key[0] == "bspline" for key in quad.tables) <= rd.BSPLINE_TABLES


def test_threads_sharing_an_evaluator_get_their_own_blocks(monkeypatch, run_in_threads):
    # An evaluator is cached on its problem and threads may share it.  Two threads
    # evaluate different observations, each held just before its mapped call until
    # the other has written its inputs (where one set of buffers for both would
    # have evaluated one thread's samples into the other's outputs); each must get
    # exactly what it gets alone.  Likewise for the single-sample call (``at``,
    # the Riccati solver's right-hand side).
    import threading
    from invoc.ioc import _residual_blocks
    problem = unicycle()
    ev = BlockEvaluator(problem)
    rng = np.random.default_rng(3)
    data = [(np.sort(rng.uniform(0, 10, 300)), rng.normal(size=(300, 3)),
             rng.normal(size=(300, 1))) for _ in range(2)]
    alone = [ev(*d) for d in data]
    single = [(1.5, np.array([0.3, -1.0, 2.0]), np.array([0.7])),
              (4.0, np.array([-2.0, 0.5, 0.1]), np.array([-1.2]))]
    single_alone = [tuple(a.copy() for a in ev.at(*s)) for s in single]

    barrier = threading.Barrier(2, timeout=30)
    original = _residual_blocks._Call.__call__

    def held(self):
        if threading.current_thread().name.startswith("worker"):
            barrier.wait()
        original(self)
    monkeypatch.setattr(_residual_blocks._Call, "__call__", held)
    out = run_in_threads(lambda i: (ev(*data[i]), tuple(a.copy() for a in ev.at(*single[i]))),
                         2, names=["worker0", "worker1"])
    for i in range(2):
        for got, ref in zip(out[i][0][:2], alone[i][:2]):
            np.testing.assert_array_equal(got, ref)
        for got, ref in zip(out[i][1], single_alone[i]):
            np.testing.assert_array_equal(got, ref)


def test_threads_fitting_observations_of_one_problem_get_their_own_fits(run_in_threads):
    # Whole residual fits from two threads at once, on one problem (its cached
    # evaluator) and one sample grid (the cached mesh tables), ten times each: every
    # fit equals the same fit alone (weights, H and the costate).
    from invoc import fit
    problem = unicycle()
    t = np.linspace(0.0, 10.0, 400)
    obs = [solve_forward(problem, w, x0, method="indirect") for w, x0 in (
        ([1.0, 0.6, 0.3, 0.8], [1.5, -2.0, 0.7]), ([1.0, 0.2, 0.9, 0.4], [-1.0, 1.0, 0.3]))]
    obs = [Trajectory(t, o.state_at(t), o.input_at(t)) for o in obs]
    alone = [fit(problem, o, method="residual") for o in obs]
    out = run_in_threads(lambda i: [fit(problem, obs[i], method="residual")
                                    for _ in range(10)], 2)
    for i in range(2):
        assert len(out[i]) == 10
        for r in out[i]:
            np.testing.assert_array_equal(r.weights, alone[i].weights)
            np.testing.assert_array_equal(r.extra["H"], alone[i].extra["H"])
            np.testing.assert_array_equal(r.costates[0].costate, alone[i].costates[0].costate)
