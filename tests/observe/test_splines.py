"""Smoothing splines from samples (invoc.observe.splines).

References used here: closed-form signals (their exact values and
derivatives), and for the smoothing criterion a dense hat matrix built
column by column from SciPy's ``make_smoothing_spline`` fitted to unit
vectors, which shares no code with the banded Reinsch computation under test.
"""

import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline

from invoc.observe import from_samples, smooth_channels, smoothing_scores
from invoc.systems import unicycle


def signal(t, nu=0):
    """f = sin(2t) + 0.3 t^2 cos(t) and its derivatives."""
    if nu == 0:
        return np.sin(2 * t) + 0.3 * t ** 2 * np.cos(t)
    if nu == 1:
        return 2 * np.cos(2 * t) + 0.6 * t * np.cos(t) - 0.3 * t ** 2 * np.sin(t)
    if nu == 2:
        return (-4 * np.sin(2 * t) + 0.6 * np.cos(t) - 1.2 * t * np.sin(t)
                - 0.3 * t ** 2 * np.cos(t))
    raise ValueError(nu)


def dense_hat(t, lam):
    """Hat matrix A with A @ y = smoothing spline at t, from unit-vector fits."""
    N = t.shape[0]
    return np.column_stack([make_smoothing_spline(t, np.eye(N)[:, i], lam=lam)(t)
                            for i in range(N)])


def test_interpolation_error_falls_with_fourth_order():
    # Not-a-knot cubic interpolation: O(h^4) values, O(h^3) first derivative.
    grid = np.linspace(0.0, 3.0, 4001)
    hs, e0, e1 = [], [], []
    for N in (41, 81, 161, 321):
        t = np.linspace(0.0, 3.0, N)
        traj = from_samples(t, signal(t)[:, None], np.cos(t)[:, None], smoothing=0)
        hs.append(t[1] - t[0])
        e0.append(np.max(np.abs(traj.state_at(grid)[:, 0] - signal(grid))))
        e1.append(np.max(np.abs(traj.state_at(grid, nu=1)[:, 0] - signal(grid, 1))))
    slope0 = np.polyfit(np.log(hs), np.log(e0), 1)[0]
    slope1 = np.polyfit(np.log(hs), np.log(e1), 1)[0]
    assert 3.7 < slope0 < 4.4, (slope0, e0)
    assert 2.7 < slope1 < 3.3, (slope1, e1)
    assert e0[-1] < 1e-7


def test_gcv_on_noise_free_samples_also_converges_at_fourth_order():
    # "auto" must recognise noise-free data: GCV selects interpolation, which
    # is then done with not-a-knot ends (natural ends would give O(h^2)).
    grid = np.linspace(0.0, 3.0, 4001)
    hs, errs = [], []
    for N in (21, 41, 81, 161):
        t = np.linspace(0.0, 3.0, N)
        splines, info = smooth_channels(t, signal(t)[:, None])
        assert info["criterion"] == ["gcv: interpolation"]
        hs.append(t[1] - t[0])
        errs.append(np.max(np.abs(splines(grid)[:, 0] - signal(grid))))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert slope > 3.7, (slope, errs)


def test_smoothing_zero_interpolates_exactly_on_irregular_times():
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0.0, 5.0, 37))
    y = np.column_stack([rng.standard_normal(37), 10 * rng.standard_normal(37)])
    splines, info = smooth_channels(t, y, smoothing=0)
    assert np.max(np.abs(splines(t) - y)) <= 1e-12 * np.max(np.abs(y))
    assert info["criterion"] == ["interpolation", "interpolation"]


