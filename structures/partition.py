"""Partitioning a reference structure into numerical and experimental substructures.

In a real-time hybrid simulation (RTHS) the reference structure ``(Mr, Cr, Kr)`` is split as

    Mr = Mn + Me,   Cr = Cn + Ce,   Kr = Kn + Ke,

where the experimental part ``(Me, Ce, Ke)`` is a physical specimen attached at the DOFs
``exp_dofs`` and driven by actuators. The numerical substructure is integrated in software,

    Mn a + Cn v + Kn x + Gamma f_m = p,

with the actuator map ``Gamma`` (ndof x n_act, one unit entry per actuator): the desired actuator
displacements are ``x_d = Gamma.T x`` and the measured specimen forces return as
``r = Gamma f_m`` (Nakashima et al. 1992; Carrion & Spencer 2007; Silva et al. 2020 §2).

References
----------
.. [1] M. Nakashima, H. Kato and E. Takaoka, "Development of real-time pseudo dynamic testing",
   Earthquake Eng. Struct. Dyn. 21(1), 79-92, 1992.
.. [2] C. E. Silva, D. Gomez, A. Maghareh, S. J. Dyke and B. F. Spencer Jr., "Benchmark control
   problem for real-time hybrid simulation", Mech. Syst. Signal Process. 135, 106381, 2020.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .models import LinearStructure

__all__ = ["Partition", "split", "earthquake_load", "actuator_map"]


@dataclass(frozen=True, eq=False)
class Partition:
    """A reference structure split into numerical and experimental substructures.

    Attributes
    ----------
    reference : LinearStructure
        The whole structure (the all-numerical reference response comes from it).
    numerical : LinearStructure
        ``reference - experimental`` (positive-definite mass).
    experimental : LinearStructure
        The specimen's matrices embedded at the full DOF set, zero elsewhere
        (``allow_massless=True``).
    exp_dofs : tuple of int
        The DOFs where actuators act, in actuator order.
    Gamma : ndarray, shape (ndof, n_act)
        Actuator map: ``x_d = Gamma.T x``, ``r = Gamma f_m``.
    """

    reference: LinearStructure
    numerical: LinearStructure
    experimental: LinearStructure
    exp_dofs: tuple[int, ...]
    Gamma: np.ndarray

    @property
    def n_act(self) -> int:
        """Number of actuators (experimental DOFs)."""
        return len(self.exp_dofs)

    def desired(self, x: object) -> np.ndarray:
        """Actuator targets ``Gamma.T x`` from numerical displacements ``x``."""
        return self.Gamma.T @ np.asarray(x, dtype=float)

    def restoring(self, f_m: object) -> np.ndarray:
        """Floor forces ``Gamma f_m`` from measured actuator forces ``f_m``."""
        return self.Gamma @ np.atleast_1d(np.asarray(f_m, dtype=float))


def actuator_map(ndof: int, exp_dofs: Sequence[int]) -> np.ndarray:
    """The ``ndof x n_act`` selection matrix with ``Gamma[exp_dofs[j], j] = 1``."""
    G = np.zeros((ndof, len(exp_dofs)))
    for j, d in enumerate(exp_dofs):
        G[d, j] = 1.0
    G.setflags(write=False)
    return G


def _check_dofs(ndof: int, exp_dofs: Sequence[int] | int) -> tuple[int, ...]:
    dofs = (exp_dofs,) if np.ndim(exp_dofs) == 0 else tuple(exp_dofs)
    try:
        out = tuple(int(d) for d in dofs)
    except (TypeError, ValueError):
        raise ValueError(f"exp_dofs must be integer DOF indices, got {exp_dofs!r}") from None
    if not out:
        raise ValueError("exp_dofs must name at least one DOF (zero-based index)")
    bad = [d for d in out if d < 0 or d >= ndof]
    if bad:
        raise ValueError(f"exp_dofs {bad} out of range: DOF indices are zero-based, 0..{ndof - 1}")
    if len(set(out)) != len(out):
        raise ValueError(f"exp_dofs must not repeat a DOF, got {out}")
    return out


def _embed(name: str, a: object, ndof: int, dofs: tuple[int, ...]) -> np.ndarray:
    arr = np.atleast_2d(np.asarray(a, dtype=float))
    if arr.shape == (ndof, ndof):
        return arr
    ne = len(dofs)
    if arr.shape != (ne, ne):
        raise ValueError(f"{name} must be {ne}x{ne} (at exp_dofs) or {ndof}x{ndof} (full), "
                         f"got shape {arr.shape}")
    full = np.zeros((ndof, ndof))
    full[np.ix_(dofs, dofs)] = arr
    return full


def _check_psd(name: str, a: np.ndarray, tol: float = 1e-9) -> None:
    if not np.any(a):
        return
    lam = np.linalg.eigvalsh(0.5 * (a + a.T))
    if lam.min() < -tol * np.max(np.abs(lam)):
        raise ValueError(f"numerical {name} is not positive semi-definite (smallest eigenvalue "
                         f"{lam.min():.4g}): the experimental {name} exceeds the reference's; "
                         f"reduce the specimen's {name} or move it to other DOFs")


def split(reference: LinearStructure, exp_dofs: Sequence[int] | int, Me: object, Ce: object,
          Ke: object) -> Partition:
    """Split ``reference`` into numerical and experimental substructures.

    Parameters
    ----------
    reference : LinearStructure
    exp_dofs : int or sequence of int
        Zero-based DOFs at which the specimen is attached (one actuator each).
    Me, Ce, Ke : array_like
        Specimen mass, damping and stiffness, either ``n_act x n_act`` (at ``exp_dofs``) or
        ``ndof x ndof`` (already embedded).

    Returns
    -------
    Partition

    Raises
    ------
    ValueError
        For bad DOFs or shapes, or when the numerical part would lose its positive-definite
        mass (names the DOFs left massless) or get negative stiffness or damping.
    """
    if not isinstance(reference, LinearStructure):
        raise ValueError(f"reference must be a LinearStructure, got {type(reference).__name__}")
    n = reference.ndof
    dofs = _check_dofs(n, exp_dofs)
    Me_f, Ce_f, Ke_f = (_embed(nm, a, n, dofs) for nm, a in (("Me", Me), ("Ce", Ce), ("Ke", Ke)))
    experimental = LinearStructure(Me_f, Ce_f, Ke_f, allow_massless=True)
    Mn = reference.M - experimental.M
    massless = [i for i in range(n) if Mn[i, i] <= 0]
    if massless:
        raise ValueError(f"the numerical substructure would be massless at DOF {massless} "
                         f"(Me >= Mr there): give the specimen less mass than the floor")
    try:
        numerical = LinearStructure(Mn, reference.C - experimental.C, reference.K - experimental.K)
    except ValueError as exc:
        raise ValueError(f"numerical substructure invalid: {exc}") from None
    _check_psd("stiffness", numerical.K)
    _check_psd("damping", numerical.C)
    return Partition(reference, numerical, experimental, dofs, actuator_map(n, dofs))


def earthquake_load(M: object, iota: object | None = None,
                    ag: object | None = None) -> np.ndarray:
    """Effective earthquake load ``p = -M iota a_g``.

    Parameters
    ----------
    M : array_like, shape (n, n)
        Mass matrix (of the *reference* structure in an RTHS: the specimen's inertia is part of
        the measured force only if the specimen itself is shaken).
    iota : array_like, shape (n,), optional
        Influence vector of the ground motion (default ones: all DOFs along the motion).
    ag : array_like, shape (N,), optional
        Ground acceleration history in m/s^2.

    Returns
    -------
    ndarray
        ``-M iota`` (shape (n,)) without ``ag``; else the load history, shape (N, n).
    """
    M = np.atleast_2d(np.asarray(M, dtype=float))
    n = M.shape[0]
    iota = np.ones(n) if iota is None else np.asarray(iota, dtype=float).ravel()
    if iota.shape != (n,):
        raise ValueError(f"iota must have one entry per DOF ({n}), got shape {iota.shape}")
    b = -M @ iota
    if ag is None:
        return b
    ag = np.asarray(ag, dtype=float).ravel()
    return np.outer(ag, b)
