"""Stability of the hybrid loop over a delayed link: the critical delay and what to do about it.

The interface loop of a hybrid test with one actuator is, in the Laplace domain,

    x_d = -G_n(s) f_m,     f_m = F(s) e^{-s tau} x_d,

where ``G_n = gamma^T (M s^2 + C s + K)^{-1} gamma`` is the receptance of the numerical
substructure at the interface DOF, ``F`` is what the experimental site returns per metre of
target (the specimen's impedance through the actuator's closed tracking loop: plant, inner
servo-loop, outer-loop controller) and ``tau`` is the delay added to the loop (a link's round
trip, or an actuator's lag).  With ``L0 = G_n F`` the characteristic equation is
``1 + L0(s) e^{-s tau} = 0``.  A delay lags the restoring force behind the motion, which acts as
negative damping (Horiuchi et al. 1999 for RTHS; Wallace et al. 2005 for the SDOF closed form).

A root crosses the imaginary axis at ``s = j w`` when ``|L0(j w)| = 1`` and
``arg L0(j w) - w tau = -pi (mod 2 pi)``: for every gain crossover ``w_i`` the smallest such
delay is ``tau_i = ((arg L0(j w_i) + pi) mod 2 pi) / w_i``, and if the loop is stable without the
delay, the critical delay is ``min_i tau_i`` (the delay margin; with no crossover the loop is
stable for every delay).  The crossovers are located on a dense logarithmic grid and refined with
Brent's method, so they are exact to machine precision; stability at zero delay is decided by the
Nyquist criterion (the winding of ``1 + L0(j w)`` around the origin; ``G_n`` and ``F`` are
stable, so the closed loop is stable iff it does not wind) - no rational form is needed, so
models with a pure delay or a sampled lab's response work the same way.

For an SDOF numerical part ``(m, c, k_n)`` on a stiffness specimen ``k_e`` with an ideal actuator,
``F = k_e`` and the crossing conditions give the closed form of :func:`sdof_critical_delay`:
``m^2 w^4 + (c^2 - 2 m k_n) w^2 + k_n^2 - k_e^2 = 0``,
``tau_cr = atan2(c w, m w^2 - k_n) / w``; for small delays ``tau_cr ~ c / k_e = 2 zeta / (alpha
w_n)`` with ``alpha = k_e / (k_n + k_e)`` and ``zeta``, ``w_n`` of the whole structure.

References
----------
.. [1] M. Horiuchi, M. Inoue, T. Konno and Y. Namita, "Real-time hybrid experimental system with
   actuator delay compensation and its application to a piping system with energy absorber",
   Earthquake Eng. Struct. Dyn. 28(10), 1121-1141, 1999.
.. [2] M. I. Wallace, D. J. Wagg and S. A. Neild, "An adaptive polynomial based forward prediction
   algorithm for multi-actuator real-time dynamic substructuring", Proc. R. Soc. A 461,
   3807-3826, 2005 (the SDOF delay-stability closed form).
.. [3] K. Walton and J. E. Marshall, "Direct method for TDS stability analysis", IEE Proc. D
   134(2), 101-107, 1987 (eliminating the exponential at the imaginary-axis crossings).
.. [4] O. J. M. Smith, "Closer control of loops with dead time", Chem. Eng. Prog. 53(5), 217-219,
   1957 (the predictor whose robustness :func:`smith_loop` measures).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from rths.errors import UserError

__all__ = [
    "LabModel", "DelayMargin", "LinkStats", "PolicyAdvice", "PolicyRefused",
    "ideal_lab", "plant_lab", "sampled_lab",
    "interface_receptance", "hybrid_loop", "smith_loop",
    "critical_delay", "partition_margin", "vrths_margin", "discrete_critical_delay",
    "sdof_critical_delay", "sdof_critical_delay_approx",
    "link_stats", "recommend_policy", "playout_delay_s", "check_policy", "POLICIES",
]

#: the time-scale policies of a distributed test
POLICIES = ("realtime", "continuous", "predicted")

Response = Callable[[np.ndarray], np.ndarray]


# ---------------------------------------------------------------------------------------------
# the experimental site's response F(s) = f_m / x_d
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LabModel:
    """What the experimental site returns per metre of target: ``F(s) = f_m / x_d``.

    Attributes
    ----------
    name : str
        For reports.
    response : callable
        ``response(s)`` for an array of complex ``s`` (on the imaginary axis), vectorised.
    sampled : bool
        True when ``response`` already contains the sampling of the site (built from its
        discrete impulse response: D/A hold included); False for a continuous model.
    """

    name: str
    response: Response
    sampled: bool = False

    def sampling_delay(self, dt: float) -> float:
        """Equivalent delay (s) the sampled loop adds to this model at period ``dt``.

        Half a period for the force held over the integration step, plus half a period for the
        D/A's hold of the command unless the model already contains it (Franklin, Powell &
        Workman, *Digital Control of Dynamic Systems*, 3rd ed., section 6.3: a zero-order hold is
        a delay of half a period at low frequency).
        """
        return 0.5 * dt if self.sampled else float(dt)


def ideal_lab(k: float, c: float = 0.0, m: float = 0.0) -> LabModel:
    """A perfect actuator on a specimen ``m s^2 + c s + k``: ``F`` is the specimen's impedance."""
    if not (math.isfinite(k) and k > 0):
        raise ValueError(f"specimen stiffness k must be positive (N/m), got {k!r}")
    if c < 0 or m < 0:
        raise ValueError(f"specimen damping c and mass m must be >= 0, got c={c!r}, m={m!r}")
    return LabModel(f"ideal actuator, k={k:.4g} N/m", lambda s: m * s * s + c * s + k + 0 * s)


