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
"""

from __future__ import annotations

import textwrap
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .validation import check_square

__all__ = [
    "Integrator", "INTEGRATORS", "make_integrator",
    "CentralDifference", "CentralDifferenceRST", "NewmarkExplicit", "ConstantAverageAcceleration",
    "Newmark", "Chang", "ChenRicles", "HHTAlpha", "AlphaOS", "KRAlpha", "RungeKutta4", "Tustin",
    "spectral_radius", "stability_limit", "check_stability",
]

Array = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# input checking
# --------------------------------------------------------------------------------------------
def _as_square(value: ArrayLike, field: str, n: int | None = None) -> Array:
    """Return ``value`` as a finite float (n x n) matrix; scalars become 1 x 1."""
    try:
        m = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a numeric matrix; got {value!r}") from None
    if m.ndim == 0:
        m = m.reshape(1, 1)
    return check_square(
        m, field, n,
        not_square="{name} must be a square (ndof x ndof) matrix; got shape {shape}",
        wrong_size="{name} must be {n} x {n} like M; got shape {shape}",
        not_finite="{name} contains NaN or inf")


def _as_vector(value: ArrayLike | None, field: str, n: int) -> Array:
    """Return ``value`` as a finite float vector of length n (None -> zeros)."""
    if value is None:
        return np.zeros(n)
    try:
        v = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a numeric vector; got {value!r}") from None
    if v.ndim == 0:
        v = v.reshape(1)
    if v.ndim != 1 or v.size != n:
        raise ValueError(f"{field} must have {n} entries (one per DOF); got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{field} contains NaN or inf")
    return v


def _check_range(field: str, value: float, lo: float, hi: float) -> float:
    value = float(value)
    if not lo <= value <= hi:
        raise ValueError(f"{field} must lie in [{lo:g}, {hi:g}]; got {value:g}")
    return value


# --------------------------------------------------------------------------------------------
# base class
# --------------------------------------------------------------------------------------------
class Integrator(ABC):
    """One-step time integrator of ``M a + C v + K x + r = p`` with a measured force ``r``.

    Parameters
    ----------
    M, C, K : array_like, (ndof, ndof)
        Mass (nonsingular), damping and stiffness of the numerical substructure.  Scalars are
        accepted for one DOF.
    dt : float
        Time step (s), > 0.
    K_exp : array_like, (ndof, ndof), optional
        Estimate of the tangent stiffness of ``r`` (experimental substructure).  Implicit
        schemes use ``r(t) ~ r_k + K_exp (x(t) - x_k)`` over a step; Chang, CR, KR-alpha and
        alpha-OS build their integration parameters from ``K + K_exp``; CDM, CDM-RST and Newmark
        explicit use it only in the trial acceleration.  Default zeros (the lagged force).
    **params
        Scheme parameters (see ``params`` of each class).

    Attributes
    ----------
    x, v, a : ndarray
        Trial displacement, velocity and acceleration at t_{k+1} after ``step``.
    k : int
        Number of steps taken since ``reset``.
    t : float
        Time of the trial state, ``k * dt``.
    """

    name: ClassVar[str]
    explicit: ClassVar[bool]
    order: ClassVar[int]
    reference: ClassVar[str]
    stability: ClassVar[str]
    numerical_damping: ClassVar[str]
    #: scheme parameters and their defaults
    params: ClassVar[dict[str, float]] = {}
    #: number of extra n-vectors carried in the state after [x, v, a, p]
    n_extra: ClassVar[int] = 0
    #: True when the first step closes equilibrium differently (see AlphaOS)
    special_first: ClassVar[bool] = False

    def __init_subclass__(cls, **kw: Any) -> None:
        """Add a Notes section listing the scheme's properties to each registered class."""
        super().__init_subclass__(**kw)
        if "name" not in cls.__dict__ or not cls.__doc__:
            return
        text = (f"``{cls.name}``: {'explicit' if cls.explicit else 'implicit'} in "
                f"displacement; order {cls.order}; stability: {cls.stability}; numerical "
                f"damping: {cls.numerical_damping}.")
        body = textwrap.fill(text, width=96, initial_indent="    ", subsequent_indent="    ")
        notes = f"    Notes\n    -----\n{body}\n\n"
        marker = "    References\n    ----------"
        doc = cls.__doc__
        cls.__doc__ = doc.replace(marker, notes + marker, 1) if marker in doc else doc + notes

    def __init__(self, M: ArrayLike, C: ArrayLike, K: ArrayLike, dt: float, *,
                 K_exp: ArrayLike | None = None, **params: float) -> None:
        self.M = _as_square(M, "M")
        n = self.M.shape[0]
        self.C = _as_square(C, "C", n)
        self.K = _as_square(K, "K", n)
        self.K_exp = np.zeros((n, n)) if K_exp is None else _as_square(K_exp, "K_exp", n)
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise ValueError(f"dt must be a positive number of seconds; got {dt!r}") from None
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds; got {dt!r}")
        self.dt = dt
        self.ndof = n
        if np.linalg.cond(self.M) > 1e12:
            raise ValueError("M must be nonsingular (every DOF needs mass); "
                             "condense massless DOFs out first")
        self._Minv = np.linalg.inv(self.M)
        self._set_params(params)
        self._prepare()
        self._T = self._build_transition(first=False)
        self._T0 = self._build_transition(first=True) if self.special_first else self._T
        ns = (4 + self.n_extra) * n
        self._ns = ns
        self._buf = np.zeros(ns + 2 * n)
        self._sl_s = slice(0, ns)
        self._sl_p = slice(ns, ns + n)
        self._sl_r = slice(ns + n, ns + 2 * n)
        self.reset()

    # ---------------------------------------------------------------- parameters
    def _set_params(self, given: dict[str, float]) -> None:
        unknown = sorted(set(given) - set(self.params))
        if unknown:
            valid = ", ".join(self.params) or "none"
            raise ValueError(f"unknown parameter(s) {', '.join(unknown)} for integrator "
                             f"{self.name!r}; valid: {valid}")
        for key, default in self.params.items():
            value = given.get(key, default)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"{key} must be a number; got {value!r}") from None
            setattr(self, key, value)
        self._check_params()

    def _check_params(self) -> None:  # noqa: B027 - an optional hook
        """Validate scheme parameters (subclasses raise ValueError naming the field)."""

    # ---------------------------------------------------------------- scheme definition
    def _prepare(self) -> None:  # noqa: B027 - an optional hook
        """Precompute the scheme's matrices (subclasses)."""

    def _initial_velocity(self, v0: Array, a0: Array) -> Array:
        """The scheme's velocity variable at t_0 (CR / KR-alpha use a predictor velocity)."""
        return v0

    def _initial_extra(self, x0: Array, v0: Array, a0: Array, p0: Array,
                       r0: Array) -> list[Array]:
        """Extra state blocks at t_0 (subclasses with ``n_extra > 0``); ``v0`` is the
        scheme's velocity variable."""
        return []

    @abstractmethod
    def _advance(self, x: Array, v: Array, a: Array, p: Array, extra: list[Array],
                 p_next: Array, r: Array, first: bool) -> tuple[Array, Array, Array, list[Array]]:
        """One step of the scheme, written as in its paper.

        Takes the trial state at t_k (``x, v, a``), the load ``p`` at t_k, the extra blocks, the
        load ``p_next`` at t_{k+1} and the force ``r`` measured at t_k; returns the trial
        ``x, v, a`` at t_{k+1} and the new extra blocks.  Must be linear in its inputs.
        """

    def _trial_accel(self, x1: Array, v1: Array, p1: Array, x: Array, r: Array) -> Array:
        """Acceleration at t_{k+1} from equilibrium with the predicted force r + K_exp dx."""
        return self._Minv @ (p1 - self.C @ v1 - self.K @ x1 - r - self.K_exp @ (x1 - x))

    def _build_transition(self, first: bool) -> Array:
        """Evaluate ``_advance`` on unit vectors: the one-step transition matrix."""
        n = self.ndof
        nb = 4 + self.n_extra
        width = (nb + 2) * n
        T = np.empty((nb * n, width))
        eye = np.eye(width)
        for j in range(width):
            blocks = [eye[j, i * n:(i + 1) * n] for i in range(nb + 2)]
            x, v, a, p = blocks[:4]
            extra = blocks[4:nb]
            p_next, r = blocks[nb], blocks[nb + 1]
            x1, v1, a1, extra1 = self._advance(x, v, a, p, list(extra), p_next, r, first)
            T[:, j] = np.concatenate([x1, v1, a1, p_next, *extra1]) if extra1 else \
                np.concatenate([x1, v1, a1, p_next])
        return T

    # ---------------------------------------------------------------- step interface
    def reset(self, x0: ArrayLike | None = None, v0: ArrayLike | None = None,
              p0: ArrayLike | None = None, r0: ArrayLike | None = None) -> None:
        """Set the state at t_0 (zeros by default); a0 follows from equilibrium.

        Parameters
        ----------
        x0, v0 : array_like, optional
            Initial displacement and velocity.
        p0 : array_like, optional
            External load at t_0.
        r0 : array_like, optional
            Restoring force measured at ``x0``.
        """
        n = self.ndof
        x0 = _as_vector(x0, "x0", n)
        v0 = _as_vector(v0, "v0", n)
        p0 = _as_vector(p0, "p0", n)
        r0 = _as_vector(r0, "r0", n)
        a0 = self._Minv @ (p0 - self.C @ v0 - self.K @ x0 - r0)
        vs = self._initial_velocity(v0, a0)
        extra = self._initial_extra(x0, vs, a0, p0, r0)
        s0 = np.concatenate([x0, vs, a0, p0, *extra])
        self._v0 = v0
        self._buf[:] = 0.0
        self._buf[self._sl_s] = s0
        self._s = s0
        self.k = 0

    def step(self, p_next: ArrayLike, r: ArrayLike) -> Array:
        """Advance one step.

        Parameters
        ----------
        p_next : array_like, (ndof,)
            External load at t_{k+1}.
        r : array_like, (ndof,)
            Restoring force measured at t_k (response to the previous target).

        Returns
        -------
        ndarray, (ndof,)
            Target displacement at t_{k+1} (a fresh array, safe to keep).
        """
        buf = self._buf
        try:
            buf[self._sl_p] = p_next
            buf[self._sl_r] = r
        except (ValueError, TypeError):
            self._raise_step_input(p_next, r)
        s = (self._T if self.k else self._T0) @ buf
        buf[self._sl_s] = s
        self._s = s
        self.k += 1
        return s[:self.ndof]

    def _raise_step_input(self, p_next: Any, r: Any) -> None:
        for field, value in (("p_next", p_next), ("r", r)):
            _as_vector(value, field, self.ndof)
        raise ValueError("p_next and r must be numeric vectors with one entry per DOF")

    # ---------------------------------------------------------------- views
    @property
    def x(self) -> Array:
        """Trial displacement at t_k."""
        return self._s[:self.ndof]

    @property
    def v(self) -> Array:
        """Trial velocity at t_k."""
        return self._s[self.ndof:2 * self.ndof]

    @property
    def a(self) -> Array:
        """Trial acceleration at t_k."""
        return self._s[2 * self.ndof:3 * self.ndof]

    @property
    def t(self) -> float:
        """Time of the current trial state (s)."""
        return self.k * self.dt

    @property
    def transition_matrix(self) -> Array:
        """Copy of T with ``s_{k+1} = T [s_k; p_{k+1}; r_k]`` (steady steps, k >= 1)."""
        return self._T.copy()

    def state_space(self) -> tuple[Array, Array, Array, Array]:
        """Discrete state space ``(A, B, C, D)`` of a step.

        ``s_{k+1} = A s_k + B u_k`` and ``x_{k+1} = C s_k + D u_k`` with the input
        ``u_k = [p_{k+1}; r_k]`` and ``x_{k+1}`` the returned target, so that
        ``control.ss(A, B, C, D, dt)`` reproduces ``step`` (exactly from the second step;
        AlphaOS closes its first step by plain equilibrium).
        """
        ns = self._ns
        A = self._T[:, :ns].copy()
        B = self._T[:, ns:].copy()
        return A, B, A[:self.ndof].copy(), B[:self.ndof].copy()

    def __repr__(self) -> str:
        extra = "".join(f", {k}={getattr(self, k):g}" for k in self.params)
        return f"{type(self).__name__}(ndof={self.ndof}, dt={self.dt:g}{extra})"


