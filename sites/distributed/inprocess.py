"""The same test in one process: what ``rths run --lockstep`` must reproduce across its sites.

:func:`run_in_process` builds both sides of a test definition exactly as the sites do
(:func:`rths.sites.distributed.numerical.build_numerical`, :func:`rths.sites.distributed.experimental.build_setup` and
:func:`~rths.sites.distributed.experimental.prepare_controller`) and runs them in one hybrid loop with a
:class:`~rths.sites.loop.local.LocalSite`.  In lockstep the distributed run's criteria equal these to
round-off (they are computed from the same operations in the same order).
"""

from __future__ import annotations

from pathlib import Path

from rths.config.definition import TestDefinition
from rths.sites.loop.hybrid import HybridResult, Lockstep, Periodic, run_hybrid

__all__ = ["run_in_process"]


def run_in_process(defn: TestDefinition, run_dir: Path | None = None) -> tuple[HybridResult, dict]:
    """Run ``defn`` in this process; return the loop's record and the criteria."""
    from rths.sites.distributed.experimental import build_setup, prepare_controller
    from rths.sites.distributed.numerical import build_numerical, criteria, k_exp
    from rths.sites.loop.local import LocalSite
    from rths.sites.loop.multirate import MultiRate

    setup = build_setup(defn, spawn_emulator=True)
    try:
        controller, _, identified = prepare_controller(defn, setup, run_dir)
        # the numerical site's operator splitting from the lab's model, as the sites agree on it
        model = build_numerical(defn, k_exp(defn, identified.to_dict() if identified is not None else None)[0])
        site = LocalSite(controller, setup)
        clock = Lockstep()
        if defn.ratio > 1:   # the lab steps its actuator several periods per numerical step
            site = MultiRate(site, defn.ratio, defn.actuator_dt)
            site.prepare(model.n_steps)
        elif defn.realtime:
            clock = Periodic(defn.dt)
        run = run_hybrid(model.substructure, site, clock)
        crit = criteria(defn, model, run)
        if crit.get("J2_floor") is None and not run.void:
            from rths.analysis.criteria import nrms

            err = setup.ideal_sensor_error(run.xd)
            if err is not None:
                crit["J2_floor"] = nrms(err, run.xd)
    finally:
        setup.close()
    return run, crit
