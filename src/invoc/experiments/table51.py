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
   and the flight times: how long each method's flight from the nominal
   start takes, the envelope (peak thrust, peak pitch rate) it uses, and the
   time-optimal schedule under the envelope the learned flight used.

Every piece of work is a unit of :func:`~invoc.experiments.runner.run_units`
(one per demonstration, per exemplar, per Table 5.1 start and method, the
time-optimal plan, the ILC run, each EIV case), kept in
``out/results.sqlite`` as it finishes: an interrupted run resumes where it
stopped, ``jobs`` runs the units of a stage in parallel, and every unit
draws its random numbers from the seed and its own index, so the table is
the same for the same seed whatever ``jobs`` or interruptions.  Stages run
in dependency order (demonstrations -> IOC -> exemplars -> policy ->
flights); a unit's inputs from an earlier stage travel in its parameters.
"""

from __future__ import annotations

import json
import os
import textwrap

import numpy as np
import pandas as pd

from ..observe.plot import save_figure
from .common import write_text
from .runner import run_units, unit_seed
from .store import ResultStore, config_hash

__all__ = ["table_5_1", "PUBLISHED_5_1", "eiv_comparison", "write_eiv_markdown"]

EXPERIMENT = "table-5.1"
#: Table 5.1 of the dissertation (hardware flights), position errors in m, and
#: the flight time difference of section 5.5.
PUBLISHED_5_1 = {"x0_error": (0.5, 0.5), "xf_error": (0.49, 0.21),
                 "time_difference": 0.25, "time_fraction": 0.20}
#: Random-number streams: unit_seed(seed, stream, index).
_DEMO, _EXEMPLAR, _START = 0, 1, 2
#: Samples per full-state flight that the policy fit uses (fit_pd_policy's default).
_POLICY_SAMPLES = 200
#: Distances to the goal (m) for the flight times: 10, 5 and 2.5 % of the translation.
_RADII = (0.2, 0.1, 0.05)


def _settings(quick: bool, trials: int) -> dict:
    if quick:
        return {"demos": 1, "exemplars": 2, "starts": max(trials, 1) * 3, "ilc": 4,
                "eiv": False}
    return {"demos": 5, "exemplars": 10, "starts": max(trials, 1) * 20, "ilc": 20, "eiv": True}


# --- JSON-safe forms of what travels between stages ------------------------------------

def _schedule_dict(s) -> dict:
    return {"pitch_sign0": int(s.pitch_sign0), "thrust_high0": bool(s.thrust_high0),
            "pitch_switches": [float(v) for v in s.pitch_switches],
            "thrust_switches": [float(v) for v in s.thrust_switches], "T": float(s.T)}


def _schedule(d: dict):
    from ..systems.quadrotor.time_optimal import BangBangSchedule
    return BangBangSchedule(int(d["pitch_sign0"]), bool(d["thrust_high0"]),
                            tuple(d["pitch_switches"]), tuple(d["thrust_switches"]),
                            float(d["T"]))


def _model_dict(m) -> dict:
    return {"pitch_rate_max": float(m.pitch_rate_max), "thrust_min": float(m.thrust_min),
            "thrust_max": float(m.thrust_max)}


def _samples(tr) -> dict:
    """A full-state flight at the policy fit's sample times (it is rebuilt from these)."""
    t = np.linspace(tr.t0, tr.tf, _POLICY_SAMPLES)
    return {"t": t.tolist(), "x": tr.state_at(t).tolist(), "u": tr.input_at(t).tolist()}


def _trajectory(d: dict):
    from ..trajectory import Trajectory
    return Trajectory(np.asarray(d["t"]), np.asarray(d["x"]), np.asarray(d["u"]))


def _record_dict(r) -> dict:
    return {"t": np.asarray(r.t).tolist(), "values": np.asarray(r.values).tolist(),
            "channels": list(r.channels)}


def _record(d: dict):
    from ..observe.samples import Samples
    return Samples(np.asarray(d["t"]), np.asarray(d["values"]), d["channels"])


def _report_dict(rep) -> dict:
    return {"markdown": rep.markdown(), "weak": rep.names("weak"),
            "undetermined": rep.names("undetermined"), "names": list(rep.basis_names)}


def _flight_summary(t, x, u, goal) -> dict:
    """Flight-time measures of one flight ``x (S, 12)``, ``u (S, 4)`` at times ``t``.

    ``first_*``: first time within the radius of the goal; ``settle_*``: the
    time after which it stays within (NaN if it does not by the end); peak
    thrust over ``m g`` of the model and peak absolute pitch rate.
    """
    from ..systems.quadrotor import NOMINAL
    t, x, u = np.asarray(t, float), np.asarray(x, float), np.asarray(u, float)
    d = np.linalg.norm(x[:, :3] - np.asarray(goal, float), axis=1)
    out = {}
    for r in _RADII:
        inside = d <= r
        first = np.flatnonzero(inside)
        out[f"first_{r:g}"] = float(t[first[0]]) if first.size else float("nan")
        outside = np.flatnonzero(~inside)
        if not inside[-1]:
            out[f"settle_{r:g}"] = float("nan")
        else:
            out[f"settle_{r:g}"] = float(t[outside[-1] + 1]) if outside.size else float(t[0])
    arrived = t >= out["first_0.2"] if np.isfinite(out["first_0.2"]) else np.zeros(t.size, bool)
    out["after_arrival"] = float(d[arrived].max()) if arrived.any() else float("nan")
    mg = NOMINAL.mass * NOMINAL.gravity
    out["peak_thrust"] = float(u[:, 3].max() / mg)
    out["min_thrust"] = float(u[:, 3].min() / mg)
    out["peak_pitch_rate"] = float(np.abs(x[:, 10]).max())
    out["peak_pitch"] = float(np.abs(x[:, 7]).max())
    return out


def _planar_summary(tr, goal) -> dict:
    """:func:`_flight_summary` of a planar time-optimal trajectory (5 states, 2 inputs)."""
    t = np.linspace(tr.t0, tr.tf, 3001)
    x, u2 = np.zeros((t.size, 12)), tr.input_at(t)
    x[:, [0, 2, 3, 5, 7]] = tr.state_at(t)  # (q1, q3, v1, v3, theta) in A.9 places
    x[:, 10] = u2[:, 0]                    # the pitch rate is the planar model's input
    u = np.zeros((t.size, 4))
    u[:, 3] = u2[:, 1]
    return _flight_summary(t, x, u, goal)


