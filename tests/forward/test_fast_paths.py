"""The copy-free and precomputed paths around each collocation solve, held to slow twins.

Every forward solve of the bi-level IOC methods goes through these paths
(tens of thousands per Table 2.1): the IPOPT call through CasADi's buffer
interface, the stall monitor's buffer callback, the mapped dynamics and
basis through buffers, and the per-grid tables of ``LGRGrid.piecewise``.
Each is held here to the straightforward computation it replaces: exactly
(the same doubles), since the bi-level searches compare objective values
and must follow the same paths.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.interpolate import PPoly

from invoc import solve_forward
from invoc._interrupt import solve_nlp
from invoc.forward import collocation
from invoc.forward._stall import (STALL_STATUS, UNBOUNDED_STATUS, StallMonitor,
                                  constraint_violation)
from invoc._casadi_buffers import BufferedFunction
from invoc.problem import call_buffered, call_dm
from invoc.systems import double_integrator, unicycle


class _DMStallMonitor(StallMonitor):
    """The monitor through CasADi's DM interface (``eval`` with ``ca.norm_inf``)."""

    def has_eval_buffer(self):
        return False


def _vectors():
    rng = np.random.default_rng(3)
    yield np.zeros(0)
    yield np.array([-0.0])
    yield np.array([np.nan])
    yield np.array([np.nan, -3.0, np.nan])
    yield np.array([1.0, np.inf, np.nan])
    yield np.array([-np.inf, 2.0])
    for size in (1, 7, 300):
        v = rng.standard_normal(size) * 10.0 ** rng.integers(-300, 300, size)
        v[rng.random(size) < 0.1] = np.nan
        yield v


def test_constraint_violation_is_casadi_norm_inf():
    for v in _vectors():
        expected = float(ca.norm_inf(ca.DM(v))) if v.size else 0.0
        assert constraint_violation(v) == expected, v


def _feed_both(pairs, ng, window):
    """Stop flags of the DM interface and of the buffer interface on the same iterates."""
    dm, buf = StallMonitor(ng), StallMonitor(ng)
    dm.reset(window)
    buf.reset(window)
    flags_dm, flags_buf = [], []
    for f, g in pairs:
        flags_dm.append(dm.eval([ca.DM(), ca.DM(f), ca.DM(g)])[0])
        out = np.zeros(1)
        assert buf.eval_buffer((memoryview(np.zeros(0)), memoryview(np.array([f])),
                                memoryview(np.ascontiguousarray(g))),
                               (memoryview(out),)) == 0
        flags_buf.append(int(out[0]))
    return flags_dm, flags_buf, dm, buf


def test_buffer_and_dm_monitor_take_the_same_decisions():
    rng = np.random.default_rng(5)
    ng = 6
    # Slowly shrinking, cycling and NaN-polluted violations with a noisy objective.
    pairs = []
    for i in range(400):
        g = rng.standard_normal(ng) * (0.99 ** i if i < 150 else 0.3)
        if i % 17 == 0:
            g[i % ng] = np.nan
        pairs.append((float(10.0 - 0.01 * min(i, 150) + rng.standard_normal() * 1e-3), g))
    flags_dm, flags_buf, dm, buf = _feed_both(pairs, ng, window=25)
    assert flags_dm == flags_buf
    assert 1 in flags_buf, "the sequence must make the monitor stop"
    assert (dm.longest, dm.stopped) == (buf.longest, buf.stopped)


# Found by a search over negative weights: without the monitor IPOPT runs to max_iter
# (1000) on both; the first stalls (a 20-iteration window stops it at iteration 244),
# the second is unbounded below (the objective floor stops it at iteration 65).
_FAILING = {
    "stall": (np.array([1.0, 0.5, -3.0, 0.3]), {"stall_iterations": 20}, STALL_STATUS),
    "floor": (np.array([1.0, 0.5, 0.8, -0.3]), {"objective_floor": -1e3}, UNBOUNDED_STATUS),
}


@pytest.mark.parametrize("case", sorted(_FAILING))
def test_a_failing_solve_stops_at_the_same_iteration_as_with_the_dm_monitor(case,
                                                                            monkeypatch):
    c, options, status = _FAILING[case]
    x0 = np.array([1.0, -1.0, 0.5])
    kw = dict(intervals=10, degree=4, raise_on_failure=False, **options)
    fast = solve_forward(unicycle(4.0), c, x0, **kw)
    monkeypatch.setattr(collocation, "StallMonitor", _DMStallMonitor)
    slow = solve_forward(unicycle(4.0), c, x0, **kw)
    for tr in (fast, slow):
        assert tr.stats.status == status and not tr.stats.success
    assert 1 < fast.stats.iterations < 1000
    assert fast.stats.iterations == slow.stats.iterations
    assert fast.stats.extra["longest_stall"] == slow.stats.extra["longest_stall"]
    np.testing.assert_array_equal(fast.x, slow.x)
    np.testing.assert_array_equal(fast.u, slow.u)
    np.testing.assert_array_equal(fast.costate, slow.costate)


