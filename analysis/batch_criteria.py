"""The benchmark's criteria of many runs, accumulated chunk by chunk as the runs go.

:func:`rths.analysis.criteria.evaluate` needs each run's whole history; a batch of 84 runs of the
benchmark's El Centro record at 4096 Hz would hold gigabytes of it.  :class:`RunningCriteria`
keeps, per run, what the criteria are functions of and folds each chunk of rows into it:

* NRMS errors (J2, J4, J6, J7, J2_floor, J2_true): count, mean and sum of squared deviations,
  merged chunk by chunk with the pairwise update of Chan, Golub & LeVeque ("Algorithms for
  computing the sample variance: analysis and recommendations", Am. Stat. 37(3), 1983);
* peak errors (J3, J5, J8, J9) and the peak force: running maxima;
* the tracking delays J1 and J1_signed: for every lag ``k`` in ``-50..50`` the sum of
  ``x_d(i) x_m(i + k)`` over the run (the chunk's cross-correlation by FFT, less the pairs its
  overlap with the previous chunk counted already), the sums and sums of squares of ``x_d`` and
  ``x_m``, and their first and last 50 samples, from which the Pearson correlation over each
  lag's overlap follows exactly as :func:`numpy.corrcoef` defines it.

Each criterion then follows the definitions of :mod:`rths.analysis.criteria` (the benchmark's
released code, Silva et al., MSSP 135, 2020) and equals :func:`~rths.analysis.criteria.evaluate`
of the whole history to round-off.
"""

from __future__ import annotations

import numpy as np
from scipy import fft

from rths.analysis.criteria import J1_MAX_LAG, peak_lag

__all__ = ["RunningCriteria"]

#: NRMS series: (name, numerator series, denominator series) for criteria = 100 std(num)/std(den)
_SERIES = ("e", "xd", "et", "es", "dh0", "dh1", "dh2", "xr0", "xr1", "xr2")


