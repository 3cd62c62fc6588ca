"""Trajectory files: one layout and one reader with the observation files.

References: files written by the code path ``Trajectory.save`` had before it
went through the observation files' writer (reconstructed below from that
code: a ``csv.writer`` with the header ``t, x.., u.., p..`` and
``repr(float)`` values; ``numpy.savez`` of ``t, x, u, costate``), read back
exactly; the observation readers of :mod:`invoc.observe.io` on the same
files.
"""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from invoc import Trajectory
from invoc.observe import ObservationFileError, read_observations, read_samples
from invoc.observe import write_observations

T = np.linspace(0.0, 2.0, 9)
X = np.column_stack([np.sin(T), np.cos(T) / 3.0])
U = np.column_stack([T ** 2 - 0.1, np.exp(-T)])
P = np.column_stack([T / 7.0, -T ** 3])


def _old_save(path, t, x, u, p=None, state_names=None, input_names=None):
    """``Trajectory.save`` as it was before the shared writer (session 1 code)."""
    n, m = x.shape[1], u.shape[1]
    if str(path).endswith(".npz"):
        arrays = {"t": t, "x": x, "u": u}
        if p is not None:
            arrays["costate"] = p
        np.savez(path, **arrays)
        return
    xs = list(state_names) if state_names else [f"x{i + 1}" for i in range(n)]
    us = list(input_names) if input_names else [f"u{j + 1}" for j in range(m)]
    ps = [f"p{i + 1}" for i in range(n)] if p is not None else []
    cols = [t[:, None], x, u] + ([p] if p is not None else [])
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["t"] + xs + us + ps)
    writer.writerows([[repr(float(v)) for v in row] for row in np.hstack(cols)])
    with open(path, "w") as fh:
        fh.write(buf.getvalue())


def _same(traj, p=P):
    np.testing.assert_array_equal(traj.t, T)
    np.testing.assert_array_equal(traj.x, X)
    np.testing.assert_array_equal(traj.u, U)
    if p is None:
        assert traj.costate is None
    else:
        np.testing.assert_array_equal(traj.costate, p)


@pytest.mark.parametrize("ext", [".csv", ".npz"])
@pytest.mark.parametrize("with_costate", [True, False])
def test_files_of_the_old_writer_still_load(tmp_path, ext, with_costate):
    path = tmp_path / f"old{ext}"
    p = P if with_costate else None
    _old_save(path, T, X, U, p)
    _same(Trajectory.load(path), p)
    # Custom column names were read by position, given the number of states.
    if ext == ".csv":
        named = tmp_path / "named.csv"
        _old_save(named, T, X, U, p, state_names=["px", "theta"], input_names=["v", "w"])
        _same(Trajectory.load(named, n_states=2), p)


def test_csv_writer_is_byte_identical_to_the_old_one(tmp_path):
    old, new = tmp_path / "old.csv", tmp_path / "new.csv"
    _old_save(old, T, X, U, P)
    Trajectory(T, X, U, costate=P).save(new)
    assert new.read_bytes() == old.read_bytes()
    _old_save(old, T, X, U, None, state_names=["a", "b"])
    Trajectory(T, X, U).save(new, state_names=["a", "b"])
    assert new.read_bytes() == old.read_bytes()


@pytest.mark.parametrize("ext", [".csv", ".npz"])
def test_one_layout_both_ways(tmp_path, ext):
    # A saved trajectory is an observation file (the costate skipped), and an
    # observation file of complete samples loads as a trajectory.
    saved = tmp_path / f"saved{ext}"
    Trajectory(T, X, U, costate=P).save(saved)
    _same(Trajectory.load(saved))
    (s,) = read_samples(saved)
    assert s.channels == ("x1", "x2", "u1", "u2")
    np.testing.assert_array_equal(s.values, np.hstack([X, U]))
    (obs,) = read_observations(saved, smoothing=0)
    np.testing.assert_allclose(obs.x, X, rtol=0, atol=1e-14)   # interpolated at the samples
    written = tmp_path / f"written{ext}"
    write_observations(written, Trajectory(T, X, U), comment="measured on day 1")
    _same(Trajectory.load(written), None)


def test_errors_name_file_line_and_column(tmp_path):
    def bad(text, match, **kwargs):
        path = tmp_path / "bad.csv"
        path.write_text(text)
        with pytest.raises(ObservationFileError, match=match) as info:
            Trajectory.load(path, **kwargs)
        assert str(path) in str(info.value)
        return info.value

    err = bad("t,x1,u1\n0,1,2\n1,abc,3\n", r"line 3, column 'x1': not a number")
    assert (err.line, err.column) == (3, "x1")
    bad("t,x1,u1\n0,1,2\n1,2\n", r"line 3, column 'u1': 2 fields, expected 3")
    bad("t,x1,u1,p1,p2\n0,1,2,3,4\n1,2,3,4,5\n", r"line 1.*costate columns.*not p1..p1")
    bad("t,x1,u1\n0,1,2\n0,1,2\n", r"line 3, column 't': duplicate time stamp")
    bad("trajectory,t,x1,u1\na,0,1,2\na,1,1,2\nb,0,1,2\nb,1,1,2\n",
        r"line 1, column 'trajectory': holds 2 trajectories")
    bad("t,x1,x2\n0,1,2\n1,2,3\n", r"line 1: not a complete trajectory.*read_samples")
    bad("t,pos,speed\n0,1,2\n1,2,3\n", r"line 1, column 'pos': extra column")
    bad("t,pos,speed\n0,1,2\n1,2,3\n", r"line 1: 2 state and input column\(s\) for "
        r"n_states=2: no input column", n_states=2)
    bad("t,x1,u1\n0,1,2\n1,2,3\n", r"line 1: 1 state column\(s\), but n_states=2",
        n_states=2)
    bad("t,x1,u1\n1,1,2\n0,2,3\n", r"line 3, column 't': time t=0.0 is not increasing")


def test_npz_errors_name_the_array(tmp_path):
    path = tmp_path / "bad.npz"
    np.savez(path, t=T, x=X, u=U, costate=P[:, :1])
    with pytest.raises(ObservationFileError, match=r"bad.npz, column 'costate': must have "
                       r"shape \(N, n\) = \(9, 2\)"):
        Trajectory.load(path)