def _controller_parts(controller):
    """``(K_ff, K_fb)`` of ``u = K_ff x_d - K_fb x_m`` for a named LTI controller."""
    if isinstance(controller, tuple):
        return controller
    if controller == "none":
        return (lambda s: 1.0 + 0 * s), (lambda s: 0 * s)
    if controller in ("pi", "pi-lead"):
        # the benchmark's sample controller (Silva et al. 2020): Gc = 2 + 95/s, lead on the reference
        gc = lambda s: 2.0 + 95.0 / s  # noqa: E731
        if controller == "pi":
            return gc, gc
        gt = lambda s: 50.8316 * (s + 168.6) / (s + 8570.3973)  # noqa: E731
        return (lambda s: gc(s) * gt(s)), gc
    raise ValueError(f"controller {controller!r} has no LTI model here: use 'none', 'pi', 'pi-lead', a "
                     "(K_ff, K_fb) pair of callables, or sampled_lab() for any controller")


def _plant_responses(plant):
    """``(G_x, G_f)``: command to displacement and to force, vectorised over ``s``."""
    from rths.emulator.transfer_system import LinearTransferSystem, ServoHydraulicParams
    from rths.identification.siso import IdentifiedModel

    if isinstance(plant, IdentifiedModel):
        if not plant.specimen:
            raise ValueError("the identified model has no specimen impedance: identify with the force measured")
        sp = plant.specimen
        num, den, delay = np.asarray(plant.num), np.asarray(plant.den), plant.delay_s
        gx = lambda s: np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * delay)  # noqa: E731
        gf = lambda s: (sp["m"] * s * s + sp["c"] * s + sp["k"]) * gx(s)  # noqa: E731
        return gx, gf
    if isinstance(plant, ServoHydraulicParams):
        plant = LinearTransferSystem(plant)
    if not isinstance(plant, LinearTransferSystem) or plant.n_actuators != 1:
        raise ValueError("plant must be ServoHydraulicParams, a one-actuator LinearTransferSystem or an IdentifiedModel")
    A, B, C, _ = plant.continuous_state_space()

    def outputs(s):
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        X = np.linalg.solve(s[:, None, None] * np.eye(len(A)) - A, np.broadcast_to(B, (s.size,) + B.shape))
        return (C[:2] @ X)[:, :, 0]

    return (lambda s: outputs(s)[:, 0]), (lambda s: outputs(s)[:, 1])


