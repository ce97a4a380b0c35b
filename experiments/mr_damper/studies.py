"""The MR damper benchmark and its parameter studies: the goals, the LQR weight sweep, the oil column.

:func:`run_mr_damper_benchmark` runs the building RTHS per record and strategy, force tracking and
CSI and returns the JSON of ``rths benchmark mr-damper``; :func:`weight_sweep` and
:func:`oil_column_study` are ``bench/mr_damper.py``'s studies; :func:`format_table` the report.

References
----------
.. [1] Y. Ohtori, R. E. Christenson, B. F. Spencer Jr. and S. J. Dyke, "Benchmark control problems
   for seismically excited nonlinear buildings", J. Eng. Mech. 130(4), 366-385, 2004.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from rths.analysis.criteria import nrms
from rths.emulator.damper_transfer_system import (
    DAMPER_LIMITS,
    LARGE_SCALE_ACTUATOR,
    damper_setup,
)
from rths.emulator.mr_damper import LARGE_SCALE_DAMPER, LARGE_SCALE_DRIVER
from rths.experiments.mr_damper.lab import design_actuator_controller
from rths.experiments.mr_damper.model import RATE_HZ, STRATEGIES, building
from rths.experiments.mr_damper.runs import (
    FORCE_LAWS,
    force_tracking_trajectory,
    load_record_by_name,
    run_building,
    run_csi,
    run_force_tracking,
    run_numerical_reference,
    run_uncontrolled,
)


def record_entry(record, *, rate_hz, seed, controller, lqg, strategies, reference, histories, name,
                  progress) -> dict:
    entry = {}
    for strategy in strategies:
        res = run_building(record, strategy, rate_hz=rate_hz, controller=controller, seed=seed, lqg=lqg)
        metrics = dict(res.metrics)
        if reference and strategy != "uncontrolled":
            ref = run_numerical_reference(record, strategy, rate_hz=rate_hz, lqg=lqg)
            metrics["ideal_actuator"] = {key: ref.metrics[key] for key in ("peak_drift_m", "peak_accel_mps2")}
            m = min(ref.x.shape[0], res.x.shape[0])
            metrics["rths_error_nrms_percent"] = [nrms(res.x[:m, j] - ref.x[:m, j], ref.x[:m, j])
                                                  for j in range(ref.x.shape[1])]
            if histories is not None:
                histories[(name, strategy, "ideal")] = ref
        if res.desired_force is not None and np.all(np.isfinite(res.desired_force)):
            metrics["desired_force_nrms_percent"] = nrms(res.fm - res.desired_force, res.desired_force)
        entry[strategy] = metrics
        if histories is not None:
            histories[(name, strategy)] = res
        if progress is not None:
            progress(name, strategy, metrics)
    return entry

def normalised_peak_drift(entry: dict, strategy: str) -> float | None:
    """The largest peak drift over the storeys, each normalised by the uncontrolled one.

    The first evaluation criterion of the structural-control benchmarks (Ohtori, Christenson,
    Spencer & Dyke 2004, J1, for one record); None without an uncontrolled run.
    """
    if "uncontrolled" not in entry or strategy not in entry or entry[strategy].get("void"):
        return None
    return float(np.max(np.array(entry[strategy]["peak_drift_m"]) / np.array(entry["uncontrolled"]["peak_drift_m"])))

def ideal_normalised_peak_drift(entry: dict, strategy: str) -> float | None:
    """:func:`normalised_peak_drift` of the ideal-actuator reference of ``strategy`` (the
    building and damper without the RTHS's actuator); None where it did not run."""
    ideal = entry.get(strategy, {}).get("ideal_actuator")
    if ideal is None or "uncontrolled" not in entry:
        return None
    return float(np.max(np.array(ideal["peak_drift_m"]) / np.array(entry["uncontrolled"]["peak_drift_m"])))

def benchmark_goals(records: dict) -> dict:
    """The issue's goals per record: semi-active below passive-off at every storey; command shaping
    below plain clipped-optimal, at every storey and on :func:`normalised_peak_drift`; the latter
    also for the ideal-actuator reference (the building and damper without the RTHS's actuator
    tracking error), where it ran."""
    out = {"semiactive_below_passive_off_every_storey": {}, "shaped_below_clipped_every_storey": {},
           "shaped_below_clipped_normalised_peak_drift": {},
           "shaped_below_clipped_normalised_peak_drift_ideal_actuator": {}}
    for name, entry in records.items():
        drift = {s: np.array(m["peak_drift_m"]) for s, m in entry.items() if not m.get("void")}
        if "passive_off" in drift:
            semi = [s for s in ("clipped_optimal", "clipped_optimal_shaped") if s in drift]
            if semi:
                out["semiactive_below_passive_off_every_storey"][name] = bool(
                    all(np.all(drift[s] < drift["passive_off"]) for s in semi))
        if "clipped_optimal" in drift and "clipped_optimal_shaped" in drift:
            a, b = drift["clipped_optimal_shaped"], drift["clipped_optimal"]
            out["shaped_below_clipped_every_storey"][name] = bool(np.all(a < b))
            na, nb = normalised_peak_drift(entry, "clipped_optimal_shaped"), normalised_peak_drift(entry, "clipped_optimal")
            if na is not None and nb is not None:
                out["shaped_below_clipped_normalised_peak_drift"][name] = bool(na < nb)
            ic, ish = (ideal_normalised_peak_drift(entry, s) for s in SHAPING_PAIR)
            if ic is not None and ish is not None:
                out["shaped_below_clipped_normalised_peak_drift_ideal_actuator"][name] = bool(ish < ic)
    return out

#: The two laws the command-shaping comparison is about.
SHAPING_PAIR = ("clipped_optimal", "clipped_optimal_shaped")

def weight_sweep(records: dict, q_values=(0.1, 0.3, 1.0, 3.0, 10.0, 30.0), *, rate_hz: float = RATE_HZ,
                 seed: int = 0, controller=None, uncontrolled: dict | None = None, done: dict | None = None,
                 progress: Callable | None = None) -> dict:
    """Clipped-optimal with and without command shaping over the LQR drift weight ``q_drift``.

    Dyke et al. (1996) tune the weights of the H2/LQG design per device: a damper whose current
    follows faster may be best served by another weight.  So each law is run at every weight on
    every record, and each law's design is chosen on all the records together: the weight with
    the smallest worst-record normalised peak drift (:func:`normalised_peak_drift`).  The
    comparison is reported both at each law's own best weight and at every common weight.

    Parameters
    ----------
    records : dict
        ``{name: GroundMotion}``, already scaled.
    q_values : sequence of float
        The weights.
    uncontrolled : dict, optional
        ``{name: peak drifts}`` of the uncontrolled building (computed when absent).
    done : dict, optional
        ``{(name, law, q): metrics}`` of runs made already (the benchmark's own, at its weight).

    Returns
    -------
    dict
        ``{"q_drift", "records": {name: {law: [metrics per weight]}}, "best": {law: {"q_drift",
        "worst_normalised_peak_drift"}}, "goals": {...}}``; each entry has ``peak_drift_m``,
        ``normalised_drift`` (per storey), ``normalised_peak_drift``,
        ``desired_force_nrms_percent``, ``law_switches_per_s``, ``current_lag_nrms_percent``
        and ``shaping`` (:func:`shaping_diagnostics`).
    """
    qs = [float(q) for q in q_values]
    if not qs or not all(q > 0 for q in qs):
        raise ValueError(f"q_values must be positive weights, got {list(q_values)}")
    ctrl = controller if controller is not None else design_actuator_controller("model-based-fffb", 1.0 / rate_hz)
    done = done or {}
    out: dict = {"q_drift": qs, "selection": "each law at the weight with the smallest worst-record "
                                             "normalised peak drift (the design chosen on all records together)",
                 "records": {}}
    for name, gm in records.items():
        unc = np.array((uncontrolled or {}).get(name) or run_uncontrolled(gm, rate_hz=rate_hz).metrics["peak_drift_m"])
        entry = out["records"][name] = {law: [] for law in SHAPING_PAIR}
        for q in qs:
            for law in SHAPING_PAIR:
                m = done.get((name, law, q))
                if m is None:
                    res = run_building(gm, law, rate_hz=rate_hz, controller=ctrl, seed=seed, lqg={"q_drift": q})
                    m = dict(res.metrics)
                    if not res.void:
                        m["desired_force_nrms_percent"] = nrms(res.fm - res.desired_force, res.desired_force)
                drift = np.array(m["peak_drift_m"])
                entry[law].append({"q_drift": q, "void": m["void"], "peak_drift_m": drift.tolist(),
                                   "normalised_drift": (drift / unc).tolist(),
                                   "normalised_peak_drift": float(np.max(drift / unc)),
                                   **{k: m.get(k) for k in ("desired_force_nrms_percent", "law_switches_per_s",
                                                            "current_lag_nrms_percent", "shaping")}})
                if progress is not None:
                    progress(name, f"{law} q_drift {q:g}", m)
    out["best"] = {}
    for law in SHAPING_PAIR:
        worst = [max(out["records"][n][law][j]["normalised_peak_drift"] for n in records) for j in range(len(qs))]
        j = int(np.argmin(worst))
        out["best"][law] = {"q_drift": qs[j], "worst_normalised_peak_drift": worst[j], "index": j}
    out["goals"] = _sweep_goals(out, list(records))
    return out

def _sweep_goals(sweep: dict, names: list[str]) -> dict:
    """Shaped below clipped, each law at its best weight and at every common weight, per record."""
    jc, js = sweep["best"]["clipped_optimal"]["index"], sweep["best"]["clipped_optimal_shaped"]["index"]
    goals = {"shaped_below_clipped_at_best_weights_normalised_peak_drift": {},
             "shaped_below_clipped_at_best_weights_every_storey": {},
             "shaped_below_clipped_same_weight_normalised_peak_drift": {}}
    for n in names:
        c, sh = sweep["records"][n]["clipped_optimal"], sweep["records"][n]["clipped_optimal_shaped"]
        goals["shaped_below_clipped_at_best_weights_normalised_peak_drift"][n] = bool(
            sh[js]["normalised_peak_drift"] < c[jc]["normalised_peak_drift"])
        goals["shaped_below_clipped_at_best_weights_every_storey"][n] = bool(
            np.all(np.array(sh[js]["peak_drift_m"]) < np.array(c[jc]["peak_drift_m"])))
        goals["shaped_below_clipped_same_weight_normalised_peak_drift"][n] = {
            f"{a['q_drift']:g}": bool(b["normalised_peak_drift"] < a["normalised_peak_drift"]) for a, b in zip(c, sh)}
    return goals

def oil_column_study(records: dict, factors=(1.0, 10.0), *, rate_hz: float = RATE_HZ, seed: int = 0,
                     uncontrolled: dict | None = None, done: dict | None = None,
                     progress: Callable | None = None) -> dict:
    """Command shaping against the actuator's oil column: the same RTHS with a stiffer column.

    The shaped current changes the damper's force about twice as often and twice as fast as the
    plain law.  The actuator delivers each change of force ``dF`` by compressing its oil column,
    which gives the piston a displacement ``dF / k_oil`` (144 kN/mm: 0.07 mm for 10 kN) that its
    servo-loop only recovers at its own bandwidth.  That is control-structure interaction with a
    specimen whose force changes by the current, not by the motion, and no identification at a
    constant current models it.  Each factor in ``factors`` reruns both laws with the actuator's
    oil column that many times stiffer
    (:func:`~rths.emulator.damper_transfer_system.large_scale_actuator`; the same servo-valve and
    servo-loop gain), the actuator's model-based controller identified again on that actuator, so
    the difference between the factors is the oil column's give alone.

    Parameters
    ----------
    records : dict
        ``{name: GroundMotion}``, already scaled.
    factors : sequence of float
        Oil-column factors; 1 is the lab's actuator (the baseline, in the same run).
    uncontrolled : dict, optional
        ``{name: peak drifts}`` of the uncontrolled building (computed when absent).
    done : dict, optional
        ``{(name, law): metrics}`` of runs made already with the lab's actuator (factor 1).

    Returns
    -------
    dict
        ``{"factors", "oil_column_N_per_m": [...], "records": {name: {factor: {law: {"peak_drift_m",
        "normalised_peak_drift", "J2", "J2_true"}}}}, "goals": {factor: {name: shaped below
        clipped}}}``; the factors are keyed as ``"1"``, ``"10"``.
    """
    from rths.emulator.damper_transfer_system import large_scale_actuator

    fs = [float(f) for f in factors]
    if not fs or not all(math.isfinite(f) and f > 0 for f in fs):
        raise ValueError(f"factors must be positive oil-column factors, got {list(factors)}")
    dt, done = 1.0 / rate_hz, done or {}
    out: dict = {"factors": fs, "oil_column_N_per_m": [large_scale_actuator(f).chamber.oil_stiffness for f in fs],
                 "records": {name: {} for name in records}, "goals": {}}
    unc = {name: np.array((uncontrolled or {}).get(name) or run_uncontrolled(gm, rate_hz=rate_hz).metrics["peak_drift_m"])
           for name, gm in records.items()}
    for f in fs:
        key = f"{f:g}"
        ctrl = None
        for name, gm in records.items():
            entry = out["records"][name][key] = {}
            for law in SHAPING_PAIR:
                m = done.get((name, law)) if f == 1.0 else None
                if m is None:
                    if ctrl is None:
                        ctrl = design_actuator_controller("model-based-fffb", dt, oil_column_factor=f)
                    res = run_building(gm, law, rate_hz=rate_hz, controller=ctrl, seed=seed,
                                       setup=damper_setup(dt, seed, oil_column_factor=f))
                    m = res.metrics
                drift = np.array(m["peak_drift_m"])
                entry[law] = {"void": m["void"], "peak_drift_m": drift.tolist(),
                              "normalised_peak_drift": float(np.max(drift / unc[name])),
                              "J2": m.get("J2"), "J2_true": m.get("J2_true")}
                if progress is not None:
                    progress(name, f"{law} oil column x{key}", m)
            out["goals"].setdefault(key, {})[name] = bool(
                not any(entry[law]["void"] for law in SHAPING_PAIR)
                and entry["clipped_optimal_shaped"]["normalised_peak_drift"]
                < entry["clipped_optimal"]["normalised_peak_drift"])
    return out

def run_mr_damper_benchmark(records=("elcentro", "kobe"), *, scale: float = 0.4, record_dir=None,
                            rate_hz: float = RATE_HZ, seed: int = 0, controller: str = "model-based-fffb",
                            strategies=STRATEGIES, lqg: dict | None = None, reference: bool = True,
                            force_tracking: bool = True, csi: bool = True, histories: dict | None = None,
                            progress: Callable | None = None) -> dict:
    """Run ``rths benchmark mr-damper``: the building RTHS per record and strategy, force tracking, CSI.

    Parameters
    ----------
    records : sequence of str or GroundMotion
        Names (resolved by :func:`load_record_by_name` with ``record_dir``) or records (unscaled).
    scale : float
        Ground-motion scale factor.
    controller : str
        The actuator's controller (model-based ones designed from a model identified at 1 A).
    reference : bool
        Also run every strategy with an ideal actuator (:func:`run_numerical_reference`) and
        report the RTHS's error against it.
    histories : dict, optional
        Receives the :class:`SemiActiveResult` of every run (key ``(record, strategy)``, the
        ideal-actuator ones ``(record, strategy, "ideal")``), the force-tracking records
        (``("force_tracking", law)``) and the CSI result (``"csi"``), for the plots.

    Returns
    -------
    dict
        ``{"records": {name: {strategy: {"peak_drift_m": [3], "peak_accel_mps2": [3], "J2",
        "J2_true", ...}}}, "goals": {...}, "force_tracking": {law: {...}}, "csi": {...},
        "setup": {...}, "wall_s"}``.
    """
    t0 = time.perf_counter()
    dt = 1.0 / rate_hz
    ctrl = design_actuator_controller(controller, dt)
    out = {"setup": _setup_summary(rate_hz, scale, controller, lqg), "records": {}}
    for rec in records:
        gm = load_record_by_name(rec, record_dir) if isinstance(rec, str) else rec
        name = rec if isinstance(rec, str) else (gm.name or "record")
        out["records"][name] = record_entry(gm.scaled(scale), rate_hz=rate_hz, seed=seed, controller=ctrl,
                                             lqg=lqg, strategies=strategies, reference=reference,
                                             histories=histories, name=name, progress=progress)
    out["goals"] = benchmark_goals(out["records"])
    if force_tracking:
        out["force_tracking"] = {}
        traj = force_tracking_trajectory(dt)
        for law in FORCE_LAWS:
            res = run_force_tracking(law, rate_hz=rate_hz, controller=ctrl, seed=seed, trajectory=traj)
            out["force_tracking"][law] = res["metrics"]
            if histories is not None:
                histories[("force_tracking", law)] = res
            if progress is not None:
                progress("force_tracking", law, res["metrics"])
    if csi:
        result = run_csi(rate_hz=rate_hz)
        out["csi"] = {key: value for key, value in result.items() if key != "frf_curves"}
        if histories is not None:
            histories["csi"] = result
        if progress is not None:
            progress("csi", "", {})
    out["wall_s"] = time.perf_counter() - t0
    return out

def _setup_summary(rate_hz: float, scale: float, controller: str, lqg: dict | None) -> dict:
    s = building()
    w = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(s.M, s.K)).real))
    act = LARGE_SCALE_ACTUATOR
    drv = LARGE_SCALE_DRIVER
    return {
        "rate_hz": rate_hz, "scale": scale, "actuator_controller": controller,
        "lqg": dict(lqg or {}),
        "building": {"floor_mass_kg": float(s.M[0, 0]), "frequencies_hz": (w / (2 * np.pi)).tolist(),
                     "damping": 0.02},
        "damper": LARGE_SCALE_DAMPER.name,
        "driver": {"time_constant_s": drv.time_constant, "rated_current_A": drv.rated_current,
                   "setpoint_range_A": drv.setpoint_range},
        "actuator": {"force_capacity_N": act.force_capacity, "no_load_velocity_mps": act.no_load_velocity,
                     "oil_column_N_per_m": act.chamber.oil_stiffness},
        "limits": {"stroke_m": DAMPER_LIMITS.stroke, "velocity_mps": DAMPER_LIMITS.velocity,
                   "force_N": DAMPER_LIMITS.force},
    }

