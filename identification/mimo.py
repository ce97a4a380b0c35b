"""Identification of the multi-actuator (MIMO) transfer system: several actuators, one specimen.

Actuators that push one specimen are coupled through it (control-structure interaction between
actuators): a command to actuator ``j`` moves actuator ``i`` too.  The command-to-displacement
transfer system is then a matrix ``x(s) = G(s) u(s)`` whose off-diagonal terms are that
coupling.  Phillips & Spencer identify it from band-limited white-noise tests and design the
multi-actuator controller from it (Phillips & Spencer, *Model-based servo-hydraulic control for
real-time hybrid simulation*, NSEL report 028, 2011, ch. 5.5 and 7; Phillips & Spencer,
"Model-based multiactuator control for real-time hybrid simulation", J. Eng. Mech. 139(2),
2013).  The procedure here:

1. excite one actuator at a time with band-limited white noise while the others hold a zero
   command, each test from rest to rest (:func:`sequential_excitation`,
   :func:`rths.sites.lab.identification.identify_mimo` runs them through the setup): test ``j``
   holds column ``j`` of ``G``;
2. take the full-record DFTs: a record that starts and ends at rest has no leakage, so every
   frequency gives one sample ``Y_k / U_j,k`` of column ``j`` (:func:`etfe_columns`), with a
   noise inversely proportional to ``|U_j,k|``; remove the sampling factor of ``u_k -> xm_k``
   as the SISO identification does (:func:`rths.identification.siso.continuous_response`).
   For inspection, :func:`h1_matrix` gives the smoothed estimate ``H = S_yu S_uu^-1`` with its
   coherence (Bendat & Piersol, *Random Data*, 4th ed., 2010, ch. 7), which also serves tests
   that excite every actuator at once with independent signals (:func:`uncorrelated_excitation`);
3. fit a rational model with one set of poles common to all elements by vector fitting
   (Gustavsen & Semlyen, "Rational approximation of frequency domain responses by vector
   fitting", IEEE Trans. Power Delivery 14(3), 1999), with the relaxed pole identification of
   Gustavsen ("Improving the pole relocating properties of vector fitting", IEEE Trans. Power
   Delivery 21(3), 2006), each sample weighted by ``|U_j,k| / sigma_i`` (maximum likelihood
   for white output noise) (:func:`vector_fit`);
4. realise it in state space (a real block per pole) and reduce it to a minimal, balanced
   realisation by square-root balanced truncation (Moore, "Principal component analysis in
   linear systems", IEEE TAC 26(1), 1981; Laub, Heath, Paige & Ward, IEEE TAC 32(2), 1987):
   the states the fit spent on noise have Hankel singular values far below those of the
   modes and are dropped (:func:`balanced_truncation`).  python-control's ``minreal`` and
   ``balred`` need slycot; this uses scipy's Lyapunov solver instead;
5. save the :class:`MimoModel` as a JSON model file (format ``rths.identified-mimo-model/1``).

The model describes the continuous transfer system; controllers discretise it at their rate.
``MimoModel.element(i, j)`` views one element as a single-input single-output model that the
SISO model-based controllers of :mod:`rths.controllers.model_based` accept (the decentralised
design uses the diagonal).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import signal

from rths.identification.rational_fit import balanced_truncation, pole_residue_realisation, ss_response, vector_fit
from rths.identification.siso import band_limited_white_noise

__all__ = [
    "MIMO_MODEL_FORMAT",
    "MimoFrequencyResponse",
    "MimoModel",
    "ModelElement",
    "MimoIdentificationResult",
    "uncorrelated_excitation",
    "sequential_excitation",
    "h1_matrix",
    "etfe_columns",
    "continuous_response_matrix",
    "vector_fit",
    "pole_residue_realisation",
    "balanced_truncation",
    "fit_band",
    "identify_mimo_from_records",
]

#: identifier and version written into every MIMO model file
MIMO_MODEL_FORMAT = "rths.identified-mimo-model/1"


# ---------------------------------------------------------------------------------------------
# excitation
# ---------------------------------------------------------------------------------------------
def uncorrelated_excitation(n_inputs: int, rms: float, band_hz: tuple[float, float],
                            duration_s: float, dt: float, seed: int = 0) -> np.ndarray:
    """Independent band-limited white noise on every actuator at once, shape ``(N, n_inputs)``.

    Each column is :func:`~rths.identification.siso.band_limited_white_noise` from its
    own stream (``numpy.random.SeedSequence(seed).spawn``), so the columns are statistically
    independent and one test excites every column of the transfer matrix (estimate it with
    :func:`h1_matrix`).
    """
    if not (isinstance(n_inputs, (int, np.integer)) and n_inputs >= 1):
        raise ValueError(f"n_inputs must be a positive number of actuators, got {n_inputs!r}")
    seeds = np.random.SeedSequence(seed).spawn(int(n_inputs))
    return np.column_stack([band_limited_white_noise(rms, band_hz, duration_s, dt, s) for s in seeds])


def sequential_excitation(n_inputs: int, rms: float, band_hz: tuple[float, float],
                          duration_s: float, dt: float, seed: int = 0,
                          rest_s: float = 1.0) -> list[np.ndarray]:
    """One test per actuator: band-limited white noise on actuator ``j``, zero command on the others.

    Returns ``n_inputs`` arrays of shape ``(N, n_inputs)``; each ends with ``rest_s`` of zero
    command so that the response dies out inside the record (then its DFT has no leakage:
    :func:`etfe_columns`).  The noise streams are those of :func:`uncorrelated_excitation`.
    """
    if not rest_s >= 0:
        raise ValueError(f"rest_s must be >= 0 seconds, got {rest_s!r}")
    noise = uncorrelated_excitation(n_inputs, rms, band_hz, duration_s, dt, seed)
    rest = int(round(rest_s / dt))
    out = []
    for j in range(noise.shape[1]):
        u = np.zeros((noise.shape[0] + rest, noise.shape[1]))
        u[: noise.shape[0], j] = noise[:, j]
        out.append(u)
    return out


# ---------------------------------------------------------------------------------------------
# frequency-response matrix
# ---------------------------------------------------------------------------------------------
@dataclass
class MimoFrequencyResponse:
    """A sampled transfer-matrix estimate.

    Attributes
    ----------
    f_hz : ndarray, shape (nf,)
    response : ndarray of complex, shape (nf, p, m)
        ``response[k, i, j]``: output ``i`` over input ``j`` at ``f_hz[k]``.
    coherence : ndarray, shape (nf, p, m), or None
        Coherence of every element: the multiple coherence of output ``i`` with the inputs
        excited together with input ``j``.
    std : ndarray, shape (nf, p, m), or None
        Standard deviation of every element of the estimate.
    n_averages : int
        Welch segments averaged.
    """

    f_hz: np.ndarray
    response: np.ndarray
    coherence: np.ndarray | None = None
    std: np.ndarray | None = None
    n_averages: int = 0

    def band(self, band_hz: tuple[float, float]) -> MimoFrequencyResponse:
        """The part with ``band_hz[0] <= f <= band_hz[1]``."""
        lo, hi = _check_band(band_hz, "band_hz")
        sel = (self.f_hz >= lo) & (self.f_hz <= hi)
        pick = (lambda a: None if a is None else a[sel])  # noqa: E731
        return MimoFrequencyResponse(self.f_hz[sel], self.response[sel], pick(self.coherence),
                                     pick(self.std), self.n_averages)


def _check_band(band_hz, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in band_hz)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be two frequencies (low, high) in Hz, got {band_hz!r}") from None
    if not 0.0 <= lo < hi:
        raise ValueError(f"{name} must satisfy 0 <= low < high, got {band_hz!r}")
    return lo, hi


def _spectra(z: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies and full-record DFT (rows: positive frequencies, columns: channels)."""
    f = np.fft.rfftfreq(z.shape[0], dt)
    return f[1:], np.fft.rfft(z, axis=0)[1:]


