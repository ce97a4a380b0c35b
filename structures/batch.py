"""Many linear numerical substructures stepped at once, with the batch axis last.

A campaign runs the same loop for many plants, cases and records.  Each integrator of
:mod:`rths.structures.integrators` is one matrix-vector product on a stacked state
(``s_k+1 = T [s_k; p_k+1; r_k]``), so R runs of it are one matrix product on an ``(ns, R)``
array, one per distinct transition matrix (one per benchmark case).  The ground motion of each
run is ``p_k = a_g,k b`` (``b = -M_r iota``), so the loads are never stored per run.

* :class:`BatchGroundMotion`: the records of a batch, padded with zeros, and which run uses which.
* :class:`BatchSubstructure`: R :class:`~rths.structures.substructure.IntegratedSubstructure`
  runs under ground motion with one actuator on one DOF, stepped together; every run equals its
  single run to round-off.
* :class:`BatchReference`: the exact response of R linear structures to their records (the
  benchmark's reference), advanced with the loop: the first-order-hold discretisation of
  Franklin, Powell & Workman (*Digital Control of Dynamic Systems*, 3rd ed. 1998, section 6.3.2),
  the same solution :func:`rths.structures.response.exact_response` computes mode by mode.

Arrays with a batch axis put it last (``(..., R)``): one row of a time history is then a
contiguous ``(R,)`` array.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import linalg

from .response import first_order_form

__all__ = ["BatchGroundMotion", "BatchSubstructure", "BatchReference"]


class BatchGroundMotion:
    """The ground accelerations of R runs at the loop rate (runs may share a record).

    Parameters
    ----------
    records : sequence of 1-D arrays
        One per run, sampled at the loop rate; runs that share a record pass the same array
        object (it is stored once).  Shorter records are padded with zeros.
    """

    def __init__(self, records: Sequence[np.ndarray]) -> None:
        if len(records) == 0:
            raise ValueError("a batch needs at least one run")
        index: dict[int, int] = {}
        unique: list[np.ndarray] = []
        rec = np.empty(len(records), dtype=np.intp)
        for r, ag in enumerate(records):
            j = index.get(id(ag))
            if j is None:
                a = np.asarray(ag, dtype=float)
                if a.ndim != 1 or a.size < 2:
                    raise ValueError(f"run {r}: a ground motion must be a 1-D array of at least 2 samples, "
                                     f"got shape {a.shape}")
                j = index[id(ag)] = len(unique)
                unique.append(a)
            rec[r] = j
        self.n_runs = len(records)
        self.n_steps = np.array([unique[j].size for j in rec], dtype=np.intp)
        n_max = int(self.n_steps.max())
        # one zero row beyond the longest record: the loop asks for a_g,k+1 at its last step
        self._ag = np.zeros((n_max + 1, len(unique)))
        for j, a in enumerate(unique):
            self._ag[: a.size, j] = a
        self._rec = rec
        self._one = len(unique) == 1
        # the last two rows asked for (the loop asks for steps k and k + 1 in turn)
        self._cache = [(-1, 0.0), (-1, 0.0)]

    @property
    def n_max(self) -> int:
        """Steps of the longest run."""
        return int(self.n_steps.max())

    def at(self, k: int):
        """``a_g`` of every run at step ``k`` (a float when the batch has one record)."""
        c = self._cache
        if c[0][0] == k:
            return c[0][1]
        if c[1][0] == k:
            return c[1][1]
        row = self._ag[min(k, self._ag.shape[0] - 1)]
        value = float(row[0]) if self._one else row[self._rec]
        c[1] = c[0]
        c[0] = (k, value)
        return value


class BatchSubstructure:
    """R integrated linear substructures with one actuator DOF, stepped together.

    Run ``r`` is ``IntegratedSubstructure(integrators[r], outer(a_g, influence[r]), e_dof)``:
    ``M a + C v + K x + e_dof f_m = a_g b``.  Runs that pass the same integrator object share its
    transition matrix and are advanced by one matrix product (keep such runs next to each other:
    a contiguous group is a slice).

    Parameters
    ----------
    integrators : sequence of rths.structures.integrators.Integrator
        One per run (the same object for runs of the same structure and scheme); all of one
        scheme and size.  Their own state is used (and changed) only by :meth:`reset`.
    ground_motion : BatchGroundMotion
        The runs' records at the loop rate (``dt`` of the integrators).
    influence : (R, ndof) array_like
        Load distribution ``b`` of each run (``-M_r iota``).
    dof : int
        The DOF the actuator drives (``Gamma = e_dof``).
    """

    def __init__(self, integrators: Sequence, ground_motion: BatchGroundMotion, influence, dof: int = 0) -> None:
        R = len(integrators)
        if R != ground_motion.n_runs:
            raise ValueError(f"{R} integrators but {ground_motion.n_runs} ground motions: give one per run")
        first = integrators[0]
        for r, it in enumerate(integrators):
            if type(it) is not type(first) or it.ndof != first.ndof or it.dt != first.dt:
                raise ValueError(f"run {r}: every integrator of a batch must be of one scheme, size and dt "
                                 f"({type(first).__name__}, {first.ndof} DOFs, dt {first.dt}); "
                                 f"got {type(it).__name__}, {it.ndof} DOFs, dt {it.dt}")
        n = first.ndof
        infl = np.asarray(influence, dtype=float)
        if infl.shape != (R, n):
            raise ValueError(f"influence must be (runs, DOFs) = ({R}, {n}), got {infl.shape}")
        if not 0 <= int(dof) < n:
            raise ValueError(f"dof must index one of the {n} DOFs, got {dof!r}")
        self.n_runs, self.ndof, self.dt = R, n, float(first.dt)
        self.n_actuators = 1
        self.dof = int(dof)
        self.integrators = list(integrators)
        self.ground_motion = ground_motion
        self.n_steps = ground_motion.n_steps
        self._infl = np.ascontiguousarray(infl.T)  # (n, R)
        ns = first._ns
        self._ns = ns
        self._groups = _groups(self.integrators)
        self._buf = np.zeros((ns + 2 * n, R))
        self._S = np.zeros((ns, R))
        # the trial velocity and acceleration as rows on the state (a scheme may report other than
        # its state's blocks: CR's velocity is its predictor plus dt/2 a)
        self._vrow, self._arow = _trial_rows(first, self.dof)

    @property
    def response(self) -> np.ndarray:
        """Displacement of every DOF, ``(ndof, R)`` (a fresh array each step)."""
        return self._S[: self.ndof]

    def _trial(self):
        S, n, d = self._S, self.ndof, self.dof
        v = S[n + d] if self._vrow is None else self._vrow @ S
        a = S[2 * n + d] if self._arow is None else self._arow @ S
        return S[d], v, a

    def reset(self):
        """Every run at rest at step 0 (as ``IntegratedSubstructure.reset``); the trial ``(xd, vd, ad)``."""
        ag0 = self.ground_motion.at(0)
        ag0 = np.broadcast_to(ag0, (self.n_runs,))
        S = np.empty((self._ns, self.n_runs))
        trial = np.empty((3, self.n_runs))
        d = self.dof
        for r, it in enumerate(self.integrators):
            it.reset(p0=ag0[r] * self._infl[:, r])
            S[:, r] = it._s
            trial[:, r] = it.x[d], it.v[d], it.a[d]
        self._S = S
        self._buf[:] = 0.0
        self._buf[: self._ns] = S
        self._k = 0
        return trial[0], trial[1], trial[2]

    def step(self, k: int, fm):
        """Advance every run to step ``k`` with the measured forces ``fm`` (R,); the trial of step ``k``."""
        ns, n, buf = self._ns, self.ndof, self._buf
        buf[ns:ns + n] = self._infl * self.ground_motion.at(k)
        buf[ns + n + self.dof] = fm
        first = self._k == 0
        S = np.empty((ns, self.n_runs))
        for cols, T, T0 in self._groups:
            np.matmul(T0 if first else T, buf[:, cols], out=S[:, cols])
        buf[:ns] = S
        self._S = S
        self._k += 1
        return self._trial()

    def stop(self, runs) -> None:
        """Runs that no longer contribute: back to rest (their next steps are not used)."""
        self._buf[: self._ns, runs] = 0.0


def _trial_rows(integrator, dof: int):
    """Rows ``c`` with ``v_d = c . s`` and ``a_d = c . s`` after a step, or None where the trial is
    the state's own block (found by evaluating the properties on unit states)."""
    n, ns = integrator.ndof, integrator._ns
    saved_s, saved_k = integrator._s, integrator.k
    rows = []
    try:
        integrator.k = 1
        for prop, slot in (("v", n + dof), ("a", 2 * n + dof)):
            row = np.empty(ns)
            for j in range(ns):
                integrator._s = np.eye(ns)[j]
                row[j] = getattr(integrator, prop)[dof]
            rows.append(None if np.array_equal(row, np.eye(ns)[slot]) else row)
    finally:
        integrator._s, integrator.k = saved_s, saved_k
    return rows


