"""Time integrators for the numerical substructure of an RTHS.

All integrators solve the semi-discrete equation of motion

    M a(t) + C v(t) + K x(t) + r(t) = p(t)

where ``p`` is the external load (for earthquakes ``-M_r iota a_g``) and ``r`` the restoring
force that is *not* part of ``K``: the force measured on the experimental substructure, plus the
force of any nonlinear (e.g. Bouc-Wen) element of the numerical substructure.  ``r`` is only known
after the actuator has imposed a displacement, so it enters every scheme as a measurement.

Step interface (the same everywhere in rths)
--------------------------------------------
``reset(x0, v0, p0, r0)`` sets the state at t_0; then, once per sample,
``x_next = step(p_next, r)`` takes the external load at t_{k+1} and the restoring force measured
at t_k (the response to the last target) and returns the displacement target at t_{k+1}.
After ``step`` the attributes ``x``, ``v``, ``a`` hold the trial state at t_{k+1} (for explicit
schemes ``a`` is the best estimate until the next measured force closes equilibrium).

Explicit-in-displacement schemes use ``r_k`` to close equilibrium at t_k exactly.  Implicit
schemes (and RK4 / Tustin on the first-order form) cannot know ``r_{k+1}``; they hold the measured
force across the step, ``r(t) ~ r_k + K_exp (x(t) - x_k)``, where ``K_exp`` is an estimate of the
experimental tangent stiffness (operator splitting; zero gives the benchmark's lagged force).

Implementation
--------------
With constant ``M, C, K, K_exp`` every scheme is a linear map of its state and of the two inputs
of a step.  Each class writes its recurrence once, readably, in ``_advance`` (the paper's
equations); the constructor evaluates that recurrence on unit vectors to obtain the one-step
transition matrix ``T``, so that ``step`` is one small matrix-vector product:

    s_{k+1} = T [s_k; p_{k+1}; r_k],   s = [x, v, a, p, extra...]

``transition_matrix`` and ``state_space()`` expose it (e.g. to build the loop with
python-control).  A nonlinear numerical element is handled, as in an experiment, through ``r``.

References
----------
Hilber, Hughes & Taylor (1977), EESD 5:283-292; Hilber & Hughes (1978), EESD 6:99-117;
Newmark (1959), J. Eng. Mech. Div. 85(EM3); Chang (2002), J. Eng. Mech. 128(9):935-947;
Chen & Ricles (2008), J. Eng. Mech. 134(8):676-683; Nakashima, Kato & Takaoka (1992),
EESD 21:79-92; Wu, Bao, Ou & Tian (2005), EESD 34:705-718;
Combescure & Pegon (1997), Soil Dyn. Earthq. Eng. 16:427-443; Kolay & Ricles (2014),
EESD 43:1361-1380.

Modules: ``base`` (the base class), ``explicit``, ``implicit`` (the Newmark/HHT family and the
operator-splitting schemes), ``first_order`` (RK4, Tustin); the registry and the stability limit
are here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rths.structures.integrators.base import Array, Integrator
from rths.structures.integrators.explicit import CentralDifference, CentralDifferenceRST, Chang, ChenRicles, NewmarkExplicit
from rths.structures.integrators.first_order import RungeKutta4, Tustin
from rths.structures.integrators.implicit import AlphaOS, ConstantAverageAcceleration, HHTAlpha, KRAlpha, Newmark

__all__ = [
    "Integrator", "INTEGRATORS", "make_integrator", "integrator_names",
    "CentralDifference", "CentralDifferenceRST", "NewmarkExplicit", "ConstantAverageAcceleration",
    "Newmark", "Chang", "ChenRicles", "HHTAlpha", "AlphaOS", "KRAlpha", "RungeKutta4", "Tustin",
    "spectral_radius", "stability_limit", "check_stability",
]


# --------------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------------
INTEGRATORS: dict[str, type[Integrator]] = {
    cls.name: cls for cls in (
        CentralDifference, CentralDifferenceRST, NewmarkExplicit, ConstantAverageAcceleration,
        Newmark, Chang, ChenRicles, HHTAlpha, AlphaOS, KRAlpha, RungeKutta4, Tustin)
}


def make_integrator(name: str, M: ArrayLike, C: ArrayLike, K: ArrayLike, dt: float,
                    **kw: Any) -> Integrator:
    """Build the integrator registered under its command-line ``name``.

    Parameters
    ----------
    name : str
        One of ``INTEGRATORS`` (``cdm``, ``cdm-rst``, ``newmark-explicit``, ``caam``,
        ``newmark``, ``chang``, ``cr``, ``hht-alpha``, ``alpha-os``, ``kr-alpha``, ``rk4``,
        ``tustin``).
    M, C, K, dt, **kw
        Passed to the class (``K_exp`` and the scheme's parameters).

    Raises
    ------
    ValueError
        For an unknown name (the message lists the valid ones) or bad arguments.
    """
    try:
        cls = INTEGRATORS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown integrator {name!r}; valid: {', '.join(INTEGRATORS)}") from None
    return cls(M, C, K, dt, **kw)


def integrator_names() -> Sequence[str]:
    """The command-line names, in registry order."""
    return tuple(INTEGRATORS)


# --------------------------------------------------------------------------------------------
# stability limit
# --------------------------------------------------------------------------------------------
#: spectral radius above 1 by more than ``_RHO_TOL (1 + (Omega/1000)^2)`` counts as unstable: the
#: eigenvalues of schemes with rho = 1 carry a roundoff that grows like Omega^2 (KR-alpha with
#: rho_inf = 1 reads 1 + 1e-7 at Omega = 1e5), far below the growth past a real limit
_RHO_TOL = 1e-9
#: Omega = omega_max dt scanned for the first instability; beyond the last the scheme is
#: taken to be unconditionally stable
_OMEGA_SCAN = np.geomspace(1e-2, 1e5, 141)


def spectral_radius(name: str, M: ArrayLike, C: ArrayLike, K: ArrayLike, dt: float, **kw: Any) -> float:
    """Spectral radius of the one-step amplification matrix of scheme ``name`` at ``dt``.

    The amplification matrix is the state block ``A`` of :meth:`Integrator.state_space`
    (free vibration, ``p = r = 0``): the scheme is stable at ``dt`` when no eigenvalue of ``A``
    lies outside the unit circle (Hilber & Hughes 1978).
    """
    A = make_integrator(name, M, C, K, dt, **kw).state_space()[0]
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def _highest_frequency(M: Array, K: Array) -> float:
    """``omega_max`` (rad/s): the largest root of ``det(K - omega^2 M) = 0``."""
    from scipy.linalg import eigh

    lam = eigh(0.5 * (K + K.T), 0.5 * (M + M.T), eigvals_only=True)
    return float(np.sqrt(max(lam.max(), 0.0)))


def stability_limit(name: str, M: ArrayLike, C: ArrayLike, K: ArrayLike, *,
                    K_exp: ArrayLike | None = None, **params: float) -> float:
    """The largest stable time step (s) of scheme ``name`` for the structure ``(M, C, K)``.

    The spectral radius of the scheme's amplification matrix for the whole structure is scanned
    in ``Omega = omega_max dt`` (``omega_max`` the highest natural frequency of ``K + K_exp``
    on ``M``) from 0.01 to 1e5, and the first crossing of 1 is refined by bisection.  A scheme
    whose radius stays within 1 over the whole scan is unconditionally stable for this
    structure and gets ``inf``.  For undamped structures this reproduces the closed forms:
    CDM and Newmark explicit ``dt_cr = 2 / omega_max``, RK4 ``2 sqrt(2) / omega_max``, Newmark
    ``1 / (omega_max sqrt(gamma/2 - beta))`` (Hilber & Hughes, "Collocation, dissipation and
    'overshoot' for time integration schemes in structural dynamics", EESD 6, 1978; Newmark
    1959).

    Parameters
    ----------
    name : str
        Integrator name (``INTEGRATORS``).
    M, C, K : array_like
        The structure the integrator advances.
    K_exp : array_like, optional
        Experimental tangent stiffness estimate, as passed to the integrator; it also enters
        ``omega_max`` (the specimen stiffens the structure).
    **params
        Scheme parameters (e.g. ``alpha``, ``beta``, ``gamma``).

    Returns
    -------
    float
        ``dt_cr`` in seconds, or ``inf``.
    """
    probe = make_integrator(name, M, C, K, 1.0, K_exp=K_exp, **params)  # checks the arguments
    kt = probe.K + probe.K_exp
    w = _highest_frequency(probe.M, kt)
    if w == 0.0:
        return float("inf")
    kw = dict(params, K_exp=probe.K_exp)

    def stable(omega_dt: float) -> bool:
        rho = spectral_radius(name, probe.M, probe.C, probe.K, omega_dt / w, **kw)
        return rho <= 1.0 + _RHO_TOL * (1.0 + (omega_dt / 1e3) ** 2)

    last = None
    for om in _OMEGA_SCAN:
        if not stable(om):
            break
        last = om
    else:
        return float("inf")
    if last is None:
        raise ValueError(f"integrator {name!r} is unstable for this structure even at omega_max dt = "
                         f"{_OMEGA_SCAN[0]:g}; check M, C and K")
    lo, hi = last, om
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
        if hi - lo < 1e-10 * hi:
            break
    return float(lo / w)


def check_stability(name: str, M: ArrayLike, C: ArrayLike, K: ArrayLike, dt: float, *,
                    K_exp: ArrayLike | None = None, **params: float) -> float:
    """Refuse a time step beyond the scheme's stability limit for the structure.

    Returns the limit (s) when ``dt`` is within it; raises a ``ValueError`` that names the
    integrator, the limit as a step and as a rate, and the fix, before anything runs.
    """
    limit = stability_limit(name, M, C, K, K_exp=K_exp, **params)
    if dt > limit:
        probe = make_integrator(name, M, C, K, 1.0, K_exp=K_exp, **params)
        f_max = _highest_frequency(probe.M, probe.K + probe.K_exp) / (2 * np.pi)
        raise ValueError(
            f"integrator {name!r} is unstable at dt = {dt:.4g} s for this structure (highest mode "
            f"{f_max:.4g} Hz): it needs dt <= {limit:.4g} s, a rate of at least {1.0 / limit:.5g} Hz; "
            f"raise the rate or use an unconditionally stable scheme (caam, newmark, hht-alpha, "
            f"tustin, chang, cr, kr-alpha, alpha-os)")
    return limit
