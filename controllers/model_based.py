"""Model-based actuator control: feedforward inverse and LQG feedback from an identified model.

* ``model-based-ff``: the inverse of the identified command-to-displacement model (Carrion &
  Spencer, *Model-based strategies for real-time hybrid testing*, NSEL report 006, 2007; Phillips
  & Spencer, *Model-based feedforward-feedback actuator control for real-time hybrid simulation*,
  J. Struct. Eng. 139(7), 2013).  The improper inverse ``1/G(s) ~ c0 + c1 s + ... + cn s^n`` is
  realised with backward differences of the desired trajectory, ``[1], [1 -1]/dt,
  [1 -2 1]/dt^2, [1 -3 3 -1]/dt^3`` (Phillips, Chen, Spencer & Ricles, *Actuator control for
  real-time hybrid simulation*, 2014), or with the velocity and acceleration the integrator
  supplies; the low-pass alternative ``(c0 + ... + cn s^n) / (1 + s/wc)^n`` (a proper inverse
  with added fast poles, Tustin) is there for comparison.
* ``model-based-fffb``: the same feedforward plus model-based feedback, an LQG regulator on the
  state-space realisation of the identified model (``control.dlqr`` and ``control.dlqe``,
  zero-order-hold discretisation at ``dt``), with a low-pass shaping filter in series with the
  feedback command so that the feedback effort stays in the band where the model is trusted,
  and an integral of the tracking error in the LQR cost (Phillips & Spencer 2013, §§3-4; NSEL
  report 028, 2011, ch. 5).
* ``multi-metric``: the same with a Kalman filter that uses displacement *and* force, the
  force predicted from the state through the identified specimen impedance (Phillips & Spencer
  2011, §5.6), for better estimates of the actuator's velocity and acceleration.

Timing (that of the hybrid loop, :mod:`rths.sites.loop.hybrid`): at sample ``k`` the controller receives
``x_d(t_k)`` and the measurement ``x_m(t_k)`` taken at the end of the previous sample, and its
command is held during ``[t_k, t_k+1]``.  The discrete plant from command to that measurement is
the zero-order-hold equivalent ``G_zoh(z)`` of the model (strictly proper).  The coefficients
``c_i`` are therefore not read off a Taylor series of ``1/G(s)``: they are the weighted
least-squares solution of ``G_zoh(e^{jwT}) P(e^{jwT}) = 1`` over the feedforward band, ``P`` the
realised difference operator, which absorbs the hold and the lags of the backward differences.

Every design uses only the identified model (:class:`rths.identification.siso.IdentifiedModel`);
one design serves every case and every perturbed plant.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg, signal

from rths.controllers.base import Controller, DiscreteSISO, register

__all__ = [
    "ModelBasedFeedforward",
    "ModelBasedFFFB",
    "MultiMetric",
    "discrete_model",
    "inverse_coefficients",
    "LQGFeedback",
    "design_lqg",
]


# ---------------------------------------------------------------------------------------------
# models and the feedforward inverse
# ---------------------------------------------------------------------------------------------
def _check_model(model):
    from rths.identification.siso import IdentifiedModel

    if isinstance(model, (str,)) or hasattr(model, "__fspath__"):
        model = IdentifiedModel.load(model)
    if model is None or not hasattr(model, "frequency_response"):
        raise ValueError("model must be an IdentifiedModel (from 'rths identify' or "
                         "rths.identification.siso.identify); pass model=...")
    return model


def discrete_model(model, dt: float, with_force: bool = False):
    """Zero-order-hold discretisation ``(Ad, Bd, Cd)`` of the model's balanced realisation.

    The state-space realisation of ``num/den`` is balanced with ``scipy.linalg.matrix_balance``
    (diagonal similarity) before ``scipy.signal.cont2discrete`` (zoh).  With ``with_force`` the
    output matrix has a second row for the force (``IdentifiedModel.state_space``).
    """
    a, b, c, d = model.state_space(with_force=with_force)
    _, (scale, _) = linalg.matrix_balance(a, permute=False, separate=True)
    t = np.diag(scale)
    ti = np.diag(1.0 / scale)
    a, b, c = ti @ a @ t, ti @ b, c @ t
    ad, bd, cd, _, _ = signal.cont2discrete((a, b, c, d), dt, method="zoh")
    return ad, bd, cd


def _zoh_response(ad, bd, cd, dt, f_hz) -> np.ndarray:
    """``Cd (zI - Ad)^-1 Bd`` at ``z = exp(j 2 pi f dt)`` (first output)."""
    n = ad.shape[0]
    out = np.empty(len(f_hz), dtype=complex)
    for i, f in enumerate(f_hz):
        z = np.exp(2j * np.pi * f * dt)
        out[i] = (cd[0] @ np.linalg.solve(z * np.eye(n) - ad, bd[:, 0]))
    return out


def _basis(kind: str, order: int, f_hz: np.ndarray, dt: float) -> np.ndarray:
    """Columns: the frequency responses of the realised derivative operators 0..order."""
    z1 = np.exp(-2j * np.pi * f_hz * dt)
    back = (1.0 - z1) / dt
    jw = 2j * np.pi * f_hz
    cols = []
    for i in range(order + 1):
        if kind == "backward":
            cols.append(back**i)
        elif kind == "trial":  # x, v, a from the integrator; higher ones by backward differences
            cols.append(jw**i if i <= 2 else jw**2 * back ** (i - 2))
        else:  # exact derivatives (continuous), for the low-pass realisation
            cols.append(jw**i)
    return np.column_stack(cols)


def inverse_coefficients(model, dt: float, order: int = 3, band_hz=(0.0, 20.0), *,
                         realisation: str = "backward", n_freq: int = 300) -> np.ndarray:
    """Coefficients ``c_0..c_n`` of the realised inverse ``P = sum c_i D_i`` (module notes).

    Least squares on ``G_zoh(e^{jwT}) P(e^{jwT}) - 1`` at ``n_freq`` frequencies spread
    uniformly over ``band_hz``, with the DC condition ``G(0) c_0 = 1`` enforced.

    Parameters
    ----------
    model : IdentifiedModel
    dt : float
    order : int
        Highest derivative (1..4).
    band_hz : (float, float)
        Band of the fit.
    realisation : {"backward", "trial", "continuous"}
        Which derivative operators ``D_i`` realise the inverse (see :func:`_basis`).
    """
    if not (isinstance(order, (int, np.integer)) and 1 <= order <= 4):
        raise ValueError(f"order must be an integer 1..4 (highest derivative), got {order!r}")
    lo, hi = (float(v) for v in band_hz)
    if not (0 <= lo < hi < 0.5 / dt):
        raise ValueError(f"band_hz must satisfy 0 <= low < high < Nyquist, got {band_hz!r}")
    model = _check_model(model)
    ad, bd, cd = discrete_model(model, dt)
    f = np.linspace(max(lo, 1e-3), hi, n_freq)
    g = _zoh_response(ad, bd, cd, dt, f)
    if model.delay_s:
        g = g * np.exp(-2j * np.pi * f * model.delay_s)
    phi = _basis(realisation, order, f, dt) * g[:, None]
    c0 = 1.0 / model.dc_gain()
    rhs = 1.0 - phi[:, 0] * c0
    m = phi[:, 1:]
    scale = np.abs(m).max(axis=0)
    m = m / scale
    sol, *_ = np.linalg.lstsq(np.vstack([m.real, m.imag]), np.concatenate([rhs.real, rhs.imag]),
                              rcond=None)
    return np.concatenate([[c0], sol / scale])


def _fir_from_backward(c: np.ndarray, dt: float) -> list[float]:
    """Taps of ``sum_i c_i ((1 - z^-1)/dt)^i`` as an FIR filter in ``z^-1``."""
    taps = np.zeros(len(c))
    for i, ci in enumerate(c):
        poly = np.array([1.0])
        for _ in range(i):
            poly = np.convolve(poly, [1.0, -1.0])
        taps[: poly.size] += ci * poly / dt**i
    return [float(v) for v in taps]


class _Feedforward:
    """The realised inverse: ``u_ff = step(xd, vd, ad)``."""

    def __init__(self, model, dt, order, band_hz, realisation, lowpass_hz):
        self.kind = realisation
        if realisation == "backward":
            self.c = inverse_coefficients(model, dt, order, band_hz, realisation="backward")
            self.taps = _fir_from_backward(self.c, dt)
        elif realisation == "trial":
            self.c = inverse_coefficients(model, dt, order, band_hz, realisation="trial")
        elif realisation == "lowpass":
            self.c = inverse_coefficients(model, dt, order, band_hz, realisation="continuous")
            if not lowpass_hz > 0:
                raise ValueError(f"lowpass_hz must be a positive frequency, got {lowpass_hz!r}")
            wc = 2 * np.pi * lowpass_hz
            num = self.c[::-1]
            den = np.array([1.0])
            for _ in range(order):
                den = np.polymul(den, [1.0 / wc, 1.0])
            b, a, _ = signal.cont2discrete((num, den), dt, method="bilinear")
            self.filter = DiscreteSISO(np.ravel(b), np.ravel(a))
        else:
            raise ValueError(f"realisation must be 'backward', 'trial' or 'lowpass', got {realisation!r}")
        self.dt = dt
        self.reset()

    def reset(self):
        self.hist = [0.0] * (len(self.c))
        self.a_prev = [0.0, 0.0]
        if self.kind == "lowpass":
            self.filter.reset()

    def step(self, xd, vd=None, ad=None) -> float:
        if self.kind == "backward":
            h = self.hist
            h.pop()
            h.insert(0, xd)
            return sum(t * x for t, x in zip(self.taps, h))
        if self.kind == "lowpass":
            return self.filter.step(xd)
        c = self.c
        if vd is None or ad is None:
            raise ValueError("realisation='trial' needs vd and ad from the integrator")
        u = c[0] * xd + c[1] * vd
        if len(c) > 2:
            u += c[2] * ad
        if len(c) > 3:  # third (and fourth) derivative by backward differences of ad
            a1, a2 = self.a_prev
            u += c[3] * (ad - a1) / self.dt
            if len(c) > 4:
                u += c[4] * (ad - 2 * a1 + a2) / self.dt**2
            self.a_prev = [ad, a1]
        return u


def _default_ff_band(model) -> tuple[float, float]:
    return (0.0, min(20.0, float(model.band_hz[1])))


@register
class ModelBasedFeedforward(Controller):
    """Inverse of the identified model (Carrion & Spencer 2007; Phillips et al. 2014).

    Parameters
    ----------
    dt : float
        Sample period (s).
    model : IdentifiedModel or path
        Identified transfer-system model (``rths identify``).
    order : int
        Highest derivative of the inverse (default 3, as in Phillips & Spencer 2013).
    band_hz : (float, float), optional
        Band over which the realised inverse matches the model (default 0-20 Hz, within the
        model's trusted band: with order 3 the realised inverse of the benchmark model is within
        0.2 ms of the model below 10 Hz; 0-30 Hz spreads the error to 0.6 ms).
    realisation : {"backward", "trial", "lowpass"}
        Backward differences of ``x_d`` (default), the integrator's ``v_d, a_d``, or the proper
        inverse with ``order`` added poles at ``lowpass_hz`` (comparison).
    lowpass_hz : float
        Corner of the added poles of the low-pass realisation (default 60 Hz).
    """

    name = "model-based-ff"
    description = "inverse of the identified model, backward-difference derivatives (Carrion & Spencer 2007)"
    needs_model = True

    def __init__(self, dt: float, model=None, order: int = 3, band_hz=None,
                 realisation: str = "backward", lowpass_hz: float = 60.0) -> None:
        super().__init__(dt)
        self.model = _check_model(model)
        band = tuple(band_hz) if band_hz is not None else _default_ff_band(self.model)
        self.ff = _Feedforward(self.model, self.dt, order, band, realisation, lowpass_hz)
        self.uses_trial_derivatives = realisation == "trial"

    def reset(self) -> None:
        self.ff.reset()

    def step(self, xd, xm, fm, vd=None, ad=None):
        return self.ff.step(xd, vd, ad)


# ---------------------------------------------------------------------------------------------
# LQG feedback
# ---------------------------------------------------------------------------------------------
class LQGFeedback:
    """A designed LQG feedback law as one discrete state-space system ``e -> u_fb``.

    ``xi[k+1] = A xi[k] + B e[k]``, ``u_fb[k] = C xi[k] + D e[k]``, with ``e`` the measured
    deviations from the feedforward's prediction (displacement, and force for multi-metric).

    Attributes
    ----------
    A, B, C, D : ndarray
        The controller.
    K : ndarray
        LQR gain on the augmented state [plant, shaping filter, error integral].
    M : ndarray
        Kalman (current-estimate) gain.
    plant : tuple
        ``(Ad, Bd, Cd)`` of the discretised model used by the design.
    """

    def __init__(self, A, B, C, D, K, M, plant):
        self.A, self.B, self.C, self.D = (np.asarray(m, dtype=float) for m in (A, B, C, D))
        self.K, self.M, self.plant = K, M, plant
        self.n_inputs = self.B.shape[1]
        self._A = self.A
        self._b = self.B[:, 0].copy()
        self._c = self.C[0].copy()
        self._d = float(self.D[0, 0])
        if self.n_inputs == 2:
            self._b2 = self.B[:, 1].copy()
            self._d2 = float(self.D[0, 1])
        self.reset()

    def reset(self) -> None:
        self.xi = np.zeros(self.A.shape[0])

    def step(self, e) -> float:
        """One sample: deviation ``e`` (float, or a pair for two measurements) -> ``u_fb``."""
        xi = self.xi
        if self.n_inputs == 1:
            u = float(self._c.dot(xi)) + self._d * e
            self.xi = self._A.dot(xi) + self._b * e
        else:
            e1, e2 = e
            u = float(self._c.dot(xi)) + self._d * e1 + self._d2 * e2
            self.xi = self._A.dot(xi) + self._b * e1 + self._b2 * e2
        return u

    def as_statespace(self, dt: float):
        """The controller as a ``control.StateSpace`` with sample time ``dt``."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, dt)


