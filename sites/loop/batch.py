"""The hybrid loop for many independent runs at once: one lockstep loop, a batch axis on every state.

A campaign (the benchmark's 4 cases x 21 plants, the 3 records, parameter studies) runs the same
loop hundreds of times.  :func:`run_batched` runs R of them in one loop whose every state carries
the batch axis (:class:`~rths.structures.batch.BatchSubstructure`,
:class:`~rths.emulator.batch.BatchSetup`, a controller from
:func:`rths.controllers.batch.batch_controller`): a step of R runs costs a few more microseconds
than a step of one, because each operation is one numpy call on ``(R,)`` arrays instead of one
Python call per run.

The timing convention is that of :func:`rths.sites.loop.hybrid.run_hybrid` (Silva et al. 2020, the
benchmark's Simulink model): at step ``k`` the controller sees the trial ``x_d[k]`` and the
measurement read at the end of step ``k - 1``; the command is held over the step; the numerical
substructure advances to ``k + 1`` with ``f_m[k]`` held and its trial is checked
(:class:`~rths.sites.loop.hybrid.TargetLimits`) before step ``k`` executes.  Each run ends where its
single run would: at the end of its record, at the step a limit voids it (the setup's reason), or
at the step whose next trial is rejected; it then stops contributing (its plant is put at rest
and commanded zero) while the others go on, and its record and criteria are those of its single
run to round-off.

The record is folded chunk by chunk into :class:`~rths.analysis.batch_criteria.RunningCriteria`;
only the runs named in ``keep`` keep their whole history (a :class:`HybridResult` each).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from rths.analysis.batch_criteria import RunningCriteria
from rths.sites.loop.hybrid import HybridResult, TargetLimits

__all__ = ["run_batched", "BatchResult"]


@dataclass
class BatchResult:
    """What one batched loop produced.

    Attributes
    ----------
    dt : float
    steps : (R,) int array
        Steps each run recorded (its single run's ``HybridResult.steps``).
    void : (R,) bool array
    void_reason : list of str or None
    criteria : RunningCriteria
        The folded record of every run (:meth:`run_criteria` reads it).
    records : dict
        Run index -> :class:`HybridResult` for the runs kept whole.
    wall_s : float
    """

    dt: float
    steps: np.ndarray
    void: np.ndarray
    void_reason: list
    criteria: RunningCriteria
    records: dict = field(default_factory=dict)
    wall_s: float = 0.0

    def run_criteria(self, r: int) -> dict:
        """Run ``r``'s criteria as :meth:`rths.sites.loop.hybrid.HybridResult.criteria` gives them (None for every
        criterion of a void run; its peak force, ``void`` and ``void_reason``)."""
        from rths.analysis.criteria import CRITERIA

        crit = dict.fromkeys(CRITERIA)
        if not self.void[r]:
            crit.update(self.criteria.result(r))
        crit.update(peak_force_N=self.criteria.peak_force(r), void=bool(self.void[r]))
        if self.void[r]:
            crit["void_reason"] = self.void_reason[r]
        return crit


class _Record:
    """Chunk buffers of the loop's rows, folded into the criteria when full."""

    def __init__(self, runs: int, ndof: int, chunk: int, criteria: RunningCriteria, keep: Sequence[int]) -> None:
        self.chunk, self.criteria = chunk, criteria
        z = lambda *shape: np.zeros((chunk, *shape, runs))  # noqa: E731
        self.xd, self.xm, self.xt, self.ft = z(), z(), z(), z()
        self.xh, self.xr = z(ndof), z(ndof)
        self.keep = np.array(sorted({int(r) for r in keep}), dtype=np.intp)
        if self.keep.size:
            self.fm, self.u = z(), z()
            self.kept = {name: [] for name in ("xd", "xm", "fm", "u", "xh", "xt", "ft")}
        self.start = 0   # global step of the chunk's first row

    def flush(self, rows: int, end: np.ndarray) -> None:
        """Fold the first ``rows`` rows in; ``end`` is each run's last step (-1: still running)."""
        if rows == 0:
            return
        last = np.where(end >= 0, end, self.start + rows - 1)
        valid = np.clip(last - self.start + 1, 0, rows)
        s = slice(0, rows)
        self.criteria.update(self.xd[s], self.xm[s], self.xt[s], self.ft[s], self.xh[s], self.xr[s], valid)
        if self.keep.size:
            for name, buf in self.kept.items():
                buf.append(getattr(self, name)[s][..., self.keep].copy())
        self.start += rows

    def history(self, r: int, steps: int, dt: float, void_reason: str | None) -> HybridResult:
        j = int(np.flatnonzero(self.keep == r)[0])
        cat = {name: np.concatenate([b[..., j] for b in bufs])[:steps] for name, bufs in self.kept.items()}
        return HybridResult(dt=dt, xd=cat["xd"], xm=cat["xm"], fm=cat["fm"], u=cat["u"], x_hybrid=cat["xh"],
                            true_x=cat["xt"], true_f=cat["ft"], void=void_reason is not None,
                            void_reason=void_reason)


