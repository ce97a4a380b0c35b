"""System identification of a transfer system (servo-hydraulic actuator with its specimen).

The procedure follows Phillips & Spencer, *Model-based servo-hydraulic control for real-time hybrid
simulation*, NSEL report 028 (2011), section 6.2:

1. excite the transfer system through the experimental setup with band-limited white noise or a
   chirp (:func:`excitation`; :func:`rths.sites.lab.identification.run_excitation` drives the setup);
2. estimate the frequency responses from command to measured displacement and to measured force
   (Welch H1 with coherence, :func:`rths.identification.frequency_response.h1_estimate`);
3. fit a rational transfer function of chosen orders (:func:`fit_rational`): a linear
   Sanathanan-Koerner iteration (Sanathanan & Koerner, IEEE TAC 8, 1963) gives a start, then a
   coherence-weighted nonlinear least-squares fit of log-magnitude and phase
   (``scipy.optimize.least_squares``) over a denominator written as a product of second-order
   factors with positive coefficients, so every fitted pole is stable; optionally with a pure delay;
4. fit the specimen impedance ``f / x = m s^2 + c s + k`` from the force and displacement
   responses (used by the multi-metric controller, Phillips & Spencer 2011, §5.6);
5. save the :class:`IdentifiedModel` as a JSON model file that model-based controllers load.

Sampling convention (CONTRIBUTING: ``xm, fm = step(ctrl)`` returns the values measured at the end
of the sample, the command held by the D/A during it): the sequence response from ``u_k`` to
``xm_k`` is ``z G_zoh(z)``, which below the Nyquist frequency equals
``G(j w) exp(+j w T/2) sinc(w T/2)`` (Franklin, Powell & Workman, *Digital Control of Dynamic
Systems*, 3rd ed., §6.3.1).  :func:`continuous_response` removes that factor so that the model
describes the continuous transfer system ``G(s)``; controllers discretise it at their own rate.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy import optimize, signal

from rths.errors import UserError
from rths.identification.frequency_response import FrequencyResponse, _check_band, h1_estimate

__all__ = [
    "IdentifiedModel",
    "IdentificationResult",
    "band_limited_white_noise",
    "chirp",
    "excitation",
    "continuous_response",
    "fit_rational",
    "fit_impedance",
    "identify_from_record",
    "MODEL_FORMAT",
    "validate_model_dict",
]

#: identifier and version written into every model file
MODEL_FORMAT = "rths.identified-model/1"


# ---------------------------------------------------------------------------------------------
# excitation
# ---------------------------------------------------------------------------------------------
def _check_excitation(amplitude, band_hz, duration_s, dt) -> tuple[float, float]:
    if not dt > 0:
        raise ValueError(f"dt must be a positive sample period in seconds, got {dt!r}")
    if not amplitude > 0:
        raise ValueError(f"amplitude must be positive (metres of command), got {amplitude!r}")
    if not duration_s > 0:
        raise ValueError(f"duration_s must be positive seconds, got {duration_s!r}")
    lo, hi = _check_band(band_hz, "band_hz")
    if hi >= 0.5 / dt:
        raise ValueError(f"band_hz upper edge {hi} Hz must be below the Nyquist frequency {0.5 / dt} Hz")
    return lo, hi


def _taper(n: int, dt: float, ramp_s: float = 0.5) -> np.ndarray:
    """Cosine ramps of ``ramp_s`` at both ends, so the actuator starts and ends at rest."""
    m = int(min(ramp_s / dt, n // 4))
    w = np.ones(n)
    if m > 0:
        ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(m) / m)
        w[:m] = ramp
        w[n - m:] = ramp[::-1]
    return w


def band_limited_white_noise(
    rms: float, band_hz: tuple[float, float], duration_s: float, dt: float, seed: int = 0
) -> np.ndarray:
    """Gaussian white noise band-limited to ``band_hz`` with RMS ``rms`` (before end tapers).

    A 6th-order Butterworth band-pass (low-pass when the lower edge is 0) applied forward and
    backward (zero phase) to white noise from ``numpy.random.default_rng(seed)``.
    """
    lo, hi = _check_excitation(rms, band_hz, duration_s, dt)
    n = int(round(duration_s / dt))
    rng = np.random.default_rng(seed)
    w = rng.standard_normal(n)
    fs = 1.0 / dt
    if lo > 0:
        sos = signal.butter(6, [lo, hi], btype="bandpass", fs=fs, output="sos")
    else:
        sos = signal.butter(6, hi, btype="lowpass", fs=fs, output="sos")
    x = signal.sosfiltfilt(sos, w)
    x *= rms / np.std(x)
    return x * _taper(n, dt)


def chirp(
    amplitude: float, band_hz: tuple[float, float], duration_s: float, dt: float,
    method: str = "logarithmic",
) -> np.ndarray:
    """A swept sine of peak ``amplitude`` from ``band_hz[0]`` to ``band_hz[1]`` (``scipy.signal.chirp``)."""
    lo, hi = _check_excitation(amplitude, band_hz, duration_s, dt)
    if method == "logarithmic" and lo <= 0:
        raise ValueError("band_hz lower edge must be > 0 for a logarithmic chirp; use method='linear'")
    n = int(round(duration_s / dt))
    t = np.arange(n) * dt
    x = amplitude * signal.chirp(t, f0=lo, t1=t[-1], f1=hi, method=method, phi=-90)
    return x * _taper(n, dt)


def excitation(
    kind: str, amplitude: float, band_hz: tuple[float, float], duration_s: float, dt: float,
    seed: int = 0,
) -> np.ndarray:
    """Identification command: ``kind`` is ``"blwn"`` (``amplitude`` = RMS) or ``"chirp"`` (peak)."""
    if kind == "blwn":
        return band_limited_white_noise(amplitude, band_hz, duration_s, dt, seed)
    if kind == "chirp":
        return chirp(amplitude, band_hz, duration_s, dt)
    raise ValueError(f"signal must be 'blwn' or 'chirp', got {kind!r}")


def continuous_response(fr: FrequencyResponse, dt: float) -> FrequencyResponse:
    """Remove the sampling factor ``exp(+j w dt/2) sinc(w dt/2)`` of ``u_k -> xm_k`` (module notes)."""
    x = np.pi * fr.f_hz * dt
    corr = np.exp(-1j * x) / np.sinc(fr.f_hz * dt)
    return FrequencyResponse(fr.f_hz, fr.response * corr, fr.coherence, fr.n_averages)


# ---------------------------------------------------------------------------------------------
# rational fit
# ---------------------------------------------------------------------------------------------
def _coherence_weight(fr: FrequencyResponse) -> np.ndarray:
    """Weights ``sqrt(gamma^2 / (1 - gamma^2))``: inverse standard deviation of log H1."""
    if fr.coherence is None:
        return np.ones(fr.f_hz.size)
    g2 = np.clip(fr.coherence, 1e-6, 0.9999)
    return np.sqrt(g2 / (1.0 - g2))


def _sk_fit(s, h, w, nb, na, iterations=8):
    """Sanathanan-Koerner iteration; ``s`` normalised; den constant term fixed to 1."""
    d_prev = np.ones_like(s)
    pow_b = np.vander(s, nb + 1, increasing=True)
    pow_a = np.vander(s, na + 1, increasing=True)[:, 1:]
    for _ in range(iterations):
        ww = w / np.abs(d_prev)
        # N(s) - H(s) (D(s) - 1) = H(s)   in unknowns b_0..b_nb, a_1..a_na
        m = np.hstack([pow_b, -h[:, None] * pow_a]) * ww[:, None]
        rhs = h * ww
        mr = np.vstack([m.real, m.imag])
        rr = np.concatenate([rhs.real, rhs.imag])
        theta, *_ = np.linalg.lstsq(mr, rr, rcond=None)
        b = theta[: nb + 1]
        a = np.concatenate([[1.0], theta[nb + 1:]])
        d_prev = np.polyval(a[::-1], s)
    return b[::-1], a[::-1]  # highest power first


def _quadratic_factors(den_hi_first: np.ndarray) -> tuple[list[tuple[float, float]], float | None]:
    """Split a denominator into stable quadratics (s^2 + a s + b) and at most one (s + p).

    Unstable roots are reflected into the left half plane (stable poles enforced).
    """
    roots = np.roots(den_hi_first)
    roots = np.where(roots.real > 0, -roots.real + 1j * roots.imag, roots)
    roots = np.where(np.abs(roots.real) < 1e-6, roots - 1e-3, roots)
    cplx = [r for r in roots if r.imag > 1e-9]
    real = sorted([r.real for r in roots if abs(r.imag) <= 1e-9])
    quads = [(-2.0 * r.real, abs(r) ** 2) for r in cplx]
    while len(real) >= 2:
        p1, p2 = -real.pop(0), -real.pop(0)
        quads.append((p1 + p2, p1 * p2))
    single = -real[0] if real else None
    return quads, single


def _den_from_params(logp: np.ndarray, nq: int, has_single: bool) -> np.ndarray:
    den = np.array([1.0])
    p = np.exp(logp)
    for i in range(nq):
        den = np.polymul(den, [1.0, p[2 * i], p[2 * i + 1]])
    if has_single:
        den = np.polymul(den, [1.0, p[2 * nq]])
    return den


def fit_rational(
    fr: FrequencyResponse,
    num_order: int,
    den_order: int,
    *,
    delay: bool = False,
    band_hz: tuple[float, float] | None = None,
    sk_iterations: int = 10,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Fit ``G(s) = N(s)/D(s) exp(-s tau)`` to a measured frequency response.

    Parameters
    ----------
    fr : FrequencyResponse
        Measured response (its coherence weights the fit).
    num_order, den_order : int
        Polynomial orders of N and D (``0 <= num_order <= den_order``).
    delay : bool
        Also fit a pure delay ``tau >= 0``.
    band_hz : (float, float), optional
        Fit only this band.
    sk_iterations : int
        Sanathanan-Koerner iterations for the starting point.

    Returns
    -------
    num, den : ndarray
        Coefficients, highest power first, ``den`` monic; every root of ``den`` is in the open left
        half plane.
    tau : float
        Fitted delay in seconds (0 when ``delay`` is False).

    Notes
    -----
    Residual (per frequency, weight ``sqrt(gamma^2/(1-gamma^2))``):
    ``log(G(j w_i) / H_i) = ln|G/H| + j angle(G/H)``, i.e. log-magnitude and phase errors in
    natural units.  Frequencies are normalised by the upper fit edge for conditioning.
    """
    if not (isinstance(num_order, (int, np.integer)) and isinstance(den_order, (int, np.integer))):
        raise ValueError(f"orders must be integers, got {num_order!r}, {den_order!r}")
    if not (0 <= num_order <= den_order and den_order >= 1):
        raise ValueError(
            f"orders must satisfy 0 <= num_order <= den_order, den_order >= 1; got {num_order},{den_order}"
        )
    part = fr.band(band_hz) if band_hz is not None else fr
    n_par = num_order + 1 + den_order + int(delay)
    if part.f_hz.size < n_par:
        raise ValueError(f"the fit band holds {part.f_hz.size} frequencies, fewer than the "
                         f"{n_par} parameters; widen band_hz or use a longer record")
    w0 = 2.0 * np.pi * part.f_hz[-1]
    s = 1j * 2.0 * np.pi * part.f_hz / w0
    h = part.response
    wt = _coherence_weight(part)

    def start(tau):
        """Stable SK start for a given delay: (log quadratic parameters, numerator, cost)."""
        hd = h * np.exp(s * w0 * tau)
        _, a0 = _sk_fit(s, hd, wt, num_order, den_order, sk_iterations)
        quads, single = _quadratic_factors(a0 / a0[0])
        logp = np.log(np.array([v for q in quads for v in q] + ([single] if single else [])))
        dv = np.polyval(_den_from_params(logp, len(quads), single is not None), s)
        # numerator: linear least squares on the relative error, given the stable denominator
        mm = np.vander(s, num_order + 1) / dv[:, None] * (wt / np.abs(hd))[:, None]
        rr = hd * wt / np.abs(hd)
        bnum, *_ = np.linalg.lstsq(np.vstack([mm.real, mm.imag]),
                                   np.concatenate([rr.real, rr.imag]), rcond=None)
        g = np.polyval(bnum, s) / dv
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.log(g / hd)
        cost = np.sum(wt**2 * np.abs(np.where(np.isfinite(e), e, 10.0)) ** 2)
        return quads, single, logp, bnum, cost

    taus = [0.0]
    if delay:
        # grid of delays up to the phase delay at the top of the band, best SK start kept
        ph = np.unwrap(np.angle(h))
        ph -= 2 * np.pi * np.round(ph[0] / (2 * np.pi))
        tau_max = max(-ph[-1] / (2 * np.pi * part.f_hz[-1]), 0.0)
        taus = list(np.linspace(0.0, tau_max, 41))
    starts = [(start(t), t) for t in taus]
    (quads, single, logp, bnum, _), tau0 = min(starts, key=lambda st: st[0][4])

    nq, has_single = len(quads), single is not None
    nl = logp.size

    def model(theta):
        den = _den_from_params(theta[:nl], nq, has_single)
        num = theta[nl: nl + num_order + 1]
        g = np.polyval(num, s) / np.polyval(den, s)
        if delay:
            g = g * np.exp(-s * w0 * theta[-1])
        return g

    def resid(theta):
        g = model(theta)
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.log(g / h)
        e = np.where(np.isfinite(e), e, 10.0)
        return np.concatenate([(e.real * wt), (np.angle(g / h) * wt)])

    theta0 = np.concatenate([logp, bnum, [tau0] if delay else []])
    lb = np.full(theta0.size, -np.inf)
    if delay:
        lb[-1] = 0.0
    sol = optimize.least_squares(resid, theta0, bounds=(lb, np.inf), x_scale="jac", max_nfev=4000)
    theta = sol.x
    den_n = _den_from_params(theta[:nl], nq, has_single)
    num_n = theta[nl: nl + num_order + 1]
    # undo the normalisation s_n = s / w0: coefficient of s^k scales by w0^-k
    kd = np.arange(den_order, -1, -1)
    kn = np.arange(num_order, -1, -1)
    den = den_n / w0**kd
    num = num_n / w0**kn
    num, den = num / den[0], den / den[0]
    tau = float(theta[-1]) if delay else 0.0
    return num, den, tau


