"""``invoc predict``: forward-solve with learned weights and compare with observations.

::

    invoc predict result.json DATA... [--problem FILE.py[:NAME]] [--plot out.png]
                  [--smoothing auto|VALUE] [--noise-scale S] [--forward-method M]
                  [--intervals N] [--degree D] [--out metrics.json]

For every observation in the data files, the forward problem is solved with
the weights in ``result.json`` (written by ``invoc fit``) from the
observation's own boundary conditions (its initial state, and its final
state when the problem's terminal state is fixed), and the trajectory and
feature errors are reported (:mod:`invoc.metrics`).  The problem file is
taken from ``result.json`` unless ``--problem`` is given; it is executed as
Python code, so it must be trusted.
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

HELP = "predict trajectories with learned weights and report trajectory and feature errors"


def add_parser(sub):
    p = sub.add_parser(
        "predict", help=HELP, description=HELP + ". The problem file is executed as "
        "Python code: load only files you trust.")
    p.add_argument("result", metavar="result.json", help="output of invoc fit --out")
    p.add_argument("data", nargs="+", metavar="DATA", help="observation files (.csv/.npz)")
    p.add_argument("--problem", default=None, metavar="FILE.py[:NAME]",
                   help="problem file (default: the one recorded in result.json); executed "
                   "as Python code, so it must be trusted")
    p.add_argument("--plot", default=None, metavar="out.png",
                   help="write a PNG overlaying observed samples, the smoothed observation "
                   "and the prediction per state and input (needs matplotlib: pip install "
                   "'invoc[plot]')")
    p.add_argument("--smoothing", default=None, metavar="auto|VALUE",
                   help="smoothing of the observations (default: as recorded in "
                   "result.json)")
    p.add_argument("--noise-scale", default=None, metavar="S",
                   help="noise standard deviation(s) (default: as recorded)")
    p.add_argument("--forward-method", default="collocation",
                   choices=["collocation", "indirect", "riccati"],
                   help="forward solver (default collocation)")
    p.add_argument("--intervals", type=int, default=None, help="collocation mesh intervals")
    p.add_argument("--degree", type=int, default=None, help="collocation degree")
    p.add_argument("--out", default=None, metavar="metrics.json",
                   help="write the per-observation errors as JSON")
    return p


def _load_result(path: str) -> dict:
    try:
        with open(path, encoding="utf-8") as fh:
            payload = json.load(fh)
    except FileNotFoundError:
        raise ValueError(f"result file {path!r} does not exist") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: "
                         f"{exc.msg})") from None
    if not isinstance(payload, dict):
        raise ValueError(f"{path}: expected a JSON object written by invoc fit")
    for key in ("weights", "basis_names"):
        if key not in payload:
            raise ValueError(f"{path}: missing {key!r}; is this the output of invoc fit --out?")
    w = payload["weights"]
    if (not isinstance(w, list) or not w
            or not all(isinstance(v, (int, float)) and np.isfinite(v) for v in w)):
        raise ValueError(f"{path}: 'weights' must be a non-empty list of finite numbers")
    return payload


def _problem_spec(args, payload) -> str:
    if args.problem is not None:
        return args.problem
    rec = payload.get("problem") or {}
    path = rec.get("path") or rec.get("file")
    if not path:
        raise ValueError(f"{args.result} records no problem file; pass --problem FILE.py[:NAME]")
    if not os.path.isfile(path) and rec.get("file") and os.path.isfile(rec["file"]):
        path = rec["file"]
    return f"{path}:{rec.get('name', 'problem')}"


def run(args) -> int:
    from ..errors import ForwardSolveError
    from ..forward import OPTIONS as FORWARD_OPTIONS
    from ..metrics import feature_error, predict, trajectory_error
    from .._validate import check_output_file
    from ._data import parse_per_channel, read_data, write_json
    from .problem_file import load_problem

    for opt, ext in (("--plot", ".png"), ("--out", ".json")):
        value = getattr(args, opt[2:])
        if value is not None and not value.lower().endswith(ext):
            raise ValueError(f"{opt} must end in {ext}, got {value!r}")
        if value is not None:
            check_output_file(value, opt)          # before the solves, not after them
    payload = _load_result(args.result)
    problem, info = load_problem(_problem_spec(args, payload))
    rec = payload.get("problem") or {}
    recorded = rec.get("sha256")
    same_file = rec.get("path") is not None and os.path.abspath(rec["path"]) == info["path"]
    if recorded and recorded != info["sha256"]:
        if same_file or args.problem is None:
            print(f"warning: {info['file']} has changed since the fit (sha256 differs from "
                  f"{args.result})", file=sys.stderr)
        else:
            recorded_file = rec.get("file") or rec.get("path")
            print(f"note: using the problem file {info['file']}, not {recorded_file} "
                  f"recorded in {args.result}", file=sys.stderr)
    weights = problem.check_weights(payload["weights"], f"{args.result}: weights")
    if list(payload["basis_names"]) != list(problem.basis_names):
        raise ValueError(f"{args.result} holds weights for the basis {payload['basis_names']}, "
                         f"but the problem's basis is {list(problem.basis_names)}")
    rec_smoothing = (payload.get("smoothing") or {})
    smoothing = parse_per_channel(args.smoothing if args.smoothing is not None
                                  else rec_smoothing.get("smoothing", "auto"),
                                  "--smoothing", allow_auto=True)
    noise = parse_per_channel(args.noise_scale if args.noise_scale is not None
                              else rec_smoothing.get("noise_scale"),
                              "--noise-scale", allow_auto=False)
    if args.plot is not None:
        from ..observe.plot import require_matplotlib
        try:
            require_matplotlib()  # fail before any solve if the plot cannot be made
        except ImportError as exc:
            raise ValueError(f"--plot: {exc}") from None
    files = read_data(args.data, problem, raw=False, smoothing=smoothing, noise_scale=noise)

    forward = {"method": args.forward_method}
    for flag, key in (("--intervals", "intervals"), ("--degree", "degree")):
        if getattr(args, key) is None:
            continue
        if key not in FORWARD_OPTIONS[args.forward_method]:
            raise ValueError(f"{flag} does not apply to --forward-method "
                             f"{args.forward_method} (a collocation mesh option)")
        forward[key] = getattr(args, key)
    if "intervals" in forward or "degree" in forward:
        from ..forward import Mesh
        try:             # before the table header is printed, not inside the first solve
            Mesh.make(forward.get("intervals", 30), forward.get("degree", 8))
        except ValueError as exc:
            raise ValueError(f"--intervals/--degree: {exc}") from None
    rows, observations, predictions, labels = [], [], [], []
    failed = 0
    print(f"weights {np.array2string(weights, precision=6)} ({', '.join(problem.basis_names)})")
    header = f"  {'file':<28} {'trajectory':<10} {'traj. error':>12} {'feat. error':>12} " \
             f"{'RMS dev.':>10}"
    print(header)
    for f in files:
        for label, obs in zip(f.labels, f.observations):
            name = os.path.basename(f.path)
            tag = "-" if label is None else str(label)
            try:
                pred = predict(problem, weights, obs, forward_options=forward)
            except ForwardSolveError as exc:
                failed += 1
                print(f"  {name:<28} {tag:<10} forward solve failed: {exc} "
                      f"(status {exc.status!r})")
                rows.append({"file": f.path, "label": label, "status": exc.status})
                predictions.append(None)
            else:
                te = trajectory_error(pred, obs)
                fe = feature_error(problem, pred, obs)
                rms = float(np.sqrt(te / (obs.tf - obs.t0)))
                print(f"  {name:<28} {tag:<10} {te:12.4g} {fe:12.4g} {rms:10.3g}")
                rows.append({"file": f.path, "label": label, "status": "ok",
                             "trajectory_error": te, "feature_error": fe,
                             "rms_deviation": rms, "forward": pred.stats.status
                             if pred.stats is not None else None})
                predictions.append(pred)
            observations.append(obs)
            labels.append(name if label is None else f"{name}:{label}")
    ok = [r for r in rows if r["status"] == "ok"]
    if ok:
        print(f"  mean trajectory error {np.mean([r['trajectory_error'] for r in ok]):.4g}, "
              f"mean feature error {np.mean([r['feature_error'] for r in ok]):.4g}"
              + (f" ({failed} failed)" if failed else ""))
    print("  (trajectory error: integral of |[x;u]_pred - [x;u]_obs|^2 dt; feature error: "
          "|mu_pred - mu_obs|^2; RMS dev.: sqrt(trajectory error / duration))")
    if args.plot is not None:
        from ..observe.plot import plot_observations
        plot_observations(problem, observations, predictions, labels=labels, path=args.plot,
                          title=f"{problem.name}: observed and predicted with learned weights")
        print(f"wrote {args.plot}")
    if args.out is not None:
        from .. import __version__
        write_json(args.out, {"invoc_version": __version__, "result": args.result,
                              "weights": weights, "forward_options": forward,
                              "observations": rows,
                              "data": [f.describe() for f in files]})
        print(f"wrote {args.out}")
    return 1 if failed else 0
