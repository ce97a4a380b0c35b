"""Hysteretic (Bouc-Wen) storeys for nonlinear numerical substructures.

The Bouc-Wen model (Bouc 1967; Wen 1976) writes the restoring force of a storey with drift
``u`` as a linear part plus a hysteretic part::

    f = alpha k0 u + (1 - alpha) k0 dy z,

where the dimensionless hysteretic variable ``z`` obeys, in time::

    dy z' = A u' - beta |u'| |z|^(n-1) z - gamma u' |z|^n.

Because the right-hand side is homogeneous of degree one in ``u'``, the law is rate
independent: along a drift increment of constant sign ``s = sign(du)`` it is the ODE in drift::

    dz/du = (A - |z|^n (gamma + beta s sign(z))) / dy,

which this module integrates with sub-stepped classical RK4, so that large drift increments stay
accurate. Under monotonic loading ``z`` tends to the ultimate value ``(A / (beta + gamma))^(1/n)``;
at ``z = 0`` the tangent stiffness is ``k0 (alpha + (1 - alpha) A)`` (``k0`` for ``A = 1``).

References
----------
.. [1] R. Bouc, "Forced vibration of mechanical systems with hysteresis", Proc. 4th Conf. on
   Nonlinear Oscillations, Prague, 1967.
.. [2] Y.-K. Wen, "Method for random vibration of hysteretic systems", J. Eng. Mech. Div. ASCE
   102(2), 249-263, 1976.
.. [3] F. Ikhouane and J. Rodellar, *Systems with Hysteresis: Analysis, Identification and
   Control using the Bouc-Wen Model*, Wiley, 2007 (normalised form, ultimate value of z).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .models import LinearStructure, modal_damping, rayleigh_damping, shear_building_stiffness

__all__ = ["BoucWenStorey", "HystereticShearBuilding", "drift_matrix"]


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


class BoucWenStorey:
    """A Bouc-Wen hysteretic storey (Bouc 1967; Wen 1976).

    Parameters
    ----------
    k0 : float
        Initial (elastic) stiffness in N/m.
    alpha : float
        Post-yield to initial stiffness ratio, 0 <= alpha <= 1 (1 is linear).
    dy : float
        Yield drift in m: the scaling of ``z`` (the hysteretic force is
        ``(1 - alpha) k0 dy z``).
    A, beta, gamma, n : float
        Shape parameters: ``A > 0``; ``beta + gamma > 0`` (a bounded ``z``); ``n >= 1`` is the
        sharpness of the elastic-plastic transition. Default ``A = 1, beta = gamma = 0.5, n = 1``.
    max_substep : float
        Largest RK4 drift sub-step as a fraction of ``dy / n`` (default 0.02).

    Notes
    -----
    Step interface: ``reset()``, then ``force = step(drift)`` once per sample; ``step``
    integrates ``z`` over the increment from the last committed drift and commits it.
    ``trial(drift)`` gives the force without committing.
    """

    def __init__(self, k0: float, alpha: float, dy: float, A: float = 1.0, beta: float = 0.5,
                 gamma: float = 0.5, n: float = 1.0, max_substep: float = 0.02) -> None:
        self.k0 = _positive("k0", k0)
        self.dy = _positive("dy", dy)
        self.A = _positive("A", A)
        self.n = float(n)
        if not (math.isfinite(self.n) and self.n >= 1.0):
            raise ValueError(f"n must be >= 1 (sharpness of the transition), got {n!r}")
        self.alpha = float(alpha)
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1] (post-yield stiffness ratio), got {alpha!r}")
        self.beta, self.gamma = float(beta), float(gamma)
        if not (math.isfinite(self.beta) and math.isfinite(self.gamma)) or self.beta + self.gamma <= 0:
            raise ValueError(f"beta + gamma must be positive for a bounded z, got beta={beta!r}, "
                             f"gamma={gamma!r}")
        self.max_substep = _positive("max_substep", max_substep)
        self.reset()

    # -- state -----------------------------------------------------------------------------
    def reset(self, drift: float = 0.0, z: float = 0.0) -> None:
        """Set the committed drift and hysteretic variable (default: virgin state)."""
        self.u = float(drift)
        self.z = float(z)
        self._dir = 0.0

    @property
    def z_ultimate(self) -> float:
        """Ultimate hysteretic variable under monotonic loading, ``(A/(beta+gamma))^(1/n)``."""
        return (self.A / (self.beta + self.gamma)) ** (1.0 / self.n)

    @property
    def yield_force(self) -> float:
        """``k0 dy`` (the force scale of the hysteretic part)."""
        return self.k0 * self.dy

    # -- law -------------------------------------------------------------------------------
    def dz_du(self, z: float, direction: float) -> float:
        """Slope ``dz/du`` at ``z`` for a drift increment of sign ``direction``."""
        s = 1.0 if direction >= 0 else -1.0
        az = abs(z) ** self.n
        sz = 1.0 if z > 0 else (-1.0 if z < 0 else 0.0)
        return (self.A - az * (self.gamma + self.beta * s * sz)) / self.dy

    def _rk4(self, z: float, h: float, s: float) -> float:
        f = self.dz_du
        k1 = f(z, s)
        k2 = f(z + 0.5 * h * k1, s)
        k3 = f(z + 0.5 * h * k2, s)
        k4 = f(z + h * k3, s)
        return z + h * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0

    def _advance(self, z: float, du: float) -> float:
        """Integrate dz/du over ``du`` with RK4 sub-steps of at most ``max_substep dy / n``.

        The law has a kink at ``z = 0`` (``sign(z)``); a sub-step that crosses it is split at
        the crossing (secant plus one Newton correction) so that RK4 keeps its order.
        """
        if du == 0.0:
            return z
        h_max = self.max_substep * self.dy / self.n
        m = max(1, int(math.ceil(abs(du) / h_max)))
        h = du / m
        s = 1.0 if du > 0 else -1.0
        for _ in range(m):
            z_new = self._rk4(z, h, s)
            if z != 0.0 and z * z_new < 0.0:
                h1 = h * z / (z - z_new)
                z_mid = self._rk4(z, h1, s)
                h1 = min(max(h1 - z_mid / self.dz_du(z_mid, s), 0.0), h) if s > 0 else \
                    max(min(h1 - z_mid / self.dz_du(z_mid, s), 0.0), h)
                z_mid = self._rk4(z, h1, s)
                z_new = self._rk4(z_mid, h - h1, s)
            z = z_new
        return z

    def force_of(self, drift: float, z: float) -> float:
        """``alpha k0 u + (1 - alpha) k0 dy z``."""
        return self.alpha * self.k0 * drift + (1.0 - self.alpha) * self.k0 * self.dy * z

    def hysteretic_force(self, z: float | None = None) -> float:
        """The hysteretic part ``(1 - alpha) k0 dy z`` (committed ``z`` by default)."""
        return (1.0 - self.alpha) * self.k0 * self.dy * (self.z if z is None else z)

    def trial(self, drift: float) -> tuple[float, float]:
        """Force and ``z`` at ``drift`` from the committed state, without committing."""
        z = self._advance(self.z, float(drift) - self.u)
        return self.force_of(float(drift), z), z

    def step(self, drift: float) -> float:
        """Advance to ``drift``, commit, and return the storey force in N."""
        drift = float(drift)
        du = drift - self.u
        self.z = self._advance(self.z, du)
        if du != 0.0:
            self._dir = 1.0 if du > 0 else -1.0
        self.u = drift
        return self.force_of(drift, self.z)

    def tangent(self, direction: float | None = None) -> float:
        """Tangent stiffness ``df/du`` at the committed state in N/m.

        ``direction`` is the sign of the next drift increment; by default the last one (or
        loading away from zero when the storey has not moved).
        """
        d = self._dir if direction is None else float(direction)
        if d == 0.0:
            d = 1.0 if self.z >= 0 else -1.0
        return self.alpha * self.k0 + (1 - self.alpha) * self.k0 * self.dy * self.dz_du(self.z, d)


Storey = float | BoucWenStorey


def drift_matrix(n: int) -> np.ndarray:
    """``T`` with storey drifts ``d = T x`` (floor 1 over the ground); floor forces ``T.T f``."""
    T = np.eye(n)
    T[np.arange(1, n), np.arange(n - 1)] = -1.0
    return T


class HystereticShearBuilding:
    """A shear building whose storeys are linear springs or Bouc-Wen storeys.

    The equation of motion is split for the integrators of ``rths.structures.integrators``,
    ``M a + C v + K_lin x + r_nl(x) = p``: ``K_lin`` holds the linear storeys and the linear
    part ``alpha k0`` of every Bouc-Wen storey; ``r_nl`` the hysteretic parts
    ``(1 - alpha) k0 dy z`` mapped to floor DOFs, so that the integrator can add it to the
    measured-force term ``r``.

    Parameters
    ----------
    masses : sequence of n floats
        Floor masses in kg (floor 1 first, above the ground storey).
    storeys : sequence of n items
        A storey stiffness in N/m (linear) or a `BoucWenStorey`; storey 1 joins floor 1 to the
        ground.
    zeta : float or sequence, optional
        Damping ratio (scalar or per mode) of the linear damping, built on the *initial*
        stiffness ``K0`` (all Bouc-Wen storeys at ``k0``). Default 0.
    damping : {"modal", "rayleigh"}
        How ``zeta`` becomes ``C``.
    """

    def __init__(self, masses: Sequence[float], storeys: Sequence[Storey],
                 zeta: float | Sequence[float] = 0.0, damping: str = "modal") -> None:
        m = np.asarray(masses, dtype=float).ravel()
        if m.size == 0 or np.any(m <= 0) or not np.all(np.isfinite(m)):
            raise ValueError(f"masses must be positive floor masses in kg, got {masses}")
        if len(storeys) != m.size:
            raise ValueError(f"storeys must have one entry per floor ({m.size}), got {len(storeys)}")
        self.storeys = list(storeys)
        self.nonlinear = [i for i, s in enumerate(self.storeys) if isinstance(s, BoucWenStorey)]
        k_lin = [s.alpha * s.k0 if isinstance(s, BoucWenStorey) else float(s) for s in self.storeys]
        k_0 = [s.k0 if isinstance(s, BoucWenStorey) else float(s) for s in self.storeys]
        if any(not math.isfinite(k) or k < 0 for k in k_lin):
            raise ValueError(f"linear storey stiffnesses must be finite and >= 0, got {k_lin}")
        n = m.size
        self.M = np.diag(m)
        self.T = drift_matrix(n)
        self.K_lin = self.T.T @ np.diag(k_lin) @ self.T
        self.K0 = shear_building_stiffness(k_0)
        if damping == "modal":
            self.C = modal_damping(self.M, self.K0, zeta)
        elif damping == "rayleigh":
            self.C = rayleigh_damping(self.M, self.K0, zeta)
        else:
            raise ValueError(f"damping must be 'modal' or 'rayleigh', got {damping!r}")
        self.reset()

    @property
    def ndof(self) -> int:
        """Number of floors (DOFs)."""
        return int(self.M.shape[0])

    def linear_part(self) -> LinearStructure:
        """``LinearStructure(M, C, K_lin)``, what the integrator is built on."""
        return LinearStructure(self.M, self.C, self.K_lin)

    def initial_structure(self) -> LinearStructure:
        """``LinearStructure(M, C, K0)``: the structure before any yielding."""
        return LinearStructure(self.M, self.C, self.K0)

    def reset(self) -> None:
        """Return every Bouc-Wen storey to the virgin state."""
        for i in self.nonlinear:
            self.storeys[i].reset()
        self._last_x = np.zeros(self.ndof)

    def restoring_force(self, x: object) -> np.ndarray:
        """Advance the Bouc-Wen storeys to floor displacements ``x`` and commit.

        Returns
        -------
        r_nl : ndarray, shape (n,)
            Hysteretic storey forces mapped to floor DOFs, ``T.T f_h``.
        """
        x = np.asarray(x, dtype=float).ravel()
        if x.shape != (self.ndof,):
            raise ValueError(f"x must have {self.ndof} floor displacements, got shape {x.shape}")
        self._last_x = x.copy()
        d = self.T @ x
        f = np.zeros(self.ndof)
        for i in self.nonlinear:
            s = self.storeys[i]
            s.step(d[i])
            f[i] = s.hysteretic_force()
        return self.T.T @ f

    def trial_restoring_force(self, x: object) -> np.ndarray:
        """Like `restoring_force` but without committing (for iterations within a step)."""
        x = np.asarray(x, dtype=float).ravel()
        if x.shape != (self.ndof,):
            raise ValueError(f"x must have {self.ndof} floor displacements, got shape {x.shape}")
        d = self.T @ x
        f = np.zeros(self.ndof)
        for i in self.nonlinear:
            s = self.storeys[i]
            _, z = s.trial(d[i])
            f[i] = s.hysteretic_force(z)
        return self.T.T @ f

    def storey_forces(self) -> np.ndarray:
        """Total storey shear forces in N (linear plus hysteretic) at the last committed ``x``."""
        k_lin = np.array([s.alpha * s.k0 if isinstance(s, BoucWenStorey) else float(s)
                          for s in self.storeys])
        f = k_lin * (self.T @ self._last_x)
        for i in self.nonlinear:
            f[i] += self.storeys[i].hysteretic_force()
        return f

    def tangent_stiffness(self) -> np.ndarray:
        """Tangent stiffness at the committed state: ``K_lin`` plus the hysteretic tangents."""
        kt = np.zeros(self.ndof)
        for i in self.nonlinear:
            s = self.storeys[i]
            kt[i] = s.tangent() - s.alpha * s.k0
        return self.K_lin + self.T.T @ np.diag(kt) @ self.T