def _planned_summary(tr, goal) -> dict:
    t = np.linspace(tr.t0, tr.tf, 3001)
    return _flight_summary(t, tr.state_at(t), tr.input_at(t), goal)


# --- the units ---------------------------------------------------------------------------

def _task():
    from ..systems import quadrotor as Q
    from ..systems.quadrotor import demonstrations as D
    return Q.problem(goal=D.GOAL, tf=D.HORIZON, terminal="fixed"), D.GOAL, D.HORIZON


def _demo_unit(unit: dict) -> dict:
    """One demonstration: its record (what the learner sees) and reconstruction checks."""
    from ..systems.quadrotor import demonstrations as D
    from ..systems.quadrotor import learning as L
    prob, goal, tf = _task()
    demo = D.demonstrations(1, seed=unit_seed(unit["seed"], _DEMO, unit["index"]))[0]
    recon = demo.reconstruct()
    tq = demo.flight.t[demo.flight.t <= tf]
    err = np.abs(recon.state_at(tq) - demo.flight.x[0, :tq.size]).max(axis=0)
    out = {"record": _record_dict(demo.record), "reconstruction": _samples(recon),
           "reconstruction_error": err.tolist()}
    if unit["index"] == 0:
        # What one manoeuvre can determine at all: the pilot's intended flight.
        out["single_report"] = _report_dict(L.identifiability_report(prob, [demo.intent]))
    return out


def _intent_unit(unit: dict) -> dict:
    """The hidden cost's optimal flight from the nominal start (flight-time reference)."""
    from ..systems.quadrotor import demonstrations as D
    from ..systems.quadrotor import hover_state
    tr = D.intended_flight(hover_state())
    return {"summary": _planned_summary(tr, D.GOAL)}


def _ioc_unit(unit: dict) -> dict:
    """Residual IOC on the flatness reconstructions of every demonstration record."""
    from ..ioc import fit
    from ..systems.quadrotor import demonstrations as D
    from ..systems.quadrotor import flatness as F
    from ..systems.quadrotor import learning as L
    from ..systems.quadrotor.model import NOMINAL
    prob, goal, tf = _task()
    noise = (*(D.MOCAP_NOISE[0],) * 3, D.MOCAP_NOISE[1])
    recon = []
    for rec in unit["records"]:
        r = _record(rec)
        recon.append(F.flat_trajectory(r.t, r.values[:, :3], r.values[:, 3], noise=noise,
                                       params=NOMINAL, window=(0.0, tf)))
    res = fit(prob, recon, method="residual")
    report = L.identifiability_report(prob, recon, res.weights)
    learned, notes = L.complete_weights(res.weights, report)
    return {"weights": np.asarray(res.weights).tolist(), "learned": learned.tolist(),
            "notes": list(notes), "report": _report_dict(report)}


def _exemplar_unit(unit: dict) -> dict:
    """A novel exemplar (5.2.3): the learned cost's optimal flight from a perturbed start."""
    from ..forward import solve_forward
    from ..systems import quadrotor as Q
    from ..systems.quadrotor import demonstrations as D
    prob, goal, tf = _task()
    if unit.get("input_bounds") is not None:
        prob = Q.problem(goal=goal, tf=tf, terminal="fixed", input_bounds=unit["input_bounds"])
    xf = Q.hover_state(goal)
    if unit["index"] == "nominal":
        x0 = Q.hover_state()
    else:
        rng = np.random.default_rng(unit_seed(unit["seed"], _EXEMPLAR, unit["index"]))
        x0 = D.perturbed_starts(1, rng, position=0.3, yaw=0.2, velocity=0.2, attitude=0.05,
                                rates=0.1)[0]
    # From exact hover (the nominal start) the hover guess is a symmetric point the bounded
    # solve does not leave (1000 IPOPT iterations); warm-started from exemplar 0's flight it
    # converges in a few seconds.  A failed solve raises: the runner records the unit as
    # failed with its reason.
    warm = (_trajectory(unit["warm_start"]) if unit.get("warm_start") is not None
            else Q.hover_guess(prob, x0, xf))
    tr = solve_forward(prob, np.asarray(unit["weights"]), x0, xf, intervals=30, degree=6,
                       warm_start=warm)
    return {"trajectory": _samples(tr), "summary": _planned_summary(tr, goal),
            "dynamics_defect": float(tr.stats.extra.get("dynamics_defect", np.nan))}


def _exemplar_bounds(spec):
    """``exemplar_input_bounds`` of :func:`table_5_1` as JSON lists (or None)."""
    from ..systems.quadrotor import actuator_bounds
    if spec is None:
        return None
    if isinstance(spec, str):
        if spec != "vehicle":
            raise ValueError(f"exemplar_input_bounds must be 'vehicle', None or (lower, upper), "
                             f"got {spec!r}")
        spec = actuator_bounds()
    lb, ub = (np.asarray(b, float).reshape(4) for b in spec)
    return [lb.tolist(), ub.tolist()]


def _plan(model, seed: int, quick: bool) -> dict:
    """STO, costate fit, refinement, least time of the refined structure, certification."""
    from ..systems.quadrotor import time_optimal as TO
    _, goal, _ = _task()
    x0p, xfp = np.zeros(5), np.array([goal[0], goal[2], 0.0, 0.0, 0.0])
    structures = [(-1, True, 2, 2)] if quick else None
    sto = TO.switching_time_optimization(x0p, xfp, model, structures=structures, seed=seed)
    sto_fit = TO.fit_costates(sto, x0p, model)
    ref = TO.refine(sto, x0p, xfp, model)
    sched = TO.polish_schedule(TO.schedule_from_trajectory(ref, model), x0p, xfp, model)
    cfit = TO.fit_costates(sched, x0p, model)
    return {"bounds": _model_dict(model), "sto": _schedule_dict(sto),
            "sto_certified": bool(sto_fit.structure_matches), "refined_T": float(ref.tf),
            "schedule": _schedule_dict(sched), "costates": np.asarray(cfit.c).tolist(),
            "costate_residual": float(cfit.residual),
            "certified": bool(cfit.structure_matches)}


def _plan_unit(unit: dict) -> dict:
    from ..systems.quadrotor import time_optimal as TO
    model = TO.PlanarModel() if unit.get("model") is None else TO.PlanarModel(**unit["model"])
    return _plan(model, unit["seed"], unit["quick"])