def plant_lab(plant=None, controller="none") -> LabModel:
    """The experimental site as a model: a transfer-system plant under an LTI outer-loop controller.

    ``u = K_ff x_d - K_fb x_m``, ``x_m = G_x u``, ``f_m = G_f u``, so
    ``F = G_f K_ff / (1 + K_fb G_x)``.

    Parameters
    ----------
    plant : ServoHydraulicParams, LinearTransferSystem or IdentifiedModel, optional
        The benchmark plant (default: its nominal code values), or an identified model (with its
        specimen impedance and pure delay).
    controller : {"none", "pi", "pi-lead"} or (K_ff, K_fb)
        The outer loop, continuous (the benchmark's PI and lead, Silva et al. 2020).
    """
    from rths.emulator.transfer_system import BENCHMARK_PARAMS

    gx, gf = _plant_responses(BENCHMARK_PARAMS if plant is None else plant)
    kff, kfb = _controller_parts(controller)
    name = controller if isinstance(controller, str) else "LTI controller"
    return LabModel(f"{name} on {type(plant).__name__ if plant is not None else 'benchmark plant'}",
                    lambda s: gf(s) * kff(s) / (1.0 + kfb(s) * gx(s)))


def sampled_lab(controller, transfer_system, *, seconds: float = 8.0, amplitude: float = 1e-6,
                nfft: int = 2**20) -> LabModel:
    """The response of any linear controller on a transfer system, from its discrete impulse response.

    The controller and the physics run in the lockstep loop's convention with ideal sensors
    (the controller sees the measurement of the previous period); an impulse of ``amplitude``
    metres in the target gives the force sequence ``h[n]`` at the end of period ``n``, and
    ``F(j w) = sum_n h[n] e^{-j w (n + 1) dt} / amplitude`` (the D/A hold is included),
    tabulated by a zero-padded FFT (``nfft`` points up to the Nyquist frequency) and interpolated
    linearly.  For controllers that are linear (no saturation reached) and take no trial
    derivatives.
    """
    if controller.uses_trial_derivatives:
        raise ValueError(f"{type(controller).__name__} uses the trial velocity and acceleration: its impulse "
                         "response needs a trajectory model; use a realisation without trial derivatives")
    dt = float(transfer_system.dt)
    n = int(round(seconds / dt))
    if nfft < 2 * n:
        raise ValueError(f"nfft must be at least twice the {n} samples of the impulse response, got {nfft}")
    controller.reset()
    transfer_system.reset()
    xm = fm = 0.0
    h = np.empty(n)
    for k in range(n):
        u = controller.step(amplitude if k == 0 else 0.0, xm, fm)
        xm, fm = transfer_system.step(u)
        h[k] = fm
    if not np.all(np.isfinite(h)) or abs(h[-64:]).max() > 1e-3 * abs(h).max():
        raise ValueError(f"the impulse response of {type(controller).__name__} has not decayed in {seconds} s "
                         "(unstable or too lightly damped tracking loop): raise seconds")
    h /= amplitude
    w_tab = 2 * np.pi * np.fft.rfftfreq(nfft, dt)
    F_tab = np.fft.rfft(h, nfft) * np.exp(-1j * w_tab * dt)  # the (n + 1) dt alignment

    def response(s):
        w = np.atleast_1d(np.asarray(s, dtype=complex)).imag
        if np.any(np.abs(w) > w_tab[-1]):
            raise ValueError("a sampled lab's response is defined below the Nyquist frequency only")
        aw = np.abs(w)
        out = np.interp(aw, w_tab, F_tab.real) + 1j * np.interp(aw, w_tab, F_tab.imag)
        return np.where(w < 0, np.conj(out), out)

    return LabModel(f"{controller.name or type(controller).__name__} (sampled)", response, sampled=True)


