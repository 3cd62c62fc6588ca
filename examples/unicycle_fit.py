"""Fit, predict and plot the noisy unicycle example through the Python API.

The same steps as::

    invoc fit examples/data/unicycle_noisy.csv --problem examples/unicycle_problem.py --out result.json
    invoc predict result.json examples/data/unicycle_noisy.csv --plot unicycle_fit.png

Run from the repository root: ``python examples/unicycle_fit.py [OUT.png]``.
"""

import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from generate_unicycle_data import TRUE_WEIGHTS  # noqa: E402
from unicycle_problem import problem  # noqa: E402

import invoc  # noqa: E402
from invoc.metrics import feature_error, parameter_error, predict, trajectory_error  # noqa: E402
from invoc.observe.plot import plot_observations  # noqa: E402


def main(out_png: str = "unicycle_fit.png") -> invoc.IOCResult:
    # 1. samples -> continuous observations: cubic smoothing splines per
    #    channel, smoothing chosen by generalized cross-validation
    data = os.path.join(HERE, "data", "unicycle_noisy.csv")
    observations, labels = invoc.read_observations(data, problem, return_labels=True)
    for lb, obs in zip(labels, observations):
        lam = ", ".join(f"{v:.2g}" for v in obs.stats.extra["smoothing"])
        noise = ", ".join(f"{v:.2g}" for v in obs.stats.extra["noise_estimate"])
        print(f"{lb}: {len(obs)} samples; smoothing lam per channel [{lam}], "
              f"noise estimate [{noise}]")

    # 2. the residual method: no forward solves
    result = invoc.fit(problem, observations, method="residual")
    for name, w, w0 in zip(problem.basis_names, result.weights, TRUE_WEIGHTS):
        print(f"  {name:<12} learned {w:.6f}   true {w0:.6f}")
    print(f"parameter error {parameter_error(result.weights, TRUE_WEIGHTS):.3g}, "
          f"condition {result.condition:.3g}")

    # 3. predict each run from its own initial state with the learned weights
    predictions = [predict(problem, result.weights, obs) for obs in observations]
    for lb, obs, pred in zip(labels, observations, predictions):
        print(f"{lb}: trajectory error {trajectory_error(pred, obs):.3g}, "
              f"feature error {feature_error(problem, pred, obs):.3g}")

    # 4. plot samples, smoothed observation and prediction per channel
    plot_observations(problem, observations, predictions, labels=labels, path=out_png,
                      title="unicycle: noisy samples, smoothed observation, prediction")
    print(f"wrote {out_png}")
    return result


if __name__ == "__main__":
    main(*sys.argv[1:2])