# --------------------------------------------------------------------------------------------
# explicit schemes
# --------------------------------------------------------------------------------------------
class CentralDifference(Integrator):
    """Central difference method (CDM), two-step displacement form.

    ``M (x_{k+1} - 2x_k + x_{k-1})/dt^2 + C (x_{k+1} - x_{k-1})/(2 dt) + K x_k + r_k = p_k``,
    started with ``x_{-1} = x_0 - dt v_0 + dt^2 a_0 / 2``.  Explicit in displacement (the
    matrix ``M/dt^2 + C/(2dt)`` is constant); the velocity at t_k is central, hence only known
    one step later.  The trial velocity at t_{k+1} is the backward difference
    ``(3x_{k+1} - 4x_k + x_{k-1})/(2dt)``.  On linear systems identical to Newmark explicit.

    References
    ----------
    Newmark (1959); Hilber & Hughes (1978), EESD 6:99-117 (spectral analysis);
    the pseudodynamic-test standard, e.g. Shing & Mahin (1984).
    """

    name = "cdm"
    explicit = True
    order = 2
    reference = "Central difference method; Newmark (1959); Hilber & Hughes (1978) EESD 6:99-117"
    stability = "conditional: omega_max*dt <= 2 (undamped)"
    numerical_damping = "none: omega_bar*dt = 2 arcsin(omega*dt/2), no amplitude decay"
    n_extra = 1  # x_{k-1}

    def _prepare(self) -> None:
        dt, M, C = self.dt, self.M, self.C
        self._G = np.linalg.inv(M / dt**2 + C / (2 * dt))

    def _initial_extra(self, x0, v0, a0, p0, r0):
        return [x0 - self.dt * v0 + 0.5 * self.dt**2 * a0]

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt, M, C, K = self.dt, self.M, self.C, self.K
        x_prev = extra[0]
        x1 = self._G @ (p - r - (K - 2 * M / dt**2) @ x - (M / dt**2 - C / (2 * dt)) @ x_prev)
        v1 = (3 * x1 - 4 * x + x_prev) / (2 * dt)
        a1 = self._trial_accel(x1, v1, p_next, x, r)
        return x1, v1, a1, [x]


