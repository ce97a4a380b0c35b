"""The specimen: the experimental substructure the actuators push.

The specimen is a linear structure written at the actuator degrees of freedom,

    M x'' + C x' + K x = f_e,

where ``f_e`` holds the actuator forces (one per actuator, the load-cell readings) and ``x`` the
actuator displacements.  The single spring-mass of the virtual RTHS benchmark (Silva et al.,
"Benchmark control problem for real-time hybrid simulation", MSSP 2020) is the 1x1 case
``M = [[me]], C = [[ce]], K = [[ke]]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rths.structures.validation import check_square

__all__ = ["Specimen"]


def _square(name: str, value, n: int | None) -> np.ndarray:
    return check_square(np.atleast_2d(np.asarray(value, dtype=float)), f"specimen {name}", n,
                        not_finite="{name} must be finite, got {arr!r}")


@dataclass(frozen=True, eq=False)
class Specimen:
    """A linear specimen ``M x'' + C x' + K x = f_e`` at the actuator DOFs.

    Parameters
    ----------
    M, C, K : array_like, shape (n, n)
        Mass (kg), damping (N s/m) and stiffness (N/m) matrices at the actuator DOFs.  ``M`` must
        be symmetric positive definite (every actuator DOF carries mass).

    Attributes
    ----------
    n : int
        Number of actuator DOFs.
    M_inv : ndarray
        Inverse of ``M``.
    """

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray

    def __post_init__(self) -> None:
        M = _square("M", self.M, None)
        n = M.shape[0]
        C = _square("C", self.C, n)
        K = _square("K", self.K, n)
        try:
            np.linalg.cholesky(0.5 * (M + M.T))
        except np.linalg.LinAlgError:
            raise ValueError(
                "specimen M must be symmetric positive definite: give every actuator DOF a mass"
            ) from None
        object.__setattr__(self, "M", M)
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "M_inv", np.linalg.inv(M))

    @property
    def n(self) -> int:
        """Number of actuator DOFs."""
        return self.M.shape[0]

    @classmethod
    def sdof(cls, me: float, ce: float, ke: float) -> Specimen:
        """A single spring-mass-damper (the benchmark specimen is ``sdof(29.13, 114.2, 1.19e6)``)."""
        return cls([[me]], [[ce]], [[ke]])

    @classmethod
    def diagonal(cls, me, ce, ke) -> Specimen:
        """Uncoupled spring-masses, one per actuator (sequences of equal length)."""
        return cls(np.diag(np.atleast_1d(me)), np.diag(np.atleast_1d(ce)), np.diag(np.atleast_1d(ke)))