def _matched_unit(unit: dict) -> dict:
    """The time-optimal flight under other bounds: collocation refinement from a schedule.

    Switching-time optimization is not rerun (with other bounds its random
    restarts take minutes and may find nothing); the collocation solver with
    free final time starts from the given schedule's trajectory.  Records the
    least time ``T*``, the singular pitch arcs it has (eqs. 5.26-5.28) and,
    where the optimum is bang-bang, the polished and certified schedule.
    """
    from ..systems.quadrotor import time_optimal as TO
    _, goal, _ = _task()
    x0p, xfp = np.zeros(5), np.array([goal[0], goal[2], 0.0, 0.0, 0.0])
    model = TO.PlanarModel(**unit["model"])
    ref = TO.refine(_schedule(unit["schedule"]), x0p, xfp, model)
    arcs = TO.singular_arcs(ref, model)
    out = {"refined_T": float(ref.tf), "singular_intervals": arcs.intervals,
           "singular_fraction": arcs.fraction, "pitch_deviation_5_27": arcs.pitch_deviation,
           "rate_deviation_5_28": arcs.rate_deviation, "planned": _planar_summary(ref, goal)}
    if arcs.intervals:
        # A bang-bang schedule cannot represent a singular arc (polishing one would
        # only run out of iterations).
        out.update(polished=None, certified=False,
                   polish_failure="singular arcs: the optimum is not bang-bang")
        return out
    try:
        sched = TO.polish_schedule(TO.schedule_from_trajectory(ref, model), x0p, xfp, model)
        cfit = TO.fit_costates(sched, x0p, model)
        out.update(polished=_schedule_dict(sched), certified=bool(cfit.structure_matches))
    except RuntimeError as exc:
        out.update(polished=None, certified=False, polish_failure=str(exc))
    return out


def _ilc_unit(unit: dict) -> dict:
    from ..systems import quadrotor as Q
    from ..systems.quadrotor import time_optimal as TO
    _, goal, _ = _task()
    x0p, xfp = np.zeros(5), np.array([goal[0], goal[2], 0.0, 0.0, 0.0])
    ilc = TO.iterative_learning_control(_schedule(unit["schedule"]), Q.mismatched_vehicle(),
                                        x0p, xfp, TO.PlanarModel(), iterations=unit["iterations"])
    return {"schedules": [_schedule_dict(s) for s in ilc.schedules],
            "error_norms": ilc.error_norms.tolist(),
            "position_errors": ilc.position_errors.tolist()}


def _start(seed: int, index: int, radius: float):
    """Start ``index`` of Table 5.1: an offset of norm ``radius`` in a random horizontal
    direction, (12,), and the gusts of that flight (both methods fly the same)."""
    from ..systems import quadrotor as Q
    _, _, tf = _task()
    rng = np.random.default_rng(unit_seed(seed, _START, index))
    ang = rng.uniform(0, 2 * np.pi)
    off = np.zeros(12)
    off[0], off[1] = radius * np.cos(ang), radius * np.sin(ang)
    return off, Q.Gusts.random(rng, tf, count=2, max_speed=2.0)


def _flight_unit(unit: dict) -> dict:
    """One Table 5.1 flight of one method (``index`` "nominal": nominal start, no wind)."""
    from ..systems import quadrotor as Q
    from ..systems.quadrotor import time_optimal as TO
    _, goal, tf = _task()
    if unit["index"] == "nominal":
        off, veh = np.zeros(12), Q.mismatched_vehicle()
    else:
        off, gusts = _start(unit["seed"], unit["index"], unit["radius"])
        veh = Q.mismatched_vehicle(gusts)
    if unit["method"] == "new":
        ctl = Q.HierarchicalController(Q.PDPolicy(unit["gains"], goal))
        fl = Q.simulate(veh, ctl, Q.hover_state() + off, tf)
    else:
        sch = _schedule(unit["schedule"])
        # After T a position LQR holds the goal (the nominal flight's settling is measured).
        hold = tf - sch.T if unit["index"] == "nominal" else 0.0
        fl = TO.fly_schedule(sch, veh, np.zeros(5), TO.PlanarModel(), hold=hold,
                             offsets=off[None], hold_at=goal)
    x, u = fl.x[0], fl.u[0]
    return {"x0_error": float(np.linalg.norm(off[:3])), "t": fl.t.tolist(),
            "position": x[:, :3].tolist(), "pitch": x[:, 7].tolist(),
            "summary": _flight_summary(fl.t, x, u, goal)}


def _eiv_unit(unit: dict) -> dict:
    """Errors-in-variables on positions and yaw of one manoeuvre (see :func:`eiv_comparison`)."""
    import time

    from ..systems.quadrotor import demonstrations as D
    from ..systems.quadrotor import learning as L
    prob, _, tf = _task()
    seed = unit["seed"]
    demo = D.demonstrations(1, seed=unit_seed(seed, _DEMO, 0))[0]     # demonstration 0
    if unit["case"] == "ideal":
        intent = demo.intent
        record = L.mocap_record(intent, intent.x[0], intent.x[-1],
                                rng=np.random.default_rng(unit_seed(seed, _DEMO, 0, 1)))
    else:
        record = demo.record
    t1 = time.perf_counter()
    e = L.fit_eiv_positions_yaw(prob, record, horizon=tf)
    c, c_true = e.weights, D.PILOT_WEIGHTS
    return {"success": bool(e.success), "message": e.message, "weights": c.tolist(),
            "standard_errors": e.standard_errors.tolist(),
            "goodness_of_fit": float(e.goodness_of_fit), "iterations": int(e.n_iterations),
            "seconds": time.perf_counter() - t1, "parameter_error": _perr(c, c_true)}


def _perr(c, c_true) -> float:
    c, c_true = np.asarray(c, float), np.asarray(c_true, float)
    return float(np.sum((c / np.linalg.norm(c) - c_true / np.linalg.norm(c_true)) ** 2))


#: Unit kinds and their workers; :func:`_unit` looks them up when it runs.
_WORKERS = {"demo": _demo_unit, "intent": _intent_unit, "ioc": _ioc_unit,
            "exemplar": _exemplar_unit, "plan": _plan_unit, "ilc": _ilc_unit,
            "flight": _flight_unit, "eiv": _eiv_unit, "matched": _matched_unit}


def _unit(unit: dict) -> dict:
    record = _WORKERS[unit["kind"]](unit)
    clash = (set(record) & set(unit)) - {"status", "reason"}
    if clash:   # the runner stores {**unit, **record}: a clash would hide the unit's input
        raise RuntimeError(f"unit {unit['key']}: record fields {sorted(clash)} shadow its "
                           "parameters")
    return record


# --- the experiment ----------------------------------------------------------------------