class CentralDifferenceRST(Integrator):
    """CDM for real-time substructure testing: leapfrog form with an explicit target velocity.

    Real-time tests need the target *velocity* as well as the displacement (the specimen's
    force depends on it), which the standard CDM does not give explicitly (Wu, Bao, Ou & Tian
    2005; Nakashima, Kato & Takaoka 1992 drive the actuator with CDM in real time).  The
    half-step (leapfrog) form used here, with the velocity in the damping force taken from the
    last explicit estimate:

        v_k      = v_{k-1/2} + dt/2 a_{k-1}                       (explicit velocity at t_k)
        a_k      = M^-1 (p_k - C v_k - K x_k - r_k)
        v_{k+1/2} = v_{k-1/2} + dt a_k
        x_{k+1}  = x_k + dt v_{k+1/2}

    The target velocity sent with ``x_{k+1}`` is ``v_{k+1} = v_{k+1/2} + dt/2 a_k``.  Undamped
    it is exactly CDM; with damping the explicit velocity makes it fully explicit (no matrix
    solve) at the price of a lower stability limit (omega dt = 1.81 at 5 % damping, 1.35 at
    20 %; spectral radius of the amplification matrix).  Note: the papers' own equations
    could not be retrieved while writing this; this is the documented fallback form.

    References
    ----------
    Nakashima, Kato & Takaoka (1992), Development of real-time pseudo dynamic testing,
    EESD 21:79-92; Wu, Bao, Ou & Tian (2005), Stability and accuracy
    analysis of the central difference method for real-time substructure testing,
    EESD 34:705-718.
    """

    name = "cdm-rst"
    explicit = True
    order = 2
    reference = ("Nakashima, Kato & Takaoka (1992) EESD 21:79-92; "
                 "Wu, Bao, Ou & Tian (2005) EESD 34:705-718 (leapfrog form, explicit velocity)")
    stability = "conditional: omega*dt <= 2 undamped; 1.81 at 5 % damping, 1.35 at 20 %"
    numerical_damping = "none undamped (as CDM); damping term explicit"
    n_extra = 1  # a_{k-1} (closed)

    def _initial_extra(self, x0, v0, a0, p0, r0):
        return [a0]

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt = self.dt
        a_prev = extra[0]
        a_k = self._Minv @ (p - self.C @ v - self.K @ x - r)
        v_half = v - 0.5 * dt * a_prev + dt * a_k
        x1 = x + dt * v_half
        v1 = v_half + 0.5 * dt * a_k
        a1 = self._trial_accel(x1, v1, p_next, x, r)
        return x1, v1, a1, [a_k]


