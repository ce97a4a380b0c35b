"""Safety limits of the actuators: stroke, velocity, force.

The virtual RTHS benchmark (Silva et al., MSSP 2020; its section 2) declares a run void
when the actuator reaches its force capacity (8900 N), its stroke (+/-7 mm) or its velocity
(300 mm/s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Limits", "BENCHMARK_LIMITS"]


@dataclass(frozen=True)
class Limits:
    """Actuator limits; :meth:`check` names the first one reached.

    Parameters
    ----------
    stroke : float
        Largest ``|x|`` (m).
    velocity : float
        Largest ``|x'|`` (m/s).
    force : float
        Largest ``|f|`` (N).
    """

    stroke: float = 7e-3
    velocity: float = 0.3
    force: float = 8900.0

    def __post_init__(self) -> None:
        for name in ("stroke", "velocity", "force"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"Limits.{name} must be positive (use float('inf') for none), got {value!r}")

    def check(self, x, v, f) -> str | None:
        """Return why ``(x, v, f)`` violates the limits, or None.

        A limit is violated when ``|value| >= limit`` (the benchmark voids a run that *reaches*
        8900 N).  Checked in the order stroke, velocity, force; floats or arrays (one entry per
        actuator).

        Returns
        -------
        str or None
            e.g. ``"force |f| = 8912.0 N reached the limit 8900.0 N"`` (with ``at actuator j``
            for several actuators).
        """
        if type(x) is float or np.ndim(x) == 0:
            if -self.stroke < x < self.stroke and -self.velocity < v < self.velocity and -self.force < f < self.force:
                return None
        elif (np.abs(x).max() < self.stroke and np.abs(v).max() < self.velocity
              and np.abs(f).max() < self.force):
            # several actuators within limits (the per-sample case): one pass per quantity; a
            # NaN fails the comparison and gets the named message below
            return None
        for label, unit, scale, value, limit in (
            ("stroke |x|", "mm", 1e3, x, self.stroke),
            ("velocity |v|", "mm/s", 1e3, v, self.velocity),
            ("force |f|", "N", 1.0, f, self.force),
        ):
            mag = np.abs(np.asarray(value, dtype=float))
            if np.any(mag >= limit) or np.any(np.isnan(mag)):
                where = ""
                if mag.ndim:
                    j = int(np.argmax(np.where(np.isnan(mag), np.inf, mag)))
                    mag, where = mag[j], f" at actuator {j}"
                return (f"{label} = {float(mag) * scale:.6g} {unit} reached the limit "
                        f"{limit * scale:.6g} {unit}{where}")
        return None


#: The benchmark's limits.
BENCHMARK_LIMITS = Limits()