def h1_matrix(u: np.ndarray, y: np.ndarray, fs: float, *, bins: int = 41,
              band_hz: tuple[float, float] | None = None) -> MimoFrequencyResponse:
    """H1 estimate of a transfer matrix, ``H = S_yu S_uu^-1`` (Bendat & Piersol 2010, ch. 7).

    The spectral matrices are full-record periodograms averaged over ``bins`` adjacent
    frequencies (Daniell smoothing; Bendat & Piersol 2010, §11.5.4), one estimate per block of
    ``bins``.  A record that starts and ends at rest (as :func:`sequential_excitation` makes
    are) has no leakage: ``Y_k = H(f_k) U_k`` holds at every frequency, so the estimate is
    biased only by the variation of ``H`` across a block.

    Parameters
    ----------
    u : (N, m) array
        Inputs (the commands); several inputs must be excited together with independent signals.
    y : (N, p) array
        Outputs (the measured displacements).
    fs : float
        Sampling rate (Hz).
    bins : int
        Frequencies per block (odd, at least the number of inputs).
    band_hz : (float, float), optional
        Keep only this band.

    Returns
    -------
    MimoFrequencyResponse
        With the multiple coherence ``1 - S_nn,ii / S_yy,ii`` of every output (``S_nn`` the
        spectrum of what the inputs do not explain) and the standard deviation
        ``sqrt(S_nn,ii [S_uu^-1]_jj / bins)`` of every element.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    if y.ndim == 1:
        y = y[:, None]
    if u.shape[0] != y.shape[0]:
        raise ValueError(f"u and y must have equal length, got {u.shape[0]} and {y.shape[0]}")
    m = u.shape[1]
    bins = int(bins)
    if bins < m or bins > u.shape[0] // 2:
        raise ValueError(f"bins must be between the number of inputs ({m}) and half the record, got {bins}")
    f, uf = _spectra(u, 1.0 / fs)
    _, yf = _spectra(y, 1.0 / fs)
    nb = f.size // bins
    f = f[: nb * bins].reshape(nb, bins).mean(axis=1)
    uf = uf[: nb * bins].reshape(nb, bins, m)
    yf = yf[: nb * bins].reshape(nb, bins, -1)
    suu = np.einsum("kbj,kbl->kjl", uf.conj(), uf)
    suy = np.einsum("kbj,kbi->kji", uf.conj(), yf)
    syy = np.einsum("kbi,kbi->ki", yf.conj(), yf).real
    ok = np.linalg.cond(suu) < 1e8  # blocks the excitation reaches
    f, suu, suy, syy = f[ok], suu[ok], suy[ok], syy[ok]
    h = np.swapaxes(np.linalg.solve(suu, suy), 1, 2)   # S_uy = S_uu H^T
    # E|(H U)_i|^2 = sum_jl conj(H_ij) S_uu[j, l] H_il with S_uu[j, l] = sum conj(U_j) U_l
    explained = np.einsum("kij,kjl,kil->ki", h.conj(), suu, h).real
    snn = np.clip(syy - explained, 0.0, None)
    coherence = np.clip(1.0 - snn / np.where(syy > 0, syy, np.inf), 0.0, 1.0)
    inv_diag = np.abs(np.real(np.diagonal(np.linalg.inv(suu), axis1=1, axis2=2)))
    std = np.sqrt(snn[:, :, None] * inv_diag[:, None, :] / max(bins - m, 1))
    coherence = np.broadcast_to(coherence[:, :, None], h.shape).copy()
    fr = MimoFrequencyResponse(f, h, coherence, std, bins)
    return fr.band(band_hz) if band_hz is not None else fr


def etfe_columns(runs: list[tuple[np.ndarray, np.ndarray]], dt: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frequency ratios ``Y_k / U_j,k`` of one-actuator-at-a-time runs (empirical transfer
    function estimate, Ljung, *System Identification*, 2nd ed., 1999, §6.3).

    ``runs[j] = (u, y)`` excites input ``j`` alone (the other commands zero) from rest to
    rest; then the full-record DFTs satisfy ``Y_k = G(f_k)[:, j] U_j,k`` exactly up to the
    output noise, so every frequency gives one noisy sample of column ``j``.

    Returns
    -------
    f_hz : (nf,) array
    response : (nf, p, m) complex
        Column ``j`` from run ``j``.
    input_magnitude : (nf, m) array
        ``|U_j,k|``: the noise of ``Y/U`` at frequency ``k`` is inversely proportional to it.
    """
    cols, mags = [], []
    f = None
    for j, (u, y) in enumerate(runs):
        fj, uf = _spectra(np.asarray(u, dtype=float), dt)
        _, yf = _spectra(np.asarray(y, dtype=float), dt)
        if f is not None and fj.size != f.size:
            raise ValueError("every run must have the same length (one frequency grid)")
        f = fj
        uj = uf[:, j]
        mag = np.abs(uj)
        safe = np.where(mag > 0, uj, 1.0)
        cols.append(yf / safe[:, None])
        mags.append(mag)
    return f, np.stack(cols, axis=2), np.stack(mags, axis=1)