# ---------------------------------------------------------------------------------------------
# the loop
# ---------------------------------------------------------------------------------------------
def interface_receptance(structure, gamma) -> Response:
    """``G_n(s) = gamma^T (M s^2 + C s + K)^{-1} gamma`` of a one-actuator interface, vectorised."""
    gamma = np.asarray(gamma, dtype=float)
    if gamma.ndim == 1:
        gamma = gamma[:, None]
    if gamma.shape[1] != 1:
        raise ValueError(f"the delay margin is computed for one actuator; gamma has {gamma.shape[1]} columns "
                         "(several actuators need the MIMO determinant condition, not implemented)")
    M, C, K = (np.asarray(a, dtype=float) for a in (structure.M, structure.C, structure.K))
    g = gamma[:, 0]

    def G(s):
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        Z = s[:, None, None] ** 2 * M + s[:, None, None] * C + K
        return np.linalg.solve(Z, np.broadcast_to(g, (s.size, g.size))[..., None])[:, :, 0] @ g

    return G


def hybrid_loop(structure, gamma, lab: LabModel) -> Response:
    """The open loop ``L0(s) = G_n(s) F(s)`` of the interface (without the added delay)."""
    G = interface_receptance(structure, gamma)
    return lambda s: G(s) * lab.response(s)


def smith_loop(structure, gamma, lab: LabModel, model: LabModel) -> Response:
    """The loop a Smith predictor leaves to the delay: ``G_n (F - F_hat) / (1 + G_n F_hat)``.

    With the numerical site using ``f = F_hat x_d + e^{-s tau} (f_m - F_hat x_d)`` (the model's
    force, corrected by the delayed mismatch; Smith 1957), the characteristic equation is
    ``1 + G_n F_hat + G_n (F - F_hat) e^{-s tau} = 0``; dividing by ``1 + G_n F_hat`` (stable: the
    model's own loop) leaves ``1 + L e^{-s tau}`` with this ``L``, whose critical delay is the
    largest round trip the predicted policy can bear with this model error.
    """
    G = interface_receptance(structure, gamma)

    def L(s):
        g, F, Fh = G(s), lab.response(s), model.response(s)
        return g * (F - Fh) / (1.0 + g * Fh)

    return L


@dataclass(frozen=True)
class DelayMargin:
    """The critical delay of a loop.

    Attributes
    ----------
    tau_s : float
        Smallest delay added to the loop at which a root reaches the imaginary axis (s);
        ``inf`` when no delay destabilises it.  When the loop is unstable already without the
        delay this is negative: minus the phase-equivalent delay the loop lacks at its worst
        crossover (``phase margin / w``), the lag a compensator would have to remove.
    omega_rad_s : float or None
        The crossing frequency.
    stable_at_zero : bool
        The loop without the added delay is stable.
    crossovers : tuple of (w, phase margin rad, tau_i s)
        Every gain crossover ``|L0(j w)| = 1``.
    inherent_s : float
        Delay that the sampled implementation already adds (see :meth:`LabModel.sampling_delay`);
        :attr:`link_delay_s` subtracts it.
    """

    tau_s: float
    omega_rad_s: float | None
    stable_at_zero: bool
    crossovers: tuple = ()
    inherent_s: float = 0.0
    name: str = ""

    @property
    def freq_hz(self) -> float | None:
        return None if self.omega_rad_s is None else self.omega_rad_s / (2 * math.pi)

    @property
    def link_delay_s(self) -> float:
        """The critical round-trip delay a link may add: ``tau_s - inherent_s``."""
        return self.tau_s - self.inherent_s

    def margin_s(self, round_trip_s: float) -> float:
        """``link_delay_s - round_trip_s``: negative means the coupling is predicted unstable."""
        return self.link_delay_s - float(round_trip_s)

    def as_dict(self) -> dict:
        return {"name": self.name, "tau_ms": _ms(self.tau_s), "link_delay_ms": _ms(self.link_delay_s),
                "inherent_ms": self.inherent_s * 1e3, "freq_hz": self.freq_hz, "stable_at_zero": self.stable_at_zero,
                "crossovers": [{"freq_hz": w / (2 * math.pi), "phase_margin_deg": math.degrees(pm), "tau_ms": t * 1e3}
                               for w, pm, t in self.crossovers]}


