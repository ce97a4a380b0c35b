"""The critical delay of a partition with several interfaces (several labs, one numerical model).

With ``N`` interfaces (one actuator per lab), the interface loop is, in the Laplace domain,

    x_d = -G(s) f_m,     f_m = diag(F_i(s) e^{-s tau_i}) x_d,

where ``G = Gamma^T (M s^2 + C s + K)^{-1} Gamma`` is the ``N x N`` receptance of the numerical
substructure at the interfaces (the coupling between the labs goes through its off-diagonal
terms), ``F_i`` what lab ``i`` returns per metre of target (its identified plant under its own
controller, :mod:`rths.analysis.stability`) and ``tau_i`` the round trip of the link to it.  The
characteristic equation is ``det(I + G F E) = 0`` with ``F = diag(F_i)``, ``E = diag(e^{-s
tau_i})``: a delay at *any* interface feeds back through the whole structure, so the critical
delay of each link depends on every interface and every lab's model.

Stability at given delays follows from the generalised Nyquist criterion (MacFarlane & Postlethwaite
1977): ``G`` and ``F`` are stable and a delay adds no pole, so the closed loop is stable iff the
curve ``det(I + G F E)(j w)`` does not wind around the origin.  Along a *direction* of delays
``tau = rho d`` (the links' measured round trips, one link alone, or all alike) the critical
scale ``rho*`` is the smallest at which a root reaches the imaginary axis: the winding is
evaluated on a scan of ``rho`` fine enough that no crossing is stepped over (the phase a step
adds at the highest crossover stays below 0.1 rad), then bisected to machine-level precision.
With one interface this is the delay margin of :func:`rths.analysis.stability.partition_margin`
(tested to agree), and with all delays alike ``det(I + L e^{-s tau})`` is the product over the
eigenvalues ``1 + lambda_i(L) e^{-s tau}`` (the characteristic loci), whose crossings the scan finds.

If the largest singular value of ``G F`` is below one at every frequency the loop is stable for
every delay in every direction (small gain: ``E`` is unitary on the imaginary axis).

References
----------
.. [1] A. G. J. MacFarlane and I. Postlethwaite, "The generalized Nyquist stability criterion and
   multivariable root loci", Int. J. Control 25(1), 81-127, 1977.
.. [2] J. Chen, G. Gu and C. N. Nett, "A new method for computing delay margins for stability of
   linear delay systems", Syst. Control Lett. 26(2), 107-117, 1995 (delay margins of multi-delay
   loops, scanned along directions of the delays).
.. [3] M. Horiuchi, M. Inoue, T. Konno and Y. Namita, "Real-time hybrid experimental system with
   actuator delay compensation", Earthquake Eng. Struct. Dyn. 28(10), 1121-1141, 1999.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from rths.analysis.stability import DelayMargin, LabModel

__all__ = ["interface_receptance_matrix", "coupled_loop", "coupled_margin", "CoupledMargins", "coupled_margins"]

#: the longest delay a scan looks at (s): beyond it the partition is called stable for the direction
MAX_DELAY_S = 0.5


def interface_receptance_matrix(structure, gamma):
    """``G(s) = Gamma^T (M s^2 + C s + K)^{-1} Gamma`` (``N x N``), vectorised over ``s``."""
    gamma = np.asarray(gamma, dtype=float)
    if gamma.ndim == 1:
        gamma = gamma[:, None]
    M, C, K = (np.asarray(a, dtype=float) for a in (structure.M, structure.C, structure.K))

    def G(s):
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        Z = s[:, None, None] ** 2 * M + s[:, None, None] * C + K
        return gamma.T @ np.linalg.solve(Z, np.broadcast_to(gamma, (s.size,) + gamma.shape))

    return G


def coupled_loop(structure, gamma, labs: Sequence[LabModel], inherent_s: Sequence[float] | None = None):
    """The loop ``L(s) = G(s) diag(F_i(s) e^{-s h_i})`` (``N x N`` per ``s``) without the links'
    delays; ``h_i`` is the delay the sampled implementation adds at interface ``i``."""
    G = interface_receptance_matrix(structure, gamma)
    labs = list(labs)
    h = np.zeros(len(labs)) if inherent_s is None else np.asarray(inherent_s, dtype=float)

    def L(s):
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        F = np.stack([lab.response(s) * np.exp(-s * h[i]) for i, lab in enumerate(labs)], axis=-1)
        return G(s) * F[:, None, :]

    return L


def _winding(values: np.ndarray) -> int:
    """Encirclements of the origin by ``values`` over ``w >= 0`` and its mirror image."""
    ph = np.unwrap(np.angle(values))
    return int(round((ph[-1] - ph[0]) / np.pi))


def coupled_margin(structure, gamma, labs: Sequence[LabModel], *, direction: Sequence[float] | np.ndarray | None = None,
                   dt: float | None = None, w_range: tuple[float, float] | None = None, points: int = 60000,
                   name: str = "", method: str = "auto") -> DelayMargin:
    """The critical link delay of a partition with several interfaces, along a direction.

    Parameters
    ----------
    structure : LinearStructure
        The numerical substructure (``M``, ``C``, ``K``).
    gamma : (ndof, N) array
        The interfaces' actuator map, one column per lab.
    labs : sequence of LabModel
        What each lab returns per metre of target, in the columns' order.
    direction : sequence of float, optional
        Relative round trips of the links, ``tau_i = rho d_i`` (default: all alike).  The
        result's ``tau_s`` is ``rho* max(d)``: the critical round trip of the longest link with
        the others in proportion (one link alone: a unit vector).
    dt : float, optional
        The loop's period: each interface then carries the delay its sampled implementation
        adds (:meth:`LabModel.sampling_delay`), reported as ``inherent_s``.
    w_range : (float, float), optional
        Frequencies (rad/s); default ``1e-2`` to just below the Nyquist frequency (sampled labs)
        or ``1e5``.
    points : int
        Frequency grid points (logarithmic).
    method : {"auto", "scan"}
        ``auto`` solves the crossings exactly where the direction allows it (one interface: the
        scalar delay margin; every link alike: the characteristic loci, the eigenvalues of ``L``;
        one link alone: the scalar loop that link sees with the other labs attached) and scans
        ``rho`` otherwise; ``scan`` always scans (the tests compare the two).

    Returns
    -------
    DelayMargin
        ``tau_s`` the critical round trip (inherent delay included; ``link_delay_s`` is what a
        link may add), ``inf`` if no delay in this direction up to :data:`MAX_DELAY_S`
        destabilises it, ``-inf`` if the loop is unstable without any link; ``omega_rad_s`` the
        crossing frequency.
    """
    labs = list(labs)
    n = len(labs)
    d = np.ones(n) if direction is None else np.asarray(direction, dtype=float)
    if d.shape != (n,) or not np.all(np.isfinite(d)) or np.any(d < 0) or not d.max() > 0:
        raise ValueError(f"direction: give {n} non-negative relative delays, not all zero; got {direction!r}")
    d = d / d.max()
    if w_range is None:
        w_range = (1e-2, 0.999 * math.pi / dt) if (dt is not None and any(lab.sampled for lab in labs)) else (1e-2, 1e5)
    inherent = [0.0 if dt is None else lab.sampling_delay(dt) for lab in labs]
    h0 = max(inherent)
    w = np.geomspace(*w_range, int(points))
    L = coupled_loop(structure, gamma, labs, inherent)(1j * w)
    if not np.all(np.isfinite(L)):
        raise ValueError("the loop response is not finite on the frequency grid (a pole on the imaginary axis?)")
    label = name or ("one interface" if n == 1 else f"{n} interfaces")
    loop = coupled_loop(structure, gamma, labs, inherent)

    def det(rho: float, ww=w, LL=L) -> np.ndarray:
        return _det(LL * np.exp(-1j * ww[:, None] * rho * d[None, :])[:, None, :])

    if _winding(det(0.0)) != 0:   # unstable without any link
        return DelayMargin(-math.inf, None, False, (), h0, label)
    if np.max(np.linalg.svd(L, compute_uv=False)) < 1.0:   # small gain: stable at every delay
        return DelayMargin(math.inf, None, True, (), h0, label)
    if method == "auto":
        exact = _exact(structure, gamma, labs, d, inherent, w, label)
        if exact is not None:
            return exact
    elif method != "scan":
        raise ValueError(f"method must be 'auto' or 'scan', got {method!r}")
    # crossovers: where the loop's gain reaches one (the fastest sets the scan's step)
    sv = np.linalg.svd(L, compute_uv=False)[:, 0]
    fast = float(w[sv >= 1.0].max())
    step = 0.2 / fast
    lo, rho = 0.0, step
    while rho <= MAX_DELAY_S:
        if _winding(det(rho)) != 0:
            break
        lo, rho = rho, rho + step
    else:
        return DelayMargin(math.inf, None, True, (), h0, label)
    hi = rho
    for _ in range(60):   # bisect to the first crossing
        mid = 0.5 * (lo + hi)
        if _winding(det(mid)) != 0:
            hi = mid
        else:
            lo = mid
        if hi - lo <= 1e-12 * hi:
            break
    rho = 0.5 * (lo + hi)
    wc = float(w[np.argmin(np.abs(det(rho)))])
    rho, wc = _polish(loop, d, rho, wc)
    return DelayMargin(rho + h0, wc, True, (), h0, label)


def _exact(structure, gamma, labs, d, inherent, w, label) -> DelayMargin | None:
    """The crossing solved exactly where the direction allows it; None where it does not."""
    from rths.analysis.stability import critical_delay

    n = len(labs)
    lo, hi = float(w[0]), float(w[-1])
    if n == 1 or np.count_nonzero(d) == 1:   # one link delayed: the scalar loop it sees
        i = int(np.flatnonzero(d)[0])
        L = coupled_loop(structure, gamma, labs, inherent)
        if n > 1:   # the other labs attached: their loop must be stable on its own
            others = np.ones(n)
            others[i] = 0.0
            if _winding(_det(L(1j * w) * others[None, None, :])) != 0:
                return None

        def loop(s, i=i):
            A = L(s)
            own = A[:, :, i].copy()      # G[:, i] F_i
            A[:, :, i] = 0.0             # I + G F_others
            eye = np.eye(n)[None]
            return np.linalg.solve(eye + A, own[..., None])[:, i, 0] * np.exp(s * inherent[i])

        m = critical_delay(loop, w_range=(lo, hi), points=w.size, inherent_s=inherent[i], name=label)
        return m if m.stable_at_zero else None
    if np.all(d == 1.0) and len(set(inherent)) == 1:   # every link alike: the characteristic loci
        return _loci_margin(coupled_loop(structure, gamma, labs), w, inherent[0], label)
    return None


def _loci_margin(loop, w: np.ndarray, inherent: float, label: str) -> DelayMargin:
    """``det(I + L e^{-s tau}) = prod (1 + lambda_i e^{-s tau})``: each characteristic locus
    crosses like a scalar loop, at ``|lambda| = 1`` (sorted magnitudes are continuous in ``w``)."""
    from scipy import optimize

    def mags(ww):
        return np.sort(np.abs(np.linalg.eigvals(loop(np.atleast_1d(1j * ww)))), axis=-1)

    grid = mags(w) - 1.0
    best = (math.inf, None)
    crossings = []
    for j in range(grid.shape[1]):
        g = grid[:, j]
        for k in np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0):
            wc = optimize.brentq(lambda x, j=j: mags(x)[0, j] - 1.0, w[k], w[k + 1], xtol=1e-14 * w[k],
                                 rtol=4 * np.finfo(float).eps)
            lam = np.linalg.eigvals(loop(np.array([1j * wc])))[0]
            lam = lam[np.argmin(np.abs(np.abs(lam) - 1.0))]
            phase = float(np.angle(lam))
            tau = ((phase + np.pi) % (2 * np.pi)) / wc
            crossings.append((wc, (phase + 2 * np.pi) % (2 * np.pi) - np.pi, tau))
            best = min(best, (tau, wc))
    return DelayMargin(best[0], best[1], True, tuple(crossings), inherent, label)


def _det(A: np.ndarray) -> np.ndarray:
    """``det(I + A)`` of a stack of square matrices (closed form for one and two interfaces)."""
    n = A.shape[-1]
    if n == 1:
        return 1.0 + A[:, 0, 0]
    if n == 2:
        return (1.0 + A[:, 0, 0]) * (1.0 + A[:, 1, 1]) - A[:, 0, 1] * A[:, 1, 0]
    return np.linalg.det(np.eye(n) + A)


def _polish(loop, d: np.ndarray, rho: float, wc: float) -> tuple[float, float]:
    """The crossing ``det(I + L E)(j w) = 0`` solved for ``(w, rho)`` from the scan's estimate
    (Newton's method on the two real equations); the estimate itself if it does not converge
    close by."""
    from scipy import optimize

    def f(z):
        ww, rr = z
        value = _det(loop(np.array([1j * ww])) * np.exp(-1j * ww * rr * d)[None, None, :])[0]
        return [value.real, value.imag]

    sol, info, ok, _ = optimize.fsolve(f, [wc, rho], full_output=True, xtol=1e-13)
    if ok == 1 and abs(sol[1] - rho) < 1e-3 * rho + 1e-9 and abs(sol[0] - wc) < 0.01 * wc:
        return float(sol[1]), float(sol[0])
    return rho, wc


@dataclass(frozen=True)
class CoupledMargins:
    """The pre-test check's view of a multi-interface partition.

    Attributes
    ----------
    names : tuple of str
        The interfaces (labs), in order.
    uniform : DelayMargin
        Every link delayed alike.
    alone : dict
        ``{name: DelayMargin}``: that link delayed, the others at no added delay.
    measured : DelayMargin or None
        Along the links' measured round trips (``tau_s`` the longest link's critical round trip
        with the others in proportion); None before the links are measured.
    """

    names: tuple
    uniform: DelayMargin
    alone: dict = field(default_factory=dict)
    measured: DelayMargin | None = None

    def as_dict(self) -> dict:
        def ms(m):
            return None if m is None or not math.isfinite(m.link_delay_s) else m.link_delay_s * 1e3

        return {"uniform_ms": ms(self.uniform), "alone_ms": {k: ms(v) for k, v in self.alone.items()},
                "measured_ms": ms(self.measured)}


def coupled_margins(structure, gamma, labs: dict[str, LabModel], *, dt: float | None = None,
                    round_trips: dict[str, float] | None = None, **kw) -> CoupledMargins:
    """Every interface's critical delay: all links alike, each alone, and along the measured ones."""
    names = tuple(labs)
    models = [labs[n] for n in names]
    uniform = coupled_margin(structure, gamma, models, dt=dt, name="every link alike", **kw)
    alone = {}
    for i, name in enumerate(names):
        e = np.zeros(len(names))
        e[i] = 1.0
        alone[name] = coupled_margin(structure, gamma, models, dt=dt, direction=e, name=f"link {name} alone", **kw)
    measured = None
    if round_trips is not None:
        measured = coupled_margin(structure, gamma, models, dt=dt, direction=[round_trips[n] for n in names],
                                  name="the links as measured", **kw)
    return CoupledMargins(names, uniform, alone, measured)
