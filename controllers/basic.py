"""The baseline outer-loop controllers of the virtual RTHS benchmark.

* ``none``: the command is the desired displacement (no compensation).
* ``pi-lead``: the benchmark's sample controller (Silva, Gomez, Maghareh, Dyke & Spencer, "Benchmark
  control problem for real-time hybrid simulation", MSSP 2020): a PI loop on the tracking error
  and a phase-lead filter on the reference, both discretised with Tustin (Silva et al. 2020, the benchmark's sample controller).
"""

from __future__ import annotations

from rths.controllers.base import Controller, register, tustin


@register
class NoCompensation(Controller):
    """Command = desired displacement: the uncompensated baseline."""

    name = "none"
    description = "no compensation: command = desired displacement"

    def reset(self) -> None:
        pass

    def step(self, xd, xm, fm, vd=None, ad=None):
        return xd


@register
class PILead(Controller):
    """The benchmark's sample controller: PI on the tracking error and phase lead on the reference.

    ``u = Gc(s) [Gt(s) x_d - x_m]`` with ``Gc(s) = kp + ki/s`` and
    ``Gt(s) = k (s + z)/(s + p)`` (unit DC gain), both discretised with Tustin at ``dt``
    (Silva et al. 2020).  With ``lead=False`` only the PI loop acts; the paper
    reports about 12 ms of tracking delay then, and about 5 ms with the lead.

    Parameters
    ----------
    dt : float
        Sample period (s).
    kp, ki : float
        PI gains (defaults 2 and 95 1/s).
    lead : bool
        Apply the reference phase-lead filter (default True).
    lead_gain, lead_zero, lead_pole : float
        ``Gt(s) = lead_gain (s + lead_zero)/(s + lead_pole)``; defaults 50.8316, 168.6, 8570.3973 rad/s.
    """

    name = "pi-lead"
    description = "benchmark sample controller: PI (2 + 95/s) on the error, Tustin phase lead on the reference"

    def __init__(
        self,
        dt: float,
        kp: float = 2.0,
        ki: float = 95.0,
        lead: bool = True,
        lead_gain: float = 50.8316,
        lead_zero: float = 168.6,
        lead_pole: float = 8570.3973,
    ) -> None:
        super().__init__(dt)
        self.pi = tustin([kp, ki], [1.0, 0.0], dt)
        self.lead = tustin([lead_gain, lead_gain * lead_zero], [1.0, lead_pole], dt) if lead else None

    def reset(self) -> None:
        self.pi.reset()
        if self.lead is not None:
            self.lead.reset()

    def step(self, xd, xm, fm, vd=None, ad=None):
        ref = self.lead.step(xd) if self.lead is not None else xd
        return self.pi.step(ref - xm)
