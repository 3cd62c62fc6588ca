"""Observation files (invoc.observe.io): round trips and every validation error.

Each malformed file is written by hand below, so the expected line and column
are known independently of the reader.
"""

import os

import casadi as ca
import numpy as np
import pytest

from invoc import (ObservationFileError, OptimalControlProblem, Samples, Trajectory,
                   read_observations, read_samples, write_observations)
from invoc.systems import unicycle

N = 12
T = np.linspace(0.0, 10.0, N)


def _values(offset=0.0):
    return np.column_stack([np.cos(0.3 * T) + offset, np.sin(0.3 * T), 0.3 * T + offset,
                            np.full(N, 0.3)])


def _csv_lines(offset=0.0, label=None):
    rows = []
    for t, v in zip(T, _values(offset)):
        cells = ([label] if label is not None else []) + [repr(float(t))] + [repr(float(x)) for x in v]
        rows.append(",".join(cells))
    return rows


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def _named_problem():
    return OptimalControlProblem(
        dynamics=lambda t, x, u: [ca.cos(x[2]), ca.sin(x[2]), u[0]],
        basis=lambda t, x, u: [x[0] ** 2, x[1] ** 2, x[2] ** 2, u[0] ** 2],
        n_states=3, n_inputs=1, tf=10.0, state_names=["px", "py", "theta"],
        input_names=["omega"])


# ------------------------------------------------------------------ round trips
@pytest.mark.parametrize("ext", ["csv", "npz"])
def test_round_trip_is_exact(tmp_path, ext):
    rng = np.random.default_rng(0)
    a = Samples(T, rng.standard_normal((N, 4)) * 1e3, ["x1", "x2", "x3", "u1"])
    b = Samples(T[:8] + 0.5, rng.standard_normal((8, 4)), ["x1", "x2", "x3", "u1"])
    path = tmp_path / f"obs.{ext}"
    write_observations(path, [a, b], labels=["walk 1", "walk 2"], comment="lab run\nday 2")
    if ext == "csv":
        assert path.read_text().splitlines()[:3] == ["# lab run", "# day 2",
                                                     "trajectory,t,x1,x2,x3,u1"]
    got, labels = read_samples(path, return_labels=True)
    assert labels == ["walk 1", "walk 2"]
    for s, ref in zip(got, (a, b)):
        np.testing.assert_array_equal(s.t, ref.t)
        np.testing.assert_array_equal(s.values, ref.values)
        assert s.channels == ref.channels
    assert sorted(os.listdir(tmp_path)) == [f"obs.{ext}"]  # no temporary left behind


def test_complete_file_reads_as_smoothed_trajectories(tmp_path):
    problem = unicycle()
    text = "trajectory,t,x1,x2,x3,u1\n" + "\n".join(_csv_lines(0.0, "a") + _csv_lines(1.0, "b"))
    path = _write(tmp_path, "two.csv", text + "\n\n")
    obs, labels = read_observations(path, problem, smoothing=0, return_labels=True)
    assert labels == ["a", "b"]
    assert all(isinstance(o, Trajectory) for o in obs)
    np.testing.assert_allclose(obs[1].x, _values(1.0)[:, :3], atol=1e-12)
    np.testing.assert_allclose(obs[0].state_at(T, nu=1)[:, 2], 0.3, atol=1e-12)


def test_columns_in_any_order_problem_names_and_comments(tmp_path):
    problem = _named_problem()
    v = _values()
    lines = ["# recorded 2024-01-01", "omega,theta,t,py,px"]
    lines += [",".join(repr(float(c)) for c in (r[3], r[2], t, r[1], r[0]))
              for t, r in zip(T, v)]
    path = _write(tmp_path, "named.csv", "\n".join(lines) + "\n")
    (obs,) = read_observations(path, problem, smoothing=0)
    np.testing.assert_allclose(obs.x, v[:, :3], atol=1e-12)
    np.testing.assert_allclose(obs.u[:, 0], v[:, 3], atol=1e-12)
    with pytest.raises(ObservationFileError, match="extra column 'omega'"):
        read_samples(path)  # without the problem only x1.., u1.. are channels
    # the writer uses the problem's names
    out = tmp_path / "out.csv"
    write_observations(out, obs, problem)
    assert out.read_text().splitlines()[0] == "t,px,py,theta,omega"


def test_problem_name_and_canonical_name_for_one_channel(tmp_path):
    path = _write(tmp_path, "bad.csv", "t,px,py,x3,theta\n" + "\n".join(GOOD))
    with pytest.raises(ObservationFileError, match=r"\['x3', 'theta'\] are the same "
                       "channel 'x3'") as info:
        read_samples(path, _named_problem())
    assert (info.value.line, info.value.column) == (1, "theta")


