"""Linear multi-degree-of-freedom (MDOF) structural models.

A structure is described by its mass, damping and stiffness matrices,

    M a(t) + C v(t) + K x(t) = p(t),

with ``M`` symmetric positive definite and ``C``, ``K`` symmetric (positive semi-definite for a
physical structure). This module builds such models (from matrices, from storey properties of a
shear building), their damping (Rayleigh or modal), their modes and their first-order
(state-space) form.

References
----------
.. [1] A. K. Chopra, *Dynamics of Structures*, 4th ed., Prentice Hall, 2012, ch. 10-11
   (modal analysis, classical damping matrices, Rayleigh and modal damping).
.. [2] R. W. Clough and J. Penzien, *Dynamics of Structures*, 2nd ed., McGraw-Hill, 1993, §12-6.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .validation import check_square

__all__ = [
    "LinearStructure",
    "rayleigh_damping",
    "modal_damping",
    "shear_building",
    "shear_building_stiffness",
]

_SYM_RTOL = 1e-9


def _as_square(name: str, a: object, n: int | None = None) -> np.ndarray:
    """Return ``a`` as a finite float square matrix, or raise ValueError naming ``name``."""
    return check_square(np.atleast_2d(np.asarray(a, dtype=float)), name, n)


def _check_symmetric(name: str, a: np.ndarray) -> None:
    scale = max(float(np.max(np.abs(a))), 1e-300)
    if np.max(np.abs(a - a.T)) > _SYM_RTOL * scale:
        raise ValueError(f"{name} must be symmetric (|{name} - {name}.T| is "
                         f"{np.max(np.abs(a - a.T)):.3g}); symmetrise it or check the assembly")


def _check_positive_definite(name: str, a: np.ndarray) -> None:
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        diag = np.diag(a)
        zero = [i for i, d in enumerate(diag) if d <= 0.0]
        hint = f" (DOF {zero} have no positive {name} diagonal)" if zero else ""
        raise ValueError(f"{name} must be positive definite{hint}; every DOF needs mass "
                         f"or must be condensed out") from None


def _check_positive_semidefinite(name: str, a: np.ndarray, tol: float = 1e-9) -> None:
    scale = max(float(np.max(np.abs(a))), 1e-300)
    lam = np.linalg.eigvalsh(a)
    if lam.min() < -tol * scale:
        raise ValueError(f"{name} must be positive semi-definite (smallest eigenvalue "
                         f"{lam.min():.4g}); check the signs of its entries")


def _require_mass(s: LinearStructure, what: str) -> None:
    if s.allow_massless and np.linalg.matrix_rank(s.M) < s.ndof:
        raise ValueError(f"{what} needs a positive-definite M; this structure has massless "
                         f"DOFs (allow_massless=True), e.g. an embedded experimental part")


@dataclass(frozen=True, eq=False)
class LinearStructure:
    """A linear MDOF structure ``M a + C v + K x = p``.

    Parameters
    ----------
    M, C, K : array_like, shape (n, n)
        Mass (symmetric positive definite), damping and stiffness (symmetric) matrices in SI
        units (kg, N s/m, N/m). Stored as read-only float arrays.

    allow_massless : bool, keyword-only, default False
        Accept a positive *semi*-definite ``M`` (a part of a structure, e.g. the experimental
        substructure embedded at the full DOF set with zeros elsewhere). ``modes`` and
        ``state_space`` then raise, since massless DOFs have no dynamics of their own.

    Raises
    ------
    ValueError
        If a matrix is not square, not n x n, not finite, not symmetric, or ``M`` is not
        positive definite (semi-definite with ``allow_massless``).

    Examples
    --------
    >>> s = LinearStructure([[2.0]], [[0.0]], [[8.0]])
    >>> s.ndof, round(float(s.modes()[0][0] * 2 * np.pi), 12)
    (1, 2.0)
    """

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    allow_massless: bool = field(default=False, kw_only=True)

    def __post_init__(self) -> None:
        M = _as_square("M", self.M)
        n = M.shape[0]
        C = _as_square("C", self.C, n)
        K = _as_square("K", self.K, n)
        for name, a in (("M", M), ("C", C), ("K", K)):
            _check_symmetric(name, a)
        if self.allow_massless:
            _check_positive_semidefinite("M", M)
        else:
            _check_positive_definite("M", M)
        for name, a in (("M", M), ("C", C), ("K", K)):
            a = a.copy()
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LinearStructure):
            return NotImplemented
        return all(np.array_equal(getattr(self, a), getattr(other, a)) for a in "MCK")

    def __hash__(self) -> int:
        return hash(tuple(getattr(self, a).tobytes() for a in "MCK"))

    @property
    def ndof(self) -> int:
        """Number of degrees of freedom."""
        return int(self.M.shape[0])

    def modes(self) -> tuple[np.ndarray, np.ndarray]:
        """Undamped natural frequencies and mass-normalised mode shapes.

        Solves the generalised eigenproblem ``K phi = w^2 M phi`` with ``scipy.linalg.eigh``.

        Returns
        -------
        freqs_hz : ndarray, shape (n,)
            Natural frequencies in Hz, ascending (negative eigenvalues from round-off are
            clipped to zero).
        Phi : ndarray, shape (n, n)
            Mode shapes in columns, normalised so that ``Phi.T @ M @ Phi = I``; each column's
            largest-magnitude entry is made positive.
        """
        _require_mass(self, "modes()")
        w2, phi = scipy.linalg.eigh(self.K, self.M)
        w2 = np.clip(w2, 0.0, None)
        for j in range(phi.shape[1]):
            if phi[np.argmax(np.abs(phi[:, j])), j] < 0:
                phi[:, j] = -phi[:, j]
        return np.sqrt(w2) / (2 * np.pi), phi

    def modal_damping_ratios(self) -> np.ndarray:
        """Damping ratio of each mode, ``phi_i^T C phi_i / (2 w_i)`` (mass-normalised modes).

        Exact for classically damped structures; for non-classical damping it ignores the
        off-diagonal modal coupling. Modes with zero frequency give ``nan``.
        """
        f, phi = self.modes()
        w = 2 * np.pi * f
        c = np.einsum("ij,ik,kj->j", phi, self.C, phi)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(w > 0, c / (2 * w), np.nan)

    def state_space(self, Bp: object | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Continuous first-order form ``z' = A z + B u`` with ``z = [x, v]``, ``p = Bp u``.

        Parameters
        ----------
        Bp : array_like, shape (n, m), optional
            Load distribution; default identity (``u = p``). A 1-D array of length n is one
            input.

        Returns
        -------
        A : ndarray, shape (2n, 2n)
            ``[[0, I], [-M^-1 K, -M^-1 C]]``.
        B : ndarray, shape (2n, m)
            ``[[0], [M^-1 Bp]]``.
        """
        _require_mass(self, "state_space()")
        n = self.ndof
        Bp = np.eye(n) if Bp is None else np.asarray(Bp, dtype=float)
        if Bp.ndim == 1:
            Bp = Bp[:, None]
        if Bp.ndim != 2 or Bp.shape[0] != n:
            raise ValueError(f"Bp must have {n} rows (one per DOF), got shape {Bp.shape}")
        Minv_K = np.linalg.solve(self.M, self.K)
        Minv_C = np.linalg.solve(self.M, self.C)
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv_K, -Minv_C]])
        B = np.vstack([np.zeros((n, Bp.shape[1])), np.linalg.solve(self.M, Bp)])
        return A, B

    def with_damping(self, C: object) -> LinearStructure:
        """A copy of this structure with damping matrix ``C``."""
        return LinearStructure(self.M, C, self.K, allow_massless=self.allow_massless)

    def __add__(self, other: LinearStructure) -> LinearStructure:
        if not isinstance(other, LinearStructure):
            return NotImplemented
        return _combine(self, other, 1.0)

    def __sub__(self, other: LinearStructure) -> LinearStructure:
        if not isinstance(other, LinearStructure):
            return NotImplemented
        return _combine(self, other, -1.0)


