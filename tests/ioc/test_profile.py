"""Profile-likelihood intervals and the identifiability flag of errors-in-variables weights (issue 12).

References: for the search itself, profiles given in closed form (a
quadratic, whose interval is ``c -/+ z se`` exactly; a flat one; one with two
minima); for the errors-in-variables method, the Gauss-Newton interval from
the curvature of the misfit (an independent computation,
:mod:`invoc.ioc._uncertainty`) where the problem is well determined (a damped
oscillator's LQR, exact trajectory from the Riccati solution), and a weight
that the data cannot determine by construction (the weight of a decoupled
state that stays at 0).
"""

import warnings

import numpy as np
import pytest
from scipy.stats import chi2, norm

import invoc
from invoc.errors import IdentifiabilityWarning
from invoc.ioc import profile as profile_module
from invoc.ioc import profile_intervals
from invoc.observe import sample_trajectory
from invoc.systems import linear_quadratic

Q95, Z95 = chi2.ppf(0.95, 1), norm.ppf(0.975)


class _ClosedForm:
    """A profiler whose profile is a given function of the held weight (weight 0 fixed)."""

    def __init__(self, estimate, se, profile, limits=(-50.0, 50.0)):
        self.weights = np.array([1.0, estimate])
        self.fixed, self.names = (0,), ("a", "b")
        self.standard_errors = np.array([0.0, se])
        self.limits = np.array([[1.0, 1.0], limits])
        self.warm = "fit"
        self.profile = profile

    def misfit(self, j, value, warm):
        assert j == 1
        return self.profile(value), value


def _intervals(monkeypatch, fake, **options):
    monkeypatch.setattr(profile_module, "_profiler", lambda *args: fake)
    fit = invoc.IOCResult(weights=fake.weights, method="eiv")
    return profile_intervals(None, None, fit, **options)


def test_quadratic_profile_gives_the_gauss_newton_interval(monkeypatch):
    fake = _ClosedForm(2.0, 0.3, lambda v: ((v - 2.0) / 0.3) ** 2)
    fixed, p = _intervals(monkeypatch, fake)
    assert fixed.status == "fixed"
    # The crossing of sqrt(profile) is found by regula falsi to rtol; on an
    # exact quadratic the first interpolation is exact.
    np.testing.assert_allclose([p.lower, p.upper], [2.0 - Z95 * 0.3, 2.0 + Z95 * 0.3], rtol=1e-9)
    np.testing.assert_allclose(p.gauss_newton, [p.lower, p.upper], rtol=1e-9)
    assert p.status == "determined" and p.lower_bounded and p.upper_bounded
    assert abs(p.width_ratio - 1.0) < 1e-9 and p.threshold == pytest.approx(Q95)


def test_flat_profile_is_unbounded_and_flagged(monkeypatch):
    fake = _ClosedForm(2.0, 0.3, lambda v: 0.01 * abs(v - 2.0))
    (p,) = _intervals(monkeypatch, fake, weights=[1])
    assert not p.lower_bounded and not p.upper_bounded
    assert (p.lower, p.upper) == (-50.0, 50.0) and p.status == "poorly determined"
    assert "search limit" in p.message


def test_second_minimum_joins_the_interval_and_is_flagged(monkeypatch):
    def two_minima(v):      # minima at 2 (the fit) and 10 (inside the threshold), a barrier between
        return min(((v - 2.0) / 0.3) ** 2, 2.0 + ((v - 10.0) / 3.0) ** 2)
    fake = _ClosedForm(2.0, 0.3, two_minima)
    assert two_minima(5.0) > Q95         # the barrier
    (p,) = _intervals(monkeypatch, fake, weights=[1])
    upper = 10.0 + 3.0 * np.sqrt(Q95 - 2.0)
    assert p.upper == pytest.approx(upper, rel=0.05) and p.upper_bounded
    assert p.lower == pytest.approx(2.0 - Z95 * 0.3, rel=1e-6)
    assert p.status == "poorly determined" and "another part on the upper side" in p.message
    assert "lower side" not in p.message
    # Stopping at the first crossing gives the local interval only.
    (local,) = _intervals(monkeypatch, fake, weights=[1], scan=0.0)
    assert local.upper == pytest.approx(2.0 + Z95 * 0.3, rel=1e-6)


