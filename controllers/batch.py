"""Outer-loop controllers that step a batch of runs at once.

A campaign runs one designed controller against many plants (Silva et al. 2020 ask for 20
perturbed plants per case).  :func:`batch_controller` turns a designed controller into one whose
``step(xd, xm, fm[, vd, ad])`` takes ``(R,)`` arrays, one entry per run, and returns the R
commands; each run's commands equal those of its own single run (the same arithmetic, element by
element; matrix products to round-off).

Two ways, chosen per class:

* the controller's own code, on arrays: most controllers are sums and products of floats and
  step a batch as they are (a copy of the design, so its state may hold arrays);
* a *batched twin*: a subclass that overrides only what branches on a value (a clip, a gate, a
  ``float()``) with its element-wise equivalent (``numpy.minimum``/``maximum``, ``numpy.where``)
  and keeps every other line of the original;
* for the model-based controllers, whose step is mostly state space (LQG feedback, the
  feedforward, the adaptation's filters), the linear part of the step restated on explicit
  states, turned into one matrix by evaluating it on unit vectors (as the integrators build their
  transition matrices), and the adaptation's nonlinear update element-wise.

Classes with a way carry ``batchable = True`` (``rths controllers`` shows it); the others run one
plant after another.
"""

from __future__ import annotations

import copy

import numpy as np

from rths.controllers.adaptive import AdaptiveDelay, AdaptiveModelBased, AdaptiveTimeSeries
from rths.controllers.base import Controller
from rths.controllers.basic import NoCompensation, PILead
from rths.controllers.delay import AdaptiveHorizon
from rths.controllers.efc import EquivalentForceControl
from rths.controllers.extrapolation import LeastSquaresExtrapolation, LinearAcceleration, PolynomialExtrapolation
from rths.controllers.feedforward import DerivativeFeedforward, DiscreteFeedforward, PhaseLead
from rths.controllers.inverse import AdaptiveInverse, ChenRiclesInverse
from rths.controllers.mcsmd import MCSModifiedDemand
from rths.controllers.model_based import ModelBasedFeedforward, ModelBasedFFFB, MultiMetric

__all__ = ["batch_controller", "can_batch", "BATCHABLE"]


def _clip(v, lo, hi):
    """``lo if v < lo else (hi if v > hi else v)`` element by element (NaN stays NaN)."""
    return np.minimum(np.maximum(v, lo), hi)


def _twin(controller, cls):
    """An instance of the twin class ``cls`` carrying a copy of ``controller``'s design and state."""
    obj = cls.__new__(cls)
    obj.__dict__.update(copy.deepcopy(controller.__dict__))
    return obj


# ---------------------------------------------------------------------------------------------
# twins of the compensators
# ---------------------------------------------------------------------------------------------
class _BatchAdaptiveInverse(AdaptiveInverse):
    """:class:`AdaptiveInverse` with its clip of ``alpha`` element-wise."""

    def step(self, xd, xm, fm, vd=None, ad=None):
        ti = self.ti.update(self.prev, xm)
        self.int_ti = self.int_ti + ti * self.dt
        a = _clip(self.alpha0 + self.kp * ti + self.ki * self.int_ti, 1.0, self.alpha_max)
        self.alpha = a
        u = a * xd - (a - 1.0) * self.prev
        self.prev = xd
        return u


class _BatchMCS(MCSModifiedDemand):
    """:class:`MCSModifiedDemand` with its gain limits element-wise."""

    @staticmethod
    def _bounded(v, lim):
        return _clip(v, -lim, lim)


class _BatchAMB(AdaptiveModelBased):
    """:class:`AdaptiveModelBased` with the bounds of its coefficients element-wise."""

    @staticmethod
    def _bounded(v, hi):
        return _clip(v, 0.0, hi)


def _solve3_batch(m, r):
    """:func:`rths.controllers.adaptive._solve3` element-wise: the solution and where it is singular."""
    (a, b, c), (_, e, f), (_, _, i) = m
    d, g, h = b, c, f
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    scale = np.abs(a * e * i) + 1e-300
    singular = np.abs(det) < 1e-10 * scale
    r0, r1, r2 = r
    with np.errstate(divide="ignore", invalid="ignore"):
        x0 = (r0 * (e * i - f * h) - b * (r1 * i - f * r2) + c * (r1 * h - e * r2)) / det
        x1 = (a * (r1 * i - f * r2) - r0 * (d * i - f * g) + c * (d * r2 - r1 * g)) / det
        x2 = (a * (e * r2 - r1 * h) - b * (d * r2 - r1 * g) + r0 * (d * h - e * g)) / det
    return (x0, x1, x2), singular


