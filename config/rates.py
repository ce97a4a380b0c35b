"""The two rates of a hybrid test: the numerical site's step and the lab's actuator clock, and why.

Nakashima and Masaoka (1999) run the response analysis at a rate chosen for the structure and
the signal generation at the actuator controller's; rths does the same
(:class:`rths.sites.loop.multirate.MultiRate`).  :func:`rate_plan` says what a test runs and why:

- the lab's clock: ``experimental.actuator_rate_hz`` (default 1024 Hz: the benchmark's actuator
  controller, and what a CAN cycle between two processes sustains here);
- the numerical step: ``test.rate_hz`` when the test gives it; otherwise (``auto``) the largest
  step, a whole number of actuator periods (1, 2, 4, 8), for which the integrator stays accurate
  on every mode of the structure: period error and algorithmic damping each within
  :data:`ACCURACY` at the highest mode (from the integrator's own amplification matrix, Hilber &
  Hughes 1978).  The measured force is carried across the step by the identified specimen's
  stiffness (operator splitting, ``structure.k_exp``), so a longer step does not add the delay of
  a held force (which, held, costs the benchmark's case 1 J4 from 2.2 % at 1024 Hz to 9.4 % at
  256 Hz; split, 0.28 and 0.30 %).  The link must fit too: a target that arrives after its step
  began runs extrapolated (the pre-test check says whether the measured round trip fits).

References
----------
.. [1] M. Nakashima and N. Masaoka, "Real-time on-line test for MDOF systems", Earthquake Eng.
   Struct. Dyn. 28(4), 393-420, 1999.
.. [2] H. M. Hilber and T. J. R. Hughes, "Collocation, dissipation and 'overshoot' for time
   integration schemes in structural dynamics", Earthquake Eng. Struct. Dyn. 6(1), 99-117, 1978.
.. [3] M. Nakashima, T. Kaminosono, M. Ishida and K. Ando, "Integration techniques for
   substructure pseudo dynamic test", 4th U.S. National Conference on Earthquake Engineering,
   1990 (operator splitting).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["RatePlan", "rate_plan", "integrator_accuracy", "auto_rate", "ACCURACY", "DEFAULT_ACTUATOR_HZ", "RATIOS"]

#: the largest period error and algorithmic damping (each, as a fraction) at the highest mode
ACCURACY = 0.01
#: the lab's clock when the test does not say
DEFAULT_ACTUATOR_HZ = 1024.0
#: actuator periods per numerical step the automatic choice considers
RATIOS = (8, 4, 2, 1)


@dataclass
class RatePlan:
    """The numerical site's rate, the lab's, and why (for ``rths run`` and the summary)."""

    numerical_hz: float
    actuator_hz: float
    why: list[str] = field(default_factory=list)
    auto: bool = False

    @property
    def ratio(self) -> int:
        return int(round(self.actuator_hz / self.numerical_hz))

    def as_dict(self) -> dict:
        return {"numerical_hz": self.numerical_hz, "actuator_hz": self.actuator_hz, "ratio": self.ratio,
                "auto": self.auto, "why": list(self.why)}

    def text(self) -> str:
        head = (f"numerical site {self.numerical_hz:g} Hz, lab {self.actuator_hz:g} Hz"
                + (f" ({self.ratio} actuator periods per step)" if self.ratio > 1 else " (one rate)"))
        return head + ": " + "; ".join(self.why)


def integrator_accuracy(name: str, omega: float, h: float, **params) -> tuple[float, float]:
    """``(period error, algorithmic damping ratio)`` of integrator ``name`` on an undamped mode of
    ``omega`` rad/s at step ``h``: from the principal eigenvalues ``rho exp(+-i Omega_bar)`` of
    its amplification matrix, ``Omega / Omega_bar - 1`` and ``-ln(rho) / Omega_bar`` (Hilber &
    Hughes 1978); ``(inf, inf)`` when it is unstable or does not oscillate."""
    from rths.structures.integrators import make_integrator

    try:
        A = make_integrator(name, [[1.0]], [[0.0]], [[omega * omega]], h, **params).state_space()[0]
    except ValueError:   # beyond a conditional scheme's stability limit
        return math.inf, math.inf
    lam = np.linalg.eigvals(A)
    pair = lam[lam.imag > 1e-12]   # the principal (oscillating) pair; the others are the scheme's own
    if pair.size == 0:
        return math.inf, math.inf
    lam = pair[np.argmax(np.abs(pair))]
    rho, phase = abs(lam), float(np.angle(lam))
    if rho > 1.0 + 1e-9 or phase <= 0.0:
        return math.inf, math.inf
    return omega * h / phase - 1.0, -math.log(rho) / phase if rho < 1.0 else 0.0


def auto_rate(name: str, omega_max: float, actuator_hz: float, params: dict | None = None
              ) -> tuple[float, list[str]]:
    """The slowest numerical rate ``actuator_hz / r`` (``r`` in :data:`RATIOS`) accurate at
    ``omega_max``, and why."""
    params = params or {}
    f_max = omega_max / (2 * math.pi)
    for r in RATIOS:
        h = r / actuator_hz
        err, damp = integrator_accuracy(name, omega_max, h, **params)
        if abs(err) <= ACCURACY and damp <= ACCURACY:
            return actuator_hz / r, [f"{name} at {1e3 * h:.2f} ms is within {100 * ACCURACY:g} % at the highest "
                                     f"mode ({f_max:.1f} Hz: period {100 * err:+.2f} %, algorithmic damping "
                                     f"{100 * damp:.2f} %)"]
    return actuator_hz, [f"{name} needs the lab's own rate for the {f_max:.1f} Hz mode"]


def _modes(defn) -> tuple[float, str] | None:
    """Highest natural frequency (rad/s) of the test's structure, and what it is; None if unknown."""
    from scipy.linalg import eigh

    from rths.config.registry import structure_plugin

    st = defn.structure
    plugin = structure_plugin(st.kind)
    if st.kind == "vrths":
        from rths.structures.benchmark import vrths_case

        ref = vrths_case(st.case).reference
        M, K, what = ref.M, ref.K, f"vRTHS case {st.case}"
    elif plugin is not None:   # an experiment's structure: the one its link check judges
        structure, _ = plugin.partition(defn)
        M, K, what = structure.M, structure.K, f"the {st.kind} structure"
    else:
        return None
    w2 = eigh(K, M, eigvals_only=True)
    return float(np.sqrt(max(w2))), what


