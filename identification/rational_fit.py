"""Rational fits of frequency responses with poles common to every element, and their state space.

:func:`vector_fit` fits ``H(s) ~ sum_n R_n / (s - p_n) + D`` to sampled matrix responses with one
set of poles (Gustavsen & Semlyen, "Rational approximation of frequency domain responses by vector
fitting", IEEE Trans. Power Delivery 14(3), 1999), relocating them with the relaxed pole
identification (Gustavsen, "Improving the pole relocating properties of vector fitting", IEEE
Trans. Power Delivery 21(3), 2006); :func:`pole_residue_realisation` realises the fit in state
space, a real block per pole; :func:`balanced_truncation` reduces it to a minimal balanced
realisation by square-root balanced truncation (Moore, IEEE TAC 26(1), 1981; Laub, Heath, Paige
& Ward, IEEE TAC 32(2), 1987) with scipy's Lyapunov solver (python-control's ``balred`` needs
slycot); :func:`ss_response` evaluates ``C (sI - A)^-1 B + D``.  Used by the MIMO identification
(:mod:`rths.identification.mimo`).
"""

from __future__ import annotations

import numpy as np
from scipy import linalg

__all__ = ["vector_fit", "pole_residue_realisation", "balanced_truncation", "ss_response"]


def _split_poles(lam: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Real poles and the upper member of each complex pair, stable (real part flipped if > 0)."""
    lam = np.where(lam.real > 0, -lam.real + 1j * lam.imag, lam)
    real = lam[np.abs(lam.imag) <= rtol * np.maximum(np.abs(lam), 1.0)].real
    upper = lam[lam.imag > rtol * np.maximum(np.abs(lam), 1.0)]
    return np.concatenate([np.sort(real).astype(complex), upper[np.argsort(upper.imag)]])


def _basis(s: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Real-coefficient partial-fraction basis: 1/(s-a) for a real pole, two columns per pair."""
    cols = []
    for a in poles:
        if a.imag == 0.0:
            cols.append(1.0 / (s - a.real))
        else:
            p, q = 1.0 / (s - a), 1.0 / (s - np.conj(a))
            cols += [p + q, 1j * p - 1j * q]
    return np.column_stack(cols)


def _pole_matrix(poles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(A, b)`` with ``c^T (sI - A)^-1 b`` equal to the basis of :func:`_basis` times ``c``."""
    n = sum(1 if a.imag == 0.0 else 2 for a in poles)
    A = np.zeros((n, n))
    b = np.zeros(n)
    i = 0
    for a in poles:
        if a.imag == 0.0:
            A[i, i], b[i] = a.real, 1.0
            i += 1
        else:
            A[i:i + 2, i:i + 2] = [[a.real, a.imag], [-a.imag, a.real]]
            b[i] = 2.0
            i += 2
    return A, b


def _relocate(s: np.ndarray, h: np.ndarray, w: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """One relaxed pole identification step (Gustavsen 2006): the zeros of sigma become the poles."""
    phi = _basis(s, poles)
    k, n = phi.shape
    blocks = []
    for e in range(h.shape[1]):
        we = w[:, e][:, None]
        a = np.hstack([we * phi, -(we * h[:, e:e + 1]) * np.hstack([phi, np.ones((k, 1))])])
        r = np.asarray(np.linalg.qr(np.vstack([a.real, a.imag]), mode="r"))   # mode "r": R alone
        blocks.append(r[n:2 * n + 1, n:2 * n + 1])  # the sigma unknowns after eliminating the residues
    # relaxation: Re sum_k sigma(s_k) = k, weighted like the data (Gustavsen 2006, eq. 8)
    scale = np.linalg.norm(w * h) / k
    norm_row = scale * np.concatenate([np.sum(phi.real, axis=0), [k]])
    mat = np.vstack(blocks + [norm_row[None, :]])
    rhs = np.zeros(mat.shape[0])
    rhs[-1] = scale * k
    cs = np.linalg.norm(mat, axis=0)
    cs[cs == 0] = 1.0
    x, *_ = np.linalg.lstsq(mat / cs, rhs, rcond=None)
    x /= cs
    c, d = x[:n], x[n]
    if abs(d) < 1e-8:  # the relaxed solution degenerates: fix sigma's constant to 1 (non-relaxed)
        m2 = np.vstack([blk[:, :n] for blk in blocks])
        r2 = -np.concatenate([blk[:, n] for blk in blocks])
        c, *_ = np.linalg.lstsq(m2, r2, rcond=None)
        d = 1.0
    A, b = _pole_matrix(poles)
    return _split_poles(np.linalg.eigvals(A - np.outer(b, c) / d))


def _residues(s: np.ndarray, h: np.ndarray, w: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Weighted least-squares residues of every element (real coefficients of :func:`_basis`)."""
    phi = _basis(s, poles)
    coef = np.empty((phi.shape[1], h.shape[1]))
    for e in range(h.shape[1]):
        a = w[:, e][:, None] * phi
        rhs = w[:, e] * h[:, e]
        coef[:, e], *_ = np.linalg.lstsq(np.vstack([a.real, a.imag]),
                                         np.concatenate([rhs.real, rhs.imag]), rcond=None)
    return coef


def vector_fit(f_hz: np.ndarray, response: np.ndarray, weight: np.ndarray | None = None, *,
               n_poles: int = 18, iterations: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Fit ``G(s) = sum_n R_n / (s - a_n)`` (strictly proper, common poles) to a transfer matrix.

    Vector fitting (Gustavsen & Semlyen 1999) with relaxed pole identification (Gustavsen
    2006): starting from complex pairs spread linearly over the band with 1 % damping, each
    iteration solves one linear least-squares problem for a scaling function ``sigma(s)``
    whose zeros become the new poles (unstable ones are reflected into the left half plane).

    Parameters
    ----------
    f_hz : (nf,) array
        Frequencies (Hz), positive.
    response : (nf, p, m) complex array
        The transfer matrix at ``f_hz``.
    weight : (nf, p, m) array, optional
        Weight of every element at every frequency (default 1): the inverse of its standard
        deviation makes the fit a maximum-likelihood estimate under Gaussian noise.
    n_poles : int
        Number of poles (a complex pair counts two), at least 2.
    iterations : int
        Pole relocation iterations.

    Returns
    -------
    poles : (n_rep,) complex
        Real poles, then the upper member of every complex pair (rad/s).
    residues : (n_rep, p, m) complex
        The residue matrix of every listed pole (its conjugate belongs to the conjugate pole).
    """
    f = np.asarray(f_hz, dtype=float)
    h3 = np.asarray(response, dtype=complex)
    if h3.ndim != 3 or h3.shape[0] != f.size:
        raise ValueError(f"response must be (frequencies, outputs, inputs), got {h3.shape} for {f.size} frequencies")
    if not (isinstance(n_poles, (int, np.integer)) and 2 <= n_poles):
        raise ValueError(f"n_poles must be an integer >= 2, got {n_poles!r}")
    if f.size * h3.shape[1] * h3.shape[2] < 2 * n_poles + 1:
        raise ValueError("fewer data than unknowns: widen the fit band or use fewer poles")
    nf, p, m = h3.shape
    w3 = np.ones(h3.shape) if weight is None else np.broadcast_to(np.asarray(weight, dtype=float), h3.shape)
    w0 = 2 * np.pi * f.max()  # normalise s for conditioning
    s = 2j * np.pi * f / w0
    h = h3.reshape(nf, p * m)
    w = w3.reshape(nf, p * m)
    npairs, nreal = n_poles // 2, n_poles % 2
    beta = np.linspace(2 * np.pi * f.min(), 2 * np.pi * f.max(), npairs) / w0
    poles = np.concatenate([-0.5 * beta[:nreal].astype(complex) - 1e-3,
                            -0.01 * beta + 1j * beta])
    poles = _split_poles(poles)
    for _ in range(int(iterations)):
        poles = _relocate(s, h, w, poles)
    coef = _residues(s, h, w, poles)
    res = []
    i = 0
    for a in poles:
        if a.imag == 0.0:
            res.append(coef[i].astype(complex))
            i += 1
        else:
            res.append(coef[i] + 1j * coef[i + 1])
            i += 2
    # undo the normalisation: R / (s/w0 - a) = (w0 R) / (s - w0 a)
    return poles * w0, np.array(res).reshape(-1, p, m) * w0


def pole_residue_realisation(poles: np.ndarray, residues: np.ndarray):
    """Real state-space ``(A, B, C, D)`` of ``sum R_n/(s - a_n)`` (plus conjugates), one block per pole.

    A real pole gets ``m`` states (``A = a I``, ``B = I``, ``C = R``); a complex pair ``2 m``
    (``A = [[sigma I, -omega I], [omega I, sigma I]]``, ``B = [I; 0]``,
    ``C = [2 Re R, -2 Im R]``).  Not minimal: see :func:`balanced_truncation`.
    """
    _, p, m = residues.shape
    blocks_a, blocks_b, blocks_c = [], [], []
    eye = np.eye(m)
    for a, r in zip(poles, residues):
        if a.imag == 0.0:
            blocks_a.append(a.real * eye)
            blocks_b.append(eye)
            blocks_c.append(r.real)
        else:
            sg, om = a.real, a.imag
            blocks_a.append(np.block([[sg * eye, -om * eye], [om * eye, sg * eye]]))
            blocks_b.append(np.vstack([eye, np.zeros((m, m))]))
            blocks_c.append(np.hstack([2 * r.real, -2 * r.imag]))
    A = linalg.block_diag(*blocks_a)
    return A, np.vstack(blocks_b), np.hstack(blocks_c), np.zeros((p, m))


def _psd_factor(g: np.ndarray) -> np.ndarray:
    """A factor ``L`` with ``L L^T = g`` for a symmetric positive semi-definite ``g``."""
    lam, v = np.linalg.eigh(0.5 * (g + g.T))
    return v * np.sqrt(np.clip(lam, 0.0, None))


def balanced_truncation(A, B, C, D=None, *, rtol: float = 5e-3, order: int | None = None):
    """Square-root balanced truncation of a stable continuous system (Moore 1981; Laub et al. 1987).

    Gramians from ``A W + W A^T + B B^T = 0`` and ``A^T V + V A + C^T C = 0``
    (``scipy.linalg.solve_continuous_lyapunov``); the Hankel singular values ``h_i`` are the
    singular values of ``Lo^T Lc`` (``Lc Lc^T = W``, ``Lo Lo^T = V``).  Without ``order`` the
    states kept are those with ``h_i > rtol h_1``: the states a fit spends on measurement noise
    have Hankel singular values at the noise level, well below those of the system's modes.
    The peak error of the reduced model is at most ``2 sum`` of the discarded ``h_i`` (Glover
    1984).

    Returns
    -------
    A, B, C, D : ndarray
        The reduced, balanced system.
    hsv : ndarray
        All Hankel singular values, descending.
    """
    A, B, C = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (A, B, C))
    D = np.zeros((C.shape[0], B.shape[1])) if D is None else np.atleast_2d(np.asarray(D, dtype=float))
    if np.max(np.linalg.eigvals(A).real) >= 0:
        raise ValueError("balanced_truncation needs a stable system (every pole in the left half plane)")
    wc = linalg.solve_continuous_lyapunov(A, -B @ B.T)
    wo = linalg.solve_continuous_lyapunov(A.T, -C.T @ C)
    lc, lo = _psd_factor(wc), _psd_factor(wo)
    u, hsv, vt = np.linalg.svd(lo.T @ lc)
    if order is None:
        order = max(1, int(np.count_nonzero(hsv > rtol * hsv[0])))
    order = int(order)
    if not 1 <= order <= hsv.size or hsv[order - 1] <= 0:
        raise ValueError(f"order must be between 1 and the number of non-zero Hankel singular values, got {order}")
    s_inv = 1.0 / np.sqrt(hsv[:order])
    t = lc @ vt[:order].T * s_inv
    ti = (s_inv[:, None] * u[:, :order].T) @ lo.T
    return ti @ A @ t, ti @ B, C @ t, D, hsv


def ss_response(A, B, C, D, s: np.ndarray) -> np.ndarray:
    """``C (sI - A)^-1 B + D`` at every ``s``, shape (ns, p, m), by an eigen-decomposition of A."""
    lam, v = np.linalg.eig(A)
    cv = C @ v
    vib = np.linalg.solve(v, B)
    return np.einsum("pn,kn,nm->kpm", cv, 1.0 / (s[:, None] - lam[None, :]), vib) + D[None]
