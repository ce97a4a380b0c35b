"""The ``predicted`` policy at the numerical site: a Smith predictor across a long link.

The numerical site runs in real time (paced by a clock that sleeps, it never spins) and does not
wait for the measurements: the force it integrates with is the prediction of a local model of the
experimental site (:class:`rths.sites.loop.timescale.ModelLab`: the lab's controller on its identified
plant) corrected by the mismatch of the newest measurement that has come back (Smith 1957;
:class:`rths.sites.loop.timescale.SmithPredictor`).  The lab runs each trial a fixed playout delay
after it was sent (a jitter buffer, :mod:`rths.sites.distributed.actor`), so the delay the model bridges is
known at every step.

:class:`PredictedSite` is an :class:`~rths.seams.ExperimentalSite` wrapped around the
:class:`~rths.sites.distributed.shadow.ShadowSite`, so the numerical site's loop is the one hybrid loop; the
measurements, which arrive a round trip later, replace the predictions in the record when the run
ends (:meth:`PredictedSite.measured_record`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from rths.seams import NO_DEADLINE
from rths.sites.distributed.shadow import ShadowSite
from rths.sites.loop.timescale import ModelLab, SmithPredictor

__all__ = ["PredictedSite"]


class PredictedSite:
    """The numerical site's view of the lab under the Smith predictor (one actuator).

    Parameters
    ----------
    shadow : ShadowSite
        The link to the experimental site (trials out, measurements back).
    lab : ModelLab
        The local model of the experimental site.
    n_steps : int
        Steps of the test (for the record).
    """

    def __init__(self, shadow: ShadowSite, lab: ModelLab, n_steps: int) -> None:
        if shadow.n_actuators != 1:
            raise ValueError("the predicted policy drives one actuator")
        self.shadow = shadow
        self.smith = SmithPredictor(lab)
        self.n_actuators = 1
        self.n_steps = int(n_steps)
        self.reset()

    # ------------------------------------------------------------------ ExperimentalSite
    def reset(self, period: float = 0.0) -> None:
        self.shadow.reset(period)
        self.smith.reset()
        self.void, self.void_reason = False, None
        self.command = None
        self.late, self.latency = False, math.nan
        self._xd: dict[int, float] = {}
        n = self.n_steps
        self.xm = np.full(n, np.nan)
        self.fm = np.full(n, np.nan)
        self.ctrl = np.full(n, np.nan)
        self.true_x = np.full(n, np.nan)
        self.true_f = np.full(n, np.nan)
        self.has_truth = True
        self.predicted_at_lab = 0

    def set_trial(self, k: int, xd, vd=None, ad=None, aux=None) -> None:
        self._xd[k] = xd
        self.shadow.set_trial(k, xd, vd, ad, aux)

    def get_daq(self, k: int, deadline: float = NO_DEADLINE):  # noqa: ARG002 - the interface's signature
        """The model's measurement of step ``k`` and the Smith-corrected force (never waits)."""
        self._take()
        self.shadow.check_link(k)
        smith = self.smith
        smith.predict(k, self._xd.pop(k))
        return smith.model.xm, smith.force

    def truth(self):
        return None

    def close(self) -> None:
        self.shadow.close()

    # ------------------------------------------------------------------ the measurements
    def _take(self) -> None:
        for msg in self.shadow.poll():
            j = msg.k
            # a step the lab held or extrapolated ran another target than the model's
            self.smith.measured(j, msg.fm[0], judge=not msg.predicted)
            if j + 1 < self.n_steps:   # daq j is the measurement at the start of step j + 1
                self.xm[j + 1], self.fm[j + 1], self.ctrl[j] = msg.xm[0], msg.fm[0], msg.ctrl[0]
                if msg.true_x is None:
                    self.has_truth = False
                else:
                    self.true_x[j + 1], self.true_f[j + 1] = msg.true_x[0], msg.true_f[0]
            self.predicted_at_lab += msg.predicted
            if msg.void:
                self.void, self.void_reason = True, f"the experimental site stopped the test at step {j}"

    def finish(self, steps: int, timeout: float) -> int:
        """After the run: wait (sleeping) for the measurements still on the link; return how many are missing."""
        end = time.monotonic() + timeout
        self.xm[0] = self.fm[0] = 0.0
        self.true_x[0] = self.true_f[0] = 0.0
        while time.monotonic() < end:
            self._take()
            if not np.isnan(self.fm[1:steps]).any():
                break
            time.sleep(0.01)
        return int(np.isnan(self.fm[1:steps]).sum())

    def measured_record(self, run):
        """``run`` (the loop's record of predictions) with the measurements in their place."""
        n = run.steps
        run.xm, run.fm = self.xm[:n].copy(), self.fm[:n].copy()
        run.u = self.ctrl[:n].copy()
        run.true_x = self.true_x[:n].copy() if self.has_truth else None
        run.true_f = self.true_f[:n].copy() if self.has_truth else None
        return run