def fit_impedance(fx: FrequencyResponse, band_hz: tuple[float, float] | None = None) -> tuple[float, float, float]:
    """Fit ``f/x(j w) = k - m w^2 + j c w`` (specimen mass, damping, stiffness) by weighted LS.

    ``fx`` is the force-over-displacement response (ratio of the two H1 estimates).
    """
    part = fx.band(band_hz) if band_hz is not None else fx
    w = 2.0 * np.pi * part.f_hz
    wt = _coherence_weight(part)
    z = part.response
    # real part: k - m w^2 ; imaginary part: c w
    a_re = np.column_stack([np.ones_like(w), -(w**2)]) * wt[:, None]
    km, *_ = np.linalg.lstsq(a_re, z.real * wt, rcond=None)
    c = float(np.sum(wt**2 * w * z.imag) / np.sum(wt**2 * w**2))
    return float(km[1]), c, float(km[0])


# ---------------------------------------------------------------------------------------------
# the model
# ---------------------------------------------------------------------------------------------
@dataclass
class IdentifiedModel:
    """A transfer-system model identified from a test: ``x(s)/u(s) = num/den exp(-s delay_s)``.

    Attributes
    ----------
    num, den : list of float
        Continuous command-to-displacement transfer function, highest power first.
    delay_s : float
        Pure delay of the model (0 if none was fitted).
    specimen : dict
        Specimen impedance ``f/x = m s^2 + c s + k`` as ``{"m": .., "c": .., "k": ..}`` (SI), or
        empty when no force was measured.
    band_hz : (float, float)
        The band where the model is trusted (the fit band with good coherence).
    noise_rms : dict
        Measurement-noise RMS estimated from the identification (``{"x": m, "f": N}``).
    dt : float
        Sample period of the identification test.
    meta : dict
        Free-form provenance (signal, amplitude, seed, orders, fit errors ...).
    """

    num: list
    den: list
    delay_s: float = 0.0
    specimen: dict = field(default_factory=dict)
    band_hz: tuple = (0.0, 30.0)
    noise_rms: dict = field(default_factory=dict)
    dt: float = 1.0 / 4096
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.num = [float(v) for v in np.atleast_1d(self.num)]
        self.den = [float(v) for v in np.atleast_1d(self.den)]
        if not (np.all(np.isfinite(self.num)) and np.all(np.isfinite(self.den))):
            raise ValueError("num and den must hold finite numbers (a NaN or infinite coefficient)")
        if not (np.isfinite(self.delay_s) and self.delay_s >= 0):
            raise ValueError(f"delay_s must be a finite delay >= 0 in seconds, got {self.delay_s!r}")
        if len(self.den) < 1 or self.den[0] == 0:
            raise ValueError("den must start with a non-zero leading coefficient")
        if len(self.num) > len(self.den):
            raise ValueError("num must not have a higher order than den (a proper model)")
        self.band_hz = tuple(float(v) for v in self.band_hz)

    # -- responses --------------------------------------------------------------------------
    def frequency_response(self, f_hz) -> np.ndarray:
        """Complex response ``x/u`` of the continuous model at ``f_hz`` (Hz)."""
        s = 2j * np.pi * np.asarray(f_hz, dtype=float)
        return np.polyval(self.num, s) / np.polyval(self.den, s) * np.exp(-s * self.delay_s)

    def force_frequency_response(self, f_hz) -> np.ndarray:
        """Complex response ``f/u`` (needs the specimen impedance)."""
        if not self.specimen:
            raise ValueError("this model has no specimen impedance; identify with force measured")
        w = 2.0 * np.pi * np.asarray(f_hz, dtype=float)
        z = self.specimen["k"] - self.specimen["m"] * w**2 + 1j * self.specimen["c"] * w
        return z * self.frequency_response(f_hz)

    def dc_gain(self) -> float:
        """Static gain ``num(0)/den(0)``."""
        return float(self.num[-1] / self.den[-1])

    def delay_estimate_s(self, band_hz: tuple[float, float] = (0.5, 5.0)) -> float:
        """Equivalent delay of the model (s): phase-slope fit over ``band_hz`` (default 0.5-5 Hz).

        This is the delay a delay compensator should cancel for earthquake-type trajectories,
        whose energy lies mostly below 5 Hz (about 25 ms for the benchmark plant).
        """
        from rths.identification.frequency_response import equivalent_delay

        f = np.linspace(*_check_band(band_hz, "band_hz"), 200)
        f = f[f > 0]
        return equivalent_delay(FrequencyResponse(f, self.frequency_response(f)))

    # -- python-control views ------------------------------------------------------------
    def transfer_function(self):
        """The rational part as a ``control.TransferFunction`` (without the pure delay)."""
        import control

        return control.tf(self.num, self.den)

    def state_space(self, with_force: bool = False):
        """Continuous state-space realisation ``(A, B, C, D)`` of the rational part.

        With ``with_force`` the output matrix has a second row for the force,
        ``f = k x + c x' + m x''`` computed from the state (valid when the relative degree is at
        least 3, so that ``x'`` and ``x''`` need no input feedthrough).
        """
        import control

        sys = control.ss(control.tf(self.num, self.den))
        a, b, c, d = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
        if with_force:
            if not self.specimen:
                raise ValueError("this model has no specimen impedance; identify with force measured")
            if len(self.den) - len(self.num) < 3:
                raise ValueError("a force output from the state needs a model of relative degree >= 3")
            sp = self.specimen
            cf = sp["k"] * c + sp["c"] * c @ a + sp["m"] * c @ a @ a
            c = np.vstack([c, cf])
            d = np.zeros((2, 1))
        return a, b, c, d

    # -- files -------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = asdict(self)
        d["band_hz"] = list(self.band_hz)
        return {"format": MODEL_FORMAT, **d}

    def save(self, path) -> Path:
        """Write the model as JSON (format ``rths.identified-model/1``)."""
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path) -> IdentifiedModel:
        """Read a model file written by :meth:`save`.

        Every field is checked here, so that a bad file fails at load with one line naming the
        file and the field (:func:`validate_model_dict`), not later inside a controller design.

        Raises
        ------
        ValueError
            The file is missing, not JSON, not an rths model, or a field is missing or bad.
        """
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise UserError(f"model file {path}: cannot be read ({exc.strerror or exc}); give a file "
                             "written by 'rths identify --out'") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise UserError(f"model file {path} is not JSON ({exc}); give a file written by "
                             "'rths identify --out'") from None
        if not isinstance(data, dict) or data.get("format") != MODEL_FORMAT:
            raise UserError(f"model file {path} is not an rths identified model "
                             f"(format {MODEL_FORMAT!r} expected)")
        return cls(**validate_model_dict(data, f"model file {path}"))