def _integrator(defn) -> tuple[str, dict]:
    spec = defn.structure.integrator or "rk4"
    if isinstance(spec, str):
        return spec, {}
    return spec.get("name", "rk4"), {k: v for k, v in spec.items() if k != "name"}


def rate_plan(defn) -> RatePlan:
    """What ``defn`` runs: its two rates and why (see the module)."""
    ex = defn.experimental
    given = defn.test.rate_hz
    actuator = ex.actuator_rate_hz or given or DEFAULT_ACTUATOR_HZ
    why = [("experimental.actuator_rate_hz" if ex.actuator_rate_hz else "the lab's default" if not given
            else "test.rate_hz") + f": the actuator's clock at {actuator:g} Hz"]
    name, params = _integrator(defn)
    modes = _modes(defn)
    if given is None and defn.test.mode == "realtime" and defn.link.policy == "predicted":
        why.insert(0, "the predicted policy: the numerical site steps at the lab's rate (its Smith predictor runs "
                      "the lab's model at it)")
        return RatePlan(float(actuator), float(actuator), why, auto=True)
    if given is not None:
        why.insert(0, f"test.rate_hz = {given:g} Hz as the test sets it")
        if modes is not None:
            err, damp = integrator_accuracy(name, modes[0], 1.0 / given, **params)
            why.append(f"{name} at {1e3 / given:.2f} ms: period {100 * err:+.2f} %, algorithmic damping "
                       f"{100 * damp:.2f} % at the {modes[0] / (2 * math.pi):.1f} Hz mode of {modes[1]}")
        return RatePlan(float(given), float(actuator), why)
    if modes is None:
        why.insert(0, "the numerical site at the lab's rate (the model's modes are known only once it is built; "
                      "set test.rate_hz to step slower)")
        return RatePlan(float(actuator), float(actuator), why, auto=True)
    rate, reason = auto_rate(name, modes[0], actuator, params)
    why = [f"test.rate_hz auto: {rate:g} Hz, the slowest step accurate for {modes[1]}: " + reason[0]] + why
    return RatePlan(rate, float(actuator), why, auto=True)
