"""Ordinary I/O faults give a message naming the file and exit status 2, never a
traceback; outputs are checked before any fit runs; a store that is not ours
is never written to (issue 17, defect 6)."""

import os
import sqlite3

import pytest

from invoc.cli import main
from invoc.experiments.store import ResultStore

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DATA = os.path.join(ROOT, "examples", "data", "unicycle_noisy.csv")
PROBLEM = os.path.join(ROOT, "examples", "unicycle_problem.py")


def _fails_cleanly(argv, capsys, *needles):
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    for needle in needles:
        assert needle in captured.err, captured.err
    return captured


def test_data_is_a_folder(tmp_path, capsys):
    folder = tmp_path / "data.csv"
    folder.mkdir()
    _fails_cleanly(["fit", str(folder), "--problem", PROBLEM], capsys, str(folder), "folder")


def test_out_is_checked_before_the_fit(tmp_path, capsys):
    missing = tmp_path / "no" / "result.json"
    captured = _fails_cleanly(["fit", DATA, "--problem", PROBLEM, "--out", str(missing)],
                              capsys, "--out", "does not exist")
    assert "method residual" not in captured.out          # the fit never ran
    afile = tmp_path / "file"
    afile.write_text("x")
    _fails_cleanly(["fit", DATA, "--problem", PROBLEM, "--out", str(afile / "r.json")],
                   capsys, "not a folder")
    folder = tmp_path / "r.json"
    folder.mkdir()
    _fails_cleanly(["fit", DATA, "--problem", PROBLEM, "--out", str(folder)], capsys,
                   "is a folder")


def test_predict_outputs_are_checked_first(tmp_path, capsys):
    result = tmp_path / "result.json"
    assert main(["fit", DATA, "--problem", PROBLEM, "--out", str(result)]) == 0
    capsys.readouterr()
    captured = _fails_cleanly(["predict", str(result), DATA, "--out",
                               str(tmp_path / "no" / "m.json")], capsys, "--out")
    assert "weights" not in captured.out


def _experiment(out):
    return ["experiment", "table-2.1", "--quick", "--trials", "1", "--systems", "elastica",
            "--methods", "residual", "--no-progress", "--out", str(out)]


def test_experiment_out_naming_a_file(tmp_path, capsys):
    afile = tmp_path / "E"
    afile.write_text("mine")
    _fails_cleanly(_experiment(afile), capsys, str(afile), "is a file")
    assert afile.read_text() == "mine"


def _sqlite_with(path, sql):
    con = sqlite3.connect(path)
    con.executescript(sql)
    con.commit()
    con.close()


@pytest.mark.parametrize("kind", ["random", "truncated", "other_schema", "other_tables",
                                  "folder"])
def test_a_store_that_is_not_ours_is_left_untouched(tmp_path, capsys, kind):
    out = tmp_path / "E"
    out.mkdir()
    store = out / "results.sqlite"
    if kind == "random":
        store.write_bytes(os.urandom(3000))
    elif kind == "truncated":
        _sqlite_with(store, "CREATE TABLE units (a); INSERT INTO units VALUES (1);")
        store.write_bytes(store.read_bytes()[:1000])
    elif kind == "other_schema":
        _sqlite_with(store, "CREATE TABLE units (experiment TEXT, value REAL);")
    elif kind == "other_tables":
        _sqlite_with(store, "CREATE TABLE accounts (name TEXT);")
    else:
        store.mkdir()
    before = None if kind == "folder" else store.read_bytes()
    _fails_cleanly(_experiment(out), capsys, str(store))
    if before is not None:
        assert store.read_bytes() == before
        assert sorted(os.listdir(out)) == ["results.sqlite"]


def test_a_record_with_bad_json_names_file_and_unit(tmp_path):
    path = tmp_path / "results.sqlite"
    with ResultStore(path) as store:
        store.put("exp", "h", "unit-7", {"status": "ok", "value": 1.0})
    con = sqlite3.connect(path)
    con.execute("UPDATE units SET record = '{not json' WHERE unit = 'unit-7'")
    con.commit()
    con.close()
    with ResultStore(path) as store, pytest.raises(ValueError, match=r"unit-7.*not valid JSON"):
        store.finished("exp", "h")