class _Stages:
    """Runs the units of one stage through the runner; records by key."""

    def __init__(self, out: str, config: dict, jobs: int, progress: bool):
        self.store = ResultStore(os.path.join(out, "results.sqlite"))
        self.config, self.jobs, self.progress = config, jobs, progress
        self.chash = config_hash({"experiment": EXPERIMENT, **config})
        self.frames = []

    def run(self, units: list[dict]) -> dict[str, dict]:
        """Run (or read back) ``units``; their records as stored (JSON), by key.

        Records are always read back from the store, so a fresh run and a
        resumed one hand the later stages the same numbers.  A stored unit
        whose parameters differ from this run's (an earlier stage changed,
        e.g. after a code change) is an error, not a silent stale result.
        """
        df = run_units(EXPERIMENT, self.config, units, _unit, store=self.store, jobs=self.jobs,
                       progress=self.progress)
        self.frames.append(df)
        done = self.store.finished(EXPERIMENT, self.chash)
        out = {}
        for u in units:
            rec = done[u["key"]]
            for k, v in u.items():
                if _canonical(rec.get(k)) != _canonical(v):
                    raise ValueError(
                        f"{self.store.path}: the stored unit {u['key']} of {EXPERIMENT} was "
                        f"computed from another {k!r} than this run's (an earlier stage "
                        "changed); remove the file or choose another --out")
            out[u["key"]] = rec
        return out

    @staticmethod
    def require(rec: dict) -> dict:
        """The record of a unit the chain cannot do without, or a clear error."""
        if rec.get("status") != "ok":
            raise RuntimeError(f"table-5.1: unit {rec['key']} failed ({rec.get('reason')}); "
                               "the later stages need it")
        return rec


