"""``invoc walking fit|predict``: the walking model on pedestrian tracks (ETH/UCY format)."""

from __future__ import annotations

import json
import os
import sys

import numpy as np

HELP = "fit the walking model to pedestrian tracks and predict paths (chapter 4)"


def add_parser(sub):
    p = sub.add_parser("walking", help=HELP, description=HELP)
    wsub = p.add_subparsers(dest="walking_command", metavar="{fit,predict}")
    f = wsub.add_parser("fit", help="learn one pooled walking cost from every track",
                        description="Learn one pooled cost (eqs. 4.1-4.4) from every track "
                        "that walks to a goal (positions only; heading, velocities and inputs "
                        "follow from smoothing and the dynamics), by the residual method.")
    f.add_argument("tracks", nargs="+", help="ETH/UCY track files (frame_id pedestrian_id x y)")
    f.add_argument("--out", required=True, help="model file to write (JSON)")
    _frame_args(f)
    q = wsub.add_parser("predict", help="predict every track's windows, write ADE/FDE",
                        description="Cut every track into non-overlapping windows of "
                        "OBSERVE + PREDICT samples, give the model the first OBSERVE samples "
                        "and the goal (position and heading at the window's last sample), and "
                        "compare its prediction and two baselines with the track.")
    q.add_argument("model", help="model file written by 'invoc walking fit'")
    q.add_argument("tracks", help="ETH/UCY track file")
    q.add_argument("--observe", type=int, default=8, help="observed samples (default 8)")
    q.add_argument("--predict", type=int, default=12, help="predicted samples (default 12)")
    q.add_argument("--pace", choices=("observed", "model"), default="observed",
                   help="time the predicted path at the last observed speed (default) or at "
                   "the model's own optimal pace")
    q.add_argument("--out", required=True, help="metrics file to write (JSON)")
    q.add_argument("--plot", default=None, help="figure of example windows (PNG)")
    _frame_args(q)
    return p


def _frame_args(p):
    p.add_argument("--frame-step", type=int, default=10,
                   help="frame-id increment per sample (default 10)")
    p.add_argument("--frame-period", type=float, default=0.4,
                   help="seconds per sample (default 0.4)")


def _write_json(path: str, payload: dict) -> None:
    tmp = path + ".tmp"
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(payload, fh, indent=2)
            fh.write("\n")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _read(paths, args):
    from ..observe.pedestrians import read_pedestrian_tracks
    tracks = []
    for path in paths:
        if not os.path.isfile(path):
            raise ValueError(f"{path}: no such file")
        tracks += read_pedestrian_tracks(path, frame_step=args.frame_step,
                                         frame_period=args.frame_period)
    return tracks


def run(args) -> int:
    if args.walking_command == "fit":
        return _fit(args)
    if args.walking_command == "predict":
        return _predict(args)
    raise ValueError("choose 'invoc walking fit' or 'invoc walking predict'")


def _fit(args) -> int:
    from ..systems.pedestrians import PEDESTRIAN_TF_BOUNDS, fit_tracks
    from ..systems.walking import BASIS_NAMES, GOAL_RADIUS
    tracks = _read(args.tracks, args)
    res, used = fit_tracks(tracks)
    model = {"model": "invoc.systems.walking", "basis": list(BASIS_NAMES),
             "weights": [float(v) for v in res.weights], "goal_radius": GOAL_RADIUS,
             "tf_bounds": list(PEDESTRIAN_TF_BOUNDS), "method": "residual",
             "tracks_read": len(tracks), "tracks_fitted": used,
             "sources": [os.path.basename(p) for p in args.tracks],
             "frame_period": args.frame_period}
    _write_json(args.out, model)
    print(f"fitted {used} of {len(tracks)} tracks; weights "
          + ", ".join(f"{n}: {w:.4g}" for n, w in zip(BASIS_NAMES, res.weights)))
    print(f"wrote {args.out}")
    return 0


def _predict(args) -> int:
    from ..systems.pedestrians import predict_tracks
    try:
        with open(args.model, encoding="utf-8") as fh:
            model = json.load(fh)
        weights = model["weights"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{args.model}: not a walking model file ({exc})") from None
    if args.observe < 3 or args.predict < 1:
        raise ValueError(f"--observe must be >= 3 and --predict >= 1, got {args.observe}, "
                         f"{args.predict}")
    tracks = _read([args.tracks], args)
    rep = predict_tracks(weights, tracks, observe=args.observe, predict=args.predict,
                         pace=args.pace, examples=6 if args.plot else 0)
    if rep.n_windows == 0:
        raise ValueError(f"{args.tracks}: no track has {args.observe + args.predict} samples")
    if rep.failed:
        print(f"warning: the model's forward solve failed on {rep.failed} window(s); they are "
              "left out of every method's errors", file=sys.stderr)
    metrics = rep.metrics()
    _write_json(args.out, metrics)
    for name in ("model", "constant_velocity", "straight_to_goal"):
        print(f"{name:18s} ADE {metrics[name]['ade']:.3f} m  FDE {metrics[name]['fde']:.3f} m")
    print(f"{metrics['n_tracks']} tracks, {rep.n_windows} windows; wrote {args.out}")
    if args.plot:
        _plot(rep, args.plot, os.path.basename(args.tracks))
        print(f"wrote {args.plot}")
    return 0


def _plot(rep, path: str, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = len(rep.examples)
    cols = min(3, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.6 * rows), squeeze=False)
    styles = {"model": ("tab:red", "-", "walking model"),
              "constant_velocity": ("tab:gray", ":", "constant velocity"),
              "straight_to_goal": ("tab:orange", "--", "straight to goal")}
    for ax, ex in zip(axes.ravel(), rep.examples):
        ax.plot(*ex["observed"].T, "o-", color="tab:blue", ms=3, label="observed")
        fut = np.concatenate([ex["observed"][-1:], ex["future"]])
        ax.plot(*fut.T, "o-", color="tab:green", ms=3, label="true future")
        for key, (color, ls, label) in styles.items():
            p = np.concatenate([ex["observed"][-1:], ex[key]])
            ax.plot(*p.T, ls, color=color, lw=1.5, label=label)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{title}: goal-conditioned prediction")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)