class NewmarkExplicit(Integrator):
    """Newmark explicit (beta = 0, gamma = 1/2), the classic pseudodynamic scheme.

        a_k     = (M + dt/2 C)^-1 (p_k - r_k - K x_k - C (v_{k-1} + dt/2 a_{k-1}))
        v_k     = v_{k-1} + dt/2 (a_{k-1} + a_k)
        x_{k+1} = x_k + dt v_k + dt^2/2 a_k

    Explicit in displacement, implicit in velocity through the (constant) ``M + dt/2 C``.
    Algebraically the central difference method on linear systems.

    References
    ----------
    Newmark (1959), J. Eng. Mech. Div. 85(EM3):67-94; Shing & Mahin (1984).
    """

    name = "newmark-explicit"
    explicit = True
    order = 2
    reference = "Newmark (1959) J. Eng. Mech. Div. 85(EM3):67-94, beta = 0, gamma = 1/2"
    stability = "conditional: omega_max*dt <= 2 (undamped)"
    numerical_damping = "none: omega_bar*dt = 2 arcsin(omega*dt/2)"

    def _prepare(self) -> None:
        self._Gm = np.linalg.inv(self.M + 0.5 * self.dt * self.C)

    def _close(self, x, vt, p, r):
        return self._Gm @ (p - r - self.K @ x - self.C @ vt)

    def _positions(self, x, v_k, a_k):
        return x + self.dt * v_k + 0.5 * self.dt**2 * a_k

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        h = 0.5 * self.dt
        vt = v - h * a                       # v_{k-1} + dt/2 a_{k-1}
        a_k = self._close(x, vt, p, r)
        v_k = vt + h * a_k
        x1 = self._positions(x, v_k, a_k)
        vt1 = v_k + h * a_k
        a1 = self._Gm @ (p_next - r - self.K_exp @ (x1 - x) - self.K @ x1 - self.C @ vt1)
        return x1, vt1 + h * a1, a1, []


class Chang(NewmarkExplicit):
    """Chang's explicit unconditionally stable pseudodynamic algorithm.

        x_{k+1} = x_k + B1 dt v_k + B2 dt^2 a_k
        v_{k+1} = v_k + dt/2 (a_k + a_{k+1})
        B1 = D^-1 (M + dt/2 C0),  B2 = D^-1 M / 2,  D = M + dt/2 C0 + dt^2/4 K0

    with the initial ``C0 = C`` and ``K0 = K + K_exp``.  Explicit in displacement, implicit in
    velocity (constant ``M + dt/2 C``).  On linear systems its characteristic equation is the
    constant average acceleration method's.

    References
    ----------
    Chang, S.-Y. (2002), Explicit pseudodynamic algorithm with unconditional stability,
    J. Eng. Mech. 128(9):935-947.
    """

    name = "chang"
    explicit = True
    order = 2
    reference = "Chang (2002) J. Eng. Mech. 128(9):935-947"
    stability = "unconditional for linear and softening systems (K0 >= tangent)"
    numerical_damping = "none on linear systems: omega_bar*dt = 2 arctan(omega*dt/2)"

    def _prepare(self) -> None:
        super()._prepare()
        dt, M, C0 = self.dt, self.M, self.C
        D = M + 0.5 * dt * C0 + 0.25 * dt**2 * (self.K + self.K_exp)
        self._B1 = np.linalg.solve(D, M + 0.5 * dt * C0)
        self._B2 = np.linalg.solve(D, 0.5 * M)

    def _positions(self, x, v_k, a_k):
        return x + self.dt * (self._B1 @ v_k) + self.dt**2 * (self._B2 @ a_k)


def _predictor_accel(it: Integrator, Gc: Array, x1: Array, vt1: Array, p1: Array, x: Array,
                     r: Array) -> Array:
    """Trial acceleration at t_{k+1} when the scheme's velocity is the predictor ``vt1``.

    Solves ``M a + C (vt1 + gamma dt a) + K x1 + r + K_exp (x1 - x) = p1`` with
    ``Gc = (M + gamma dt C)^-1``: the true acceleration estimate (second order), as opposed to
    the algorithmic acceleration of CR / KR-alpha.
    """
    return Gc @ (p1 - it.C @ vt1 - it.K @ x1 - r - it.K_exp @ (x1 - x))