@pytest.mark.parametrize("monitored", [False, True])
def test_buffered_solve_is_the_solver_call(monitored):
    problem = unicycle(4.0)
    mesh = collocation.Mesh.make(10, 4)
    tr, _ = collocation.get_transcription(problem, mesh, collocation.DEFAULT_IPOPT_OPTIONS,
                                          monitored)
    x0 = np.array([1.0, -1.0, 0.5])
    c = np.array([1.0, 0.5, 0.8, 0.3])
    lbx, ubx = tr.bounds(problem, x0, None)
    args = {"x0": tr.guess(problem, x0, None, None), "p": c, "lbx": lbx, "ubx": ubx,
            "lbg": 0.0, "ubg": 0.0}
    for warm in (False, True):
        if tr.monitor is not None:
            tr.monitor.reset(10**6)
        sol, st = tr.solve(args)
        if tr.monitor is not None:
            tr.monitor.reset(10**6)
        ref, st_ref = solve_nlp(tr.solver, **args)
        for name in ca.nlpsol_out():
            np.testing.assert_array_equal(sol[name], np.asarray(ref[name]).ravel())
        assert (st["iter_count"], st["return_status"], st["success"]) == \
            (st_ref["iter_count"], st_ref["return_status"], st_ref["success"])
        # A warm start from that point, multipliers included.
        args = {**args, "x0": sol["x"] * 1.01, "lam_x0": sol["lam_x"], "lam_g0": sol["lam_g"],
                "p": c * 1.1}


@pytest.mark.parametrize("system", ["double_integrator", "unicycle"])
@pytest.mark.parametrize("samples", [1, 9, 320])
def test_buffered_mapped_call_is_the_dm_call(system, samples):
    problem = double_integrator() if system == "double_integrator" else unicycle(4.0)
    rng = np.random.default_rng(samples)
    t = np.sort(rng.random(samples))
    x = rng.standard_normal((samples, problem.n_states))
    u = rng.standard_normal((samples, problem.n_inputs))
    cols = (t[None, :], x.T, u.T)          # the column layout of problem.eval_dynamics
    for name in ("f", "phi", "pontryagin"):
        fn = problem.mapped(name, samples)
        if name == "pontryagin":
            p = rng.standard_normal((problem.n_states, samples))
            c = rng.standard_normal((problem.n_basis, samples))
            args = (*cols, p, c)
            if not all(fn.sparsity_out(i).is_dense() for i in range(fn.n_out())):
                continue
        else:
            args = cols
        for fast, slow in zip(call_buffered(BufferedFunction(fn), args), call_dm(fn, args)):
            assert fast.shape == slow.shape and fast.flags.c_contiguous
            np.testing.assert_array_equal(fast, slow)


def _piecewise_per_call(grid, values_at, kind):
    """``LGRGrid.piecewise`` as it was: every table rebuilt, PPoly's checked constructor."""
    d, Ni = grid.d, grid.Ni
    if kind == "state":
        loc = np.concatenate([[0.0], grid.tau])
        idx = np.arange(Ni)[:, None] * d + np.arange(d + 1)[None, :]
    else:
        loc = grid.tau
        idx = np.arange(Ni)[:, None] * d + np.arange(d)[None, :]
    V = np.vander(loc, increasing=False)
    coef_tau = np.linalg.solve(V[None], values_at[idx])
    powers = np.arange(loc.shape[0] - 1, -1, -1)
    coef = coef_tau * (grid.h[:, None] ** (-powers[None, :]))[:, :, None]
    return PPoly(coef.transpose(1, 0, 2), grid.edges)


@pytest.mark.parametrize("degree", [1, 4, 8])
def test_piecewise_with_grid_tables_is_the_per_call_construction(degree):
    grid = collocation.LGRGrid(0.3, 2.1, collocation.Mesh.make([0.0, 0.1, 0.5, 1.0], degree))
    rng = np.random.default_rng(degree)
    tq = np.linspace(0.3, 2.1, 57)
    for kind, rows in (("state", grid.Nc + 1), ("radau", grid.Nc)):
        for _ in range(2):                   # the second call uses the stored tables
            values = rng.standard_normal((rows, 3))
            fast, slow = grid.piecewise(values, kind), _piecewise_per_call(grid, values, kind)
            np.testing.assert_array_equal(fast.c, slow.c)
            np.testing.assert_array_equal(fast.x, slow.x)
            assert fast.c.flags.c_contiguous and fast.extrapolate == slow.extrapolate
            for nu in (0, 1):
                np.testing.assert_array_equal(fast(tq, nu), slow(tq, nu))
            if kind == "state":
                # And the polynomials interpolate: the values at the nodes.
                np.testing.assert_allclose(fast(grid.t_nodes), values, rtol=0, atol=1e-9)


def test_buffered_calls_of_threads_sharing_a_problem_do_not_mix():
    # The buffers hold a call's arguments and results: each thread has its own
    # (a Dask worker with threads shares one problem between them).
    from concurrent.futures import ThreadPoolExecutor

    problem = unicycle(4.0)
    rng = np.random.default_rng(11)
    t = np.linspace(0.0, 4.0, 50)
    n, m = problem.n_states, problem.n_inputs
    cases = [(rng.standard_normal((50, n)), rng.standard_normal((50, m))) for _ in range(8)]
    expected = [problem.eval_dynamics(t, x, u) for x, u in cases]

    def work(i):
        x, u = cases[i % len(cases)]
        return i, [problem.eval_dynamics(t, x, u) for _ in range(20)]

    with ThreadPoolExecutor(4) as pool:
        for i, outs in pool.map(work, range(32)):
            for out in outs:
                np.testing.assert_array_equal(out, expected[i % len(cases)])
