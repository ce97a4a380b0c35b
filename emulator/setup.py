"""The emulated experimental setup: D/A, transfer-system physics, sensor noise, A/D, limits.

One :meth:`EmulatedSetup.step` is one sample of the laboratory as the outer-loop controller sees
it (OpenFresco's *setup* layer): the command (*ctrl*) goes through the D/A converter, the
transfer system holds it for one sample, and the displacement and force at the end of the sample
get sensor noise and go through the A/D converters (*daq*).  This is the measurement chain of the
virtual RTHS benchmark (Silva et al., MSSP 2020; its section 2).

The actuator limits are checked on the true (noise-free) displacement, velocity and force after
every sample.  The first violation makes the run void: ``void`` becomes True, ``void_reason``
names the quantity, the value, the limit and the step, and from then on the setup holds (the
physics no longer advances and ``step`` keeps returning the last measurements); the loop is
expected to stop.

Note that the benchmark's force channel (+/-3.8 V at 1096 N/V) reads at most 4164.8 N, below the
8900 N force limit: the measured force saturates before the run is void, as in the benchmark.
"""

from __future__ import annotations

import numpy as np

from .limits import Limits
from .sensors import DISPLACEMENT_M_PER_V, FORCE_N_PER_V, FULL_SCALE_V, NOISE_RMS_F, NOISE_RMS_X, BandLimitedNoise, Converter
from .transfer_system import BENCHMARK_PARAMS, LinearTransferSystem, ServoHydraulicParams, TransferSystem

__all__ = ["EmulatedSetup", "benchmark_setup"]


class EmulatedSetup:
    """D/A -> transfer system -> sensor noise -> A/D, with limits, in the step interface.

    Parameters
    ----------
    transfer_system : TransferSystem
        The physics.
    dac, adc_x, adc_f : Converter
        Command D/A, displacement A/D and force A/D converters.
    noise_x, noise_f : BandLimitedNoise
        Sensor noise on displacement and force (one channel per actuator).
    limits : Limits
        Actuator limits; a run that reaches one is void.
    quantize : bool
        Apply the converters (False: pass values through).
    noise : bool
        Add sensor noise (False: none).

    Attributes
    ----------
    void : bool
        True once a limit was reached.
    void_reason : str or None
        The first limit reached, with the step index and time.
    true_x, true_f
        Noise-free displacement and force at the end of the last sample.
    k : int
        Samples taken since :meth:`reset`.
    """

    def __init__(self, transfer_system: TransferSystem, *, dac: Converter, adc_x: Converter,
                 adc_f: Converter, noise_x: BandLimitedNoise, noise_f: BandLimitedNoise,
                 limits: Limits, quantize: bool = True, noise: bool = True) -> None:
        if not isinstance(transfer_system, TransferSystem):
            raise ValueError("transfer_system must be an rths.emulator.TransferSystem")
        for name, obj, kind in (("dac", dac, Converter), ("adc_x", adc_x, Converter),
                                ("adc_f", adc_f, Converter), ("noise_x", noise_x, BandLimitedNoise),
                                ("noise_f", noise_f, BandLimitedNoise), ("limits", limits, Limits)):
            if not isinstance(obj, kind):
                raise ValueError(f"{name} must be a {kind.__name__}, got {type(obj).__name__}")
        n = transfer_system.n_actuators
        if noise and (noise_x.channels != n or noise_f.channels != n):
            raise ValueError(f"noise_x and noise_f need channels={n}, one per actuator")
        self.transfer_system = transfer_system
        self.dac, self.adc_x, self.adc_f = dac, adc_x, adc_f
        self.noise_x, self.noise_f = noise_x, noise_f
        self.limits = limits
        self.quantize = bool(quantize)
        self.noise = bool(noise)
        self.dt = transfer_system.dt
        self.n_actuators = n
        self.reset()

    #: an emulated setup is never late and has no wire latency (the setup interface of real time)
    late = False
    latency = float("nan")
    #: the physics is in this process: a step is one call (rths.seams.ExperimentalSetup)
    split_step = False

    def reset(self, period: float = 0.0) -> None:  # noqa: ARG002 - no clock: lockstep and real time alike
        """Return the physics to rest and restart the noise sequences."""
        self.transfer_system.reset()
        self.noise_x.reset()
        self.noise_f.reset()
        zero = 0.0 if self.n_actuators == 1 else np.zeros(self.n_actuators)
        self.void = False
        self.void_reason: str | None = None
        self.k = 0
        self.true_x = self.true_f = zero
        self._last = (zero, zero)
        self._ctrl = zero
        one = self.n_actuators == 1
        q = self.quantize
        ident = lambda value: value  # noqa: E731
        self._dac = (self.dac.quantize if one else self.dac.convert) if q else ident
        self._adc_x = (self.adc_x.quantize if one else self.adc_x.convert) if q else ident
        self._adc_f = (self.adc_f.quantize if one else self.adc_f.convert) if q else ident
        zero_noise = lambda: 0.0  # noqa: E731
        self._nx = self.noise_x.next if self.noise else zero_noise
        self._nf = self.noise_f.next if self.noise else zero_noise

    def step(self, ctrl):
        """Command ``ctrl`` (m) for one sample; return the measured ``(xm, fm)`` at its end."""
        if self.void:
            return self._last
        ts = self.transfer_system
        x, f = ts.step(self._dac(ctrl))
        self.k = k = self.k + 1
        self.true_x, self.true_f = x, f
        reason = self.limits.check(x, ts.velocity, f)
        if reason is not None:
            self.void = True
            self.void_reason = f"void at step {k} (t = {k * self.dt:.6f} s): {reason}"
        self._last = out = (self._adc_x(x + self._nx()), self._adc_f(f + self._nf()))
        return out

    def command(self, ctrl) -> None:
        """First half of :meth:`step`: the command of the coming sample (held until :meth:`measure`)."""
        self._ctrl = ctrl

    def measure(self, deadline: float | None = None):  # noqa: ARG002 - the physics never misses a deadline
        """Second half of :meth:`step`: run the sample with the last :meth:`command`."""
        return self.step(self._ctrl)

    def auxiliary(self, aux) -> None:
        """Auxiliary commands for the coming sample, to the transfer system's devices."""
        self.transfer_system.auxiliary(aux)

    def truth(self):
        """Noise-free ``(x, f)`` at the end of the last sample."""
        return self.true_x, self.true_f

    def close(self) -> None:
        """Nothing to release (the setup interface of a CAN setup, which has a bus to close)."""

    def hold(self) -> str:
        """Soft abort: the physics stops where it is (an emulated setup has no device state machine)."""
        return "HOLD"

    def ideal_sensor_error(self, xd) -> np.ndarray:
        """Sensor error of an ideal actuator (x = x_d) through this measurement chain.

        Restarts the displacement noise and returns ``A/D(x_d + n) - x_d`` sample by sample: the
        error whose NRMS is ``J2_floor`` (Silva et al. 2020).  With the seed of an emulator behind
        the CAN wire this is that emulator's own noise sequence, so the floor is known even
        though the true displacement stays behind the wire.

        Parameters
        ----------
        xd : array_like, shape (n,) or (n, actuators)
            Desired displacement (m).
        """
        xd = np.asarray(xd, dtype=float)
        self.noise_x.reset()
        adc = self.adc_x.convert if self.quantize else (lambda v: v)
        noise = self.noise_x.samples(xd.shape[0]).reshape(xd.shape) if self.noise else 0.0
        return adc(xd + noise) - xd