def _combine(a: LinearStructure, b: LinearStructure, sign: float) -> LinearStructure:
    if a.ndof != b.ndof:
        raise ValueError(f"structures must have the same number of DOFs to be combined, "
                         f"got {a.ndof} and {b.ndof}")
    M = a.M + sign * b.M
    return LinearStructure(M, a.C + sign * b.C, a.K + sign * b.K,
                           allow_massless=a.allow_massless or b.allow_massless)


def _eig(M: object, K: object) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    M = _as_square("M", M)
    K = _as_square("K", K, M.shape[0])
    _check_symmetric("M", M)
    _check_symmetric("K", K)
    _check_positive_definite("M", M)
    w2, phi = scipy.linalg.eigh(K, M)
    return M, K, np.sqrt(np.clip(w2, 0.0, None)), phi


def rayleigh_damping(M: object, K: object, zeta: float | Sequence[float],
                     freqs_hz: Sequence[float] | None = None,
                     modes: Sequence[int] | None = None) -> np.ndarray:
    """Rayleigh (mass- and stiffness-proportional) damping ``C = a0 M + a1 K``.

    The coefficients give damping ratio ``zeta_i`` at two frequencies w_i, w_j:
    ``zeta = a0 / (2 w) + a1 w / 2`` (Chopra 2012, eq. 11.4.9).

    Parameters
    ----------
    M, K : array_like, shape (n, n)
    zeta : float or pair of floats
        Damping ratio at both frequencies, or one ratio per frequency.
    freqs_hz : pair of floats, optional
        The two frequencies in Hz at which ``zeta`` is matched.
    modes : pair of int, optional
        Zero-based indices of the two modes whose frequencies are used (default ``(0, 1)``;
        ``(0, 0)`` for an SDOF). Give either ``freqs_hz`` or ``modes``.

    Returns
    -------
    C : ndarray, shape (n, n)
    """
    M, K, w, _ = _eig(M, K)
    if freqs_hz is not None and modes is not None:
        raise ValueError("give either freqs_hz or modes for rayleigh_damping, not both")
    if freqs_hz is not None:
        f = np.asarray(freqs_hz, dtype=float).ravel()
        if f.size != 2 or np.any(f <= 0) or not np.all(np.isfinite(f)):
            raise ValueError(f"freqs_hz must be two positive frequencies in Hz, got {freqs_hz}")
        wi, wj = 2 * np.pi * f
    else:
        idx = (0, 1) if modes is None else tuple(int(i) for i in modes)
        if M.shape[0] == 1 and modes is None:
            idx = (0, 0)
        if len(idx) != 2 or any(i < 0 or i >= len(w) for i in idx):
            raise ValueError(f"modes must be two mode indices in 0..{len(w) - 1}, got {modes}")
        wi, wj = w[idx[0]], w[idx[1]]
    z = np.broadcast_to(np.asarray(zeta, dtype=float), (2,))
    if np.any(z < 0):
        raise ValueError(f"zeta must be non-negative, got {zeta}")
    if np.isclose(wi, wj):
        if wi <= 0:
            raise ValueError("rayleigh_damping needs a positive frequency; the chosen mode is rigid")
        # One frequency: stiffness-proportional only would also do; split evenly (a0 = zeta w,
        # a1 = zeta / w) so that zeta is matched and d zeta / d w = 0 there.
        a0, a1 = z[0] * wi, z[0] / wi
    else:
        A = 0.5 * np.array([[1 / wi, wi], [1 / wj, wj]])
        a0, a1 = np.linalg.solve(A, z)
    return a0 * M + a1 * K