@pytest.mark.parametrize("smoothing", [0, "auto", 1e-3])
def test_splines_are_c2_and_cubic(smoothing):
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 2.0, 25))
    y = (np.sin(3 * t) + 0.05 * rng.standard_normal(25))[:, None]
    splines, _ = smooth_channels(t, y, smoothing=smoothing)
    knots = t[2:-2]
    eps = 1e-9
    f3 = np.max(np.abs(splines(t, 3)))
    for nu in (0, 1, 2):
        scale = np.max(np.abs(splines(t, nu)))
        left, right = splines(knots - eps, nu), splines(knots + eps, nu)
        # continuity leaves the change of a smooth piece over 2 eps (at most
        # 2 eps max|s^(nu+1)|) plus rounding; a jump would be O(scale).
        bound = 2 * eps * max(f3, np.max(np.abs(splines(t, nu + 1)))) + 1e-10 * scale
        assert np.max(np.abs(left - right)) <= bound, nu
    # ... and the third derivative does jump at the knots (a cubic, not smoother)
    jumps = np.abs(splines(knots - eps, 3) - splines(knots + eps, 3))
    assert np.max(jumps) > 1e-3 * f3
    assert np.max(np.abs(splines(t, 4))) == 0.0  # piecewise cubic


def test_criterion_matches_dense_hat_matrix():
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0.0, 4.0, 31))
    y = np.column_stack([np.sin(t) + 0.05 * rng.standard_normal(31),
                         np.cos(2 * t) + 0.2 * rng.standard_normal(31)])
    lams = np.array([1e-7, 1e-4, 1e-2, 1.0, 1e3])
    sigma = np.array([0.05, 0.2])
    sc = smoothing_scores(t, y, lams, noise_scale=sigma)
    N = t.shape[0]
    for a, lam in enumerate(lams):
        A = dense_hat(t, lam)
        res = y - A @ y
        rss = np.sum(res ** 2, axis=0)
        dof = N - np.trace(A)
        np.testing.assert_allclose(sc["rss"][a], rss, rtol=1e-9)
        np.testing.assert_allclose(sc["dof_residual"][a], dof, rtol=1e-9)
        np.testing.assert_allclose(sc["gcv"][a], N * rss / dof ** 2, rtol=1e-9)
        np.testing.assert_allclose(sc["ubre"][a], rss / N - 2 * sigma ** 2 * dof / N
                                   + sigma ** 2, rtol=1e-9, atol=1e-14)


@pytest.mark.parametrize("noise_scale", [None, 0.1])
def test_auto_minimizes_the_criterion(noise_scale):
    # Brute force: the dense criterion on a fine log grid over the whole range.
    rng = np.random.default_rng(2)
    t = np.linspace(0.0, 6.0, 30)
    y = (np.sin(t) + 0.1 * rng.standard_normal(30))[:, None]
    splines, info = smooth_channels(t, y, noise_scale=noise_scale)
    N = t.shape[0]

    def crit(lam):
        A = dense_hat(t, lam)
        rss = float(np.sum((y[:, 0] - A @ y[:, 0]) ** 2))
        dof = N - np.trace(A)
        if noise_scale is None:
            return N * rss / dof ** 2
        return rss / N - 2 * noise_scale ** 2 * dof / N + noise_scale ** 2

    grid = np.logspace(-6, 4, 81)
    best = min(crit(lam) for lam in grid)
    chosen = crit(info["smoothing"][0])
    assert chosen <= best + 1e-6 * abs(best)
    assert info["criterion"] == ["gcv" if noise_scale is None else "ubre"]
    # the spline is SciPy's smoothing spline for that lam
    ref = make_smoothing_spline(t, y[:, 0], lam=info["smoothing"][0])
    np.testing.assert_allclose(splines(t)[:, 0], ref(t), rtol=0, atol=1e-12)


def test_noisy_reconstruction_beats_the_samples_and_improves_with_rate():
    # Fixed noise 1e-2: the spline's error is well below the noise and falls
    # as samples get denser, at roughly the smoothing spline's rate N^(-2/5)
    # (Wahba 1990, ch. 4); averaged over seeds.
    grid = np.linspace(0.0, 3.0, 2001)
    inner = (grid > 0.3) & (grid < 2.7)
    sizes = (50, 200, 800)
    rmse = []
    for N in sizes:
        errs = []
        for seed in range(6):
            rng = np.random.default_rng(seed)
            t = np.linspace(0.0, 3.0, N)
            y = signal(t) + 1e-2 * rng.standard_normal(N)
            splines, _ = smooth_channels(t, y[:, None])
            errs.append(np.sqrt(np.mean((splines(grid[inner])[:, 0]
                                         - signal(grid[inner])) ** 2)))
        rmse.append(np.mean(errs))
    slope = np.polyfit(np.log(sizes), np.log(rmse), 1)[0]
    assert rmse[0] < 0.6e-2
    assert -0.6 < slope < -0.3, (slope, rmse)


