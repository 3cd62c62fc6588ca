"""``invoc fit``: learn cost weights from observation files.

::

    invoc fit DATA... --problem FILE.py[:NAME] [--method residual|mombaur|abbeel|ratliff|eiv]
              [--normalize first|unit|nonnegative] [--normalize-index I]
              [--smoothing auto|VALUE[,VALUE...]] [--noise-scale S[,S...]]
              [--option KEY=VALUE ...] [--out result.json]

The problem file is Python that is **executed** to build the problem (see
:mod:`invoc.cli.problem_file`): use only files you trust.
"""

from __future__ import annotations

import inspect
import json
import sys
import warnings

import numpy as np

HELP = "learn cost weights from observation files (CSV/NPZ) for a problem defined in Python"

_SMOOTHING_HELP = ("smoothing splines: 'auto' (generalized cross-validation, or the unbiased "
                   "risk estimate where --noise-scale is given), 0 (exact interpolation, for "
                   "noise-free data) or the smoothing parameter lam of "
                   "scipy.interpolate.make_smoothing_spline; one value, or one per channel "
                   "(states, then observed inputs) separated by commas. Default auto")


def add_parser(sub):
    from ..ioc import METHODS
    p = sub.add_parser(
        "fit", help=HELP, description=HELP + ". The problem file is executed as Python "
        "code: load only files you trust.")
    p.add_argument("data", nargs="+", metavar="DATA",
                   help="observation files (.csv or .npz; see docs/observations.md)")
    p.add_argument("--problem", required=True, metavar="FILE.py[:NAME]",
                   help="Python file defining an OptimalControlProblem named NAME (default "
                   "'problem'), or a function of no arguments returning one; the file is "
                   "executed, so it must be trusted")
    p.add_argument("--method", default="residual", choices=sorted(METHODS),
                   help="IOC method (default residual)")
    p.add_argument("--normalize", default=None, metavar="MODE",
                   help="normalization of the weights, passed to the method (residual: "
                   "first, unit or nonnegative; default: the method's own)")
    p.add_argument("--normalize-index", type=int, default=None, metavar="I",
                   help="index of the weight fixed by --normalize first (default 0)")
    p.add_argument("--smoothing", default="auto", metavar="auto|VALUE", help=_SMOOTHING_HELP)
    p.add_argument("--noise-scale", default=None, metavar="S",
                   help="measurement noise standard deviation, one value or one per "
                   "channel separated by commas (used by --smoothing auto)")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="further option of the method (VALUE parsed as JSON, else taken as "
                   "text), e.g. --option solver=\"riccati\"; repeatable")
    p.add_argument("--out", default=None, metavar="result.json",
                   help="write weights, options, data file hashes and the library version "
                   "as JSON")
    return p


def _method_options(method: str, args) -> dict:
    from ..ioc import METHODS
    params = inspect.signature(METHODS[method]).parameters
    opts = {}
    if args.normalize is not None:
        if "normalization" not in params:
            raise ValueError(f"--normalize: method {method!r} has no normalization option")
        opts["normalization"] = args.normalize
    if args.normalize_index is not None:
        opts["normalization_index"] = args.normalize_index   # every method has it
    for item in args.option:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--option must be KEY=VALUE, got {item!r}")
        if key not in params or key in ("problem", "observations"):
            valid = ", ".join(k for k in params if k not in ("problem", "observations"))
            raise ValueError(f"--option: method {method!r} has no option {key!r} "
                             f"(options: {valid})")
        try:
            opts[key] = json.loads(text)
        except json.JSONDecodeError:
            opts[key] = text
    return opts


def format_direction(v, names) -> str:
    """``0.71 x1^2 - 0.71 x2^2`` for a unit direction in weight space."""
    v = np.asarray(v, float)
    terms = [(abs(c), n, c < 0) for c, n in zip(v, names) if abs(c) >= 1e-3 * np.abs(v).max()]
    out = ""
    for i, (a, n, neg) in enumerate(terms):
        sign = ("-" if neg else "") if i == 0 else (" - " if neg else " + ")
        out += f"{sign}{a:.3g} {n}"
    return out