def table_5_1(out: str, *, trials: int = 1, systems=("quadrotor",), methods=("residual",),
              jobs: int = 1, seed: int = 0, quick: bool = False,
              exemplar_input_bounds="vehicle", progress: bool = True) -> pd.DataFrame:
    """Run (or resume) the chapter-5 comparison; writes tables, reports and figures to ``out``.

    ``trials`` scales the number of starts of the Table 5.1 flights (20 per
    trial, 3 in quick mode).  ``methods``: ``"residual"`` always; the full
    mode also runs errors-in-variables IOC on the positions and yaw of one
    manoeuvre, recorded ideally and as flown (a minute or two each); quick
    mode runs it only with ``"eiv"`` in ``methods``.  ``jobs`` processes run
    the units of each stage; finished units are kept in ``out/results.sqlite``
    and read back when the same command runs again.

    ``exemplar_input_bounds``: the input box under which the novel exemplars
    (5.2.3) are forward-solved with the learned cost.  ``"vehicle"``
    (default): :func:`invoc.systems.quadrotor.actuator_bounds`, the thrust
    range of eq. (5.17) and the torques one rotor pair can deliver.  The
    reason: the learned cost barely penalizes torque, and its unconstrained
    optimum starts with a torque impulse (a refined mesh resolves one with
    about 30 times the hover thrust and 200 N m: optimal for that cost, not
    flyable, and without refinement every solve fails the forward solvers'
    dynamics check), so no exemplar reaches the policy fit.  A demonstrator
    solving for exemplars solves under the actuator limits it flies with.
    ``None``: unbounded (the dissertation's formulation); or a
    ``(lower, upper)`` pair of (4,) arrays.

    Returns one row per Table 5.1 flight (``method``, ``start``, ``x0_error``,
    ``xf_error``, ``xf_error_T``, ``status``); ``attrs["markdown"]`` holds the
    table, ``attrs["artifacts"]`` the files, ``attrs["units"]`` every unit's row.
    """
    from ..systems.quadrotor import NOMINAL
    from ..systems.quadrotor import demonstrations as D
    from ..systems.quadrotor import policy as P
    from ..systems.quadrotor import time_optimal as TO

    os.makedirs(out, exist_ok=True)
    cfg = _settings(quick, trials)
    cfg["eiv"] = bool(cfg["eiv"] or "eiv" in methods)
    radius = PUBLISHED_5_1["x0_error"][0]
    stages = _Stages(out, {"seed": int(seed), "quick": bool(quick), **cfg}, jobs, progress)
    log = []

    def say(msg):
        log.append(msg)
        if progress:
            print(msg, flush=True)

    base = {"seed": int(seed), "quick": bool(quick)}
    _, goal, tf = _task()

    # 1. Demonstrations, the hidden cost's own flight, the time-optimal plan, EIV.
    units = [{"key": f"demo/{i}", "kind": "demo", "index": i, **base}
             for i in range(cfg["demos"])]
    units += [{"key": "intent/nominal", "kind": "intent", **base},
              {"key": "plan/default", "kind": "plan", "model": None, **base}]
    if cfg["eiv"]:
        units += [{"key": f"eiv/{case}", "kind": "eiv", "case": case, **base}
                  for case in ("ideal", "pilot")]
    s1 = stages.run(units)
    demos = [s1[f"demo/{i}"] for i in range(cfg["demos"]) if s1[f"demo/{i}"]["status"] == "ok"]
    if not demos:
        raise RuntimeError("table-5.1: every demonstration failed: "
                           + "; ".join(str(s1[f'demo/{i}'].get('reason'))
                                       for i in range(cfg["demos"])))
    plan = stages.require(s1["plan/default"])
    say(f"{len(demos)} demonstrations recorded; time-optimal plan T = "
        f"{plan['schedule']['T']:.4f} s (certified: {plan['certified']})")
    eiv_cases = None
    if cfg["eiv"]:
        eiv_cases = {case: stages.require(s1[f"eiv/{case}"]) for case in ("ideal", "pilot")}
        eiv_cases = {case: {k: r[k] for k in _EIV_FIELDS} for case, r in eiv_cases.items()}
        _write_eiv_files(out, eiv_cases, seed)
        for case, c in eiv_cases.items():
            say(f"EIV on positions and yaw ({case}): {c['message']}, {c['iterations']} "
                f"iterations, goodness of fit {c['goodness_of_fit']:.3g}, parameter error "
                f"{c['parameter_error']:.3g}")
    else:
        say("EIV not run (quick mode; add --methods residual eiv)")

    # 2. Residual IOC on the reconstructions; ILC of the time-optimal schedule.
    s2 = stages.run([{"key": "ioc", "kind": "ioc", "records": [d["record"] for d in demos],
                      **base},
                     {"key": "ilc", "kind": "ilc", "schedule": plan["schedule"],
                      "iterations": cfg["ilc"], **base}])
    ioc, ilc = stages.require(s2["ioc"]), stages.require(s2["ilc"])
    say(f"residual IOC on {len(demos)} flatness reconstructions: parameter error "
        f"{_perr(ioc['weights'], D.PILOT_WEIGHTS):.3g} (unit-norm convention); ILC terminal "
        f"error {ilc['error_norms'][0]:.3f} -> {ilc['error_norms'][-1]:.3f}")

    # 3. Novel exemplars with the learned cost (and its flight from the nominal start).
    ex_bounds = _exemplar_bounds(exemplar_input_bounds)
    ex = {"kind": "exemplar", "weights": ioc["learned"], "input_bounds": ex_bounds, **base}
    s3 = stages.run([{"key": f"exemplar/{k}", "index": k, **ex}
                     for k in range(cfg["exemplars"])])
    first = s3["exemplar/0"]
    s3.update(stages.run([{"key": "exemplar/nominal", "index": "nominal", **ex,
                           "warm_start": (first["trajectory"] if first["status"] == "ok"
                                          else None)}]))
    exemplars = [s3[f"exemplar/{k}"] for k in range(cfg["exemplars"])]
    ok_ex = [e for e in exemplars if e["status"] == "ok"]
    failed = len(exemplars) - len(ok_ex)
    say(f"{len(ok_ex)} exemplars ({failed} forward solves failed)")

    # 4. The policy (least squares, in this process: it is quick and exact).
    pol = P.fit_pd_policy([_trajectory(e["trajectory"]) for e in ok_ex]
                          + [_trajectory(d["reconstruction"]) for d in demos], goal,
                          samples=_POLICY_SAMPLES)
    gains = pol.policy.gains.tolist()
    say("PD gains K1..K9: " + ", ".join(f"{k:.3g}" for k in gains))

    # 5. Table 5.1 flights of both methods, from the same starts through the same gusts.
    final = ilc["schedules"][-1]
    starts = list(range(cfg["starts"])) + ["nominal"]
    s4 = stages.run([{"key": f"flight/{m}/{j}", "kind": "flight", "method": m, "index": j,
                      "radius": radius, **({"gains": gains} if m == "new" else
                                           {"schedule": final}), **base}
                     for m in ("new", "time-optimal") for j in starts])
    nominal = {m: stages.require(s4[f"flight/{m}/nominal"]) for m in ("new", "time-optimal")}

    # 6. The time-optimal schedule under the envelope the learned flight used.
    env = nominal["new"]["summary"]
    mg = NOMINAL.mass * NOMINAL.gravity
    matched = {"pitch_rate_max": env["peak_pitch_rate"],
               "thrust_min": min(env["min_thrust"], 0.95) * mg,
               "thrust_max": max(env["peak_thrust"], 1.05) * mg}
    s5 = stages.run([{"key": "plan/matched", "kind": "matched", "model": matched,
                      "schedule": plan["schedule"], **base}])
    plan_matched = s5["plan/matched"]

    # Table 5.1: errors at each method's nominal arrival time, and at the schedule's T.
    T_first = {m: nominal[m]["summary"]["first_0.2"] for m in nominal}
    T_sched = float(final["T"])
    rows = []
    for m in ("new", "time-optimal"):
        for j in range(cfg["starts"]):
            r = s4[f"flight/{m}/{j}"]
            if r["status"] != "ok":
                rows.append({"method": m, "start": j, "x0_error": np.nan, "xf_error": np.nan,
                             "xf_error_T": np.nan, "status": "failed"})
                continue
            t, pos = np.asarray(r["t"]), np.asarray(r["position"])
            T = T_first[m] if np.isfinite(T_first[m]) else T_sched
            rows.append({"method": m, "start": j, "x0_error": r["x0_error"],
                         "xf_error": _distance_at(t, pos, T, goal),
                         "xf_error_T": _distance_at(t, pos, T_sched, goal), "status": "ok"})
    df = pd.DataFrame(rows)
    ok = df[df["status"] == "ok"]
    mean = ok.groupby("method")[["x0_error", "xf_error", "xf_error_T"]].mean()

    # Parent-side flight-time measures from the stored tracks: how far each nominal flight
    # strays after its first arrival; the time-optimal policy ends at T (the schedule's end,
    # at rest), so its flight on [0, T] is what counts.
    for m in nominal:
        r = nominal[m]
        t, d = np.asarray(r["t"]), np.linalg.norm(np.asarray(r["position"]) - goal, axis=1)
        after = t >= (T_first[m] if np.isfinite(T_first[m]) else np.inf)
        end = t <= (T_sched + 1e-9 if m == "time-optimal" else np.inf)
        r["summary"]["after_arrival"] = float(d[after & end].max()) if (after & end).any() \
            else float("nan")
    s_to = nominal["time-optimal"]["summary"]
    t_to = np.asarray(nominal["time-optimal"]["t"])
    d_to = np.linalg.norm(np.asarray(nominal["time-optimal"]["position"]) - goal, axis=1)
    T_end_error = _distance_at(t_to, np.asarray(nominal["time-optimal"]["position"]), T_sched,
                               goal)
    for r_ in _RADII:
        on = (t_to <= T_sched + 1e-9)
        outside = np.flatnonzero(on & (d_to > r_))
        s_to[f"settle_{r_:g}"] = (float(t_to[outside[-1] + 1]) if outside.size else 0.0) \
            if d_to[on][-1] <= r_ else float("nan")
    R = {"cfg": cfg, "quick": quick, "n": cfg["starts"], "mean": mean, "T_end_error": T_end_error,
         "failed_flights": int((df["status"] != "ok").sum()), "plan": plan, "ilc": ilc,
         "ioc": ioc, "demos": demos, "exemplars_ok": len(ok_ex), "exemplars_failed": failed,
         "exemplar_bounds": ex_bounds,
         "exemplar_bounds_vehicle": isinstance(exemplar_input_bounds, str),
         "exemplar_failure": next((str(e.get("reason")) for e in exemplars
                                   if e["status"] != "ok"), None),
         "policy": pol, "nominal": nominal, "intent": s1["intent/nominal"],
         "learned_nominal": s3["exemplar/nominal"], "matched": plan_matched,
         "matched_model": matched, "eiv": eiv_cases, "T_first": T_first, "T_sched": T_sched}
    md = _markdown(R)
    artifacts = []
    _write(out, "table-5.1.md", md, artifacts)
    _write(out, "table-5.1.csv", df.to_csv(index=False), artifacts)
    summary = {"settings": cfg, "T_first_0.2": T_first, "T_schedule": T_sched,
               "T_sto": plan["sto"]["T"], "T_refined": plan["refined_T"],
               "schedule": plan["schedule"], "costates": plan["costates"],
               "certified": plan["certified"], "ilc_error_norms": ilc["error_norms"],
               "ilc_position_errors": ilc["position_errors"], "gains": gains,
               "r_squared": pol.r_squared.tolist(), "residual_weights": ioc["weights"],
               "learned_weights": ioc["learned"], "exemplar_input_bounds": ex_bounds,
               "exemplars_ok": len(ok_ex), "exemplars_failed": failed,
               "flight_times": {"new": nominal["new"]["summary"],
                                "time-optimal": nominal["time-optimal"]["summary"],
                                "intent": R["intent"].get("summary"),
                                "learned_cost": R["learned_nominal"].get("summary")},
               "matched_bounds": {"model": matched, **{k: plan_matched.get(k) for k in
                                                       ("status", "reason", "refined_T",
                                                        "singular_intervals",
                                                        "singular_fraction", "polished",
                                                        "certified", "polish_failure")}},
               "eiv": eiv_cases, "log": log}
    _write(out, "table-5.1.json", json.dumps(summary, indent=1, default=_jsonable), artifacts)
    _figures(out, artifacts, demos, s4, ilc, goal, T_first, cfg["starts"])
    units_df = pd.concat(stages.frames, ignore_index=True)
    stages.store.close()
    df.attrs["markdown"] = md
    df.attrs["artifacts"] = artifacts
    df.attrs["summary"] = summary
    df.attrs["units"] = units_df
    return df


