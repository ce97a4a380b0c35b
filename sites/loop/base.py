"""The experimental-site seam: what the hybrid loop needs of wherever the actuators are.

This follows OpenFresco's experimental-site layer (Schellenberg, Mahin & Fenves 2009): the loop
hands the site a *trial* (``set_trial``: where the actuator DOFs must go at step ``k``) and asks
for the *daq* (``get_daq``: the measured displacement and force at the end of step ``k``).  What
sits behind the seam does not change the loop:

- :class:`~rths.sites.loop.local.LocalSite`: a controller and an experimental setup in this process
  (an emulated setup, or a :class:`~rths.sites.lab.can_setup.CanSetup` whose nodes sit behind the
  CAN wire);
- :class:`~rths.sites.distributed.shadow.ShadowSite`: the numerical site's stand-in for a remote
  experimental site, reached over zenoh; :class:`~rths.sites.distributed.actor.ActorSite` serves a
  ``LocalSite`` to it.

Timing (that of the benchmark's Simulink model, so J1 compares with the paper): the trial of step
``k`` and the measurement read at the end of step ``k - 1`` give the command of step ``k``; the
command is held over ``[t_k, t_k+1]``; ``get_daq(k)`` returns the measurement at ``t_k+1``.  A
site may receive ``set_trial(k + 1)`` before ``get_daq(k)`` (the loop sends the next trial as
soon as it is computed, so a remote site has it early).

References
----------
.. [1] A. Schellenberg, S. Mahin and G. Fenves, "Advanced implementation of hybrid simulation",
   PEER report 2009/104, 2009.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

__all__ = ["ExperimentalSite", "ExperimentalSetup", "NO_DEADLINE"]

#: ``get_daq`` deadline meaning "wait as long as the link allows" (lockstep)
NO_DEADLINE = math.inf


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

    def reset(self) -> None:
        """Actuators at rest, controller and history cleared, ready for step 0."""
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