def test_bad_arguments_are_named(monkeypatch):
    fake = _ClosedForm(2.0, 0.3, lambda v: ((v - 2.0) / 0.3) ** 2)
    for options, match in (({"level": 1.5}, "level"), ({"max_fits": 0}, "max_fits"),
                           ({"weights": [5]}, "weights"), ({"scan": -1.0}, "scan"),
                           ({"limits": [[0, 1]]}, "limits")):
        with pytest.raises(ValueError, match=match):
            _intervals(monkeypatch, fake, **options)
    with pytest.raises(ValueError, match="method='eiv'"):
        profile_intervals(None, None, invoc.IOCResult(weights=np.ones(2), method="residual"))


@pytest.fixture(scope="module")
def oscillator():
    problem = linear_quadratic([[0.0, 1.0], [-1.0, -0.2]], [[0.0], [1.0]], tf=5.0)
    exact = invoc.solve_forward(problem, [1.0, 0.5, 0.3], [2.0, -1.0], method="riccati")
    return problem, sample_trajectory(exact, 0.1, noise_std=0.02, seed=1)


def test_profile_interval_agrees_with_gauss_newton_on_a_well_determined_lqr(oscillator):
    problem, obs = oscillator
    r = invoc.fit(problem, obs, method="eiv", noise_levels=0.02, profile=True)
    fixed, *free = r.extra["profile_intervals"]
    assert fixed.status == "fixed" and fixed.index == 0
    for p in free:
        half = 0.5 * (p.gauss_newton[1] - p.gauss_newton[0])
        assert p.status == "determined", p
        assert abs(p.width_ratio - 1.0) < 0.2, p
        assert abs(p.lower - p.gauss_newton[0]) < 0.2 * half
        assert abs(p.upper - p.gauss_newton[1]) < 0.2 * half
    # A higher level, a wider interval; the function and the option agree.
    (p99,) = profile_intervals(problem, obs, r, level=0.99, weights=[1])
    assert p99.lower < free[0].lower and p99.upper > free[0].upper
    # Other observations than the fitted ones are refused.
    other = sample_trajectory(invoc.solve_forward(problem, [1.0, 0.5, 0.3], [2.0, -1.0],
                                                  method="riccati"), 0.1, noise_std=0.02, seed=9)
    with pytest.raises(ValueError, match="observations"):
        profile_intervals(problem, other, r)


def test_weight_of_an_unexcited_state_is_flagged_the_others_determined():
    # x3 is decoupled, starts at 0 and has no input: its weight q3 never enters
    # the necessary conditions along the data.
    A = [[0.0, 1.0, 0.0], [-1.0, -0.2, 0.0], [0.0, 0.0, -1.0]]
    problem = linear_quadratic(A, [[0.0], [1.0], [0.0]], tf=5.0)
    exact = invoc.solve_forward(problem, [1.0, 0.5, 0.3, 0.3], [2.0, -1.0, 0.0],
                                method="riccati")
    obs = sample_trajectory(exact, 0.1, noise_std=0.02, seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        r = invoc.fit(problem, obs, method="eiv", noise_levels=0.02, profile=True)
    assert np.all(np.isnan(r.standard_errors))         # the curvature cannot say which
    by_name = {p.name: p for p in r.extra["profile_intervals"]}
    q3 = by_name["x3^2"]
    assert q3.status == "poorly determined"
    assert not q3.lower_bounded and not q3.upper_bounded
    for name, truth in (("x2^2", 0.5), ("u1^2", 0.3)):
        p = by_name[name]
        assert p.status == "determined" and p.lower < truth < p.upper, p
        assert p.upper - p.lower < 0.2 * truth