def _canonical(v) -> str:
    return json.dumps(json.loads(json.dumps(v, default=_jsonable)), sort_keys=True)


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


def _distance_at(t, pos, T: float, goal) -> float:
    """Distance to the goal at the stored time nearest ``T`` (as ``Flight.state_at``)."""
    return float(np.linalg.norm(pos[int(np.argmin(np.abs(t - T)))] - goal))


def _write(out, name, text, artifacts):
    """Write ``out/name`` atomically (nothing half-written after an interruption)."""
    artifacts.append(write_text(os.path.join(out, name), text))


def _markdown(R: dict) -> str:
    from ..systems.quadrotor.demonstrations import PILOT_WEIGHTS
    pub, mean, plan, ilc, ioc = PUBLISHED_5_1, R["mean"], R["plan"], R["ilc"], R["ioc"]
    nom = {m: R["nominal"][m]["summary"] for m in ("new", "time-optimal")}
    sched, sto = plan["schedule"], plan["sto"]
    T_to, T_new = R["T_first"]["time-optimal"], R["T_first"]["new"]

    def cell(m, col, p):
        return f"{mean.loc[m, col]:.2f}" + (f" ({p})" if p is not None else "")

    lines = [f"Table 5.1 reproduced on the simulated mismatched vehicle with gusts "
             f"({R['n']} starts 0.5 m off{', quick mode' if R['quick'] else ''}"
             f"{'; ' + str(R['failed_flights']) + ' flights failed' if R['failed_flights'] else ''}"
             "); published hardware values in parentheses.", "",
             "| system | measurement | time-optimal | new |", "| --- | --- | --- | --- |",
             f"| Aggressive flight | x_0 error (m) | {cell('time-optimal', 'x0_error', pub['x0_error'][0])} "
             f"| {cell('new', 'x0_error', pub['x0_error'][1])} |",
             f"| | x_f error (m), at each method's arrival time | "
             f"{cell('time-optimal', 'xf_error', pub['xf_error'][0])} | "
             f"{cell('new', 'xf_error', pub['xf_error'][1])} |",
             f"| | x_f error (m), both at the schedule's T = {R['T_sched']:.2f} s | "
             f"{cell('time-optimal', 'xf_error_T', None)} | {cell('new', 'xf_error_T', None)} |",
             f"| | flight time (s): first within 0.2 m of the goal, nominal start | "
             f"{T_to:.2f} | {T_new:.2f} |", "",
             "x_f error: the distance to the goal of each flight from a perturbed start (gusts) "
             "at the time its method's flight from the nominal start (no wind) first comes "
             "within 0.2 m (10% of the translation) of the goal, and, second row, at the end "
             "of the time-optimal schedule for both.", ""]
    lines += _flight_time_markdown(R, nom, T_to, T_new)
    lines += ["## Time-optimal baseline", "",
              f"- switching-time optimization (structures tried, least T kept): T = "
              f"{sto['T']:.4f} s, pitch switches {np.round(sto['pitch_switches'], 4).tolist()}, "
              f"thrust switches {np.round(sto['thrust_switches'], 4).tolist()}; costate fit: "
              f"structure reproduced {plan['sto_certified']}",
              f"- collocation refinement (free final time, input bounds): T* = "
              f"{plan['refined_T']:.4f} s",
              f"- its bang-bang structure, least time: T = {sched['T']:.4f} s, pitch "
              f"{'+' if sched['pitch_sign0'] > 0 else '-'} then switches "
              f"{np.round(sched['pitch_switches'], 4).tolist()}, thrust "
              f"{'max' if sched['thrust_high0'] else 'min'} then switches "
              f"{np.round(sched['thrust_switches'], 4).tolist()}",
              f"- costate fit of that schedule: c = {np.round(plan['costates'], 5).tolist()}, "
              f"relative residual {plan['costate_residual']:.2g}, switching structure "
              f"reproduced: {plan['certified']}",
              "- ILC on the mismatched vehicle, weighted terminal error per iteration: "
              + ", ".join(f"{v:.3f}" for v in ilc["error_norms"]),
              f"- position error at T: first flight {ilc['position_errors'][0]:.3f} m, last "
              f"{ilc['position_errors'][-1]:.3f} m (published fig. 5.4: about 0.5 m at the first)",
              "", "## Learning from demonstration", "",
              "- flatness reconstruction of demonstration 0 against the true state, largest "
              "error per state: " + ", ".join(f"{v:.2g}" for v in
                                              R["demos"][0]["reconstruction_error"]),
              f"- residual IOC parameter error (unit-norm): "
              f"{_perr(ioc['weights'], PILOT_WEIGHTS):.3g}; weights "
              + ", ".join(f"{v:.3g}" for v in ioc["weights"]),
              "- weights used for the exemplars: " + ", ".join(f"{v:.3g}" for v in ioc["learned"]),
              f"- {R['exemplars_ok']} exemplars ({R['exemplars_failed']} failed forward solves"
              + (f"; the first: {textwrap.shorten(R['exemplar_failure'], 240)}"
                 if R["exemplar_failure"] else "") + ")"
              + ("; the policy is fitted to the reconstructed demonstrations alone"
                 if not R["exemplars_ok"] else "; the policy is fitted to them and the "
                 "reconstructed demonstrations"),
              "- exemplar input bounds (tau_x, tau_y, tau_z in N m, T in N): "
              + ("none" if R["exemplar_bounds"] is None else
                 "[" + ", ".join(f"{a:.3g}..{b:.3g}" for a, b in zip(*R["exemplar_bounds"]))
                 + "]" + (" (the vehicle's actuator limits, `actuator_bounds`)"
                          if R["exemplar_bounds_vehicle"] else "")),
              "- PD gains K1..K9 (K7 unused): "
              + ", ".join(f"{v:.3g}" for v in R["policy"].policy.gains)
              + "; R^2 of a_x, a_y, a_z, psi'': "
              + ", ".join(f"{v:.2f}" for v in R["policy"].r_squared)]
    single = R["demos"][0].get("single_report")
    if single:
        lines += ["", "### Identifiability of one maneuver (the pilot's intended optimal flight)",
                  "", single["markdown"], "",
                  "Weakly or not determined by one maneuver: "
                  + ", ".join(f"`{n}`" for n in single["weak"] + single["undetermined"])]
    lines += ["", "### Identifiability of all demonstrations (reconstructed)", "",
              ioc["report"]["markdown"], ""]
    if ioc["notes"]:
        lines += ["Changes made before the forward solves:", ""] + [f"- {s}" for s in
                                                                     ioc["notes"]] + [""]
    if R["eiv"]:
        lines += _eiv_markdown(ioc["report"]["names"], R["eiv"])
    else:
        lines += ["Errors-in-variables IOC was not run (quick mode; add "
                  "`--methods residual eiv`).", ""]
    return "\n".join(lines) + "\n"


