"""Multi-actuator model-based control: MIMO feedforward-feedback, and its decentralised counterpart.

Several actuators on one specimen are coupled through it: the transfer system is a matrix
``x = G(s) u`` (:mod:`rths.identification.mimo`).  Phillips & Spencer control it
as one multi-input multi-output system ("Model-based multiactuator control for real-time hybrid
simulation", J. Eng. Mech. 139(2), 2013; NSEL report 028, 2011, ch. 5.5 and 7):

* ``mimo-model-based-fffb``: the feedforward is the inverse of the identified transfer matrix,
  realised with backward differences of the desired trajectories,
  ``u_ff = sum_i C_i D^i x_d`` with ``C_i`` matrices and ``D^i`` the ``i``-th backward
  difference ``[1], [1 -1]/dt, [1 -2 1]/dt^2, [1 -3 3 -1]/dt^3`` (the MIMO form of
  :class:`~rths.controllers.model_based.ModelBasedFeedforward`); the coefficients are the
  least-squares solution of ``G_zoh(e^{jwT}) P(e^{jwT}) = I`` over the feedforward band with
  ``C_0 = G(0)^-1`` (:func:`mimo_inverse_coefficients`), so the off-diagonal terms of ``P``
  cancel the coupling.  The feedback is an LQG regulator designed on the whole MIMO model,
  with a low-pass shaping filter and an integral of the tracking error per actuator
  (:func:`design_mimo_lqg`, the MIMO form of :func:`~rths.controllers.model_based.design_lqg`).
* ``decentralised-model-based-fffb``: one SISO ``model-based-fffb`` per actuator, each designed
  on the diagonal element ``G_jj`` of the same identified model alone (what "the same design,
  ignoring the coupling" means); the baseline the MIMO design is measured against.

Timing is that of :mod:`rths.controllers.model_based`: at sample ``k`` the controller gets
``x_d(t_k)`` and the measurement taken at ``t_k``, and its command is held over
``[t_k, t_k+1]``; the discrete plant is the zero-order-hold equivalent of the model.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from rths.controllers.base import Controller, register
from rths.controllers.model_based import ModelBasedFFFB, _fir_from_backward, discrete_model, lqg_controller

__all__ = [
    "MimoFeedforward",
    "MimoLQGFeedback",
    "MimoModelBasedFFFB",
    "DecentralisedFFFB",
    "mimo_inverse_coefficients",
    "design_mimo_lqg",
    "zoh_response",
]


def _check_mimo_model(model):
    from rths.identification.mimo import MimoModel

    if isinstance(model, str) or hasattr(model, "__fspath__"):
        model = MimoModel.load(model)
    if not isinstance(model, MimoModel):
        raise ValueError("model must be a MimoModel (from rths.identification.mimo."
                         "identify_mimo) or the path of its model file; pass model=...")
    if model.n_inputs != model.n_outputs:
        raise ValueError(f"the model must be square (one displacement per actuator), got "
                         f"{model.n_outputs} outputs and {model.n_inputs} inputs")
    return model


def zoh_response(ad: np.ndarray, bd: np.ndarray, cd: np.ndarray, dt: float, f_hz) -> np.ndarray:
    """``Cd (zI - Ad)^-1 Bd`` at ``z = exp(j 2 pi f dt)``, shape (nf, p, m)."""
    lam, v = np.linalg.eig(ad)
    cv, vib = cd @ v, np.linalg.solve(v, bd)
    z = np.exp(2j * np.pi * np.asarray(f_hz, dtype=float) * dt)
    return np.einsum("pn,kn,nm->kpm", cv, 1.0 / (z[:, None] - lam[None, :]), vib)


# ---------------------------------------------------------------------------------------------
# feedforward
# ---------------------------------------------------------------------------------------------
def mimo_inverse_coefficients(model, dt: float, order: int = 3, band_hz=(0.0, 20.0), *,
                              n_freq: int = 300) -> np.ndarray:
    """Matrices ``C_0..C_n`` of the realised inverse ``P = sum C_i ((1 - z^-1)/dt)^i``.

    Least squares on ``G_zoh(e^{jwT}) P(e^{jwT}) - I`` (Frobenius norm) at ``n_freq``
    frequencies spread uniformly over ``band_hz``, with the DC condition ``C_0 = G(0)^-1``
    enforced; the MIMO form of :func:`rths.controllers.model_based.inverse_coefficients`.

    Returns
    -------
    ndarray, shape (order + 1, m, p)
    """
    if not (isinstance(order, (int, np.integer)) and 1 <= order <= 4):
        raise ValueError(f"order must be an integer 1..4 (highest derivative), got {order!r}")
    lo, hi = (float(v) for v in band_hz)
    if not 0 <= lo < hi < 0.5 / dt:
        raise ValueError(f"band_hz must satisfy 0 <= low < high < Nyquist, got {band_hz!r}")
    model = _check_mimo_model(model)
    ad, bd, cd = discrete_model(model, dt)
    f = np.linspace(max(lo, 1e-3), hi, n_freq)
    g = zoh_response(ad, bd, cd, dt, f)                  # (nf, p, m)
    n = model.n_inputs
    c0 = np.linalg.inv(model.dc_gain())
    back = (1.0 - np.exp(-2j * np.pi * f * dt)) / dt
    # unknowns: the columns of C_1..C_order stacked; equations: every frequency and output row
    cols = np.concatenate([back[:, None, None] ** i * g for i in range(1, order + 1)], axis=2)
    mat = cols.reshape(-1, order * n)                    # (nf p, order m)
    rhs = (np.eye(n)[None] - g @ c0).reshape(-1, n)      # (nf p, p): one column of P per column
    scale = np.abs(mat).max(axis=0)
    sol, *_ = np.linalg.lstsq(np.vstack([mat.real, mat.imag]) / scale,
                              np.vstack([rhs.real, rhs.imag]), rcond=None)
    sol = sol / scale[:, None]
    return np.concatenate([c0[None], sol.reshape(order, n, n)])


class MimoFeedforward:
    """The realised MIMO inverse as an FIR filter on the desired trajectories: ``u_ff = step(xd)``.

    ``u_ff[k] = sum_l T_l x_d[k - l]``, the taps ``T_l`` (matrices) from the backward-difference
    expansion of ``sum_i C_i ((1 - z^-1)/dt)^i``.
    """

    def __init__(self, coefficients: np.ndarray, dt: float) -> None:
        c = np.asarray(coefficients, dtype=float)
        self.coefficients = c
        n_taps, m, p = c.shape
        taps = np.zeros((n_taps, m, p))
        for a in range(m):
            for b in range(p):
                taps[:, a, b] = _fir_from_backward(c[:, a, b], dt)
        self.taps = taps
        self._t = np.hstack(list(taps))   # (m, n_taps p): one product per sample
        self._n = p
        self.reset()

    def reset(self) -> None:
        self._hist = np.zeros(self._t.shape[1])

    def step(self, xd) -> np.ndarray:
        h = self._hist
        h[self._n:] = h[:-self._n]
        h[: self._n] = xd
        return self._t @ h

    def as_statespace(self, dt: float):
        """The filter as a discrete ``control.StateSpace`` (shift register of past targets)."""
        import control

        n_taps, m, p = self.taps.shape
        k = (n_taps - 1) * p
        a = np.zeros((k, k))
        a[p:, :-p] = np.eye(k - p)
        b = np.zeros((k, p))
        b[:p] = np.eye(p)
        c = np.hstack(list(self.taps[1:])) if n_taps > 1 else np.zeros((m, 0))
        return control.ss(a, b, c, self.taps[0], dt)


# ---------------------------------------------------------------------------------------------
# LQG feedback on the MIMO model
# ---------------------------------------------------------------------------------------------
class MimoLQGFeedback:
    """A designed MIMO LQG law as one discrete system ``e -> u_fb`` (``e = x_m - x_d``).

    ``xi[k+1] = A xi[k] + B e[k]``, ``u_fb[k] = C xi[k] + D e[k]``.
    """

    def __init__(self, A, B, C, D, K, M, plant) -> None:
        self.A, self.B, self.C, self.D = (np.asarray(x, dtype=float) for x in (A, B, C, D))
        self.K, self.M, self.plant = K, M, plant
        self.reset()

    def reset(self) -> None:
        self.xi = np.zeros(self.A.shape[0])

    def step(self, e) -> np.ndarray:
        xi = self.xi
        u = self.C @ xi + self.D @ e
        self.xi = self.A @ xi + self.B @ e
        return u

    def as_statespace(self, dt: float):
        """The controller as a ``control.StateSpace`` with sample time ``dt``."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, dt)


