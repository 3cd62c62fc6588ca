"""Per-component terminal conditions and free final time in OptimalControlProblem: validation."""

import numpy as np
import pytest

from invoc import OptimalControlProblem


def _problem(**kw):
    kw.setdefault("tf", 5.0)
    return OptimalControlProblem(lambda t, x, u: [x[1], u[0]], lambda t, x, u: [1, u[0] ** 2],
                                 2, 1, **kw)


def test_shorthands_and_mixed_terminal():
    assert _problem(terminal="free").terminal == "free"
    assert _problem(terminal=["fixed", "fixed"]).terminal == "fixed"
    p = _problem(terminal=["fixed", "free"])
    assert p.terminal == ("fixed", "free")
    np.testing.assert_array_equal(p.terminal_fixed, [True, False])
    np.testing.assert_array_equal(p.terminal_free, [False, True])
    assert not p.free_final_time and p.tf == 5.0 and p.tf_bounds is None


def test_free_final_time_attributes():
    p = _problem(tf="free", tf_bounds=(0.5, 9.0), terminal="fixed")
    assert p.free_final_time and p.tf is None and p.tf_bounds == (0.5, 9.0)
    assert "tf=free" in repr(p) and "tf_bounds=(0.5, 9.0)" in repr(p)
    assert p.time_invariant


@pytest.mark.parametrize("kw, match", [
    ({"terminal": "open"}, "terminal must be 'free', 'fixed' or a sequence"),
    ({"terminal": ["fixed"]}, r"terminal has 1 entries, expected one per state \(n_states=2\)"),
    ({"terminal": ["fixed", "loose"]}, r"terminal\[1\] must be 'free' or 'fixed'"),
    ({"terminal": 3}, "terminal must be"),
    ({"tf": "open"}, "tf must be a number or 'free'"),
    ({"tf": "free"}, r"tf='free' needs tf_bounds=\(lo, hi\)"),
    ({"tf": "free", "tf_bounds": (2.0, 1.0)}, "t0 < lo < hi"),
    ({"tf": "free", "tf_bounds": (0.0, 1.0)}, "t0 < lo < hi"),
    ({"tf": "free", "tf_bounds": (1.0, np.inf)}, "tf_bounds must be finite"),
    ({"tf": "free", "tf_bounds": 3.0}, "tf_bounds must be a pair"),
    ({"tf": 4.0, "tf_bounds": (1.0, 2.0)}, "tf_bounds is only for tf='free'"),
    ({"tf": -1.0}, "tf must be greater than t0"),
])
def test_bad_specifications(kw, match):
    with pytest.raises(ValueError, match=match):
        _problem(**kw)


def test_check_boundary_per_component():
    p = _problem(terminal=["fixed", "free"])
    x0, xf = p.check_boundary([0, 0], [3.0, np.nan])
    assert xf[0] == 3.0 and np.isnan(xf[1])
    _, xf = p.check_boundary([0, 0], [3.0, 7.0])      # free entries are ignored
    assert np.isnan(xf[1])
    with pytest.raises(ValueError, match="xf is required: the final value of x1 is fixed"):
        p.check_boundary([0, 0], None)
    with pytest.raises(ValueError, match=r"xf\[0\] \(x1, a fixed final component\) must be "
                                         "finite"):
        p.check_boundary([0, 0], [np.nan, 1.0])
    with pytest.raises(ValueError, match="xf must have length n_states=2"):
        p.check_boundary([0, 0], [1.0])