def _seconds(v) -> str:
    return f"{v:.2f}" if v is not None and np.isfinite(v) else "not by 3 s"


def _flight_time_markdown(R: dict, nom: dict, T_to: float, T_new: float) -> list[str]:
    """The flight-time section: durations, envelopes, and like-for-like comparisons."""
    pub, plan, mm, pm = PUBLISHED_5_1, R["plan"], R["matched_model"], R["matched"]
    b = plan["bounds"]
    lines = ["## Flight time", "",
             f"Published (section 5.5): the time-optimal flight about {pub['time_difference']} s, "
             f"{pub['time_fraction']:.0%} of the total flight time, shorter than the learned one.  "
             "Ours, from the nominal start without wind, with the envelope each flight uses "
             "(thrust over `m g`, pitch rate in rad/s, pitch in degrees).  The time-optimal "
             "policy is the open-loop schedule on [0, T]: it ends at T, at rest, "
             f"{R['T_end_error']:.3f} m from the goal after ILC (what a hold controller does "
             "after T is not the method and not counted).  Settled: the time after which the "
             "flight stays within the distance up to 3 s.", "",
             "| flight | first within 0.2 m (s) | first within 0.05 m (s) | settled within 0.05 m "
             "(s) | largest distance after the first arrival (m) | thrust range | peak pitch rate "
             "| peak pitch |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    entries = [("time-optimal schedule after ILC, flown (mismatched vehicle)", nom["time-optimal"]),
               ("learned PD policy, flown (mismatched vehicle)", nom["new"]),
               ("learned cost's optimal flight (plan, nominal model)",
                R["learned_nominal"].get("summary")),
               ("pilot's hidden cost's optimal flight (plan, nominal model)",
                R["intent"].get("summary"))]
    for name, s in entries:
        if not s:
            lines.append(f"| {name} | failed | | | | | | |")
            continue
        lines.append(f"| {name} | {_seconds(s['first_0.2'])} | {_seconds(s['first_0.05'])} | "
                     f"{_seconds(s['settle_0.05'])} | {s.get('after_arrival', float('nan')):.2f} | "
                     f"{s['min_thrust']:.2f}-{s['peak_thrust']:.2f} | "
                     f"{s['peak_pitch_rate']:.2f} | {np.degrees(s['peak_pitch']):.0f} |")
    lines += [""]
    d = T_new - T_to
    lines.append(f"- By first arrival within 0.2 m the time-optimal flight is {abs(d):.2f} s "
                 f"({abs(d) / T_new:.0%} of the learned flight's) "
                 f"{'faster' if d > 0 else 'slower'} than the learned policy "
                 f"(published: {pub['time_difference']} s, {pub['time_fraction']:.0%}).")
    s_new = nom["new"]
    if not np.isfinite(s_new["settle_0.05"]):
        lines.append(f"- The learned policy does not end its flight: after its first arrival it "
                     f"strays up to {s_new['after_arrival']:.2f} m from the goal (overshoot) and "
                     "is not settled within 0.05 m by 3 s; the time-optimal schedule ends at "
                     f"rest at T = {R['T_sched']:.2f} s.")
    if not R["learned_nominal"].get("summary"):
        lines.append(f"- The learned cost's own optimal flight could not be solved: "
                     f"{textwrap.shorten(str(R['learned_nominal'].get('reason')), 240)}")
    it = R["intent"].get("summary")
    if it:
        # Within 1 % of the bounds counts as inside (the plan's thrust touches 0.5 m g).
        inside = it["peak_pitch_rate"] <= 1.01 * b["pitch_rate_max"] and \
            0.99 * b["thrust_min"] / _mg() <= it["min_thrust"] and \
            it["peak_thrust"] <= 1.01 * b["thrust_max"] / _mg()
        dd = it["settle_0.05"] - plan["schedule"]["T"]
        lines.append(f"- The pilot's hidden cost's optimal flight (what the learned policy "
                     f"imitates at best) {'stays inside' if inside else 'leaves'} the time-optimal "
                     f"bounds (pitch rate {b['pitch_rate_max']:g} rad/s, thrust "
                     f"{b['thrust_min'] / _mg():.2f}-{b['thrust_max'] / _mg():.2f} `m g`) and "
                     f"settles within 0.05 m at {it['settle_0.05']:.2f} s; the time-optimal "
                     f"schedule under those bounds takes T = {plan['schedule']['T']:.2f} s: "
                     f"{abs(dd):.2f} s ({abs(dd) / it['settle_0.05']:.0%}) "
                     f"{'shorter' if dd > 0 else 'longer'}.")
    if pm.get("status") == "ok":
        arcs = (f"its pitch rate is inside the bound on {pm['singular_fraction']:.0%} of the "
                f"flight: singular arcs (on them the pitch follows eq. 5.27 to "
                f"{pm['pitch_deviation_5_27']:.1g} rad and the rate eq. 5.28 to "
                f"{pm['rate_deviation_5_28']:.1g} rad/s)" if pm["singular_intervals"] else
                "bang-bang")
        polished = (f"the polished bang-bang schedule T = {pm['polished']['T']:.3f} s, "
                    f"certified: {pm['certified']}" if pm.get("polished") else
                    f"no bang-bang schedule represents it ({pm.get('polish_failure')})")
        lines.append(f"- Under the envelope the learned policy's flight used (pitch rate "
                     f"{mm['pitch_rate_max']:.2f} rad/s, thrust {mm['thrust_min'] / _mg():.2f}-"
                     f"{mm['thrust_max'] / _mg():.2f} `m g`: a faster pitch rate, a narrower "
                     f"thrust range) the time-optimal flight (collocation, free final time) takes "
                     f"T* = {pm['refined_T']:.3f} s; {arcs}; {polished}.  The learned policy "
                     f"first comes within 0.2 m at {T_new:.2f} s.")
    else:
        lines.append(f"- The time-optimal flight under the learned flight's envelope failed: "
                     f"{pm.get('reason')}")
    return lines + [""]