class ChenRicles(Integrator):
    """CR integration algorithm (Chen & Ricles), explicit in displacement and velocity.

        v_{k+1} = v_k + dt A1 a_k
        x_{k+1} = x_k + dt v_k + dt^2 A2 a_k
        M a_{k+1} = p_{k+1} - C v_{k+1} - K x_{k+1} - r_{k+1}
        A1 = A2 = (4M + 2 dt C0 + dt^2 K0)^-1 4M

    with the initial ``C0 = C``, ``K0 = K + K_exp``.  Designed with discrete control theory to
    place the poles of the constant average acceleration method.

    Start-up and reported velocity (found by this project's convergence tests): the
    algorithm's ``v_k`` behaves as the Newmark predictor ``v(t_k) - dt/2 a(t_k)``.  Started
    with the true ``v_0`` and a nonzero ``a_0`` the response carries a global O(dt) error (the
    order-2 claim rests on the characteristic equation, which is unaffected), and unresolved
    modes overshoot by about ``omega dt / 2`` in a free vibration.  rths starts it with
    ``v_0 - dt/2 A1 a_0``: second order, and no overshoot at any ``omega dt`` (``A1`` filters
    the correction out of unresolved modes).  From rest (``a_0 = 0``, the RTHS case) this is
    the published start.  The trial velocity reported is ``v_k + dt/2 a_k``, with ``a_k``
    from equilibrium with it (not the algorithmic acceleration); both second order.

    References
    ----------
    Chen, C. & Ricles, J. M. (2008), Development of direct integration algorithms for
    structural dynamics using discrete control theory, J. Eng. Mech. 134(8):676-683.
    """

    name = "cr"
    explicit = True
    order = 2
    reference = "Chen & Ricles (2008) J. Eng. Mech. 134(8):676-683"
    stability = "unconditional for linear and softening systems"
    numerical_damping = "none on linear systems: omega_bar*dt = 2 arctan(omega*dt/2)"

    def _prepare(self) -> None:
        dt, M = self.dt, self.M
        D = 4 * M + 2 * dt * self.C + dt**2 * (self.K + self.K_exp)
        self._A = np.linalg.solve(D, 4 * M)
        self._Gc = np.linalg.inv(M + 0.5 * dt * self.C)
        self._gamma = 0.5

    def _initial_velocity(self, v0, a0):
        return v0 - self._gamma * self.dt * (self._A @ a0)

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt = self.dt
        a_k = self._Minv @ (p - self.C @ v - self.K @ x - r)
        Aa = self._A @ a_k
        x1 = x + dt * v + dt**2 * Aa
        v1 = v + dt * Aa
        a1 = _predictor_accel(self, self._Gc, x1, v1, p_next, x, r)
        return x1, v1, a1, []

    @property
    def v(self) -> Array:
        """Trial velocity: the algorithm's (predictor-like) velocity plus gamma dt a."""
        if self.k == 0:
            return self._v0.copy()
        n = self.ndof
        return self._s[n:2 * n] + (self._gamma * self.dt) * self._s[2 * n:3 * n]


# --------------------------------------------------------------------------------------------
# Newmark / HHT family (implicit, operator splitting on r)
# --------------------------------------------------------------------------------------------
class HHTAlpha(Integrator):
    """HHT-alpha (Hilber, Hughes & Taylor), implicit, with the measured force split.

        M a_{k+1} + (1+alpha)(C v_{k+1} + K x_{k+1} + r_{k+1})
                  - alpha (C v_k + K x_k + r_k) = (1+alpha) p_{k+1} - alpha p_k
        x_{k+1} = x_k + dt v_k + dt^2 ((1/2 - beta) a_k + beta a_{k+1})
        v_{k+1} = v_k + dt ((1 - gamma) a_k + gamma a_{k+1})
        beta = (1 - alpha)^2 / 4,  gamma = (1 - 2 alpha) / 2,  alpha in [-1/3, 0]

    with ``r_{k+1} ~ r_k + K_exp (x_{k+1} - x_k)``.  ``alpha = 0`` is the constant average
    acceleration method.  Implicit in displacement; one constant matrix solve per step.

    References
    ----------
    Hilber, Hughes & Taylor (1977), Improved numerical dissipation for time integration
    algorithms in structural dynamics, EESD 5:283-292.
    """

    name = "hht-alpha"
    explicit = False
    order = 2
    reference = "Hilber, Hughes & Taylor (1977) EESD 5:283-292"
    stability = "unconditional (linear) for alpha in [-1/3, 0]"
    numerical_damping = "high-frequency dissipation; rho_inf = (1 + alpha)/(1 - alpha)"
    params = {"alpha": -0.05}

    def _check_params(self) -> None:
        _check_range("alpha", self.alpha, -1.0 / 3.0, 0.0)
        self.beta = 0.25 * (1.0 - self.alpha) ** 2
        self.gamma = 0.5 - self.alpha

    def _prepare(self) -> None:
        dt, al, be, ga = self.dt, self.alpha, self.beta, self.gamma
        Meff = self.M + (1 + al) * (ga * dt * self.C + be * dt**2 * (self.K + self.K_exp))
        self._Meff_inv = np.linalg.inv(Meff)

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt, al, be, ga = self.dt, self.alpha, self.beta, self.gamma
        C, K = self.C, self.K
        xt = x + dt * v + dt**2 * (0.5 - be) * a
        vt = v + dt * (1 - ga) * a
        rhs = ((1 + al) * p_next - al * p
               - (1 + al) * (C @ vt + K @ xt + r + self.K_exp @ (xt - x))
               + al * (C @ v + K @ x + r))
        a1 = self._Meff_inv @ rhs
        return xt + be * dt**2 * a1, vt + ga * dt * a1, a1, []


