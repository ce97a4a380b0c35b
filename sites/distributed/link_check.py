"""The pre-test check of a real-time test: the partition's critical delay from the coupled linear
model, and the parameters of the chosen time-scale policy from the measured link.

The coordinator knows the test definition and the model the experimental site identified (sent
with its acceptance); from them it builds the lab as the numerical site will see it (the lab's
controller on the identified plant, sampled: :func:`rths.analysis.stability.sampled_lab`) and the
numerical substructure's interface receptance, and computes the delay at which a closed-loop root
crosses the imaginary axis (:func:`rths.analysis.stability.partition_margin`).
"""

from __future__ import annotations

import math

from rths.config.definition import TestDefinition
from rths.config.registry import structure_plugin

__all__ = ["lab_margin", "lab_response", "coupled_lab_margins", "multisite_advice", "policy_parameters",
           "identified_model"]

_MODEL_FIELDS = {"num", "den", "delay_s", "specimen", "band_hz", "noise_rms", "dt", "meta"}


def identified_model(data: dict | None):
    """An :class:`~rths.identification.siso.IdentifiedModel` from the dict a site sent."""
    from rths.identification.siso import IdentifiedModel

    if not data:
        return None
    return IdentifiedModel(**{k: v for k, v in data.items() if k in _MODEL_FIELDS})


def lab_response(defn: TestDefinition, model_info: dict | None):
    """What a lab returns per metre of target (:class:`rths.analysis.stability.LabModel`): its
    controller, designed as the lab designs it, on the plant model the lab identified.

    ``defn`` is the definition the lab runs (:func:`rths.config.multisite.lab_view`).  Without an
    identified model (a controller that needs none) the lab's emulated plant stands in.
    """
    import copy

    from rths.analysis.stability import sampled_lab
    from rths.controllers.base import design_controller
    from rths.emulator.transfer_system import LinearTransferSystem
    from rths.sites.loop.timescale import ModelPlant

    dt = defn.actuator_dt
    model = identified_model((model_info or {}).get("data"))
    c = defn.controller
    controller = design_controller(c.name, dt, model=model, options=dict(c.options))
    plant = ModelPlant(model, dt) if model is not None else LinearTransferSystem(defn.plant(), dt)
    return sampled_lab(copy.deepcopy(controller), plant)


def coupled_lab_margins(defn: TestDefinition, models: dict[str, dict | None], round_trips: dict[str, float] | None = None):
    """Every interface's critical round trip in a test with several labs, from the coupled model:
    the numerical substructure with all its interfaces and every lab's identified model
    (:func:`rths.analysis.coupled.coupled_margins`; ``models`` and ``round_trips`` by site id)."""
    from rths.analysis.coupled import coupled_margins
    from rths.config.multisite import lab_views, vrths_partition

    if defn.structure.kind != "vrths":
        raise RuntimeError(f"the coupled critical delay is computed for the benchmark frame (structure.kind = "
                           f"\"vrths\"); run a {defn.structure.kind} test with several labs in lockstep")
    views = lab_views(defn)
    labs = {site: lab_response(view, models.get(site)) for site, view in views.items()}
    bc = vrths_partition(defn)
    dts = {view.actuator_dt for view in views.values()}
    return coupled_margins(bc.numerical, bc.Gamma, labs, dt=min(dts), round_trips=round_trips)


def lab_margin(defn: TestDefinition, model_info: dict | None):
    """The critical round-trip delay of the test's partition with its controller and plant model.

    Without an identified model (a controller that needs none) the benchmark's nominal plant
    stands in for the lab.
    """
    from rths.analysis.stability import partition_margin
    from rths.structures.benchmark import vrths_case

    dt = defn.actuator_dt
    lab = lab_response(defn, model_info)
    plugin = structure_plugin(defn.structure.kind)
    if plugin is not None:   # a plug-in's structure (the MR damper's building, the damper in its first storey)
        structure, gamma = plugin.partition(defn)
        return partition_margin(structure, gamma, lab, dt=dt)
    bc = vrths_case(defn.structure.case)
    return partition_margin(bc.partition.numerical, bc.partition.Gamma, lab, dt=dt)


def policy_parameters(defn: TestDefinition, stats) -> dict:
    """What the sites need to run ``defn.link.policy`` over a link with round trips ``stats``."""
    from rths.analysis.stability import playout_delay_s
    from rths.sites.loop.link_sim import continuous_pace

    link = defn.link
    out = {"name": link.policy, "extrapolate_s": link.extrapolate_ms * 1e-3, "hold_s": link.hold_ms * 1e-3,
           "extrapolation_limit": link.extrapolation_limit, "max_hold_s": link.max_hold_s}
    if link.policy == "predicted":
        # the lab runs each trial a fixed delay after it was sent: a bound of the uplink's p99
        playout = playout_delay_s(stats, link.playout_margin_ms * 1e-3)
        out["playout_s"] = math.ceil(playout / defn.dt) * defn.dt
    if link.policy == "realtime" and defn.ratio > 1:
        out["ratio"] = defn.ratio   # multi-rate: the lab's loop makes the command between the targets
    if link.policy == "continuous":
        # target i + 1 answers the measurement taken at target i: it must arrive within the
        # extrapolation limit of the next step (Mosqueda et al. 2008)
        out["pace"] = link.pace or continuous_pace(stats.p99_s, defn.dt, defn.actuator_dt, link.extrapolation_limit)
        out["step_s"] = defn.dt
    return out


def multisite_advice(margins, links: dict, *, safety_s: float = 0.0, step_s: float | None = None,
                     extrapolation_limit: float = 0.6):
    """The pre-test check's advice for several links (``links``: ``{site: LinkStats}``).

    Real time is admissible when the partition, with every link at its measured p99 round trip,
    stays stable as all of them grow in proportion beyond it (the longest link's margin, with
    ``safety_s``): a delay at any interface destabilises the whole partition.  The advice names
    each link's own critical round trip and the policies that would work.
    """
    import dataclasses

    from rths.analysis.stability import recommend_policy

    worst = max(links, key=lambda site: links[site].p99_s)
    advice = recommend_policy(margins.measured, links[worst], safety_s=safety_s, step_s=step_s,
                              extrapolation_limit=extrapolation_limit)

    def ms(m):
        return f"{m.link_delay_s * 1e3:.1f} ms" if math.isfinite(m.link_delay_s) else "no delay"

    rtts = ", ".join(f"{site} p99 {s.p99_s * 1e3:.2f} ms" for site, s in links.items())
    if not margins.uniform.stable_at_zero:
        where = ("the partition is unstable even without the links (every lab's controller on its identified "
                 "plant, coupled through the structure)")
    else:
        where = (f"every link alike goes unstable at {ms(margins.uniform)} of round trip, "
                 + ", ".join(f"link {site} alone at {ms(m)}" for site, m in margins.alone.items()))
    head, _, rest = advice.text.partition(": ")
    _, _, policies = rest.partition("; policies that would work: ")
    measured = (f"with the links as measured ({rtts}) the margin is {advice.margin_s * 1e3:+.1f} ms"
                if math.isfinite(advice.margin_s) else f"the links as measured: {rtts}")
    text = f"{head}: {where}; {measured}" + (f"; policies that would work: {policies}" if policies else "")
    return dataclasses.replace(advice, text=text)
