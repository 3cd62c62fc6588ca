"""``invoc experiment``: rerun the dissertation's experiments."""

from __future__ import annotations

HELP = ("rerun an experiment of the dissertation: chapter 2 (Table 2.1, figures 2.5-2.9, "
        "scaling, noise), the rod (chapter 3), walking (chapter 4), the quadrotor "
        "(chapter 5) and the discrete-time problems (appendix C); see --list")


def add_parser(sub):
    p = sub.add_parser("experiment", help=HELP, description=HELP)
    p.add_argument("name", nargs="?", help="experiment name (see --list)")
    p.add_argument("--list", action="store_true", help="list the experiments and exit")
    p.add_argument("--trials", type=int, default=None, help="trials per system")
    p.add_argument("--systems", nargs="+", default=None, help="systems (lqr unicycle elastica)")
    p.add_argument("--methods", nargs="+", default=None,
                   help="methods (mombaur abbeel ratliff residual)")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes (local backend; with --backend dask and no "
                        "--scheduler, the LocalCluster's workers)")
    p.add_argument("--backend", choices=("local", "dask"), default="local",
                   help="where the units run: joblib processes here (local) or a Dask "
                        "cluster (dask)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address (e.g. tcp://10.0.0.5:8786); without it "
                        "--backend dask starts a LocalCluster of --jobs workers")
    p.add_argument("--seed", type=int, default=0, help="experiment seed")
    p.add_argument("--out", default=None, help="output folder (default results/NAME)")
    p.add_argument("--protocol", choices=("dissertation", "improved"), default=None,
                   help="table-2.1 only: the dissertation's protocol (default) or our "
                        "improved settings (docs/results/README.md lists both)")
    p.add_argument("--quick", action="store_true",
                   help="few trials and coarse sweeps (every experiment in minutes)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def run(args) -> int:
    import os

    from .._validate import check_output_folder
    from ..experiments import EXPERIMENTS, run_experiment
    if args.list or not args.name:
        width = max(len(n) for n in EXPERIMENTS)
        for name, spec in EXPERIMENTS.items():
            print(f"{name:{width}s}  {spec.description}")
        return 0
    if args.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {args.jobs}")
    if args.trials is not None and args.trials < 1:
        raise ValueError(f"--trials must be >= 1, got {args.trials}")
    if args.scheduler is not None and args.backend != "dask":
        raise ValueError("--scheduler needs --backend dask")
    out = check_output_folder(args.out or os.path.join("results", args.name), "--out")
    result = run_experiment(args.name, out=out, trials=args.trials, systems=args.systems,
                            methods=args.methods, jobs=args.jobs, seed=args.seed,
                            quick=args.quick, progress=not args.no_progress,
                            backend=args.backend, scheduler=args.scheduler,
                            protocol=args.protocol)
    md = result.attrs.get("markdown")
    if md:
        print(md)
    for path in result.attrs.get("artifacts", []):
        print(f"wrote {path}")
    units = result.attrs.get("units", result)     # an experiment's rows may not be its units
    n_failed = int((units["status"] != "ok").sum()) if "status" in units else 0
    print(f"{len(units)} units ({n_failed} failed), results in {out}")
    return 0