def _ms(v: float):
    return None if not math.isfinite(v) else v * 1e3


def _winding(values: np.ndarray) -> int:
    """Encirclements of the origin by the curve ``values`` over ``w in [0, inf)`` and its mirror."""
    ph = np.unwrap(np.angle(values))
    return int(round((ph[-1] - ph[0]) / np.pi))


def critical_delay(loop: Response, *, w_range: tuple[float, float] = (1e-2, 1e5), points: int = 60000,
                   inherent_s: float = 0.0, name: str = "") -> DelayMargin:
    """The delay margin of ``1 + L0(s) e^{-s tau} = 0`` (module notes: exact root crossing).

    Parameters
    ----------
    loop : callable
        ``L0(s)``, vectorised over complex ``s`` on the imaginary axis, stable (its poles in the
        left half plane), with ``|L0| < 1`` beyond ``w_range`` (true for a strictly proper loop,
        and for the interface loop of a specimen lighter than the structure).
    w_range : (float, float)
        Frequencies searched (rad/s), logarithmically.
    points : int
        Grid points; crossovers closer than the grid spacing could be missed.
    inherent_s : float
        Delay the implementation already adds (kept in the result for :attr:`DelayMargin.link_delay_s`).
    """
    lo, hi = (float(v) for v in w_range)
    if not 0 < lo < hi:
        raise ValueError(f"w_range must be (low, high) with 0 < low < high rad/s, got {w_range!r}")
    w = np.geomspace(lo, hi, int(points))
    L = loop(1j * w)
    if not np.all(np.isfinite(L)):
        raise ValueError("the loop response is not finite on the frequency grid (a pole on the imaginary axis?)")
    stable = _winding(1.0 + L) == 0
    g = np.log(np.abs(L))
    crossings = []
    f = lambda x: float(np.log(np.abs(loop(np.array([1j * x]))[0])))  # noqa: E731
    for i in np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0):
        wc = optimize.brentq(f, w[i], w[i + 1], xtol=1e-14 * w[i], rtol=4 * np.finfo(float).eps)
        phase = float(np.angle(loop(np.array([1j * wc]))[0]))
        pm = (phase + np.pi + np.pi) % (2 * np.pi) - np.pi  # phase margin in (-pi, pi]
        tau = ((phase + np.pi) % (2 * np.pi)) / wc
        crossings.append((wc, pm, tau))
    if stable:
        if not crossings:
            return DelayMargin(math.inf, None, True, (), inherent_s, name)
        wc, _, tau = min(crossings, key=lambda c: c[2])
        return DelayMargin(tau, wc, True, tuple(crossings), inherent_s, name)
    lacking = [(pm / wc, wc) for wc, pm, _ in crossings if pm < 0]
    tau, wc = min(lacking) if lacking else (-math.inf, None)
    return DelayMargin(tau, wc, False, tuple(crossings), inherent_s, name)


def partition_margin(structure, gamma, lab: LabModel, *, dt: float | None = None, **kw) -> DelayMargin:
    """Critical delay of a partition's interface loop; ``dt`` counts the sampled loop's own delay."""
    inherent = 0.0 if dt is None else lab.sampling_delay(dt)
    w_hi = kw.pop("w_range", None)
    if w_hi is None:
        w_hi = (1e-2, 0.999 * math.pi / dt) if lab.sampled else (1e-2, 1e5)
    return critical_delay(hybrid_loop(structure, gamma, lab), w_range=w_hi, inherent_s=inherent, name=lab.name, **kw)


def vrths_margin(case: int, controller="pi-lead", *, plant=None, dt: float = 1 / 4096) -> DelayMargin:
    """Critical delay of benchmark case ``case`` (Silva et al. 2020) for an LTI controller.

    ``controller`` is ``"ideal"`` (a perfect actuator on the specimen), ``"none"``, ``"pi"`` or
    ``"pi-lead"``; ``plant`` the benchmark plant (default nominal) or an identified model.
    """
    from rths.emulator.transfer_system import BENCHMARK_PARAMS
    from rths.structures.benchmark import vrths_case

    bc = vrths_case(case)
    if controller == "ideal":
        lab = ideal_lab(bc.ke, bc.ce, bc.me)
    else:
        lab = plant_lab(BENCHMARK_PARAMS if plant is None else plant, controller)
    return partition_margin(bc.numerical, bc.Gamma, lab, dt=dt)


