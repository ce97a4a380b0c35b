"""The multi-rate hybrid loop: the numerical step spans several actuator periods.

The numerical substructure advances every ``h = ratio * dt`` (for example 1/1024 s) while the
actuator controller and the experimental setup run every ``dt`` (1/4096 s).  Between targets
the command comes from the predictor-corrector
(:class:`rths.controllers.predictor_corrector.PredictorCorrector`), so the fast loop never waits
on the numerical one: it extrapolates while the next target is being computed (or travelling),
holds if it is late, and interpolates to it once it is there (Nakashima & Masaoka 1999;
Schellenberg, Mahin & Fenves 2009).

This module runs that loop in process and deterministically, with the arrival of every target
``target_delay_ticks`` actuator periods after the step that produced it began (0: the numerical
step is instantaneous).  It is event-driven like a distributed test: when the generator reaches
target ``i``, the numerical substructure takes the latest measured force and computes target
``i + 1``.  With ``ratio = 1`` and no delay this is exactly the single-rate lockstep loop
(:func:`rths.sites.loop.hybrid.run_hybrid` with a ``LocalSite`` and the ``Lockstep`` clock):
same timing convention (the force measured at the end
of the previous period advances the integrator), same numbers to the last bit.

References
----------
.. [1] M. Nakashima and N. Masaoka, "Real-time on-line test for MDOF systems", Earthquake Eng.
   Struct. Dyn. 28(4), 393-420, 1999.
.. [2] A. Schellenberg, S. Mahin and G. Fenves, "Advanced implementation of hybrid simulation",
   PEER report 2009/104, 2009.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from rths.analysis.criteria import evaluate
from rths.controllers.delay import positive_int
from rths.controllers.predictor_corrector import PredictorCorrector
from rths.sites.loop.hybrid import UNSTABLE_DISPLACEMENT

__all__ = ["MultiRateResult", "run_multirate"]


@dataclass
class MultiRateResult:
    """What one multi-rate run produced.

    Fast-rate arrays (one entry per actuator period, recorded as :class:`HybridResult` records
    them: the measurement is the one the controller saw, from the end of the previous period):
    ``xd`` (the generated command fed to the controller as its target), ``xm``, ``fm``, ``u``.
    Slow-rate arrays (one entry per numerical step): ``targets`` and ``x_hybrid``.
    """

    dt: float
    ratio: int
    xd: np.ndarray
    xm: np.ndarray
    fm: np.ndarray
    u: np.ndarray
    targets: np.ndarray
    x_hybrid: np.ndarray
    sensor_error: np.ndarray | None
    true_f: np.ndarray | None
    extrapolated_ticks: int = 0
    held_ticks: int = 0
    void: bool = False
    void_reason: str | None = None
    wall_s: float = 0.0
    meta: dict = field(default_factory=dict)

    @property
    def dt_step(self) -> float:
        """Numerical step ``ratio * dt`` (s)."""
        return self.ratio * self.dt

    @property
    def ticks(self) -> int:
        return len(self.xd)

    @property
    def steps(self) -> int:
        return len(self.targets)

    @property
    def slowdown(self) -> float:
        """Actuator time over simulated time (1 when the actuator never held)."""
        return self.ticks / max(1, (self.steps - 1) * self.ratio + 1)

    def criteria(self, x_reference: np.ndarray) -> dict:
        """J1-J9 (and ``J2_floor``): tracking at the fast rate, response at the slow rate.

        ``x_reference`` is the reference floor response at the numerical steps.
        """
        return evaluate(self.dt, self.xd, self.xm, self.x_hybrid, np.asarray(x_reference)[: self.steps],
                        sensor_error=self.sensor_error)


def _check_rates(numerical, setup, ratio: int) -> None:
    h, dt = float(numerical.dt), float(setup.dt)
    if abs(h - ratio * dt) > 1e-9 * h:
        raise ValueError(f"the numerical step {h:.6g} s must be ratio x the setup's period: "
                         f"{ratio} x {dt:.6g} s = {ratio * dt:.6g} s; build the integrator at h = ratio * dt")


def run_multirate(numerical, setup, controller, ratio: int, *, order: int = 2,
                  extrapolation_limit: float = 0.6, target_delay_ticks: int = 0,
                  progress=None) -> MultiRateResult:
    """Run a multi-rate hybrid test in process.

    Parameters
    ----------
    numerical : rths.seams.NumericalSubstructure
        At the slow step ``h = ratio * setup.dt`` (e.g. an ``IntegratedSubstructure``).
    setup : experimental setup
        ``reset()``, ``xm, fm = step(ctrl)``, ``dt``, ``void``, ``void_reason`` (optional
        ``true_x``, ``true_f`` for the sensor error), at the fast rate.
    controller : rths.controllers.base.Controller
        At the fast rate; it gets the generated command as its target (and the generated trial
        velocity and acceleration if it uses them).
    ratio : int
        Actuator periods per numerical step.
    order, extrapolation_limit :
        Of the predictor-corrector.
    target_delay_ticks : int
        Actuator periods between the step that reached target ``i`` and the arrival of target
        ``i + 1`` (computation and transport); beyond ``extrapolation_limit * ratio`` the
        generator holds and the simulation runs slower than real time.
    progress : callable, optional
        ``progress(i, n)`` about a hundred times per run.
    """
    ratio = positive_int(ratio, "ratio")
    delay = positive_int(target_delay_ticks, "target_delay_ticks", minimum=0)
    _check_rates(numerical, setup, ratio)
    n = int(numerical.n_steps)
    wants_derivatives = getattr(controller, "uses_trial_derivatives", False)
    gens = [PredictorCorrector(ratio, order, extrapolation_limit) for _ in range(3 if wants_derivatives else 1)]
    trial = numerical.reset()
    setup.reset()
    controller.reset()
    for g, value in zip(gens, trial):
        g.reset(value)
    has_truth = hasattr(setup, "true_x")
    scalar = numerical.n_actuators == 1
    zero = 0.0 if scalar else np.zeros(numerical.n_actuators)
    xm = fm = zero
    rec = {key: [] for key in ("xd", "xm", "fm", "u", "err", "tf")}
    targets, xh = [trial[0]], []
    cmd = trial
    reached, i = True, 0
    nxt, wait = None, 0
    reason = None
    report = max(1, n // 100)
    t0 = time.perf_counter()
    for j in range((n - 1) * (ratio + delay + 1) + 1):
        if reached:  # target i is the command of this period: the numerical site takes over
            xh.append(numerical.response)
            if i + 1 < n:
                nxt = numerical.step(i + 1, fm)
                wait = delay
            if progress is not None and i % report == 0:
                progress(i, n)
        xd = cmd[0]
        u = controller.step(xd, xm, fm, cmd[1], cmd[2]) if wants_derivatives else controller.step(xd, xm, fm)
        rec["xd"].append(xd)
        rec["xm"].append(xm)
        rec["fm"].append(fm)
        rec["u"].append(u)
        if has_truth:
            rec["err"].append(xm - setup.true_x if j else zero)
            rec["tf"].append(setup.true_f if j else zero)
        xm, fm = setup.step(u)
        if setup.void:
            reason = setup.void_reason
            break
        if not (abs(xd) < UNSTABLE_DISPLACEMENT if scalar else np.all(np.abs(xd) < UNSTABLE_DISPLACEMENT)):
            reason = f"unstable: desired displacement {np.max(np.abs(xd)):.3g} m at step {i}"
            break
        if reached and i == n - 1:
            break
        new = None
        if nxt is not None:
            if wait == 0:
                new, nxt = nxt, None
                targets.append(new[0])
            else:
                wait -= 1
        cmd = tuple(g.step() for g in gens) if new is None else tuple(g.step(v) for g, v in zip(gens, new))
        reached = gens[0].target_reached
        i = gens[0].step_index
    wall = time.perf_counter() - t0
    arr = {key: np.array(val, dtype=float) for key, val in rec.items()}
    return MultiRateResult(
        dt=float(setup.dt), ratio=ratio, xd=arr["xd"], xm=arr["xm"], fm=arr["fm"], u=arr["u"],
        targets=np.array(targets[: len(xh)], dtype=float), x_hybrid=np.array(xh),
        sensor_error=arr["err"] if has_truth else None, true_f=arr["tf"] if has_truth else None,
        extrapolated_ticks=gens[0].extrapolated_ticks, held_ticks=gens[0].held_ticks,
        void=reason is not None, void_reason=reason, wall_s=wall,
        meta={"order": order, "extrapolation_limit": extrapolation_limit, "target_delay_ticks": delay})