def _with_input_delay(ap, bp, cp, nd: int):
    """Append ``nd`` samples of input delay (a shift register) to a discrete plant."""
    if nd <= 0:
        return ap, bp, cp
    n = ap.shape[0]
    a = np.zeros((n + nd, n + nd))
    a[:n, :n] = ap
    a[:n, n + nd - 1] = bp[:, 0]
    for i in range(1, nd):
        a[n + i, n + i - 1] = 1.0
    b = np.zeros((n + nd, 1))
    b[n, 0] = 1.0
    c = np.hstack([cp, np.zeros((cp.shape[0], nd))])
    return a, b, c


def design_lqg(model, dt: float, *, shaping_hz: float = 25.0, integral_hz: float = 6.0,
               q_error: float = 1.0, r_effort: float = 1.0e-4, process_rms: float = 3.0e-4,
               use_force: bool = False, force_model_error: float = 0.03) -> LQGFeedback:
    """Design the LQG feedback of ``model-based-fffb`` / ``multi-metric`` from an identified model.

    Augmented plant (zero-order hold at ``dt``): model ``(Ad, Bd, Cd)`` driven through a
    second-order Butterworth shaping filter ``F`` at ``shaping_hz`` (the feedback command is
    ``u_fb = F v``), and an integral of the displacement error.  LQR (``control.dlqr``) on

        J = sum q_error (y^2 + (2 pi integral_hz)^2 x_I^2) / xs^2 + r_effort v^2 / xs^2,

    ``xs`` a 1 mm scale; Kalman filter (``control.dlqe``) for the plant state with process noise
    at the plant input (RMS ``process_rms``, default 0.3 mm: it sets the estimator bandwidth and
    was tuned on the nominal identified model for a sensitivity of about 0.34 at 3.6 Hz, the
    first mode of the benchmark structure, with a peak of 1.8 near 40 Hz) and measurement noise from the
    model's ``noise_rms``.  With ``use_force`` the filter also reads the force, whose noise is
    inflated by ``force_model_error`` times the specimen stiffness times 1 mm to cover the
    specimen-model error (perturbed plants).  A model with a pure delay gets that delay, rounded
    to whole samples, as a shift register at the plant input.

    Returns
    -------
    LQGFeedback
        The controller from measured deviations to the feedback command.
    """
    import control

    model = _check_model(model)
    for name, v in (("shaping_hz", shaping_hz), ("integral_hz", integral_hz), ("q_error", q_error),
                    ("r_effort", r_effort)):
        if not v > 0:
            raise ValueError(f"{name} must be positive, got {v!r}")
    if shaping_hz >= 0.5 / dt:
        raise ValueError(f"shaping_hz must be below the Nyquist frequency {0.5 / dt} Hz")
    ap, bp, cp = discrete_model(model, dt, with_force=use_force)
    ap, bp, cp = _with_input_delay(ap, bp, cp, int(round(model.delay_s / dt)))
    n = ap.shape[0]
    # shaping filter F: 2nd-order Butterworth low-pass, zoh-free (bilinear) discretisation
    bf, af = signal.butter(2, shaping_hz, fs=1.0 / dt)
    fss = signal.tf2ss(bf, af)
    a_f, b_f, c_f, d_f = (np.atleast_2d(m) for m in fss)
    nf = a_f.shape[0]
    # augmented state z = [x_p, x_F, x_I]; input v
    na = n + nf + 1
    A = np.zeros((na, na))
    B = np.zeros((na, 1))
    A[:n, :n] = ap
    A[:n, n:n + nf] = bp @ c_f
    B[:n] = bp @ d_f
    A[n:n + nf, n:n + nf] = a_f
    B[n:n + nf] = b_f
    A[-1, :n] = dt * cp[0]
    A[-1, -1] = 1.0
    xs = 1.0e-3
    wi = 2 * np.pi * integral_hz
    cy = np.zeros((1, na))
    cy[0, :n] = cp[0]
    ci = np.zeros((1, na))
    ci[0, -1] = wi
    Q = q_error * (cy.T @ cy + ci.T @ ci) / xs**2
    R = np.array([[r_effort]]) / xs**2
    K, _, _ = control.dlqr(A, B, Q, R)
    K = np.asarray(K)
    # Kalman filter on the plant alone
    noise = model.noise_rms or {}
    sx = float(noise.get("x", 1.6e-5))
    w_rms = float(process_rms)
    if use_force:
        k_sp = float(model.specimen["k"])
        sf = float(np.hypot(noise.get("f", 2.18), force_model_error * k_sp * xs))
        RN = np.diag([sx**2, sf**2])
        cm = cp
    else:
        RN = np.array([[sx**2]])
        cm = cp[:1]
    _, P, _ = control.dlqe(ap, bp, cm, np.array([[w_rms**2]]), RN)
    P = np.asarray(P)
    M = P @ cm.T @ np.linalg.inv(cm @ P @ cm.T + RN)
    p = cm.shape[0]
    Bi = np.zeros((1, p))
    Bi[0, 0] = dt   # x_I+ = x_I + dt e_x
    Ac, Bc, Cu, Du = lqg_controller(ap, bp, cm, K, M, (a_f, b_f, c_f, d_f), Bi)
    return LQGFeedback(Ac, Bc, Cu, Du, K, M, (ap, bp, cp))