def report(result, problem, files, out=None, caught=()) -> None:
    out = sys.stdout if out is None else out
    names = list(result.basis_names or problem.basis_names)
    n_obs = sum(len(f.observations) for f in files)
    print(f"method {result.method}: {n_obs} observation(s) from {len(files)} file(s), "
          f"{'converged' if result.success else 'NOT converged'} ({result.message})", file=out)
    width = max(len("basis"), *(len(n) for n in names))
    print(f"  {'basis':<{width}}  weight", file=out)
    for n, w in zip(names, result.weights):
        print(f"  {n:<{width}}  {w:>14.9g}", file=out)
    print(f"  normalization: {result.normalization}", file=out)
    if result.residual is not None:
        line = f"residual: {result.residual:.6g}"
        if result.residual_per_observation is not None and len(result.residual_per_observation) > 1:
            line += " (per observation: " + ", ".join(
                f"{r:.3g}" for r in result.residual_per_observation) + ")"
        print(line, file=out)
    if result.eigenvalues is not None:
        ev = ", ".join(f"{e:.3g}" for e in np.asarray(result.eigenvalues))
        print(f"identifiability: eigenvalues of H [{ev}]", file=out)
    if result.condition is not None:
        print(f"  condition number {result.condition:.3g} (after the normalization; large "
              "values mean poorly determined weights)", file=out)
    if result.unidentified:
        for v in result.unidentified:
            print(f"  NOT identified: {format_direction(v, names)}", file=out)
    elif result.eigenvalues is not None or result.condition is not None:
        print("  every weight is identified (beyond the normalization)", file=out)
    for w in caught:
        print(f"warning: {w}", file=out)
    if result.n_forward_solves:
        print(f"forward solves: {result.n_forward_solves} "
              f"({result.n_failed_forward_solves} failed)", file=out)
    print(f"elapsed: {result.elapsed:.3g} s", file=out)


def result_payload(result, problem, problem_info, files, args, opts) -> dict:
    from .. import __version__
    return {
        "invoc_version": __version__,
        "method": result.method,
        "success": result.success,
        "message": result.message,
        "weights": np.asarray(result.weights, float),
        "basis_names": list(result.basis_names or problem.basis_names),
        "normalization": result.normalization,
        "residual": result.residual,
        "residual_per_observation": result.residual_per_observation,
        "eigenvalues": result.eigenvalues,
        "condition": result.condition,
        "unidentified": [np.asarray(v, float) for v in result.unidentified],
        "n_forward_solves": result.n_forward_solves,
        "elapsed": result.elapsed,
        "options": dict(result.options or opts),
        "cli_options": opts,
        "smoothing": {"smoothing": args.smoothing, "noise_scale": args.noise_scale},
        "problem": {**problem_info, "problem_name": problem.name,
                    "n_states": problem.n_states, "n_inputs": problem.n_inputs,
                    "state_names": list(problem.state_names),
                    "input_names": list(problem.input_names)},
        "data": [f.describe() for f in files],
    }


def run(args) -> int:
    from .. import fit
    from ..errors import IdentifiabilityWarning, InvocError
    from .._validate import check_output_file
    from ._data import parse_per_channel, read_data, write_json
    from .problem_file import load_problem

    if args.out is not None:
        if not args.out.lower().endswith(".json"):
            raise ValueError(f"--out must end in .json, got {args.out!r}")
        check_output_file(args.out, "--out")      # before the fit, not after it
    smoothing = parse_per_channel(args.smoothing, "--smoothing", allow_auto=True)
    noise = parse_per_channel(args.noise_scale, "--noise-scale", allow_auto=False)
    opts = _method_options(args.method, args)
    problem, info = load_problem(args.problem)
    files = read_data(args.data, problem, raw=args.method == "eiv", smoothing=smoothing,
                      noise_scale=noise)
    observations = [o for f in files for o in f.observations]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", IdentifiabilityWarning)
        try:
            result = fit(problem, observations, method=args.method, **opts)
        except InvocError as exc:
            status = getattr(exc, "status", None)
            print(f"invoc fit: {args.method} failed: {exc}"
                  + (f" (status {status!r})" if status else ""), file=sys.stderr)
            return 1
    messages = [str(w.message) for w in caught if issubclass(w.category, IdentifiabilityWarning)]
    for w in caught:
        if not issubclass(w.category, IdentifiabilityWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    report(result, problem, files, caught=messages)
    if args.out is not None:
        write_json(args.out, result_payload(result, problem, info, files, args, opts))
        print(f"wrote {args.out}")
    return 0 if result.success else 1
