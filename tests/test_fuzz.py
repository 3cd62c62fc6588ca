"""Property-based fuzzing of the readers, the problem-file loader and the CLI
arguments (issue 17): random malformed input either loads or raises the
documented error (a ValueError naming the file; exit status 2 on the command
line); no other exception escapes; nothing is written on failure; a written
file reads back to the same values.  Bounded: few examples, no deadline.
"""

import io
import os
import string
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from invoc import OptimalControlProblem, Trajectory
from invoc.cli import main
from invoc.cli.problem_file import load_problem
from invoc.observe import ObservationFileError, read_observations, read_samples
from invoc.observe import write_observations
from invoc.systems import unicycle

FUZZ = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PROBLEM = os.path.join(ROOT, "examples", "unicycle_problem.py")
DATA = os.path.join(ROOT, "examples", "data", "unicycle_noisy.csv")

_CELLS = st.sampled_from(["0", "1.5", "-2e-3", "nan", "inf", "", " ", "abc", "1,2", '"3"',
                          "1e400", "0x10", "#", "\r", "\n", "\x00", "é", "1" * 50])
_HEADERS = st.sampled_from(["t", "x1", "x2", "x3", "u1", "trajectory", "p1", "", "t ", "x0",
                            "u2", "px", "heading", "#t", '"t"'])


@st.composite
def csv_texts(draw):
    header = draw(st.lists(_HEADERS, min_size=0, max_size=6))
    rows = draw(st.lists(st.lists(_CELLS, min_size=0, max_size=7), max_size=8))
    sep = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    text = sep.join([",".join(header)] + [",".join(r) for r in rows])
    return text + draw(st.sampled_from(["", sep]))


def _only_documented(read, path):
    try:
        read(path)
    except ValueError as exc:             # ObservationFileError is a ValueError
        assert str(path) in str(exc)


@FUZZ
@given(text=csv_texts())
def test_csv_reader_raises_only_its_documented_error(tmp_path, text):
    path = tmp_path / "fuzz.csv"
    path.write_bytes(text.encode("utf-8"))
    problem = _UNI
    for read in (read_samples, lambda p: read_observations(p, problem),
                 lambda p: read_observations(p), Trajectory.load):
        _only_documented(read, path)
    assert os.listdir(tmp_path) == ["fuzz.csv"]           # reading writes nothing


_UNI = unicycle()


def _archive_bytes():
    buf = io.BytesIO()
    np.savez(buf, t=np.linspace(0, 10, 9), x=np.ones((9, 3)), u=np.zeros((9, 1)))
    return buf.getvalue()


_GOOD_NPZ = _archive_bytes()


@FUZZ
@given(cut=st.integers(0, len(_GOOD_NPZ)),
       flips=st.lists(st.tuples(st.integers(0, len(_GOOD_NPZ) - 1), st.integers(0, 255)),
                      max_size=6))
def test_npz_reader_raises_only_its_documented_error(tmp_path, cut, flips):
    data = bytearray(_GOOD_NPZ)
    for i, b in flips:
        data[i] = b
    path = tmp_path / "fuzz.npz"
    path.write_bytes(bytes(data[:cut] if cut < len(data) else data))
    for read in (read_samples, lambda p: read_observations(p, _UNI), Trajectory.load):
        _only_documented(read, path)


@FUZZ
@given(shape=st.lists(st.integers(0, 2 ** 40), min_size=0, max_size=3),
       descr=st.sampled_from(["<f8", "<i4", "|O", "<c16", "|S3", "<U2", "bogus"]),
       payload=st.binary(max_size=200))
def test_npz_forged_headers(tmp_path, shape, descr, payload):
    buf = io.BytesIO()
    header = {"descr": descr, "fortran_order": False, "shape": tuple(shape)}
    buf.write(b"\x93NUMPY\x01\x00")
    text = repr(header).encode("latin1")
    text += b" " * (63 - (len(text) + 10) % 64) + b"\n"
    buf.write(len(text).to_bytes(2, "little") + text + payload)
    path = tmp_path / "forged.npz"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("t.npy", buf.getvalue())
    _only_documented(read_samples, path)


_NAME = st.text(alphabet=string.printable + "éλ", min_size=0, max_size=6)


@FUZZ
@given(names=st.lists(_NAME, min_size=3, max_size=3),
       values=st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64),
                       min_size=18, max_size=18),
       ext=st.sampled_from([".csv", ".npz"]))