def discrete_critical_delay(case: int, controller: str = "pi-lead", *, dt: float = 1 / 4096, params=None,
                            max_samples: int = 400) -> int:
    """Smallest whole number of periods of target delay that makes the sampled benchmark loop unstable.

    The exact answer for the discrete loop that the lockstep code runs (RK4 numerical
    substructure, ZOH plant, Tustin controller), built with python-control
    (:mod:`rths.analysis.lti`) and a delay line ``z^-d`` on the target: the first ``d`` whose
    closed loop has a pole outside the unit circle.  0 if the loop is unstable without delay.
    """
    import control

    from rths.analysis.lti import benchmark_plant, numerical_substructure
    from rths.emulator.transfer_system import BENCHMARK_PARAMS
    from rths.structures.benchmark import vrths_case

    params = BENCHMARK_PARAMS if params is None else params
    bc = vrths_case(case)
    structure = numerical_substructure(bc, dt)
    plant = control.sample_system(benchmark_plant(params), dt, method="zoh")
    plant = control.ss(plant.A, plant.B, plant.C, plant.D, dt, inputs="u", outputs=["xm", "fm"], name="plant")
    s = control.tf("s")
    if controller == "none":
        ctrl = [control.ss([], [], [], [[1.0]], dt, inputs="late", outputs="u", name="none")]
    elif controller in ("pi", "pi-lead"):
        gc = control.tf2ss(control.sample_system(2 + 95 / s, dt, method="tustin"))
        gt = (control.tf2ss(control.sample_system(50.8316 * (s + 168.6) / (s + 8570.3973), dt, method="tustin"))
              if controller == "pi-lead" else control.ss([], [], [], [[1.0]], dt))
        ctrl = [control.ss(gt.A, gt.B, gt.C, gt.D, dt, inputs="late", outputs="ref", name="lead"),
                control.summing_junction(inputs=["ref", "-xm"], output="err", dt=dt, name="sum"),
                control.ss(gc.A, gc.B, gc.C, gc.D, dt, inputs="err", outputs="u", name="pi")]
    else:
        raise ValueError(f"controller must be 'none', 'pi' or 'pi-lead', got {controller!r}")

    def unstable(d: int) -> bool:
        if d == 0:
            line = control.ss([], [], [], [[1.0]], dt, inputs="x1", outputs="late", name="line")
        else:
            A = np.eye(d, k=-1)
            B = np.zeros((d, 1))
            B[0, 0] = 1.0
            Cm = np.zeros((1, d))
            Cm[0, -1] = 1.0
            line = control.ss(A, B, Cm, [[0.0]], dt, inputs="x1", outputs="late", name="line")
        loop = control.interconnect([structure, plant, line, *ctrl], inputs=["ag0", "ag1"],
                                    outputs=["x1", "x2", "x3"], dt=dt)
        return bool(np.max(np.abs(np.linalg.eigvals(loop.A))) >= 1.0)

    if unstable(0):
        return 0
    lo, hi = 0, 1
    while not unstable(hi):
        lo, hi = hi, 2 * hi
        if hi > max_samples:
            raise ValueError(f"no instability within {max_samples} periods of delay")
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if not unstable(mid) else (lo, mid)
    return hi


