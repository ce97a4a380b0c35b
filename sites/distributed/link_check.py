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

__all__ = ["lab_margin", "policy_parameters", "identified_model"]

_MODEL_FIELDS = {"num", "den", "delay_s", "specimen", "band_hz", "noise_rms", "dt", "meta"}


def identified_model(data: dict | None):
    """An :class:`~rths.identification.siso.IdentifiedModel` from the dict a site sent."""
    from rths.identification.siso import IdentifiedModel

    if not data:
        return None
    return IdentifiedModel(**{k: v for k, v in data.items() if k in _MODEL_FIELDS})


def lab_margin(defn: TestDefinition, model_info: dict | None):
    """The critical round-trip delay of the test's partition with its controller and plant model.

    Without an identified model (a controller that needs none) the benchmark's nominal plant
    stands in for the lab.
    """
    import copy

    from rths.analysis.stability import partition_margin, sampled_lab
    from rths.controllers.base import design_controller
    from rths.emulator.transfer_system import LinearTransferSystem
    from rths.sites.loop.timescale import ModelPlant
    from rths.structures.benchmark import vrths_case

    dt = defn.actuator_dt
    model = identified_model((model_info or {}).get("data"))
    c = defn.controller
    controller = design_controller(c.name, dt, model=model, options=dict(c.options))
    plant = ModelPlant(model, dt) if model is not None else LinearTransferSystem(defn.plant(), dt)
    lab = sampled_lab(copy.deepcopy(controller), plant)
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