def run_batched(numerical, setup, controller, *, reference=None, limits: TargetLimits | None = None,
                keep: Sequence[int] = (), chunk: int = 8192,
                progress: Callable[[int, int], None] | None = None) -> BatchResult:
    """Run R hybrid simulations in one lockstep loop.

    Parameters
    ----------
    numerical : rths.structures.batch.BatchSubstructure
        The runs' numerical substructures (reset here); run ``r`` lasts ``numerical.n_steps[r]``.
    setup : rths.emulator.batch.BatchSetup
        The runs' emulated setups (reset here).
    controller
        A batch controller (:func:`rths.controllers.batch.batch_controller`), reset here.
    reference : rths.structures.batch.BatchReference, optional
        The reference response J4-J9 compare with (zero when not given).
    limits : TargetLimits, optional
        Every run's trials are checked before they are sent; default: finite and within 1 m.
    keep : sequence of int
        Runs whose whole history is kept (``BatchResult.records``); the others keep only their
        criteria.
    chunk : int
        Rows folded into the criteria at a time (memory: about ``10 chunk R`` floats).
    progress : callable, optional
        ``progress(k, n)`` about once per percent of the longest run.
    """
    R = numerical.n_runs
    for name, part in (("setup", setup), ("reference", reference)):
        if part is not None and part.n_runs != R:
            raise ValueError(f"the {name} has {part.n_runs} runs but the numerical substructure {R}")
    if not (isinstance(chunk, (int, np.integer)) and chunk > 64):
        raise ValueError(f"chunk must be an integer number of rows above 64, got {chunk!r}")
    limits = TargetLimits() if limits is None else limits
    n_steps = np.asarray(numerical.n_steps)
    n = int(n_steps.max())
    setup.reset()
    controller.reset()
    trial = numerical.reset()
    for r in range(R):
        reason = limits.check(0, trial[0][r], trial[1][r], trial[2][r], None)
        if reason is not None:
            raise ValueError(f"run {r}: the first target is already out of bounds: {reason}")
    criteria = RunningCriteria(R, numerical.dt)
    rec = _Record(R, numerical.ndof, int(chunk), criteria, keep)
    t0 = time.perf_counter()
    with np.errstate(over="ignore", invalid="ignore"):
        end, reasons = _loop(numerical, setup, controller, reference, limits, trial, n, n_steps, rec, progress)
    wall = time.perf_counter() - t0
    steps = end + 1
    void = np.array([why is not None for why in reasons])
    out = BatchResult(dt=numerical.dt, steps=steps, void=void, void_reason=reasons, criteria=criteria, wall_s=wall)
    for r in rec.keep:
        out.records[int(r)] = rec.history(int(r), int(steps[r]), numerical.dt, reasons[r])
        out.records[int(r)].wall_s = wall
    return out


def _loop(numerical, setup, controller, reference, limits, trial, n, n_steps, rec, progress):
    """The steps; returns every run's last step and why it stopped early (None: its record ended)."""
    R = numerical.n_runs
    zero = np.zeros(R)
    xm = fm = tx = tf = zero
    xr = reference.reset() if reference is not None else np.zeros((numerical.ndof, R))
    end = np.full(R, -1, dtype=np.intp)
    reasons: list[str | None] = [None] * R
    active = np.ones(R, dtype=bool)
    stopped = False
    bound, simple = limits.displacement, limits.simple
    wants = bool(controller.uses_trial_derivatives)
    nstep, cstep, sstep = numerical.step, controller.step, setup.step
    chunk = rec.chunk
    report_every = max(1, n // 100)
    last_steps = set((n_steps - 1).tolist())
    j = 0
    for k in range(n):
        response = numerical.response
        xd, vd, ad = trial
        rejected = None
        if k + 1 < n:
            nxt = nstep(k + 1, fm)
            if not simple or not (np.abs(nxt[0]) < bound).all():
                rejected = _rejected(limits, k + 1, nxt, xd, active & (k + 1 < n_steps))
        u = cstep(xd, xm, fm, vd, ad) if wants else cstep(xd, xm, fm)
        if stopped:
            u = np.where(active, u, 0.0)
        xm_next, fm_next = sstep(u)
        rec.xd[j] = xd; rec.xm[j] = xm; rec.xt[j] = tx; rec.ft[j] = tf  # noqa: E702
        rec.xh[j] = response
        rec.xr[j] = xr
        if rec.keep.size:
            rec.fm[j] = fm; rec.u[j] = u  # noqa: E702
        xm, fm = xm_next, fm_next
        tx, tf = setup.truth()
        ended = []
        if setup.newly_void is not None:   # the site voids first, as in the single loop
            for r in setup.newly_void:
                if active[r]:
                    reasons[r] = setup.void_reason[r]
                    ended.append(r)
                    active[r] = False
        if rejected is not None:
            for r, why in rejected:
                if active[r]:
                    reasons[r] = why
                    ended.append(r)
                    active[r] = False
        if k in last_steps:   # records that end here
            done = np.flatnonzero(active & (n_steps == k + 1))
            active[done] = False
            ended.extend(done.tolist())
        if ended:
            end[ended] = k
            setup.stop(ended)
            numerical.stop(ended)
            stopped = True
        if reference is not None:
            xr = reference.step()
        j += 1
        if j == chunk:
            rec.flush(j, end)
            j = 0
        if progress is not None and k % report_every == 0:
            progress(k, n)
        if not active.any():
            break
        if k + 1 < n:
            trial = nxt
    rec.flush(j, end)
    return end, reasons


def _rejected(limits: TargetLimits, k: int, nxt, previous, candidates) -> list[tuple[int, str]] | None:
    """Runs among ``candidates`` whose trial of step ``k`` the limits reject, with the reason
    (:meth:`TargetLimits.check`'s, run by run, for the few that fail)."""
    xd, vd, ad = nxt
    bad = ~(np.abs(xd) < limits.displacement)
    for value, bound in ((vd, limits.velocity), (ad, limits.acceleration)):
        if bound < np.inf:
            bad |= ~(np.abs(value) < bound)
    if limits.increment < np.inf:
        bad |= ~(np.abs(xd - previous) <= limits.increment)
    out = []
    for r in np.flatnonzero(bad & candidates):
        why = limits.check(k, xd[r], vd[r], ad[r], previous[r])
        if why is not None:
            out.append((int(r), why))
    return out or None