class Newmark(HHTAlpha):
    """Newmark-beta method, general ``beta`` and ``gamma``, with the measured force split.

        M a_{k+1} + C v_{k+1} + K x_{k+1} + r_{k+1} = p_{k+1},
        r_{k+1} ~ r_k + K_exp (x_{k+1} - x_k)
        x_{k+1} = x_k + dt v_k + dt^2 ((1/2 - beta) a_k + beta a_{k+1})
        v_{k+1} = v_k + dt ((1 - gamma) a_k + gamma a_{k+1})

    Implicit in displacement for ``beta > 0``.  Second order only for ``gamma = 1/2``.
    Unconditionally stable for ``2 beta >= gamma >= 1/2``; otherwise stable for
    ``omega dt <= 1/sqrt(gamma/2 - beta)``.  ``gamma > 1/2`` adds numerical damping.

    References
    ----------
    Newmark, N. M. (1959), A method of computation for structural dynamics,
    J. Eng. Mech. Div. 85(EM3):67-94.
    """

    name = "newmark"
    explicit = False
    order = 2
    reference = "Newmark (1959) J. Eng. Mech. Div. 85(EM3):67-94"
    stability = ("unconditional for 2 beta >= gamma >= 1/2; else omega*dt <= "
                 "1/sqrt(gamma/2 - beta)")
    numerical_damping = "none for gamma = 1/2; dissipative for gamma > 1/2 (first order)"
    params = {"beta": 0.25, "gamma": 0.5}

    def _check_params(self) -> None:
        _check_range("beta", self.beta, 0.0, 1.0)
        _check_range("gamma", self.gamma, 0.5, 1.5)
        self.alpha = 0.0
        self.explicit = self.beta == 0.0  # type: ignore[misc]
        self.order = 2 if self.gamma == 0.5 else 1  # type: ignore[misc]

    def __repr__(self) -> str:
        return (f"Newmark(ndof={self.ndof}, dt={self.dt:g}, beta={self.beta:g}, "
                f"gamma={self.gamma:g})")


class ConstantAverageAcceleration(Newmark):
    """Constant average acceleration method (CAAM): Newmark with beta = 1/4, gamma = 1/2.

    Implicit in displacement, unconditionally stable, no numerical damping,
    ``omega_bar dt = 2 arctan(omega dt / 2)``.  The measured force is split as in
    :class:`Newmark`.

    References
    ----------
    Newmark (1959), J. Eng. Mech. Div. 85(EM3):67-94; Hilber & Hughes (1978).
    """

    name = "caam"
    explicit = False
    order = 2
    reference = "Newmark (1959) trapezoidal rule beta = 1/4, gamma = 1/2"
    stability = "unconditional"
    numerical_damping = "none: omega_bar*dt = 2 arctan(omega*dt/2)"
    params = {}

    def _check_params(self) -> None:
        self.beta, self.gamma, self.alpha = 0.25, 0.5, 0.0

    def __repr__(self) -> str:
        return f"ConstantAverageAcceleration(ndof={self.ndof}, dt={self.dt:g})"