def sdof_critical_delay(m: float, c: float, k_n: float, k_e: float) -> tuple[float, float]:
    """Exact critical delay of ``m x'' + c x' + k_n x + k_e x(t - tau) = 0`` (closed form).

    Returns ``(tau_cr, w_cr)``; ``(inf, nan)`` when no real crossing frequency exists (stable
    for every delay: ``k_e`` smaller than ``min_w |k_n - m w^2 + j c w|``).
    """
    a, b, cc = m * m, c * c - 2.0 * m * k_n, k_n * k_n - k_e * k_e
    disc = b * b - 4 * a * cc
    roots = [] if disc < 0 else [(-b + r) / (2 * a) for r in (math.sqrt(disc), -math.sqrt(disc))]
    best = (math.inf, math.nan)
    for w2 in roots:
        if w2 > 0:
            w = math.sqrt(w2)
            tau = math.atan2(c * w, m * w2 - k_n) % (2 * math.pi) / w
            best = min(best, (tau, w))
    return best


def sdof_critical_delay_approx(m: float, c: float, k_n: float, k_e: float) -> float:
    """The small-delay estimate ``2 zeta / (alpha w_n) = c / k_e`` (``e^{-s tau} ~ 1 - s tau``).

    ``alpha = k_e / (k_n + k_e)``; ``zeta`` and ``w_n`` of the whole structure ``(m, c, k_n + k_e)``.
    Good while ``2 zeta / alpha`` (the crossing's phase ``w_n tau``) is small.
    """
    k = k_n + k_e
    wn = math.sqrt(k / m)
    zeta = c / (2.0 * math.sqrt(m * k))
    return 2.0 * zeta / ((k_e / k) * wn)


# ---------------------------------------------------------------------------------------------
# the link and the policy
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LinkStats:
    """Delay statistics of a link (seconds): round trips or one-way delays, as measured."""

    n: int
    mean_s: float
    p50_s: float
    p99_s: float
    jitter_s: float
    min_s: float
    max_s: float
    lost: int = 0

    def as_dict(self) -> dict:
        return {"n": self.n, "lost": self.lost, **{k.replace("_s", "_ms"): getattr(self, k) * 1e3
                                                  for k in ("mean_s", "p50_s", "p99_s", "jitter_s", "min_s", "max_s")}}


def link_stats(samples, lost: int = 0) -> LinkStats:
    """Statistics of measured delays (s): median, 99th percentile, jitter (standard deviation).

    Parameters
    ----------
    samples : array_like
        Round-trip (or one-way) delays in seconds, e.g. from timestamped probes before a test.
    lost : int
        Probes that never came back (reported, not part of the statistics).
    """
    x = np.asarray(samples, dtype=float).ravel()
    if x.size < 2:
        raise ValueError(f"link_stats needs at least 2 delay samples, got {x.size}: probe the link longer")
    if not np.all(np.isfinite(x)) or np.any(x < 0):
        raise ValueError("link delay samples must be finite and >= 0 seconds")
    p50, p99 = np.percentile(x, [50, 99])
    return LinkStats(int(x.size), float(x.mean()), float(p50), float(p99), float(x.std(ddof=1)),
                     float(x.min()), float(x.max()), int(lost))


@dataclass(frozen=True)
class PolicyAdvice:
    """What the pre-test check concludes for one partition over one link."""

    realtime_ok: bool
    margin_s: float
    allowed: tuple
    bridged_s: float
    slowdown: float | None
    text: str


def playout_delay_s(link: LinkStats, margin_s: float = 0.002) -> float:
    """The jitter buffer's playout delay for trials over a link measured by its round trips.

    The uplink delay is the round trip less the downlink's, and the downlink takes at least
    half the fastest round trip on a symmetric link, so ``p99 - min / 2`` bounds the uplink's
    p99 without assuming the two directions independent (half the round trip's p99 does not:
    it divides the jitter of one direction by about sqrt 2, and one trial in ten came late over
    60 +/- 10 ms).  ``margin_s`` absorbs the sender's late wake-ups.

    Parameters
    ----------
    link : LinkStats
        Round trips of the link.
    margin_s : float
        Added to the bound (s).
    """
    return link.p99_s - 0.5 * link.min_s + margin_s


class PolicyRefused(UserError):
    """The requested time-scale policy is predicted unstable over this link."""