def lqg_controller(ap, bp, cm, K, M, shaping, Bi):
    """The LQG feedback as one discrete state-space ``(Ac, Bc, Cu, Du)``: error in, command out.

    Controller state ``xi = [x_hat_prior (n), x_F (nf), x_I (ni)]``, input the measured deviation
    ``e`` (``p`` channels): the Kalman filter's prior on the plant ``(ap, bp, cm)`` with gain
    ``M``, the shaping filter ``(a_f, b_f, c_f, d_f)`` on the command ``v = -K [x_hat, x_F, x_I]``
    and integrators ``x_I+ = x_I + Bi e``; ``u_fb = C_F x_F + D_F v``.  One assembly for the
    SISO design (:func:`design_lqg`) and the MIMO one
    (:func:`rths.controllers.mimo.design_mimo_lqg`).
    """
    a_f, b_f, c_f, d_f = shaping
    n, nf, ni = ap.shape[0], a_f.shape[0], Bi.shape[0]
    m, p = bp.shape[1], cm.shape[0]
    na = n + nf + ni
    kp, kf, ki = K[:, :n], K[:, n:n + nf], K[:, n + nf:]
    I_mc = np.eye(n) - M @ cm
    # v = Vx xi + Ve e
    Vx = np.hstack([-kp @ I_mc, -kf, -ki])
    Ve = -kp @ M
    # u_fb = C_F x_F + D_F v
    Cu = np.hstack([np.zeros((m, n)), c_f, np.zeros((m, ni))]) + d_f @ Vx
    Du = d_f @ Ve
    Ac = np.zeros((na, na))
    Bc = np.zeros((na, p))
    # x_hat_prior+ = Ap x_hat + Bp u_fb, x_hat = I_mc x_prior + M e
    Ac[:n, :n] = ap @ I_mc
    Bc[:n] = ap @ M
    Ac[:n] += bp @ Cu
    Bc[:n] += bp @ Du
    # x_F+ = A_F x_F + B_F v
    Ac[n:n + nf, n:n + nf] += a_f
    Ac[n:n + nf] += b_f @ Vx
    Bc[n:n + nf] += b_f @ Ve
    # x_I+ = x_I + Bi e
    Ac[n + nf:, n + nf:] = np.eye(ni)
    Bc[n + nf:] = Bi
    return Ac, Bc, Cu, Du