def _groups(integrators) -> list:
    """Runs that share an integrator object: (slice or index array, T, T0) per group."""
    members: dict[int, list[int]] = {}
    for r, it in enumerate(integrators):
        members.setdefault(id(it), []).append(r)
    out = []
    for idx in members.values():
        it = integrators[idx[0]]
        contiguous = idx == list(range(idx[0], idx[-1] + 1))
        cols = slice(idx[0], idx[-1] + 1) if contiguous else np.array(idx)
        out.append((cols, it._T, it._T0))
    return out


def foh_discretisation(M, C, K, Bp, dt: float):
    """Exact step of ``M a + C v + K x = Bp u(t)`` for ``u`` linear between samples.

    Returns ``(Phi, G0, G1)`` with ``z_k+1 = Phi z_k + G0 u_k + G1 u_k+1`` on ``z = [x; v]``:
    the first-order-hold equivalent (Franklin, Powell & Workman 1998, section 6.3.2), from the
    exponential of ``[[A dt, B dt, 0], [0, 0, I], [0, 0, 0]]``.
    """
    A, B = first_order_form(M, C, K, Bp)
    n, m = A.shape[0], B.shape[1]
    aug = np.zeros((n + 2 * m, n + 2 * m))
    aug[:n, :n] = A * dt
    aug[:n, n:n + m] = B * dt
    aug[n:n + m, n + m:] = np.eye(m)
    E = linalg.expm(aug)
    G1 = E[:n, n + m:]
    return E[:n, :n], E[:n, n:n + m] - G1, G1


