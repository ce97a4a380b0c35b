"""The MR damper lab: its experimental sites, its CAN setup, the actuator's identification and control,
and the plug-in that serves the test to the distributed sites.

:class:`MRDamperSite` is the experimental site (actuator controller + the emulated large-scale
setup, :func:`rths.emulator.damper_transfer_system.damper_setup`, or a CAN setup with the damper's
current driver on its bus, :func:`open_damper_can_setup`); :class:`IdealDamperSite` the ideal
actuator of the numerical reference.  :data:`SITES` is what ``[structure] kind =
"mr-damper-building"`` gives the distributed sites through :mod:`rths.config.registry`.

References
----------
.. [1] B. M. Phillips and B. F. Spencer Jr., "Model-based servo-hydraulic control for real-time
   hybrid simulation", NSEL report 028, University of Illinois, 2011 (ch. 4, §6.2, §6.7).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from rths.analysis.energy import DISSIPATIVE_THRESHOLD
from rths.config.definition import DriverSection, SemiActiveSection
from rths.config.registry import SitesPlugin
from rths.emulator.damper_transfer_system import (
    DAMPER_LIMITS,
    NOISE_RMS_F,
    NOISE_RMS_X,
    MRDamperTransferSystem,
    damper_setup,
)
from rths.emulator.limits import Limits
from rths.emulator.mr_damper import LARGE_SCALE_DRIVER, CurrentDriver, MRDamper
from rths.emulator.setup import EmulatedSetup
from rths.experiments.mr_damper.model import (
    RATE_HZ,
    AuxiliarySubstructure,
    SemiActiveCommand,
    building,
    building_substructure,
    make_law,
    uncontrolled_histories,
)
from rths.sites.lab.can_setup import CanSetup
from rths.sites.loop.local import LocalSite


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
        self._emulated = isinstance(setup, EmulatedSetup) and isinstance(setup.transfer_system, MRDamperTransferSystem)
        if not self._emulated and not (isinstance(setup, CanSetup) and setup.driver is not None):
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

LAW_STRATEGY = {"passive-off": "passive_off", "passive-on": "passive_on",
                 "clipped-optimal": "clipped_optimal"}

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
    strategy = LAW_STRATEGY[semi.law]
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
    num = building_substructure(s, ag, dt, name, **params)
    strategy = strategy_of(defn)
    law = make_law(strategy, dt, s, driver=driver_of(defn), lqg={"q_drift": defn.semiactive.q_drift})
    command = SemiActiveCommand(law, s, num.gamma[:, 0])
    sub = AuxiliarySubstructure(num, command)
    # the uncontrolled building under the same motion: what the peak drifts are judged against
    x_free, _ = uncontrolled_histories(s, ag, dt, name, **params)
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
                          f"{defn.rate_hz:g} Hz, {ag.size} steps", extra_criteria=building_criteria)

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


def partition(defn):
    """The building and its actuator map (the damper in the first storey), for the link check."""
    s = building(defn.structure.damping or 0.02)
    return s, np.eye(s.ndof)[:, :1]


#: the MR damper test (``[structure] kind = "mr-damper-building"``) for the distributed sites
def check_definition(defn) -> None:
    """The damper test's defaults, written out in the definition (``dump_toml`` shows what runs):
    1 A for the identification, the clipped-optimal law, the large-scale current driver, and a
    dissipative specimen's energy threshold (:data:`rths.analysis.energy.DISSIPATIVE_THRESHOLD`)."""
    if defn.identification.current_A is None:
        defn.identification.current_A = 1.0
    if defn.semiactive is None:
        defn.semiactive = SemiActiveSection()
    if defn.experimental.driver is None:
        defn.experimental.driver = DriverSection()
    if "energy_threshold" not in defn.safety.model_fields_set:
        defn.safety.energy_threshold = DISSIPATIVE_THRESHOLD


SITES = SitesPlugin(numerical=numerical_model, lab_setup=lab_setup, host_config=lab_host_config, partition=partition,
                    lab_limits=(LAB_STROKE_M, LAB_VELOCITY_MPS, LAB_FORCE_N), specimen="mr_damper",
                    check=check_definition,
                    extras=frozenset({"structure.damping", "semiactive", "identification.current_A"}))
