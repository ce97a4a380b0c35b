"""``CompositeSite``: several experimental sites behind the one seam of the hybrid loop.

A test that couples several specimens in several labs to one numerical model (MOST with
UI-SimCor, Kwon, Elnashai & Spencer 2008; the distributed substructure tests of Watanabe et al.
2001; OpenFresco's two-column frame) still has one loop: the numerical substructure's actuator
DOFs are split among the sites, each gets its part of every trial, and the step's measurement is
gathered from all of them (lockstep waits for every one).  To :func:`rths.sites.loop.hybrid.run_hybrid`
the composite is an :class:`~rths.seams.ExperimentalSite` like any other, so the same
composite of :class:`~rths.sites.loop.local.LocalSite` objects runs the whole partition in one
process, and of :class:`~rths.sites.distributed.shadow.ShadowSite` objects runs it across labs.

A site that stops the test (a device limit, an interlock, a fault) stops it for all: the
composite is void with that site's name and reason, and the loop ends there.

References
----------
.. [1] O.-S. Kwon, A. S. Elnashai and B. F. Spencer, "A framework for distributed analytical and
   hybrid simulations", Struct. Eng. Mech. 30(3), 331-350, 2008.
.. [2] A. Schellenberg, S. Mahin and G. Fenves, "Advanced implementation of hybrid simulation",
   PEER report 2009/104, 2009.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import numpy as np

from rths.seams import NO_DEADLINE, ExperimentalSite

__all__ = ["CompositeSite", "MeasuredLater"]


@runtime_checkable
class MeasuredLater(Protocol):
    """A site whose measurements come back after the run, a round trip behind the predictions the
    loop ran on (the Smith predictor's site of the ``predicted`` policy): per-step arrays of what
    was measured, filled in by :meth:`finish`."""

    xm: np.ndarray
    fm: np.ndarray
    ctrl: np.ndarray
    true_x: np.ndarray
    true_f: np.ndarray
    has_truth: bool

    def finish(self, steps: int, timeout: float) -> int:
        """Wait for the measurements still on the link; return how many are missing."""
        ...


class CompositeSite:
    """Several experimental sites as one: the actuator DOFs of the numerical model split among them.

    Parameters
    ----------
    sites : mapping of str to ExperimentalSite
        Each site by name (its lab's name), in the order of the numerical model's actuator DOFs.
    columns : mapping of str to list of int, optional
        Which actuator DOFs (columns of the trial) each site drives; default: consecutive, in
        order, as many as each site has actuators.
    """

    def __init__(self, sites: Mapping[str, ExperimentalSite], columns: Mapping[str, list[int]] | None = None) -> None:
        if not sites:
            raise ValueError("a composite site needs at least one experimental site")
        self.sites = dict(sites)
        if columns is None:
            columns, i = {}, 0
            for name, site in self.sites.items():
                columns[name] = list(range(i, i + site.n_actuators))
                i += site.n_actuators
        self.columns = {name: list(columns[name]) for name in self.sites}
        for name, site in self.sites.items():
            if len(self.columns[name]) != site.n_actuators:
                raise ValueError(f"site {name} has {site.n_actuators} actuators but drives columns {self.columns[name]}")
        used = sorted(c for cols in self.columns.values() for c in cols)
        self.n_actuators = len(used)
        if used != list(range(self.n_actuators)):
            raise ValueError(f"the sites' columns must cover 0..{self.n_actuators - 1} once each, got {self.columns}")
        self._members = [(name, site, self.columns[name], site.n_actuators == 1) for name, site in self.sites.items()]
        self.void = False
        self.void_reason: str | None = None
        self.void_site: str | None = None

    # ------------------------------------------------------------------ ExperimentalSite
    def reset(self, period: float = 0.0) -> None:
        for site in self.sites.values():
            site.reset(period)
        self.void, self.void_reason, self.void_site = False, None, None

    def set_trial(self, k: int, xd, vd=None, ad=None, aux=None) -> None:
        """Each site's part of the trial of step ``k`` (``aux`` goes to every site)."""
        for _, site, cols, one in self._members:
            site.set_trial(k, _part(xd, cols, one), _part(vd, cols, one), _part(ad, cols, one), aux)

    def get_daq(self, k: int, deadline: float = NO_DEADLINE):
        """Every site's measurement at the end of step ``k``, gathered (waits for all)."""
        xm, fm = np.empty(self.n_actuators), np.empty(self.n_actuators)
        for _, site, cols, _one in self._members:
            x, f = site.get_daq(k, deadline)
            xm[cols], fm[cols] = x, f
        if not self.void:
            for name, site, _, _ in self._members:
                if site.void:   # the first site that stopped the test stops it for every site
                    self.void, self.void_site = True, name
                    self.void_reason = f"experimental site {name}: {site.void_reason or 'stopped the test'}"
                    break
        return xm, fm

    def truth(self):
        """Every site's noise-free ``(x, f)``, or None when any site cannot know its own."""
        x, f = np.empty(self.n_actuators), np.empty(self.n_actuators)
        for _, site, cols, _ in self._members:
            t = site.truth()
            if t is None:
                return None
            x[cols], f[cols] = t
        return x, f

    @property
    def command(self):
        u = np.empty(self.n_actuators)
        for _, site, cols, _ in self._members:
            c = site.command
            if c is None:
                return None
            u[cols] = c
        return u

    @property
    def late(self) -> bool:
        """True when any site's last measurement missed its deadline."""
        return any(site.late for site in self.sites.values())

    @property
    def latency(self) -> float:
        """The slowest site's latency of the last step (s); nan where none was measured."""
        values = [site.latency for site in self.sites.values() if not math.isnan(site.latency)]
        return max(values) if values else math.nan

    def close(self) -> None:
        errors = []
        for site in self.sites.values():   # every site is released even if one fails to
            try:
                site.close()
            except Exception as exc:  # noqa: BLE001 - the first failure is raised after the others close
                errors.append(exc)
        if errors:
            raise errors[0]

    # ------------------------------------------------------------------ predicted sites
    def finish(self, steps: int, timeout: float) -> int:
        """Sites whose measurements come back after the run (the ``predicted`` policy): wait for
        them; return how many are missing in all."""
        return sum(site.finish(steps, timeout) for site in self.sites.values() if isinstance(site, MeasuredLater))

    def measured_record(self, run):
        """``run`` with each site's measurements in place of its predictions (``predicted``)."""
        n = run.steps
        fields = ("xm", "fm", "ctrl", "true_x", "true_f")
        cols = {f: np.full((n, self.n_actuators), np.nan) for f in fields}
        truth = True
        for _, site, c, _ in self._members:
            if not isinstance(site, MeasuredLater):
                raise TypeError(f"site {type(site).__name__} has no measurements to put in place of predictions")
            for f in fields:
                cols[f][:, c] = np.asarray(getattr(site, f)[:n]).reshape(n, -1)
            truth = truth and site.has_truth
        run.xm, run.fm, run.u = cols["xm"], cols["fm"], cols["ctrl"]
        run.true_x = cols["true_x"] if truth else None
        run.true_f = cols["true_f"] if truth else None
        return run


def _part(values, cols: list[int], one: bool):
    """A site's columns of a per-actuator array (a float for a one-actuator site)."""
    if values is None:
        return None
    a = np.asarray(values)
    return a[cols[0]] if one else a[cols]
