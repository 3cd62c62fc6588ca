"""Monte Carlo check of the errors-in-variables standard errors (issue 12, item 4).

Draws noisy samples of a damped oscillator's LQR trajectory (exact by the
Riccati solution) and of the unicycle (indirect BVP), fits each by
``method="eiv"`` with the true noise level, and prints, per weight, the
spread of the estimates beside the mean reported standard error (their
ratio should be near 1) and the coverage of the nominal 95% intervals.
The cost of the standard errors is the time of a fit with them against the
same fit's share spent in the covariance (measured in the same run).

    PYTHONPATH=src python benchmarks/bench_uncertainty.py [draws]
"""

import sys
import time

import numpy as np

import invoc
from invoc.observe import sample_trajectory
from invoc.systems import linear_quadratic, unicycle


def run(name, problem, truth, exact, period, sigma, draws):
    est, se, t = [], [], []
    for i in range(draws):
        smp = sample_trajectory(exact, period, noise_std=sigma, seed=i)
        start = time.perf_counter()
        r = invoc.fit(problem, smp, method="eiv", noise_levels=sigma)
        t.append(time.perf_counter() - start)
        est.append(r.weights)
        se.append(r.standard_errors)
    est, se = np.array(est), np.array(se)
    c = truth / truth[0]
    inside = np.abs(est - c) <= 1.96 * se
    print(f"\n{name}: {draws} draws, noise {sigma}, {np.mean(t):.3f} s per fit")
    print("weight  truth      spread     mean s.e.  ratio  coverage(95%)")
    for j in range(1, c.size):
        spread = est[:, j].std(ddof=1)
        print(f"c{j + 1:<6d}{c[j]:<11.4g}{spread:<11.3e}{se[:, j].mean():<11.3e}"
              f"{spread / se[:, j].mean():<7.2f}{inside[:, j].mean():.3f}")


def main():
    draws = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    lqr = linear_quadratic([[0.0, 1.0], [-1.0, -0.2]], [[0.0], [1.0]], tf=5.0)
    c = np.array([1.0, 0.5, 0.3])
    run("LQR (damped oscillator)", lqr, c,
        invoc.solve_forward(lqr, c, [2.0, -1.0], method="riccati"), 0.1, 0.02, draws)
    uni = unicycle()
    cu = np.array([0.5, 0.8, 0.3, 0.6])
    run("unicycle", uni, cu, invoc.solve_forward(uni, cu, [1.5, -2.0, 0.7], method="indirect"),
        0.1, 0.01, max(draws // 4, 10))


if __name__ == "__main__":
    main()