def continuous_response_matrix(fr: MimoFrequencyResponse, dt: float) -> MimoFrequencyResponse:
    """Remove the sampling factor ``exp(+j w dt/2) sinc(w dt/2)`` of ``u_k -> xm_k`` from every element.

    The same correction as :func:`rths.identification.siso.continuous_response` (the
    hold is the same on every input channel).
    """
    corr = np.exp(-1j * np.pi * fr.f_hz * dt) / np.sinc(fr.f_hz * dt)
    std = None if fr.std is None else fr.std * np.abs(corr)[:, None, None]
    return MimoFrequencyResponse(fr.f_hz, fr.response * corr[:, None, None], fr.coherence, std,
                                 fr.n_averages)


# ---------------------------------------------------------------------------------------------
# the model
# ---------------------------------------------------------------------------------------------
@dataclass
class MimoModel:
    """An identified transfer matrix ``x(s) = G(s) u(s)``, ``G = C (sI - A)^-1 B`` (continuous).

    Attributes
    ----------
    A, B, C : list of lists
        Balanced minimal state-space realisation (rad/s; commands and displacements in m).
    band_hz : (float, float)
        Band where the model is trusted (the fit band).
    noise_rms : dict
        ``{"x": [one RMS per output]}``: displacement-noise RMS estimated from the test (m).
    dt : float
        Sample period of the identification test.
    meta : dict
        Provenance: excitation, poles, Hankel singular values, fit errors ...
    """

    A: list
    B: list
    C: list
    band_hz: tuple = (0.5, 80.0)
    noise_rms: dict = field(default_factory=dict)
    dt: float = 1.0 / 4096
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        a, b, c = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (self.A, self.B, self.C))
        n = a.shape[0]
        if a.shape != (n, n) or b.shape[0] != n or c.shape[1] != n:
            raise ValueError(f"A, B, C shapes do not fit: A {a.shape}, B {b.shape}, C {c.shape}; "
                             "A must be n x n, B n x m, C p x n")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(np.isfinite(c))):
            raise ValueError("A, B and C must be finite")
        self.A, self.B, self.C = a.tolist(), b.tolist(), c.tolist()
        self._a, self._b, self._c = a, b, c
        self.band_hz = tuple(float(v) for v in self.band_hz)

    @property
    def n_outputs(self) -> int:
        return self._c.shape[0]

    @property
    def n_inputs(self) -> int:
        return self._b.shape[1]

    @property
    def n_states(self) -> int:
        return self._a.shape[0]

    def state_space(self, with_force: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)`` as arrays (``D = 0``: the transfer system is strictly proper).

        ``with_force`` is there for :func:`rths.controllers.model_based.discrete_model`; a MIMO
        model has no force output.
        """
        if with_force:
            raise ValueError("a MIMO model has no force output")
        return self._a.copy(), self._b.copy(), self._c.copy(), np.zeros((self.n_outputs, self.n_inputs))

    def transfer_matrix(self):
        """The model as a ``control.StateSpace``."""
        import control

        return control.ss(*self.state_space())

    def frequency_response(self, f_hz) -> np.ndarray:
        """``G(j 2 pi f)`` at every ``f_hz``, shape (nf, p, m)."""
        s = 2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float))
        return ss_response(*self.state_space(), s)

    def dc_gain(self) -> np.ndarray:
        """``G(0) = -C A^-1 B``."""
        return -self._c @ np.linalg.solve(self._a, self._b)

    def element(self, i: int, j: int, *, rtol: float = 1e-4) -> ModelElement:
        """Output ``i`` over input ``j`` as a SISO model.

        The realisation ``(A, B[:, j], C[i])`` reduced by :func:`balanced_truncation` (states
        with Hankel singular values below ``rtol`` times the largest are dropped: what input
        ``j`` hardly excites or output ``i`` hardly sees).
        """
        for name, v, n in (("i", i, self.n_outputs), ("j", j, self.n_inputs)):
            if not 0 <= int(v) < n:
                raise ValueError(f"{name} must be in 0..{n - 1}, got {v!r}")
        a, b, c, d, _ = balanced_truncation(self._a, self._b[:, [j]], self._c[[i]], rtol=rtol)
        sx = (self.noise_rms or {}).get("x")
        noise = {"x": float(sx[i])} if sx is not None else {}
        return ModelElement(a, b, c, band_hz=self.band_hz, noise_rms=noise, dt=self.dt,
                            meta={"element": [int(i), int(j)], "of": MIMO_MODEL_FORMAT})

    # -- files -------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"format": MIMO_MODEL_FORMAT, "A": self.A, "B": self.B, "C": self.C,
                "band_hz": list(self.band_hz), "noise_rms": self.noise_rms, "dt": self.dt,
                "meta": self.meta}

    def save(self, path) -> Path:
        """Write the model as JSON (format ``rths.identified-mimo-model/1``)."""
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=1) + "\n")
        return path

    @classmethod
    def load(cls, path) -> MimoModel:
        """Read a model file written by :meth:`save`."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"model file {path} is not JSON ({exc}); give a file written by "
                             "MimoModel.save") from None
        if not isinstance(data, dict) or data.get("format") != MIMO_MODEL_FORMAT:
            raise ValueError(f"model file {path} is not an rths MIMO model (format "
                             f"{MIMO_MODEL_FORMAT!r} expected; single-actuator models are "
                             "'rths.identified-model/1')")
        known = {"A", "B", "C", "band_hz", "noise_rms", "dt", "meta"}
        return cls(**{k: v for k, v in data.items() if k in known})


