"""Multi-actuator RTHS: MIMO against decentralised model-based control on a three-storey frame.

The experiment of Phillips & Spencer (NSEL report 028, 2011, ch. 5.5 and 7; "Model-based
multiactuator control for real-time hybrid simulation", J. Eng. Mech. 139(2), 2013): three
actuators drive the three floors of a small steel frame, coupled through it; the transfer matrix
is identified, and a MIMO model-based feedforward-feedback controller is compared with
decentralised SISO controllers on the same hybrid test.

The test (:class:`MultiActuatorTest`): the reference structure is a three-storey shear
building.  The experimental substructure is the frame specimen, which carries all the storey
stiffness, its own small floor masses and its damping; the numerical substructure holds the rest
of the floor masses and the structure's inherent damping, as in the small-scale multi-actuator
RTHS of the Spencer group where the physical frame gives the stiffness and the software the
mass.  The actuators push the frame's floors to the numerical floor displacements under a ground
motion; the measured actuator forces (the frame's restoring force, its inertia and damping) go
back.  The default frame is that of ``examples/emulator_three_storey.toml`` (30 kg floors,
1.0e6 N/m storeys, Rayleigh damping 2 % at 10 and 40 Hz), the numerical floors add 300 kg each
with 2 % modal damping of the reference (first mode 3.9 Hz).

:func:`run_multi_actuator_benchmark` identifies the transfer matrix once (one actuator at a time,
:func:`rths.sites.lab.identification.identify_mimo`), designs both controllers from that
one model, and runs both with the same sensor-noise sequence through the hybrid loop
(:func:`rths.sites.loop.hybrid.run_hybrid`, lockstep) on two tests: the tracking test of the three
floor displacements of the reference building's response to the ground motion (Phillips &
Spencer 2011, §6.4: a prescribed trajectory, no structure in the loop), and the hybrid
simulation itself.  It reports per actuator J1 (ms), J2, ``J2_true`` (J2 of the true,
noise-free actuator displacement) and J3 (%), following the benchmark's released code (Silva et
al. 2020; :mod:`rths.analysis.criteria`).  The nonlinear study (Phillips & Spencer 2011, §7.1) repeats the tracking
test with a frame whose storeys soften with their cumulative drift
(:mod:`rths.emulator.degrading`), the controllers still designed from the undamaged
identification.  :func:`run_can_check` runs the same test for a short record with the actuators
behind the CAN wire.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from rths.analysis.criteria import nrms, peak_error, tracking_delay
from rths.config.loader import read_toml_file
from rths.emulator.degrading import DegradingFrame, DegradingTransferSystem, StiffnessDegradation

__all__ = ["MultiActuatorTest", "run_multi_actuator_benchmark", "run_can_check",
           "tracking_criteria", "closed_loop_radius", "from_definition", "format_table", "open_can_lab", "add_arguments",
           "run_cli", "CONTROLLER_KEYS"]

#: JSON key of each compared controller
CONTROLLER_KEYS = {"decentralised": "decentralised-model-based-fffb", "mimo": "mimo-model-based-fffb"}


@dataclass(frozen=True)
class MultiActuatorTest:
    """The three-storey multi-actuator hybrid test (module notes; SI units).

    Parameters
    ----------
    frame_mass_kg, storey_stiffness, frame_damping, frame_damping_hz
        The frame specimen: floor mass, storey stiffness (every storey), Rayleigh damping ratio
        matched at the two frequencies.
    numerical_mass_kg, numerical_damping
        The numerical floors: added mass per floor, and the modal damping ratio of the
        reference structure that the numerical substructure carries.
    record, scale, duration_s
        Ground motion (``elcentro`` or a file for :func:`rths.structures.ground_motion.load_record`),
        its scale factor, and a cut after ``duration_s`` seconds (None: the whole record).
    rate_hz, integrator, seed
        Loop rate, integrator of the numerical substructure, seed of the sensor noise.
    identification_s
        Excitation per actuator in the identification (s).
    shaping_hz
        Corner of the feedback shaping filter of both designs (``model-based-fffb``'s
        ``shaping_hz``).  Its default of 25 Hz makes the three decentralised loops unstable
        together on this frame (the coupled mode near 64 Hz, which no diagonal element shows):
        the benchmark reports that, and compares the designs at 10 Hz, where both are stable.
    degradation
        Damage law of the nonlinear study (None: no nonlinear study).
    """

    frame_mass_kg: float = 30.0
    storey_stiffness: float = 1.0e6
    frame_damping: float = 0.02
    frame_damping_hz: tuple = (10.0, 40.0)
    numerical_mass_kg: float = 300.0
    numerical_damping: float = 0.02
    record: str = "elcentro"
    scale: float = 0.2
    duration_s: float | None = None
    rate_hz: float = 4096.0
    integrator: str = "rk4"
    seed: int = 0
    identification_s: float = 20.0
    shaping_hz: float = 10.0
    degradation: StiffnessDegradation | None = field(default_factory=StiffnessDegradation)

    def __post_init__(self) -> None:
        for name in ("frame_mass_kg", "storey_stiffness", "numerical_mass_kg", "scale", "rate_hz",
                     "identification_s", "shaping_hz"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        for name in ("frame_damping", "numerical_damping"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 <= v < 1):
                raise ValueError(f"{name} must be a damping ratio in [0, 1), got {v!r}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ValueError(f"duration_s must be positive seconds or None, got {self.duration_s!r}")

    @property
    def dt(self) -> float:
        return 1.0 / float(self.rate_hz)

    def frame(self) -> DegradingFrame:
        """The frame specimen (undamaged stiffness; damping fixed)."""
        from rths.structures.models import rayleigh_damping, shear_building_stiffness

        M = np.eye(3) * self.frame_mass_kg
        K = shear_building_stiffness([self.storey_stiffness] * 3)
        C = rayleigh_damping(M, K, self.frame_damping, freqs_hz=tuple(self.frame_damping_hz))
        return DegradingFrame(M, C, (self.storey_stiffness,) * 3)

    def partition(self):
        """Reference structure split at floors 0, 1, 2 into numerical part and frame."""
        from rths.structures.models import LinearStructure, modal_damping
        from rths.structures.partition import split

        sp = self.frame().specimen()
        Mr = sp.M + np.eye(3) * self.numerical_mass_kg
        Cr = modal_damping(Mr, sp.K, self.numerical_damping) + sp.C
        return split(LinearStructure(Mr, Cr, sp.K), [0, 1, 2], sp.M, sp.C, sp.K)

    def ground_acceleration(self) -> np.ndarray:
        """The scaled record at the loop rate (m/s^2), cut after ``duration_s``."""
        from rths.structures.ground_motion import load_record

        ag = load_record(self.record).scaled(self.scale).resampled(self.rate_hz).accel
        if self.duration_s is not None:
            ag = ag[: int(round(self.duration_s * self.rate_hz)) + 1]
        return np.asarray(ag, dtype=float)

    def transfer_system(self, degrading: bool = False):
        """The emulated actuators on the frame: linear, or with the degradation law."""
        from rths.emulator import BENCHMARK_PARAMS, LinearTransferSystem

        if degrading:
            return DegradingTransferSystem(self.frame(), self.degradation, [BENCHMARK_PARAMS] * 3, self.dt)
        return LinearTransferSystem([BENCHMARK_PARAMS] * 3, self.dt, self.frame().specimen())

    def setup(self, degrading: bool = False):
        """The emulated lab (benchmark converters, sensor noise, limits) around the actuators."""
        from rths.emulator.setup import benchmark_setup

        return benchmark_setup(transfer_system=self.transfer_system(degrading), dt=self.dt, seed=self.seed)

    def emulator_config(self) -> dict:
        """An ``rths emulator`` host configuration of the same lab: three nodes, one per floor."""
        sp = self.frame().specimen()
        return {"sample_rate": float(self.rate_hz), "samples_per_sync": 1, "seed": int(self.seed),
                "nodes": [{"node_id": i} for i in (1, 2, 3)],
                "specimen": {"M": sp.M.tolist(), "C": sp.C.tolist(), "K": sp.K.tolist()}}

    def to_dict(self) -> dict:
        d = asdict(self)
        d["frame_damping_hz"] = list(self.frame_damping_hz)
        return d


# ---------------------------------------------------------------------------------------------
# criteria
# ---------------------------------------------------------------------------------------------
def tracking_criteria(dt: float, xd: np.ndarray, xm: np.ndarray, sensor_error: np.ndarray | None) -> dict:
    """Per-actuator J1 (ms), J2, J2_true, J3 and J2_floor (%) of one run.

    ``J2_true`` is J2 of the true displacement ``x = x_m - e`` (``e`` the sensor error: noise and
    quantisation), what the specimen actually did; ``J2_floor`` is J2 of an ideal actuator seen
    through the same sensors (``nrms(e, x_d)``).
    """
    xd, xm = np.atleast_2d(xd), np.atleast_2d(xm)
    out = {k: [] for k in ("J1", "J2", "J2_true", "J3", "J2_floor")}
    for j in range(xd.shape[1]):
        d, m = xd[:, j], xm[:, j]
        out["J1"].append(tracking_delay(d, m, dt) * 1e3)
        out["J2"].append(nrms(m - d, d))
        out["J3"].append(peak_error(m - d, d))
        if sensor_error is not None:
            e = sensor_error[:, j]
            out["J2_true"].append(nrms(m - e - d, d))
            out["J2_floor"].append(nrms(e, d))
    if sensor_error is None:
        out["J2_true"] = out["J2_floor"] = None
    return out


def _evaluate(run, dt: float, x_reference: np.ndarray) -> dict:
    if run.void:
        return {"void": True, "void_reason": run.void_reason, "steps": int(run.steps)}
    crit = tracking_criteria(dt, run.xd, run.xm, run.sensor_error)
    xr = x_reference[: run.steps]
    crit["floor_nrms_vs_reference"] = [nrms(run.x_hybrid[:, i] - xr[:, i], xr[:, i]) for i in range(xr.shape[1])]
    crit["peak_force_N"] = np.max(np.abs(run.true_f if run.true_f is not None else run.fm), axis=0).tolist()
    crit["peak_displacement_mm"] = (np.max(np.abs(run.xd), axis=0) * 1e3).tolist()
    crit["void"] = False
    return crit


# ---------------------------------------------------------------------------------------------
# the benchmark
# ---------------------------------------------------------------------------------------------
def _design(model, dt: float, **options) -> dict:
    from rths.controllers.base import make_controller

    return {key: make_controller(name, dt, model=model, **options) for key, name in CONTROLLER_KEYS.items()}


def closed_loop_radius(controller, ts, dt: float) -> float | None:
    """Largest closed-loop pole magnitude of the controller's feedback on the true plant ``ts``.

    Below 1: the actuator loops are stable together.  The zero-order-hold plant and the
    feedback are closed with python-control (``u_fb = K (x_m - x_d)``, positive feedback
    from ``x_m``).
    """
    import control

    k = controller.feedback_statespace()
    if k is None:
        return None
    A, B, C, D = ts.continuous_state_space()
    n = ts.n_actuators
    plant = control.c2d(control.ss(A, B, C[:n], D[:n]), dt, "zoh")
    return float(np.max(np.abs(control.feedback(plant, k, sign=1).poles())))


def _run(test: MultiActuatorTest, controller, setup, ag: np.ndarray, part):
    """The hybrid simulation: the numerical floors integrated, the frame in the setup."""
    from rths.sites.loop.hybrid import run_hybrid
    from rths.sites.loop.local import LocalSite
    from rths.structures.integrators import make_integrator
    from rths.structures.substructure import IntegratedSubstructure

    num = part.numerical
    integ = make_integrator(test.integrator, num.M, num.C, num.K, test.dt)
    load = np.outer(ag, -part.reference.M @ np.ones(3))
    return run_hybrid(IntegratedSubstructure(integ, load, part.Gamma), LocalSite(controller, setup))


def run_multi_tracking(controller, setup, xd: np.ndarray, dt: float):
    """Prescribed trajectories (N, n) through several actuators (Phillips & Spencer 2011, §6.4).

    The hybrid loop with a :class:`~rths.structures.substructure.PrescribedTrajectory` in place
    of the structure; returns its :class:`~rths.sites.loop.hybrid.HybridResult`.
    """
    from rths.sites.loop.hybrid import run_hybrid
    from rths.sites.loop.local import LocalSite
    from rths.structures.substructure import PrescribedTrajectory

    return run_hybrid(PrescribedTrajectory(xd, dt), LocalSite(controller, setup))


def _model_vs_plant(model, ts, band=(0.5, 20.0)) -> dict:
    """How far the identified model is from the emulated plant (known here, unknown in a lab)."""
    import control

    A, B, C, D = ts.continuous_state_space()
    n = ts.n_actuators
    true = control.ss(A, B, C[:n], D[:n])
    f = np.linspace(band[0], band[1], 200)
    g_true = np.array([true(2j * np.pi * x) for x in f])
    err = np.abs(model.frequency_response(f) - g_true)
    return {"band_hz": list(band), "max_abs_error": float(err.max()),
            "max_abs_error_offdiagonal": float(err[:, ~np.eye(n, dtype=bool)].max()),
            "max_abs_coupling": float(np.abs(g_true[:, ~np.eye(n, dtype=bool)]).max())}


def run_multi_actuator_benchmark(test: MultiActuatorTest | None = None, *, model=None,
                                 hybrid: bool = True, nonlinear: bool = True, progress: Callable[[str], None] | None = None,
                                 records: dict | None = None) -> dict:
    """Run the multi-actuator benchmark (module notes) and return its JSON summary.

    Parameters
    ----------
    test : MultiActuatorTest, optional
        The test (default: the module's).
    model : MimoModel or path, optional
        A transfer-matrix model to design from (default: identify the emulated lab first).
    hybrid : bool
        Also run the hybrid simulation (numerical floors in the loop).
    nonlinear : bool
        Also run the degrading-specimen study (when ``test.degradation`` is set).
    progress : callable, optional
        Called with a short message as each phase starts.
    records : dict, optional
        Receives the runs and the identification for plots
        (``identification``, ``model``, ``reference``, and ``tracking`` / ``hybrid`` /
        ``nonlinear``: ``{key: RTHSResult}``).

    Returns
    -------
    dict
        ``{"test", "identification", "closed_loop_radius", "decentralised": {"J1", "J2",
        "J2_true", "J3", ... per actuator}, "mimo": {...}, "J2_true_reduction_percent": [...],
        "goal_met": bool, "hybrid": {"decentralised", "mimo", ...}, "nonlinear":
        {"decentralised", "mimo", ...}, "wall_s"}``: the top-level ``decentralised`` and
        ``mimo`` are the tracking test.
    """
    from rths.identification.mimo import MimoModel
    from rths.sites.lab.identification import identify_mimo
    from rths.structures.response import exact_response

    test = MultiActuatorTest() if test is None else test
    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    dt = test.dt
    part = test.partition()
    ag = test.ground_acceleration()
    out: dict = {"test": test.to_dict(), "controllers": dict(CONTROLLER_KEYS)}
    records = {} if records is None else records
    if model is None:
        say("identifying the transfer matrix (one actuator at a time)")
        ident = identify_mimo(test.setup(), dt=dt, duration_s=test.identification_s, seed=test.seed + 1)
        model = ident.model
        records["identification"] = ident
    elif not isinstance(model, MimoModel):
        model = MimoModel.load(model)
    out["identification"] = {
        "states": model.n_states, "band_hz": list(model.band_hz), "noise_rms_m": model.noise_rms.get("x"),
        "fit_rms_error_relative": model.meta.get("fit_rms_error_relative"),
        "model_vs_plant": _model_vs_plant(model, test.transfer_system())}
    records["model"] = model
    say("designing the controllers")
    ctrls = _design(model, dt, shaping_hz=test.shaping_hz)
    lab = test.transfer_system()
    out["closed_loop_radius"] = {key: closed_loop_radius(c, lab, dt) for key, c in ctrls.items()}
    out["closed_loop_radius_default_tuning"] = {
        key: closed_loop_radius(c, lab, dt) for key, c in _design(model, dt).items()}
    ref = part.reference
    x_ref = exact_response(ref.M, ref.C, ref.K, -ref.M @ np.ones(3), ag, dt)
    records["reference"] = x_ref
    records["tracking"], records["hybrid"] = {}, {}
    for key, ctrl in ctrls.items():
        say(f"tracking test of the reference floor displacements, {CONTROLLER_KEYS[key]}")
        run = run_multi_tracking(ctrl, test.setup(), x_ref, dt)
        records["tracking"][key] = run
        out[key] = _evaluate(run, dt, x_ref)
    out.update(_comparison(out["decentralised"], out["mimo"]))
    if hybrid:
        out["hybrid"] = {}
        for key, ctrl in ctrls.items():
            say(f"hybrid test, {CONTROLLER_KEYS[key]}")
            run = _run(test, ctrl, test.setup(), ag, part)
            records["hybrid"][key] = run
            out["hybrid"][key] = _evaluate(run, dt, x_ref)
        out["hybrid"].update(_comparison(out["hybrid"]["decentralised"], out["hybrid"]["mimo"]))
    if nonlinear and test.degradation is not None:
        out["nonlinear"] = _nonlinear(test, ctrls, x_ref, say, records)
    out["wall_s"] = time.perf_counter() - t0
    return out


def _comparison(dec: dict, mimo: dict) -> dict:
    if dec.get("void") or mimo.get("void") or dec.get("J2_true") is None:
        return {"J2_true_reduction_percent": None, "goal_met": False}
    red = [100.0 * (1.0 - m / d) for d, m in zip(dec["J2_true"], mimo["J2_true"])]
    return {"J2_true_reduction_percent": red,
            "goal_met": bool(all(m < d for d, m in zip(dec["J2_true"], mimo["J2_true"])))}


def _nonlinear(test: MultiActuatorTest, ctrls: dict, x_ref: np.ndarray, say, records) -> dict:
    """The tracking test again, with the frame softening by its cumulative drift (Phillips & Spencer 2011, §7.1)."""
    section: dict = {"degradation": asdict(test.degradation)}
    records["nonlinear"] = {}
    for key, ctrl in ctrls.items():
        say(f"tracking test with the degrading frame, {CONTROLLER_KEYS[key]}")
        setup = test.setup(degrading=True)
        run = run_multi_tracking(ctrl, setup, x_ref, test.dt)
        records["nonlinear"][key] = run
        res = _evaluate(run, test.dt, x_ref)
        res["final_stiffness_factor"] = setup.transfer_system.stiffness_factor.tolist()
        res["rediscretisations"] = int(setup.transfer_system.refreshes)
        section[key] = res
    section.update(_comparison(section["decentralised"], section["mimo"]))
    return section


# ---------------------------------------------------------------------------------------------
# the same test through the CAN wire
# ---------------------------------------------------------------------------------------------
def open_can_lab(test: MultiActuatorTest, url: str):
    """The three-node lab of ``test`` behind the CAN wire (an emulator host started for it).

    The one place this module opens a CAN setup (the call moves with ``open_can_setup``).
    """
    from rths.sites.lab.can_setup import open_can_setup

    return open_can_setup(url, config=test.emulator_config(), spawn_emulator=True)


def run_can_check(test: MultiActuatorTest, model, *, url: str = "virtual:multi-actuator",
                  duration_s: float = 1.0, controller: str = "mimo") -> dict:
    """Run the hybrid test for ``duration_s`` in process and over the CAN wire; compare.

    Both runs use the same controller design, the same record and the same sensor-noise seed
    (the emulator host builds its measurement chain as :func:`rths.emulator.setup.benchmark_setup`
    does), so they differ only by the wire: the TPDOs carry displacement in nanometres and
    force in millinewtons.
    """
    from rths.controllers.base import make_controller

    short = replace(test, duration_s=float(duration_s))
    part = short.partition()
    ag = short.ground_acceleration()
    name = CONTROLLER_KEYS[controller]
    opts = {"model": model, "shaping_hz": short.shaping_hz}
    local = _run(short, make_controller(name, short.dt, **opts), short.setup(), ag, part)
    t0 = time.perf_counter()
    with open_can_lab(short, url) as can_setup:
        wire = _run(short, make_controller(name, short.dt, **opts), can_setup, ag, part)
    wall = time.perf_counter() - t0
    n = min(local.steps, wire.steps)
    dxm = np.abs(local.xm[:n] - wire.xm[:n])
    return {"url": url, "controller": name, "steps": int(wire.steps), "void": bool(wire.void),
            "void_reason": wire.void_reason, "wall_s": wall,
            "max_abs_xm_difference_m": float(dxm.max()),
            "J2_can": tracking_criteria(short.dt, wire.xd, wire.xm, None)["J2"],
            "J2_in_process": tracking_criteria(short.dt, local.xd, local.xm, None)["J2"]}


# ---------------------------------------------------------------------------------------------
# test definitions (TOML) and the command line
# ---------------------------------------------------------------------------------------------
def from_definition(data: dict) -> MultiActuatorTest:
    """A :class:`MultiActuatorTest` from a test definition (``examples/multi_actuator.toml``).

    The field names follow :mod:`rths.config.definition` where the two overlap:
    ``[test] name, rate_hz, duration_s``; ``[structure] kind = "multi-actuator-frame",
    integrator, numerical_mass_kg, numerical_damping``; ``[record] name, scale``;
    ``[controller] name, options = {shaping_hz}`` (both designs always run: ``name`` says which
    one the definition is about); ``[identification] duration_s`` (per actuator);
    ``[experimental] seed, specimen = {kind = "frame", mass_kg, storey_stiffness, damping,
    damping_hz}, degradation = {kind, loss, drift_scale, start_s, end_s}``.  Unknown keys are
    errors that name the field.
    """
    def table(name: str) -> dict:
        value = data.get(name, {})
        if not isinstance(value, dict):
            raise ValueError(f"[{name}] must be a table")
        return dict(value)

    def take(section: dict, where: str, mapping: dict) -> dict:
        unknown = set(section) - set(mapping)
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}; known: {sorted(mapping)}")
        return {mapping[k]: v for k, v in section.items() if mapping[k] is not None}

    unknown = set(data) - {"test", "structure", "experimental", "controller", "record", "identification"}
    if unknown:
        raise ValueError(f"unknown table(s) {sorted(unknown)} in the multi-actuator test definition")
    kw: dict = {}
    kw |= take(table("test"), "[test]", {"name": None, "rate_hz": "rate_hz", "duration_s": "duration_s",
                                         "mode": None})
    structure = table("structure")
    if structure.pop("kind", "multi-actuator-frame") != "multi-actuator-frame":
        raise ValueError('[structure] kind must be "multi-actuator-frame" for the multi-actuator test')
    kw |= take(structure, "[structure]", {"integrator": "integrator", "numerical_mass_kg": "numerical_mass_kg",
                                          "numerical_damping": "numerical_damping"})
    exp = table("experimental")
    spec = dict(exp.pop("specimen", {}))
    if spec.pop("kind", "frame") != "frame":
        raise ValueError('[experimental] specimen.kind must be "frame" for the multi-actuator test')
    if "damping_hz" in spec:
        spec["damping_hz"] = tuple(spec["damping_hz"])
    kw |= take(spec, "[experimental] specimen", {"mass_kg": "frame_mass_kg", "storey_stiffness": "storey_stiffness",
                                                 "damping": "frame_damping", "damping_hz": "frame_damping_hz"})
    if "degradation" in exp:
        d = exp.pop("degradation")
        try:
            kw["degradation"] = None if d in (False, "none") else StiffnessDegradation(**d)
        except TypeError as exc:
            raise ValueError(f"[experimental] degradation: {exc}; known: "
                             f"{[f.name for f in fields(StiffnessDegradation)]}") from None
    kw |= take(exp, "[experimental]", {"seed": "seed"})
    kw |= take(table("record"), "[record]", {"name": "record", "scale": "scale"})
    kw |= take(table("identification"), "[identification]", {"duration_s": "identification_s"})
    ctrl = table("controller")
    name = ctrl.pop("name", CONTROLLER_KEYS["mimo"])
    if name not in CONTROLLER_KEYS.values():
        raise ValueError(f"[controller] name must be one of {sorted(CONTROLLER_KEYS.values())}, got {name!r}")
    take(ctrl, "[controller]", {"options": None})
    kw |= take(dict(ctrl.get("options", {})), "[controller] options", {"shaping_hz": "shaping_hz"})
    return MultiActuatorTest(**kw)


def add_arguments(parser) -> None:
    """Options of ``rths benchmark multi-actuator`` (the lead's CLI registers the subcommand)."""
    parser.add_argument("--definition", metavar="TOML", help="test definition (examples/multi_actuator.toml)")
    parser.add_argument("--record", help="ground motion: 'elcentro' or a file (overrides the definition)")
    parser.add_argument("--scale", type=float, help="ground-motion scale factor")
    parser.add_argument("--duration", type=float, metavar="S", help="cut the record after S seconds")
    parser.add_argument("--seed", type=int, help="sensor-noise seed")
    parser.add_argument("--model", metavar="FILE", help="MIMO model file (default: identify first)")
    parser.add_argument("--save-model", metavar="FILE", help="write the identified MIMO model")
    parser.add_argument("--no-nonlinear", action="store_true", help="skip the degrading-specimen study")
    parser.add_argument("--can", metavar="URL", help="also run a short check through the CAN wire (e.g. virtual:lab, udp:)")
    parser.add_argument("--json", metavar="FILE", help="write the results as JSON")
    parser.add_argument("--plot", metavar="PREFIX", help="write PREFIX_tracking.png, PREFIX_transfer.png, ...")


def run_cli(args) -> int:
    """``rths benchmark multi-actuator``: run, print the table, write JSON and plots."""
    import json
    import sys
    from pathlib import Path

    test = MultiActuatorTest()
    if args.definition:
        test = from_definition(read_toml_file(args.definition, "test definition"))
    over = {k: v for k, v in (("record", args.record), ("scale", args.scale), ("duration_s", args.duration),
                              ("seed", args.seed)) if v is not None}
    test = replace(test, **over)
    records: dict = {}
    result = run_multi_actuator_benchmark(test, model=args.model, nonlinear=not args.no_nonlinear,
                                          progress=lambda m: print(f"... {m}", file=sys.stderr),
                                          records=records)
    if args.save_model:
        records["model"].save(args.save_model)
    if args.can:
        result["can"] = run_can_check(test, records["model"], url=args.can)
    print(format_table(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    if args.plot:
        from rths.experiments.multi_actuator_plots import save_all

        save_all(args.plot, records, result)
    return 0


def format_table(result: dict) -> str:
    """Per-actuator criteria of both controllers as a text table."""
    lines = [f"{'test':<10}{'controller':<16}{'act':>4}{'J1 ms':>8}{'J2 %':>8}{'J2_true %':>11}{'J3 %':>8}"]
    for title, sec in (("tracking", result), ("hybrid", result.get("hybrid")),
                       ("degrading", result.get("nonlinear"))):
        if not sec:
            continue
        for key in CONTROLLER_KEYS:
            r = sec[key]
            if r.get("void"):
                lines.append(f"{title:<10}{key:<16}  VOID: {r.get('void_reason')}")
                continue
            for j in range(len(r["J2"])):
                lines.append(f"{title:<10}{key:<16}{j + 1:>4}{r['J1'][j]:8.2f}{r['J2'][j]:8.3f}"
                             f"{r['J2_true'][j]:11.3f}{r['J3'][j]:8.3f}")
        red = sec.get("J2_true_reduction_percent")
        if red:
            lines.append(f"{title:<10}J2_true reduction by MIMO: " + ", ".join(f"{v:.0f} %" for v in red)
                         + ("  (goal met)" if sec.get("goal_met") else "  (goal NOT met)"))
    return "\n".join(lines)
