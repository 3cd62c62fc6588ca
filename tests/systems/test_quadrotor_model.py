"""The quadrotor model, flatness, vehicle, controller and simulator (chapter 5, appendix A)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from invoc.systems import quadrotor as Q


def test_problem_shapes_and_dynamics_twin():
    prob = Q.problem(goal=(2.0, 0.5, -1.0), goal_yaw=0.3)
    assert (prob.n_states, prob.n_inputs, prob.n_basis) == (12, 4, 16)
    assert prob.state_names == Q.STATE_NAMES and prob.basis_names == Q.BASIS_NAMES
    rng = np.random.default_rng(1)
    x = rng.normal(0, 0.4, (20, 12))
    u = rng.normal(0, 0.1, (20, 4)) + Q.hover_input()
    np.testing.assert_allclose(prob.eval_dynamics(np.zeros(20), x, u), Q.dynamics(x, u),
                               rtol=1e-12, atol=1e-12)
    phi = prob.eval_basis(np.zeros(20), x, u)
    np.testing.assert_allclose(phi[:, 0], (x[:, 0] - 2.0) ** 2)
    np.testing.assert_allclose(phi[:, 8], (x[:, 8] - 0.3) ** 2)
    np.testing.assert_allclose(phi[:, 15], (u[:, 3] - 0.7 * 9.81) ** 2)
    # Hover is an equilibrium; free fall at zero thrust along +z (down).
    assert np.allclose(Q.dynamics(Q.hover_state(), Q.hover_input()), 0.0)
    assert Q.dynamics(Q.hover_state(), np.zeros(4))[5] == pytest.approx(9.81)
    # Nose down (theta < 0) accelerates along +x.
    x = Q.hover_state(); x[7] = -0.2
    assert Q.dynamics(x, Q.hover_input())[3] > 0


def test_euler_rates_match_rotation_kinematics():
    """A.5 as corrected: Euler rates from body rates agree with R' = R [omega]x (SciPy)."""
    omega = np.array([0.7, -0.4, 0.9])
    eta0 = np.array([0.3, -0.5, 0.2])

    def euler_rhs(t, eta):
        S = np.array(Q.euler_rate_matrix(eta[0], eta[1]), dtype=float)
        return S @ omega

    sol = solve_ivp(euler_rhs, (0, 0.8), eta0, rtol=1e-12, atol=1e-12)
    R0 = Rotation.from_euler("ZYX", eta0[::-1])
    Rt = R0 * Rotation.from_rotvec(0.8 * omega)   # body rates: right multiplication
    np.testing.assert_allclose(sol.y[:, -1], Rt.as_euler("ZYX")[::-1], atol=1e-9)
    R = np.array(Q.rotation(*eta0), dtype=float)
    np.testing.assert_allclose(R, R0.as_matrix(), atol=1e-14)


def _smooth_flight():
    prm = Q.NOMINAL

    def uf(t):
        return np.array([4e-4 * np.sin(2 * t), -6e-4 * np.sin(3 * t + 0.3), 2e-4 * np.cos(t),
                         prm.hover_thrust * (1 + 0.05 * np.sin(1.5 * t))])

    sol = solve_ivp(lambda t, x: Q.dynamics(x, uf(t)), (0, 3), Q.hover_state(),
                    rtol=1e-12, atol=1e-12, dense_output=True)
    t = np.arange(151) * 0.02
    return t, sol.sol(t).T, np.array([uf(s) for s in t])


def test_flatness_reconstructs_state_and_inputs():
    """Flat outputs at 50 Hz (noise-free) give back the integrated state and inputs."""
    t, X, U = _smooth_flight()
    x, u = Q.from_flat_outputs(t, X[:, :3], X[:, 8], noise=0)
    assert x.shape == (151, 12) and u.shape == (151, 4)
    inner = slice(5, -5)   # septic interpolation is least accurate at the ends
    scale_x = np.maximum(np.abs(X).max(0), 1e-3)
    assert np.max(np.abs(x - X)[inner] / scale_x) < 1e-6
    scale_u = np.abs(U).max(0)
    assert np.max(np.abs(u - U)[inner] / scale_u) < 1e-4
    # Degree-5 splines are less accurate but the same map.
    x5, u5 = Q.from_flat_outputs(t, X[:, :3], X[:, 8], noise=0, degree=5)
    assert np.max(np.abs(u5 - U)[inner] / scale_u) < 1e-2


