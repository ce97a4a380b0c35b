"""The MR damper experiments, each a function returning plain data (and the histories for plots).

* :func:`run_building` / :func:`run_uncontrolled` / :func:`run_numerical_reference` (Phillips &
  Spencer 2011, §6.7): the RTHS of the building with the damper in its first storey, the building
  alone, and the same loop with an ideal actuator.
* :func:`run_force_tracking` (§4.5): the damper force following a desired force history through
  the actuator and its current.
* :func:`run_csi`: control-structure interaction, the actuator's response across damper currents.

Every run goes through the hybrid loop :func:`rths.sites.loop.hybrid.run_hybrid`.

References
----------
.. [1] B. M. Phillips and B. F. Spencer Jr., "Model-based servo-hydraulic control for real-time
   hybrid simulation", NSEL report 028, University of Illinois, 2011 (ch. 4, §6.7).
.. [2] B. M. Phillips, Y. Chae, Z. Jiang, B. F. Spencer Jr., J. M. Ricles, R. E. Christenson,
   S. J. Dyke and A. K. Agrawal, "Real-time hybrid simulation benchmark study with a large-scale
   MR damper", 5th World Conf. Struct. Control Monit., Tokyo, 2010.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rths.analysis.criteria import nrms, peak_error, tracking_delay
from rths.controllers.semiactive import (
    CommandShaping,
    InverseDamperForce,
    clip_current,
)
from rths.emulator.damper_transfer_system import damper_setup
from rths.emulator.mr_damper import LARGE_SCALE_DAMPER, LARGE_SCALE_DRIVER, CurrentDriver, MRDamper, MRDamperParams
from rths.emulator.setup import EmulatedSetup
from rths.experiments.mr_damper.lab import (
    IdealDamperSite,
    MRDamperSite,
    design_actuator_controller,
    identify_damper_actuator,
    identify_damper_actuator_test,
)
from rths.experiments.mr_damper.model import (
    RATE_HZ,
    AuxiliarySubstructure,
    SemiActiveCommand,
    SemiActiveResult,
    building,
    building_substructure,
    make_law,
    uncontrolled_histories,
)
from rths.structures.models import LinearStructure
from rths.structures.substructure import IntegratedSubstructure, PrescribedTrajectory


def run_semiactive_hybrid(numerical: IntegratedSubstructure, site, law, structure: LinearStructure, *,
                          strategy: str = "", progress: Callable | None = None) -> SemiActiveResult:
    """The RTHS with a semi-active law in the numerical site, in :func:`~rths.sites.loop.hybrid.run_hybrid`.

    Parameters
    ----------
    numerical : IntegratedSubstructure
        The building (without the damper), its load and ``gamma`` (the damper's DOF).
    site : MRDamperSite or IdealDamperSite
        The experimental site; the current set-point goes in the trial's ``aux``.
    law : SemiActiveLaw or CommandShaping
        ``i = law.step(y, f)`` (:class:`SemiActiveCommand`).
    structure : LinearStructure
        The building (for the measurements).
    """
    from rths.sites.loop.hybrid import Lockstep, run_hybrid

    gamma = numerical.gamma[:, 0]
    cmd = SemiActiveCommand(law, structure, gamma)
    sub = AuxiliarySubstructure(numerical, cmd)
    currents: list[float] = []
    run = run_hybrid(sub, site, Lockstep(), progress=progress,
                     on_step=lambda k, *rest: currents.append(site.current))
    m = run.steps
    # the current at the start of each step: after the previous one (zero before the first)
    cur = np.concatenate([[0.0], np.array(currents[: m - 1])])
    return SemiActiveResult(strategy, numerical.dt, run.x_hybrid, np.array(cmd.accel[:m]), run.xd, run.xm,
                            run.true_x, run.fm, run.true_f, np.array(sub.commands[:m]), cur,
                            np.array(cmd.target[:m]), np.array(cmd.desired_force[:m]), run.void,
                            run.void_reason, run.wall_s)

def building_metrics(res: SemiActiveResult) -> dict:
    """Peak drifts and absolute accelerations per storey, tracking J2 (measured and true), forces."""
    out = {
        "peak_drift_m": np.max(np.abs(res.drift), axis=0).tolist(),
        "peak_accel_mps2": np.max(np.abs(res.accel), axis=0).tolist(),
        "rms_drift_m": np.std(res.drift, axis=0).tolist(),
        "void": res.void,
    }
    if res.xd is not None and not res.void:
        out["J2"] = nrms(res.xm - res.xd, res.xd)
        out["J2_true"] = nrms(res.x_true - res.xd, res.xd)
        out["J3"] = peak_error(res.xm - res.xd, res.xd)
        out["J1_ms"] = 1e3 * tracking_delay(res.xd, res.xm, res.dt)
        out["peak_damper_force_N"] = float(np.max(np.abs(res.f_true)))
        out["mean_current_A"] = float(np.mean(np.abs(res.current)))
        if np.std(res.current_target) > 0:
            # how closely the coil current follows the law's target, and how often the target switches
            out["current_lag_nrms_percent"] = nrms(res.current - res.current_target, res.current_target)
            out["law_switches_per_s"] = float(np.count_nonzero(np.diff(res.current_target))
                                              / (res.current_target.size * res.dt))
            out["shaping"] = shaping_diagnostics(res)
        out["peak_actuator_velocity_mps"] = float(np.max(np.abs(np.gradient(res.x_true, res.dt))))
    else:
        out.update(J2=None, J2_true=None)
    if res.void:
        out["void_reason"] = res.void_reason
    out["wall_s"] = res.wall_s
    return out

def _dwells(target: np.ndarray) -> list[tuple[int, int, float]]:
    """Runs of a constant target: ``(start, end, value)``, ``end`` exclusive."""
    edges = np.concatenate([[0], np.flatnonzero(np.diff(target)) + 1, [target.size]])
    return [(int(a), int(b), float(target[a])) for a, b in zip(edges[:-1], edges[1:])]

def shaping_diagnostics(res: SemiActiveResult, driver: CurrentDriver = LARGE_SCALE_DRIVER,
                        window_s: float = 0.5) -> dict:
    """What decides whether a faster current can help a switching law: its dwell times against
    the driver's transitions, and how often the damper is at its capacity.

    The driver's fastest full transitions with command shaping (over-driving at the set-point
    range ``r`` from 0 to the rating ``I``: ``tau ln(r / (r - I))``; back-driving from ``I`` to 0:
    ``tau ln((I + r) / r)``; Jiang & Christenson 2012) are compared with the law's target dwells
    (how long it holds 0 or ``I``): a dwell shorter than the transition is over before even the
    shaped current gets there.  In the ``window_s`` before each storey's peak drift: the fraction
    of time the coil current is at its rating, and the largest desired force over the largest
    damper force there (above 1: the law asks for more than the damper gives, and its response
    time no longer matters).

    Returns
    -------
    dict
        ``rise_ms``, ``fall_ms`` (shaped transitions), ``target_on_fraction``,
        ``target_dwell_ms_median``, ``on_time_in_dwells_longer_than_rise``,
        ``off_time_in_dwells_longer_than_fall``, ``current_at_rating_fraction``, and per storey
        ``peak_window`` ``{"t_s", "current_at_rating_fraction", "mean_current_A",
        "desired_over_damper_force"}``.
    """
    tau, rated, rng = driver.time_constant, driver.rated_current, driver.setpoint_range
    rise, fall = tau * math.log(rng / (rng - rated)) if rng > rated else math.inf, tau * math.log((rated + rng) / rng)
    dt, target, current = res.dt, res.current_target, np.abs(res.current)
    runs = _dwells(target)
    on = sum(b - a for a, b, v in runs if v != 0)
    off = target.size - on
    at_rating = current >= 0.98 * rated
    out = {"rise_ms": 1e3 * rise, "fall_ms": 1e3 * fall, "target_on_fraction": on / target.size,
           "target_dwell_ms_median": 1e3 * dt * float(np.median([b - a for a, b, _ in runs])),
           "on_time_in_dwells_longer_than_rise": sum(b - a for a, b, v in runs if v != 0 and (b - a) * dt >= rise)
           / max(on, 1),
           "off_time_in_dwells_longer_than_fall": sum(b - a for a, b, v in runs if v == 0 and (b - a) * dt >= fall)
           / max(off, 1),
           "current_at_rating_fraction": float(np.mean(at_rating)), "peak_window": []}
    n = int(round(window_s / dt))
    for j in range(res.drift.shape[1]):
        kp = int(np.argmax(np.abs(res.drift[:, j])))
        w = slice(max(0, kp - n), kp + 1)
        force = float(np.max(np.abs(res.f_true[w])))
        out["peak_window"].append({
            "t_s": kp * dt, "current_at_rating_fraction": float(np.mean(at_rating[w])),
            "mean_current_A": float(np.mean(current[w])),
            "desired_over_damper_force": float(np.max(np.abs(res.desired_force[w]))) / force if force > 0 else None})
    return out

def load_record_by_name(name: str, record_dir: str | Path | None = None):
    """A ground motion by name: ``record_dir/NAME.csv`` (the benchmark's records), the built-in
    ``elcentro`` when no directory holds it, or a file path (.csv/.AT2)."""
    from rths.structures.ground_motion import load_record, read_csv

    if record_dir is not None:
        path = Path(record_dir) / f"{name}.csv"
        if path.is_file():
            return read_csv(path, name=name)
    if Path(name).suffix:
        return load_record(name)
    if name == "elcentro":
        return load_record("elcentro")
    where = f" in {record_dir}" if record_dir is not None else ""
    raise ValueError(f"record {name!r}: no {name}.csv{where}; give --record-dir with the benchmark's "
                     f"records (elcentro.csv, kobe.csv) or a path to a .csv/.AT2 file")

def run_uncontrolled(record, *, rate_hz: float = RATE_HZ, structure: LinearStructure | None = None,
                     integrator: str = "rk4") -> SemiActiveResult:
    """The building without the damper under ``record`` (scaled): a purely numerical simulation."""
    s = structure if structure is not None else building()
    dt = 1.0 / rate_hz
    t0 = time.perf_counter()
    xs, acc = uncontrolled_histories(s, record.resampled(rate_hz).accel, dt, integrator)
    res = SemiActiveResult("uncontrolled", dt, xs, acc, wall_s=time.perf_counter() - t0)
    res.metrics = building_metrics(res)
    return res

def run_building(record, strategy: str, *, rate_hz: float = RATE_HZ, controller=None,
                 structure: LinearStructure | None = None, seed: int = 0, integrator: str = "rk4",
                 lqg: dict | None = None, setup: EmulatedSetup | None = None,
                 driver: CurrentDriver = LARGE_SCALE_DRIVER,
                 progress: Callable | None = None) -> SemiActiveResult:
    """RTHS of the building with the damper at the first storey under ``record`` (scaled).

    Parameters
    ----------
    record : GroundMotion
        Already scaled; resampled to ``rate_hz``.
    strategy : str
        One of :data:`STRATEGIES` (``uncontrolled`` runs :func:`run_uncontrolled`).
    controller : Controller, optional
        The actuator's controller; by default ``model-based-fffb`` designed from a model
        identified at 1 A (:func:`design_actuator_controller`).
    lqg : dict, optional
        Options of :func:`~rths.controllers.semiactive.design_desired_force`.
    setup : EmulatedSetup, optional
        Replaces :func:`damper_setup` (same ``rate_hz``).
    driver : CurrentDriver
        The damper's current driver (in the setup, and the model the command shaping uses).
    """
    if strategy == "uncontrolled":
        return run_uncontrolled(record, rate_hz=rate_hz, structure=structure, integrator=integrator)
    s = structure if structure is not None else building()
    dt = 1.0 / rate_hz
    law = make_law(strategy, dt, s, driver=driver, lqg=lqg)
    num = building_substructure(s, record.resampled(rate_hz).accel, dt, integrator)
    if controller is None:
        controller = design_actuator_controller("model-based-fffb", dt)
    site = MRDamperSite(controller, setup if setup is not None else damper_setup(dt, seed, driver=driver))
    res = run_semiactive_hybrid(num, site, law, s, strategy=strategy, progress=progress)
    res.metrics = building_metrics(res)
    return res

def run_numerical_reference(record, strategy: str, *, rate_hz: float = RATE_HZ,
                            structure: LinearStructure | None = None, integrator: str = "rk4",
                            lqg: dict | None = None, damper: MRDamperParams = LARGE_SCALE_DAMPER,
                            driver: CurrentDriver = LARGE_SCALE_DRIVER) -> SemiActiveResult:
    """The building with the damper model moved exactly as the first floor: no actuator, no noise.

    What the RTHS emulates: the same loop, law and timing with :class:`IdealDamperSite` in place of
    the actuator and its sensors.
    """
    s = structure if structure is not None else building()
    dt = 1.0 / rate_hz
    law = make_law(strategy, dt, s, driver=driver, lqg=lqg)
    num = building_substructure(s, record.resampled(rate_hz).accel, dt, integrator)
    site = IdealDamperSite(MRDamper(damper, driver, dt, substeps=2))
    res = run_semiactive_hybrid(num, site, law, s, strategy=strategy)
    res.metrics = building_metrics(res)
    return res

#: The force-tracking laws: bang-bang clipping on the force error, the inverse damper model, and
#: the inverse model with command shaping.
FORCE_LAWS = ("clipped", "inverse_model", "inverse_model_shaped")

def force_tracking_trajectory(dt: float = 1.0 / RATE_HZ, *, amplitude: float = 0.02,
                              freq_hz: float = 1.0, duration_s: float = 12.0,
                              current_period_s: float = 6.0, damper: MRDamperParams = LARGE_SCALE_DAMPER,
                              driver: CurrentDriver = LARGE_SCALE_DRIVER) -> dict:
    """The displacement imposed on the damper and the force it should follow.

    A sine of ``amplitude`` at ``freq_hz`` with 1-s cosine ramps; the desired force is what the
    damper model produces along that motion when the current set-point sweeps smoothly
    ``i_d(t) = (i_max / 2)(1 - cos(2 pi t / current_period_s))``, through the driver: a force the
    damper can produce, which the controllers must reach without knowing ``i_d``.
    """
    n = int(round(duration_s / dt))
    t = np.arange(n) * dt
    ramp = np.clip(np.minimum(t, t[-1] - t) / 1.0, 0.0, 1.0)
    taper = 0.5 - 0.5 * np.cos(np.pi * ramp)
    w = 2 * np.pi * freq_hz
    x = amplitude * np.sin(w * t) * taper
    v = np.gradient(x, dt)
    a = np.gradient(v, dt)
    i_d = 0.5 * driver.rated_current * (1 - np.cos(2 * np.pi * t / current_period_s))
    d = MRDamper(damper, driver, dt, substeps=2)
    f = np.zeros(n)
    for k in range(1, n):
        d.set_current_command(i_d[k - 1])
        f[k] = d.step(x[k], v[k])
    return {"t": t, "x": x, "v": v, "a": a, "force": f, "current": i_d, "dt": dt}

def run_force_tracking(law: str = "inverse_model_shaped", *, rate_hz: float = RATE_HZ, controller=None,
                       seed: int = 0, trajectory: dict | None = None,
                       driver: CurrentDriver = LARGE_SCALE_DRIVER, setup: EmulatedSetup | None = None) -> dict:
    """The damper following a desired force through the actuator and its current (Phillips & Spencer 2011, §4.5).

    The actuator imposes the displacement of :func:`force_tracking_trajectory` (with
    ``model-based-fffb`` by default) in :func:`~rths.sites.loop.hybrid.run_hybrid`; with each trial the
    force law sets the current set-point from the desired force at the end of the step and the
    latest measured force (``clipped``: ``i_max H((f_d - f) f)``) or the desired force and the
    trajectory's velocity there (``inverse_model``:
    :class:`~rths.controllers.semiactive.InverseDamperForce`, optionally with
    :class:`~rths.controllers.semiactive.CommandShaping`).

    Returns
    -------
    dict
        ``metrics`` (``force_nrms_percent``, ``force_peak_percent``, ``force_delay_ms``,
        ``J2`` of the displacement) and the histories (``t``, ``f_desired``, ``f_measured``,
        ``current_command``, ``current``, ``x_desired``, ``x_measured``).
    """
    from rths.sites.loop.hybrid import Lockstep, run_hybrid

    if law not in FORCE_LAWS:
        raise ValueError(f"law {law!r}: choose one of {', '.join(FORCE_LAWS)}")
    dt = 1.0 / rate_hz
    traj = trajectory if trajectory is not None else force_tracking_trajectory(dt, driver=driver)
    if controller is None:
        controller = design_actuator_controller("model-based-fffb", dt)
    site = MRDamperSite(controller, setup if setup is not None else damper_setup(dt, seed, driver=driver))
    i_max = driver.rated_current
    inverse = InverseDamperForce(site.setup.transfer_system.damper or LARGE_SCALE_DAMPER, i_max)
    shaper = CommandShaping(inverse, driver, dt) if law == "inverse_model_shaped" else None
    x, v, a, fd = traj["x"], traj["v"], traj["a"], traj["force"]
    n = x.size

    def command(k, numerical, r):  # noqa: ARG001 - the trajectory ignores the force
        end = min(k + 1, n - 1)  # the current acts over step k: aim at its end
        if k == 0 and shaper is not None:
            shaper.reset()
        if law == "clipped":
            return clip_current(fd[end], float(r), i_max)
        return (shaper or inverse).step(fd[end], v[end])

    inverse.reset()
    sub = AuxiliarySubstructure(PrescribedTrajectory(x, dt, v, a), command)
    currents: list[float] = []
    run = run_hybrid(sub, site, Lockstep(), on_step=lambda k, *rest: currents.append(site.current))
    m = run.steps
    sel = slice(0, m)
    err = run.fm - fd[sel]
    metrics = {
        "law": law,
        "force_nrms_percent": nrms(err, fd[sel]),
        "force_peak_percent": peak_error(err, fd[sel]),
        "force_delay_ms": 1e3 * tracking_delay(fd[sel], run.fm, dt, max_lag=int(0.1 / dt)),
        "J2": nrms(run.xm - x[sel], x[sel]),
        "peak_desired_force_N": float(np.max(np.abs(fd))),
        "void": run.void,
    }
    if run.void:
        metrics["void_reason"] = run.void_reason
    cur = np.concatenate([[0.0], np.array(currents[: m - 1])])
    return {"metrics": metrics, "t": traj["t"][sel], "f_desired": fd[sel], "f_measured": run.fm,
            "current_command": np.array(sub.commands[:m]), "current": cur, "x_desired": x[sel],
            "x_measured": run.xm, "current_desired": traj["current"][sel]}

CSI_CURRENTS = (0.0, 0.5, 1.0, 2.5)

def run_csi(currents=CSI_CURRENTS, *, rate_hz: float = RATE_HZ, design_current: float = 1.0,
            duration_s: float = 30.0, seed: int = 7, identification_s: float = 40.0) -> dict:
    """The actuator's response across damper currents, and model-based tracking across them.

    For each constant current: the measured frequency response ``x_m / x_cmd`` (the H1 estimate of
    an identification test, :func:`identify_damper_actuator_test`) with its magnitude and phase at
    1, 5 and 10 Hz and its equivalent delay over 0.5-5 Hz; then the tracking of a 5 mm RMS random
    displacement over 0.1-5 Hz by ``none`` (the command is the desired displacement) and by
    ``model-based-fffb`` designed once from the model identified at ``design_current``.

    Returns
    -------
    dict
        ``{"design_current_A", "currents": {"0.0": {"frf": {...}, "tracking": {"none": {...},
        "model-based-fffb": {...}}}}, "frf_curves": {...}}``; the curves are lists for plots.
    """
    from rths.controllers.base import make_controller
    from rths.identification.frequency_response import equivalent_delay
    from rths.sites.lab.tracking import run_tracking, tracking_metrics, trajectory

    dt = 1.0 / rate_hz
    model = identify_damper_actuator(dt, design_current, duration_s=identification_s)
    controllers = {"none": make_controller("none", dt),
                   "model-based-fffb": design_actuator_controller("model-based-fffb", dt, model=model)}
    traj = trajectory("blwn", dt=dt, amplitude=5e-3, band_hz=(0.1, 5.0), duration_s=duration_s, seed=seed)
    out = {"design_current_A": design_current, "currents": {}, "frf_curves": {}}
    for cur in currents:
        ident = identify_damper_actuator_test(dt, float(cur), duration_s=identification_s)
        fr = ident.displacement
        at = {}
        for f_hz in (1.0, 5.0, 10.0):
            j = int(np.argmin(np.abs(fr.f_hz - f_hz)))
            at[f"{f_hz:g}"] = {"magnitude_db": float(fr.magnitude_db()[j]),
                               "phase_deg": float(np.degrees(np.angle(fr.response[j])))}
        entry = {"frf": {"at_hz": at, "equivalent_delay_ms": 1e3 * equivalent_delay(fr.band((0.5, 5.0))),
                         "model_delay_ms": 1e3 * ident.model.delay_estimate_s()},
                 "tracking": {}}
        for name, ctrl in controllers.items():
            setup = damper_setup(dt, seed=seed)
            setup.transfer_system.set_current_command(float(cur))
            res = run_tracking(ctrl, setup, traj)
            metrics, _ = tracking_metrics(res, (0.1, 5.0))
            entry["tracking"][name] = {key: metrics.get(key) for key in (
                "nrms_percent", "nrms_floor_percent", "peak_percent", "delay_ms", "equivalent_delay_ms",
                "void")}
        band = fr.band((0.1, 30.0))
        out["frf_curves"][f"{cur:g}"] = {"f_hz": band.f_hz.tolist(), "magnitude_db": band.magnitude_db().tolist(),
                                          "phase_deg": band.phase_deg().tolist()}
        out["currents"][f"{cur:g}"] = entry
    return out
