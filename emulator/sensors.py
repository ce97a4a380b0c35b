"""Sensors and converters of the emulated lab: D/A and A/D converters, band-limited sensor noise.

The virtual RTHS benchmark (Silva et al., MSSP 2020; its section 2) models 18-bit
converters over +/-3.8 V, with 7.89 mm/V on displacement and 1096 N/V on force, and adds
band-limited white noise at the 4096 Hz sample rate with RMS 1.6e-5 m (displacement) and
2.18 N (force) to the measurements.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "Converter",
    "BandLimitedNoise",
    "DISPLACEMENT_M_PER_V",
    "FULL_SCALE_V",
    "FORCE_N_PER_V",
    "NOISE_RMS_X",
    "NOISE_RMS_F",
]

#: Benchmark scalings (its section 2).
DISPLACEMENT_M_PER_V = 7.89e-3
#: Half range (V) of the benchmark's 18-bit converters: +/-3.8 V.
FULL_SCALE_V = 3.8
FORCE_N_PER_V = 1096.0
#: Benchmark sensor-noise RMS at 4096 Hz (its section 2).
NOISE_RMS_X = 1.6e-5
NOISE_RMS_F = 2.18


class Converter:
    """A bipolar D/A or A/D converter with a linear scaling to engineering units.

    A value ``y`` (engineering units) becomes the voltage ``y / units_per_volt``, is rounded to
    the nearest of the ``2**bits`` two's-complement codes ``-2**(bits-1) .. 2**(bits-1) - 1``
    (LSB ``2 * full_scale_v / 2**bits`` volt) and is read back in engineering units.  Values
    beyond the range saturate at the end codes (so the largest value is one LSB below
    ``+full_scale_v``).  Rounding is to nearest (ties to even), so the quantisation error lies in
    ``[-LSB/2, +LSB/2]``.

    Parameters
    ----------
    bits : int
        Resolution (18 for the benchmark).
    full_scale_v : float
        Half range in volt (3.8: the range is +/-3.8 V).
    units_per_volt : float
        Engineering units per volt (7.89e-3 m/V or 1096 N/V for the benchmark).

    Examples
    --------
    >>> adc = Converter(units_per_volt=DISPLACEMENT_M_PER_V)
    >>> adc.lsb  # metres
    2.287...e-07
    """

    def __init__(self, bits: int = 18, full_scale_v: float = 3.8, units_per_volt: float = 1.0) -> None:
        if not (isinstance(bits, int) and 2 <= bits <= 32):
            raise ValueError(f"bits must be an integer between 2 and 32, got {bits!r}")
        if not (np.isfinite(full_scale_v) and full_scale_v > 0):
            raise ValueError(f"full_scale_v must be a positive voltage, got {full_scale_v!r}")
        if not (np.isfinite(units_per_volt) and units_per_volt > 0):
            raise ValueError(f"units_per_volt must be a positive scaling, got {units_per_volt!r}")
        self.bits = bits
        self.full_scale_v = float(full_scale_v)
        self.units_per_volt = float(units_per_volt)
        #: LSB in volt and in engineering units
        self.lsb_v = 2.0 * self.full_scale_v / 2 ** bits
        self.lsb = self.lsb_v * self.units_per_volt
        self.code_min = -(2 ** (bits - 1))
        self.code_max = 2 ** (bits - 1) - 1
        #: smallest and largest representable values (engineering units)
        self.min_value = self.code_min * self.lsb
        self.max_value = self.code_max * self.lsb
        self._inv_lsb = 1.0 / self.lsb

    def __repr__(self) -> str:
        return (f"Converter(bits={self.bits}, full_scale_v={self.full_scale_v}, "
                f"units_per_volt={self.units_per_volt})")

    def to_code(self, value):
        """Integer code(s) for ``value`` (engineering units), rounded and saturated."""
        if np.ndim(value) == 0:
            code = round(float(value) * self._inv_lsb)
            return self.code_max if code > self.code_max else (self.code_min if code < self.code_min else code)
        codes = np.rint(np.asarray(value, dtype=float) * self._inv_lsb)
        return np.clip(codes, self.code_min, self.code_max).astype(np.int64)

    def from_code(self, code):
        """Engineering value(s) of integer code(s)."""
        if np.ndim(code) == 0:
            return int(code) * self.lsb
        return np.asarray(code, dtype=float) * self.lsb

    def quantize(self, value: float) -> float:
        """Fast path of :meth:`convert` for one float."""
        code = round(value * self._inv_lsb)
        if code > self.code_max:
            code = self.code_max
        elif code < self.code_min:
            code = self.code_min
        return code * self.lsb

    def convert(self, value):
        """Quantise and saturate ``value`` (float or array, engineering units)."""
        if np.ndim(value) == 0:
            return self.quantize(float(value))
        # to_code then from_code without the integer round trip (several actuators per sample):
        # the codes are whole numbers within the code range, so the result is the same
        codes = np.rint(np.asarray(value, dtype=float) * self._inv_lsb)
        np.maximum(codes, self.code_min, out=codes)
        np.minimum(codes, self.code_max, out=codes)
        return codes * self.lsb

    __call__ = convert


class BandLimitedNoise:
    """Seeded band-limited white noise, one sample per loop period.

    White Gaussian noise band-limited to the Nyquist frequency of the sample rate, i.e.
    independent normal samples of the given RMS, one per sample (what Simulink's Band-Limited
    White Noise block produces with its sample time equal to the loop period, as in the
    benchmark).  Samples are pre-generated in blocks with a :class:`numpy.random.Generator` so that
    one sample is a list lookup; :meth:`reset` restarts the same sequence.

    Parameters
    ----------
    rms : float
        Standard deviation of each sample (engineering units).
    seed : int or numpy.random.SeedSequence, optional
        Seed of the generator; the same seed gives the same sequence.
    channels : int
        Number of independent channels; ``channels > 1`` returns 1-D arrays.
    block : int
        Samples per channel generated at a time.
    """

    def __init__(self, rms: float, seed=None, *, channels: int = 1, block: int = 4096) -> None:
        if not (np.isfinite(rms) and rms >= 0):
            raise ValueError(f"rms must be a non-negative standard deviation, got {rms!r}")
        if not (isinstance(channels, int) and channels >= 1):
            raise ValueError(f"channels must be a positive integer, got {channels!r}")
        if not (isinstance(block, int) and block >= 1):
            raise ValueError(f"block must be a positive integer, got {block!r}")
        self.rms = float(rms)
        self.channels = channels
        self.block = block
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        """Restart the sequence from the seed."""
        self._rng = np.random.default_rng(self.seed)
        self._buf: list = []
        self._i = 0

    def _refill(self) -> None:
        draw = self._rng.standard_normal((self.block, self.channels)) * self.rms
        self._buf = draw[:, 0].tolist() if self.channels == 1 else list(draw)
        self._i = 0

    def next(self):
        """The next sample (float, or array of ``channels``)."""
        i = self._i
        if i >= len(self._buf):
            self._refill()
            i = 0
        self._i = i + 1
        return self._buf[i]

    __call__ = next

    def samples(self, n: int) -> np.ndarray:
        """The next ``n`` samples as an array (shape ``(n,)`` or ``(n, channels)``)."""
        out = [self.next() for _ in range(n)]
        return np.array(out, dtype=float)