class _BatchATS(AdaptiveTimeSeries):
    """:class:`AdaptiveTimeSeries` with its window fit element-wise (the running sums already are)."""

    def _fit(self) -> None:
        S = self.S
        if self.count < self.window:  # the window fills at the same step for every run
            return
        rich = ~(S[3] < self.min_v2 * self.window)
        sol, singular = _solve3_batch(((S[0], S[1], S[2]), (S[1], S[3], S[4]), (S[2], S[4], S[5])),
                                      (S[6], S[7], S[8]))
        update = rich & ~singular
        self.a = tuple(np.where(update, _clip(v, lo, hi), old)
                       for v, (lo, hi), old in zip(sol, self.bounds, self.a))


class _BatchDelayEstimate:
    """:class:`~rths.controllers.delay.ResidualDelayEstimator` element-wise (its gate and its
    uninformed state as masks)."""

    def __init__(self, estimator) -> None:
        self.lam, self.min_speed, self.min_den = estimator.lam, estimator.min_speed, estimator.min_den
        self.reset()

    def reset(self) -> None:
        self.num = 0.0
        self.den = 0.0

    def update(self, error, speed):
        """The lag estimate and where it is informed (a bool array)."""
        lam = self.lam
        moving = np.abs(speed) >= self.min_speed
        self.num = np.where(moving, lam * self.num + error * speed, self.num)
        self.den = np.where(moving, lam * self.den + speed * speed, self.den)
        informed = ~(self.den < self.min_den)
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.num / self.den, informed


class _BatchHorizon:
    """Mixin: :meth:`AdaptiveHorizon._adapt_horizon` element-wise; the predictor refresh is the
    host's own (its coefficients are sums and products of ``tau``)."""

    def _reset_horizon(self) -> None:
        AdaptiveHorizon._reset_horizon(self)
        self._batch_estimator.reset()

    def _adapt_horizon(self, xm) -> None:
        h = self.hist
        prev = h.lag(0)
        d, informed = self._batch_estimator.update(prev - xm, (prev - h.lag(1)) / self.dt)
        lo, hi = self.tau_bounds
        self.tau = np.where(informed, _clip(self.tau + self.rate * d * self.dt, lo, hi), self.tau)
        self._k += 1
        if self._k & 7 == 0:
            self._refresh_predictor()


class _BatchAdaptiveDelay(_BatchHorizon, AdaptiveDelay):
    pass


class _BatchLeastSquares(_BatchHorizon, LeastSquaresExtrapolation):
    pass


def _horizon_twin(controller, cls):
    obj = _twin(controller, cls)
    obj._batch_estimator = _BatchDelayEstimate(obj.estimator)
    return obj


# ---------------------------------------------------------------------------------------------
# the model-based controllers: the linear part of a step as one matrix
# ---------------------------------------------------------------------------------------------
def _ff_state(ff) -> list:
    """The feedforward's state (rths.controllers.model_based._Feedforward) as a list of rows."""
    if ff.kind == "backward":
        return list(ff.hist)
    if ff.kind == "lowpass":
        return list(ff.filter.z)
    return list(ff.a_prev)


def _set_ff_state(ff, rows) -> None:
    if ff.kind == "backward":
        ff.hist = list(rows)
    elif ff.kind == "lowpass":
        ff.filter.z = list(rows)
    else:
        ff.a_prev = list(rows)


