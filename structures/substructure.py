"""Built-in numerical substructures of a hybrid test (the :class:`rths.seams.NumericalSubstructure` seam).

A *numerical substructure* is whatever computes where the actuators must go: the structure's
model, its time integrator and its loading (ground motion), seen from the interface.  The
hybrid loop (:func:`rths.sites.loop.hybrid.run_hybrid`) drives it with two calls:

- ``reset()`` puts it at rest at step 0 and returns the first trial (the *trial* of OpenFresco's
  vocabulary: desired displacement, velocity and acceleration of every actuator DOF);
- ``step(k, r)`` advances it from step ``k - 1`` to step ``k`` with the measured restoring force
  ``r`` (one entry per actuator, held over the step, as the lagged-force explicit schemes of
  Nakashima et al. 1992 and Chen & Ricles 2008 take it) and returns the trial of step ``k``.

``response`` is the current displacement of every recorded DOF (the floors, for the benchmark),
which the evaluation criteria compare with the reference.  Floats for one actuator, 1-D arrays
for several, as everywhere in rths.

:class:`IntegratedSubstructure` is the built-in one: a linear model integrated by one of
:mod:`rths.structures.integrators`, loaded by a precomputed load history.  An OpenSees model is
another (:mod:`rths.structures.opensees`).

References
----------
.. [1] M. Nakashima, H. Kato and E. Takaoka, "Development of real-time pseudo dynamic testing",
   Earthquake Eng. Struct. Dyn. 21(1), 79-92, 1992.
.. [2] C. Chen and J. M. Ricles, "Development of direct integration algorithms for structural
   dynamics using discrete control theory", J. Eng. Mech. 134(8), 676-683, 2008.
.. [3] A. Schellenberg, S. Mahin and G. Fenves, "Advanced implementation of hybrid simulation",
   PEER report 2009/104 (OpenFresco's element/site/setup/control layering).
"""

from __future__ import annotations

import numpy as np

from rths.seams import Trial

__all__ = ["IntegratedSubstructure", "PrescribedTrajectory"]


class IntegratedSubstructure:
    """A linear numerical substructure advanced by an rths integrator.

    ``M a + C v + K x + Gamma r = p_k``: the integrator holds ``M, C, K``; ``load[k]`` is ``p_k``
    (``-M_r iota a_g`` for a ground motion); the trial is ``Gamma.T`` of the state.

    Parameters
    ----------
    integrator : rths.structures.integrators.Integrator
        Built for the step ``dt``; reset here from rest.
    load : (N, ndof) array
        External load at every step.
    gamma : (ndof, n_act) array
        Actuator map: ``x_d = gamma.T x``, ``r_dofs = gamma r``.
    """

    def __init__(self, integrator, load: np.ndarray, gamma: np.ndarray) -> None:
        load = np.asarray(load, dtype=float)
        gamma = np.asarray(gamma, dtype=float)
        if load.ndim != 2 or load.shape[1] != integrator.ndof:
            raise ValueError(f"load must be (steps, {integrator.ndof}) for this structure, got {load.shape}")
        if gamma.ndim != 2 or gamma.shape[0] != integrator.ndof:
            raise ValueError(f"gamma has {gamma.shape[0] if gamma.ndim == 2 else '?'} rows but the "
                             f"structure has {integrator.ndof} DOFs")
        self.integrator = integrator
        self.load = load
        self.gamma = gamma
        self.dt = integrator.dt
        self.n_steps = load.shape[0]
        self.n_actuators = gamma.shape[1]
        col = gamma[:, 0]
        nz = np.flatnonzero(col)
        # one actuator on one DOF with a unit entry: floats and a reused force buffer (hot path)
        self._dof = int(nz[0]) if self.n_actuators == 1 and nz.size == 1 and col[nz[0]] == 1.0 else None
        self._r = np.zeros(integrator.ndof)
        self._gT = gamma.T.copy()
        self._x = np.array(integrator.x, dtype=float)
        self.aux = None

    @property
    def response(self) -> np.ndarray:
        return self._x

    def _trial(self) -> Trial:
        it = self.integrator
        if self._dof is not None:
            d = self._dof
            return self._x.item(d), float(it.v[d]), float(it.a[d])
        g = self._gT
        return g @ self._x, g @ it.v, g @ it.a

    def reset(self) -> Trial:
        self.integrator.reset(p0=self.load[0])
        self._r[:] = 0.0
        self._x = np.array(self.integrator.x, dtype=float)
        return self._trial()

    def step(self, k: int, r) -> Trial:
        d = self._dof
        if d is not None:
            self._r[d] = r
            it = self.integrator
            self._x = x = it.step(self.load[k], self._r)
            return x.item(d), it.v.item(d), it.a.item(d)
        else:
            self._x = self.integrator.step(self.load[k], self.gamma @ np.asarray(r, dtype=float).reshape(-1))
        return self._trial()


class PrescribedTrajectory:
    """A numerical "substructure" that ignores the force: a predefined desired trajectory.

    Tracking tests (Phillips & Spencer 2011, §6.4-6.5) and identification excitations run through
    the same hybrid loop with this in place of a structure.

    Parameters
    ----------
    x, v, a : (N,) or (N, n_act) arrays
        Desired displacement, velocity and acceleration at every step (``v``, ``a`` default zero).
    dt : float
        Step (s).
    """

    def __init__(self, x, dt: float, v=None, a=None) -> None:
        x = np.asarray(x, dtype=float)
        if x.ndim not in (1, 2) or x.shape[0] < 1:
            raise ValueError(f"x must be (steps,) or (steps, actuators), got shape {x.shape}")
        self.dt = float(dt)
        self.n_steps = x.shape[0]
        self.n_actuators = 1 if x.ndim == 1 else x.shape[1]
        z = np.zeros_like(x)
        v = z if v is None else np.asarray(v, dtype=float)
        a = z if a is None else np.asarray(a, dtype=float)
        if v.shape != x.shape or a.shape != x.shape:
            raise ValueError(f"v and a must have the shape of x {x.shape}, got {v.shape} and {a.shape}")
        self._x, self._v, self._a = x, v, a
        if x.ndim == 1:  # floats in the hot path
            self._xl, self._vl, self._al = x.tolist(), v.tolist(), a.tolist()
        self._k = 0
        self.aux = None

    @property
    def response(self) -> np.ndarray:
        return np.atleast_1d(self._x[self._k])

    def _trial(self, k: int) -> Trial:
        self._k = k
        if self._x.ndim == 1:
            return self._xl[k], self._vl[k], self._al[k]
        return self._x[k], self._v[k], self._a[k]

    def reset(self) -> Trial:
        return self._trial(0)

    def step(self, k: int, r) -> Trial:
        return self._trial(k)
