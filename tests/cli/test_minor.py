"""Minor faults of the command line and the forward solver (issue 17, defect 11)."""

import os
import shutil

import numpy as np
import pytest

from invoc import solve_forward
from invoc.cli import main
from invoc.systems import unicycle

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DATA = os.path.join(ROOT, "examples", "data", "unicycle_noisy.csv")
PROBLEM = os.path.join(ROOT, "examples", "unicycle_problem.py")


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    path = tmp_path_factory.mktemp("fit") / "result.json"
    assert main(["fit", DATA, "--problem", PROBLEM, "--out", str(path)]) == 0
    return path


def test_intervals_zero_fails_before_the_table(result, capsys):
    capsys.readouterr()
    assert main(["predict", str(result), DATA, "--intervals", "0"]) == 2
    captured = capsys.readouterr()
    assert "intervals" in captured.err and "traj. error" not in captured.out


def test_another_problem_file_is_not_called_changed(result, tmp_path, capsys):
    other = tmp_path / "other_problem.py"
    shutil.copy(PROBLEM, other)
    with open(other, "a") as fh:
        fh.write("\n# a different file\n")
    capsys.readouterr()
    assert main(["predict", str(result), DATA, "--problem", str(other)]) == 0
    err = capsys.readouterr().err
    assert "has changed since the fit" not in err
    assert "using the problem file" in err


def test_all_zero_weights_warn():
    with pytest.warns(UserWarning, match="all weights are zero"):
        solve_forward(unicycle(), np.zeros(4), [1.0, 0.0, 0.0])
