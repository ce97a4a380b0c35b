"""``LocalSite``: an experimental site in this process, a controller in front of a setup.

OpenFresco's *local experimental site* (Schellenberg, Mahin & Fenves 2009): the outer-loop
controller (:mod:`rths.controllers`) turns each trial into an actuator command, and the setup
executes it: an :class:`~rths.emulator.setup.EmulatedSetup` (D/A, physics, sensors, A/D) in this
process, or a :class:`~rths.sites.lab.can_setup.CanSetup` whose nodes sit behind the CAN wire.

A setup whose step is split across a wire (``split_step``: a CAN setup) gets the command of step
``k + 1`` as soon as its inputs exist, right after the measurement of step ``k`` (when the trial
of ``k + 1`` is already in, as the hybrid loop arranges): in real time the RPDO set-point is then
on the wire before the tick, and only SYNC goes at the tick.
The controller sees the same inputs in the same order either way, so results do not depend
on the setup.
"""

from __future__ import annotations

import numpy as np

from rths.controllers.base import Controller
from rths.seams import NO_DEADLINE, ExperimentalSetup

__all__ = ["LocalSite"]


class LocalSite:
    """A controller and an experimental setup in this process.

    Parameters
    ----------
    controller : rths.controllers.base.Controller
        Reset with the site.
    setup : rths.seams.ExperimentalSetup
        An emulated setup or a CAN setup.
    """

    def __init__(self, controller: Controller, setup: ExperimentalSetup) -> None:
        self.controller = controller
        self.setup = setup
        self.n_actuators = int(setup.n_actuators)
        self._wants = bool(controller.uses_trial_derivatives)
        self._split = bool(setup.split_step)
        self.truth = setup.truth  # one call per step instead of two (the loop asks every step)
        self.reset()

    # ------------------------------------------------------------------ ExperimentalSite
    @property
    def void(self) -> bool:
        return bool(self.setup.void)

    @property
    def void_reason(self) -> str | None:
        return self.setup.void_reason

    @property
    def late(self) -> bool:
        """True when the last measurement did not arrive complete by its deadline."""
        return self.setup.late

    @property
    def latency(self) -> float:
        """Seconds from the step's trigger (SYNC) to its last measurement; nan where not measured."""
        return self.setup.latency

    @property
    def command(self):
        """The command of the last executed step."""
        return self._executed

    @property
    def auxiliary(self):
        """The auxiliary command in force at the last executed step (an MR damper's current
        set-point, A): the last one handed to the setup, which its devices keep; None before any."""
        return self._aux_now

    def reset(self, period: float = 0.0) -> None:
        """Controller and setup at rest; ``period`` > 0 announces a real-time run to the setup."""
        self.controller.reset()
        self.setup.reset(period)
        zero = 0.0 if self.n_actuators == 1 else np.zeros(self.n_actuators)
        self._xm = self._fm = zero
        self._u = self._executed = None
        self._trials: dict[int, tuple] = {}
        self._sent = -1       # the step whose command the setup already has
        self._measured = -1   # the last step executed
        self._aux: dict[int, object] = {}   # auxiliary commands by step (trial k + 1 comes before step k runs)
        self._aux_now = None                # the auxiliary command in force (the devices keep the last one)

    def set_trial(self, k: int, xd, vd=None, ad=None, aux=None) -> None:
        self._trials[k] = (xd, vd, ad)
        if aux is not None:
            self._aux[k] = aux
        if self._split and self._measured == k - 1 and self._sent != k and not self.setup.void:
            self._send(k)         # its inputs are all in: the command leaves now

    def get_daq(self, k: int, deadline: float = NO_DEADLINE):
        setup = self.setup
        if self._aux:   # a device besides the actuators (a damper's current) gets its command too
            aux = self._aux.pop(k, None)
            if aux is not None:
                setup.auxiliary(aux)
                self._aux_now = aux
        if not self._split:  # the physics is here: command and step at once
            self._executed = u = self._controller_step(*self._trials.pop(k))
            self._xm, self._fm = xm, fm = setup.step(u)
            self._measured = k
            return xm, fm
        if self._sent != k:
            self._send(k)
        self._xm, self._fm = xm, fm = setup.measure(None if deadline == NO_DEADLINE else deadline)
        self._executed = self._u
        self._measured = k
        if (k + 1) in self._trials and not setup.void:
            self._send(k + 1)     # the next command leaves now, before the next tick
        return xm, fm

    def bridge(self, targets) -> None:
        """Step the controller through targets the setup never executes (ticks the lab lost).

        ``targets``: ``(xd, vd, ad)`` of each lost step, in order.  The commands are discarded,
        the measurement stays the last one: the controller's memory of the target (the
        model-based feedforward's differences, a lead filter) then sees a continuous trajectory
        at the next executed step instead of a jump of several steps, which it would amplify
        into a servo-valve spike.
        """
        for xd, vd, ad in targets:
            self._controller_step(xd, vd, ad)

    def close(self) -> None:
        self.setup.close()

    # ------------------------------------------------------------------ internals
    def _controller_step(self, xd, vd, ad):
        """The controller's command for target ``(xd, vd, ad)`` and the last measurement."""
        if self._wants:
            return self.controller.step(xd, self._xm, self._fm, vd, ad)
        return self.controller.step(xd, self._xm, self._fm)

    def _send(self, k: int) -> None:
        """Controller step for step ``k`` (trial ``k``, the measurement at its start)."""
        try:
            xd, vd, ad = self._trials.pop(k)
        except KeyError:
            raise RuntimeError(f"step {k} was executed before its trial arrived (set_trial({k}, ...) first)") from None
        self._u = u = self._controller_step(xd, vd, ad)
        self._sent = k
        self.setup.command(u)
