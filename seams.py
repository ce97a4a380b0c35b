"""rths.seams: the typed seams between the layers, in one low-level module every package may import.

The hybrid loop drives two things it knows only through these protocols (OpenFresco's layering,
Schellenberg, Mahin & Fenves 2009: element -> site -> setup -> control)::

    ``NumericalSubstructure``  what computes where the interface must go: a structure's model, its
                               integrator and its loading, seen from the interface
    ``ExperimentalSite``       wherever the actuators are: ``set_trial(k, ...)`` then ``get_daq(k)``;
                               in this process, behind the CAN wire, or across a zenoh link
    ``ExperimentalSetup``      the setup behind a local site: D/A, physics (or a CAN wire), sensors, A/D
    ``StepController``         the outer-loop controller as a site drives it
    ``LabSite``                the experimental site a lab serves to a remote numerical site: a site
                               with its controller and setup, the auxiliary command in force and
                               ``bridge`` for ticks it lost (a ``LocalSite``)
    ``SupervisedSite``         a lab site behind the site-level interlocks (a ``SafetySupervisor``)

Timing (that of the benchmark's Simulink model, so J1 compares with the paper): the trial of step
``k`` and the measurement read at the end of step ``k - 1`` give the command of step ``k``; the
command is held over ``[t_k, t_k+1]``; ``get_daq(k)`` returns the measurement at ``t_k+1``.  A
site may receive ``set_trial(k + 1)`` before ``get_daq(k)`` (the loop sends the next trial as
soon as it is computed, so a remote site has it early).  Floats for one actuator, 1-D arrays
for several.

Implementations: :class:`~rths.structures.substructure.IntegratedSubstructure` and
:class:`~rths.structures.substructure.PrescribedTrajectory` (numerical);
:class:`~rths.sites.loop.local.LocalSite`, :class:`~rths.sites.distributed.shadow.ShadowSite`,
:class:`~rths.sites.lab.safety.SafetySupervisor` (sites); :class:`~rths.emulator.setup.EmulatedSetup`,
:class:`~rths.sites.lab.can_setup.CanSetup` (setups).

References
----------
.. [1] A. Schellenberg, S. Mahin and G. Fenves, "Advanced implementation of hybrid simulation",
   PEER report 2009/104, 2009.
.. [2] M. Nakashima, H. Kato and E. Takaoka, "Development of real-time pseudo dynamic testing",
   Earthquake Eng. Struct. Dyn. 21(1), 79-92, 1992.
"""

from __future__ import annotations

import math
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Trial", "NumericalSubstructure", "ExperimentalSite", "ExperimentalSetup", "StepController", "LabSite",
           "SupervisedSite", "NO_DEADLINE"]

#: ``get_daq`` deadline meaning "wait as long as the link allows" (lockstep)
NO_DEADLINE = math.inf

#: desired displacement, velocity and acceleration of the actuator DOFs (floats or 1-D arrays)
Trial = tuple[Any, Any, Any]


@runtime_checkable
class NumericalSubstructure(Protocol):
    """What the hybrid loop needs of a numerical substructure.

    Attributes
    ----------
    dt : float
        Step (s).
    n_steps : int
        Steps of the whole test (the length of the loading).
    n_actuators : int
        Actuator DOFs at the interface.
    response : ndarray
        Current displacement of the recorded DOFs (after :meth:`reset` or :meth:`step`); a fresh
        array each step, so the loop may keep it without copying.
    aux : ndarray or None
        Auxiliary commands computed with the current trial for devices at the experimental site
        besides the actuators (e.g. a semi-active damper's current, Dyke et al. 1996); None when
        there are none.  The loop passes them to ``ExperimentalSite.set_trial(..., aux=)``.
    """

    dt: float
    n_steps: int
    n_actuators: int
    aux: np.ndarray | None

    def reset(self) -> Trial:
        """Rest at step 0; return the trial ``(xd, vd, ad)`` of step 0."""
        ...

    def step(self, k: int, r) -> Trial:
        """Advance to step ``k`` with the measured restoring force ``r``; return trial ``k``."""
        ...

    @property
    def response(self) -> np.ndarray:
        ...


@runtime_checkable
class ExperimentalSite(Protocol):
    """An experimental site in the hybrid loop.

    Attributes
    ----------
    n_actuators : int
        Actuator DOFs.
    void : bool
        True once the site stopped the test (a device limit, a fault, a rejected target); the
        loop ends there.
    void_reason : str or None
        Why, with the step.
    command
        The actuator command of the last executed step (*ctrl*), for the record; None before the
        first.
    """

    n_actuators: int
    void: bool
    void_reason: str | None

    def reset(self, period: float = 0.0) -> None:
        """Actuators at rest, controller and history cleared, ready for step 0; ``period`` > 0
        announces a real-time run at that step period (0: lockstep)."""
        ...

    def set_trial(self, k: int, xd, vd=None, ad=None, aux=None) -> None:
        """The target of step ``k``: desired displacement, velocity, acceleration.

        ``aux`` carries auxiliary commands the numerical site computes for devices at the
        experimental site besides the actuators (a 1-D float array, e.g. a semi-active damper's
        current command); None when there are none.
        """
        ...

    def get_daq(self, k: int, deadline: float = NO_DEADLINE):
        """Execute step ``k`` if not yet done; return the measured ``(xm, fm)`` at its end.

        ``deadline`` (``time.monotonic()`` seconds) bounds the wait for a remote or real-time
        site; a site that cannot answer by then raises ``TimeoutError`` or
        :class:`rths.errors.LinkSilentError`.
        """
        ...

    def truth(self):
        """Noise-free ``(x, f)`` at the end of the last executed step, or None where unknown.

        Known for an emulated setup (and an emulator the site started); unknown for real devices.
        """
        ...

    @property
    def command(self):
        ...

    @property
    def late(self) -> bool:
        """True when the last measurement did not arrive complete by its deadline (real time)."""
        ...

    @property
    def latency(self) -> float:
        """Seconds from the last step's trigger to its complete measurement; nan if not measured."""
        ...

    def close(self) -> None:
        """Release the site (actuators to HOLD, processes stopped, links closed)."""
        ...