def test_partial_file_reads_as_samples(tmp_path):
    text = "t,x2,x1\n" + "\n".join(f"{float(t)!r},{float(np.sin(t))!r},{float(np.cos(t))!r}" for t in T)
    path = _write(tmp_path, "pos.csv", text)
    (s,) = read_observations(path, unicycle())
    assert isinstance(s, Samples)
    assert s.channels == ("x2", "x1")
    np.testing.assert_array_equal(s.channel("x1"), np.cos(T))


def test_npz_trajectory_layout_and_pickle_refused(tmp_path):
    traj = Trajectory(T, _values()[:, :3], _values()[:, 3:])
    path = tmp_path / "traj.npz"
    traj.save(path)
    (s,) = read_samples(path)
    np.testing.assert_array_equal(s.values, _values())
    bad = tmp_path / "pickled.npz"
    np.savez(bad, t=T, values=_values(), channels=np.array(["x1", "x2", "x3", "u1"], object))
    with pytest.raises(ObservationFileError, match="pickled") as info:
        read_samples(bad)
    assert info.value.column == "channels"


# ------------------------------------------------------------- malformed CSVs
HEADER = "t,x1,x2,x3,u1"
GOOD = _csv_lines()


def _replace(i, new):
    rows = list(GOOD)
    rows[i] = new
    return rows


CSV_CASES = [
    # (id, file text, line, column, message)
    ("missing t", "x1,x2,x3,u1\n1,2,3,4\n", 1, "t", "missing column 't'"),
    ("extra header", HEADER + ",speed\n" + "\n".join(r + ",1" for r in GOOD), 1, "speed",
     "extra column 'speed'"),
    ("duplicate header", "t,x1,x1,x3,u1\n" + "\n".join(GOOD), 1, "x1", "appears twice"),
    ("missing field", HEADER + "\n" + "\n".join(_replace(1, "1.0,2,3,4")), 3, "u1",
     "missing column 'u1'"),
    ("extra field", HEADER + "\n" + "\n".join(_replace(2, GOOD[2] + ",7")), 4, "#6",
     "extra column 6"),
    ("non-numeric", HEADER + "\n" + "\n".join(_replace(3, "2.8,1,abc,3,4")), 5, "x2",
     "not a number: 'abc'"),
    ("empty cell", HEADER + "\n" + "\n".join(_replace(3, "2.8,1,,3,4")), 5, "x2",
     "empty cell"),
    ("nan", HEADER + "\n" + "\n".join(_replace(4, "3.6,1,2,NaN,4")), 6, "x3",
     "not a finite number: 'NaN'"),
    ("inf", HEADER + "\n" + "\n".join(_replace(5, "4.5,1,2,3,-inf")), 7, "u1",
     "not a finite number: '-inf'"),
    ("not increasing", HEADER + "\n" + "\n".join(_replace(6, "1.0,1,2,3,4")), 8, "t",
     "not increasing"),
    ("duplicate time", HEADER + "\n" + "\n".join(_replace(6, GOOD[5])), 8, "t",
     "duplicate time stamp"),
    ("too few", HEADER + "\n" + "\n".join(GOOD[:3]), 2, "t", "too few"),
    ("empty file", "", 1, None, "empty file"),
    ("header only", HEADER + "\n", 1, None, "no data rows"),
    ("no channels", "t,trajectory\n0,a\n", 1, None, "no channel columns"),
    ("empty label", "trajectory," + HEADER + "\n" + "\n".join(
        ["a," + r for r in GOOD[:5]] + ["," + GOOD[5]]), 7, "trajectory",
     "empty trajectory label"),
    ("within trajectory", "trajectory," + HEADER + "\n" + "\n".join(
        [lab + "," + r for r in GOOD for lab in ("a", "b")][:-3] + ["b,0.5,1,2,3,4"]), 23, "t",
     "not increasing within trajectory 'b'"),
    ("too few in one", "trajectory," + HEADER + "\n" + "\n".join(
        ["a," + r for r in GOOD] + ["b," + r for r in GOOD[:2]]), 14, "t",
     "trajectory 'b' has 2 sample"),
]


@pytest.mark.parametrize("text, line, column, match", [c[1:] for c in CSV_CASES],
                         ids=[c[0] for c in CSV_CASES])