class AlphaOS(Integrator):
    """alpha-OS: HHT-alpha with operator splitting (predictor-corrector, explicit target).

    Predictor (the displacement sent to the actuator, explicit):
        x~_{k+1} = x_k + dt v_k + dt^2 (1/2 - beta) a_k,   v~_{k+1} = v_k + dt (1 - gamma) a_k
    after which r~_{k+1} is measured at x~_{k+1}; corrector (one constant solve):
        [M + (1+alpha)(gamma dt C + beta dt^2 K_I)] a_{k+1} = (1+alpha) p_{k+1} - alpha p_k
            - (1+alpha)(C v~_{k+1} + K x~_{k+1} + r~_{k+1}) + alpha (C v_k + R_k)
        x_{k+1} = x~_{k+1} + beta dt^2 a_{k+1},   v_{k+1} = v~_{k+1} + gamma dt a_{k+1}
    with ``K_I = K + K_exp`` and the corrected total restoring force
    ``R_k = K x_k + r~_k + K_exp (x_k - x~_k)``; ``beta, gamma`` as in HHT.  The returned
    target and the trial ``x`` are the predictor ``x~_{k+1}``; the trial velocity is
    ``v~_{k+1} + gamma dt a_{k+1}`` with the corrector's acceleration estimated from the force
    predicted at the target (``a``); ``r`` passed to ``step`` is the force measured at the last
    returned target.  On linear numerical systems identical to HHT-alpha.
    This is the OpenFresco / UI-SimCor baseline.  The predictor carries
    ``dt^2 (1/2 - beta) a_k``: a structure started displaced in a mode it cannot resolve
    (``omega dt >> 1``) gets a first target of order ``(omega dt)^2`` times that displacement;
    start from rest or from static equilibrium.

    References
    ----------
    Nakashima, Ishii, Kamagata, Tsutsumi & Ando (1990), Feasibility of pseudo dynamic test
    using substructuring techniques, Proc. 4th U.S. NCEE; Combescure & Pegon (1997),
    alpha-Operator splitting time integration technique for pseudodynamic testing, Soil Dyn.
    Earthq. Eng. 16:427-443.
    """

    name = "alpha-os"
    explicit = True
    order = 2
    reference = ("Nakashima et al. (1990) Proc. 4th U.S. NCEE; Combescure & Pegon (1997) "
                 "Soil Dyn. Earthq. Eng. 16:427-443")
    stability = "unconditional for linear and softening experimental substructures (K_I >= K_t)"
    numerical_damping = "as HHT: rho_inf = (1 + alpha)/(1 - alpha)"
    params = {"alpha": -0.05}
    n_extra = 1  # h_{k-1} = alpha (C v_{k-1} + R_{k-1} - p_{k-1})
    special_first = True

    # alpha's range, beta, gamma and the corrector's effective mass are HHT-alpha's
    _check_params = HHTAlpha._check_params
    _prepare = HHTAlpha._prepare

    def _initial_extra(self, x0, v0, a0, p0, r0):
        return [self.alpha * (self.C @ v0 + self.K @ x0 + r0 - p0)]

    def _correct(self, xt, vt, p, h_prev, r):
        rhs = (1 + self.alpha) * (p - self.C @ vt - self.K @ xt - r) + h_prev
        return self._Meff_inv @ rhs

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt, be, ga = self.dt, self.beta, self.gamma
        h_prev = extra[0]
        if first:  # the state at t_0 is exact: plain equilibrium
            a_k = self._Minv @ (p - self.C @ v - self.K @ x - r)
            x_k, v_k = x, v
        else:
            vt = v - ga * dt * a  # the trial velocity carries gamma dt a_est; take it back out
            a_k = self._correct(x, vt, p, h_prev, r)
            x_k, v_k = x + be * dt**2 * a_k, vt + ga * dt * a_k
        R_k = self.K @ x_k + r + self.K_exp @ (x_k - x)
        h_k = self.alpha * (self.C @ v_k + R_k - p)
        x1 = x_k + dt * v_k + dt**2 * (0.5 - be) * a_k
        v1 = v_k + dt * (1 - ga) * a_k
        # trial acceleration: the corrector with the force predicted at x1
        a1 = self._correct(x1, v1, p_next, h_k, r + self.K_exp @ (x1 - x))
        return x1, v1 + ga * dt * a1, a1, [h_k]


class KRAlpha(Integrator):
    """KR-alpha: explicit, unconditionally stable, with controllable numerical dissipation.

        M ((I - A3) a_{k+1} + A3 a_k) + C v_{k+1-af} + K x_{k+1-af} + r_{k+1-af} = p_{k+1-af}
        x_{k+1} = x_k + dt v_k + dt^2 A2 a_k,   v_{k+1} = v_k + dt A1 a_k
        A1 = D^-1 M,  A2 = (1/2 + gamma) A1,  A3 = D^-1 (am M + af (gamma dt C + beta dt^2 K0))
        D = M + gamma dt C + beta dt^2 K0,  ( )_{k+1-af} = (1 - af)( )_{k+1} + af ( )_k
        am = (2 rho_inf - 1)/(rho_inf + 1),  af = rho_inf/(rho_inf + 1),
        gamma = 1/2 - am + af,  beta = (1 - am + af)^2 / 4

    with ``C0 = C``, ``K0 = K + K_exp``.  Explicit in displacement and velocity; the
    measured ``r_{k+1}`` closes equilibrium at the start of the next step.

    Start-up and reported velocity: as for CR (see :class:`ChenRicles`), the algorithm's
    ``v_k`` behaves as the Newmark predictor ``v(t_k) - gamma dt a(t_k)``; rths starts it with
    ``v_0 - gamma dt A1 a_0`` (second order, no high-frequency overshoot; the published start
    when ``a_0 = 0``) and reports ``v_k + gamma dt a_k`` with ``a_k`` from equilibrium with it.

    References
    ----------
    Kolay, C. & Ricles, J. M. (2014), Development of a family of unconditionally stable
    explicit direct integration algorithms with controllable numerical energy dissipation,
    EESD 43:1361-1380.
    """

    name = "kr-alpha"
    explicit = True
    order = 2
    reference = "Kolay & Ricles (2014) EESD 43:1361-1380"
    stability = "unconditional for linear and softening systems"
    numerical_damping = "controllable: spectral radius at infinity = rho_inf"
    params = {"rho_inf": 1.0}
    n_extra = 1  # g_k = af (p_k - C v_k - K x_k - r_k) - M A3 a_k (the t_k part of the balance)

    def _check_params(self) -> None:
        rho = _check_range("rho_inf", self.rho_inf, 0.0, 1.0)
        self.alpha_m = (2 * rho - 1) / (rho + 1)
        self.alpha_f = rho / (rho + 1)
        self.gamma = 0.5 - self.alpha_m + self.alpha_f
        self.beta = 0.25 * (1 - self.alpha_m + self.alpha_f) ** 2

    def _prepare(self) -> None:
        dt, M, C = self.dt, self.M, self.C
        sk = self.gamma * dt * C + self.beta * dt**2 * (self.K + self.K_exp)
        D = M + sk
        self._A1 = self._A = np.linalg.solve(D, M)
        self._A2 = (0.5 + self.gamma) * self._A1
        self._A3 = np.linalg.solve(D, self.alpha_m * M + self.alpha_f * sk)
        self._Mhat_inv = np.linalg.inv(M @ (np.eye(self.ndof) - self._A3))
        self._MA3 = M @ self._A3
        self._Gc = np.linalg.inv(M + self.gamma * dt * C)
        self._gamma = self.gamma

    _initial_velocity = ChenRicles._initial_velocity
    v = ChenRicles.v

    def _old_part(self, x, v, a, p, r):
        """The t_k terms of the balance at t_{k+1-af}."""
        return self.alpha_f * (p - self.C @ v - self.K @ x - r) - self._MA3 @ a

    def _initial_extra(self, x0, v0, a0, p0, r0):
        return [self._old_part(x0, v0, a0, p0, r0)]

    def _close(self, x, v, p, r, g_prev):
        w = 1.0 - self.alpha_f
        return self._Mhat_inv @ (w * (p - self.C @ v - self.K @ x - r) + g_prev)

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt = self.dt
        a_k = self._close(x, v, p, r, extra[0])
        g_k = self._old_part(x, v, a_k, p, r)
        x1 = x + dt * v + dt**2 * (self._A2 @ a_k)
        v1 = v + dt * (self._A1 @ a_k)
        a1 = _predictor_accel(self, self._Gc, x1, v1, p_next, x, r)
        return x1, v1, a1, [g_k]


