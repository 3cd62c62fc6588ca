"""Study: does a pilot who tracks his intended flight more tightly let IOC recover his cost?

Table 5.1's demonstrations (:func:`invoc.systems.quadrotor.demonstrations.demonstrations`)
are the optimal flight of hidden weights flown through the mismatched vehicle's
inner loop (25/25/8 rad/s attitude bandwidth, set points at 100 Hz), with a
0.1 s reaction delay and an unsteady hand; they are not optimal for any cost of
eq. (5.11), and the learned cost is far from the hidden one.  This study flies
the same intents (same seeds as table-5.1's demonstrations) three ways:

* ``default``: as table-5.1;
* ``tight``: a pilot model that tracks its intent more tightly: attitude loop
  50/50/16 rad/s (the fastest that stays well damped with the 20 ms rotor lag
  of the mismatched vehicle; 80 rad/s diverges), set points at 1 kHz, 20 ms
  delay, a steadier hand (0.05 m/s^2);
* ``tight, nominal vehicle``: the same on a vehicle without mismatch (what
  tracking alone can give),

and measures, for each: how far demonstration 0 strays from its intent, the
residual IOC parameter error on the flatness reconstructions of all five, and
errors-in-variables on demonstration 0's positions and yaw (goodness of fit,
parameter error, how many weights lie within 3 standard errors of the hidden ones).

Usage::

    PYTHONPATH=src python examples/quadrotor_pilot_tracking.py OUT_FOLDER

Writes ``OUT_FOLDER/pilot-tracking.json`` and ``.md``.
"""

import json
import os
import sys
import time

import numpy as np

from invoc.experiments.runner import unit_seed
from invoc.ioc import fit
from invoc.systems import quadrotor as Q
from invoc.systems.quadrotor import demonstrations as D
from invoc.systems.quadrotor import learning as L

TIGHT = {"attitude_bandwidth": (50.0, 50.0, 16.0), "outer_rate": 1000.0,
         "reaction_delay": 0.02, "hand_noise": 0.05}
CONFIGS = {"default": {}, "tight": TIGHT,
           "tight, nominal vehicle": dict(TIGHT, vehicle=Q.nominal_vehicle())}


def _perr(c):
    c, h = np.asarray(c, float), D.PILOT_WEIGHTS
    return float(np.sum((c / np.linalg.norm(c) - h / np.linalg.norm(h)) ** 2))


def study(config: dict, demos: int = 5, seed: int = 0) -> dict:
    prob = Q.problem(goal=D.GOAL, tf=D.HORIZON, terminal="fixed")
    t0 = time.perf_counter()
    ds = [D.demonstrations(1, seed=unit_seed(seed, 0, i), **config)[0] for i in range(demos)]
    fl, it = ds[0].flight, ds[0].intent
    sel = fl.t <= D.HORIZON
    dev = np.abs(fl.x[0, sel] - it.state_at(fl.t[sel])).max(axis=0)
    res = fit(prob, [d.reconstruct() for d in ds], method="residual")
    e = L.fit_eiv_positions_yaw(prob, ds[0].record, horizon=D.HORIZON)
    se = e.standard_errors
    z = np.where(se > 0, (e.weights - D.PILOT_WEIGHTS) / np.where(se > 0, se, 1), 0.0)
    return {"deviation_position": float(dev[:3].max()), "deviation_attitude": float(dev[6:9].max()),
            "deviation_rates": float(dev[9:12].max()), "residual_parameter_error": _perr(res.weights),
            "residual_weights": res.weights.tolist(), "eiv_success": bool(e.success),
            "eiv_goodness_of_fit": float(e.goodness_of_fit), "eiv_parameter_error": _perr(e.weights),
            "eiv_weights": e.weights.tolist(), "eiv_standard_errors": se.tolist(),
            "eiv_within_3se": int(np.sum(np.abs(z[1:]) < 3)), "seconds": time.perf_counter() - t0}


def main(out: str) -> None:
    os.makedirs(out, exist_ok=True)
    results = {}
    for name, cfg in CONFIGS.items():
        results[name] = study(cfg)
        print(name, {k: v for k, v in results[name].items() if not isinstance(v, list)},
              flush=True)
    with open(os.path.join(out, "pilot-tracking.json"), "w") as fh:
        json.dump(results, fh, indent=1)
    rows = ["| pilot model | max deviation from intent: position (m) / attitude (rad) / rates "
            "(rad/s) | residual parameter error | EIV goodness of fit | EIV parameter error | "
            "EIV weights within 3 se (of 15) |", "| --- | --- | --- | --- | --- | --- |"]
    for name, r in results.items():
        rows.append(f"| {name} | {r['deviation_position']:.3f} / {r['deviation_attitude']:.3f} / "
                    f"{r['deviation_rates']:.2f} | {r['residual_parameter_error']:.3g} | "
                    f"{r['eiv_goodness_of_fit']:.3g} | {r['eiv_parameter_error']:.3g} | "
                    f"{r['eiv_within_3se']} |")
    with open(os.path.join(out, "pilot-tracking.md"), "w") as fh:
        fh.write("\n".join(rows) + "\n")
    print("\n".join(rows))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "results/pilot-tracking")