def _model_based_step(ctrl):
    """One step of ``ctrl`` (:class:`ModelBasedFFFB` or :class:`MultiMetric`) without the
    adaptation's update of ``theta``: ``F(states, inputs) -> (outputs, next states)``, linear.

    It restates, line for line, ``ModelBasedFFFB.step`` with its parts (the deviation, the
    adaptation's filters and regressors, :class:`LQGFeedback`, the model of the feedback's share,
    the feedforward) on explicit states; the adapted input ``v`` of the feedforward is an input.
    """
    adapt, fb, ff = ctrl.adaptation, ctrl.fb, copy.deepcopy(ctrl.ff)
    force, dt = ctrl._use_force, ctrl.dt

    def F(S, U):
        xd, xm, v = U["xd"], U["xm"], U["v"]
        out, nxt = {}, {}
        if force:   # MultiMetric._deviation
            k, c, m = ctrl._imp
            f_ref = k * xd + c * (xd - S["xd1"][0]) / dt
            nxt["xd1"] = [xd]
            dev = (xm - xd, U["fm"] - f_ref)
        else:
            dev = xm - xd
        if adapt is not None:   # FeedforwardAdaptation.step up to the gradient step
            r = adapt.tau / adapt.dt
            lp = adapt.lowpass
            z1, z2 = S["lp"]
            xf = lp.b0 * xd + z1
            nxt["lp"] = [lp.b1 * xd - lp.a1 * xf + z2, lp.b2 * xd - lp.a2 * xf]
            x1, x2 = S["xf"]
            n = adapt.n_terms
            out["p1"] = p1 = r * (xf - x1) if n > 1 else 0.0 * xd
            out["p2"] = p2 = r * r * (xf - 2.0 * x1 + x2) if n > 2 else 0.0 * xd
            nxt["xf"] = [xf, x1]
            share = adapt._c @ S["s"] if adapt.has_plant else 0.0
            ys, z1s, z2s = [], [], []
            for f, inp, a, b in zip((adapt._fe, *adapt._fp), (xm - xd - share, xd, p1, p2), S["fz1"], S["fz2"]):
                y = f.b0 * inp + a
                z1s.append(f.b1 * inp - f.a1 * y + b)
                z2s.append(f.b2 * inp - f.a2 * y)
                ys.append(y)
            out["e"], out["q0"], out["q1"], out["q2"] = ys
            nxt["fz1"], nxt["fz2"] = z1s, z2s
        u_fb = 0.0 * xd
        if fb is not None:      # LQGFeedback.step
            xi = S["xi"]
            if fb.n_inputs == 1:
                u_fb = fb._c @ xi + fb._d * dev
                nxt["xi"] = fb._A @ xi + fb._b[:, None] * dev
            else:
                e1, e2 = dev
                u_fb = fb._c @ xi + fb._d * e1 + fb._d2 * e2
                nxt["xi"] = fb._A @ xi + fb._b[:, None] * e1 + fb._b2[:, None] * e2
            if adapt is not None and adapt.has_plant:   # record_feedback
                nxt["s"] = adapt._a @ S["s"] + adapt._b[:, None] * u_fb
        _set_ff_state(ff, S["ff"])
        out["u"] = ff.step(v, U.get("vd"), U.get("ad")) + u_fb
        nxt["ff"] = _ff_state(ff)
        return out, nxt

    sizes = {"ff": len(_ff_state(ff))}
    if force:
        sizes["xd1"] = 1
    if adapt is not None:
        sizes.update(lp=2, xf=2, fz1=4, fz2=4)
        if adapt.has_plant:
            sizes["s"] = adapt._a.shape[0]
    if fb is not None:
        sizes["xi"] = fb.A.shape[0]
    inputs = ["xd", "xm"] + (["fm"] if force else []) + (["vd", "ad"] if ctrl.uses_trial_derivatives else [])
    return F, sizes, inputs


def _compile(F, sizes: dict, inputs: list):
    """The matrices of a linear step ``F``: evaluated once on the columns of an identity.

    Returns ``(M, mv, outputs)``: ``[outputs; next states] = M [states; inputs] + mv v``.
    """
    dims = sum(sizes.values())
    N = dims + len(inputs) + 1
    eye = np.eye(N)
    S, o = {}, 0
    for name, size in sizes.items():
        S[name] = eye[o:o + size]
        o += size
    U = {name: eye[dims + i] for i, name in enumerate(inputs)}
    U["v"] = eye[N - 1]
    out, nxt = F(S, U)
    names = list(out)
    rows = [np.broadcast_to(out[k], (N,)) for k in names]
    for name in sizes:
        rows.extend(np.broadcast_to(row, (N,)) for row in nxt.get(name, S[name]))
    full = np.array(rows)
    return full[:, :-1].copy(), full[:, -1].copy(), names