def test_malformed_csv(tmp_path, text, line, column, match):
    path = _write(tmp_path, "bad.csv", text)
    for read in (lambda: read_samples(path, unicycle()),
                 lambda: read_observations(path, unicycle())):
        with pytest.raises(ObservationFileError, match=match) as info:
            read()
        err = info.value
        assert isinstance(err, ValueError)
        assert (err.path, err.line, err.column) == (str(path), line, column), str(err)
        assert str(err).startswith(f"{path}, line {line}")
    assert os.listdir(tmp_path) == ["bad.csv"]  # reading wrote nothing


def test_observation_not_covering_the_horizon(tmp_path):
    text = HEADER + "\n" + "\n".join(GOOD[:-1])  # ends at t = 9.09
    path = _write(tmp_path, "short.csv", text)
    with pytest.raises(ObservationFileError, match="horizon") as info:
        read_observations(path, unicycle())
    assert (info.value.line, info.value.column) == (2, "t")
    assert len(read_samples(path, unicycle())) == 1  # raw samples need no horizon
    # a smoothing spline needs 5 samples, interpolation 4
    four = _write(tmp_path, "four.csv", HEADER + "\n" + "\n".join(GOOD[:4]))
    with pytest.raises(ObservationFileError, match="at least 5"):
        read_observations(four)
    assert len(read_observations(four, smoothing=0)) == 1


# ------------------------------------------------------------- malformed NPZs
def _npz(tmp_path, **arrays):
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    return path


CH = np.array(["x1", "x2", "x3", "u1"])


def _with(i, j, value):
    v = _values()
    v[i, j] = value
    return v


NPZ_CASES = [
    ("extra array", dict(t=T, values=_values(), channels=CH, speed=T), None, "speed",
     "extra array 'speed'"),
    ("missing array", dict(t=T, values=_values()), None, "channels", "missing array"),
    ("bad shape", dict(t=T, values=_values()[:, :3], channels=CH), None, "values",
     "must have shape"),
    ("nan", dict(t=T, values=_with(4, 2, np.nan), channels=CH), 4, "x3", "not a finite"),
    ("inf time", dict(t=np.r_[T[:-1], np.inf], values=_values(), channels=CH), N - 1, "t",
     "not a finite"),
    ("duplicate time", dict(t=np.r_[T[:5], T[4], T[6:]], values=_values(), channels=CH), 5,
     "t", "duplicate time stamp"),
    ("bad channel", dict(t=T, values=_values(), channels=np.array(["x1", "x2", "x3", "v"])),
     None, "v", "extra column 'v'"),
    ("non-numeric", dict(t=T, values=_values().astype(str), channels=CH), None, "values",
     "numeric"),
    ("labels", dict(t=T, values=_values(), channels=CH, trajectory=np.zeros(3)), None,
     "trajectory", "labels"),
]


@pytest.mark.parametrize("arrays, row, column, match", [c[1:] for c in NPZ_CASES],
                         ids=[c[0] for c in NPZ_CASES])
def test_malformed_npz(tmp_path, arrays, row, column, match):
    path = _npz(tmp_path, **arrays)
    with pytest.raises(ObservationFileError, match=match) as info:
        read_observations(path, unicycle())
    assert (info.value.row, info.value.column) == (row, column), str(info.value)
    assert os.listdir(tmp_path) == ["bad.npz"]


def test_not_an_npz_file(tmp_path):
    path = _write(tmp_path, "text.npz", "t,x1\n")
    with pytest.raises(ObservationFileError, match="not an NPZ archive"):
        read_samples(path)
    with pytest.raises(ObservationFileError, match="no such file"):
        read_samples(tmp_path / "absent.csv")
    with pytest.raises(ValueError, match=r"\.csv or \.npz"):
        read_samples(tmp_path / "data.txt")


# ---------------------------------------------------------------------- writer
def test_failed_write_leaves_nothing(tmp_path):
    a = Samples(T, _values(), ["x1", "x2", "x3", "u1"])
    b = Samples(T, _values()[:, :3], ["x1", "x2", "x3"])
    path = tmp_path / "out.csv"
    with pytest.raises(ValueError, match="observation 1 has channels"):
        write_observations(path, [a, b])
    with pytest.raises(ValueError, match="labels must be distinct"):
        write_observations(path, [a, a], labels=["same", "same"])
    with pytest.raises(ValueError, match="observation 0 has n=3 states"):
        write_observations(path, Trajectory(T, _values()[:, :3], _values()[:, 3:]),
                           OptimalControlProblem(lambda t, x, u: [u[0]],
                                                 lambda t, x, u: [u[0] ** 2], 1, 1, 10.0))
    assert os.listdir(tmp_path) == []
    # an existing file survives a failed write untouched
    write_observations(path, a)
    before = path.read_bytes()
    with pytest.raises(ValueError):
        write_observations(path, [a, b])
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["out.csv"]