def design_mimo_lqg(model, dt: float, *, shaping_hz: float = 25.0, integral_hz: float = 6.0,
                    q_error: float = 1.0, r_effort: float = 1.0e-4,
                    process_rms: float = 3.0e-4) -> MimoLQGFeedback:
    """LQG feedback on the identified transfer matrix (Phillips & Spencer 2013).

    The MIMO form of :func:`rths.controllers.model_based.design_lqg`, with the same options
    and the same weights per actuator: the zero-order-hold model ``(Ad, Bd, Cd)`` is driven
    through a second-order Butterworth shaping filter per actuator (``u_fb = F v``) and
    augmented with an integral of every displacement error; the LQR (``control.dlqr``)
    minimises ``sum q_error (|y|^2 + (2 pi integral_hz)^2 |x_I|^2) / xs^2 + r_effort |v|^2 /
    xs^2`` (``xs`` = 1 mm) and the Kalman filter (``control.dlqe``) has process noise of RMS
    ``process_rms`` at every plant input and the identified displacement noise on every
    measurement.  The regulator acts on all actuators from all measurements, so it sees the
    coupling.
    """
    import control

    model = _check_mimo_model(model)
    for name, v in (("shaping_hz", shaping_hz), ("integral_hz", integral_hz), ("q_error", q_error),
                    ("r_effort", r_effort), ("process_rms", process_rms)):
        if not v > 0:
            raise ValueError(f"{name} must be positive, got {v!r}")
    if shaping_hz >= 0.5 / dt:
        raise ValueError(f"shaping_hz must be below the Nyquist frequency {0.5 / dt} Hz")
    ap, bp, cp = discrete_model(model, dt)
    n, m = bp.shape
    p = cp.shape[0]
    bf, af = signal.butter(2, shaping_hz, fs=1.0 / dt)
    a1, b1, c1, d1 = (np.atleast_2d(x) for x in signal.tf2ss(bf, af))
    eye = np.eye(m)
    a_f, b_f, c_f, d_f = np.kron(eye, a1), np.kron(eye, b1), np.kron(eye, c1), np.kron(eye, d1)
    nf = a_f.shape[0]
    na = n + nf + p
    A = np.zeros((na, na))
    B = np.zeros((na, m))
    A[:n, :n] = ap
    A[:n, n:n + nf] = bp @ c_f
    B[:n] = bp @ d_f
    A[n:n + nf, n:n + nf] = a_f
    B[n:n + nf] = b_f
    A[n + nf:, :n] = dt * cp
    A[n + nf:, n + nf:] = np.eye(p)
    xs = 1.0e-3
    wi = 2 * np.pi * integral_hz
    cy = np.hstack([cp, np.zeros((p, nf + p))])
    ci = np.hstack([np.zeros((p, n + nf)), wi * np.eye(p)])
    Q = q_error * (cy.T @ cy + ci.T @ ci) / xs**2
    R = r_effort * np.eye(m) / xs**2
    K, _, _ = control.dlqr(A, B, Q, R)
    K = np.asarray(K)
    sx = np.asarray((model.noise_rms or {}).get("x", [1.6e-5] * p), dtype=float)
    # the Kalman gain depends only on the ratio of the noise covariances: scale them to unit
    # measurement noise (scipy's Riccati solver fails on covariances of 1e-10 against 1e-8)
    ref = float(np.mean(sx))
    RN = np.diag((sx / ref) ** 2)
    _, P, _ = control.dlqe(ap, bp, cp, (process_rms / ref) ** 2 * np.eye(m), RN)
    P = np.asarray(P)
    M = P @ cp.T @ np.linalg.inv(cp @ P @ cp.T + RN)
    Ac, Bc, Cu, Du = lqg_controller(ap, bp, cp, K, M, (a_f, b_f, c_f, d_f), dt * np.eye(p))
    return MimoLQGFeedback(Ac, Bc, Cu, Du, K, M, (ap, bp, cp))


