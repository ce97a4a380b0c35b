"""The energy the hybrid interface creates: an online stability indicator for RTHS.

In the real structure the experimental part and the numerical part meet at a node: whatever work
the specimen's force does on the rest of the structure, the structure does back on the specimen,
and the interface creates no energy.  In a hybrid test the two sides see different displacements
(the numerical substructure moves by the desired ``x_d``, the specimen by the measured ``x_m``)
under the one measured force ``f_m``, so the interface does create energy:

    E_num  = -sum f_m dx_d        energy delivered to the numerical substructure
    E_spec = +sum f_m dx_m        energy the specimen absorbed (stored and dissipated)
    E      =  E_num + E_spec = sum f_m d(x_m - x_d)    energy the interface created

(forces averaged over each step, trapezoidal rule; several actuators add up).  A delay ``tau`` on
a stiffness ``k`` driven at ``x_d = X sin(omega t)`` creates ``pi k X^2 sin(omega tau)`` per
cycle, and that energy is what makes a delayed hybrid loop go unstable: it acts as negative
damping (Horiuchi et al. 1999).  Galmez and Fermandois (2020) monitor this energy online to stop
a diverging test before it damages the specimen or the lab; :class:`EnergyIndicator` is rths's
version of that monitor.

Threshold rule
--------------
Over a sliding window the indicator compares the energy the interface created with the work the
specimen exchanged, ``S = sum |f_m dx_m|``:

    eta = E_window / S_window        (the interface's loss factor, negative damping)

For a pure delay on a stiffness ``eta = (pi / 2) sin(omega tau)`` whatever the amplitude.  A
structural mode ``i`` with damping ratio ``zeta_i``, in which the specimen carries the share
``r_i = phi_i' K_e phi_i / phi_i' K phi_i`` of the strain energy, dissipates ``2 pi zeta_i k_i q^2``
per cycle while the interface creates ``eta 2 r_i k_i q^2``: the mode grows when

    eta > eta_crit = pi zeta_i / r_i                  (:func:`critical_loss_factor`)

which for small delays is the classical ``k_e tau > c`` of Horiuchi et al. (1999).  The
indicator fires when ``eta`` exceeds ``threshold`` and the window's created energy exceeds
``min_energy`` (so that sensor noise on a quiet specimen cannot fire it), once the window has
filled (over part of a cycle the ratio means nothing).  The default threshold
0.2 (a pure delay of 7.3 degrees of phase at the dominant frequency) lies below the critical
value of every case of the virtual RTHS benchmark (0.31 for cases 3 and 4, 0.51 for case 1) and
above what the benchmark's sample PI + lead controller reaches (0.07-0.10 over El Centro x0.4);
for another structure use ``threshold = 0.5 * critical_loss_factor(...)``.

A dissipative specimen (a damper, ``f = c v``) stores no strain energy, and the rule above does
not apply to it.  A delay ``tau`` on it creates ``pi c omega X^2 (1 - cos omega tau)`` per cycle
against the ``pi c omega X^2`` it dissipates, so ``eta = 1 - cos(omega tau)``, and the
numerical substructure receives ``(eta - 1)`` times the specimen's work.  The structure keeps
losing energy to the specimen up to ``eta = 1`` (90 degrees of phase), so the critical loss
factor of a damper is 1 or more (more with the structure's own damping).  Half of it,
:data:`DISSIPATIVE_THRESHOLD` = 0.5, is the MR damper test's default.  The benchmark's 0.2 stopped
three of four real-time runs of that test over El Centro (``bench/mr_damper_sites.py``) that
were tracking well: in the runs that completed, sensor noise and late targets alone took the
loss factor to 0.10-0.16.

The window must hold
at least one period of the dominant mode, so that ``eta`` is a cycle average; a shorter one reacts
sooner.  The default 0.5 s holds 1.6-1.8 periods of the benchmark's first mode (3.2-3.6 Hz): on
the benchmark made unstable on purpose it fired 0.57-3.6 s before the stroke limit (0.30-3.4 s
with a 1 s window), while stable runs stayed below 0.10 with either window
(``bench/energy_indicator.py``).  For a structure with a longer first period, lengthen it.

What it does not see: an actuator control loop that oscillates by itself (a feedback gain too
high for the plant's delay) moves the specimen back and forth at high frequency while ``x_d``
barely moves; the interface then creates little energy, and it is the velocity and tracking-error
interlocks that must stop it.

References
----------
.. [1] C. Galmez and G. Fermandois, "Online stability analysis for real-time hybrid simulation
   testing", Frontiers in Built Environment 6:134, 2020.
.. [2] M. Horiuchi, M. Inoue, T. Konno and Y. Namita, "Real-time hybrid experimental system with
   actuator delay compensation and its application to a piping system with energy absorber",
   Earthquake Eng. Struct. Dyn. 28(10), 1121-1141, 1999.
.. [3] G. Mosqueda, B. Stojadinovic and S. A. Mahin, "Real-time error monitoring for hybrid
   simulation. Part I: methodology and experimental verification", J. Struct. Eng. 133(8),
   1100-1108, 2007 (energy error of the interface).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

__all__ = [
    "EnergyIndicator",
    "InterfaceEnergy",
    "interface_energy",
    "pure_delay_energy_per_cycle",
    "pure_delay_loss_factor",
    "critical_loss_factor",
    "DISSIPATIVE_THRESHOLD",
]

#: default threshold on the interface loss factor (see the module docstring)
DEFAULT_THRESHOLD = 0.2
#: threshold for a dissipative specimen (a damper): half its critical loss factor, 1
DISSIPATIVE_THRESHOLD = 0.5
#: default sliding window (s)
DEFAULT_WINDOW = 0.5
#: default floor on the window's created energy (J) before the indicator may fire
DEFAULT_MIN_ENERGY = 0.05


def pure_delay_energy_per_cycle(k: float, amplitude: float, omega: float, tau: float) -> float:
    """Energy (J) a delay ``tau`` on a stiffness ``k`` creates per cycle: ``pi k X^2 sin(omega tau)``."""
    return math.pi * k * amplitude**2 * math.sin(omega * tau)


def pure_delay_loss_factor(omega: float, tau: float) -> float:
    """The loss factor ``eta`` of a pure delay on a stiffness: ``(pi / 2) sin(omega tau)``.

    Created energy per cycle ``pi k X^2 sin(omega tau)`` over the specimen's work exchanged per
    cycle, ``2 k X^2`` (four quarter cycles of ``k X^2 / 2``).
    """
    return 0.5 * math.pi * math.sin(omega * tau)


def critical_loss_factor(M, C, K, K_experimental) -> float:
    """The interface loss factor beyond which the hybrid loop grows: ``min_i pi zeta_i / r_i``.

    Per-cycle energy balance of each mode ``i`` of the reference structure (see the module
    docstring): viscous damping dissipates ``2 pi zeta_i k_i q^2``, the interface creates
    ``eta 2 r_i k_i q^2``.  Modes in which the specimen carries no strain energy are skipped.

    Parameters
    ----------
    M, C, K : (n, n) array_like
        Mass, damping and stiffness of the whole (reference) structure, specimen included.
    K_experimental : (n, n) array_like
        The specimen's stiffness on the same DOFs (e.g. ``diag(k_e, 0, 0)``).

    Returns
    -------
    float
        ``eta_crit``; ``inf`` if the specimen carries no strain energy in any mode.
    """
    M, C, K, Ke = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (M, C, K, K_experimental))
    shapes = {M.shape, C.shape, K.shape, Ke.shape}
    if len(shapes) != 1 or M.shape[0] != M.shape[1]:
        raise ValueError(f"M, C, K and K_experimental must be square and of one size, got {sorted(shapes)}")
    w2, phi = scipy.linalg.eigh(K, M)
    best = math.inf
    for i in range(len(w2)):
        p = phi[:, i]
        k_i = float(p @ K @ p)
        share = float(p @ Ke @ p) / k_i
        if share <= 1e-12:
            continue
        zeta = float(p @ C @ p) / (2.0 * math.sqrt(w2[i]) * float(p @ M @ p))
        best = min(best, math.pi * zeta / share)
    return best


@dataclass
class InterfaceEnergy:
    """Cumulative interface energies of a record (J), one entry per sample (0 at the first)."""

    numerical: np.ndarray
    specimen: np.ndarray
    created: np.ndarray
    work: np.ndarray  #: cumulative ``sum |f_m dx_m|``


def interface_energy(xd, xm, fm) -> InterfaceEnergy:
    """The interface energies of a recorded run (offline, vectorised).

    Parameters
    ----------
    xd, xm, fm : (N,) or (N, n_actuators) array_like
        Desired and measured displacement (m) and measured force (N) at every sample.
    """
    xd, xm, fm = (np.asarray(a, dtype=float) for a in (xd, xm, fm))
    if not xd.shape == xm.shape == fm.shape:
        raise ValueError(f"xd, xm and fm must have one shape, got {xd.shape}, {xm.shape}, {fm.shape}")
    f_avg = 0.5 * (fm[1:] + fm[:-1])
    d_num = -f_avg * np.diff(xd, axis=0)
    d_spec = f_avg * np.diff(xm, axis=0)
    d_work = np.abs(d_spec)
    if xd.ndim == 2:
        d_num, d_spec, d_work = d_num.sum(axis=1), d_spec.sum(axis=1), d_work.sum(axis=1)

    def cumulative(d: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(d)])

    return InterfaceEnergy(cumulative(d_num), cumulative(d_spec), cumulative(d_num + d_spec), cumulative(d_work))


class EnergyIndicator:
    """Online energy-based stability indicator (after Galmez & Fermandois 2020), step by step.

    Call :meth:`update` once per sample with the trial and the measurements of that sample; it
    returns the indicator itself, whose :attr:`fired` turns (and stays) True when the interface's
    loss factor over the last ``window`` seconds exceeds ``threshold`` while the window's created
    energy exceeds ``min_energy`` (checked from the moment the first window is full).
    The loop then aborts the test with :attr:`reason`.  The cost
    is a few float operations per sample (see ``bench/energy_indicator.py``).

    Parameters
    ----------
    dt : float
        Sample period (s).
    threshold : float
        Loss factor ``eta = E_window / S_window`` that fires the indicator (default 0.2; see the
        module docstring and :func:`critical_loss_factor` for choosing it).
    window : float
        Sliding window (s); at least one period of the structure's first mode (default 0.5 s).
    min_energy : float
        Energy (J) the interface must have created within the window before the indicator may fire
        (default 0.05 J: a 10 N force error over 5 mm).
    n_actuators : int
        Actuators at the interface: floats for one, 1-D arrays for several.

    Attributes
    ----------
    fired : bool
        True once the test should be aborted.
    fired_at : int or None
        The step ``k`` at which it fired.
    reason : str or None
        One line: window, created energy, loss factor, threshold, step.
    energy, energy_numerical, energy_specimen : float
        Cumulative created energy and its two parts (J) since :meth:`reset`.
    window_energy, window_work : float
        Created energy and the specimen's exchanged work ``sum |f_m dx_m|`` over the window (J).
    loss_factor : float
        ``window_energy / window_work`` (0 while the specimen has exchanged no work).
    """

    def __init__(self, dt: float, *, threshold: float = DEFAULT_THRESHOLD, window: float = DEFAULT_WINDOW,
                 min_energy: float = DEFAULT_MIN_ENERGY, n_actuators: int = 1) -> None:
        for name, value in (("dt", dt), ("threshold", threshold), ("window", window)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not (isinstance(min_energy, (int, float)) and math.isfinite(min_energy) and min_energy >= 0):
            raise ValueError(f"min_energy must be a non-negative energy in joules, got {min_energy!r}")
        if not (isinstance(n_actuators, int) and n_actuators >= 1):
            raise ValueError(f"n_actuators must be a positive integer, got {n_actuators!r}")
        self.dt = float(dt)
        self.threshold = float(threshold)
        self.window = float(window)
        self.min_energy = float(min_energy)
        self.n_actuators = n_actuators
        self.window_steps = max(1, round(window / dt))
        self.reset()

    def reset(self) -> None:
        """Forget the history: zero energies, empty window, not fired."""
        n = self.window_steps
        self._created_ring = [0.0] * n
        self._work_ring = [0.0] * n
        self._i = 0
        self._full = False  # the window has been filled once
        self._k: int | None = None
        self._pxd = self._pxm = self._pf = 0.0  # the previous sample
        self.energy = self.energy_numerical = self.energy_specimen = 0.0
        self.window_energy = self.window_work = 0.0
        self.loss_factor = 0.0
        self.fired = False
        self.fired_at: int | None = None
        self.reason: str | None = None

    def update(self, k: int, xd, xm, fm) -> EnergyIndicator:
        """Take sample ``k``: desired and measured displacement (m), measured force (N).

        Returns
        -------
        EnergyIndicator
            ``self``, with :attr:`fired` and :attr:`reason` up to date.
        """
        last = self._k
        if last is None or k <= last:
            return self._first_or_bad(k, xd, xm, fm)
        self._k = k
        if self.n_actuators != 1:
            return self._update_many(k, xd, xm, fm)
        f_avg = 0.5 * (fm + self._pf)
        d_num = f_avg * (self._pxd - xd)
        d_spec = f_avg * (xm - self._pxm)
        self._pxd, self._pxm, self._pf = xd, xm, fm
        return self._accumulate(k, d_num, d_spec, d_spec if d_spec >= 0.0 else -d_spec)

    def _first_or_bad(self, k: int, xd, xm, fm) -> EnergyIndicator:
        if self._k is not None:
            raise ValueError(f"step {k} after step {self._k}: update() takes the steps in increasing order "
                             "(reset() before a new run)")
        self._k = k
        if self.n_actuators == 1:
            self._pxd, self._pxm, self._pf = xd, xm, fm
        else:
            self._pxd, self._pxm, self._pf = (np.array(a, dtype=float).reshape(self.n_actuators) for a in (xd, xm, fm))
        return self

    def _update_many(self, k: int, xd, xm, fm) -> EnergyIndicator:
        xd, xm, fm = (np.array(a, dtype=float).reshape(self.n_actuators) for a in (xd, xm, fm))
        f_avg = 0.5 * (fm + self._pf)
        d_num = float(f_avg @ (self._pxd - xd))
        spec = f_avg * (xm - self._pxm)
        self._pxd, self._pxm, self._pf = xd, xm, fm
        return self._accumulate(k, d_num, float(spec.sum()), float(np.abs(spec).sum()))

    def _accumulate(self, k: int, d_num: float, d_spec: float, d_work: float) -> EnergyIndicator:
        created = d_num + d_spec
        self.energy_numerical += d_num
        self.energy_specimen += d_spec
        self.energy += created
        i = self._i
        ring_c, ring_w = self._created_ring, self._work_ring
        self.window_energy = window_energy = self.window_energy + created - ring_c[i]
        self.window_work = work = self.window_work + d_work - ring_w[i]
        ring_c[i] = created
        ring_w[i] = d_work
        i += 1
        if i == self.window_steps:
            i = 0
            self._full = True
        self._i = i
        self.loss_factor = eta = window_energy / work if work > 0.0 else 0.0
        if eta > self.threshold and window_energy > self.min_energy and self._full and not self.fired:
            self._fire(k)
        return self

    def _fire(self, k: int) -> None:
        self.fired = True
        self.fired_at = k
        self.reason = (f"energy stability indicator at step {k} (t = {k * self.dt:.3f} s): the interface "
                       f"created {self.window_energy:.3g} J in the last {self.window:g} s, "
                       f"{self.loss_factor:.2f} of the {self.window_work:.3g} J the specimen exchanged "
                       f"(threshold {self.threshold:g}): the hybrid loop is diverging")
