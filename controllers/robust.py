"""A robust design of the fixed model-based feedforward-feedback over the plant's uncertainty set.

The virtual RTHS benchmark states its uncertainty as a distribution of the physical parameters
of its transfer system (Silva, Gomez, Maghareh, Dyke & Spencer, "Benchmark control problem for
real-time hybrid simulation", MSSP 135, 2020: ``a3``, ``b1``, ``b2`` and ``ke`` normal with
published standard deviations).  A design from an identified model can use that statement
without ever seeing the true plant:

1. :func:`physical_parameters` fits the benchmark's plant structure (servo-valve, actuator with
   its natural velocity feedback, specimen) to the identified model: with the identified specimen
   ``(m, c, k)`` the five denominator coefficients fix ``b1, b2, a3, a2, a1b0`` (one root-finding
   in ``a3``, the rest linear) and the numerator fixes the gain;
2. :func:`uncertainty_set` draws plants around those parameters with the benchmark's standard
   deviations (its own seed, never the evaluation's);
3. :func:`predicted_tracking_error` predicts ``J2_true`` of a linear feedforward-feedback
   controller on one plant for a design trajectory, in the frequency domain: the tracking part
   ``(T - 1) x_d`` with ``T = G (P - K) / (1 - G K)`` and the sensor noise the feedback passes
   to the actuator, ``G K / (1 - G K)`` times the noise, added in quadrature;
4. :func:`robust_lqg_design` picks the LQG weights of ``model-based-fffb`` that minimise the
   worst predicted ``J2_true`` over the set (a minimax search over a grid).

The prediction holds for the *fixed* design only (the online adaptation of
:mod:`rths.controllers.feedforward_adaptation` is not time-invariant).
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.optimize import brentq

__all__ = ["physical_parameters", "uncertainty_set", "predicted_tracking_error", "robust_lqg_design"]


def _coefficients(model):
    den = np.asarray(model.den, dtype=float)
    num = np.asarray(model.num, dtype=float)
    if len(den) != 6 or np.count_nonzero(num[:-1]) or not model.specimen:
        raise ValueError("physical_parameters needs a 5-pole, no-zero model with a specimen impedance "
                         "(rths identify --orders 0,5, the benchmark plant's structure)")
    return den[1:] / den[0], num[-1] / den[0]


def physical_parameters(model):
    """The benchmark plant's physical parameters that reproduce an identified model.

    ``m D(s) = (s^2 + b1 s + b2)((s + a3)(m s^2 + c s + k) + a2 s) + a1b0`` and
    ``num = gain a1b0 / m`` (Silva et al. 2020, the plant with its servo loop closed), with
    ``m, c, k`` the identified specimen.  For a trial ``a3`` the first three coefficients give
    ``b1``, ``b2`` and ``a2`` linearly; ``a3`` is the root of the fourth; the fifth gives
    ``a1b0``.

    Returns
    -------
    rths.emulator.ServoHydraulicParams
    """
    from rths.emulator import ServoHydraulicParams

    (d1, d2, d3, d4, d5), n0 = _coefficients(model)
    sp = model.specimen
    m, c, k = float(sp["m"]), float(sp["c"]), float(sp["k"])
    if not (m > 0 and k > 0):
        raise ValueError(f"the model's specimen must have positive mass and stiffness, got {sp!r}")

    def given(a3):
        q2, q0 = c / m + a3, a3 * k / m
        b1 = d1 - q2
        # q1 + b2 = d2 - b1 q2 ; b1 q1 + q2 b2 = d3 - q0
        q1, b2 = np.linalg.solve([[1.0, 1.0], [b1, q2]], [d2 - b1 * q2, d3 - q0])
        return q2, q0, b1, q1, b2

    def residual(a3):
        _, q0, b1, q1, b2 = given(a3)
        return (b1 * q0 + b2 * q1 - d4) / d4

    grid = np.geomspace(1e-3, 0.5 * d1, 400)
    vals = np.array([residual(a) for a in grid])
    sign = np.flatnonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))
    if sign.size == 0:
        raise ValueError("the identified model has no physical servo-hydraulic parameters of the "
                         "benchmark's structure (no leakage a3 fits it)")
    a3 = brentq(residual, grid[sign[0]], grid[sign[0] + 1], xtol=1e-12)
    _, q0, b1, q1, b2 = given(a3)
    a1b0 = m * (d5 - b2 * q0)
    a2 = m * q1 - k - a3 * c
    return ServoHydraulicParams(a1b0=a1b0, a2=a2, a3=a3, b1=b1, b2=b2, me=m, ke=k, ce=c,
                                gain=n0 * m / a1b0)


def uncertainty_set(model, n: int, seed: int = 2020, sigma: dict | None = None) -> list:
    """``n`` plants around :func:`physical_parameters` with the benchmark's standard deviations.

    ``sigma`` defaults to :data:`rths.emulator.perturbation.PERTURBATION_SIGMA` (Silva et al.
    2020); the seed is the design's, distinct from the seeds that draw the evaluation plants.
    """
    from rths.emulator import perturbed_set

    return perturbed_set(physical_parameters(model), n, seed, sigma)


def _plant_response(params, dt: float, z: np.ndarray) -> np.ndarray:
    import control

    from rths.emulator import LinearTransferSystem

    a, b, c, d = LinearTransferSystem(params, dt).continuous_state_space()
    g = control.c2d(control.ss(a, b, c[:1], d[:1]), dt, "zoh")
    return np.asarray(g(z)).reshape(-1)


def _controller_response(ctrl, dt: float, z: np.ndarray):
    """``P(z)`` of the backward-difference feedforward and ``K(z)`` of the LQG feedback."""
    if ctrl.adaptation is not None:
        raise ValueError("the prediction is for the fixed design: build the controller with adapt=False")
    if ctrl.ff.kind != "backward":
        raise ValueError("the prediction needs the backward-difference feedforward (realisation='backward')")
    p = sum(t * z ** (-i) for i, t in enumerate(ctrl.ff.taps))
    if ctrl.fb is None:
        return p, np.zeros_like(z)
    k = ctrl.fb.as_statespace(dt)
    return p, np.asarray(k(z)).reshape(-1)


class _Grids:
    """The frequencies a prediction needs: the trajectory's FFT bins to ``f_max`` and a uniform
    grid to the Nyquist frequency for the noise, with the plants' responses cached."""

    def __init__(self, xd: np.ndarray, dt: float, f_max: float = 80.0) -> None:
        self.dt = dt
        self.n = len(xd)
        self.X = np.fft.rfft(xd)
        f = np.fft.rfftfreq(self.n, dt)
        self.band = (f > 0) & (f <= f_max)
        self.above = f > f_max
        self.z = np.exp(2j * np.pi * f[self.band] * dt)
        self.zz = np.exp(2j * np.pi * np.linspace(0.0, 0.5 / dt, 2049)[1:-1] * dt)
        self.std = float(np.std(xd))
        self._plants: dict = {}

    def plant(self, params):
        key = id(params)
        if key not in self._plants:
            self._plants[key] = (params, _plant_response(params, self.dt, self.z),
                                 _plant_response(params, self.dt, self.zz))
        return self._plants[key][1:]

    def controller(self, ctrl):
        return _controller_response(ctrl, self.dt, self.z), _controller_response(ctrl, self.dt, self.zz)

    def truth(self, plant, controller) -> np.ndarray:
        """Predicted true displacement (no noise) for the trajectory."""
        (g, _), ((p, k), _) = plant, controller
        Xp = np.zeros_like(self.X)
        Xp[self.band] = g * (p - k) / (1 - g * k) * self.X[self.band]
        Xp[0] = self.X[0]
        return np.fft.irfft(Xp, self.n)

    def error(self, plant, controller, noise_rms: float) -> float:
        (g, g2), ((p, k), (_, k2)) = plant, controller
        E = np.zeros_like(self.X)
        E[self.band] = (g * (p - k) / (1 - g * k) - 1.0) * self.X[self.band]
        E[self.above] = -self.X[self.above]
        track = np.std(np.fft.irfft(E, self.n))
        noise = noise_rms * np.sqrt(np.mean(np.abs(g2 * k2 / (1 - g2 * k2)) ** 2))
        return float(np.hypot(track, noise) / self.std * 100.0)


