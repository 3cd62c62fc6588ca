"""``invoc fit`` and ``invoc predict`` on the committed unicycle example.

References: the Python API on the same files (``invoc.read_observations``,
``invoc.fit``, ``invoc.metrics``), the weights the example data were
generated with, and the generator script itself (the committed CSV must be
what it writes).
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import invoc
from invoc.cli import main
from invoc.cli.problem_file import load_problem, split_spec
from invoc.metrics import feature_error, predict, trajectory_error

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
EXAMPLES = os.path.join(ROOT, "examples")
DATA = os.path.join(EXAMPLES, "data", "unicycle_noisy.csv")
PROBLEM = os.path.join(EXAMPLES, "unicycle_problem.py")
TRUE_WEIGHTS = np.array([1.0, 0.6, 0.3, 0.8])  # examples/generate_unicycle_data.py


def test_example_data_is_what_the_generator_writes(tmp_path):
    sys.path.insert(0, EXAMPLES)
    try:
        import generate_unicycle_data as gen
    finally:
        sys.path.remove(EXAMPLES)
    np.testing.assert_array_equal(gen.TRUE_WEIGHTS, TRUE_WEIGHTS)
    out = tmp_path / "regenerated.csv"
    gen.generate(str(out))
    with open(DATA, "rb") as fh:
        assert out.read_bytes() == fh.read()


def test_round_trip_matches_the_python_api(tmp_path, capsys):
    result_json = tmp_path / "result.json"
    plot = tmp_path / "pred.png"
    metrics_json = tmp_path / "metrics.json"
    assert main(["fit", DATA, "--problem", PROBLEM, "--out", str(result_json)]) == 0
    printed = capsys.readouterr().out
    for name in ("px^2", "py^2", "heading^2", "turn_rate^2", "residual:", "identifiability",
                 "condition number"):
        assert name in printed
    payload = json.loads(result_json.read_text())

    # the same fit through the API
    problem, _ = load_problem(PROBLEM)
    observations = invoc.read_observations(DATA, problem)
    api = invoc.fit(problem, observations, method="residual")
    np.testing.assert_allclose(payload["weights"], api.weights, rtol=1e-12, atol=0)
    assert payload["basis_names"] == ["px^2", "py^2", "heading^2", "turn_rate^2"]
    assert payload["invoc_version"] == invoc.__version__
    with open(DATA, "rb") as fh:
        import hashlib
        assert payload["data"][0]["sha256"] == hashlib.sha256(fh.read()).hexdigest()
    assert [o["label"] for o in payload["data"][0]["observations"]] == ["run1", "run2"]
    assert payload["options"]["normalization"] == "first"
    # and against the truth the data came from (noise 1e-2 at 20 Hz; measured 4.5e-7)
    a = np.asarray(payload["weights"]) / np.linalg.norm(payload["weights"])
    b = TRUE_WEIGHTS / np.linalg.norm(TRUE_WEIGHTS)
    assert np.sum((a - b) ** 2) < 1e-5

    assert main(["predict", str(result_json), DATA, "--plot", str(plot),
                 "--out", str(metrics_json)]) == 0
    with open(plot, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    assert plot.stat().st_size > 20_000
    rows = json.loads(metrics_json.read_text())["observations"]
    assert [r["status"] for r in rows] == ["ok", "ok"]
    for row, obs in zip(rows, observations):
        pred = predict(problem, api.weights, obs, forward_options={"method": "collocation"})
        np.testing.assert_allclose(row["trajectory_error"], trajectory_error(pred, obs),
                                   rtol=1e-6)
        np.testing.assert_allclose(row["feature_error"], feature_error(problem, pred, obs),
                                   rtol=1e-6)
    assert sorted(os.listdir(tmp_path)) == ["metrics.json", "pred.png", "result.json"]


def test_console_script_runs(tmp_path):
    out = tmp_path / "r.json"
    proc = subprocess.run([sys.executable, "-m", "invoc", "fit", DATA, "--problem",
                           f"{PROBLEM}:problem", "--normalize", "unit", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    w = np.asarray(json.loads(out.read_text())["weights"])
    assert abs(np.linalg.norm(w) - 1) < 1e-12


def test_states_only_file_recovers_inputs(tmp_path):
    problem, _ = load_problem(PROBLEM)
    samples = invoc.read_samples(DATA, problem)
    states = [invoc.Samples(s.t, s.values[:, :3], s.channels[:3]) for s in samples]
    path = tmp_path / "states.csv"
    invoc.write_observations(path, states, problem, labels=["run1", "run2"])
    out = tmp_path / "r.json"
    assert main(["fit", str(path), "--problem", PROBLEM, "--out", str(out)]) == 0
    w = np.asarray(json.loads(out.read_text())["weights"])
    a, b = w / np.linalg.norm(w), TRUE_WEIGHTS / np.linalg.norm(TRUE_WEIGHTS)
    assert np.sum((a - b) ** 2) < 1e-4


BAD_ROWS = [
    ("non-numeric", lambda lines: lines[:5] + ["run1,0.2,1,oops,0,0"] + lines[6:],
     "line 6, column 'py': not a number"),
    ("time going back", lambda lines: lines[:7] + ["run1,0.01,1,1,0,0"] + lines[8:],
     "line 8, column 't'"),
    ("extra column", lambda lines: [lines[0], lines[1] + ",speed"] + [r + ",1" for r in lines[2:]],
     "line 2, column 'speed': extra column"),
]


@pytest.mark.parametrize("edit, message", [c[1:] for c in BAD_ROWS],
                         ids=[c[0] for c in BAD_ROWS])
def test_bad_data_file_reports_and_writes_nothing(tmp_path, capsys, edit, message):
    with open(DATA) as fh:
        lines = fh.read().splitlines()
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(edit(lines)) + "\n")
    out = tmp_path / "r.json"
    # a good file first: nothing is fitted or written unless every file is valid
    assert main(["fit", DATA, str(bad), "--problem", PROBLEM, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}, {message}" in err
    assert sorted(os.listdir(tmp_path)) == ["bad.csv"]


def test_bad_options_write_nothing(tmp_path, capsys):
    out = tmp_path / "r.json"
    cases = [
        (["--option", "no_such=1"], "has no option 'no_such'"),
        (["--smoothing", "gcv"], "--smoothing: expected 'auto' or a number"),
        (["--smoothing", "auto,0"], "expected one per smoothed channel"),
        (["--problem", PROBLEM + ":nothing"], "does not define 'nothing'"),
    ]
    for extra, message in cases:
        argv = ["fit", DATA, "--problem", PROBLEM, "--out", str(out)]
        if extra[0] == "--problem":
            argv[3] = extra[1]
        else:
            argv += extra
        assert main(argv) == 2
        assert message in capsys.readouterr().err
    assert os.listdir(tmp_path) == []


def test_predict_checks_the_result_against_the_problem(tmp_path, capsys):
    result_json = tmp_path / "r.json"
    result_json.write_text(json.dumps({"weights": [1.0, 1.0], "basis_names": ["a", "b"],
                                       "problem": {"file": PROBLEM, "name": "problem"}}))
    assert main(["predict", str(result_json), DATA, "--plot", str(tmp_path / "p.png")]) == 2
    assert "weights must have length n_basis=4" in capsys.readouterr().err
    (tmp_path / "broken.json").write_text("{")
    assert main(["predict", str(tmp_path / "broken.json"), DATA]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["broken.json", "r.json"]


def test_problem_file_loading(tmp_path):
    assert split_spec("a/b.py:other") == ("a/b.py", "other")
    assert split_spec("a/b.py") == ("a/b.py", "problem")
    assert split_spec(r"C:\data\p.py") == (r"C:\data\p.py", "problem")
    factory = tmp_path / "factory.py"
    factory.write_text("from invoc.systems import unicycle\n"
                       "def make():\n    return unicycle(tf=5.0)\n"
                       "mine = make()\n"
                       "if __name__ == '__main__':\n    raise SystemExit('must not run')\n")
    problem, info = load_problem(f"{factory}:make")
    assert problem.tf == 5.0 and info["name"] == "make"
    with pytest.raises(ValueError, match=r"does not define 'problem'; it defines mine"):
        load_problem(str(factory))
    broken = tmp_path / "broken.py"
    broken.write_text("x = 1\n\nraise RuntimeError('boom')\n")
    with pytest.raises(ValueError, match=r"broken.py, line 3: running it raised "
                       r"RuntimeError: boom"):
        load_problem(str(broken))
    notprob = tmp_path / "notprob.py"
    notprob.write_text("problem = 42\n")
    with pytest.raises(ValueError, match="is a int, not an OptimalControlProblem"):
        load_problem(str(notprob))


def test_api_example_script_runs(tmp_path, capsys):
    sys.path.insert(0, EXAMPLES)
    try:
        import unicycle_fit
    finally:
        sys.path.remove(EXAMPLES)
    out = tmp_path / "fit.png"
    result = unicycle_fit.main(str(out))
    assert out.stat().st_size > 20_000
    assert "parameter error" in capsys.readouterr().out
    problem, _ = load_problem(PROBLEM)
    api = invoc.fit(problem, invoc.read_observations(DATA, problem))
    np.testing.assert_allclose(result.weights, api.weights, rtol=1e-12)