# ---------------------------------------------------------------------------------------------
# the controllers
# ---------------------------------------------------------------------------------------------
def _vector(x, n: int, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float).reshape(-1)
    if arr.size != n:
        raise ValueError(f"{name} must hold {n} values (one per actuator), got {arr.size}")
    return arr


@register
class MimoModelBasedFFFB(Controller):
    """MIMO model-based feedforward plus LQG feedback on the identified transfer matrix.

    ``u = P x_d + K_LQG (x_m - x_d)`` with ``P`` the realised inverse of ``G``
    (:func:`mimo_inverse_coefficients`) and ``K_LQG`` from :func:`design_mimo_lqg`: the
    multi-actuator control of Phillips & Spencer (2013).

    Parameters
    ----------
    dt : float
    model : MimoModel or path
        Identified transfer matrix (:func:`rths.sites.lab.identification.identify_mimo`).
    order : int
        Highest derivative of the inverse (default 3).
    band_hz : (float, float), optional
        Band of the inverse fit (default 0-20 Hz, within the model's band).
    feedback : bool
        Switch the feedback off (feedforward only, for diagnostics).
    **lqg
        Options of :func:`design_mimo_lqg`.
    """

    name = "mimo-model-based-fffb"
    description = ("MIMO model-based feedforward (inverse transfer matrix) plus LQG feedback, "
                   "several coupled actuators (Phillips & Spencer 2013)")
    needs_model = True

    def __init__(self, dt: float, model=None, order: int = 3, band_hz=None, feedback: bool = True,
                 **lqg) -> None:
        super().__init__(dt)
        self.model = _check_mimo_model(model)
        band = tuple(band_hz) if band_hz is not None else (0.0, min(20.0, self.model.band_hz[1]))
        self.n_actuators = self.model.n_inputs
        self.ff = MimoFeedforward(mimo_inverse_coefficients(self.model, self.dt, order, band), self.dt)
        self.fb = design_mimo_lqg(self.model, self.dt, **lqg) if feedback else None
        self.reset()

    def reset(self) -> None:
        self.ff.reset()
        if self.fb is not None:
            self.fb.reset()

    def feedback_statespace(self):
        """The feedback ``e -> u_fb`` as a discrete ``control.StateSpace`` (None without feedback)."""
        return None if self.fb is None else self.fb.as_statespace(self.dt)

    def step(self, xd, xm, fm, vd=None, ad=None):
        n = self.n_actuators
        xd = _vector(xd, n, "xd")
        u = self.ff.step(xd)
        if self.fb is not None:
            u = u + self.fb.step(_vector(xm, n, "xm") - xd)
        return u