def modal_damping(M: object, K: object, zeta: float | Sequence[float]) -> np.ndarray:
    """Classical damping matrix with damping ratio ``zeta_i`` in mode i.

    ``C = Phi^-T diag(2 zeta_i w_i m_i) Phi^-1``
    (Chopra 2012, §11.4.3; as the benchmark of Silva et al. 2020 damps its frame), with
    ``m_i = phi_i^T M phi_i`` (unity for mass-normalised modes), which equals
    ``M Phi diag(2 zeta_i w_i / m_i) Phi^T M``.

    Parameters
    ----------
    M, K : array_like, shape (n, n)
    zeta : float or sequence of n floats
        One damping ratio for every mode, or one per mode (ascending frequency order).

    Returns
    -------
    C : ndarray, shape (n, n), symmetric
    """
    M, K, w, phi = _eig(M, K)
    n = M.shape[0]
    z = np.asarray(zeta, dtype=float)
    if z.ndim == 0:
        z = np.full(n, float(z))
    if z.shape != (n,):
        raise ValueError(f"zeta must be a scalar or one value per mode ({n}), got shape {z.shape}")
    if np.any(z < 0) or not np.all(np.isfinite(z)):
        raise ValueError(f"zeta must be finite and non-negative, got {zeta}")
    mi = np.einsum("ij,ik,kj->j", phi, M, phi)
    MPhi = M @ phi
    C = MPhi @ np.diag(2 * z * w / mi) @ MPhi.T
    return 0.5 * (C + C.T)


