"""Errors-in-variables stiffness fit on markers, and the spline reconstruction (issue 12).

References: the stiffnesses and shape that generated the markers; the
closed-form precision argument that more markers and interior frames can
only shrink the Gauss-Newton standard errors of the same rod.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import invoc
from invoc.ioc import profile_intervals
from invoc.systems import rod

C = np.array([0.77, 1.0, 1.0])
A = np.array([0.5, -2.0, 3.0, -1.0, 4.0, -2.0])


#: 200 sixth-order Magnus steps agree with 1000 to 1e-11, far below the
#: noise of these fits, at a fifth of the cost.
FAST = rod.problem(steps=200)
NOISE = {"position": 1e-3, "orientation": 1e-2}


def _markers(n, frame_s, sigma_p=0.0, sigma_R=0.0, seed=0):
    rng = np.random.default_rng(seed)
    ms = np.linspace(1.0 / n, 1.0, n)
    fs = np.asarray(frame_s, float)
    sh = rod.solve_shape(C, A, np.union1d(np.union1d([0.0], ms), fs))
    pos = sh.p[np.searchsorted(sh.s, ms)] + sigma_p * rng.normal(size=(n, 3))
    Rf = sh.R[np.searchsorted(sh.s, fs)] @ Rotation.from_rotvec(
        sigma_R * rng.normal(size=(fs.size, 3))).as_matrix()
    return rod.markers(ms, pos, {float(s): R for s, R in zip(fs, Rf)})


def test_eiv_on_exact_sparse_markers_recovers_stiffnesses():
    m = _markers(10, (0.0, 0.5, 1.0))
    r = invoc.fit(FAST, m, method="eiv", normalization_index=1)
    np.testing.assert_allclose(r.weights, C, atol=1e-6)
    np.testing.assert_allclose(r.extra["initial_costates"][0], A, atol=1e-5)
    assert r.standard_errors[1] == 0.0


def test_standard_errors_say_when_the_data_determine_a_stiffness_poorly():
    # 6 markers with one interior frame: a well-posed, if imprecise, fit
    # (with the end frames only, see the next test).
    sparse = invoc.fit(FAST, _markers(6, (0.0, 0.5, 1.0), 1e-3, 1e-2), method="eiv",
                       noise_levels=NOISE)
    rich = invoc.fit(FAST, _markers(24, (0.0, 0.25, 0.5, 0.75, 1.0), 1e-3, 1e-2),
                     method="eiv", noise_levels=NOISE)
    assert np.all(rich.standard_errors[[0, 2]] < sparse.standard_errors[[0, 2]])
    # Torsion is seen only through the frames: its standard error is the larger.
    assert rich.standard_errors[0] > rich.standard_errors[2]
    for r in (sparse, rich):     # the estimates lie within 4 standard errors
        assert np.all(np.abs(r.weights - C)[[0, 2]] < 4 * r.standard_errors[[0, 2]])


def test_profile_interval_flags_torsion_seen_through_end_frames_only():
    # With frames at the ends only the torsion is seen through the end frames'
    # relative twist, modulo whole turns: the misfit falls towards c1 -> 0,
    # where the twist m1 / c1 absorbs the frames' noise, and has a minimum per
    # winding.  The fit lands in that valley; its Gauss-Newton interval,
    # linearized there, is narrow and excludes the truth (checked: this is
    # what makes the test able to fail).  The profile likelihood says that
    # the data do not determine the torsion.
    # (The fit starts from the residual method's stiffnesses only: the default
    # multi-start lands in the same valley, all three of its joint fits at the
    # same misfit 5.547, checked, at six times the cost.)
    m = _markers(6, (0.0, 1.0), 1e-3, 1e-2)
    r = invoc.fit(FAST, m, method="eiv", noise_levels=NOISE, start_ratios=(), n_starts=1)
    lo, hi = r.confidence_intervals(0.95)[0]
    assert not lo <= C[0] <= hi and hi < 0.1
    (torsion,) = profile_intervals(FAST, m, r, weights=[0])
    assert torsion.status == "poorly determined" and not torsion.determined
    assert torsion.lower < C[0] < torsion.upper             # covers the truth
    assert torsion.upper / torsion.lower > 10                # over more than a decade
    assert torsion.width_ratio > 10


def test_profile_interval_matches_gauss_newton_where_the_layout_determines_the_stiffnesses():
    # 24 markers, five frames, orientations to 2e-3 rad: the misfit is nearly
    # quadratic in both free stiffnesses, so the profile interval (re-fits,
    # no linearization) and the Gauss-Newton interval (curvature at the
    # solution, another computation) must agree: widths within 20%, ends
    # within 30% of the half-width (the bending profile is slightly skewed by
    # its coupling to the torsion: measured 23% on its lower end, 10% above).
    noise = {"position": 1e-3, "orientation": 2e-3}
    m = _markers(24, (0.0, 0.25, 0.5, 0.75, 1.0), 1e-3, 2e-3)
    r = invoc.fit(FAST, m, method="eiv", noise_levels=noise, profile=True)
    torsion, fixed, bending = r.extra["profile_intervals"]
    assert fixed.status == "fixed"
    for p in (torsion, bending):
        half = 0.5 * (p.gauss_newton[1] - p.gauss_newton[0])
        assert p.status == "determined", p
        assert abs(p.width_ratio - 1.0) < 0.2, p
        assert abs(p.lower - p.gauss_newton[0]) < 0.3 * half
        assert abs(p.upper - p.gauss_newton[1]) < 0.3 * half
        assert abs(p.estimate - C[p.index]) < 4 * r.standard_errors[p.index]


def test_reconstruction_of_dense_exact_markers_is_close():
    s = np.linspace(0, 1, 101)
    sh = rod.solve_shape(C, A, s)
    m = rod.markers(s, sh.p, {float(x): R for x, R in zip(s, sh.R)})
    rec = rod.reconstruct(m, s, smoothing=0.0)
    assert np.abs(rec.p - sh.p).max() < 1e-12 and np.abs(rec.R - sh.R).max() < 1e-4
    r = invoc.fit(rod.problem(), rec, method="residual")
    np.testing.assert_allclose(r.weights, C, atol=5e-3)


def test_bad_marker_input_is_named():
    with pytest.raises(ValueError, match="marker_s"):
        rod.markers([0.5, 0.2, 0.7, 0.9], np.zeros((4, 3)))
    with pytest.raises(ValueError, match="positions"):
        rod.markers([0.1, 0.2, 0.7, 0.9], np.zeros((3, 3)))
    with pytest.raises(ValueError, match="rotation"):
        rod.markers([0.1, 0.2, 0.7, 0.9], np.zeros((4, 3)), {1.0: 2 * np.eye(3)})
    with pytest.raises(ValueError, match="outside the chart"):
        rod.solve_shape(C, [1.0, 0.0, 0.0, 2.0, 0.0, 0.0])


def test_design_standard_errors_are_the_fits_at_the_truth():
    design_standard_errors = rod.design_standard_errors
    noise = {"position": 1e-3, "orientation": 1e-2}
    ms, fs = np.linspace(0.1, 1.0, 10), np.array([0.0, 0.5, 1.0])
    se = design_standard_errors(C, [A], ms, fs, noise, steps=FAST.steps)
    # A fit of exact markers converges to the truth, where its covariance is the design's.
    fit = invoc.fit(FAST, _markers(10, fs), method="eiv", noise_levels=noise)
    np.testing.assert_allclose(fit.standard_errors, se, rtol=1e-5)
    # Linear in the noise; more markers and frames can only shrink it.
    se2 = design_standard_errors(C, [A], ms, fs, {k: 2 * v for k, v in noise.items()},
                                 steps=FAST.steps)
    np.testing.assert_allclose(se2, 2 * se, rtol=1e-10)
    rich = design_standard_errors(C, [A], np.linspace(0.05, 1.0, 20), np.linspace(0, 1, 5), noise,
                                  steps=FAST.steps)
    assert np.all(rich[[0, 2]] < se[[0, 2]]) and se[1] == 0.0


def test_eiv_from_a_bad_start_reaches_the_truth_on_lab_like_data():
    # Lab-like data (12 noisy markers, 4 noisy frames, no gravity so that the
    # generating stiffnesses are the truth).  From a deliberately bad start a
    # single Levenberg-Marquardt run ends in a wrong local minimum (checked:
    # this is what makes the test able to fail); the scored multi-start of
    # fit_eiv, the misfit deciding, reaches the truth within its standard errors.
    from invoc.systems.rod._cable import CABLE_STIFFNESS, CableSetup, cable_trial
    trial = cable_trial(np.random.default_rng(2), CableSetup(gravity=0.0))
    problem, bad = rod.problem(steps=200), np.array([5.0, 1.0, 0.2])
    single = invoc.fit(problem, trial.markers, method="eiv", initial_weights=bad,
                       start_ratios=(), n_starts=1, raise_on_failure=False)
    z = np.abs(single.weights - CABLE_STIFFNESS)[[0, 2]] / single.standard_errors[[0, 2]]
    assert z.max() > 4
    r = invoc.fit(problem, trial.markers, method="eiv", initial_weights=bad)
    assert r.success and len(r.extra["starts"]) == 3
    z = np.abs(r.weights - CABLE_STIFFNESS)[[0, 2]] / r.standard_errors[[0, 2]]
    assert np.all(z < 2), (r.weights, r.standard_errors)
    # The first passes weigh the residuals alike: the winner explains the data better.
    assert (min(t["misfit"] for t in r.extra["starts"])
            < single.extra["starts"][0]["misfit"])