class ModelElement:
    """One element of a :class:`MimoModel` as a single-input single-output model.

    It offers what the SISO model-based designs of :mod:`rths.controllers.model_based` read
    from an :class:`~rths.identification.siso.IdentifiedModel` (``state_space``,
    ``frequency_response``, ``dc_gain``, ``delay_s``, ``band_hz``, ``noise_rms``), in state
    space: a polynomial form of an element with three nearly coincident servo-valve pole pairs
    would lose them to rounding.
    """

    delay_s = 0.0
    specimen: dict = {}

    def __init__(self, A, B, C, *, band_hz, noise_rms, dt, meta) -> None:
        self._a, self._b, self._c = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (A, B, C))
        self.band_hz = tuple(band_hz)
        self.noise_rms = dict(noise_rms)
        self.dt = dt
        self.meta = dict(meta)

    def state_space(self, with_force: bool = False):
        if with_force:
            raise ValueError("a MIMO model element has no specimen impedance (no force output); "
                             "use model-based-fffb, not multi-metric")
        return self._a.copy(), self._b.copy(), self._c.copy(), np.zeros((1, 1))

    def frequency_response(self, f_hz) -> np.ndarray:
        s = 2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float))
        return ss_response(self._a, self._b, self._c, np.zeros((1, 1)), s)[:, 0, 0]

    def dc_gain(self) -> float:
        return float((-self._c @ np.linalg.solve(self._a, self._b))[0, 0])


