"""The seed's MR damper experiments: force tracking, semi-active RTHS, control-structure interaction.

Phillips & Spencer (NSEL report 028, 2011) test a large-scale MR damper as the experimental
substructure of real-time hybrid simulations (ch. 4 and §6.7; the benchmark study of Phillips et
al. 2010).  Here the lab is emulated: a 252 kN servo-hydraulic actuator pushes a 200 kN-class MR
damper (:class:`~rths.emulator.damper_transfer_system.MRDamperTransferSystem`), whose current
driver is the experimental site's second device.

Three experiments, each a function returning plain data (and the histories for plots):

* :func:`run_force_tracking` (Phillips & Spencer 2011, §4.5): the actuator imposes a displacement history on the
  damper and the current command makes the damper force follow a desired force history;
  bang-bang clipping, the inverse damper model, and the inverse model with command shaping.
* :func:`run_building` / :func:`run_uncontrolled` (Phillips & Spencer 2011, §6.7): the RTHS of a three-storey
  building with the damper in its first storey.  The numerical substructure is the building, the
  experimental one the damper; the semi-active law of :mod:`rths.controllers.semiactive` runs in
  the numerical site, computes the current from the building's responses and the measured damper
  force, and sends it with the trial (``set_trial(..., aux=[i])``).  Uncontrolled (the building
  alone, numerical), passive-off, passive-on, clipped-optimal, clipped-optimal with command
  shaping; El Centro and Kobe.
* :func:`run_csi`: control-structure interaction.  The actuator's frequency response
  ``x_m / x_cmd`` at constant currents (it changes with the current: the damper is the actuator's
  load), and the tracking of ``model-based-fffb``, designed once from a model identified at one
  current, at every current.

:func:`run_mr_damper_benchmark` runs them all and returns the JSON of ``rths benchmark
mr-damper``; :func:`add_benchmark_parser` adds that command to an ``argparse`` parser.

The building (:func:`building`) is the three-storey shear building of Dyke, Spencer, Sain &
Carlson (1996), scaled to the 200 kN damper: masses times 500 (49.2 t per floor) and time times 5
(Dyke et al. ran El Centro five times faster on their 1/5-time-scale model; here the records run
at their own speed and the modes are 1.09, 3.16, 4.73 Hz), with 2 % modal damping in place of the
lab model's 0.3-0.6 %.  The damper's 150-200 kN is 10-14 % of the building's weight.

Every run goes through the hybrid loop :func:`rths.sites.loop.hybrid.run_hybrid`.  The semi-active
law rides with the numerical substructure (:class:`AuxiliarySubstructure`): it computes the
current set-point of step ``k`` together with trial ``k``, from the building's state at ``t_k``
and the damper force the building was advanced with (measured at ``t_k-1``), and the loop sends
it in the trial's ``aux``; the experimental site (:class:`MRDamperSite`) holds it over
``[t_k, t_k+1]`` like the actuator command.

References
----------
.. [1] B. M. Phillips and B. F. Spencer Jr., "Model-based servo-hydraulic control for real-time
   hybrid simulation", NSEL report 028, University of Illinois, 2011 (ch. 4, §6.7).
.. [2] B. M. Phillips, Y. Chae, Z. Jiang, B. F. Spencer Jr., J. M. Ricles, R. E. Christenson,
   S. J. Dyke and A. K. Agrawal, "Real-time hybrid simulation benchmark study with a large-scale
   MR damper", 5th World Conf. Struct. Control Monit., Tokyo, 2010.
.. [3] S. J. Dyke, B. F. Spencer Jr., M. K. Sain and J. D. Carlson, "Modeling and control of
   magnetorheological dampers for seismic response reduction", Smart Mater. Struct. 5, 565-575,
   1996.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rths.analysis.criteria import nrms, peak_error, tracking_delay
from rths.controllers.semiactive import (
    CommandShaping,
    InverseDamperForce,
    PassiveOff,
    PassiveOn,
    clip_current,
    design_clipped_optimal,
)
from rths.emulator.damper_transfer_system import LARGE_SCALE_ACTUATOR, MRDamperTransferSystem, large_scale_actuator
from rths.emulator.limits import Limits
from rths.emulator.mr_damper import LARGE_SCALE_DAMPER, LARGE_SCALE_DRIVER, CurrentDriver, MRDamper, MRDamperParams
from rths.emulator.sensors import BandLimitedNoise, Converter
from rths.emulator.setup import EmulatedSetup
from rths.sites.loop.local import LocalSite
from rths.structures.models import LinearStructure, shear_building
from rths.structures.substructure import IntegratedSubstructure, PrescribedTrajectory

__all__ = [
    "RATE_HZ", "STRATEGIES", "building", "damper_setup", "MRDamperSite", "SemiActiveResult",
    "run_semiactive_hybrid", "run_building", "run_uncontrolled", "identify_damper_actuator",
    "design_actuator_controller", "make_law", "run_force_tracking", "run_csi",
    "run_mr_damper_benchmark", "load_record_by_name", "add_benchmark_parser", "run_definition",
    "DAMPER_LIMITS", "run_numerical_reference", "force_tracking_trajectory", "FORCE_LAWS", "CSI_CURRENTS",
    "identify_damper_actuator_test", "normalised_peak_drift", "benchmark_command", "format_table",
    "damper_host_config", "open_damper_can_setup", "shaping_diagnostics", "weight_sweep",
    "numerical_model", "lab_setup", "lab_host_config", "driver_of", "strategy_of", "oil_column_study",
    "ideal_normalised_peak_drift",
]

#: Loop rate of the MR damper experiments (Hz).
RATE_HZ = 1024.0
#: The strategies of the building RTHS, in table order.
STRATEGIES = ("uncontrolled", "passive_off", "passive_on", "clipped_optimal", "clipped_optimal_shaped")
#: Limits of the large actuator: 300 mm stroke, 0.8 m/s, 250 kN (its capacity is 252 kN).
DAMPER_LIMITS = Limits(stroke=0.15, velocity=0.8, force=2.5e5)
#: Sensor noise of the large-scale setup (RMS at the loop rate): 0.05 mm, 150 N.
NOISE_RMS_X, NOISE_RMS_F = 5e-5, 150.0


# ---------------------------------------------------------------------------------------------
# the building and the lab
# ---------------------------------------------------------------------------------------------
def building(zeta: float = 0.02) -> LinearStructure:
    """The three-storey building of the semi-active RTHS (module notes).

    Dyke et al. (1996): floor masses 98.3 kg, storey stiffnesses 5.16, 6.84, 6.84 x 10^5 N/m;
    scaled by 500 in mass and 5 in time: 49.15 t, 10.32, 13.68, 13.68 MN/m.
    """
    mass_scale, time_scale = 500.0, 5.0
    masses = [98.3 * mass_scale] * 3
    stiffnesses = np.array([5.16e5, 6.84e5, 6.84e5]) * mass_scale / time_scale**2
    return shear_building(masses, stiffnesses, zeta)


def damper_setup(dt: float = 1.0 / RATE_HZ, seed=0, *, noise: bool = True, quantize: bool = True,
                 damper: MRDamperParams = LARGE_SCALE_DAMPER, driver: CurrentDriver = LARGE_SCALE_DRIVER,
                 substeps: int = 8, limits: Limits = DAMPER_LIMITS,
                 oil_column_factor: float = 1.0) -> EmulatedSetup:
    """The emulated large-scale setup: D/A, actuator + MR damper, sensor noise, A/D, limits.

    18-bit converters over +/-10 V: command and displacement 20 mm/V (+/-200 mm, LSB 1.5 um),
    force 30 kN/V (+/-300 kN, LSB 2.3 N); noise RMS 0.05 mm and 150 N; the limits of
    :data:`DAMPER_LIMITS`.  ``substeps`` sets the servo-controller's rate (8 x 1024 Hz);
    ``oil_column_factor`` stiffens the actuator's oil column
    (:func:`~rths.emulator.damper_transfer_system.large_scale_actuator`, the counterfactual of
    :func:`oil_column_study`).
    """
    actuator = LARGE_SCALE_ACTUATOR if oil_column_factor == 1.0 else large_scale_actuator(oil_column_factor)
    ts = MRDamperTransferSystem(actuator, damper, driver, dt, substeps=substeps)
    sx, sf = np.random.SeedSequence(seed).spawn(2)
    return EmulatedSetup(
        ts, dac=Converter(18, 10.0, 0.02), adc_x=Converter(18, 10.0, 0.02),
        adc_f=Converter(18, 10.0, 3.0e4), noise_x=BandLimitedNoise(NOISE_RMS_X, sx),
        noise_f=BandLimitedNoise(NOISE_RMS_F, sf), limits=limits, quantize=quantize, noise=noise)


class MRDamperSite(LocalSite):
    """The experimental site of the MR damper tests: actuator controller + setup, in this process.

    A :class:`~rths.sites.loop.local.LocalSite` (which hands each step's auxiliary command, the damper's
    current set-point, to the setup just before the step runs) that starts with the damper's
    current at zero and tells the coil current.  The setup is the emulated lab
    (:func:`damper_setup`) or a :class:`~rths.sites.lab.can_setup.CanSetup` with the damper's current
    driver on its bus (:func:`open_damper_can_setup`); a CAN link that goes silent or breaks its
    protocol during the run voids it, with the error (naming the node) as the reason.
    """

    def __init__(self, controller, setup) -> None:
        ts = getattr(setup, "transfer_system", None)
        self._emulated = callable(getattr(ts, "set_current_command", None))
        if not self._emulated and getattr(setup, "driver", None) is None:
            raise ValueError("setup has no damper current: an emulated setup whose transfer system has "
                             "set_current_command, or a CAN setup with a current driver node")
        self._lost: str | None = None
        self._last = (0.0, 0.0)
        super().__init__(controller, setup)

    def reset(self, period: float = 0.0) -> None:
        """Controller and setup at rest, the damper's current set-point at 0 (a CAN setup halts
        the driver, its fail-safe, while it resets)."""
        if self._emulated:
            self.setup.transfer_system.set_current_command(0.0)
        self._lost, self._last = None, (0.0, 0.0)
        super().reset(period)

    def get_daq(self, k: int, deadline: float = math.inf):
        from rths.errors import LinkSilentError, ProtocolError

        if self._lost is not None:
            return self._last
        try:
            self._last = super().get_daq(k, deadline)
        except (LinkSilentError, ProtocolError, TimeoutError) as exc:
            self._lost = f"void at step {k}: {exc}"
        return self._last

    @property
    def void(self) -> bool:
        return self._lost is not None or super().void

    @property
    def void_reason(self) -> str | None:
        return self._lost or super().void_reason

    @property
    def current(self) -> float:
        """The damper's coil current (A) at the end of the last step: the emulator's, or the
        actual current the driver node reported over CAN."""
        if self._emulated:
            return self.setup.transfer_system.current
        return self.setup.current


def damper_host_config(rate_hz: float = RATE_HZ, seed=0, *, noise: bool = True, quantize: bool = True,
                       driver: CurrentDriver = LARGE_SCALE_DRIVER, limits: Limits = DAMPER_LIMITS,
                       node_id: int = 1, driver_node: int = 2, substeps: int = 8):
    """The emulator host configuration of :func:`damper_setup`: the same lab behind CAN.

    ``plant = "mr_damper"`` (:class:`~rths.emulator.host.HostConfig`): one actuator node
    whose limits (0x2030) are ``limits`` and one current-driver node ``driver_node``; the host
    builds the measurement chain with :func:`damper_setup` from the same seed, so the CAN run and
    the in-process run see the same noise.
    """
    from rths.emulator.host import HostConfig

    return HostConfig.model_validate({
        "plant": "mr_damper", "sample_rate": float(rate_hz), "substeps": substeps, "seed": seed,
        "noise": bool(noise), "quantize": bool(quantize),
        "nodes": [{"node_id": node_id, "stroke": limits.stroke, "velocity": limits.velocity, "force": limits.force,
                   "noise_displacement": NOISE_RMS_X, "noise_force": NOISE_RMS_F}],
        "damper": {"node_id": driver_node, "time_constant": driver.time_constant,
                   "rated_current": driver.rated_current, "setpoint_range": driver.setpoint_range}})


def open_damper_can_setup(url: str, config=None, **kwargs):
    """A :class:`~rths.sites.lab.can_setup.CanSetup` of the MR damper lab on the bus ``url``.

    ``config`` is a host configuration (default :func:`damper_host_config`); the emulator host is
    started as :func:`rths.sites.lab.can_setup.open_can_setup` does (a thread for ``virtual:``, an
    ``rths emulator`` process otherwise); ``kwargs`` go to it.
    """
    from rths.sites.lab.can_setup import open_can_setup

    cfg = damper_host_config() if config is None else config
    return open_can_setup(url, config=cfg, **kwargs)


class IdealDamperSite:
    """An ideal actuator: the damper model moves exactly along the trials (no noise, no delay).

    An :class:`~rths.seams.ExperimentalSite` for the numerical reference of a test: at the end
    of step ``k`` the damper (:class:`~rths.emulator.mr_damper.MRDamper`) is at the trial of step
    ``k + 1`` (the hybrid loop sends it before executing step ``k``), with the current set-point
    of step ``k`` held over the step.
    """

    n_actuators = 1
    void = False
    void_reason = None
    late = False
    latency = float("nan")

    def __init__(self, damper: MRDamper) -> None:
        self.damper = damper
        self.reset()

    def reset(self, period: float = 0.0) -> None:  # noqa: ARG002 - no clock
        self.damper.set_current_command(0.0)
        self.damper.reset()
        self._trials: dict[int, tuple[float, float]] = {}
        self._aux: dict[int, float] = {}
        self._x = self._f = 0.0
        self.command = None

    def set_trial(self, k: int, xd, vd=None, ad=None, aux=None) -> None:  # noqa: ARG002 - the interface's signature
        self._trials[k] = (float(xd), 0.0 if vd is None else float(vd))
        if aux is not None:
            self._aux[k] = float(np.asarray(aux, dtype=float).reshape(-1)[0])

    def get_daq(self, k: int, deadline: float = math.inf):  # noqa: ARG002
        self._trials.pop(k, None)
        current = self._aux.pop(k, None)
        if current is not None:
            self.damper.set_current_command(current)
        nxt = self._trials.get(k + 1)
        if nxt is not None:
            self._x = nxt[0]
            self._f = self.damper.step(*nxt)
        self.command = self._x
        return self._x, self._f

    def truth(self):
        return self._x, self._f

    @property
    def current(self) -> float:
        return self.damper.current

    def close(self) -> None:
        """Nothing to release."""


# ---------------------------------------------------------------------------------------------
# the semi-active numerical site
# ---------------------------------------------------------------------------------------------
@dataclass
class SemiActiveResult:
    """One building run: histories (one row per step) and the figures of the table."""

    strategy: str
    dt: float
    x: np.ndarray                    # (N, 3) floor displacements relative to the ground
    accel: np.ndarray                # (N, 3) absolute floor accelerations
    xd: np.ndarray | None = None     # desired damper (actuator) displacement
    xm: np.ndarray | None = None     # measured actuator displacement
    x_true: np.ndarray | None = None  # true actuator displacement
    fm: np.ndarray | None = None     # measured damper force
    f_true: np.ndarray | None = None  # true damper force
    current_command: np.ndarray | None = None
    current: np.ndarray | None = None
    current_target: np.ndarray | None = None  # the law's target (before command shaping)
    desired_force: np.ndarray | None = None
    void: bool = False
    void_reason: str | None = None
    wall_s: float = 0.0
    metrics: dict = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.x.shape[0]) * self.dt

    @property
    def drift(self) -> np.ndarray:
        """(N, 3) storey drifts."""
        return np.diff(np.column_stack([np.zeros(self.x.shape[0]), self.x]), axis=1)


def _absolute_accelerations(structure: LinearStructure, gamma: np.ndarray):
    """``accel(x, v, f)``: absolute floor accelerations ``-M^-1 (K x + C v + gamma f)``."""
    Minv = np.linalg.inv(structure.M)
    mk, mc, mg = Minv @ structure.K, Minv @ structure.C, Minv @ gamma
    return lambda x, v, f: -(mk @ x + mc @ v + mg * f)


class AuxiliarySubstructure:
    """A numerical substructure whose trials carry a device command: ``aux = [command(k, sub, r)]``.

    Wraps a numerical substructure (:class:`~rths.seams.NumericalSubstructure`)
    and computes, with each trial, the auxiliary command the hybrid loop sends with it
    (:func:`rths.sites.loop.hybrid.run_hybrid` passes ``numerical.aux`` to ``set_trial``): here the MR
    damper's current set-point from a semi-active law.  ``command(k, numerical, r)`` gets the
    step, the wrapped substructure (at step ``k``) and the measured force ``r`` it was advanced
    with (0 at step 0); the commands are kept in :attr:`commands`.
    """

    def __init__(self, numerical, command: Callable) -> None:
        self.numerical = numerical
        self._command = command
        self.dt, self.n_steps, self.n_actuators = numerical.dt, numerical.n_steps, numerical.n_actuators
        self.aux = None
        self.commands: list[float] = []

    @property
    def response(self) -> np.ndarray:
        return self.numerical.response

    def _aux(self, k: int, r) -> None:
        i = float(self._command(k, self.numerical, r))
        self.commands.append(i)
        self.aux = np.array([i])

    def reset(self):
        trial = self.numerical.reset()
        self.commands = []
        self._aux(0, 0.0)
        return trial

    def step(self, k: int, r):
        trial = self.numerical.step(k, r)
        self._aux(k, r)
        return trial


class SemiActiveCommand:
    """The semi-active law in the numerical site: ``i = law.step(y, f)`` with the building's measurements.

    ``y`` = absolute floor accelerations and the damper displacement of the numerical building at
    the step (Dyke et al. 1996's sensors, :func:`~rths.controllers.semiactive.structure_measurements`),
    ``f`` the measured damper force the building was advanced with.  Records the accelerations,
    the law's target current and desired force per step.
    """

    def __init__(self, law, structure: LinearStructure, gamma: np.ndarray) -> None:
        self.law = law
        self._accel = _absolute_accelerations(structure, gamma)
        self._dof = int(np.flatnonzero(gamma)[0])
        self._y = np.zeros(gamma.size + 1)
        self.accel: list[np.ndarray] = []
        self.target: list[float] = []
        self.desired_force: list[float] = []

    def __call__(self, k: int, numerical, r) -> float:
        if k == 0:
            self.law.reset()
            self.accel, self.target, self.desired_force = [], [], []
        x = numerical.response
        a = self._accel(x, numerical.integrator.v, float(r))
        self._y[:-1], self._y[-1] = a, x[self._dof]
        i = self.law.step(self._y, float(r))
        self.accel.append(a)
        self.target.append(getattr(self.law, "target", i))
        self.desired_force.append(getattr(self.law, "desired_force", np.nan))
        return i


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


def _metrics(res: SemiActiveResult) -> dict:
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


# ---------------------------------------------------------------------------------------------
# records, identification, controllers, laws
# ---------------------------------------------------------------------------------------------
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


@functools.lru_cache(maxsize=8)
def identify_damper_actuator_test(dt: float = 1.0 / RATE_HZ, current: float = 0.0, seed: int = 4242,
                                  duration_s: float = 40.0, oil_column_factor: float = 1.0):
    """Identification test of actuator + damper at a constant ``current`` (Phillips & Spencer 2011, §6.2).

    Band-limited white noise of 1 mm RMS over 0.1-30 Hz through :func:`damper_setup` (with its
    sensor noise), a four-pole model fitted over 0.25-25 Hz.

    Returns
    -------
    rths.identification.siso.IdentificationResult
        The model and the measured frequency responses (cached per arguments).
    """
    from rths.sites.lab.identification import identify

    setup = damper_setup(dt, seed=seed, oil_column_factor=oil_column_factor)
    setup.transfer_system.set_current_command(current)
    result = identify(setup, dt=dt, signal_kind="blwn", amplitude=1e-3, band_hz=(0.1, 30.0),
                      duration_s=duration_s, orders=(0, 4), fit_band_hz=(0.25, 25.0), seed=seed)
    result.model.meta["current_A"] = current
    return result


def identify_damper_actuator(dt: float = 1.0 / RATE_HZ, current: float = 0.0, seed: int = 4242,
                             duration_s: float = 40.0, oil_column_factor: float = 1.0):
    """The model identified by :func:`identify_damper_actuator_test`: model-based controllers are
    designed from it, never from the emulator's parameters."""
    return identify_damper_actuator_test(dt, current, seed, duration_s, oil_column_factor).model


def design_actuator_controller(name: str = "model-based-fffb", dt: float = 1.0 / RATE_HZ, *,
                               model=None, current: float = 1.0, options: dict | None = None,
                               oil_column_factor: float = 1.0):
    """The actuator's outer-loop controller; model-based ones from :func:`identify_damper_actuator`
    (of the actuator with ``oil_column_factor``, as :func:`damper_setup`)."""
    from rths.controllers.base import design_controller

    return design_controller(name, dt, model=model, options=options,
                             identify=lambda step: identify_damper_actuator(
                                 step, current, oil_column_factor=oil_column_factor))


def make_law(strategy: str, dt: float, structure: LinearStructure | None = None, *,
             driver: CurrentDriver = LARGE_SCALE_DRIVER, lqg: dict | None = None):
    """The semi-active law of ``strategy`` (one of :data:`STRATEGIES` but ``uncontrolled``)."""
    i_max = driver.rated_current
    if strategy == "passive_off":
        return PassiveOff()
    if strategy == "passive_on":
        return PassiveOn(i_max)
    if strategy in ("clipped_optimal", "clipped_optimal_shaped"):
        s = structure if structure is not None else building()
        law = design_clipped_optimal(s.M, s.C, s.K, np.eye(s.ndof)[0], dt, i_max, **(lqg or {}))
        return CommandShaping(law, driver, dt) if strategy.endswith("shaped") else law
    raise ValueError(f"strategy {strategy!r}: choose one of {', '.join(STRATEGIES[1:])}")


def _building_substructure(s: LinearStructure, ag: np.ndarray, dt: float, integrator: str = "rk4",
                           **params) -> IntegratedSubstructure:
    """The building as the numerical substructure: ground acceleration ``ag`` at step ``dt``, the
    damper (the interface) at the first floor."""
    from rths.structures.integrators import make_integrator

    gamma = np.eye(s.ndof)[:, :1]
    load = np.outer(ag, -s.M @ np.ones(s.ndof))
    return IntegratedSubstructure(make_integrator(integrator, s.M, s.C, s.K, dt, **params), load, gamma)


def _uncontrolled_histories(s: LinearStructure, ag: np.ndarray, dt: float, integrator: str = "rk4",
                            **params) -> tuple[np.ndarray, np.ndarray]:
    """``(x, accel)``, each (N, ndof): floor displacements and absolute accelerations of the
    building without the damper."""
    num = _building_substructure(s, ag, dt, integrator, **params)
    accel = _absolute_accelerations(s, num.gamma[:, 0])
    n = num.n_steps
    xs, acc = np.zeros((n, s.ndof)), np.zeros((n, s.ndof))
    num.reset()
    for k in range(n):
        xs[k] = num.response
        acc[k] = accel(xs[k], num.integrator.v, 0.0)
        if k + 1 < n:
            num.step(k + 1, 0.0)
    return xs, acc


def run_uncontrolled(record, *, rate_hz: float = RATE_HZ, structure: LinearStructure | None = None,
                     integrator: str = "rk4") -> SemiActiveResult:
    """The building without the damper under ``record`` (scaled): a purely numerical simulation."""
    s = structure if structure is not None else building()
    dt = 1.0 / rate_hz
    t0 = time.perf_counter()
    xs, acc = _uncontrolled_histories(s, record.resampled(rate_hz).accel, dt, integrator)
    res = SemiActiveResult("uncontrolled", dt, xs, acc, wall_s=time.perf_counter() - t0)
    res.metrics = _metrics(res)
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
    num = _building_substructure(s, record.resampled(rate_hz).accel, dt, integrator)
    if controller is None:
        controller = design_actuator_controller("model-based-fffb", dt)
    site = MRDamperSite(controller, setup if setup is not None else damper_setup(dt, seed, driver=driver))
    res = run_semiactive_hybrid(num, site, law, s, strategy=strategy, progress=progress)
    res.metrics = _metrics(res)
    return res


# ---------------------------------------------------------------------------------------------
# the numerical reference: the same building and damper with an ideal actuator
# ---------------------------------------------------------------------------------------------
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
    num = _building_substructure(s, record.resampled(rate_hz).accel, dt, integrator)
    site = IdealDamperSite(MRDamper(damper, driver, dt, substeps=2))
    res = run_semiactive_hybrid(num, site, law, s, strategy=strategy)
    res.metrics = _metrics(res)
    return res


# ---------------------------------------------------------------------------------------------
# force tracking (Phillips & Spencer 2011, §4.5)
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# control-structure interaction
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# the benchmark
# ---------------------------------------------------------------------------------------------
def _record_entry(record, *, rate_hz, seed, controller, lqg, strategies, reference, histories, name,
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


def _goals(records: dict) -> dict:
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
        out["records"][name] = _record_entry(gm.scaled(scale), rate_hz=rate_hz, seed=seed, controller=ctrl,
                                             lqg=lqg, strategies=strategies, reference=reference,
                                             histories=histories, name=name, progress=progress)
    out["goals"] = _goals(out["records"])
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


# ---------------------------------------------------------------------------------------------
# the command line and the test definition
# ---------------------------------------------------------------------------------------------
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


def add_benchmark_parser(subparsers):
    """Add ``mr-damper`` to the ``rths benchmark`` sub-parsers; returns the parser.

    The handler is :func:`benchmark_command` (``set_defaults(func=...)``).
    """
    p = subparsers.add_parser(
        "mr-damper", help="MR damper: semi-active RTHS of a three-storey building, force tracking, CSI",
        description="RTHS of a three-storey building with a 200 kN MR damper at its first storey "
                    "(uncontrolled, passive-off, passive-on, clipped-optimal with and without command "
                    "shaping), the damper's force tracking, and the actuator's response across currents.")
    p.add_argument("--records", default="elcentro,kobe", help="comma-separated records (default elcentro,kobe)")
    p.add_argument("--record-dir", help="directory holding NAME.csv for each record (the benchmark's records)")
    p.add_argument("--scale", type=float, default=0.4, help="ground-motion scale factor (default 0.4)")
    p.add_argument("--rate", type=float, default=RATE_HZ, help=f"loop rate in Hz (default {RATE_HZ:g})")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    p.add_argument("--controller", default="model-based-fffb", help="actuator controller (default model-based-fffb)")
    p.add_argument("--q-drift", type=float, default=None, help="LQR weight on the storey drifts (default 1)")
    p.add_argument("--no-reference", action="store_true", help="skip the ideal-actuator reference runs")
    p.add_argument("--no-force-tracking", action="store_true", help="skip the force-tracking exercise")
    p.add_argument("--no-csi", action="store_true", help="skip the control-structure interaction runs")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--plot", metavar="PREFIX", help="write PREFIX_*.png figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=benchmark_command)
    return p


def _check_args(args) -> list[str]:
    from rths.controllers.base import available
    from rths.errors import UserError

    records = [r.strip() for r in args.records.split(",") if r.strip()]
    if not records:
        raise UserError(f"--records must name at least one record, got {args.records!r}")
    if not args.scale > 0:
        raise UserError(f"--scale must be positive, got {args.scale}")
    if not args.rate > 0:
        raise UserError(f"--rate must be a positive sample rate in Hz, got {args.rate}")
    if args.controller not in available():
        raise UserError(f"--controller {args.controller!r} is unknown; choose one of: {', '.join(available())}")
    if args.q_drift is not None and not args.q_drift > 0:
        raise UserError(f"--q-drift must be positive, got {args.q_drift}")
    if args.record_dir is not None and not Path(args.record_dir).is_dir():
        raise UserError(f"--record-dir {args.record_dir}: no such directory")
    for r in records:  # fail before the long runs
        try:
            load_record_by_name(r, args.record_dir)
        except ValueError as exc:
            raise UserError(str(exc)) from None
    return records


def benchmark_command(args) -> int:
    """``rths benchmark mr-damper``: print the table, write JSON and plots."""
    import json
    import sys

    records = _check_args(args)
    histories = {} if args.plot else None

    def progress(name, strategy, metrics):  # noqa: ARG001 - the caller's signature
        if not args.quiet:
            print(f"  {name} {strategy} done", file=sys.stderr, flush=True)

    result = run_mr_damper_benchmark(
        records, scale=args.scale, record_dir=args.record_dir, rate_hz=args.rate, seed=args.seed,
        controller=args.controller, lqg=None if args.q_drift is None else {"q_drift": args.q_drift},
        reference=not args.no_reference, force_tracking=not args.no_force_tracking, csi=not args.no_csi,
        histories=histories, progress=progress)
    print(format_table(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    if args.plot:
        from rths.experiments.mr_damper_plots import plot_all

        for path in plot_all(result, histories, args.plot):
            print(f"wrote {path}")
    return 0


_LAW_STRATEGY = {"passive-off": "passive_off", "passive-on": "passive_on",
                 "clipped-optimal": "clipped_optimal"}


# ---------------------------------------------------------------------------------------------
# the MR damper test through the distributed sites (``[test] sites = "distributed"``)
# ---------------------------------------------------------------------------------------------
#: What the MR damper lab allows: the 252 kN actuator's stroke, velocity and force.
LAB_STROKE_M, LAB_VELOCITY_MPS, LAB_FORCE_N = 0.15, 0.8, 2.52e5


def driver_of(defn) -> CurrentDriver:
    """The current driver a test definition describes (``[experimental.driver]``; its defaults
    are the large-scale damper's driver)."""
    d = defn.experimental.driver
    return CurrentDriver(time_constant=d.time_constant, rated_current=d.rated_current,
                         setpoint_range=d.setpoint_range)


def strategy_of(defn) -> str:
    """The strategy name of the definition's ``[semiactive]`` law (clipped-optimal by default)."""
    semi = defn.semiactive
    strategy = _LAW_STRATEGY[semi.law]
    return strategy + "_shaped" if semi.command_shaping else strategy


def numerical_model(defn):
    """The numerical site of the distributed MR damper test (``rths site numerical``).

    The building (:func:`building`) integrated at ``test.rate_hz``, the damper at its first storey;
    with every trial the semi-active law (:class:`SemiActiveCommand`, from the building's
    measurements and the measured damper force) gives the current set-point, which the hybrid loop
    sends with the trial as its auxiliary command (``aux``) over zenoh.  The criteria add the peak
    drifts and accelerations per storey, the uncontrolled building's peak drifts under the same
    motion, and the largest of the storeys' ratios to them (:func:`normalised_peak_drift`).

    Returns
    -------
    rths.sites.distributed.numerical.NumericalModel
    """
    from rths.sites.distributed.numerical import NumericalModel, integrator_spec, load_ground_motion

    ag = load_ground_motion(defn)
    dt = defn.dt
    s = building(defn.structure.damping or 0.02)
    name, params = integrator_spec(defn, s.M, s.C, s.K)
    num = _building_substructure(s, ag, dt, name, **params)
    strategy = strategy_of(defn)
    law = make_law(strategy, dt, s, driver=driver_of(defn), lqg={"q_drift": defn.semiactive.q_drift})
    command = SemiActiveCommand(law, s, num.gamma[:, 0])
    sub = AuxiliarySubstructure(num, command)
    # the uncontrolled building under the same motion: what the peak drifts are judged against
    x_free, _ = _uncontrolled_histories(s, ag, dt, name, **params)
    uncontrolled = np.max(np.abs(np.diff(x_free, axis=1, prepend=0.0)), axis=0)

    def building_criteria(run) -> dict:
        m = run.steps
        x = np.asarray(run.x_hybrid)[:m]
        drift = np.max(np.abs(np.diff(x, axis=1, prepend=0.0)), axis=0)
        accel = np.max(np.abs(np.array(command.accel[:m])), axis=0)
        return {"strategy": strategy, "peak_drift_m": drift.tolist(), "peak_accel_mps2": accel.tolist(),
                "uncontrolled_peak_drift_m": uncontrolled.tolist(),
                # the structural-control benchmarks' J1 (Ohtori et al. 2004), as normalised_peak_drift
                "normalised_peak_drift": float(np.max(drift / uncontrolled)),
                "mean_current_command_A": float(np.mean(np.abs(sub.commands[:m]))) if m else 0.0}

    return NumericalModel(sub, None, f"MR damper building (3 storeys), {strategy}, {name} at "
                          f"{defn.test.rate_hz:g} Hz, {ag.size} steps", extra_criteria=building_criteria)


def lab_setup(defn):
    """The emulated MR damper lab of a test definition (:func:`damper_setup` at its rates)."""
    ex = defn.experimental
    return damper_setup(defn.actuator_dt, ex.seed, noise=ex.noise, driver=driver_of(defn),
                        limits=Limits(ex.stroke_m, ex.velocity_mps, ex.force_N))


def lab_host_config(defn) -> dict:
    """The emulator host configuration of the MR damper lab behind CAN (:func:`damper_host_config`)."""
    ex = defn.experimental
    node = (ex.nodes or [1])[0]
    return damper_host_config(1.0 / defn.actuator_dt, ex.seed, noise=ex.noise, driver=driver_of(defn),
                              limits=Limits(ex.stroke_m, ex.velocity_mps, ex.force_N), node_id=node,
                              driver_node=ex.driver.node_id).model_dump()
#: the fields :func:`run_definition` reads, per section (those of ``rths run``'s schema,
#: :mod:`rths.config.definition`, plus the MR damper's)
DEFINITION_FIELDS = {
    "test": {"name", "mode", "rate_hz", "duration_s"},
    "structure": {"kind", "integrator", "damping"},
    "record": {"name", "scale", "units"},
    "controller": {"name", "options", "model"},
    "identification": {"duration_s", "current_A", "seed"},
    "experimental": {"setup", "seed", "noise", "specimen", "driver", "stroke_m", "velocity_mps", "force_N",
                     "bus", "emulator", "node_id"},
    "semiactive": {"law", "command_shaping", "q_drift"},
}


def _definition_sections(definition: dict) -> dict:
    from rths.errors import UserError

    unknown = set(definition) - set(DEFINITION_FIELDS)
    if unknown:
        raise UserError(f"test definition: unknown sections {sorted(unknown)}; known: {sorted(DEFINITION_FIELDS)}")
    for section, fields in definition.items():
        if not isinstance(fields, dict):
            raise UserError(f"test definition: [{section}] must be a table")
        bad = set(fields) - DEFINITION_FIELDS[section]
        if bad:
            raise UserError(f"[{section}] {sorted(bad)}: unknown field(s); known: {sorted(DEFINITION_FIELDS[section])} "
                            f"(see examples/mr_damper_building.toml)")
    return definition


def run_definition(definition, base_dir: str | Path | None = None) -> dict:
    """Run a test definition: ``examples/mr_damper_building.toml``, a dict or a path.

    The sections and fields of ``rths run``'s test definitions (:mod:`rths.config.definition`)
    where they apply, plus the damper's:

    - ``[test] name, mode ("lockstep"), rate_hz, duration_s``
    - ``[structure] kind = "mr-damper-building", integrator, damping``
    - ``[record] name (elcentro, or a .csv/.AT2 path relative to the file), scale, units``
    - ``[controller] name, options, model`` (model-based ones from an identified model)
    - ``[identification] duration_s, current_A, seed`` (the damper current it runs at)
    - ``[experimental] setup = "emulated" | "can", seed, noise, specimen = {kind = "mr_damper",
      params = "large-scale"}, driver = {time_constant, rated_current, setpoint_range, node_id},
      stroke_m, velocity_mps, force_N``; with ``setup = "can"`` also ``bus`` (default ``"udp:"``,
      a private group per run), ``emulator`` (default true: start ``rths emulator`` with
      :func:`damper_host_config`; false: the nodes are on the bus already) and ``node_id`` (the
      actuator's, default 1; the driver's is ``driver.node_id``, default 2)
    - ``[semiactive] law (passive-off, passive-on, clipped-optimal), command_shaping, q_drift``

    Returns
    -------
    dict
        ``{"test", "strategy", "record", "metrics"}``.
    """
    import tomllib

    from rths.errors import UserError
    from rths.structures.ground_motion import GroundMotion, load_record

    if not isinstance(definition, dict):
        path = Path(definition)
        try:
            definition = tomllib.loads(path.read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise UserError(f"test definition {path}: {exc}") from None
        base_dir = path.resolve().parent if base_dir is None else base_dir
    d = _definition_sections(definition)
    test, structure, exp = d.get("test", {}), d.get("structure", {}), d.get("experimental", {})
    if test.get("mode", "lockstep") != "lockstep":
        raise UserError("[test] mode: the MR damper test runs in process in lockstep here; give mode = \"lockstep\"")
    if structure.get("kind", "mr-damper-building") != "mr-damper-building":
        raise UserError(f"[structure] kind {structure.get('kind')!r}: give kind = \"mr-damper-building\"")
    kind = exp.get("setup", "emulated")
    if kind not in ("emulated", "can"):
        raise UserError(f'[experimental] setup {kind!r}: give setup = "emulated" (in process) or "can" '
                        "(the actuator and current-driver nodes behind a CAN bus)")
    specimen = exp.get("specimen", {"kind": "mr_damper"})
    if specimen.get("kind") != "mr_damper" or specimen.get("params", "large-scale") != "large-scale":
        raise UserError('[experimental] specimen: give {kind = "mr_damper", params = "large-scale"}')
    rate = float(test.get("rate_hz", RATE_HZ))
    drv = dict(exp.get("driver", {}))
    driver_node = int(drv.pop("node_id", 2))
    try:
        driver = CurrentDriver(**{k: float(v) for k, v in drv.items()}) if drv else LARGE_SCALE_DRIVER
    except TypeError:
        raise UserError(f"[experimental.driver] fields are time_constant, rated_current, setpoint_range; "
                        f"got {sorted(drv)}") from None
    semi = d.get("semiactive", {})
    law = semi.get("law", "clipped-optimal")
    if law not in _LAW_STRATEGY:
        raise UserError(f"[semiactive] law {law!r}: choose one of {', '.join(_LAW_STRATEGY)}")
    strategy = _LAW_STRATEGY[law]
    if semi.get("command_shaping", False):
        if strategy != "clipped_optimal":
            raise UserError('[semiactive] command_shaping applies to law = "clipped-optimal" only')
        strategy = "clipped_optimal_shaped"
    lqg = {"q_drift": float(semi["q_drift"])} if "q_drift" in semi else None
    rec = d.get("record", {})
    name = str(rec.get("name", "elcentro"))
    if Path(name).suffix and base_dir is not None and not Path(name).is_absolute():
        name = str(Path(base_dir) / name)
    gm = (load_record(name, rec.get("units")) if Path(name).suffix else load_record_by_name(name))
    gm = gm.scaled(float(rec.get("scale", 0.4)))
    if "duration_s" in test:
        n = max(2, int(round(float(test["duration_s"]) / gm.dt)))
        gm = GroundMotion(gm.dt, gm.accel[:n], gm.name, gm.source, gm.scale)
    ident = d.get("identification", {})
    ctrl_def = d.get("controller", {})
    model = ctrl_def.get("model")
    if model is None and ctrl_def.get("name", "model-based-fffb") != "none":
        model = identify_damper_actuator(1.0 / rate, float(ident.get("current_A", 1.0)),
                                         int(ident.get("seed", 4242)), float(ident.get("duration_s", 40.0)))
    elif model is not None and base_dir is not None and not Path(model).is_absolute():
        model = str(Path(base_dir) / model)
    ctrl = design_actuator_controller(ctrl_def.get("name", "model-based-fffb"), 1.0 / rate, model=model,
                                      options=ctrl_def.get("options"))
    limits = Limits(stroke=float(exp.get("stroke_m", DAMPER_LIMITS.stroke)),
                    velocity=float(exp.get("velocity_mps", DAMPER_LIMITS.velocity)),
                    force=float(exp.get("force_N", DAMPER_LIMITS.force)))
    seed, noise = int(exp.get("seed", 0)), bool(exp.get("noise", True))
    if kind == "can":
        setup = _can_setup(exp, rate, seed, noise, driver, limits, driver_node)
    else:
        setup = damper_setup(1.0 / rate, seed, noise=noise, driver=driver, limits=limits)
    try:
        res = run_building(gm, strategy, rate_hz=rate, controller=ctrl, setup=setup, driver=driver, lqg=lqg,
                           structure=building(float(structure.get("damping", 0.02))),
                           integrator=str(structure.get("integrator", "rk4")))
    finally:
        if kind == "can":
            setup.close()
    out = {"test": test.get("name", ""), "strategy": strategy, "record": rec.get("name", "elcentro"),
           "setup": kind, "metrics": res.metrics}
    if kind == "can":
        out["bus"] = setup.master.bus.channel_info
    return out


def _can_setup(exp: dict, rate: float, seed: int, noise: bool, driver: CurrentDriver, limits: Limits,
               driver_node: int):
    """The CAN setup of ``[experimental] setup = "can"``: actuator and driver nodes on ``bus``."""
    import random

    from rths.bus.can import parse_bus_url
    from rths.errors import UserError

    bus = str(exp.get("bus", "udp:"))
    try:
        parse_bus_url(bus)
    except ValueError as exc:
        raise UserError(f"[experimental] bus: {exc}") from None
    if bus == "udp:":   # the default group is shared by every run on the host: this run gets its own
        bus = f"udp:ff11::{random.randrange(0x100, 0xFFFF):x}@{random.randrange(40000, 60000)}"
    try:
        cfg = damper_host_config(rate, seed, noise=noise, driver=driver, limits=limits,
                                 node_id=int(exp.get("node_id", 1)), driver_node=driver_node)
    except ValueError as exc:
        raise UserError(f"[experimental]: {exc}") from None
    spawn = bool(exp.get("emulator", True))
    return open_damper_can_setup(bus, cfg, spawn_emulator=spawn, replica=True)