def benchmark_setup(params: ServoHydraulicParams = BENCHMARK_PARAMS, dt: float = 1 / 4096,
                    seed=0, noise: bool = True, quantize: bool = True, *,
                    transfer_system: TransferSystem | None = None,
                    limits: Limits | None = None, literal_force_range: bool = False) -> EmulatedSetup:
    """The benchmark's experimental setup (its section 2).

    18-bit converters over +/-3.8 V (7.89 mm/V, 1096 N/V), noise RMS 1.6e-5 m and 2.18 N, limits
    7 mm, 0.3 m/s, 8900 N.

    The force channel: taken literally, 18 bits over +/-3.8 V at 1096 N/V saturate at 4165 N, less
    than half the actuator's 8900 N capacity, and the benchmark's own El Centro runs reach 5-6.5 kN,
    so the force fed back to the numerical substructure would be clipped.  A lab sets the
    load-cell range to cover the actuator, so by default the force A/D keeps the benchmark's
    resolution (LSB 0.0318 N) over a range that covers the force limit (20 bits over +/-15.2 V,
    +/-16.7 kN).  ``literal_force_range=True`` restores the saturating 18-bit channel.

    Parameters
    ----------
    params : ServoHydraulicParams
        Plant of the default :class:`LinearTransferSystem` (ignored when ``transfer_system`` is given).
    dt : float
        Sample period (s).
    seed : int or None
        Seed of the sensor noise; displacement and force get independent streams spawned from it.
    noise, quantize : bool
        Switch sensor noise and converter quantisation on or off.
    transfer_system : TransferSystem, optional
        Use this physics instead (e.g. a :class:`PhysicalTransferSystem` or several actuators).
    limits : Limits, optional
        Default: the benchmark's.
    literal_force_range : bool
        Saturate the force reading at +/-3.8 V x 1096 N/V = 4165 N as the literal benchmark
        numbers would (default False: same LSB, range beyond the force limit).
    """
    ts = LinearTransferSystem(params, dt) if transfer_system is None else transfer_system
    n = ts.n_actuators
    sx, sf = np.random.SeedSequence(seed).spawn(2)
    return EmulatedSetup(
        ts,
        dac=Converter(18, FULL_SCALE_V, DISPLACEMENT_M_PER_V),
        adc_x=Converter(18, FULL_SCALE_V, DISPLACEMENT_M_PER_V),
        adc_f=Converter(18, FULL_SCALE_V, FORCE_N_PER_V) if literal_force_range else Converter(20, 15.2, FORCE_N_PER_V),
        noise_x=BandLimitedNoise(NOISE_RMS_X, sx, channels=n),
        noise_f=BandLimitedNoise(NOISE_RMS_F, sf, channels=n),
        limits=Limits() if limits is None else limits,
        quantize=quantize,
        noise=noise,
    )
