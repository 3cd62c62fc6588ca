"""Ctrl-C on the command line: exit status 130, nothing written for the
unfinished work, and a resumed experiment gives the uninterrupted table
(issue 17, defects 1 and 2; the README's "Reliability" promises).

The reference for "uninterrupted" is the same command run to the end in a
fresh folder.
"""

import os
import signal
import sqlite3
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DATA = os.path.join(ROOT, "examples", "data", "unicycle_noisy.csv")
PROBLEM = os.path.join(ROOT, "examples", "unicycle_problem.py")


def _env():
    env = dict(os.environ)
    src = os.path.join(ROOT, "src")
    env["PYTHONPATH"] = os.pathsep.join([src] + [p for p in [env.get("PYTHONPATH")] if p])
    return env


def _rows(path, where=""):
    if not os.path.exists(path):
        return 0
    con = sqlite3.connect(path, timeout=30)
    try:
        return con.execute(f"SELECT COUNT(*) FROM units {where}").fetchone()[0]
    except sqlite3.OperationalError:      # being created
        return 0
    finally:
        con.close()


def _interrupt_when(cmd, ready, timeout=300):
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(),
                            text=True)
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None and not ready():
        time.sleep(0.05)
    assert proc.poll() is None, "the command finished before the interrupt"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    return proc.returncode, out, err


def test_ctrl_c_in_an_experiment_exits_130_and_resumes_to_the_same_table(tmp_path):
    # Ratliff on the unicycle: its loss-augmented forward problems are solved by IPOPT,
    # 1.8-2.2 s per quick unit (measured); the quick LQR units took 0.5-0.8 s on a fast
    # machine, so the interrupt below could land after the run had finished.
    cmd = [sys.executable, "-m", "invoc", "experiment", "table-2.1", "--quick", "--trials",
           "2", "--systems", "unicycle", "--methods", "ratliff", "--no-progress", "--out"]
    ref, out = str(tmp_path / "ref"), str(tmp_path / "run")
    subprocess.run(cmd + [ref], check=True, capture_output=True, timeout=600, env=_env())
    store = os.path.join(out, "results.sqlite")
    # Interrupt during the second unit (the first is stored, the second is in IPOPT).
    stored_at = []

    def second_unit_running():
        if not stored_at and _rows(store) >= 1:
            stored_at.append(time.time())
        return bool(stored_at) and time.time() - stored_at[0] > 0.3

    rc, _, err = _interrupt_when(cmd + [out], second_unit_running)
    assert rc == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert _rows(store) == 1 and _rows(store, "WHERE status != 'ok'") == 0
    assert not os.path.exists(os.path.join(out, "table-2.1.md"))
    subprocess.run(cmd + [out], check=True, capture_output=True, timeout=600, env=_env())
    assert _rows(store) == 2 and _rows(store, "WHERE status != 'ok'") == 0

    def table(folder):   # timings differ between runs; nothing else may
        with open(os.path.join(folder, "table-2.1.md")) as fh:
            return [line for line in fh.read().splitlines() if "computation" not in line]
    assert table(out) == table(ref)


def test_ctrl_c_stops_a_fit_and_writes_nothing(tmp_path):
    result = tmp_path / "result.json"
    cmd = [sys.executable, "-m", "invoc", "fit", DATA, "--problem", PROBLEM, "--method",
           "mombaur", "--out", str(result)]
    # Interrupt once the fit is under way: after the time the imports take
    # (measured here, the machine may be loaded) and a little more, well before the
    # fit's end (the whole command took 4.3 s with 0.74 s of imports on a fast machine:
    # 3 s after the imports left half a second).
    t = time.time()
    subprocess.run([sys.executable, "-m", "invoc", "--version"], check=True,
                   capture_output=True, env=_env())
    imports = time.time() - t
    start = time.time()
    rc, out, err = _interrupt_when(cmd, lambda: time.time() - start > imports + 1.5)
    assert rc == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert "method mombaur" not in out                    # no report of a finished fit
    assert os.listdir(tmp_path) == []                     # no result, no temporary file