class _Moments:
    """Count, mean and sum of squared deviations of several series of R runs (Chan et al. 1983)."""

    def __init__(self, series: int, runs: int) -> None:
        self.n = np.zeros(runs)
        self.mean = np.zeros((series, runs))
        self.m2 = np.zeros((series, runs))

    def add(self, j: int, x: np.ndarray, nb: np.ndarray, mask) -> None:
        """Fold the chunk ``x`` (m, R) of series ``j`` (``nb`` valid rows per run) in."""
        if mask is not None:
            x = np.where(mask, x, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            mb = x.sum(axis=0) / nb
        mb = np.where(nb > 0, mb, 0.0)
        d = x - mb
        if mask is not None:
            d = np.where(mask, d, 0.0)
        m2b = np.einsum("ij,ij->j", d, d)
        na = self.n
        n = na + nb
        with np.errstate(invalid="ignore", divide="ignore"):
            delta = mb - self.mean[j]
            w = np.where(n > 0, nb / n, 0.0)
            self.mean[j] = self.mean[j] + delta * w
            self.m2[j] = self.m2[j] + m2b + delta * delta * na * w

    def commit(self, nb: np.ndarray) -> None:
        self.n = self.n + nb

    def std_ratio(self, j: int, k: int) -> np.ndarray:
        """``std(series j) / std(series k)`` of every run (ddof 0)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(self.m2[j] / self.n) / np.sqrt(self.m2[k] / self.n)


class RunningCriteria:
    """J1-J9, J1_signed, J2_floor, J2_true and the peak force of R runs, folded chunk by chunk.

    Call :meth:`update` with consecutive chunks of every run's rows (the hybrid loop's record:
    ``x_d``, ``x_m``, the true displacement and force, the hybrid and the reference floor
    displacements), then :meth:`result` for a run.

    Parameters
    ----------
    runs : int
        R.
    dt : float
        Sample period (s).
    max_lag : int
        J1's window (default 50 samples, the benchmark's).
    """

    def __init__(self, runs: int, dt: float, max_lag: int = J1_MAX_LAG) -> None:
        self.runs, self.dt, self.L = int(runs), float(dt), int(max_lag)
        R, L = self.runs, self.L
        self.count = np.zeros(R, dtype=np.int64)
        self.mom = _Moments(len(_SERIES), R)
        # peaks: |e|, |x_d|, |dh| (3), |x_r| (3), |f_true|
        self.peak = np.zeros((9, R))
        # J1: sums of the shifted x_d, x_m, their squares, the lagged cross sums (lags -L..L)
        self.shift = None
        self.sums = np.zeros((4, R))
        self.cross = np.zeros((2 * L + 1, R))
        self.first = np.zeros((2, L, R))     # first L shifted samples of x_d, x_m
        self.tail = np.zeros((2, L, R))      # last L (the previous chunk's end)

    def update(self, xd, xm, xt, ft, xh, xr, valid=None) -> None:
        """Fold one chunk in.

        Parameters
        ----------
        xd, xm, xt, ft : (m, R) arrays
            Desired, measured and true actuator displacement, and the true force.
        xh, xr : (m, 3, R) arrays
            Floor displacements of the hybrid simulation and of the reference.
        valid : (R,) int array, optional
            Rows of the chunk that belong to each run (a run that ended in it has fewer; one
            that ended before has none); default all ``m``.
        """
        m = xd.shape[0]
        if valid is None or np.all(valid == m):
            mask, nb = None, np.full(self.runs, float(m))
            valid = np.full(self.runs, m)
        else:
            mask = np.arange(m)[:, None] < valid[None, :]
            nb = valid.astype(float)
        e = xm - xd
        series = (e, xd, xt - xd, xm - xt, *(xh[:, f] - xr[:, f] for f in range(3)),
                  *(xr[:, f] for f in range(3)))
        for j, x in enumerate(series):
            self.mom.add(j, x, nb, mask)
        self.mom.commit(nb)
        peaks = (e, xd, series[4], series[5], series[6], xr[:, 0], xr[:, 1], xr[:, 2], ft)
        for j, x in enumerate(peaks):
            a = np.abs(x)
            if mask is not None:
                a = np.where(mask, a, 0.0)
            self.peak[j] = np.maximum(self.peak[j], a.max(axis=0))
        self._update_lags(xd, xm, mask, valid)
        self.count += valid

    def _update_lags(self, xd, xm, mask, valid) -> None:
        L = self.L
        if self.shift is None:  # Pearson's r does not change with a shift; it keeps the sums small
            with np.errstate(invalid="ignore", divide="ignore"):
                n = np.maximum(valid, 1)
                src = (xd, xm) if mask is None else (np.where(mask, xd, 0.0), np.where(mask, xm, 0.0))
                self.shift = np.stack([s.sum(axis=0) / n for s in src])[:, None, :]
        a = xd - self.shift[0]
        b = xm - self.shift[1]
        if mask is not None:
            a = np.where(mask, a, 0.0)
            b = np.where(mask, b, 0.0)
        start = self.count
        fresh = start < L
        if fresh.any():
            for r in np.flatnonzero(fresh):
                take = min(L - start[r], valid[r])
                self.first[0, start[r]:start[r] + take, r] = a[:take, r]
                self.first[1, start[r]:start[r] + take, r] = b[:take, r]
        self.sums += np.stack([a.sum(axis=0), b.sum(axis=0),
                               np.einsum("ij,ij->j", a, a), np.einsum("ij,ij->j", b, b)])
        ta, tb = self.tail
        A = np.concatenate([ta, a])
        B = np.concatenate([tb, b])
        self.cross += _lagged_sums(A, B, L) - _lagged_sums_direct(ta, tb, L)
        m = a.shape[0]
        if np.all(valid == m):
            self.tail = np.stack([A[m:], B[m:]])
        else:
            tail = np.empty_like(self.tail)
            for r in range(self.runs):
                v = valid[r]
                tail[0, :, r] = A[v:v + L, r]
                tail[1, :, r] = B[v:v + L, r]
            self.tail = tail

    # ------------------------------------------------------------------ results
    def _correlations(self, r: int, lags) -> np.ndarray:
        """Pearson's r of ``x_d(i)`` and ``x_m(i + k)`` over each lag's overlap, for run ``r``."""
        n = int(self.count[r])
        L = self.L
        sa, sb, qa, qb = self.sums[:, r]
        fa, fb = self.first[:, :, r]
        la, lb = self.tail[:, :, r]          # the last L samples, oldest first
        out = np.empty(len(lags))
        for j, k in enumerate(lags):
            kk = abs(int(k))
            if k >= 0:   # a = x_d[: n - k], b = x_m[k:]
                cut_a, cut_b = la[L - kk:], fb[:kk]
            else:        # a = x_d[-k:], b = x_m[: n + k]
                cut_a, cut_b = fa[:kk], lb[L - kk:]
            mk = n - kk
            Sa, Sb = sa - cut_a.sum(), sb - cut_b.sum()
            Qa, Qb = qa - (cut_a * cut_a).sum(), qb - (cut_b * cut_b).sum()
            cov = self.cross[L + k, r] - Sa * Sb / mk
            with np.errstate(invalid="ignore", divide="ignore"):
                rho = cov / np.sqrt((Qa - Sa * Sa / mk) * (Qb - Sb * Sb / mk))
            out[j] = np.clip(rho, -1.0, 1.0)  # numpy.corrcoef clips as well
        return out

    def delays(self, r: int) -> tuple[float, float]:
        """``(J1, J1_signed)`` of run ``r`` in seconds (as ``tracking_delay`` and
        ``signed_tracking_delay`` of :mod:`rths.analysis.criteria`)."""
        n = int(self.count[r])
        K = min(self.L, n - 2)
        best_k, best = 0, -np.inf
        if K > 0:
            for k, rho in zip(range(K), self._correlations(r, range(K))):
                if rho > best:
                    best_k, best = k, rho
        m = min(self.L, n - 3)
        if m < 1:
            raise ValueError(f"need more than 4 samples to estimate a delay, got {n}")
        lags = np.arange(-m, m + 1)
        rho = self._correlations(r, lags)
        if not np.any(np.isfinite(rho)):
            return best_k * self.dt, float("nan")
        return best_k * self.dt, peak_lag(rho, lags) * self.dt

    def result(self, r: int) -> dict:
        """The criteria of run ``r`` (``J1``, ``J1_signed`` in ms, the rest in %) and its peak force (N)."""
        mom, pk = self.mom, self.peak[:, r]
        ratio = lambda j, k: float(mom.std_ratio(j, k)[r] * 100.0)  # noqa: E731
        peak = lambda j, k: float(pk[j] / pk[k] * 100.0) if pk[k] > 0 else float("nan")  # noqa: E731
        j1, j1s = self.delays(r)
        return {
            "J1": j1 * 1e3, "J1_signed": j1s * 1e3,
            "J2": ratio(0, 1), "J3": peak(0, 1),
            "J4": ratio(4, 7), "J5": peak(2, 5),
            "J6": ratio(5, 8), "J7": ratio(6, 9),
            "J8": peak(3, 6), "J9": peak(4, 7),
            "J2_floor": ratio(3, 1), "J2_true": ratio(2, 1),
        }

    def peak_force(self, r: int) -> float:
        """``max |f_true|`` over the rows folded in for run ``r``."""
        return float(self.peak[8, r])


def _lagged_sums(a: np.ndarray, b: np.ndarray, L: int) -> np.ndarray:
    """``sum_s a[s] b[s + k]`` for ``k = -L..L`` (rows) and every column, by FFT."""
    n = a.shape[0]
    nfft = fft.next_fast_len(n + L, real=True)
    c = fft.irfft(np.conj(fft.rfft(a, nfft, axis=0)) * fft.rfft(b, nfft, axis=0), nfft, axis=0)
    return np.concatenate([c[nfft - L:], c[: L + 1]])


def _lagged_sums_direct(a: np.ndarray, b: np.ndarray, L: int) -> np.ndarray:
    """``sum_s a[s] b[s + k]`` for ``k = -L..L`` directly (short arrays)."""
    n = a.shape[0]
    out = np.zeros((2 * L + 1, a.shape[1]))
    for k in range(-L, L + 1):
        if k >= 0:
            if k < n:
                out[L + k] = np.einsum("ij,ij->j", a[: n - k], b[k:])
        elif -k < n:
            out[L + k] = np.einsum("ij,ij->j", a[-k:], b[: n + k])
    return out
