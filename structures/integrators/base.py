"""The integrator base class and its input checks (the step interface every scheme implements)."""

from __future__ import annotations

import textwrap
from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rths.structures.validation import check_square

Array = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# input checking
# --------------------------------------------------------------------------------------------
def as_square(value: ArrayLike, field: str, n: int | None = None) -> Array:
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


def as_vector(value: ArrayLike | None, field: str, n: int) -> Array:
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


def check_range(field: str, value: float, lo: float, hi: float) -> float:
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
                f"displacement; order {cls.order}; stability: ``{cls.stability}``; numerical "
                f"damping: ``{cls.numerical_damping}``.")
        body = textwrap.fill(text, width=96, initial_indent="    ", subsequent_indent="    ")
        notes = f"    Notes\n    -----\n{body}\n\n"
        marker = "    References\n    ----------"
        doc = cls.__doc__
        cls.__doc__ = doc.replace(marker, notes + marker, 1) if marker in doc else doc + notes

    def __init__(self, M: ArrayLike, C: ArrayLike, K: ArrayLike, dt: float, *,
                 K_exp: ArrayLike | None = None, **params: float) -> None:
        self.M = as_square(M, "M")
        n = self.M.shape[0]
        self.C = as_square(C, "C", n)
        self.K = as_square(K, "K", n)
        self.K_exp = np.zeros((n, n)) if K_exp is None else as_square(K_exp, "K_exp", n)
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
        x0 = as_vector(x0, "x0", n)
        v0 = as_vector(v0, "v0", n)
        p0 = as_vector(p0, "p0", n)
        r0 = as_vector(r0, "r0", n)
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
            as_vector(value, field, self.ndof)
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




def predictor_acceleration(it: Integrator, Gc: Array, x1: Array, vt1: Array, p1: Array, x: Array,
                     r: Array) -> Array:
    """Trial acceleration at t_{k+1} when the scheme's velocity is the predictor ``vt1``.

    Solves ``M a + C (vt1 + gamma dt a) + K x1 + r + K_exp (x1 - x) = p1`` with
    ``Gc = (M + gamma dt C)^-1``: the true acceleration estimate (second order), as opposed to
    the algorithmic acceleration of CR / KR-alpha.
    """
    return Gc @ (p1 - it.C @ vt1 - it.K @ x1 - r - it.K_exp @ (x1 - x))