# ---------------------------------------------------------------------------------------------
# the whole procedure
# ---------------------------------------------------------------------------------------------
@dataclass
class MimoIdentificationResult:
    """What an identification produced: the model, the estimate and the records."""

    model: MimoModel
    estimate: MimoFrequencyResponse  # continuous-time corrected, smoothed H1 estimate of x/u
    u: np.ndarray  # the tests one after the other (N_total, n)
    xm: np.ndarray
    fm: np.ndarray
    dt: float


def _noise_rms(y: np.ndarray, band_hz, dt: float) -> list[float]:
    """Displacement-noise RMS per output, assuming white sensor noise (as the SISO identification).

    The median Welch density of the output above 1.5 times the excitation band (where the
    output is noise only), times ``fs / 2``; NaN where the band leaves no such frequencies.
    """
    fs = 1.0 / dt
    nper = int(min(round(fs), y.shape[0] // 8))
    f, pyy = signal.welch(np.asarray(y, dtype=float).T, fs=fs, nperseg=nper, noverlap=nper // 2)
    above = f > 1.5 * band_hz[1]
    if np.count_nonzero(above) <= 8:
        return [float("nan")] * y.shape[1]
    return [float(np.sqrt(np.median(row[above]) * fs / 2.0)) for row in np.atleast_2d(pyy)]


def fit_band(band_hz, fit_band_hz=None) -> tuple[float, float]:
    """The band of the fit: ``fit_band_hz`` checked, or by default from 0.5 Hz (or the excitation's
    lower edge) to 80 % of the excitation's upper edge."""
    if fit_band_hz is None:
        fit_band_hz = (max(0.5, float(band_hz[0])), 0.8 * float(band_hz[1]))
    return _check_band(fit_band_hz, "fit_band_hz")


def identify_mimo_from_records(tests: list[np.ndarray], records: list[tuple[np.ndarray, np.ndarray]], *, dt: float,
                               amplitude: float = 0.4e-3, band_hz=(0.1, 100.0), duration_s: float = 20.0,
                               n_poles: int = 16, fit_band_hz=None, seed: int = 0, rest_s: float = 1.0,
                               hsv_rtol: float = 5e-3, iterations: int = 20,
                               smoothing_bins: int = 11) -> MimoIdentificationResult:
    """Identify the transfer matrix of several actuators from their tests' records (module notes).

    One test per actuator (:func:`sequential_excitation`): actuator ``j`` got band-limited
    white noise while the others held a zero command, from rest to rest; the lab runs them
    through its setup (:func:`rths.sites.lab.identification.identify_mimo`).  Every frequency of
    every test gives one sample ``Y/U_j`` of column ``j`` (:func:`etfe_columns`), with noise
    inversely proportional to ``|U_j|``; the vector fit weights each sample by
    ``|U_j| / sigma_i`` (``sigma_i`` the white sensor noise of output ``i``), which makes it a
    maximum-likelihood fit for output noise (Pintelon & Schoukens, *System Identification: A
    Frequency Domain Approach*, 2nd ed., 2012, ch. 9).  The smoothed H1 estimate with its
    coherence (:func:`h1_matrix`) is returned for inspection and plots.

    Parameters
    ----------
    tests : list of (N, n) arrays
        The commands of each test, actuator ``j``'s test ``j``-th.
    records : list of (xm, fm)
        The measured displacements and forces of each test, ``xm[k]`` at the end of the sample
        during which ``u[k]`` was held.
    dt : float
        Sample period of the setup.
    amplitude, band_hz, duration_s, seed, rest_s
        The excitation the tests were made with (recorded in the model's ``meta``).
    n_poles : int
        Poles of the vector fit (default 16; the benchmark actuators on a three-storey frame
        have 15: the balanced truncation finds the order).
    fit_band_hz : (float, float), optional
        Band of the fit, declared trusted (default: from 0.5 Hz, or the excitation's lower
        edge, to 80 % of its upper edge: 0.5-80 Hz for the default excitation).
    hsv_rtol : float
        Balanced truncation keeps the states with Hankel singular values above ``hsv_rtol``
        times the largest.
    iterations : int
        Vector-fitting iterations.
    smoothing_bins : int
        Frequencies per block of the returned H1 estimate.
    """
    lo, hi = fit_band(band_hz, fit_band_hz)
    runs = list(zip(tests, records))
    xm = np.vstack([y for _, (y, _) in runs])
    fm = np.vstack([fz for _, (_, fz) in runs])
    u_all = np.vstack(tests)
    sigma = np.array(_noise_rms(runs[0][1][0], band_hz, dt))
    sigma = np.where(np.isfinite(sigma) & (sigma > 0), sigma, 1.6e-5)  # benchmark value if unknown
    f, h, mag = etfe_columns([(u, y) for u, (y, _) in runs], dt)
    corr = np.exp(-1j * np.pi * f * dt) / np.sinc(f * dt)  # continuous_response, per frequency
    sel = (f >= lo) & (f <= hi)
    f, h, mag = f[sel], h[sel] * corr[sel, None, None], mag[sel]
    weight = mag[:, None, :] / sigma[None, :, None]
    poles, residues = vector_fit(f, h, weight, n_poles=n_poles, iterations=iterations)
    a_full, b_full, c_full, _ = pole_residue_realisation(poles, residues)
    a, b, c, _, hsv = balanced_truncation(a_full, b_full, c_full, rtol=hsv_rtol)
    cols = [h1_matrix(u[:, [j]], y, 1.0 / dt, bins=smoothing_bins) for j, (u, (y, _)) in enumerate(runs)]
    est = continuous_response_matrix(MimoFrequencyResponse(
        cols[0].f_hz, np.concatenate([col.response for col in cols], axis=2),
        np.concatenate([col.coherence for col in cols], axis=2),
        np.concatenate([col.std for col in cols], axis=2), smoothing_bins), dt)
    part = est.band((lo, hi))
    g = ss_response(a, b, c, np.zeros((c.shape[0], b.shape[1])), 2j * np.pi * part.f_hz)
    rel = np.abs(g - part.response) / np.max(np.abs(part.response), axis=(1, 2))[:, None, None]
    kept = hsv[: a.shape[0]]
    model = MimoModel(
        A=a, B=b, C=c, band_hz=(lo, hi), noise_rms={"x": sigma.tolist()}, dt=dt,
        meta={"signal": "blwn, one actuator at a time", "amplitude": amplitude,
              "band_hz": list(band_hz), "duration_s": duration_s, "rest_s": rest_s, "seed": seed,
              "n_poles": n_poles, "iterations": iterations, "hsv_rtol": hsv_rtol,
              "poles": [[float(p.real), float(p.imag)] for p in poles],
              "hankel_singular_values": hsv.tolist(),
              "truncation_error_bound": float(2.0 * np.sum(hsv[kept.size:])),
              "fit_max_error_relative": float(np.max(rel)),
              "fit_rms_error_relative": float(np.sqrt(np.mean(rel**2)))},
    )
    return MimoIdentificationResult(model, est, u_all, xm, fm, dt)