def _finite_list(data: dict, key: str, where: str, *, min_len: int = 1) -> list[float]:
    value = data[key]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or len(value) < min_len or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise UserError(f"{where}: field {key!r} must be a list of numbers (highest power first), "
                         f"got {value!r}")
    out = [float(v) for v in value]
    if not all(np.isfinite(out)):
        raise UserError(f"{where}: field {key!r} holds NaN or infinite values: {value!r}")
    return out


def _finite_number(value, key: str, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise UserError(f"{where}: field {key!r} must be a finite number, got {value!r}")
    if positive and not value > 0:
        raise UserError(f"{where}: field {key!r} must be positive, got {value!r}")
    if nonneg and not value >= 0:
        raise UserError(f"{where}: field {key!r} must be >= 0, got {value!r}")
    return float(value)


def validate_model_dict(data: dict, where: str = "model") -> dict:
    """Check the fields of a model file's JSON and return the constructor's keyword arguments.

    ``num`` and ``den`` (required): lists of finite numbers, highest power first, ``den[0] != 0``,
    no more numerator than denominator coefficients, and every root of ``den`` in the open left
    half plane (the transfer system is the servo-controller's closed loop, which is stable).
    ``delay_s`` >= 0, ``dt`` > 0, ``band_hz`` two frequencies ``0 <= low < high``,
    ``specimen`` empty or ``{"m", "c", "k"}`` finite, ``noise_rms`` finite non-negative values.

    Parameters
    ----------
    data : dict
        The parsed JSON (the ``format`` key is ignored here).
    where : str
        Names the source in the messages (the file path).

    Raises
    ------
    ValueError
        One line: ``"<where>: field '<name>' ..."``.
    """
    for key in ("num", "den"):
        if key not in data:
            raise UserError(f"{where}: field {key!r} is missing; a model file needs 'num' and 'den' "
                             "(write one with 'rths identify --out')")
    num = _finite_list(data, "num", where)
    den = _finite_list(data, "den", where)
    if den[0] == 0:
        raise UserError(f"{where}: field 'den' must start with a non-zero leading coefficient, got {den!r}")
    if len(num) > len(den):
        raise UserError(f"{where}: field 'num' has more coefficients than 'den'; the model must be "
                         "proper (no more zeros than poles)")
    if not any(num):
        raise UserError(f"{where}: field 'num' is all zeros: the model has no response")
    roots = np.roots(den)
    if roots.size and np.max(roots.real) >= 0:
        bad = roots[np.argmax(roots.real)]
        raise UserError(f"{where}: field 'den' has a root at s = {bad:.4g} (real part >= 0): the model "
                         "is not stable; identify the closed servo loop")
    out = {"num": num, "den": den}
    if "delay_s" in data:
        out["delay_s"] = _finite_number(data["delay_s"], "delay_s", where, nonneg=True)
    if "dt" in data:
        out["dt"] = _finite_number(data["dt"], "dt", where, positive=True)
    if "band_hz" in data:
        band = data["band_hz"]
        if not (isinstance(band, list) and len(band) == 2):
            raise UserError(f"{where}: field 'band_hz' must be [low, high] in Hz, got {band!r}")
        lo, hi = (_finite_number(v, "band_hz", where, nonneg=True) for v in band)
        if not lo < hi:
            raise UserError(f"{where}: field 'band_hz' must be [low, high] with low < high, got {band!r}")
        out["band_hz"] = (lo, hi)
    if "specimen" in data:
        sp = data["specimen"]
        if not isinstance(sp, dict):
            raise UserError(f"{where}: field 'specimen' must be an object {{'m', 'c', 'k'}} or empty, got {sp!r}")
        if sp:
            missing = [k for k in ("m", "c", "k") if k not in sp]
            if missing:
                raise UserError(f"{where}: field 'specimen' lacks {', '.join(missing)} (mass kg, damping "
                                 "N s/m, stiffness N/m)")
            out["specimen"] = {k: _finite_number(sp[k], f"specimen.{k}", where) for k in ("m", "c", "k")}
        else:
            out["specimen"] = {}
    if "noise_rms" in data:
        nr = data["noise_rms"]
        if not isinstance(nr, dict):
            raise UserError(f"{where}: field 'noise_rms' must be an object like {{'x': m, 'f': N}}, got {nr!r}")
        out["noise_rms"] = {k: _finite_number(v, f"noise_rms.{k}", where, nonneg=True) for k, v in nr.items()}
    if "meta" in data:
        if not isinstance(data["meta"], dict):
            raise UserError(f"{where}: field 'meta' must be an object, got {data['meta']!r}")
        out["meta"] = data["meta"]
    return out


# ---------------------------------------------------------------------------------------------
# the whole procedure
# ---------------------------------------------------------------------------------------------
@dataclass
class IdentificationResult:
    """Everything an identification produced: the model, the estimates and the records."""

    model: IdentifiedModel
    displacement: FrequencyResponse  # continuous-time corrected H1 estimate of x/u
    force: FrequencyResponse | None  # continuous-time corrected H1 estimate of f/u
    u: np.ndarray
    xm: np.ndarray
    fm: np.ndarray
    dt: float


def _noise_rms(y: np.ndarray, u: np.ndarray, dt: float, nperseg: int, band_hz) -> float:
    """Output noise RMS, assuming white sensor noise (the benchmark's, Silva, Gomez, Maghareh, Dyke & Spencer 2020).

    The noise density is the median of the incoherent output spectrum ``(1 - gamma^2) G_yy``
    above 1.5 times the excitation band (where the output is noise only), or over all
    frequencies when the band reaches the Nyquist frequency; RMS = sqrt(density * fs / 2).
    """
    fs = 1.0 / dt
    kw = {"fs": fs, "nperseg": nperseg, "noverlap": nperseg // 2}
    f, pyy = signal.welch(y, **kw)
    _, coh = signal.coherence(u, y, **kw)
    incoherent = (1.0 - coh) * pyy
    above = f > 1.5 * band_hz[1]
    density = np.median(incoherent[above] if np.count_nonzero(above) > 8 else incoherent[1:])
    return float(np.sqrt(density * fs / 2.0))


def identify_from_record(
    u: np.ndarray,
    xm: np.ndarray,
    fm: np.ndarray,
    *,
    dt: float,
    signal_kind: str = "blwn",
    amplitude: float = 0.4e-3,
    band_hz: tuple[float, float] = (0.1, 100.0),
    duration_s: float = 40.0,
    orders: tuple[int, int] = (0, 5),
    fit_band_hz: tuple[float, float] | None = None,
    delay: bool = False,
    seed: int = 0,
    nperseg: int | None = None,
) -> IdentificationResult:
    """Identify the transfer system from an excitation record (Phillips & Spencer 2011, §6.2).

    The record is what the experimental site measured while its setup was driven with ``u``
    (:func:`rths.sites.lab.identification.identify` runs the excitation through the site's own setup,
    in process or through the CAN wire).

    Parameters
    ----------
    u, xm, fm : (N,) arrays
        Command and the displacement and force measured at the end of each sample.
    dt : float
        Sample period of the setup.
    signal_kind, amplitude, band_hz, duration_s, seed : see :func:`excitation`
        How ``u`` was made (recorded in the model's metadata; ``band_hz`` also bounds the fit).
    orders : (int, int)
        Numerator and denominator orders of the command-to-displacement model.
    fit_band_hz : (float, float), optional
        Band used for the fit and declared trusted (default: the excitation band up to 80 % of
        its upper edge).
    delay : bool
        Fit a pure delay too.
    nperseg : int, optional
        Welch segment length (default one second of samples, 1 Hz resolution).
    """
    u, xm, fm = (np.asarray(a, dtype=float) for a in (u, xm, fm))
    fs = 1.0 / dt
    if nperseg is None:
        nperseg = int(min(round(fs), u.size // 8))
    if fit_band_hz is None:
        fit_band_hz = (max(band_hz[0], 1.0 / (nperseg * dt)), 0.8 * band_hz[1])
    hx = continuous_response(h1_estimate(u, xm, fs, nperseg=nperseg), dt)
    hf = continuous_response(h1_estimate(u, fm, fs, nperseg=nperseg), dt)
    num, den, tau = fit_rational(hx, *orders, delay=delay, band_hz=fit_band_hz)
    # specimen impedance from the ratio of the two estimates, over the well-excited band
    fx = FrequencyResponse(hx.f_hz, hf.response / hx.response,
                           np.minimum(hx.coherence, hf.coherence), hx.n_averages)
    imp_band = (fit_band_hz[0], min(fit_band_hz[1], 40.0))
    m, c, k = fit_impedance(fx, imp_band)
    fit_part = hx.band(fit_band_hz)
    g = np.polyval(num, 2j * np.pi * fit_part.f_hz) / np.polyval(den, 2j * np.pi * fit_part.f_hz) \
        * np.exp(-2j * np.pi * fit_part.f_hz * tau)
    err_db = 20 * np.log10(np.abs(g / fit_part.response))
    err_deg = np.degrees(np.angle(g / fit_part.response))
    model = IdentifiedModel(
        num=num, den=den, delay_s=tau, specimen={"m": m, "c": c, "k": k},
        band_hz=tuple(fit_band_hz),
        noise_rms={"x": _noise_rms(xm, u, dt, nperseg, band_hz),
                   "f": _noise_rms(fm, u, dt, nperseg, band_hz)},
        dt=dt,
        meta={"signal": signal_kind, "amplitude": amplitude, "band_hz": list(band_hz),
              "duration_s": duration_s, "orders": list(orders), "seed": seed, "nperseg": nperseg,
              "fit_max_error_db": float(np.max(np.abs(err_db))),
              "fit_max_error_deg": float(np.max(np.abs(err_deg)))},
    )
    return IdentificationResult(model, hx, hf, u, xm, fm, dt)
