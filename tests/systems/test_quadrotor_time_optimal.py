"""The time-optimal baseline of section 5.4: STO, costate fit, ILC."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from invoc.systems import quadrotor as Q
from invoc.systems.quadrotor import time_optimal as TO

MODEL = TO.PlanarModel()
X0 = np.zeros(5)
XF = np.array([2.0, 0.0, 0.0, 0.0, 0.0])
#: A rest-to-rest 2 m schedule found by switching_time_optimization (checked below).
STO_2M = TO.BangBangSchedule(-1, True, (0.2985504738081684, 0.8956514214245054),
                             (0.29686765309279417, 0.8973342421398798), 1.1942018952326738)


def test_closed_form_propagation_matches_integration():
    sched = TO.BangBangSchedule(1, False, (0.2, 0.5), (0.1, 0.45, 0.7), 0.9)
    x0 = np.array([0.1, -0.2, 0.5, -0.3, 0.2])
    sol = solve_ivp(lambda t, x: MODEL.dynamics(x, sched.inputs([t], MODEL)[0]), (0, 0.9), x0,
                    rtol=1e-12, atol=1e-13, max_step=1e-3, dense_output=True)
    tq = np.linspace(0, 0.9, 31)
    np.testing.assert_allclose(TO.propagate(sched, x0, MODEL, tq), sol.sol(tq).T, atol=2e-9)


def test_switching_time_optimization_reaches_the_goal():
    sched = TO.switching_time_optimization(X0, XF, MODEL, structures=[(-1, True, 2, 2)])
    np.testing.assert_allclose(TO.propagate(sched, X0, MODEL), XF, atol=1e-6)
    assert sched.T == pytest.approx(STO_2M.T, rel=1e-6)


def test_costate_fit_reproduces_known_extremal():
    """A bang-bang extremal integrated from chosen costates (the reference) is recognized."""
    c = np.array([-0.18, 0.01, -0.1, -0.02])
    sched = TO.extremal(c, X0, 1.1, MODEL)
    assert len(sched.pitch_switches) == 2 and len(sched.thrust_switches) == 4
    fit = TO.fit_costates(sched, X0, MODEL)
    np.testing.assert_allclose(fit.c, c, rtol=1e-7, atol=1e-9)
    assert fit.structure_matches
    np.testing.assert_allclose(fit.pitch_switches, sched.pitch_switches, atol=1e-8)
    np.testing.assert_allclose(fit.thrust_switches, sched.thrust_switches, atol=1e-8)
    # A schedule that is not an extremal (one switch moved) is rejected.
    moved = sched.with_parameters(sched.parameters + np.array([0, 0, 0.03, 0, 0, 0, 0]))
    assert not TO.fit_costates(moved, X0, MODEL).structure_matches
    with pytest.raises(ValueError, match="pitch switch"):
        TO.fit_costates(TO.BangBangSchedule(1, True, (), (0.3,), 1.0), X0, MODEL)
    with pytest.raises(ValueError, match="determine only"):
        TO.fit_costates(TO.BangBangSchedule(-1, True, (0.3, 0.6), (), 1.0), X0, MODEL)


def test_ilc_reduces_terminal_error_on_mismatched_vehicle():
    res = TO.iterative_learning_control(STO_2M, Q.mismatched_vehicle(), X0, XF, MODEL,
                                        iterations=10)
    assert res.errors.shape == (10, 5)
    first, later = res.error_norms[0], res.error_norms[5:].mean()
    assert later < 0.5 * first
    assert res.position_errors[0] > 0.2          # the model mismatch shows on the first flight


def test_refinement_finds_the_extremal_the_costate_fit_certifies():
    """STO (thrust starting high) -> collocation with free final time -> the structure of
    the refined solution -> least time of that structure: an extremal (fit residual ~0)."""
    ref = TO.refine(STO_2M, X0, XF, MODEL)
    assert ref.stats.success and ref.tf < STO_2M.T - 0.03
    sched = TO.polish_schedule(TO.schedule_from_trajectory(ref, MODEL), X0, XF, MODEL)
    assert sched.T == pytest.approx(ref.tf, rel=2e-3)
    np.testing.assert_allclose(TO.propagate(sched, X0, MODEL), XF, atol=1e-8)
    fit = TO.fit_costates(sched, X0, MODEL)
    assert fit.residual < 1e-8 and fit.structure_matches
    # The STO schedule itself is not an extremal (its structure is not the optimal one).
    assert not TO.fit_costates(STO_2M, X0, MODEL).structure_matches
    # With these bounds the optimum has no singular pitch arc.
    assert TO.singular_arcs(ref, MODEL).intervals == []


def test_singular_pitch_arc_follows_the_minimum_principle():
    """A wide pitch-rate bound and a narrow thrust range (the envelope the learned policy
    flies in Table 5.1) make the time-optimal pitch rate leave its bounds: a singular arc.
    On it the minimum principle fixes the pitch to arctan(p3 / p4) (eq. 5.27) and the rate to
    eq. (5.28); the references are those closed forms in the collocation's own costates
    (both are invariant to the costates' scale and sign convention)."""
    mg = MODEL.mass * MODEL.gravity
    model = TO.PlanarModel(pitch_rate_max=9.0, thrust_min=0.92 * mg, thrust_max=1.28 * mg)
    warm = TO.BangBangSchedule(-1, False, (0.28, 0.85), (0.08, 0.38, 0.76, 1.06), 1.14)
    ref = TO.refine(warm, X0, XF, model)
    assert ref.stats.success
    np.testing.assert_allclose(ref.state_at([ref.tf])[0], XF, atol=1e-6)
    arcs = TO.singular_arcs(ref, model)
    assert arcs.fraction > 0.5 and max(b - a for a, b in arcs.intervals) > 0.5
    assert arcs.pitch_deviation < 1e-4, arcs
    assert arcs.rate_deviation < 1e-2, arcs


def test_fly_schedule_holds_the_given_goal_after_the_schedule():
    """After T the position loop holds ``hold_at``; by default the planar model's end of the
    schedule, which for a schedule whose switching times were moved (as ILC does) is not the
    goal.  Reference: the planar closed form of where the schedule ends."""
    moved = STO_2M.with_parameters(STO_2M.parameters + np.array([0.0, 0.02, 0.0, 0.0, 0.02]))
    end = TO.propagate(moved, X0, MODEL)
    assert abs(end[0] - XF[0]) > 0.05                 # the moved schedule misses the goal
    goal = np.array([XF[0], 0.0, XF[1]])
    kw = dict(hold=1.5, hold_at=goal)
    at_goal = TO.fly_schedule(moved, Q.nominal_vehicle(), X0, MODEL, **kw).x[0, -1, :3]
    at_end = TO.fly_schedule(moved, Q.nominal_vehicle(), X0, MODEL, hold=1.5).x[0, -1, :3]
    assert np.linalg.norm(at_goal - goal) < 0.05
    assert np.linalg.norm(at_end - np.array([end[0], 0.0, end[1]])) < 0.05