class BatchReference:
    """The exact linear response of R structures to their ground motions, advanced with the loop.

    Run ``r`` is ``M_r a + C_r v + K_r x = -M_ref,r iota a_g(t)`` from rest, ``a_g`` linear between
    samples and ramping from zero over the step before the first sample: sample ``k`` equals
    ``exact_response(...)[k]`` of :mod:`rths.structures.response` (to round-off).

    Parameters
    ----------
    structures : sequence of (M, C, K, Bp)
        One per run (``Bp`` the load distribution of ``a_g``).
    ground_motion : BatchGroundMotion
    dt : float
    """

    def __init__(self, structures: Sequence, ground_motion: BatchGroundMotion, dt: float) -> None:
        R = len(structures)
        if R != ground_motion.n_runs:
            raise ValueError(f"{R} reference structures but {ground_motion.n_runs} runs: give one per run")
        cache: dict[int, np.ndarray] = {}
        mats = []
        for M, C, K, Bp in structures:
            key = id(M), id(C), id(K), id(Bp)
            if key not in cache:
                Phi, G0, G1 = foh_discretisation(M, C, K, np.asarray(Bp, dtype=float).reshape(-1, 1), dt)
                cache[key] = np.hstack([Phi, G0, G1])
            mats.append(cache[key])
        shapes = {m.shape for m in mats}
        if len(shapes) != 1:
            raise ValueError(f"the reference structures of a batch must all have one size, got {sorted(shapes)}")
        self.n_runs = R
        self.ndof = mats[0].shape[0] // 2
        self.ground_motion = ground_motion
        self._P = np.ascontiguousarray(np.stack(mats, axis=-1))  # (2n, 2n + 2, R)
        self._z = np.zeros((2 * self.ndof + 2, R))

    def reset(self) -> np.ndarray:
        """Rest, then the first step of the ramp: the response at sample 0, ``(ndof, R)``."""
        self._z[:] = 0.0
        self._k = 0
        return self._advance()

    def _advance(self) -> np.ndarray:
        # z = [state; a_g,k-1; a_g,k]: one exact step from sample k - 1 to sample k
        z, n2 = self._z, 2 * self.ndof
        z[n2] = z[n2 + 1]
        z[n2 + 1] = self.ground_motion.at(self._k)
        z[:n2] = np.einsum("ijr,jr->ir", self._P, z)
        return z[: self.ndof].copy()

    def step(self) -> np.ndarray:
        """The response at the next sample, ``(ndof, R)``."""
        self._k += 1
        return self._advance()