@runtime_checkable
class ExperimentalSetup(Protocol):
    """The setup layer behind a :class:`~rths.sites.loop.local.LocalSite` (OpenFresco's *setup*).

    One step in two halves: ``command(ctrl)`` (the actuator command of the coming step) and
    ``measure(deadline)`` (run the step; the measured ``(xm, fm)`` at its end); ``step(ctrl)`` is
    both at once.  :class:`rths.emulator.setup.EmulatedSetup` runs the physics in this process;
    :class:`rths.sites.lab.can_setup.CanSetup` sends an RPDO, then SYNC, and reads the TPDOs.
    ``measure(None)`` waits as long as lockstep needs; a finite deadline (``time.monotonic()``)
    returns the newest values by then and sets ``late`` if they are incomplete.
    """

    n_actuators: int
    void: bool
    void_reason: str | None
    late: bool
    #: True when command and measurement cross a wire (the command must leave before the trigger)
    split_step: bool

    def reset(self, period: float = 0.0) -> None:
        """At rest; ``period`` > 0 announces a real-time run at that step period."""
        ...

    def command(self, ctrl) -> None:
        ...

    def measure(self, deadline: float | None = None):
        ...

    def step(self, ctrl):
        ...

    def auxiliary(self, aux) -> None:
        """Auxiliary commands (a 1-D array) for the coming step, to the setup's other devices."""
        ...

    def truth(self):
        """Noise-free ``(x, f)`` at the end of the last step, or None where the setup cannot know."""
        ...

    def hold(self) -> str:
        """Soft abort: the actuators to HOLD; returns the device state they reached."""
        ...

    def ideal_sensor_error(self, xd):
        """The sensor error an ideal actuator (``x = x_d``) would read through this measurement
        chain (for ``J2_floor``), or None where the chain is unknown (real devices)."""
        ...

    @property
    def latency(self) -> float:
        ...

    def close(self) -> None:
        ...


@runtime_checkable
class StepController(Protocol):
    """The outer-loop controller as a site drives it (:class:`rths.controllers.base.Controller`).

    ``step(xd, xm, fm[, vd, ad])`` once per sample returns the command (*ctrl*); ``vd`` and ``ad``
    are passed only when ``uses_trial_derivatives``; ``internals()`` is what it holds after the
    step, for the record.
    """

    uses_trial_derivatives: bool

    def reset(self) -> None:
        ...

    def step(self, xd, xm, fm, vd=None, ad=None):
        ...

    def internals(self) -> dict:
        ...


@runtime_checkable
class LabSite(ExperimentalSite, Protocol):
    """An experimental site with its controller and setup in this process, as a lab serves it.

    :class:`~rths.sites.distributed.actor.ActorSite` serves one to a remote numerical site; it is
    a :class:`~rths.sites.loop.local.LocalSite`, or a :class:`SupervisedSite` around one.

    Attributes
    ----------
    controller : StepController
    setup : ExperimentalSetup
    auxiliary
        The auxiliary command in force at the last executed step (a damper's current set-point),
        None before any.
    """

    controller: StepController
    setup: ExperimentalSetup

    @property
    def auxiliary(self):
        ...

    def bridge(self, targets) -> None:
        """Step the controller through ``(xd, vd, ad)`` targets of ticks the lab lost (the
        commands are discarded), so its memory of the target stays continuous."""
        ...


@runtime_checkable
class SupervisedSite(LabSite, Protocol):
    """A lab site behind the site-level interlocks (:class:`~rths.sites.lab.safety.SafetySupervisor`).

    Attributes
    ----------
    local : LabSite
        The site it guards.
    tripped : bool
        An interlock stopped the test; ``trip_kind`` (``"target"``, ``"force"``, ``"energy"``)
        says which, ``void_reason`` why.
    energy
        The online stability indicator (:class:`rths.analysis.energy.EnergyIndicator`), or None.
    watchdog_ms : int
        The device watchdog armed for the test (0: off); ``watchdog_armed`` whether the devices
        took it.
    """

    local: LabSite
    tripped: bool
    trip_kind: str | None
    energy: object | None
    watchdog_ms: int
    watchdog_armed: bool