def shear_building_stiffness(stiffnesses: Sequence[float]) -> np.ndarray:
    """Tri-diagonal stiffness matrix of a shear building from storey stiffnesses.

    Storey i (0-based) connects floor i to floor i-1 (storey 0 connects floor 0, the first
    floor, to the ground): ``K[i, i] = k_i + k_{i+1}``, ``K[i, i+1] = -k_{i+1}``.
    """
    k = np.asarray(stiffnesses, dtype=float).ravel()
    if k.size == 0 or np.any(k <= 0) or not np.all(np.isfinite(k)):
        raise ValueError(f"stiffnesses must be positive storey stiffnesses in N/m, got {stiffnesses}")
    n = k.size
    K = np.zeros((n, n))
    for i in range(n):
        K[i, i] += k[i]
        if i > 0:
            K[i - 1, i - 1] += k[i]
            K[i - 1, i] -= k[i]
            K[i, i - 1] -= k[i]
    return K


def shear_building(masses: Sequence[float], stiffnesses: Sequence[float],
                   damping: float | Sequence[float] | np.ndarray | None = None,
                   kind: str = "modal") -> LinearStructure:
    """A shear building from floor masses and storey stiffnesses.

    Parameters
    ----------
    masses : sequence of n floats
        Floor masses in kg, floor 1 (index 0) just above the ground storey.
    stiffnesses : sequence of n floats
        Storey stiffnesses in N/m; storey 1 (index 0) joins floor 1 to the ground.
    damping : float, sequence of floats or (n, n) array, optional
        Damping ratio (scalar, or per mode) applied with ``kind``, or a damping matrix.
        Default: undamped.
    kind : {"modal", "rayleigh"}
        How damping ratios are turned into ``C`` (Rayleigh matched on modes 1 and 2).

    Returns
    -------
    LinearStructure
    """
    m = np.asarray(masses, dtype=float).ravel()
    if m.size == 0 or np.any(m <= 0) or not np.all(np.isfinite(m)):
        raise ValueError(f"masses must be positive floor masses in kg, got {masses}")
    if len(np.ravel(stiffnesses)) != m.size:
        raise ValueError(f"stiffnesses must have one value per storey ({m.size}), "
                         f"got {len(np.ravel(stiffnesses))}")
    M = np.diag(m)
    K = shear_building_stiffness(stiffnesses)
    if damping is None:
        C = np.zeros_like(K)
    elif np.ndim(damping) == 2:
        C = np.asarray(damping, dtype=float)
    elif kind == "modal":
        C = modal_damping(M, K, damping)
    elif kind == "rayleigh":
        C = rayleigh_damping(M, K, damping)
    else:
        raise ValueError(f"kind must be 'modal' or 'rayleigh', got {kind!r}")
    return LinearStructure(M, C, K)