def format_table(result: dict) -> str:
    """The building table (peak drifts in mm, peak absolute accelerations in m/s^2) and the rest."""
    lines = []
    for name, entry in result["records"].items():
        head = (f"{name:<10}{'strategy':<24}{'drift 1':>8}{'drift 2':>8}{'drift 3':>8}"
                f"{'acc 1':>7}{'acc 2':>7}{'acc 3':>7}{'J2 %':>7}{'F kN':>7}")
        lines += [head, "-" * len(head)]
        for strategy, m in entry.items():
            d = [f"{1e3 * v:8.2f}" for v in m["peak_drift_m"]]
            a = [f"{v:7.2f}" for v in m["peak_accel_mps2"]]
            j2 = f"{m['J2']:7.2f}" if m.get("J2") is not None else f"{'-':>7}"
            f = f"{m['peak_damper_force_N'] / 1e3:7.1f}" if "peak_damper_force_N" in m else f"{'-':>7}"
            lines.append(f"{'':<10}{strategy:<24}{''.join(d)}{''.join(a)}{j2}{f}"
                         + ("  VOID" if m.get("void") else ""))
    goals = result.get("goals", {})
    def yes(v) -> str:
        if isinstance(v, dict):   # per weight
            return "(" + ", ".join(f"q {q} {yes(b)}" for q, b in v.items()) + ")"
        return "yes" if v else "NO"

    for key, per in goals.items():
        lines.append(f"{key}: " + ", ".join(f"{k} {yes(v)}" for k, v in per.items()))
    if "force_tracking" in result:
        lines.append("force tracking: " + ", ".join(
            f"{law} {m['force_nrms_percent']:.1f} % NRMS" for law, m in result["force_tracking"].items()))
    if "csi" in result:
        for cur, entry in result["csi"]["currents"].items():
            tr = entry["tracking"]
            lines.append(f"CSI {cur} A: delay {entry['frf']['equivalent_delay_ms']:.1f} ms; tracking "
                         + ", ".join(f"{n} J2 {t['nrms_percent']:.2f} % delay {t['delay_ms']:.1f} ms"
                                     for n, t in tr.items()))
    lines.append(f"peak drifts in mm, absolute accelerations in m/s^2; {result['wall_s']:.0f} s wall")
    return "\n".join(lines)