def test_written_files_read_back_to_the_same_values(tmp_path, names, values, ext):
    try:
        problem = OptimalControlProblem(lambda t, x, u: [x[1], u[0]],
                                        lambda t, x, u: [u[0] ** 2], 2, 1, 5.0,
                                        state_names=names[:2], input_names=names[2:])
    except ValueError:
        return                                            # refused when built: fine
    t = np.linspace(0.0, 5.0, 6)
    v = np.asarray(values).reshape(6, 3)
    obs = Trajectory(t, v[:, :2], v[:, 2:])
    path = tmp_path / ("obs" + ext)
    write_observations(path, obs, problem)
    back = read_samples(path, problem)[0]
    np.testing.assert_array_equal(back.t, t)
    np.testing.assert_array_equal(back.values, v)


_FRAGMENTS = st.sampled_from([
    "import casadi as ca\n", "from invoc import OptimalControlProblem\n",
    "problem = OptimalControlProblem(lambda t, x, u: [u[0]], lambda t, x, u: [u[0]**2], 1, 1, "
    "1.0)\n",
    "problem = 3\n", "problem = lambda: None\n", "def problem():\n    raise RuntimeError('x')\n",
    "raise SystemExit(3)\n", "raise KeyError('k')\n", "1/0\n", "import nonexistent_mod\n",
    "x = (\n", "def f(:\n", "\x00\n", "problem = OptimalControlProblem(None, None, 0, 0, 0)\n",
    "other = 1\n", "import sys; sys.exit()\n", "problem = [1, 2]\n"])


@FUZZ
@given(parts=st.lists(_FRAGMENTS, max_size=4), name=st.sampled_from(["", ":problem",
                                                                      ":other", ":nope"]))
def test_problem_file_loader_raises_only_value_error(tmp_path, parts, name):
    path = tmp_path / "p.py"
    path.write_text("".join(parts))
    try:
        problem, info = load_problem(str(path) + name)
    except ValueError as exc:
        assert "p.py" in str(exc)
    else:
        assert isinstance(problem, OptimalControlProblem)


_ARGS = st.sampled_from([
    "fit", "predict", "experiment", "demo", "--problem", PROBLEM, PROBLEM + ":nope", DATA,
    "missing.csv", "--out", "--method", "residual", "eiv", "bogus", "--smoothing", "auto",
    "0", "-1", "nan", "x", "--noise-scale", "1,2,3", "--option", "solver=riccati", "a=b",
    "=", "--normalize", "unit", "--normalize-index", "7", "--jobs", "--trials", "--list",
    "--intervals", "--degree", "result.json", "--plot", "out.txt", "--forward-method", "--seed",
    "--version", "table-2.1", "--systems", "nosuch"])


@FUZZ
@given(argv=st.lists(_ARGS, max_size=6))
def test_cli_arguments_give_an_exit_status_not_a_traceback(tmp_path, monkeypatch, capsys,
                                                           argv):
    monkeypatch.chdir(tmp_path)
    # Runs that would start real work are cut short: the fuzz is about arguments.
    if "experiment" in argv and "--list" not in argv:
        argv = [a for a in argv if a != "experiment"]
    if "demo" in argv:
        argv = [a for a in argv if a != "demo"]
    try:
        rc = main(argv)
    except SystemExit as exc:                           # argparse: usage errors, --help
        rc = exc.code
    assert rc in (0, 1, 2, None)
    assert "Traceback" not in capsys.readouterr().err


_PED_FIELDS = st.sampled_from(["0", "10", "20", "15", "-10", "1e30", "3", "1.5", "-2.25",
                               "nan", "inf", "x", "", "10.0", "1e-300", "#"])


@FUZZ
@given(lines=st.lists(st.lists(_PED_FIELDS, min_size=0, max_size=5), max_size=10),
       sep=st.sampled_from(["\t", " ", "  ", ","]),
       eol=st.sampled_from(["\n", "\r\n", "\r"]))
def test_pedestrian_track_reader_raises_only_its_documented_error(tmp_path, lines, sep, eol):
    from invoc.observe.pedestrians import read_pedestrian_tracks
    path = tmp_path / "tracks.txt"
    path.write_text(eol.join(sep.join(fields) for fields in lines), newline="")
    try:
        tracks = read_pedestrian_tracks(path)
    except ValueError as exc:             # ObservationFileError is a ValueError
        assert str(path) in str(exc)
    else:
        for track in tracks:
            assert np.all(np.isfinite(track.xy)) and np.all(np.diff(track.t) > 0)
    assert os.listdir(tmp_path) == ["tracks.txt"]
