"""The MR damper test definition run in one process (``rths run examples/mr_damper_building.toml``)."""

from __future__ import annotations

from pathlib import Path

from rths.config.loader import read_toml_file
from rths.emulator.damper_transfer_system import (
    DAMPER_LIMITS,
    damper_setup,
)
from rths.emulator.limits import Limits
from rths.emulator.mr_damper import LARGE_SCALE_DRIVER, CurrentDriver
from rths.experiments.mr_damper.lab import (
    LAW_STRATEGY,
    damper_host_config,
    design_actuator_controller,
    identify_damper_actuator,
    open_damper_can_setup,
)
from rths.experiments.mr_damper.model import RATE_HZ, building
from rths.experiments.mr_damper.runs import load_record_by_name, run_building

#: the fields :func:`run_definition` reads, per section (those of ``rths run``'s schema,
#: :mod:`rths.config.definition`, plus the MR damper's)
DEFINITION_FIELDS = {
    "test": {"name", "mode", "rate_hz", "duration_s"},
    "structure": {"kind", "integrator", "damping"},
    "record": {"name", "scale", "units"},
    "controller": {"name", "options", "model"},
    "identification": {"duration_s", "current_A", "seed"},
    "experimental": {"setup", "seed", "noise", "specimen", "driver", "stroke_m", "velocity_mps", "force_N",
                     "bus", "emulator", "node_id"},
    "semiactive": {"law", "command_shaping", "q_drift"},
}

def _definition_sections(definition: dict) -> dict:
    from rths.errors import UserError

    unknown = set(definition) - set(DEFINITION_FIELDS)
    if unknown:
        raise UserError(f"test definition: unknown sections {sorted(unknown)}; known: {sorted(DEFINITION_FIELDS)}")
    for section, fields in definition.items():
        if not isinstance(fields, dict):
            raise UserError(f"test definition: [{section}] must be a table")
        bad = set(fields) - DEFINITION_FIELDS[section]
        if bad:
            raise UserError(f"[{section}] {sorted(bad)}: unknown field(s); known: {sorted(DEFINITION_FIELDS[section])} "
                            f"(see examples/mr_damper_building.toml)")
    return definition

