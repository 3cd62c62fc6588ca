"""Faults of the CSV and NPZ readers and writers (issue 17, defects 5, 7 and 8).

Reference: the same data written the ordinary way (LF line endings, an
archive written by ``numpy.savez``) and read back.
"""

import io
import os
import zipfile

import numpy as np
import pytest

import invoc
from invoc import OptimalControlProblem, Trajectory
from invoc.observe import ObservationFileError, read_observations, read_samples
from invoc.cli import main

T = np.linspace(0.0, 1.0, 6)
X = np.column_stack([np.sin(T), np.cos(T)])
U = T[:, None] ** 2


def _csv_text():
    rows = ["t,x1,x2,u1"] + [",".join(repr(float(v)) for v in row)
                             for row in np.column_stack([T, X, U])]
    return "\n".join(rows) + "\n"


def test_cr_only_line_endings_read_like_lf(tmp_path):
    lf, cr = tmp_path / "lf.csv", tmp_path / "cr.csv"
    lf.write_bytes(_csv_text().encode())
    cr.write_bytes(_csv_text().replace("\n", "\r").encode())
    a, b = read_samples(lf)[0], read_samples(cr)[0]
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.values, b.values)
    ta, tb = Trajectory.load(lf), Trajectory.load(cr)
    np.testing.assert_array_equal(ta.x, tb.x)


def test_a_field_over_the_csv_limit_names_the_line(tmp_path, capsys):
    path = tmp_path / "big.csv"
    path.write_text(_csv_text() + "7," + "1" * 200_000 + ",0,0\n")
    with pytest.raises(ObservationFileError, match=r"line 8: malformed CSV"):
        read_samples(path)
    with pytest.raises(ValueError, match=r"line 8: malformed CSV"):
        Trajectory.load(path)
    problem = os.path.join(os.path.dirname(__file__), "..", "..", "examples",
                           "unicycle_problem.py")
    assert main(["fit", str(path), "--problem", problem]) == 2
    assert "malformed CSV" in capsys.readouterr().err


def _npy_with_header(shape, payload: bytes) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False,
                                               "shape": shape})
    return buf.getvalue() + payload


def _zip(path, members, compression=zipfile.ZIP_STORED):
    with zipfile.ZipFile(path, "w", compression) as zf:
        for name, data in members.items():
            zf.writestr(name, data)


@pytest.mark.parametrize("compression", [zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED])
def test_a_header_claiming_a_huge_array_is_refused_before_allocating(tmp_path, compression):
    path = tmp_path / "huge.npz"
    _zip(path, {"t.npy": _npy_with_header((2 ** 40,), b"\0" * 3000),
                "x.npy": _npy_with_header((2,), b"\0" * 16)}, compression)
    with pytest.raises(ObservationFileError, match=r"'t'.*claims shape \(1099511627776,\)"):
        read_samples(path)
    with pytest.raises(ValueError, match="claims shape"):
        Trajectory.load(path)


def test_truncated_and_text_files_report_their_actual_cause(tmp_path):
    good = tmp_path / "good.npz"
    Trajectory(T, X, U).save(good)
    # An array member shorter than its header says.
    short = tmp_path / "short.npz"
    _zip(short, {"t.npy": _npy_with_header((6,), b"\0" * 20)})
    with pytest.raises(ObservationFileError, match="'t'.*truncated or damaged") as info:
        read_samples(short)
    assert "pickled" not in str(info.value)
    text = tmp_path / "text.npz"
    text.write_text("t,x1\n0,1\n")
    with pytest.raises(ObservationFileError, match="not an NPZ archive") as info:
        read_samples(text)
    assert "pickled" not in str(info.value)
    # A zip cut short: Trajectory.load used to raise a raw BadZipFile.
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[:300])
    with pytest.raises(ValueError, match="cut.npz"):
        Trajectory.load(cut)
    with pytest.raises(ObservationFileError):
        read_samples(cut)
    np.testing.assert_array_equal(Trajectory.load(good).x, X)


@pytest.mark.parametrize("states, inputs", [(("t", "y"), ("u",)), (("trajectory", "y"), ("u",)),
                                            (("a", "b"), ("a",)), (("x1", "x2"), ("x1",)),
                                            ((" a", "b"), ("u",)), (("a", "b"), ("",)),
                                            (("a\nb", "c"), ("u",)), (("#a", "b"), ("u",))])
def test_names_the_files_cannot_hold_are_refused(states, inputs):
    with pytest.raises(ValueError, match="state_names|input_names"):
        OptimalControlProblem(lambda t, x, u: [x[1], u[0]], lambda t, x, u: [u[0] ** 2],
                              2, 1, 1.0, state_names=states, input_names=inputs)