def recommend_policy(margin: DelayMargin, link: LinkStats, *, safety_s: float = 0.0, step_s: float | None = None,
                     extrapolation_limit: float = 0.6, smith: DelayMargin | None = None,
                     margin_s: float = 0.002) -> PolicyAdvice:
    """Decide which time-scale policies can run a partition over a measured link.

    ``realtime`` is admissible when the partition's critical link delay exceeds the link's
    round-trip p99 by ``safety_s``.  ``continuous`` (Mosqueda, Stojadinovic & Mahin 2007) is
    stable at any delay - time waits for the data - and runs about ``(p50 + step) / (limit *
    step)`` times slower than real time.  ``predicted`` (Smith 1957) needs a model of the remote
    side; with ``smith`` (the margin of :func:`smith_loop`) it is admissible when that margin
    exceeds the round trip it must bridge, ``p99 + margin_s``; without it it is offered as
    depending on the model.

    Parameters
    ----------
    margin : DelayMargin
        From :func:`partition_margin` (``link_delay_s`` is compared with the link).
    link : LinkStats
        Round trips of the link.
    safety_s : float
        Extra margin demanded of ``realtime``.
    step_s : float, optional
        Numerical step, for the slowdown estimate of ``continuous``.
    """
    rtt99 = link.p99_s
    m = margin.margin_s(rtt99) - safety_s if margin.stable_at_zero else -math.inf
    realtime_ok = m > 0
    bridged = rtt99 + margin_s
    slowdown = None
    if step_s:
        slowdown = max(1.0, (link.p50_s + step_s) / (max(extrapolation_limit, 1e-3) * step_s))
    allowed = ["continuous"]
    if smith is None or smith.link_delay_s > bridged:
        allowed.append("predicted")
    if realtime_ok:
        allowed.insert(0, "realtime")
    crit = margin.link_delay_s
    where = (f"the partition goes unstable at {crit * 1e3:.1f} ms of round-trip delay"
             + (f" ({margin.freq_hz:.2f} Hz)" if margin.freq_hz else "")
             if margin.stable_at_zero and math.isfinite(crit) else
             "the partition is stable at any delay" if margin.stable_at_zero else
             f"the loop is unstable even without the link (it lacks {-crit * 1e3:.1f} ms of phase)"
             if math.isfinite(crit) else "the loop is unstable even without the link")
    link_txt = f"the link's round trip is p50 {link.p50_s * 1e3:.1f} ms, p99 {rtt99 * 1e3:.1f} ms"
    alternatives = []
    if "continuous" in allowed:
        alternatives.append("--policy continuous" + (f" (about {slowdown:.1f}x slower than real time)" if slowdown else ""))
    if "predicted" in allowed:
        alternatives.append(f"--policy predicted (the Smith predictor bridges {bridged * 1e3:.1f} ms"
                            + (f", Smith-predictor margin {smith.link_delay_s * 1e3:.0f} ms)" if smith is not None
                               and math.isfinite(smith.link_delay_s) else
                               ", Smith predictor stable at any delay with this model)" if smith is not None else
                               ", needs a model of the remote substructure)"))
    if realtime_ok:
        text = f"realtime admissible: {where}; {link_txt} (margin {m * 1e3:+.1f} ms)"
    else:
        text = (f"realtime refused: {where}; {link_txt}"
                + (f" (margin {m * 1e3:+.1f} ms)" if math.isfinite(m) else "")
                + "; policies that would work: " + ", ".join(alternatives))
    return PolicyAdvice(realtime_ok, m, tuple(allowed), bridged, slowdown, text)


def check_policy(policy: str, advice: PolicyAdvice, *, force: bool = False) -> None:
    """Raise :class:`PolicyRefused` (one line, the advice's text) unless ``policy`` is admissible.

    ``force=True`` lets a refused ``realtime`` run anyway (to confirm the prediction).
    """
    if policy not in POLICIES:
        raise UserError(f"--policy {policy!r} unknown: use one of {', '.join(POLICIES)}")
    if policy in advice.allowed or force:
        return
    raise PolicyRefused(advice.text + " (or --force to run it anyway)")
