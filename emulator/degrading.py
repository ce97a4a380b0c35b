"""A frame specimen whose storey stiffness degrades during the test, behind the benchmark actuators.

The nonlinear study of Phillips & Spencer (NSEL report 028, 2011, §7.1) asks how a model-based
multi-actuator controller, designed from an identification of the undamaged specimen, copes when
the specimen softens during the test.  Here the specimen is a shear frame (storey ``i`` joins
floor ``i - 1``, or the ground, to floor ``i``) whose storey stiffnesses lose a fraction
``d_i`` of their initial value,

    k_i = k_i,0 (1 - d_i),

with the damage ``d_i`` given by a :class:`StiffnessDegradation` law: a schedule in time, or a
growth with the cumulative absolute drift of the storey ``D_i = integral |d(delta_i)/dt| dt``
(the storey's total travel), ``d_i = loss (1 - exp(-D_i / drift_scale))``: a low-cycle damage
that grows with every excursion and saturates at ``loss``.  Mass and damping do not change.

:class:`DegradingTransferSystem` couples the frame to the benchmark servo-hydraulic actuators
(the equations of :class:`~rths.emulator.transfer_system.LinearTransferSystem`) and drops into
:class:`~rths.emulator.setup.EmulatedSetup`.  Over one sample the system is linear with the
stiffness held: each step is the exact zero-order-hold discretisation for the current
stiffness (that of ``LinearTransferSystem``), recomputed whenever a storey's stiffness has moved
by more than ``refresh`` (a fraction of its initial value) since the last discretisation, and
the damage is updated from the displacements at the end of every sample.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .specimen import Specimen
from .transfer_system import BENCHMARK_PARAMS, LinearTransferSystem, ServoHydraulicParams, TransferSystem, as_param_list

__all__ = ["StiffnessDegradation", "DegradingFrame", "DegradingTransferSystem"]


@dataclass(frozen=True)
class StiffnessDegradation:
    """The damage law ``d_i`` of every storey (a fraction of the initial stiffness lost).

    Parameters
    ----------
    kind : {"drift", "time"}
        ``"drift"``: ``d_i = loss (1 - exp(-D_i / drift_scale))`` with ``D_i`` the cumulative
        absolute drift of storey ``i``; ``"time"``: ``d_i = loss`` times a linear ramp from 0 at
        ``start_s`` to 1 at ``end_s`` (the same for every storey).
    loss : float
        Largest stiffness loss, in [0, 1).
    drift_scale : float
        Cumulative drift (m) at which the drift law reaches 63 % of ``loss``.
    start_s, end_s : float
        The ramp of the time law (s).
    """

    kind: str = "drift"
    loss: float = 0.3
    drift_scale: float = 0.05
    start_s: float = 0.0
    end_s: float = 10.0

    def __post_init__(self) -> None:
        if self.kind not in ("drift", "time"):
            raise ValueError(f"degradation kind must be 'drift' or 'time', got {self.kind!r}")
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"degradation loss must be a fraction in [0, 1), got {self.loss!r}")
        if not self.drift_scale > 0:
            raise ValueError(f"degradation drift_scale must be a positive drift in m, got {self.drift_scale!r}")
        if not self.end_s > self.start_s >= 0:
            raise ValueError(f"degradation needs 0 <= start_s < end_s, got {self.start_s!r}, {self.end_s!r}")

    def damage(self, t: float, cumulative_drift: np.ndarray) -> np.ndarray:
        """``d_i`` at time ``t`` (s) for the cumulative drifts ``D_i`` (m) of every storey."""
        cum = np.asarray(cumulative_drift, dtype=float)
        if self.kind == "time":
            ramp = min(max((t - self.start_s) / (self.end_s - self.start_s), 0.0), 1.0)
            return np.full(cum.shape, self.loss * ramp)
        return self.loss * (1.0 - np.exp(-cum / self.drift_scale))


@dataclass(frozen=True, eq=False)
class DegradingFrame:
    """A shear frame at the actuator DOFs: floor masses, damping matrix, initial storey stiffnesses.

    Parameters
    ----------
    M, C : array_like, (n, n)
        Mass and damping at the floors (unchanged by the damage).
    storey_stiffness : sequence of n floats
        Initial stiffness of every storey (N/m); storey 0 joins floor 0 to the ground.
    """

    M: np.ndarray
    C: np.ndarray
    storey_stiffness: tuple

    def __post_init__(self) -> None:
        k = np.asarray(self.storey_stiffness, dtype=float).ravel()
        if k.size == 0 or np.any(~np.isfinite(k)) or np.any(k <= 0):
            raise ValueError(f"storey_stiffness must be positive stiffnesses in N/m, got {self.storey_stiffness!r}")
        sp = Specimen(self.M, self.C, self.stiffness(np.zeros(k.size), k))
        object.__setattr__(self, "storey_stiffness", tuple(k.tolist()))
        object.__setattr__(self, "M", sp.M)
        object.__setattr__(self, "C", sp.C)

    @property
    def n(self) -> int:
        return len(self.storey_stiffness)

    def stiffness(self, damage, k0=None) -> np.ndarray:
        """The stiffness matrix with storey stiffnesses ``k0 (1 - damage)``."""
        from rths.structures.models import shear_building_stiffness

        k = (np.asarray(self.storey_stiffness if k0 is None else k0, dtype=float)
             * (1.0 - np.asarray(damage, dtype=float)))
        return shear_building_stiffness(k)

    def specimen(self, damage=None) -> Specimen:
        """The :class:`Specimen` with the given storey damage (default: undamaged)."""
        return Specimen(self.M, self.C, self.stiffness(np.zeros(self.n) if damage is None else damage))

    def drifts(self, x: np.ndarray) -> np.ndarray:
        """Storey drifts ``x_i - x_{i-1}`` (``x_{-1}`` = 0, the ground)."""
        x = np.asarray(x, dtype=float)
        return x - np.concatenate([[0.0], x[:-1]])


class DegradingTransferSystem(TransferSystem):
    """Benchmark actuators on a :class:`DegradingFrame` (module notes).

    Parameters
    ----------
    frame : DegradingFrame
        The specimen, one actuator per floor.
    degradation : StiffnessDegradation
        The damage law.
    params : ServoHydraulicParams or sequence of them
        The actuators (their ``me, ce, ke`` are not used: the frame is the specimen).
    dt : float
        Sample period (s).
    refresh : float
        Rediscretise when a storey's stiffness has moved by more than this fraction of its
        initial value (default 1e-3; 0 rediscretises at every change).

    Attributes
    ----------
    damage : ndarray
        Current ``d_i`` of every storey.
    discretised_damage : ndarray
        The damage the current discretisation was built for.
    cumulative_drift : ndarray
        ``D_i`` (m).
    refreshes : int
        Discretisations since :meth:`reset`.
    """

    def __init__(self, frame: DegradingFrame, degradation: StiffnessDegradation,
                 params: ServoHydraulicParams | Sequence[ServoHydraulicParams] | None = None,
                 dt: float = 1 / 4096, refresh: float = 1e-3) -> None:
        if not isinstance(frame, DegradingFrame):
            raise ValueError(f"frame must be a DegradingFrame, got {type(frame).__name__}")
        if not isinstance(degradation, StiffnessDegradation):
            raise ValueError(f"degradation must be a StiffnessDegradation, got {type(degradation).__name__}")
        if not refresh >= 0:
            raise ValueError(f"refresh must be a non-negative stiffness fraction, got {refresh!r}")
        n = frame.n
        self.params = as_param_list([BENCHMARK_PARAMS] * n if params is None else params, ServoHydraulicParams)
        if len(self.params) != n:
            raise ValueError(f"{len(self.params)} actuator parameter sets for a {n}-storey frame: give one per floor")
        self.frame = frame
        self.degradation = degradation
        self.refresh = float(refresh)
        self.n_actuators = n
        self.dt = LinearTransferSystem(self.params, dt, frame.specimen()).dt  # validates dt
        self.reset()

    def _discretise(self, damage: np.ndarray) -> None:
        lts = LinearTransferSystem(self.params, self.dt, self.frame.specimen(damage))
        self._M = np.hstack([lts.Ad, lts.Bd])
        self._lts = lts
        self.discretised_damage = damage.copy()
        self.refreshes += 1

    def reset(self) -> None:
        n = self.n_actuators
        self.k = 0
        self.refreshes = 0
        self.damage = np.zeros(n)
        self.cumulative_drift = np.zeros(n)
        self._drift = np.zeros(n)
        self._discretise(self.damage)
        self._z = np.zeros(6 * n)

    def step(self, u):
        n = self.n_actuators
        if np.shape(u) not in ((), (n,)):
            raise ValueError(f"u must hold {n} commands (one per actuator), got shape {np.shape(u)}")
        z = self._z
        z[5 * n:] = u
        z[:5 * n] = self._M @ z
        self.k += 1
        x = z[3 * n:4 * n]
        drift = self.frame.drifts(x)
        self.cumulative_drift += np.abs(drift - self._drift)
        self._drift = drift
        self.damage = self.degradation.damage(self.k * self.dt, self.cumulative_drift)
        if np.any(np.abs(self.damage - self.discretised_damage) > self.refresh):
            self._discretise(self.damage)
        return x.copy(), z[2 * n:3 * n].copy()

    @property
    def state(self) -> np.ndarray:
        """``[Q, Q', f_e, x, v]`` (blocks of ``n_actuators``), as LinearTransferSystem."""
        return self._z[: 5 * self.n_actuators].copy()

    def _block(self, i: int) -> np.ndarray:
        n = self.n_actuators
        return self._z[i * n:(i + 1) * n].copy()

    @property
    def displacement(self):
        return self._block(3)

    @property
    def force(self):
        return self._block(2)

    @property
    def velocity(self):
        return self._block(4)

    @property
    def acceleration(self):
        sp = self._lts.specimen
        return sp.M_inv @ (self._block(2) - sp.C @ self._block(4) - sp.K @ self._block(3))

    @property
    def stiffness_factor(self) -> np.ndarray:
        """``1 - d_i``: the current storey stiffness over the initial one."""
        return 1.0 - self.damage
