"""Learning the quadrotor's cost (5.2.2), its identifiability, and the PD policy (5.2.4)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from invoc import fit, solve_forward
from invoc.systems import quadrotor as Q
from invoc.systems.quadrotor import demonstrations as D
from invoc.systems.quadrotor import learning as L
from invoc.systems.quadrotor import policy as P

PROBLEM = Q.problem(goal=D.GOAL, tf=D.HORIZON, terminal="fixed")


@pytest.fixture(scope="module")
def perfect_flights():
    """Optimal flights of the pilot's weights from three 3-D perturbed starts (40 x 8 mesh)."""
    rng = np.random.default_rng(0)
    starts = D.perturbed_starts(3, rng, position=0.3, velocity=0.3, attitude=0.1, yaw=0.1,
                                rates=0.3)
    xf = Q.hover_state(D.GOAL)
    return [solve_forward(PROBLEM, D.PILOT_WEIGHTS, x0, xf, intervals=40, degree=8,
                          warm_start=Q.hover_guess(PROBLEM, x0, xf)) for x0 in starts]


def test_residual_recovers_the_16_weights_from_perfect_flights(perfect_flights):
    report = L.identifiability_report(PROBLEM, perfect_flights)
    assert "undetermined" not in report.status
    res = fit(PROBLEM, perfect_flights, method="residual")
    determined = np.array([s in ("determined", "fixed") for s in report.status])
    rel = np.abs(res.weights - D.PILOT_WEIGHTS) / D.PILOT_WEIGHTS
    assert determined.sum() >= 12
    assert rel[determined].max() < 1e-6


def test_single_planar_maneuver_leaves_lateral_and_heading_weights_undetermined(
        perfect_flights):
    xf = Q.hover_state(D.GOAL)
    planar = solve_forward(PROBLEM, D.PILOT_WEIGHTS, Q.hover_state(), xf, intervals=30,
                           degree=6, warm_start=Q.hover_guess(PROBLEM, Q.hover_state(), xf))
    report = L.identifiability_report(PROBLEM, [planar])
    weak = set(report.names("undetermined")) | set(report.names("weak"))
    # A flight in the x-z plane never excites these features' gradients.
    for name in ("(y-yg)^2", "vy^2", "phi^2", "(psi-psig)^2", "p^2", "r^2", "u1^2", "u3^2"):
        assert name in weak, name
    for name in ("vx^2", "u2^2"):
        assert report.status[Q.BASIS_NAMES.index(name)] == "determined"
    completed, notes = L.complete_weights(report.weights, report)
    assert np.all(completed > 0) and notes
    # Tying the symmetric weights makes the planar maneuver informative about y, roll, p, u1.
    tied, _ = L.fit_tied(PROBLEM, [planar])
    for a, b in L.SYMMETRIC_PAIRS:
        assert tied[a] == tied[b]


def _pd_flight(K, goal, x0, yaw0, t):
    """Positions and yaw of the point-mass PD closed loop (5.12-5.13), with derivatives."""
    derivs = np.zeros((5, t.size, 3))
    for i in range(3):
        a, b = K[i], K[3 + i]
        sol = solve_ivp(lambda s, z: [z[1], -a * z[0] - b * z[1]], (0, t[-1]),
                        [x0[i] - goal[i], 0.0], t_eval=t, rtol=1e-12, atol=1e-13)
        e, ed = sol.y
        edd = -a * e - b * ed
        e3 = -a * ed - b * edd
        e4 = -a * edd - b * e3
        derivs[:, :, i] = [e + goal[i], ed, edd, e3, e4]
    a, b = K[7], K[8]
    sol = solve_ivp(lambda s, z: [z[1], -a * z[0] - b * z[1]], (0, t[-1]), [yaw0, 0.0],
                    t_eval=t, rtol=1e-12, atol=1e-13)
    yd = np.array([sol.y[0], sol.y[1], -a * sol.y[0] - b * sol.y[1]])
    return derivs, yd


def test_pd_policy_least_squares_recovers_known_gains():
    """Full-state flights of a known PD law (built by the exact flatness map) give its gains back."""
    from invoc import Trajectory
    K = np.array([6.0, 5.0, 9.0, 4.0, 3.5, 5.0, 0.0, 4.0, 3.0])
    goal = np.array([2.0, 0.0, 0.0])
    t = np.linspace(0, 3, 601)
    flights = []
    for x0, yaw0 in (([0.0, 0.3, -0.2], 0.3), ([0.5, -0.4, 0.3], -0.2)):
        d, yd = _pd_flight(K, goal, np.array(x0), yaw0, t)
        x, u = Q.flat_map(d, yd)
        flights.append(Trajectory(t, x, u))
    res = P.fit_pd_policy(flights, goal)
    np.testing.assert_allclose(res.policy.gains, K, rtol=1e-4, atol=1e-6)
    assert np.all(res.r_squared > 0.9999)


