"""Many emulated benchmark setups stepped at once, with the batch axis last.

:class:`BatchSetup` runs R :class:`~rths.emulator.setup.EmulatedSetup` of the benchmark (one
:class:`~rths.emulator.transfer_system.LinearTransferSystem` actuator each, perturbed or not) as
one: the D/A converter, the exact zero-order-hold step of every plant (its own ``[Ad, Bd]``), the
sensor noise of every run's own seeded :class:`~rths.emulator.sensors.BandLimitedNoise`, the A/D
converters and the limits, each an operation on ``(R,)`` arrays.  What is nonlinear stays: the
converters round and saturate, the noise is the runs' own sequences, and a run that reaches a
limit is void at that step with the same reason as its single run; the others go on.

The virtual RTHS benchmark's measurement chain (Silva, Gomez, Maghareh, Dyke & Spencer, "Benchmark
control problem for real-time hybrid simulation", MSSP 135, 2020).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .sensors import BandLimitedNoise, Converter
from .setup import EmulatedSetup
from .transfer_system import LinearTransferSystem

__all__ = ["BatchNoise", "BatchConverter", "BatchSetup", "batchable_setup"]


class BatchNoise:
    """The sensor-noise sequences of R runs, one ``(R,)`` row per sample.

    Each run draws exactly what its own :class:`BandLimitedNoise` draws: a generator seeded with
    its seed, blocks of ``block`` normal samples times ``rms`` (the block structure matters: it is
    the order in which the generator's numbers are used).

    Parameters
    ----------
    sources : sequence of BandLimitedNoise
        One single-channel source per run, all with the same ``block``.
    """

    def __init__(self, sources: Sequence[BandLimitedNoise]) -> None:
        blocks = {s.block for s in sources}
        if len(blocks) != 1:
            raise ValueError(f"the noise sources of a batch need one block size, got {sorted(blocks)}")
        for r, s in enumerate(sources):
            if s.channels != 1:
                raise ValueError(f"run {r}: a batched noise source has one channel, got {s.channels}")
        self.block = blocks.pop()
        self.sources = list(sources)
        self.reset()

    def reset(self) -> None:
        """Restart every sequence from its seed."""
        self._rngs = [np.random.default_rng(s.seed) for s in self.sources]
        self._buf = np.zeros((self.block, len(self.sources)))
        self._i = self.block

    def _refill(self) -> None:
        # BandLimitedNoise._refill: rng.standard_normal((block, channels)) * rms
        for r, (rng, s) in enumerate(zip(self._rngs, self.sources)):
            self._buf[:, r] = rng.standard_normal((self.block, 1))[:, 0] * s.rms
        self._i = 0

    def next(self) -> np.ndarray:
        """The next sample of every run, ``(R,)`` (a view, valid until the next call)."""
        if self._i >= self.block:
            self._refill()
        row = self._buf[self._i]
        self._i += 1
        return row


class BatchConverter:
    """:meth:`Converter.quantize` on arrays: the same rounding (to nearest, ties to even) and
    saturation, element by element.  Several converters stack on the first axis (one per row of
    a ``(converters, R)`` array)."""

    def __init__(self, *converters: Converter) -> None:
        col = lambda values: np.array(values, dtype=float)[:, None] if len(converters) > 1 else float(values[0])  # noqa: E731
        self.inv_lsb = col([c._inv_lsb for c in converters])
        self.lsb = col([c.lsb for c in converters])
        self.code_min = col([c.code_min for c in converters])
        self.code_max = col([c.code_max for c in converters])

    def __call__(self, value: np.ndarray) -> np.ndarray:
        code = np.rint(value * self.inv_lsb)
        np.maximum(code, self.code_min, out=code)
        np.minimum(code, self.code_max, out=code)
        return code * self.lsb


def _same(values: list, what: str):
    first = values[0]
    for r, v in enumerate(values):
        if v != first:
            raise ValueError(f"run {r}: every setup of a batch needs the same {what} ({first!r}), got {v!r}")
    return first


def _converter_key(c: Converter) -> tuple:
    return (c.bits, c.full_scale_v, c.units_per_volt)


def batchable_setup(setup) -> str | None:
    """None when ``setup`` can join a :class:`BatchSetup`, else why not."""
    if type(setup) is not EmulatedSetup:
        return f"a {type(setup).__name__} (only an in-process EmulatedSetup batches)"
    ts = setup.transfer_system
    if type(ts) is not LinearTransferSystem or ts.n_actuators != 1:
        return "a transfer system other than one LinearTransferSystem actuator"
    return None


class BatchSetup:
    """R emulated single-actuator benchmark setups (D/A, exact plant step, noise, A/D, limits).

    Parameters
    ----------
    setups : sequence of EmulatedSetup
        One per run, each with one :class:`LinearTransferSystem` actuator; the converters, the
        limits and the ``noise``/``quantize`` switches must be the same for all (the plants and
        the noise seeds differ).

    Attributes
    ----------
    void : (R,) bool array
        True once a run reached a limit.
    void_reason : list of str or None
        Why, with the step, as its single run says it.
    newly_void : ndarray or None
        Runs that became void at the last :meth:`step` (None when none did).
    """

    def __init__(self, setups: Sequence[EmulatedSetup]) -> None:
        for r, s in enumerate(setups):
            why = batchable_setup(s)
            if why is not None:
                raise ValueError(f"run {r}: cannot batch {why}")
        self.n_runs = len(setups)
        self.dt = _same([s.dt for s in setups], "sample period")
        self.quantize = _same([s.quantize for s in setups], "quantize switch")
        self.noise = _same([s.noise for s in setups], "noise switch")
        self.limits = _same([s.limits for s in setups], "limits")
        for name in ("dac", "adc_x", "adc_f"):
            _same([_converter_key(getattr(s, name)) for s in setups], f"{name} converter")
        s0 = setups[0]
        ident = lambda v: v  # noqa: E731
        self._dac = BatchConverter(s0.dac) if self.quantize else ident
        # force and displacement read together: rows [f_e, x] of the plant state
        self._adc = BatchConverter(s0.adc_f, s0.adc_x) if self.quantize else ident
        # the runs' force noise, then their displacement noise: one (2, R) row per sample
        self._noise = BatchNoise([s.noise_f for s in setups] + [s.noise_x for s in setups]) if self.noise else None
        # [Ad | Bd] of each plant, state [Q, Q', f_e, x, v]: (5, 6, R)
        self._M = np.ascontiguousarray(np.stack([s.transfer_system._M for s in setups], axis=-1))
        lim = self.limits
        # rows f_e, x, v of the state against force, stroke, velocity
        self._bounds = np.array([lim.force, lim.stroke, lim.velocity])[:, None]
        self.n_actuators = 1
        self.setups = list(setups)
        self.reset()

    def reset(self) -> None:
        R = self.n_runs
        self._z = np.zeros((6, R))   # plant state and the held command
        self.void = np.zeros(R, dtype=bool)
        self.void_reason: list[str | None] = [None] * R
        self.newly_void = None
        self.k = 0
        self.true_x = self.true_f = np.zeros(R)
        if self.noise:
            self._noise.reset()

    def step(self, u: np.ndarray):
        """Command ``u`` (R,) for one sample; the measured ``(xm, fm)`` at its end, ``(R,)`` each."""
        z = self._z
        z[5] = self._dac(u)
        s = np.einsum("ijr,jr->ir", self._M, z)
        z[:5] = s
        self.k = k = self.k + 1
        x, f = s[3], s[2]
        self.true_x, self.true_f = x, f
        self.newly_void = None
        if not (np.abs(s[2:5]) < self._bounds).all():  # also catches NaN
            self._check_limits(s, k)
        noise = self._noise.next().reshape(2, self.n_runs) if self.noise else 0.0
        fm, xm = self._adc(s[2:4] + noise)
        return xm, fm

    def _check_limits(self, s: np.ndarray, k: int) -> None:
        """Name the limit each newly violating run reached, as :class:`EmulatedSetup` does."""
        bad = ~(np.abs(s[2:5]) < self._bounds).all(axis=0) & ~self.void
        idx = np.flatnonzero(bad)
        if idx.size == 0:
            return
        for r in idx:
            reason = self.limits.check(float(s[3, r]), float(s[4, r]), float(s[2, r]))
            self.void_reason[r] = f"void at step {k} (t = {k * self.dt:.6f} s): {reason}"
        self.void[idx] = True
        self.newly_void = idx

    def truth(self):
        """Noise-free ``(x, f)`` of every run at the end of the last sample."""
        return self.true_x, self.true_f

    def stop(self, runs) -> None:
        """Runs that no longer contribute: their plant back to rest (the loop then commands them
        zero, so a void run's unstable loop cannot overflow while the others go on)."""
        self._z[:, runs] = 0.0