#: process noise (m) of the LQG's Kalman filter when the feedforward adapts: the deviation at the
#: plant input that the feedback must cover is the feedforward's residual error, about ten times
#: smaller once the feedforward has adapted to the plant (3 % -> 0.3 %), so ten times
#: :func:`design_lqg`'s 0.3 mm default; a slower estimator passes less sensor noise to the actuator
ADAPTED_PROCESS_RMS = 3.0e-5


@register
class ModelBasedFFFB(Controller):
    """Model-based feedforward plus LQG feedback (Phillips & Spencer 2013): the seed's method.

    ``u = P (x_d + theta . psi) + K_LQG (x_m - x_d)``: ``P`` the realised inverse of
    ``model-based-ff``, the feedback designed by :func:`design_lqg` on the same identified model,
    and ``theta . psi`` the online adaptation of the feedforward to the plant in the lab
    (:mod:`rths.controllers.feedforward_adaptation`; ``adapt=False`` gives the fixed design).

    What each part buys on the virtual RTHS benchmark (one design from the identified nominal
    model, El Centro and Morgan Hill x0.4, four cases, nominal and 20 perturbed plants each; see
    ``bench/results/controller_comparison_fffb_parts.md``): the fixed design leaves the
    perturbed plants' gain and delay errors (``J2_true`` up to about 1.3 %) and passes the
    displacement sensor noise to the actuator through its fast estimator (about 0.4 % of
    ``J2_true`` on the nominal plant); the adaptation removes the plant errors, and with it the
    feedback can use a ten times slower estimator (:data:`ADAPTED_PROCESS_RMS`).

    Parameters
    ----------
    dt : float
    model : IdentifiedModel or path
    order, band_hz, realisation, lowpass_hz
        Feedforward options (:class:`ModelBasedFeedforward`).
    feedback : bool
        Switch the feedback off (diagnostics).
    adapt : bool, optional
        Adapt the feedforward online (default True for ``model-based-fffb``, False for
        ``multi-metric``): ``P`` acts on ``x_d + theta . psi`` with ``theta`` from a normalised
        LMS law on the feedforward error
        (:class:`~rths.controllers.feedforward_adaptation.FeedforwardAdaptation`).
    adapt_rate, adapt_scale_hz, adapt_bound, adapt_floor, adapt_cutoff_hz, adapt_update_hz, adapt_terms
        Its NLMS step, regressor scale, bounds on ``|theta_i|``, regressor floor (m), regressor
        and update low-pass corners, number of terms (gain, delay, curvature).
    **lqg
        Options of :func:`design_lqg` (``shaping_hz``, ``integral_hz``, ``q_error``,
        ``r_effort``, ``process_rms``; ``process_rms`` defaults to :data:`ADAPTED_PROCESS_RMS`
        when the feedforward adapts).
    """

    name = "model-based-fffb"
    description = ("model-based feedforward adapted online plus LQG feedback with a shaping filter "
                   "(Phillips & Spencer 2013)")
    needs_model = True
    _use_force = False
    #: whether the feedforward adapts unless told otherwise
    default_adapt: bool = True

    def __init__(self, dt: float, model=None, order: int = 3, band_hz=None,
                 realisation: str = "backward", lowpass_hz: float = 60.0, feedback: bool = True,
                 adapt: bool | None = None, adapt_rate: float = 2e-3, adapt_scale_hz: float = 5.0,
                 adapt_bound=(0.1, 0.1, 0.03), adapt_floor: float = 1e-4, adapt_cutoff_hz: float = 20.0,
                 adapt_update_hz: float = 10.0, adapt_terms: int = 3, **lqg) -> None:
        from rths.controllers.feedforward_adaptation import FeedforwardAdaptation

        super().__init__(dt)
        self.model = _check_model(model)
        band = tuple(band_hz) if band_hz is not None else _default_ff_band(self.model)
        self.ff = _Feedforward(self.model, self.dt, order, band, realisation, lowpass_hz)
        self.uses_trial_derivatives = realisation == "trial"
        if adapt is None:  # the integrator's v_d, a_d cannot follow an adapted input
            adapt = self.default_adapt and realisation != "trial"
        adapt = bool(adapt)
        if adapt:
            lqg.setdefault("process_rms", ADAPTED_PROCESS_RMS)
        self.fb = design_lqg(self.model, self.dt, use_force=self._use_force, **lqg) if feedback else None
        self.adaptation = None
        if adapt:
            if realisation == "trial":
                raise ValueError("adapt=True corrects the feedforward's input, which the integrator's "
                                 "v_d, a_d cannot follow: use realisation='backward' or 'lowpass'")
            ap, bp, cp = self.fb.plant if self.fb is not None else (None, None, None)
            self.adaptation = FeedforwardAdaptation(
                self.dt, None if ap is None else (ap, bp, cp[:1]), rate=adapt_rate,
                scale_hz=adapt_scale_hz, bound=adapt_bound, floor=adapt_floor,
                cutoff_hz=adapt_cutoff_hz, update_hz=adapt_update_hz, terms=adapt_terms)
        if self._use_force:
            sp = self.model.specimen
            self._imp = (sp["k"], sp["c"], sp["m"])
        self.reset()

    def reset(self) -> None:
        self.ff.reset()
        if self.fb is not None:
            self.fb.reset()
        if self.adaptation is not None:
            self.adaptation.reset()
        self._xd1 = self._xd2 = 0.0
        self._u_ff = self._u_fb = 0.0

    def _deviation(self, xd, xm, fm):
        return xm - xd

    def step(self, xd, xm, fm, vd=None, ad=None):
        ad_ = self.adaptation
        dev = self._deviation(xd, xm, fm)
        if ad_ is None:
            u = self.ff.step(xd, vd, ad)
        else:
            u = self.ff.step(ad_.step(xd, xm - xd), vd, ad)
        self._u_ff = u
        if self.fb is not None:
            u_fb = self._u_fb = self.fb.step(dev)
            if ad_ is not None:
                ad_.record_feedback(u_fb)
            u += u_fb
        return u

    def internals(self) -> dict:
        """The feedforward and feedback parts of the last command and the adapted parameters."""
        out = {"u_ff": self._u_ff, "u_fb": self._u_fb}
        if self.adaptation is not None:
            out["theta"] = list(self.adaptation.theta)
        return out


@register
class MultiMetric(ModelBasedFFFB):
    """Multi-metric model-based control: the Kalman filter reads displacement and force.

    Phillips & Spencer (2011), §5.6.  The predicted force of the desired trajectory is
    ``k x_d + c v_d`` with the identified specimen stiffness and damping (``v_d`` by a backward
    difference; the inertia term is left to the force-model error); the feedback acts on both
    deviations.  Options as :class:`ModelBasedFFFB`, plus
    ``force_model_error`` of :func:`design_lqg`.
    """

    name = "multi-metric"
    description = "model-based FF + LQG feedback on displacement and force (Phillips & Spencer 2011 §5.6)"
    _use_force = True
    default_adapt = False

    def _deviation(self, xd, xm, fm):
        k, c, m = self._imp
        dt = self.dt
        # no inertia term: the second difference of x_d carries the force noise that the
        # numerical substructure feeds back; m a_d is below 2.5 % of k x_d up to 5 Hz and is covered
        # by force_model_error
        f_ref = k * xd + c * (xd - self._xd1) / dt
        self._xd1 = xd
        return (xm - xd, fm - f_ref)