# --------------------------------------------------------------------------------------------
# first-order form
# --------------------------------------------------------------------------------------------
class _FirstOrder(Integrator):
    """Schemes on ``z = [x; v]``, ``z' = A z + b(t)``, ``A = [[0, I], [-M^-1 K_t, -M^-1 C]]``.

    ``K_t = K + K_exp`` and ``b(t) = [0; M^-1 (p(t) - r_k + K_exp x_k)]``: the measured force
    is held over the step, corrected by ``K_exp`` (operator splitting).
    """

    explicit = False

    def _prepare(self) -> None:
        n = self.ndof
        Z, I = np.zeros((n, n)), np.eye(n)
        self._A = np.block([[Z, I], [-self._Minv @ (self.K + self.K_exp), -self._Minv @ self.C]])

    def _b(self, p_t: Array, x: Array, r: Array) -> Array:
        return np.concatenate([np.zeros(self.ndof), self._Minv @ (p_t - r + self.K_exp @ x)])

    def _finish(self, z1, x, p_next, r):
        n = self.ndof
        x1, v1 = z1[:n], z1[n:]
        return x1, v1, self._trial_accel(x1, v1, p_next, x, r), []


class RungeKutta4(_FirstOrder):
    """Classic fourth-order Runge-Kutta on the first-order form.

    Stages at t_k, t_k + dt/2 (twice) and t_{k+1}; the load is interpolated linearly between
    p_k and p_{k+1}; the measured force is held (``r_k + K_exp (x - x_k)``).  Implicit in the
    sense of the splitting (cannot use ``r_{k+1}``).  Fourth order for free vibration and for
    loads linear within a step; a sampled curved load, interpolated linearly, limits the forced
    response to second order.  This is the benchmark package's integrator (fixed-step RK4).

    References
    ----------
    Kutta (1901); Butcher, Numerical Methods for Ordinary Differential Equations (2016), 23;
    Silva et al. (2020), MSSP 134:106331 (benchmark: RK4 at 4096 Hz).
    """

    name = "rk4"
    order = 4
    reference = "Kutta (1901); Silva et al. (2020) MSSP 134:106331 (benchmark RK4 at 4096 Hz)"
    stability = "conditional: |R(lambda dt)| <= 1, omega*dt <= 2 sqrt(2) on the imaginary axis"
    numerical_damping = "small: |R(i Omega)|^2 = 1 - Omega^6/72 + Omega^8/576"

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt, A = self.dt, self._A
        z = np.concatenate([x, v])
        b0, bh, b1 = (self._b(q, x, r) for q in (p, 0.5 * (p + p_next), p_next))
        k1 = A @ z + b0
        k2 = A @ (z + 0.5 * dt * k1) + bh
        k3 = A @ (z + 0.5 * dt * k2) + bh
        k4 = A @ (z + dt * k3) + b1
        z1 = z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return self._finish(z1, x, p_next, r)


class Tustin(_FirstOrder):
    """Tustin (bilinear) discrete state space of the first-order form.

        z_{k+1} = (I - dt/2 A)^-1 [(I + dt/2 A) z_k + dt/2 (b_k + b_{k+1})]

    the trapezoidal rule, i.e. the bilinear map ``s = (2/dt)(z - 1)/(z + 1)``.  On linear
    systems its displacements are those of the constant average acceleration method.

    References
    ----------
    Tustin, A. (1947), J. IEE 94(IIA):130-146; Franklin, Powell & Workman, Digital Control of
    Dynamic Systems (1998), 6.3.
    """

    name = "tustin"
    order = 2
    reference = "Tustin (1947) J. IEE 94(IIA):130-146 (bilinear transform)"
    stability = "unconditional (A-stable)"
    numerical_damping = "none: omega_bar*dt = 2 arctan(omega*dt/2)"

    def _prepare(self) -> None:
        super()._prepare()
        h = 0.5 * self.dt
        I = np.eye(2 * self.ndof)
        self._L = np.linalg.inv(I - h * self._A)
        self._R = I + h * self._A

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        z = np.concatenate([x, v])
        b = self._b(p, x, r) + self._b(p_next, x, r)
        z1 = self._L @ (self._R @ z + 0.5 * self.dt * b)
        return self._finish(z1, x, p_next, r)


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
