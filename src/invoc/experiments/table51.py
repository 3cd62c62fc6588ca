"""Table 5.1 and figures 5.2-5.6: learning from demonstration against time-optimal control.

The chain of chapter 5 on the simulated vehicle (:mod:`invoc.systems.quadrotor`):

1. pilot demonstrations of the 2 m translation, recorded at 50 Hz (fig. 5.2);
2. flatness reconstruction and residual IOC on the 16 features of eq. (5.11),
   the identifiability report (a single maneuver and all of them), and, in
   full mode, errors-in-variables IOC on positions and yaw only, with
   standard errors;
3. novel exemplars from perturbed starts with the learned cost (5.2.3);
4. the PD policy by least squares (5.12-5.14), flown from a distribution of
   starts with gusts on the mismatched vehicle (fig. 5.3);
5. the time-optimal baseline: switching-time optimization, costate fit,
   collocation refinement (free final time), iterative learning control on
   the mismatched vehicle (figs. 5.4-5.6), and the final open-loop schedule
   flown from the same distribution of starts;
6. Table 5.1: mean initial and terminal position error of both methods,
   with the flight times.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np
import pandas as pd

from ..observe.plot import save_figure

__all__ = ["table_5_1", "PUBLISHED_5_1"]

#: Table 5.1 of the dissertation (hardware flights), position errors in m, and
#: the flight time difference of section 5.5.
PUBLISHED_5_1 = {"x0_error": (0.5, 0.5), "xf_error": (0.49, 0.21),
                 "time_difference": 0.25, "time_fraction": 0.20}


def _settings(quick: bool, trials: int) -> dict:
    if quick:
        return {"demos": 1, "exemplars": 2, "starts": max(trials, 1) * 3, "ilc": 4,
                "eiv": False}
    return {"demos": 5, "exemplars": 10, "starts": max(trials, 1) * 20, "ilc": 20, "eiv": True}


def _arrival_time(flight, goal, radius: float) -> float:
    """First stored time the position comes within ``radius`` of ``goal`` (NaN if never)."""
    d = np.linalg.norm(flight.x[0, :, :3] - goal, axis=1)
    inside = np.flatnonzero(d <= radius)
    return float(flight.t[inside[0]]) if inside.size else float("nan")


def _start_offsets(rng, count: int, radius: float) -> np.ndarray:
    """Initial-state offsets of norm ``radius`` in random horizontal directions, (count, 12)."""
    ang = rng.uniform(0, 2 * np.pi, count)
    off = np.zeros((count, 12))
    off[:, 0], off[:, 1] = radius * np.cos(ang), radius * np.sin(ang)
    return off


def table_5_1(out: str, *, trials: int = 1, systems=("quadrotor",), methods=("residual",),
              jobs: int = 1, seed: int = 0, quick: bool = False,
              progress: bool = True) -> pd.DataFrame:
    """Run the chapter-5 comparison; writes tables, reports and figures to ``out``.

    ``trials`` scales the number of starts of the Table 5.1 flights (20 per
    trial, 3 in quick mode).  ``methods``: ``"residual"`` always; the full
    mode also runs errors-in-variables IOC on the positions and yaw of one
    manoeuvre, recorded ideally and as flown (about a minute each); quick mode
    runs it only with ``"eiv"`` in ``methods``.  Returns one row per Table 5.1 flight
    (``method``, ``start``, ``x0_error``, ``xf_error``, ``status``);
    ``attrs["markdown"]`` holds the table, ``attrs["artifacts"]`` the files.
    """
    from ..forward import solve_forward
    from ..ioc import fit
    from ..systems import quadrotor as Q
    from ..systems.quadrotor import demonstrations as D
    from ..systems.quadrotor import learning as L
    from ..systems.quadrotor import policy as P
    from ..systems.quadrotor import time_optimal as TO

    os.makedirs(out, exist_ok=True)
    cfg = _settings(quick, trials)
    rng = np.random.default_rng(seed)
    log, artifacts, timings = [], [], {}

    def say(msg):
        log.append(msg)
        if progress:
            print(msg, flush=True)

    goal, tf = D.GOAL, D.HORIZON
    prob = Q.problem(goal=goal, tf=tf, terminal="fixed")
    xf = Q.hover_state(goal)

    # 1. Demonstrations ------------------------------------------------------
    t0 = time.perf_counter()
    demos = D.demonstrations(cfg["demos"], seed=seed)
    timings["demonstrations"] = time.perf_counter() - t0
    say(f"{len(demos)} demonstrations simulated ({timings['demonstrations']:.1f} s)")

    # 2. Flatness and IOC ----------------------------------------------------
    t0 = time.perf_counter()
    recon = [d.reconstruct() for d in demos]
    tq = demos[0].flight.t[demos[0].flight.t <= tf]
    rec_err = np.abs(recon[0].state_at(tq) - demos[0].flight.x[0, :tq.size]).max(axis=0)
    res = fit(prob, recon, method="residual")
    timings["residual"] = time.perf_counter() - t0
    single = L.identifiability_report(prob, [d.intent for d in demos[:1]])
    report = L.identifiability_report(prob, recon, res.weights)
    learned, notes = L.complete_weights(res.weights, report)
    c_true = D.PILOT_WEIGHTS

    def perr(c):
        return float(np.sum((c / np.linalg.norm(c) - c_true / np.linalg.norm(c_true)) ** 2))

    say(f"residual IOC on {len(recon)} flatness reconstructions: parameter error "
        f"{perr(res.weights):.3g} (unit-norm convention)")
    eiv_info = {"run": False}
    if cfg["eiv"] or "eiv" in methods:
        t0 = time.perf_counter()
        eiv_info = {"run": True, "cases": eiv_comparison(out, seed=seed, progress=progress)}
        artifacts += [os.path.join(out, n) for n in ("table-5.1-eiv.md", "table-5.1-eiv.json")]
        timings["eiv"] = time.perf_counter() - t0
        for case, c in eiv_info["cases"].items():
            say(f"EIV on positions and yaw ({case}): {c['message']}, {c['iterations']} "
                f"iterations, {c['seconds']:.0f} s, goodness of fit "
                f"{c['goodness_of_fit']:.3g}, parameter error {c['parameter_error']:.3g}")
    else:
        say("EIV not run (quick mode; add --methods residual eiv)")

    # 3. Novel exemplars -----------------------------------------------------
    t0 = time.perf_counter()
    starts = D.perturbed_starts(cfg["exemplars"], rng, position=0.3, yaw=0.2, velocity=0.2,
                                attitude=0.05, rates=0.1)
    exemplars, failed = [], 0
    for x0 in starts:
        try:
            exemplars.append(solve_forward(prob, learned, x0, xf, intervals=30, degree=6,
                                           warm_start=Q.hover_guess(prob, x0, xf)))
        except Exception:
            failed += 1
    timings["exemplars"] = time.perf_counter() - t0
    say(f"{len(exemplars)} exemplars ({failed} forward solves failed)")

    # 4. Policy ---------------------------------------------------------------
    pol = P.fit_pd_policy(exemplars + recon, goal)
    say("PD gains K1..K9: " + ", ".join(f"{k:.3g}" for k in pol.policy.gains))

    # 5. Time-optimal ---------------------------------------------------------
    t0 = time.perf_counter()
    model = TO.PlanarModel()
    x0p, xfp = np.zeros(5), np.array([goal[0], goal[2], 0.0, 0.0, 0.0])
    structures = [(-1, True, 2, 2)] if quick else None
    sto = TO.switching_time_optimization(x0p, xfp, model, structures=structures, seed=seed)
    sto_fit = TO.fit_costates(sto, x0p, model)
    ref = TO.refine(sto, x0p, xfp, model)
    refined_T = float(ref.tf)
    sched = TO.polish_schedule(TO.schedule_from_trajectory(ref, model), x0p, xfp, model)
    cfit = TO.fit_costates(sched, x0p, model)
    refine_msg = (f"STO schedule certified: {sto_fit.structure_matches}; refined schedule "
                  f"T = {sched.T:.4f} s certified: {cfit.structure_matches}")
    ilc = TO.iterative_learning_control(sched, Q.mismatched_vehicle(), x0p, xfp, model,
                                        iterations=cfg["ilc"])
    timings["time_optimal"] = time.perf_counter() - t0
    say(f"time-optimal: STO T = {sto.T:.3f} s, collocation T* = {refined_T:.3f} s; "
        f"{refine_msg}; ILC terminal error {ilc.error_norms[0]:.3f} -> "
        f"{ilc.error_norms[-1]:.3f}")

    # 6. Table 5.1 flights ----------------------------------------------------
    t0 = time.perf_counter()
    n = cfg["starts"]
    offsets = _start_offsets(rng, n, PUBLISHED_5_1["x0_error"][0])
    batch = 5
    rows, flights_learned, flights_to = [], [], []
    nominal_learned = Q.simulate(Q.mismatched_vehicle(),
                                 Q.HierarchicalController(pol.policy), Q.hover_state(), tf)
    # Flight time: when the nominal flight (no wind) first comes within 10% of
    # the 2 m translation of the goal, for both methods alike.
    radius = 0.1 * float(np.linalg.norm(goal))
    T_learned = _arrival_time(nominal_learned, goal, radius)
    nominal_to = TO.fly_schedule(ilc.final, Q.mismatched_vehicle(), x0p, model,
                                 hold=tf - ilc.final.T)
    T_to = _arrival_time(nominal_to, goal, radius)
    for b0 in range(0, n, batch):
        off = offsets[b0:b0 + batch]
        gusts = Q.Gusts.random(rng, tf, count=2, max_speed=2.0)
        veh = Q.mismatched_vehicle(gusts)
        fl = Q.simulate(veh, Q.HierarchicalController(pol.policy), Q.hover_state() + off, tf)
        fo = TO.fly_schedule(ilc.final, veh, x0p, model, offsets=off)
        flights_learned.append(fl)
        flights_to.append(fo)
        xl = fl.state_at(T_learned if np.isfinite(T_learned) else tf)[:, :3]
        xo = fo.state_at(T_to if np.isfinite(T_to) else ilc.final.T)[:, :3]
        for j in range(off.shape[0]):
            e0 = float(np.linalg.norm(off[j, :3]))
            rows.append({"method": "new", "start": b0 + j, "x0_error": e0,
                         "xf_error": float(np.linalg.norm(xl[j] - goal)),
                         "xf_error_end": float(np.linalg.norm(fl.x[j, -1, :3] - goal)),
                         "status": "ok"})
            rows.append({"method": "time-optimal", "start": b0 + j, "x0_error": e0,
                         "xf_error": float(np.linalg.norm(xo[j] - goal)),
                         "xf_error_end": float("nan"), "status": "ok"})
    timings["flights"] = time.perf_counter() - t0
    df = pd.DataFrame(rows)
    mean = df.groupby("method")[["x0_error", "xf_error"]].mean()

    md = _markdown(mean, T_to, T_learned, refined_T, sto, sto_fit, sched, cfit, ilc, res,
                   report, single,
                   notes, pol, perr, learned, eiv_info, rec_err, len(exemplars), failed, quick,
                   n)
    _write(out, "table-5.1.md", md, artifacts)
    df.to_csv(os.path.join(out, "table-5.1.csv"), index=False)
    artifacts.append(os.path.join(out, "table-5.1.csv"))
    summary = {"settings": cfg, "timings_s": timings, "T_time_optimal": T_to,
               "T_learned": T_learned, "T_sto": sto.T, "T_refined": refined_T,
               "schedule": {"pitch_sign0": sched.pitch_sign0,
                            "thrust_high0": sched.thrust_high0,
                            "pitch_switches": list(sched.pitch_switches),
                            "thrust_switches": list(sched.thrust_switches), "T": sched.T},
               "costates": cfit.c.tolist(),
               "ilc_error_norms": ilc.error_norms.tolist(),
               "ilc_position_errors": ilc.position_errors.tolist(),
               "gains": pol.policy.gains.tolist(), "residual_weights": res.weights.tolist(),
               "learned_weights": learned.tolist(), "eiv": eiv_info, "log": log}
    _write(out, "table-5.1.json", json.dumps(summary, indent=1), artifacts)
    _figures(out, artifacts, demos, recon, nominal_learned, flights_learned, flights_to, ilc,
             model, x0p, goal, T_to, T_learned)
    df.attrs["markdown"] = md
    df.attrs["artifacts"] = artifacts
    df.attrs["summary"] = summary
    return df


def _write(out, name, text, artifacts):
    path = os.path.join(out, name)
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)
    artifacts.append(path)


def _markdown(mean, T_to, T_learned, refined_T, sto, sto_fit, sched, cfit, ilc, res, report,
              single, notes,
              pol, perr, learned, eiv_info, rec_err, n_ex, n_failed, quick, n) -> str:
    pub = PUBLISHED_5_1
    lines = [f"Table 5.1 reproduced on the simulated mismatched vehicle with gusts "
             f"({n} starts{', quick mode' if quick else ''}); published hardware values in "
             "parentheses.", "",
             "| system | measurement | time-optimal | new |", "| --- | --- | --- | --- |",
             f"| Aggressive flight | x_0 error (m) | {mean.loc['time-optimal', 'x0_error']:.2f} "
             f"({pub['x0_error'][0]}) | {mean.loc['new', 'x0_error']:.2f} ({pub['x0_error'][1]}) |",
             f"| | x_f error (m) | {mean.loc['time-optimal', 'xf_error']:.2f} "
             f"({pub['xf_error'][0]}) | {mean.loc['new', 'xf_error']:.2f} ({pub['xf_error'][1]}) |",
             f"| | flight time (s) | {T_to:.2f} | {T_learned:.2f} |", "",
             f"Time-optimal is {T_learned - T_to:.2f} s ({(T_learned - T_to) / T_learned:.0%} of "
             f"the learned flight) faster (published: about {pub['time_difference']} s, "
             f"{pub['time_fraction']:.0%}; negative: slower).  Flight time: when the flight "
             "from the nominal start, without wind, first comes within 0.2 m (10% of the "
             "translation) of the goal; the x_f error is the distance to the goal at that "
             "time of each method, over the perturbed starts with gusts.", "",
             "## Time-optimal baseline", "",
             f"- switching-time optimization (structures tried, least T kept): T = "
             f"{sto.T:.4f} s, pitch switches {np.round(sto.pitch_switches, 4).tolist()}, "
             f"thrust switches {np.round(sto.thrust_switches, 4).tolist()}; costate fit: "
             f"structure reproduced {sto_fit.structure_matches} (not an extremal)",
             f"- collocation refinement (free final time, input bounds): T* = {refined_T:.4f} s",
             f"- its bang-bang structure, least time: T = {sched.T:.4f} s, pitch "
             f"{'+' if sched.pitch_sign0 > 0 else '-'} then switches "
             f"{np.round(sched.pitch_switches, 4).tolist()}, thrust "
             f"{'max' if sched.thrust_high0 else 'min'} then switches "
             f"{np.round(sched.thrust_switches, 4).tolist()}",
             f"- costate fit of that schedule: c = {np.round(cfit.c, 5).tolist()}, relative "
             f"residual {cfit.residual:.2g}, switching structure reproduced: "
             f"{cfit.structure_matches}",
             f"- ILC on the mismatched vehicle, weighted terminal error per iteration: "
             + ", ".join(f"{v:.3f}" for v in ilc.error_norms),
             f"- position error at T: first flight {ilc.position_errors[0]:.3f} m, last "
             f"{ilc.position_errors[-1]:.3f} m (published fig. 5.4: about 0.5 m at the first)",
             "", "## Learning from demonstration", "",
             "- flatness reconstruction of demonstration 0 against the true state, largest "
             "error per state: " + ", ".join(f"{v:.2g}" for v in rec_err),
             f"- residual IOC parameter error (unit-norm): {perr(res.weights):.3g}; weights "
             + ", ".join(f"{v:.3g}" for v in res.weights),
             f"- weights used for the exemplars: " + ", ".join(f"{v:.3g}" for v in learned),
             f"- {n_ex} exemplars ({n_failed} failed forward solves)",
             "- PD gains K1..K9 (K7 unused): " + ", ".join(f"{v:.3g}" for v in pol.policy.gains)
             + "; R^2 of a_x, a_y, a_z, psi'': " + ", ".join(f"{v:.2f}" for v in pol.r_squared),
             "", "### Identifiability of one maneuver (the pilot's intended optimal flight)",
             "", single.markdown(), "",
             "Weakly or not determined by one maneuver: "
             + ", ".join(f"`{n}`" for n in single.names("weak") + single.names("undetermined")),
             "", "### Identifiability of all demonstrations (reconstructed)", "",
             report.markdown(), ""]
    if notes:
        lines += ["Changes made before the forward solves:", ""] + [f"- {s}" for s in notes] + [""]
    if eiv_info.get("run"):
        lines += _eiv_markdown(report.basis_names, eiv_info["cases"])
    else:
        lines += ["Errors-in-variables IOC was not run (quick mode; add "
                  "`--methods residual eiv`).", ""]
    return "\n".join(lines) + "\n"


def eiv_comparison(out: str, *, seed: int = 0, progress: bool = False) -> dict:
    """Errors-in-variables on positions and yaw of one manoeuvre, recorded two ways.

    (a) ``ideal``: the pilot's intended optimal flight of the hidden weights
    on the nominal model, recorded like mocap (the data are optimal for the
    hidden weights: only information limits the estimate); (b) ``pilot``:
    what he flew through the mismatched vehicle (``demonstrations(1,
    seed)``; model mismatch added).  Writes ``table-5.1-eiv.md`` and
    ``table-5.1-eiv.json`` to ``out`` and returns the two cases (weights,
    standard errors, goodness of fit, parameter error, iterations, seconds).
    """
    from ..systems import quadrotor as Q
    from ..systems.quadrotor import demonstrations as D
    from ..systems.quadrotor import learning as L
    os.makedirs(out, exist_ok=True)
    prob = Q.problem(goal=D.GOAL, tf=D.HORIZON, terminal="fixed")
    demo = D.demonstrations(1, seed=seed)[0]
    intent = demo.intent
    ideal = L.mocap_record(intent, intent.x[0], intent.x[-1],
                           rng=np.random.default_rng(seed + 1))
    c_true = D.PILOT_WEIGHTS
    cases = {}
    for case, record in (("ideal", ideal), ("pilot", demo.record)):
        t1 = time.perf_counter()
        e = L.fit_eiv_positions_yaw(prob, record, horizon=D.HORIZON)
        c = e.weights
        cases[case] = {
            "success": bool(e.success), "message": e.message, "weights": c.tolist(),
            "standard_errors": e.standard_errors.tolist(),
            "goodness_of_fit": float(e.goodness_of_fit), "iterations": int(e.n_iterations),
            "seconds": time.perf_counter() - t1,
            "parameter_error": float(np.sum((c / np.linalg.norm(c)
                                             - c_true / np.linalg.norm(c_true)) ** 2))}
        if progress:
            print(f"EIV ({case}): {e.message}, {e.n_iterations} iterations", flush=True)
    _write(out, "table-5.1-eiv.json", json.dumps({"mesh": list(L.EIV_MESH), "seed": seed,
                                                  "hidden_weights": c_true.tolist(),
                                                  "cases": cases}, indent=2), [])
    write_eiv_markdown(out, cases)
    return cases


def write_eiv_markdown(out: str, cases: dict) -> None:
    """``table-5.1-eiv.md`` from the cases of :func:`eiv_comparison` (or its JSON)."""
    from ..systems.quadrotor import BASIS_NAMES
    md = "\n".join(["# Table 5.1 companion: errors-in-variables IOC of the quadrotor", ""]
                    + _eiv_markdown(BASIS_NAMES, cases)) + "\n"
    _write(out, "table-5.1-eiv.md", md, [])


def _eiv_markdown(names, cases) -> list[str]:
    """The hidden weights beside the EIV estimates of the ideal and the flown record."""
    from ..systems.quadrotor.demonstrations import PILOT_WEIGHTS
    a, b = cases["ideal"], cases["pilot"]
    lines = ["### Errors-in-variables on positions and yaw: ideal record vs pilot", "",
             "One manoeuvre, positions and yaw at 50 Hz (1 mm, 3 mrad noise), EIV with "
             "standard errors (`c[0] = 1`). (a) the pilot's intended optimal flight of the "
             "hidden weights on the nominal model, recorded like mocap; (b) what he flew "
             "through the mismatched vehicle (demonstration 0). z = (estimate - hidden) / "
             "standard error: |z| of a few is information, |z| >> 1 is model mismatch; a "
             "relative standard error (to the estimate) above 0.5 marks a weight the "
             "manoeuvre determines weakly; where the weights are that weak the standard errors "
             "are linearizations and |z| can be large without mismatch (see "
             "docs/quadrotor.md).", "",
             "| feature | hidden | (a) ideal | se | z | (b) pilot | se | z |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for j, nm in enumerate(names):
        row = [f"`{nm}`", f"{PILOT_WEIGHTS[j]:.3g}"]
        for c in (a, b):
            w, se = c["weights"][j], c["standard_errors"][j]
            z = (w - PILOT_WEIGHTS[j]) / se if se > 0 else 0.0
            row += [f"{w:.3g}", f"{se:.2g}", f"{z:.1f}"]
        lines.append("| " + " | ".join(row) + " |")
    weak = [nm for j, nm in enumerate(names)
            if a["standard_errors"][j] > 0.5 * abs(a["weights"][j])]
    lines += ["", "| | (a) ideal | (b) pilot |", "| --- | --- | --- |"]
    for key, fmt in (("message", "{}"), ("goodness_of_fit", "{:.3g}"),
                     ("parameter_error", "{:.3g}"), ("iterations", "{}"),
                     ("seconds", "{:.0f}")):
        lines.append(f"| {key.replace('_', ' ')} | {fmt.format(a[key])} | "
                     f"{fmt.format(b[key])} |")
    lines += ["", "Weakly determined by this manoeuvre (standard error above half the estimate "
              "on the ideal record): " + ", ".join(f"`{nm}`" for nm in weak), ""]
    return lines


def _figures(out, artifacts, demos, recon, nominal_learned, flights_learned, flights_to, ilc,
             model, x0p, goal, T_to, T_learned):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..systems.quadrotor import time_optimal as TO

    # Fig. 5.2: demonstrations (3-D and states against time).
    fig = plt.figure(figsize=(11, 4))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    axx, axa = fig.add_subplot(1, 3, 2), fig.add_subplot(1, 3, 3)
    for i, d in enumerate(demos):
        r = d.maneuver
        ax3.plot(r.values[:, 0], r.values[:, 1], -r.values[:, 2], lw=1)
        axx.plot(r.t, r.values[:, 0], ".", ms=2, label=f"demo {i}" if i < 5 else None)
        axx.plot(r.t, r.values[:, 2], ".", ms=2, color="gray")
        tt = np.linspace(0, r.t[-1], 300)
        axa.plot(tt, np.degrees(recon[i].state_at(tt)[:, 7]), lw=1)
    ax3.set_xlabel("x (m)"); ax3.set_ylabel("y (m)"); ax3.set_zlabel("altitude (m)")
    axx.set_xlabel("t (s)"); axx.set_ylabel("x, z (m; z gray)"); axx.legend(fontsize=7)
    axa.set_xlabel("t (s)"); axa.set_ylabel("pitch from flatness (deg)")
    fig.suptitle("Fig. 5.2 analog: pilot demonstrations (50 Hz motion capture)")
    fig.tight_layout()
    _save(fig, out, "fig-5.2.png", artifacts)

    # Fig. 5.3: learned policy flights with gusts.
    fig = plt.figure(figsize=(11, 4))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    axx = fig.add_subplot(1, 2, 2)
    for fl in flights_learned:
        for b in range(fl.n_flights):
            ax3.plot(fl.x[b, :, 0], fl.x[b, :, 1], -fl.x[b, :, 2], lw=0.8)
            axx.plot(fl.t, np.linalg.norm(fl.x[b, :, :3] - goal, axis=1), lw=0.8)
    axx.plot(nominal_learned.t, np.linalg.norm(nominal_learned.x[0, :, :3] - goal, axis=1),
             "k", lw=2, label="nominal start, no wind")
    axx.axvline(T_learned, color="k", ls=":")
    ax3.set_xlabel("x (m)"); ax3.set_ylabel("y (m)"); ax3.set_zlabel("altitude (m)")
    axx.set_xlabel("t (s)"); axx.set_ylabel("distance to goal (m)"); axx.legend(fontsize=7)
    fig.suptitle("Fig. 5.3 analog: learned PD policy, starts 0.5 m off, gusts, mismatched vehicle")
    fig.tight_layout()
    _save(fig, out, "fig-5.3.png", artifacts)

    # Figs. 5.4 / 5.5: first and last ILC flights.
    for name, k in (("fig-5.4.png", 0), ("fig-5.5.png", len(ilc.schedules) - 1)):
        from ..systems import quadrotor as Q
        sch = ilc.schedules[k]
        fl = TO.fly_schedule(sch, Q.mismatched_vehicle(), x0p, model)
        tt = np.linspace(0, sch.T, 200)
        plan = TO.propagate(sch, x0p, model, tt)
        fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
        ax[0].plot(fl.t, fl.x[0, :, 0], label="x flown")
        ax[0].plot(tt, plan[:, 0], "--", label="x planned (2-D model)")
        ax[0].plot(fl.t, fl.x[0, :, 2], label="z flown (down)")
        ax[0].axhline(goal[0], color="k", ls=":")
        ax[0].set_xlabel("t (s)"); ax[0].set_ylabel("m"); ax[0].legend(fontsize=7)
        ax[1].plot(fl.t, np.degrees(fl.x[0, :, 7]), label="pitch flown")
        ax[1].plot(tt, np.degrees(plan[:, 4]), "--", label="pitch planned")
        ax[1].set_xlabel("t (s)"); ax[1].set_ylabel("deg"); ax[1].legend(fontsize=7)
        fig.suptitle(f"Fig. {name[4:7]} analog: ILC iteration {k + 1}, terminal position error "
                     f"{ilc.position_errors[k]:.2f} m")
        fig.tight_layout()
        _save(fig, out, name, artifacts)

    # Fig. 5.6: terminal error per ILC iteration.
    fig, ax = plt.subplots(figsize=(5, 3.4))
    it = np.arange(1, len(ilc.error_norms) + 1)
    ax.plot(it, ilc.error_norms, "o-", label="weighted terminal state error")
    ax.plot(it, ilc.position_errors, "s-", label="position error (m)")
    ax.set_xlabel("ILC iteration"); ax.set_yscale("log"); ax.legend(fontsize=7)
    ax.set_title("Fig. 5.6 analog")
    fig.tight_layout()
    _save(fig, out, "fig-5.6.png", artifacts)


def _save(fig, out, name, artifacts):
    import matplotlib.pyplot as plt
    path = os.path.join(out, name)
    save_figure(fig, path)
    plt.close(fig)
    artifacts.append(path)