class _BatchModelBased:
    """``model-based-fffb`` / ``multi-metric`` for R runs: one matrix product for the linear part
    of the step (:func:`_model_based_step`), then the adaptation's normalised LMS update of
    ``theta`` element-wise (``FeedforwardAdaptation.step``'s last lines), then the adapted input
    into the feedforward.  Equal to the single run's step to round-off."""

    def __init__(self, controller, runs: int) -> None:
        F, sizes, inputs = _model_based_step(controller)
        self.M, mv, names = _compile(F, sizes, inputs)
        self.name = controller.name
        self.uses_trial_derivatives = bool(controller.uses_trial_derivatives)
        self.runs = runs
        self.dims = sum(sizes.values())
        self.ny = len(names)
        self.row = {k: i for i, k in enumerate(names)}
        if np.any(mv[: self.ny][[i for k, i in self.row.items() if k != "u"]]):
            raise AssertionError("only the feedforward's output may depend on its adapted input")
        self.mv_u = float(mv[self.row["u"]])
        state_v = mv[self.ny:]
        self.v_rows = np.flatnonzero(state_v)
        self.v_coef = state_v[self.v_rows][:, None]
        self.inputs = inputs
        a = controller.adaptation
        self.adapt = a is not None
        if self.adapt:
            self.rate, self.eps2 = a.rate, a.eps2
            self.bound = np.array(a.bound)[:, None]
            self._lo = -self.bound
            self._p1, self._p2, self._e = self.row["p1"], self.row["p2"], self.row["e"]
            self._q = slice(self.row["q0"], self.row["q2"] + 1)
        self._u = self.row["u"]
        self._force = "fm" in inputs
        self._extra = len(inputs) > 2
        self.reset()

    def reset(self) -> None:
        self._z = np.zeros((self.dims + len(self.inputs), self.runs))
        self.theta = np.zeros((3, self.runs))

    def step(self, xd, xm, fm, vd=None, ad=None):
        z, d = self._z, self.dims
        z[d] = xd
        z[d + 1] = xm
        if self._extra:
            for i, value in zip(range(d + 2, d + len(self.inputs)), (fm, vd, ad) if self._force else (vd, ad)):
                z[i] = value
        out = self.M @ z
        if self.adapt:   # FeedforwardAdaptation.step: the gradient step and the adapted input
            p1, p2, e, q = out[self._p1], out[self._p2], out[self._e], out[self._q]
            qq = q * q
            g = self.rate * e / (self.eps2 + qq[0] + qq[1] + qq[2])
            th = self.theta = np.minimum(np.maximum(self.theta - g * q, self._lo), self.bound)
            v = xd + th[0] * xd + th[1] * p1 + th[2] * p2
        else:
            v = xd
        u = out[self._u] + self.mv_u * v
        state = out[self.ny:]
        if self.v_rows.size:
            state[self.v_rows] += self.v_coef * v
        z[:d] = state
        return u


# ---------------------------------------------------------------------------------------------
# the registry of ways
# ---------------------------------------------------------------------------------------------
def _own_code(controller, runs: int):  # noqa: ARG001 - the code is the same for any batch size
    return copy.deepcopy(controller)


#: controller class -> how it steps a batch: ``make(controller, runs)``
BATCHABLE: dict[type, callable] = {
    NoCompensation: _own_code,
    PILead: _own_code,
    DerivativeFeedforward: _own_code,
    DiscreteFeedforward: _own_code,
    PhaseLead: _own_code,
    ChenRiclesInverse: _own_code,
    PolynomialExtrapolation: _own_code,
    LinearAcceleration: _own_code,
    EquivalentForceControl: _own_code,
    ModelBasedFeedforward: _own_code,
    AdaptiveInverse: lambda c, runs: _twin(c, _BatchAdaptiveInverse),
    MCSModifiedDemand: lambda c, runs: _twin(c, _BatchMCS),
    AdaptiveModelBased: lambda c, runs: _twin(c, _BatchAMB),
    AdaptiveTimeSeries: lambda c, runs: _twin(c, _BatchATS),
    AdaptiveDelay: lambda c, runs: _horizon_twin(c, _BatchAdaptiveDelay),
    LeastSquaresExtrapolation: lambda c, runs: (_horizon_twin(c, _BatchLeastSquares) if c.adapt
                                                else copy.deepcopy(c)),
    ModelBasedFFFB: _BatchModelBased,
    MultiMetric: _BatchModelBased,
}

for _cls in BATCHABLE:
    _cls.batchable = True


def can_batch(controller: Controller) -> bool:
    """True when ``controller``'s class has a batched way (:data:`BATCHABLE`)."""
    return type(controller) in BATCHABLE


def batch_controller(controller: Controller, runs: int):
    """A copy of the designed ``controller`` that steps ``runs`` runs at once, reset.

    Raises
    ------
    ValueError
        When its class has no batched way (:func:`can_batch`); run its plants one by one.
    """
    make = BATCHABLE.get(type(controller))
    if make is None:
        raise ValueError(f"controller {controller.name!r} ({type(controller).__name__}) cannot step a batch; "
                         "run its plants one after another (rths.experiments.vrths.run_case)")
    if not (isinstance(runs, (int, np.integer)) and runs >= 1):
        raise ValueError(f"runs must be a positive number of runs, got {runs!r}")
    out = make(controller, int(runs))
    out.reset()
    return out