def test_noise_estimate_and_per_channel_settings():
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 10.0, 501)
    truth = np.column_stack([np.sin(t), np.cos(0.5 * t), 0.1 * t ** 2])
    sig = np.array([1e-2, 1e-3, 0.0])
    y = truth + rng.standard_normal(truth.shape) * sig
    splines, info = smooth_channels(t, y, smoothing=["auto", 2e-3, 0])
    assert info["criterion"][1:] == ["given", "interpolation"]
    assert info["smoothing"][1] == 2e-3 and info["smoothing"][2] == 0.0
    assert abs(info["noise_estimate"][0] / 1e-2 - 1) < 0.15
    # column 1 is the plain smoothing spline with the given lam
    ref = make_smoothing_spline(t, y[:, 1], lam=2e-3)
    np.testing.assert_allclose(splines(t, 1)[:, 1], ref(t, 1), atol=1e-10)
    np.testing.assert_allclose(splines(t)[:, 2], y[:, 2], atol=1e-12)


def test_from_samples_records_the_samples():
    problem = unicycle()
    t = np.linspace(0.0, 10.0, 51)
    x = np.column_stack([np.cos(0.2 * t), np.sin(0.2 * t), 0.2 * t])
    u = np.full((51, 1), 0.2)
    a = from_samples(t, x, u, problem=problem)
    b = from_samples(t, x, u, problem=problem)
    tq = np.linspace(0.0, 10.0, 333)
    np.testing.assert_array_equal(a.state_at(tq, 1), b.state_at(tq, 1))
    assert a.stats.method == "smoothing_spline"
    assert a.stats.extra["samples"].channels == ("x1", "x2", "x3", "u1")
    np.testing.assert_array_equal(a.stats.extra["samples"].values, np.hstack([x, u]))
    # the stored samples are the spline's values at the sample times
    np.testing.assert_allclose(a.x, a.state_at(t), atol=1e-14)
    assert a.t0 == 0.0 and a.tf == 10.0


@pytest.mark.parametrize("kwargs, match", [
    (dict(t=[0, 1, 1, 2, 3, 4]), "duplicate time stamp"),
    (dict(t=[0, 1, 3, 2, 4, 5]), "not increasing"),
    (dict(t=[0, 1, 2]), "too few"),
    (dict(x_nan=True), "non-finite value at sample 2"),
    (dict(smoothing="gcv"), "'auto' or a number"),
    (dict(smoothing=-1.0), ">= 0"),
    (dict(smoothing=[0, 0]), "expected one per smoothed channel"),
    (dict(noise_scale=0.0), "positive"),
])
def test_from_samples_rejects_bad_input(kwargs, match):
    t = np.asarray(kwargs.get("t", np.arange(6.0)), float)
    x = np.column_stack([np.sin(t), np.cos(t)])
    if kwargs.get("x_nan"):
        x[2, 1] = np.nan
    with pytest.raises(ValueError, match=match):
        from_samples(t, x, np.ones((t.shape[0], 1)), smoothing=kwargs.get("smoothing", "auto"),
                     noise_scale=kwargs.get("noise_scale"))


def test_from_samples_checks_the_problem():
    problem = unicycle()
    t = np.linspace(0.0, 9.0, 20)
    x = np.zeros((20, 3))
    with pytest.raises(ValueError, match="horizon"):
        from_samples(t, x, np.zeros((20, 1)), problem=problem)
    with pytest.raises(ValueError, match="n_states=3"):
        from_samples(np.linspace(0, 10, 20), x[:, :2], np.zeros((20, 1)), problem=problem)
    with pytest.raises(ValueError, match="problem is required"):
        from_samples(t, x)