def run_definition(definition, base_dir: str | Path | None = None) -> dict:
    """Run a test definition: ``examples/mr_damper_building.toml``, a dict or a path.

    The sections and fields of ``rths run``'s test definitions (:mod:`rths.config.definition`)
    where they apply, plus the damper's:

    - ``[test] name, mode ("lockstep"), rate_hz, duration_s``
    - ``[structure] kind = "mr-damper-building", integrator, damping``
    - ``[record] name (elcentro, or a .csv/.AT2 path relative to the file), scale, units``
    - ``[controller] name, options, model`` (model-based ones from an identified model)
    - ``[identification] duration_s, current_A, seed`` (the damper current it runs at)
    - ``[experimental] setup = "emulated" | "can", seed, noise, specimen = {kind = "mr_damper",
      params = "large-scale"}, driver = {time_constant, rated_current, setpoint_range, node_id},
      stroke_m, velocity_mps, force_N``; with ``setup = "can"`` also ``bus`` (default ``"udp:"``,
      a private group per run), ``emulator`` (default true: start ``rths emulator`` with
      :func:`damper_host_config`; false: the nodes are on the bus already) and ``node_id`` (the
      actuator's, default 1; the driver's is ``driver.node_id``, default 2)
    - ``[semiactive] law (passive-off, passive-on, clipped-optimal), command_shaping, q_drift``

    Returns
    -------
    dict
        ``{"test", "strategy", "record", "metrics"}``.
    """

    from rths.errors import UserError
    from rths.structures.ground_motion import GroundMotion, load_record

    if not isinstance(definition, dict):
        path = Path(definition)
        definition = read_toml_file(path, "test definition")
        base_dir = path.resolve().parent if base_dir is None else base_dir
    d = _definition_sections(definition)
    test, structure, exp = d.get("test", {}), d.get("structure", {}), d.get("experimental", {})
    if test.get("mode", "lockstep") != "lockstep":
        raise UserError("[test] mode: the MR damper test runs in process in lockstep here; give mode = \"lockstep\"")
    if structure.get("kind", "mr-damper-building") != "mr-damper-building":
        raise UserError(f"[structure] kind {structure.get('kind')!r}: give kind = \"mr-damper-building\"")
    kind = exp.get("setup", "emulated")
    if kind not in ("emulated", "can"):
        raise UserError(f'[experimental] setup {kind!r}: give setup = "emulated" (in process) or "can" '
                        "(the actuator and current-driver nodes behind a CAN bus)")
    specimen = exp.get("specimen", {"kind": "mr_damper"})
    if specimen.get("kind") != "mr_damper" or specimen.get("params", "large-scale") != "large-scale":
        raise UserError('[experimental] specimen: give {kind = "mr_damper", params = "large-scale"}')
    rate = float(test.get("rate_hz", RATE_HZ))
    drv = dict(exp.get("driver", {}))
    driver_node = int(drv.pop("node_id", 2))
    try:
        driver = CurrentDriver(**{k: float(v) for k, v in drv.items()}) if drv else LARGE_SCALE_DRIVER
    except TypeError:
        raise UserError(f"[experimental.driver] fields are time_constant, rated_current, setpoint_range; "
                        f"got {sorted(drv)}") from None
    semi = d.get("semiactive", {})
    law = semi.get("law", "clipped-optimal")
    if law not in LAW_STRATEGY:
        raise UserError(f"[semiactive] law {law!r}: choose one of {', '.join(LAW_STRATEGY)}")
    strategy = LAW_STRATEGY[law]
    if semi.get("command_shaping", False):
        if strategy != "clipped_optimal":
            raise UserError('[semiactive] command_shaping applies to law = "clipped-optimal" only')
        strategy = "clipped_optimal_shaped"
    lqg = {"q_drift": float(semi["q_drift"])} if "q_drift" in semi else None
    rec = d.get("record", {})
    name = str(rec.get("name", "elcentro"))
    if Path(name).suffix and base_dir is not None and not Path(name).is_absolute():
        name = str(Path(base_dir) / name)
    gm = (load_record(name, rec.get("units")) if Path(name).suffix else load_record_by_name(name))
    gm = gm.scaled(float(rec.get("scale", 0.4)))
    if "duration_s" in test:
        n = max(2, int(round(float(test["duration_s"]) / gm.dt)))
        gm = GroundMotion(gm.dt, gm.accel[:n], gm.name, gm.source, gm.scale)
    ident = d.get("identification", {})
    ctrl_def = d.get("controller", {})
    model = ctrl_def.get("model")
    if model is None and ctrl_def.get("name", "model-based-fffb") != "none":
        model = identify_damper_actuator(1.0 / rate, float(ident.get("current_A", 1.0)),
                                         int(ident.get("seed", 4242)), float(ident.get("duration_s", 40.0)))
    elif model is not None and base_dir is not None and not Path(model).is_absolute():
        model = str(Path(base_dir) / model)
    ctrl = design_actuator_controller(ctrl_def.get("name", "model-based-fffb"), 1.0 / rate, model=model,
                                      options=ctrl_def.get("options"))
    limits = Limits(stroke=float(exp.get("stroke_m", DAMPER_LIMITS.stroke)),
                    velocity=float(exp.get("velocity_mps", DAMPER_LIMITS.velocity)),
                    force=float(exp.get("force_N", DAMPER_LIMITS.force)))
    seed, noise = int(exp.get("seed", 0)), bool(exp.get("noise", True))
    if kind == "can":
        setup = _can_setup(exp, rate, seed, noise, driver, limits, driver_node)
    else:
        setup = damper_setup(1.0 / rate, seed, noise=noise, driver=driver, limits=limits)
    try:
        res = run_building(gm, strategy, rate_hz=rate, controller=ctrl, setup=setup, driver=driver, lqg=lqg,
                           structure=building(float(structure.get("damping", 0.02))),
                           integrator=str(structure.get("integrator", "rk4")))
    finally:
        if kind == "can":
            setup.close()
    out = {"test": test.get("name", ""), "strategy": strategy, "record": rec.get("name", "elcentro"),
           "setup": kind, "metrics": res.metrics}
    if kind == "can":
        out["bus"] = setup.master.bus.channel_info
    return out

def _can_setup(exp: dict, rate: float, seed: int, noise: bool, driver: CurrentDriver, limits: Limits,
               driver_node: int):
    """The CAN setup of ``[experimental] setup = "can"``: actuator and driver nodes on ``bus``."""
    import random

    from rths.bus.can import parse_bus_url
    from rths.errors import UserError

    bus = str(exp.get("bus", "udp:"))
    try:
        parse_bus_url(bus)
    except ValueError as exc:
        raise UserError(f"[experimental] bus: {exc}") from None
    if bus == "udp:":   # the default group is shared by every run on the host: this run gets its own
        bus = f"udp:ff11::{random.randrange(0x100, 0xFFFF):x}@{random.randrange(40000, 60000)}"
    try:
        cfg = damper_host_config(rate, seed, noise=noise, driver=driver, limits=limits,
                                 node_id=int(exp.get("node_id", 1)), driver_node=driver_node)
    except ValueError as exc:
        raise UserError(f"[experimental]: {exc}") from None
    spawn = bool(exp.get("emulator", True))
    return open_damper_can_setup(bus, cfg, spawn_emulator=spawn, replica=True)
