"""The library never calls its own deprecated spellings (or anything deprecated).

Deprecated private aliases (``Trajectory._from_interpolants``,
``problem._symbols``, ``problem._mapped``) and renamed options (``seed=`` of
``solve_indirect``, ``warm_start=`` / ``margin_tol=`` / ``fixed_index=`` of
the bi-level methods, ``normalization="fixed"``) stay for callers outside
invoc only.  Reference: the warnings raised while representative public
paths run (every forward method, every fit method, the data path, the
quadrotor flatness reconstruction, an experiment in quick mode): none may be
a deprecation attributed to a line of invoc, and none may be one of invoc's
own deprecation messages (this test calls only current spellings).
"""

from __future__ import annotations

import pathlib
import re
import warnings

import numpy as np
import pytest

import invoc
from invoc import Trajectory, fit, solve_forward
from invoc.experiments import run_experiment
from invoc.observe import from_samples, read_observations, sample_trajectory
from invoc.observe import write_observations
from invoc.systems import linear_quadratic, unicycle

PACKAGE = pathlib.Path(invoc.__file__).resolve().parent
DEPRECATIONS = (DeprecationWarning, PendingDeprecationWarning, FutureWarning)


#: invoc's own deprecation messages ("fit_abbeel: margin_tol= is deprecated, use
#: tol=", "Trajectory._from_interpolants is deprecated; use ...").
OWN = re.compile(r"^(Trajectory|OptimalControlProblem)\.\w+ is deprecated|"
                 r"^(fit|solve)_\w+: .* is deprecated")


def _offending(caught) -> list[str]:
    """Deprecations attributed to a line of invoc, or issued by invoc for its own names."""
    bad = []
    for w in caught:
        if not issubclass(w.category, DEPRECATIONS):
            continue
        in_invoc = pathlib.Path(w.filename).resolve().is_relative_to(PACKAGE)
        if in_invoc or OWN.search(str(w.message)):
            bad.append(f"{w.filename}:{w.lineno}: {w.category.__name__}: {w.message}")
    return bad


@pytest.fixture
def no_deprecations():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    bad = _offending(caught)
    assert not bad, "\n".join(bad)


def test_forward_and_fit_paths(no_deprecations, tmp_path):
    lq = linear_quadratic(np.array([[0.0, 1.0], [-1.0, -0.3]]), np.array([[0.0], [1.0]]),
                          tf=2.0)
    c = np.array([1.0, 0.5, 0.8])
    x0 = np.array([1.0, -0.5])
    for method in ("riccati", "collocation", "indirect"):
        solve_forward(lq, c, x0, method=method)
    obs = solve_forward(lq, c, x0, method="riccati")
    fit(lq, obs, method="residual")
    fit(lq, obs, method="residual", solver="riccati")
    fit(lq, obs, method="abbeel", max_iterations=2)
    fit(lq, obs, method="mombaur", max_evaluations=12)
    fit(lq, obs, method="ratliff", max_iterations=2)
    # The data path: files, smoothing, the trajectory file round trip.
    path = tmp_path / "obs.csv"
    write_observations(path, sample_trajectory(obs, 0.05), lq)
    (smooth,) = read_observations(path, lq)
    fit(lq, smooth, method="residual")
    obs.save(tmp_path / "traj.npz")
    Trajectory.load(tmp_path / "traj.npz")
    uni = unicycle()
    t = np.linspace(0, 10, 41)
    traj = solve_forward(uni, [0.5, 0.8, 0.3, 0.6], [1.5, -2.0, 0.7], method="indirect")
    from_samples(t, traj.state_at(t), traj.input_at(t), problem=uni)
    fit(uni, sample_trajectory(traj, 0.1, channels=["x1", "x2"], noise_std=1e-3, seed=5),
        method="eiv")


def test_quadrotor_flatness(no_deprecations):
    from invoc.systems import quadrotor as Q
    t = np.linspace(0, 2, 101)
    pos = np.column_stack([np.sin(t), 0.3 * t, 0 * t])
    Q.from_flat_outputs(t, pos, 0 * t, noise=0)
    Q.flat_trajectory(t, pos, 0.1 * t, noise=(1e-5, 1e-5, 1e-5, 0.0))


def test_experiment_quick(no_deprecations, tmp_path):
    df = run_experiment("table-2.1", out=str(tmp_path), quick=True, trials=1,
                        systems=["lqr"], methods=["residual", "abbeel"], progress=False)
    assert (df["status"] == "ok").all()


def test_the_check_reports_invoc_deprecations():
    # The check itself can fail: a deprecated alias is reported by its message.
    problem = unicycle()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        problem._symbols                                     # noqa: B018 (the alias)
    assert _offending(caught)
