"""The same test in one process: what ``rths run --lockstep`` must reproduce across its sites.

:func:`run_in_process` builds both sides of a test definition exactly as the sites do
(:func:`rths.sites.distributed.numerical.build_numerical`, :func:`rths.sites.distributed.experimental.build_setup` and
:func:`~rths.sites.distributed.experimental.prepare_controller`) and runs them in one hybrid loop with a
:class:`~rths.sites.loop.local.LocalSite` (with several labs, a
:class:`~rths.sites.loop.composite.CompositeSite` of them: every lab's actuator and decentralised
controller in this process).  In lockstep the distributed run's criteria equal these to
round-off (they are computed from the same operations in the same order).
"""

from __future__ import annotations

from pathlib import Path

from rths.config.definition import TestDefinition
from rths.config.multisite import lab_names, lab_view
from rths.sites.loop.hybrid import HybridResult, Lockstep, Periodic, run_hybrid

__all__ = ["run_in_process"]


def run_in_process(defn: TestDefinition, run_dir: Path | None = None) -> tuple[HybridResult, dict]:
    """Run ``defn`` in this process; return the loop's record and the criteria."""
    from rths.analysis.criteria import nrms, with_floors
    from rths.config.multisite import site_id
    from rths.sites.distributed.experimental import build_setup, model_file, prepare_controller
    from rths.sites.distributed.numerical import build_numerical, column_run, criteria, labs_k_exp
    from rths.sites.loop.composite import CompositeSite
    from rths.sites.loop.local import LocalSite
    from rths.sites.loop.multirate import MultiRate

    setups, sites, models = {}, {}, {}
    try:
        for name in lab_names(defn):
            view = lab_view(defn, name)
            setups[name] = setup = build_setup(view, spawn_emulator=True)
            controller, _, identified = prepare_controller(view, setup, run_dir, model_name=model_file(name))
            models[site_id(name)] = identified.to_dict() if identified is not None else None
            sites[name] = LocalSite(controller, setup)
        # the numerical site's operator splitting from the labs' models, as the sites agree on it
        model = build_numerical(defn, labs_k_exp(defn, models)[0])
        clock = Lockstep()
        for name, one in sites.items():   # a lab steps its actuator several periods per numerical step
            view = lab_view(defn, name)
            if view.ratio > 1:
                sites[name] = MultiRate(one, view.ratio, view.actuator_dt)
                sites[name].prepare(model.n_steps)
        if defn.realtime and not any(isinstance(one, MultiRate) for one in sites.values()):
            clock = Periodic(defn.dt)
        site = sites[None] if None in sites else CompositeSite(sites)
        run = run_hybrid(model.substructure, site, clock)
        crit = criteria(defn, model, run)
        if not run.void:   # the floor the lab computes from its measurement chain (behind a CAN wire)
            floors = {}
            for i, (name, setup) in enumerate(setups.items()):
                one = run if name is None else column_run(run, i)
                err = setup.ideal_sensor_error(one.xd)
                floors[name] = None if err is None else nrms(err, one.xd)
            if None in floors:
                if crit.get("J2_floor") is None and floors[None] is not None:
                    crit["J2_floor"] = floors[None]
            else:
                with_floors(crit, floors)
    finally:
        for setup in setups.values():
            setup.close()
    return run, crit