def _mg() -> float:
    from ..systems.quadrotor import NOMINAL
    return NOMINAL.mass * NOMINAL.gravity


#: The fields of an EIV case in table-5.1-eiv.json.
_EIV_FIELDS = ("success", "message", "weights", "standard_errors", "goodness_of_fit",
               "iterations", "seconds", "parameter_error")


def eiv_comparison(out: str, *, seed: int = 0, progress: bool = False) -> dict:
    """Errors-in-variables on positions and yaw of one manoeuvre, recorded two ways.

    (a) ``ideal``: the pilot's intended optimal flight of the hidden weights
    on the nominal model, recorded like mocap (the data are optimal for the
    hidden weights: only information limits the estimate); (b) ``pilot``:
    what he flew through the mismatched vehicle (demonstration 0 of
    :func:`table_5_1`; model mismatch added).  Writes ``table-5.1-eiv.md`` and
    ``table-5.1-eiv.json`` to ``out`` and returns the two cases (weights,
    standard errors, goodness of fit, parameter error, iterations, seconds).
    :func:`table_5_1` runs the same two cases as units of its store.
    """
    os.makedirs(out, exist_ok=True)
    cases = {}
    for case in ("ideal", "pilot"):
        cases[case] = _eiv_unit({"case": case, "seed": int(seed)})
        if progress:
            print(f"EIV ({case}): {cases[case]['message']}, {cases[case]['iterations']} "
                  "iterations", flush=True)
    _write_eiv_files(out, cases, seed)
    return cases


def _write_eiv_files(out: str, cases: dict, seed: int) -> None:
    from ..systems.quadrotor import learning as L
    from ..systems.quadrotor.demonstrations import PILOT_WEIGHTS
    _write(out, "table-5.1-eiv.json", json.dumps({"mesh": list(L.EIV_MESH), "seed": seed,
                                                  "hidden_weights": PILOT_WEIGHTS.tolist(),
                                                  "cases": cases}, indent=2), [])
    write_eiv_markdown(out, cases)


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




def _figures(out, artifacts, demos, flights, ilc, goal, T_first, n_starts):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..systems import quadrotor as Q
    from ..systems.quadrotor import time_optimal as TO
    _, _, tf = _task()

    # Fig. 5.2: demonstrations (3-D and states against time).
    fig = plt.figure(figsize=(11, 4))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    axx, axa = fig.add_subplot(1, 3, 2), fig.add_subplot(1, 3, 3)
    for i, d in enumerate(demos):
        t, v = np.asarray(d["record"]["t"]), np.asarray(d["record"]["values"])
        sel = (t >= -1e-9) & (t <= tf + 1e-9)
        t, v = t[sel], v[sel]
        ax3.plot(v[:, 0], v[:, 1], -v[:, 2], lw=1)
        axx.plot(t, v[:, 0], ".", ms=2, label=f"demo {i}" if i < 5 else None)
        axx.plot(t, v[:, 2], ".", ms=2, color="gray")
        rc = d["reconstruction"]
        axa.plot(rc["t"], np.degrees(np.asarray(rc["x"])[:, 7]), lw=1)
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
    for j in range(n_starts):
        r = flights[f"flight/new/{j}"]
        if r["status"] != "ok":
            continue
        p = np.asarray(r["position"])
        ax3.plot(p[:, 0], p[:, 1], -p[:, 2], lw=0.8)
        axx.plot(r["t"], np.linalg.norm(p - goal, axis=1), lw=0.8)
    r = flights["flight/new/nominal"]
    axx.plot(r["t"], np.linalg.norm(np.asarray(r["position"]) - goal, axis=1), "k", lw=2,
             label="nominal start, no wind")
    axx.axvline(T_first["new"], color="k", ls=":")
    ax3.set_xlabel("x (m)"); ax3.set_ylabel("y (m)"); ax3.set_zlabel("altitude (m)")
    axx.set_xlabel("t (s)"); axx.set_ylabel("distance to goal (m)"); axx.legend(fontsize=7)
    fig.suptitle("Fig. 5.3 analog: learned PD policy, starts 0.5 m off, gusts, mismatched vehicle")
    fig.tight_layout()
    _save(fig, out, "fig-5.3.png", artifacts)

    # Figs. 5.4 / 5.5: first and last ILC flights (flown again: deterministic, two flights).
    model, x0p = TO.PlanarModel(), np.zeros(5)
    for name, k in (("fig-5.4.png", 0), ("fig-5.5.png", len(ilc["schedules"]) - 1)):
        sch = _schedule(ilc["schedules"][k])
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
                     f"{ilc['position_errors'][k]:.2f} m")
        fig.tight_layout()
        _save(fig, out, name, artifacts)

    # Fig. 5.6: terminal error per ILC iteration.
    fig, ax = plt.subplots(figsize=(5, 3.4))
    it = np.arange(1, len(ilc["error_norms"]) + 1)
    ax.plot(it, ilc["error_norms"], "o-", label="weighted terminal state error")
    ax.plot(it, ilc["position_errors"], "s-", label="position error (m)")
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