def test_demonstration_record_and_reconstruction():
    """A pilot demonstration: 50 Hz record with hover margins; the flatness reconstruction of
    the manoeuvre follows the true flight's position and attitude (no spline-end wiggle)."""
    demo = D.demonstrations(1, seed=3)[0]
    rec = demo.record
    assert rec.channels == ("x1", "x2", "x3", "x9")
    assert rec.t[0] == pytest.approx(-0.5) and rec.t[-1] == pytest.approx(3.5)
    assert np.allclose(np.diff(rec.t), 0.02)
    man = demo.maneuver
    assert man.t[0] == pytest.approx(0.0) and man.t[-1] == pytest.approx(3.0)
    traj = demo.reconstruct()
    assert traj.t0 == 0.0 and traj.tf == pytest.approx(3.0)
    fl = demo.flight
    sel = fl.t <= 3.0
    err = np.abs(traj.state_at(fl.t[sel]) - fl.x[0, sel])
    assert err[:, :3].max() < 0.01                  # positions: mm noise, smoothed
    assert err[:, 6:9].max() < 0.2                  # attitude: a few degrees at worst
    x_end = fl.x[0, sel][-1, :3]
    assert np.linalg.norm(x_end - D.GOAL) < 0.3     # the pilot got there


def test_eiv_on_positions_and_yaw_recovers_weights_within_standard_errors():
    """Known answer: mocap-like samples (50 Hz, 1 mm / 3 mrad) of an exactly optimal 3-D flight
    of the pilot's weights on the nominal model (collocation, 30 x 6).  EIV on positions and yaw
    only must converge at the noise level and put every weight within 3.5 of its own standard
    errors of the truth, with standard errors small enough to mean something."""
    x0 = Q.hover_state((0.0, 0.4, -0.3), yaw=0.3)
    xf = Q.hover_state(D.GOAL)
    flight = solve_forward(PROBLEM, D.PILOT_WEIGHTS, x0, xf, intervals=30, degree=6,
                           warm_start=Q.hover_guess(PROBLEM, x0, xf))
    record = L.mocap_record(flight, x0, xf, rng=np.random.default_rng(1))
    e = L.fit_eiv_positions_yaw(PROBLEM, record, horizon=D.HORIZON, mesh=(10, 4))
    assert e.success, e.message
    assert 0.6 < e.goodness_of_fit < 1.4            # chi^2 / dof of 604 values
    se = e.standard_errors
    assert se[0] == 0 and np.all(np.isfinite(se[1:])) and np.all(se[1:] > 0)
    z = (e.weights - D.PILOT_WEIGHTS)[1:] / se[1:]
    assert np.abs(z).max() < 3.5, z
    # Translation, vertical and thrust weights are pinned to better than 10 %.
    for name in ("vx^2", "vz^2", "u2^2", "(u4-mg)^2", "(z-zg)^2"):
        j = Q.BASIS_NAMES.index(name)
        assert se[j] < 0.1 * D.PILOT_WEIGHTS[j], name


#: The weights residual IOC learns from the five mismatched demonstrations of table-5.1
#: (seed 0, completed): velocities and inputs at the floor, so torque is nearly free.
LEARNED_5_1 = [1.0, 1.0, 0.03804, 0.1233, 0.03047, 3.804e-05, 3.804e-05, 3.804e-05, 3.804e-05,
               0.001812, 0.001812, 3.804e-05, 3.804e-05, 3.804e-05, 3.804e-05, 3.804e-05]


def test_exemplar_under_actuator_bounds_is_flyable_and_reaches_the_goal():
    """A novel exemplar (5.2.3) of the learned cost from a perturbed start, under the
    vehicle's actuator box: within the bounds at the nodes, through the dynamics check
    (solve_forward raises otherwise), and the flight its inputs drive ends at the goal."""
    from invoc.experiments.runner import unit_seed
    lb, ub = Q.actuator_bounds()
    mg = Q.NOMINAL.hover_thrust
    np.testing.assert_allclose([lb[3], ub[3]], [0.5 * mg, 1.8 * mg])
    prob = Q.problem(goal=D.GOAL, tf=D.HORIZON, terminal="fixed", input_bounds=(lb, ub))
    rng = np.random.default_rng(unit_seed(0, 1, 0))  # table-5.1's exemplar 0
    x0 = D.perturbed_starts(1, rng, position=0.3, yaw=0.2, velocity=0.2, attitude=0.05,
                            rates=0.1)[0]
    xf = Q.hover_state(D.GOAL)
    tr = solve_forward(prob, LEARNED_5_1, x0, xf, intervals=30, degree=6,
                       warm_start=Q.hover_guess(prob, x0, xf))
    assert tr.stats.success and tr.stats.extra["dynamics_defect"] < 6e-2
    u = tr.u[1:]  # the Radau points (the input at t0 is the interpolant's extrapolation)
    assert np.all(u >= lb - 1e-6) and np.all(u <= ub + 1e-6)
    assert np.isclose(u[:, 3].max(), ub[3], rtol=1e-3)  # the box is active, not idle
    # Its inputs, integrated open loop through the vehicle model, end at the goal (the
    # unbounded optimum fails the dynamics check above: solve_forward raises).
    sol = solve_ivp(lambda t, x: Q.dynamics(x, tr.input_at(t)), (0.0, D.HORIZON), x0,
                    rtol=1e-8, atol=1e-10)
    assert np.linalg.norm(sol.y[:3, -1] - D.GOAL) < 0.05
