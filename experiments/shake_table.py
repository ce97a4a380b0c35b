"""The seed's shake-table experiment (ch. 8): acceleration tracking, baseline against model-based.

For each specimen (bare table, two-storey linear building, yielding Bouc-Wen storey,
:mod:`rths.emulator.shake_table`) the table is identified, then driven through the same desired
motion twice in the same run: with the classic displacement command (the baseline) and with
model-based feedforward and multi-metric feedback (:mod:`rths.controllers.shake_table`).  The
achieved table acceleration (what the table accelerometer measures) is compared with the
desired one: NRMS and peak error, and the 5 %-damped pseudo-acceleration spectrum error over
0.1-10 s (Phillips, Wierschem & Spencer, EESD 2014).

The loop (:func:`run_table`) is the hybrid loop, :func:`rths.sites.loop.hybrid.run_hybrid` in
lockstep, with the desired motion as a :class:`rths.structures.substructure.PrescribedTrajectory`
(no structure is integrated) and a :class:`rths.sites.loop.local.LocalSite`: at sample ``k`` the
controller sees the desired motion of sample ``k`` and the measurements at ``t_k`` (taken at the
end of the previous sample), one more than an RTHS has, the table acceleration; its command is
held over ``[t_k, t_k+1]``.

Ground motions are scaled to the table's capacity (:func:`table_scale`: 80 % of the stroke,
velocity and force limits, whichever binds), one scale per record for every specimen.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from rths.analysis.criteria import nrms, peak_error
from rths.analysis.response_spectrum import SPECTRUM_BAND_S, spectrum_error
from rths.config.loader import read_toml_file
from rths.controllers.shake_table import (
    TABLE_CONTROLLERS,
    TableIdentification,
    TableMotion,
    desired_motion,
    make_table_controller,
)
from rths.emulator.limits import Limits
from rths.emulator.shake_table import (
    PAYLOADS,
    TABLE_LIMITS,
    TABLE_PARAMS,
    ShakeTableSetup,
    TableParams,
    payload,
    shake_table_setup,
)
from rths.errors import UserError
from rths.sites.lab.identification import accelerometer_of, identify_table
from rths.structures.ground_motion import GroundMotion, load_record

__all__ = ["SPECIMENS", "BASELINE", "MODEL_BASED", "GOAL_RATIO", "TableRun", "SpecimenResult",
           "accelerometer_of", "table_scale", "run_table", "table_metrics", "run_specimen",
           "run_shake_table_benchmark", "can_accelerometer_check", "ShakeTableDefinition",
           "load_definition", "run_definition", "add_arguments", "main"]

#: the specimens of the seed's chapter 8, in order
SPECIMENS = ("bare", "two_storey", "yielding")
#: the baseline and the model-based controller of the benchmark's JSON
BASELINE, MODEL_BASED = "displacement-command", "model-based-mm"
#: the issue's goal: model-based error at least this many times below the baseline's
GOAL_RATIO = 2.0
#: the heaviest moving mass of the specimens (kg): platform plus the heaviest payload
_HEAVIEST = TABLE_PARAMS.mass + 150.0


# ---------------------------------------------------------------------------------------------
# the loop
# ---------------------------------------------------------------------------------------------
@dataclass
class TableRun:
    """The record of one shake-table run (arrays over the samples that ran)."""

    controller: str
    dt: float
    xd: np.ndarray
    ad: np.ndarray
    xm: np.ndarray
    fm: np.ndarray
    am: np.ndarray
    u: np.ndarray
    true_a: np.ndarray | None
    void: bool = False
    void_reason: str | None = None
    wall_s: float = 0.0

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.xd.size) * self.dt


class AccelerometerFed:
    """A shake-table controller in the controller interface a :class:`~rths.sites.loop.local.LocalSite` calls.

    ``step(xd, xm, fm, vd, ad)`` adds ``am``, the table acceleration the setup measured with
    ``xm`` and ``fm`` (at the end of the previous step), and records it: the hybrid loop passes
    displacement and force only.  The lead folds ``am`` into ``LocalSite`` (a controller with
    ``uses_acceleration``); until then this adapter keeps the loop unchanged.
    """

    uses_trial_derivatives = True

    def __init__(self, controller, setup) -> None:
        self.controller = controller
        self.name = controller.name
        self._read = accelerometer_of(setup)
        self._truth = (lambda: setup.true_a) if isinstance(setup, ShakeTableSetup) else None
        self.reset()

    def reset(self) -> None:
        self.controller.reset()
        self.am: list[float] = []
        self.true_a: list[float] = []

    def step(self, xd, xm, fm, vd=None, ad=None):
        am = self._read() if self.am else 0.0  # at rest before the first step
        self.am.append(am)
        if self._truth is not None:
            self.true_a.append(self._truth() if len(self.am) > 1 else 0.0)
        return self.controller.step(xd, xm, fm, vd, ad, am=am)


def run_table(setup, controller, motion: TableMotion, *, name: str | None = None,
              progress: Callable[[int, int], None] | None = None) -> TableRun:
    """Drive the table through ``motion`` with ``controller`` (both reset here).

    The hybrid loop (:func:`rths.sites.loop.hybrid.run_hybrid`, lockstep) with the motion as a
    :class:`~rths.structures.substructure.PrescribedTrajectory` and the controller and setup in
    a :class:`~rths.sites.loop.local.LocalSite`; the controller receives ``step(xd, xm, fm, vd, ad,
    am=am)`` (:class:`AccelerometerFed`).  Targets beyond the table's stroke are refused before
    they are sent; the run stops when the setup turns void.
    """
    from rths.sites.loop.hybrid import Lockstep, TargetLimits, run_hybrid
    from rths.sites.loop.local import LocalSite
    from rths.structures.substructure import PrescribedTrajectory

    fed = AccelerometerFed(controller, setup)
    stroke = setup.limits.stroke if isinstance(setup, ShakeTableSetup) else TABLE_LIMITS.stroke
    res = run_hybrid(PrescribedTrajectory(motion.x, motion.dt, motion.v, motion.a),
                     LocalSite(fed, setup), Lockstep(), limits=TargetLimits(displacement=stroke),
                     progress=progress)
    m = res.steps
    true_a = np.array(fed.true_a[:m]) if fed._truth is not None else None
    return TableRun(name or fed.name, motion.dt, res.xd, motion.a[:m].copy(), res.xm, res.fm,
                    np.array(fed.am[:m]), res.u, true_a, res.void, res.void_reason, res.wall_s)


def table_metrics(run: TableRun, *, band_s: tuple[float, float] = SPECTRUM_BAND_S,
                  noise_rms: float | None = None) -> dict:
    """Acceleration tracking of a run: NRMS and peak error (%), spectrum error (%), peaks.

    ``accel_nrms = std(a_m - a_d) / std(a_d)`` and ``accel_peak = max|a_m - a_d| / max|a_d|``
    (the benchmark's J2 and J3, Silva et al. 2020, on the acceleration), on the *measured*
    acceleration as a lab has it; ``accel_nrms_true`` on the noise-free one where known;
    ``accel_nrms_floor`` is the NRMS of the accelerometer noise alone (no controller beats it).
    ``spectrum_max_error``: the largest relative error of the 5 %-damped pseudo-acceleration
    spectrum over ``band_s`` (:func:`rths.analysis.response_spectrum.spectrum_error`).
    """
    ad, am = run.ad, run.am
    out: dict[str, Any] = {"samples": int(ad.size), "void": run.void}
    if run.void:
        out["void_reason"] = run.void_reason
    if ad.size < 16:
        return out
    err = am - ad
    sp = spectrum_error(am, ad, run.dt, band_s=band_s)
    out.update({
        "accel_nrms": nrms(err, ad),
        "accel_peak": peak_error(err, ad),
        "spectrum_max_error": sp["max_error_percent"],
        "spectrum_period_of_max_s": sp["period_of_max_s"],
        "spectrum_mean_error": sp["mean_error_percent"],
        "peak_displacement_m": float(np.max(np.abs(run.xm))),
        "peak_force_N": float(np.max(np.abs(run.fm))),
        "peak_command_m": float(np.max(np.abs(run.u))),
        "wall_s": run.wall_s,
    })
    if run.true_a is not None:
        out["accel_nrms_true"] = nrms(run.true_a - ad, ad)
    if noise_rms is not None:
        out["accel_nrms_floor"] = float(noise_rms / np.std(ad) * 100.0)
    out["_spectra"] = (sp["achieved"], sp["desired"])
    return out


# ---------------------------------------------------------------------------------------------
# motions and scales
# ---------------------------------------------------------------------------------------------
def _record(record) -> GroundMotion:
    if isinstance(record, GroundMotion):
        return record
    return load_record(record)


def table_scale(motion: TableMotion, limits: Limits = TABLE_LIMITS, *, margin: float = 0.8,
                moving_mass: float = _HEAVIEST) -> float:
    """The largest scale of ``motion`` that keeps the table within ``margin`` of its capacity.

    Capacity: the stroke (peak desired displacement), the velocity limit (peak desired velocity)
    and the force limit (the moving mass times the peak desired acceleration).
    """
    pk = motion.peaks()
    ratios = [limits.stroke / pk["x_m"], limits.velocity / pk["v_m_per_s"],
              limits.force / (moving_mass * pk["a_m_per_s2"])]
    return float(margin * min(ratios))


def table_motion(record, dt: float, *, scale: float | str = "auto",
                 band_hz: tuple[float, float] = (0.2, 30.0),
                 limits: Limits = TABLE_LIMITS) -> tuple[TableMotion, float, str]:
    """The desired motion of ``record`` at the loop period, scaled (``"auto"``: :func:`table_scale`).

    Returns the motion, the scale applied to the record, and the record's name.
    """
    gm = _record(record)
    unit = desired_motion(gm.resampled(1.0 / dt).accel, dt, band_hz)
    if scale == "auto":
        s = table_scale(unit, limits)
    else:
        try:
            s = float(scale)
        except (TypeError, ValueError):
            raise UserError(f"scale must be a number or 'auto', got {scale!r}") from None
        if not (np.isfinite(s) and s > 0):
            raise UserError(f"scale must be a positive number or 'auto', got {scale!r}")
    return unit.scaled(s), s, gm.name or "record"


# ---------------------------------------------------------------------------------------------
# one specimen, the benchmark
# ---------------------------------------------------------------------------------------------
@dataclass
class SpecimenResult:
    """Everything one specimen produced: identification, runs, metrics."""

    specimen: str
    identification: TableIdentification
    runs: dict[str, TableRun]
    metrics: dict[str, dict]
    extra: dict = field(default_factory=dict)


def _identification_amplitude(name: str) -> float:
    # a smaller command keeps the Bouc-Wen storey elastic (its linear model is what is identified)
    return 0.15e-3 if name == "yielding" else 0.3e-3


def run_specimen(name: str, motion: TableMotion, *, controllers=(BASELINE, MODEL_BASED),
                 table: TableParams = TABLE_PARAMS, seed: int = 0, identification_s: float = 80.0,
                 options: dict | None = None, progress: bool = False) -> SpecimenResult:
    """Identify the table carrying ``name`` and run ``motion`` with each controller, same setup.

    The identification uses its own noise seed (``seed + 1000``); the runs share the setup (and so
    the sensor-noise sequences) of ``seed``.
    """
    dt = motion.dt
    pay = payload(name)
    ident_setup = shake_table_setup(pay, table=table, dt=dt, seed=seed + 1000)
    ident = identify_table(ident_setup, dt=dt, payload_modes=pay.n, seed=seed,
                           amplitude=_identification_amplitude(name), duration_s=identification_s)
    extra = {}
    if hasattr(ident_setup.transfer_system, "peak_ductility"):
        extra["identification_peak_ductility"] = ident_setup.transfer_system.peak_ductility
    setup = shake_table_setup(payload(name), table=table, dt=dt, seed=seed)
    runs, metrics = {}, {}
    for cname in controllers:
        ctrl = make_table_controller(cname, dt, ident.model, **(options or {}))
        bar = _progress_bar(f"{name}: {cname}", motion.n) if progress else None
        run = run_table(setup, ctrl, motion, name=cname, progress=bar)
        if bar is not None:
            bar.close()
        runs[cname] = run
        metrics[cname] = table_metrics(run, noise_rms=setup.noise_a.rms if setup.noise else None)
        if hasattr(setup.transfer_system, "peak_ductility"):  # the yielding storey's demand
            metrics[cname]["peak_ductility"] = setup.transfer_system.peak_ductility
    return SpecimenResult(name, ident, runs, metrics, extra)


def _progress_bar(desc: str, total: int):
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="sample", unit_scale=True, mininterval=0.5, leave=False)
    state = {"k": 0}

    def update(k: int, n: int) -> None:  # noqa: ARG001 - the caller's signature
        bar.update(k - state["k"])
        state["k"] = k

    update.close = bar.close  # type: ignore[attr-defined]
    return update


def _public(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if not k.startswith("_")}


def _ratio(base: dict, mb: dict, key: str) -> float | None:
    if key not in base or key not in mb or mb[key] <= 0:
        return None
    return float(base[key] / mb[key])


def run_shake_table_benchmark(*, record="elcentro", scale: float | str = "auto",
                              specimens=SPECIMENS, rate_hz: float = 4096.0, seed: int = 0,
                              controllers=(BASELINE, MODEL_BASED), band_hz=(0.2, 30.0),
                              identification_s: float = 80.0, options: dict | None = None,
                              plot: str | Path | None = None, progress: bool = False,
                              keep: bool = False) -> dict:
    """The shake-table benchmark: every specimen, baseline and model-based, measured in one run.

    Parameters
    ----------
    record : str, Path or GroundMotion
        ``"elcentro"`` (built in) or a record file (:func:`rths.structures.ground_motion.load_record`).
    scale : float or "auto"
        Scale of the record (``"auto"``: the table's capacity, :func:`table_scale`).
    specimens : sequence of str
        Payload names (:data:`SPECIMENS`).
    rate_hz : float
        Loop rate.
    seed : int
        Sensor-noise seed.
    controllers : sequence of str
        Must hold :data:`BASELINE` and :data:`MODEL_BASED`; more names of
        :data:`rths.controllers.shake_table.TABLE_CONTROLLERS` are run and reported too.
    band_hz : (float, float)
        The table band of the desired motion (:func:`desired_motion`).
    identification_s : float
        Length of each identification record.
    options : dict, optional
        Options of the model-based controllers (``crossover_hz``, LQG weights...).
    plot : path, optional
        Stem of the PNG files (``STEM_accel.png``, ``STEM_spectra.png``, ``STEM_frf.png``).
    keep : bool
        Also return the :class:`SpecimenResult` objects under ``"_results"``.

    Returns
    -------
    dict
        ``{"record", "scale", "rate_hz", "band_hz", "table", "goal", "specimens": {name:
        {"baseline": {...}, "model_based": {...}, "ratio": ..., "ratio_peak": ...,
        "ratio_spectrum": ..., "others": {...}, "identification": {...}}}}``; each
        ``baseline``/``model_based`` holds ``accel_nrms``, ``accel_peak``,
        ``spectrum_max_error`` (percent) and more (:func:`table_metrics`); ``ratio`` is the
        baseline's ``accel_nrms`` over the model-based one.
    """
    for required in (BASELINE, MODEL_BASED):
        if required not in controllers:
            raise UserError(f"controllers must include {required!r} (the benchmark compares it)")
    unknown = [c for c in controllers if c not in TABLE_CONTROLLERS]
    if unknown:
        raise UserError(f"unknown shake-table controllers {unknown}; choose from {', '.join(TABLE_CONTROLLERS)}")
    bad = [s for s in specimens if str(s).replace("-", "_") not in PAYLOADS]
    if bad or not specimens:
        raise UserError(f"specimens must be among {', '.join(SPECIMENS)}, got {list(specimens)!r}")
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise UserError(f"rate_hz must be a positive rate in Hz, got {rate_hz!r}")
    if not (np.isfinite(identification_s) and identification_s >= 10.0):
        raise UserError(f"identification_s must be at least 10 s, got {identification_s!r}")
    dt = 1.0 / rate_hz
    t0 = time.perf_counter()
    motion, s, rec_name = table_motion(record, dt, scale=scale, band_hz=band_hz)
    out: dict[str, Any] = {
        "record": rec_name, "scale": s, "scale_rule": "auto: 80 % of stroke, velocity or force capacity"
        if scale == "auto" else "given", "rate_hz": rate_hz, "band_hz": list(band_hz),
        "duration_s": motion.n * dt, "desired_peaks": motion.peaks(),
        "table": {"mass_kg": TABLE_PARAMS.mass, "stroke_m": TABLE_LIMITS.stroke,
                  "velocity_m_per_s": TABLE_LIMITS.velocity, "force_N": TABLE_LIMITS.force},
        "goal": {"ratio_min": GOAL_RATIO}, "specimens": {},
    }
    results = {}
    for name in specimens:
        name = str(name).replace("-", "_")
        res = run_specimen(name, motion, controllers=controllers, seed=seed,
                           identification_s=identification_s, options=options, progress=progress)
        results[name] = res
        base, mb = res.metrics[BASELINE], res.metrics[MODEL_BASED]
        meta = res.identification.model.meta
        out["specimens"][name] = {
            "baseline": _public(base), "model_based": _public(mb),
            "ratio": _ratio(base, mb, "accel_nrms"),
            "ratio_peak": _ratio(base, mb, "accel_peak"),
            "ratio_spectrum": _ratio(base, mb, "spectrum_max_error"),
            "others": {c: _public(m) for c, m in res.metrics.items() if c not in (BASELINE, MODEL_BASED)},
            "identification": {"orders": meta["orders"], "payload": meta["payload"],
                               "fit_max_error_db": meta["fit_max_error_db"],
                               "fit_max_error_deg": meta["fit_max_error_deg"],
                               "noise_rms": res.identification.model.noise_rms, **res.extra},
        }
    ratios = [v["ratio"] for v in out["specimens"].values()]
    out["goal"]["met"] = bool(all(r is not None and r >= GOAL_RATIO for r in ratios))
    out["wall_s"] = time.perf_counter() - t0
    if plot is not None:
        from rths.experiments.shake_table_plots import plot_benchmark

        out["plots"] = [str(p) for p in plot_benchmark(results, plot)]
    if keep:
        out["_results"] = results
    return out


# ---------------------------------------------------------------------------------------------
# the accelerometer over CAN
# ---------------------------------------------------------------------------------------------
#: a bare platform the CAN emulator host can already build (its LinearTransferSystem has no
#: delta-P feedback, so the platform is light and its bearings damp the oil column)
CAN_TABLE = TableParams(mass=50.0, damping=1500.0, pressure_feedback=0.0)


def _open_can_table(url: str, table: TableParams, seed: int):
    """The one place that opens a CAN setup for the table."""
    from dataclasses import asdict

    from rths.sites.lab.can_setup import open_can_setup

    params = {**dict(asdict(table.actuator).items()),
              "me": table.mass, "ce": table.damping, "ke": table.stiffness}
    config = {"seed": seed, "nodes": [{"node_id": 1, "shake_table": True, "params": params,
                                       "stroke": TABLE_LIMITS.stroke, "velocity": TABLE_LIMITS.velocity,
                                       "force": TABLE_LIMITS.force}]}
    return open_can_setup(url, config=config)


class _WithoutAccelerometer:
    """A controller that is handed the desired acceleration in place of the measured one."""

    uses_trial_derivatives = True

    def __init__(self, inner) -> None:
        self.inner, self.name = inner, f"{inner.name} (accelerometer ignored)"

    def reset(self) -> None:
        self.inner.reset()

    def step(self, xd, xm, fm, vd=None, ad=None, am=None):  # noqa: ARG002 - the interface's signature
        return self.inner.step(xd, xm, fm, vd, ad, am=ad)


def can_accelerometer_check(url: str, *, duration_s: float = 1.5, rate_hz: float = 4096.0,
                            seed: int = 3, identification_s: float = 20.0) -> dict:
    """A short run with the table behind the CAN wire: the acceleration arrives and is used.

    The emulator host (``open_can_setup(url, config=...)`` with ``shake_table = true``) sends the
    table acceleration in TPDO3.  The model-based multi-metric controller, designed from an
    identification of the in-process twin of the same table, runs the same motion over CAN and
    in process on the twin (the twin's accelerometer noise-free and finely quantised, as the host
    sends the true acceleration in um/s^2).  The controller is then replayed on the CAN record
    with the accelerations that came over CAN, and reproduces the commands it sent; and a second
    CAN run with the accelerometer ignored (``a_m = a_d`` given to the controller) sends other
    commands.

    Returns
    -------
    dict
        ``local`` and ``can`` (:class:`TableRun`), ``max_accel_difference`` (CAN against twin,
        m/s^2), ``max_command_difference`` (m), ``replay_difference`` (commands replayed with the
        CAN accelerations against those sent, m), ``without_accelerometer_difference`` (commands
        of the run that ignored the accelerometer against those of the first, m), ``peak_accel``,
        ``model``.
    """
    from rths.emulator.sensors import FULL_SCALE_V, Converter
    from rths.emulator.shake_table import ACCEL_M_PER_S2_PER_V

    dt = 1.0 / rate_hz
    t = np.arange(int(round(duration_s / dt))) * dt
    accel = 0.8 * np.sin(2 * np.pi * 3.0 * t) * np.sin(np.pi * t / t[-1]) ** 2
    motion = desired_motion(accel, dt, (0.5, 30.0), taper_s=0.2)
    twin = shake_table_setup("bare", table=CAN_TABLE, dt=dt, seed=seed, accel_noise_rms=0.0,
                             adc_a=Converter(32, FULL_SCALE_V, ACCEL_M_PER_S2_PER_V))
    ident = identify_table(shake_table_setup("bare", table=CAN_TABLE, dt=dt, seed=seed + 1),
                           dt=dt, duration_s=identification_s, nperseg=int(2 * rate_hz))
    ctrl = make_table_controller(MODEL_BASED, dt, ident.model)
    local = run_table(twin, ctrl, motion)
    with _open_can_table(url, CAN_TABLE, seed) as can_setup:
        remote = run_table(can_setup, ctrl, motion)
        blind = run_table(can_setup, _WithoutAccelerometer(ctrl), motion)
    m = min(local.u.size, remote.u.size, blind.u.size)
    ctrl.reset()
    replayed = np.array([ctrl.step(motion.x[k], remote.xm[k], remote.fm[k], motion.v[k], motion.a[k],
                                   am=remote.am[k]) for k in range(remote.u.size)])

    return {"local": local, "can": remote, "blind": blind, "model": ident.model,
            "max_accel_difference": float(np.max(np.abs(local.am[:m] - remote.am[:m]))),
            "max_command_difference": float(np.max(np.abs(local.u[:m] - remote.u[:m]))),
            "replay_difference": float(np.max(np.abs(replayed - remote.u))),
            "without_accelerometer_difference": float(np.max(np.abs(blind.u[:m] - remote.u[:m]))),
            "peak_accel": float(np.max(np.abs(remote.am)))}


# ---------------------------------------------------------------------------------------------
# test definitions (examples/shake_table.toml)
# ---------------------------------------------------------------------------------------------
class _Specimen(BaseModel):
    model_config = ConfigDict(extra="forbid")
    kind: Literal["shake_table"]
    payload: Literal["bare", "two_storey", "yielding"] = "bare"


class _Experimental(BaseModel):
    model_config = ConfigDict(extra="forbid")
    specimen: _Specimen


class _Controller(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = MODEL_BASED
    baseline: str | None = BASELINE
    options: dict[str, Any] = Field(default_factory=dict)


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = "elcentro"
    scale: float | Literal["auto"] = "auto"


class _Test(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    mode: Literal["lockstep"] = "lockstep"
    rate_hz: float = Field(4096.0, ge=64.0, le=65536.0)
    duration_s: float | None = Field(None, gt=0, description="keep the first S seconds of the record")
    seed: int = Field(0, ge=0)
    identification_s: float = Field(80.0, ge=10.0)


class ShakeTableDefinition(BaseModel):
    """A shake-table test definition (``examples/shake_table.toml``)."""

    model_config = ConfigDict(extra="forbid")
    test: _Test
    experimental: _Experimental
    controller: _Controller = Field(default_factory=_Controller)
    record: _Record = Field(default_factory=_Record)
    #: the folder a relative record path is resolved against (the definition's)
    base_dir: str | None = Field(None, exclude=True)

    def record_spec(self) -> str:
        """The record: a built-in name, or its file resolved against the definition's folder."""
        name = self.record.name
        p = Path(name).expanduser()
        if self.base_dir is None or p.is_absolute() or name.strip().lower().startswith("elcentro"):
            return name
        return str(Path(self.base_dir) / p)


def load_definition(path) -> ShakeTableDefinition:
    """Read and validate a shake-table test definition (TOML); a bad field is one clear error."""
    path = Path(path)
    data = read_toml_file(path, "shake-table test definition")
    try:
        defn = ShakeTableDefinition.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown field; remove it or check its spelling (see examples/shake_table.toml)"
        raise UserError(f"{path}: {where}: {msg}") from None
    defn.base_dir = str(path.resolve().parent)
    for field_name, value in (("controller.name", defn.controller.name),
                              ("controller.baseline", defn.controller.baseline)):
        if value and value not in TABLE_CONTROLLERS:
            raise UserError(f"{path}: {field_name}: unknown shake-table controller {value!r}; "
                            f"choose one of {', '.join(TABLE_CONTROLLERS)}")
    return defn


def run_definition(defn: ShakeTableDefinition | str | Path, *, plot=None, progress: bool = False) -> dict:
    """Run a shake-table test definition: its specimen with its controller (and baseline)."""
    if not isinstance(defn, ShakeTableDefinition):
        defn = load_definition(defn)
    dt = 1.0 / defn.test.rate_hz
    record = _record(defn.record_spec())
    if defn.test.duration_s is not None:
        record = GroundMotion(record.dt, record.accel[:max(2, int(defn.test.duration_s / record.dt))],
                              record.name, record.source, record.scale)
    motion, s, rec_name = table_motion(record, dt, scale=defn.record.scale)
    names = [n for n in (defn.controller.baseline, defn.controller.name) if n]
    res = run_specimen(defn.experimental.specimen.payload, motion, controllers=names,
                       seed=defn.test.seed, identification_s=defn.test.identification_s,
                       options=defn.controller.options, progress=progress)
    out = {"test": defn.test.name, "record": rec_name, "scale": s,
           "specimen": defn.experimental.specimen.payload,
           "runs": {c: _public(m) for c, m in res.metrics.items()}}
    if defn.controller.baseline:
        out["ratio"] = _ratio(res.metrics[defn.controller.baseline], res.metrics[defn.controller.name],
                              "accel_nrms")
    if plot is not None:
        from rths.experiments.shake_table_plots import plot_benchmark

        out["plots"] = [str(p) for p in plot_benchmark({res.specimen: res}, plot,
                                                       baseline=defn.controller.baseline or names[0],
                                                       model_based=defn.controller.name)]
    return out


# ---------------------------------------------------------------------------------------------
# command line: ``rths benchmark shake-table`` (rths.cli.benchmark wires these two in)
# ---------------------------------------------------------------------------------------------
def add_arguments(p) -> None:
    """Arguments of ``rths benchmark shake-table`` on the argparse parser ``p``."""
    p.add_argument("--record", default="elcentro",
                   help="ground motion: 'elcentro' (built in) or a PEER .AT2 / two-column .csv file")
    p.add_argument("--scale", default="auto",
                   help="record scale factor, or 'auto' (80 %% of the table's capacity; default)")
    p.add_argument("--specimens", default=",".join(SPECIMENS),
                   help=f"comma-separated payloads from {', '.join(SPECIMENS)} (default all)")
    p.add_argument("--controllers", default=f"{BASELINE},{MODEL_BASED}",
                   help=f"controllers to run (must include {BASELINE} and {MODEL_BASED}); "
                        f"known: {', '.join(TABLE_CONTROLLERS)}")
    p.add_argument("--rate", type=float, default=4096.0, help="loop rate in Hz (default 4096)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    p.add_argument("--identification-s", type=float, default=80.0, metavar="S",
                   help="length of each table identification record (default 80 s)")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--plot", metavar="STEM", help="write STEM_accel.png, STEM_spectra.png, STEM_frf.png")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _table_lines(out: dict) -> list[str]:
    lines = [f"shake table: {out['record']} x{out['scale']:.3f}, {out['duration_s']:.1f} s at "
             f"{out['rate_hz']:.0f} Hz (desired peak {out['desired_peaks']['a_m_per_s2']:.2f} m/s^2, "
             f"{1e3 * out['desired_peaks']['x_m']:.1f} mm)",
             "specimen     controller             accel NRMS %  peak %  spectrum max %  ratio"]
    for name, r in out["specimens"].items():
        for label, key in (("baseline", BASELINE), ("model_based", MODEL_BASED)):
            m = r[label]
            ratio = f"{r['ratio']:.1f}" if label == "model_based" and r["ratio"] else ""
            lines.append(f"{name:12s} {key:22s} {m.get('accel_nrms', float('nan')):11.2f} "
                         f"{m.get('accel_peak', float('nan')):7.2f} {m.get('spectrum_max_error', float('nan')):15.2f}  {ratio}")
        for key, m in r["others"].items():
            lines.append(f"{name:12s} {key:22s} {m.get('accel_nrms', float('nan')):11.2f} "
                         f"{m.get('accel_peak', float('nan')):7.2f} {m.get('spectrum_max_error', float('nan')):15.2f}")
    lines.append(f"goal (ratio >= {GOAL_RATIO:g} for every specimen): {'met' if out['goal']['met'] else 'NOT met'}")
    return lines


def main(args) -> int:
    """``rths benchmark shake-table``: run, print the table, write JSON and plots."""
    import json

    scale = args.scale if args.scale == "auto" else _number(args.scale, "--scale")
    out = run_shake_table_benchmark(
        record=args.record, scale=scale, specimens=[s for s in args.specimens.split(",") if s.strip()],
        controllers=[c for c in args.controllers.split(",") if c.strip()], rate_hz=args.rate,
        seed=args.seed, identification_s=args.identification_s, plot=args.plot,
        progress=not args.quiet)
    print("\n".join(_table_lines(out)))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


def _number(text: str, flag: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UserError(f"{flag} must be a number or 'auto', got {text!r}") from None