def test_flatness_trajectory_and_noise():
    t, X, U = _smooth_flight()
    rng = np.random.default_rng(0)
    pos = X[:, :3] + 1e-5 * rng.standard_normal((t.size, 3))
    traj = Q.flat_trajectory(t, pos, X[:, 8], noise=(1e-5, 1e-5, 1e-5, 0.0))
    tq = np.linspace(0.3, 2.7, 17)
    xq = traj.state_at(tq)
    assert xq.shape == (17, 12) and traj.input_at(tq).shape == (17, 4)
    np.testing.assert_allclose(xq[:, :3], np.array([np.interp(tq, t, X[:, i]) for i in
                                                    range(3)]).T, atol=2e-4)
    # With noise the attitude is still right to a fraction of a degree.
    assert np.abs(xq[:, 6:8] - np.array([np.interp(tq, t, X[:, i]) for i in (6, 7)]).T).max() \
        < 5e-3
    with pytest.raises(ValueError, match="position"):
        Q.from_flat_outputs(t, X[:, :2], X[:, 8])


def test_simulator_compiled_matches_numpy_twin():
    rng = np.random.default_rng(3)
    veh = Q.mismatched_vehicle(Q.Gusts([0.05], [0.2], [[1.5, -1.0, 0.0]]))
    x0 = np.zeros((3, 12)); x0[:, :3] = rng.normal(0, 0.3, (3, 3)); x0[:, 6:9] = 0.1
    flights = [Q.simulate(veh, Q.HierarchicalController(Q.PositionLQR([1.0, 0.0, 0.0])),
                          x0, 0.3, compiled=c) for c in (True, False)]
    np.testing.assert_allclose(flights[0].x, flights[1].x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(flights[0].u, flights[1].u, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("vehicle", ["nominal", "mismatched"])
def test_controller_hover_and_step(vehicle):
    """A.1: the hierarchy holds hover from a perturbed start and tracks a 2 m step."""
    veh = Q.nominal_vehicle() if vehicle == "nominal" else Q.mismatched_vehicle()
    x0 = np.zeros((2, 12))
    x0[0, :3] = [0.1, -0.1, 0.1]; x0[0, 6:9] = [0.2, -0.2, 0.3]; x0[0, 9:12] = [1, -1, 0.5]
    goal = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    flights = [Q.simulate(veh, Q.HierarchicalController(Q.PositionLQR(g)), x0[i], 5.0)
               for i, g in enumerate(goal)]
    hover, step = flights
    assert np.abs(hover.x[0, -1, :3]).max() < 0.02
    assert np.abs(hover.x[0, -1, 3:]).max() < 0.05
    xs = step.x[0, :, 0]
    assert xs.max() < 2.0 * 1.1                                 # overshoot under 10%
    assert abs(xs[np.searchsorted(step.t, 3.0)] - 2.0) < 0.05   # settled by 3 s
    assert np.abs(step.x[0, -1, :3] - goal[1]).max() < 0.02
    # Hover thrust: the rotors carry the true vehicle's weight.
    assert step.u[0, -1, 3] == pytest.approx(veh.params.mass * 9.81, rel=0.01)


def test_mocap_record():
    flight = Q.simulate(Q.nominal_vehicle(), Q.HierarchicalController(Q.PositionLQR([1, 0, 0])),
                        np.zeros(12), 1.0)
    rec = flight.record(0.02, position_noise=1e-3, seed=0)[0]
    assert rec.channels == ("x1", "x2", "x3", "x9") and len(rec) == 51
    with pytest.raises(ValueError, match="period"):
        flight.record(0.015)