def predicted_tracking_error(ctrl, params, xd: np.ndarray, dt: float, noise_rms: float = 1.6e-5,
                             f_max: float = 80.0) -> float:
    """Predicted ``J2_true`` (%) of a fixed model-based FF-FB controller on one linear plant.

    Parameters
    ----------
    ctrl : ModelBasedFFFB
        Built with ``adapt=False`` (the prediction is linear).
    params : ServoHydraulicParams
        The plant.
    xd : (N,) array
        Design trajectory (desired displacement); treated as periodic (records padded with
        zeros at both ends are).
    dt : float
        Sample period.
    noise_rms : float
        RMS of the white displacement-sensor noise (m).
    f_max : float
        Above this the trajectory is taken as untracked (its energy there is negligible).
    """
    grids = _Grids(np.asarray(xd, dtype=float), dt, f_max)
    return grids.error(grids.plant(params), grids.controller(ctrl), noise_rms)


#: LQG weights searched by :func:`robust_lqg_design` (around :func:`design_lqg`'s defaults)
ROBUST_GRID = {"process_rms": (1e-4, 3e-4, 1e-3), "integral_hz": (3.0, 6.0, 10.0, 15.0),
               "shaping_hz": (15.0, 25.0, 40.0)}


def robust_lqg_design(model, xd: np.ndarray, dt: float, *, n_plants: int = 100, seed: int = 2020,
                      grid: dict | None = None, goal: tuple[float, float] = (0.5, 1.0)) -> dict:
    """Minimax LQG weights of the fixed ``model-based-fffb`` over the uncertainty set.

    Every combination of ``grid`` (default :data:`ROBUST_GRID`) is designed from ``model`` and
    predicted (:func:`predicted_tracking_error`) on the fitted nominal plant and on ``n_plants``
    plants of :func:`uncertainty_set`; designs that destabilise a plant of the set are discarded.
    The cost is the worse of the two goal ratios ``J_nominal / goal[0]`` and
    ``max J_perturbed / goal[1]`` (the benchmark goal: 0.5 % nominal, 1.0 % perturbed), so a
    cost below 1 meets both.

    Returns
    -------
    dict
        ``{"options": best weights, "cost": its cost, "worst": its worst predicted J2_true (%)
        over the set, "nominal": on the fitted nominal plant, "table": [(options, worst,
        nominal), ...]}``.
    """
    from rths.controllers.model_based import ModelBasedFFFB

    grid = ROBUST_GRID if grid is None else grid
    noise = float((model.noise_rms or {}).get("x", 1.6e-5))
    nominal = physical_parameters(model)
    plants = [nominal] + uncertainty_set(model, n_plants, seed)
    grids = _Grids(np.asarray(xd, dtype=float), dt)
    responses = [grids.plant(p) for p in plants]
    table = []
    keys = list(grid)
    for values in itertools.product(*(grid[k] for k in keys)):
        options = dict(zip(keys, values))
        ctrl = ModelBasedFFFB(dt, model=model, adapt=False, **options)
        if not all(_stable(ctrl, p, dt) for p in plants):
            continue
        c = grids.controller(ctrl)
        errs = [grids.error(r, c, noise) for r in responses]
        table.append((options, max(errs[1:]), errs[0]))
    if not table:
        raise ValueError("no LQG weights of the grid keep every plant of the uncertainty set stable")
    def cost(row):
        return max(row[2] / goal[0], row[1] / goal[1])

    best = min(table, key=cost)
    return {"options": best[0], "cost": cost(best), "worst": best[1], "nominal": best[2], "table": table}


def _stable(ctrl, params, dt: float) -> bool:
    """Closed loop of the plant and the LQG feedback stable (python-control poles)."""
    import control

    from rths.emulator import LinearTransferSystem

    if ctrl.fb is None:
        return True
    a, b, c, d = LinearTransferSystem(params, dt).continuous_state_space()
    g = control.c2d(control.ss(a, b, c[:1], d[:1]), dt, "zoh")
    loop = control.feedback(g, -ctrl.fb.as_statespace(dt))
    return bool(np.max(np.abs(control.poles(loop))) < 1.0)