@register
class DecentralisedFFFB(Controller):
    """One SISO ``model-based-fffb`` per actuator, each designed on its diagonal element alone.

    The decentralised counterpart of :class:`MimoModelBasedFFFB` (Phillips & Spencer 2013
    compare the two): actuator ``j`` is controlled from ``G_jj`` of the identified model
    (:meth:`rths.identification.mimo.MimoModel.element`) with the coupling ignored.

    Parameters
    ----------
    dt : float
    model : MimoModel or path
    **options
        Options of :class:`~rths.controllers.model_based.ModelBasedFFFB` (the same for every
        actuator: ``order``, ``band_hz``, ``feedback``, ``shaping_hz``, ``integral_hz`` ...).
        The online adaptation of the SISO feedforward is off unless ``adapt=True``: the MIMO
        design has none, and the comparison is of the coupling terms alone.
    """

    name = "decentralised-model-based-fffb"
    description = ("one model-based-fffb per actuator, each from its diagonal element of the "
                   "identified transfer matrix (coupling ignored)")
    needs_model = True

    def __init__(self, dt: float, model=None, **options) -> None:
        super().__init__(dt)
        self.model = _check_mimo_model(model)
        self.n_actuators = self.model.n_inputs
        options.setdefault("adapt", False)
        self.controllers = [ModelBasedFFFB(self.dt, model=self.model.element(j, j), **options)
                            for j in range(self.n_actuators)]
        self.reset()

    def reset(self) -> None:
        for c in self.controllers:
            c.reset()

    def feedback_statespace(self):
        """The decentralised feedback ``e -> u_fb`` as one block-diagonal discrete ``control.StateSpace``."""
        import control
        from scipy.linalg import block_diag

        parts = [c.fb.as_statespace(self.dt) for c in self.controllers if c.fb is not None]
        if len(parts) != len(self.controllers):
            return None
        return control.ss(*(block_diag(*[getattr(k, x) for k in parts]) for x in "ABCD"), self.dt)

    def step(self, xd, xm, fm, vd=None, ad=None):
        n = self.n_actuators
        xd, xm = _vector(xd, n, "xd"), _vector(xm, n, "xm")
        fm = np.zeros(n) if fm is None else _vector(fm, n, "fm")
        return np.array([c.step(float(xd[j]), float(xm[j]), float(fm[j]))
                         for j, c in enumerate(self.controllers)])
