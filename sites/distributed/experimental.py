"""The experimental site: the actuators, their controller and the lab's limits, in its own process.

:func:`build_setup` opens the test's experimental setup (an emulated one in this process, or the
CiA 408 nodes behind a CAN bus URL); :func:`prepare_controller` does what the seed's authors did
before every test, where the actuator is: identify the plant through the setup (through the CAN
wire when there is one), write the model file, design the controller from it (Phillips & Spencer
2011, ch. 6).  :func:`serve_experimental` is the process ``rths site experimental`` runs: it
joins the test's zenoh peers, checks the coordinator's proposal against its own limits, and
serves the numerical site with an :class:`~rths.sites.distributed.actor.ActorSite` (lockstep, or holding the
real-time clock).  When the test ends for any reason the actuators go to HOLD.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rths.bus.messages import COMMAND, STATUS, Control, Decoder, encode_control
from rths.bus.zenoh import Inbox, LivelinessWatch, key, lab_stream
from rths.config.definition import TestDefinition, digest
from rths.config.registry import structure_plugin
from rths.errors import RthsError, UserError
from rths.sites.distributed.secure import security_report

__all__ = ["LabLimits", "emulator_config", "build_setup", "prepare_controller", "check_experimental",
           "serve_experimental", "supervise"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LabLimits:
    """What this lab allows (its actuators' ratings and its loop's speed); a test beyond is refused."""

    stroke_m: float = 7e-3
    velocity_mps: float = 0.3
    force_N: float = 8900.0
    max_rate_hz: float = 8192.0
    max_realtime_rate_hz: float = 2048.0    # over CAN between two processes (bench/can_cycle.py)


#: predicted: the longest overrun of the lab's clock that is caught up rather than skipped (s)
CATCH_UP_S = 0.5


def emulator_config(defn: TestDefinition) -> dict:
    """The emulator host configuration the test's emulated lab runs (one benchmark node)."""
    from dataclasses import asdict

    ex = defn.experimental
    plugin = structure_plugin(defn.structure.kind)
    if plugin is not None:   # the lab of a plug-in's specimen (the MR damper's driver node beside the actuator's)
        return plugin.host_config(defn)
    if ex.emulator_config:
        from rths.emulator.host import load_host_config

        base = load_host_config(defn.path(ex.emulator_config)).model_dump()
    else:
        base = {"nodes": [{"node_id": 1}]}
    base.update(sample_rate=1.0 / defn.actuator_dt, samples_per_sync=1, seed=ex.seed, noise=ex.noise)
    for node in base["nodes"]:
        node.update(stroke=ex.stroke_m, velocity=ex.velocity_mps, force=ex.force_N)
        if not ex.emulator_config:
            node["params"] = asdict(defn.plant())
    return base


def build_setup(defn: TestDefinition, *, spawn_emulator: bool = False, emulator_stderr=None):
    """The test's experimental setup: emulated in this process, or a :class:`CanSetup`.

    ``spawn_emulator``: start the emulator behind the bus too (``rths run`` starts it as a process
    of its own and passes False); either way the measurement chain is known (the emulator runs the
    test's own configuration), so ``J2_floor`` can be computed.
    """
    ex = defn.experimental
    plugin = structure_plugin(defn.structure.kind)
    if ex.setup == "emulated" and plugin is not None:
        return plugin.lab_setup(defn)
    if ex.setup == "emulated":
        from rths.emulator.limits import Limits
        from rths.emulator.setup import benchmark_setup

        return benchmark_setup(params=defn.plant(), dt=defn.actuator_dt, seed=ex.seed, noise=ex.noise,
                               limits=Limits(ex.stroke_m, ex.velocity_mps, ex.force_N))
    from rths.sites.lab.can_setup import open_can_setup

    return open_can_setup(ex.bus, config=emulator_config(defn), node_ids=ex.nodes,
                          spawn_emulator=spawn_emulator, replica=True, heartbeat_timeout=ex.heartbeat_timeout_s,
                          emulator_stderr=emulator_stderr, spin=ex.emulator_spin_us * 1e-6)


def lab_limits(defn: TestDefinition) -> LabLimits:
    """The limits of the lab the test's specimen is in: the benchmark's small actuator, or the
    lab of a plug-in's specimen (the MR damper's 252 kN actuator)."""
    plugin = structure_plugin(defn.structure.kind)
    if plugin is not None:
        stroke, velocity, force = plugin.lab_limits
        return LabLimits(stroke_m=stroke, velocity_mps=velocity, force_N=force)
    return LabLimits()


def check_experimental(defn: TestDefinition, lab: LabLimits | None = None) -> list[str]:
    """Why this lab refuses the test (empty: it accepts); ``lab`` defaults to :func:`lab_limits`."""
    lab = lab_limits(defn) if lab is None else lab
    ex, reasons = defn.experimental, []
    for name, unit in (("stroke_m", "m"), ("velocity_mps", "m/s"), ("force_N", "N")):
        asked, allowed = getattr(ex, name), getattr(lab, name)
        if asked > allowed:
            reasons.append(f"experimental.{name} = {asked:g} {unit} exceeds this lab's {allowed:g} {unit}")
    rate = 1.0 / defn.actuator_dt
    if rate > lab.max_rate_hz:
        reasons.append(f"test.rate_hz = {rate:g} Hz exceeds this lab's {lab.max_rate_hz:g} Hz")
    if defn.realtime and ex.setup == "can" and rate > lab.max_realtime_rate_hz:
        reasons.append(f"test.rate_hz = {rate:g} Hz in real time over CAN exceeds this lab's "
                       f"{lab.max_realtime_rate_hz:g} Hz; run it in lockstep or at a lower rate")
    model = defn.path(defn.controller.model)
    if model is not None and not model.is_file():
        reasons.append(f"controller.model: no file {model}")
    from rths.controllers.base import CONTROLLERS
    from rths.controllers.options import check_options

    cls = CONTROLLERS.get(defn.controller.name)
    identifies = ((cls is not None and cls.needs_model) or defn.link.policy == "predicted") and model is None
    seconds = defn.identification.duration_s
    if identifies and seconds < 8:   # the fit averages one-second Welch segments (identify_from_record)
        reasons.append(f"identification.duration_s = {seconds:g} s gives {int(seconds)} one-second Welch segments; "
                       "give at least 8 s (the default 40 s averages 79)")

    try:   # named and typed as the controller declares them (a TOML "False" is not false)
        check_options(defn.controller.name, dict(defn.controller.options), "controller.options", text=False)
    except UserError as exc:
        reasons.append(str(exc))
    return reasons


def model_file(lab: str | None) -> str:
    """The file a lab writes its identified model to in the run directory (``model.json``, or
    ``model.<lab>.json`` in a test with several labs)."""
    return "model.json" if lab is None else f"model.{lab}.json"


def prepare_controller(defn: TestDefinition, setup, run_dir: Path | None = None, *, progress=None,
                       model_name: str = "model.json"):
    """Identify (if the controller or the ``predicted`` policy needs a model and none is given)
    and design the controller; ``progress``: True for a bar, or ``progress(k, n)`` during the
    identification run.

    The ``predicted`` policy's Smith predictor runs a model of this site at the numerical site
    (its controller on the identified transfer system), whatever the controller itself needs.

    Returns ``(controller, model_path or None, model or None)``; the identified model is written
    to ``run_dir/<model_name>``.
    """
    from rths.controllers.base import CONTROLLERS, design_controller
    from rths.identification.siso import IdentifiedModel
    from rths.sites.lab.identification import identify

    c = defn.controller
    cls = CONTROLLERS[c.name]
    model, path = None, None
    if cls.needs_model or defn.link.policy == "predicted":
        if c.model:
            path = defn.path(c.model)
            model = IdentifiedModel.load(path)
        else:
            idn = defn.identification
            # an MR damper is identified at a constant current (the trial's auxiliary command)
            current = idn.current_A
            res = identify(setup, dt=defn.actuator_dt, signal_kind="blwn", amplitude=idn.amplitude_m,
                           band_hz=tuple(idn.band_hz), duration_s=idn.duration_s, orders=tuple(idn.orders),
                           fit_band_hz=tuple(idn.fit_band_hz), seed=idn.seed, progress=progress or False,
                           aux=None if current is None else [current])
            model = res.model
            model.meta["identified_at"] = "experimental site"
            if current is not None:
                model.meta["current_A"] = current
                setup.auxiliary([0.0])   # the test starts with no current
            if run_dir is not None:
                path = Path(run_dir) / model_name
                model.save(path)
    controller = design_controller(c.name, defn.actuator_dt, model=model, options=dict(c.options))
    return controller, path, model


def supervise(defn: TestDefinition, local):
    """The site's interlocks around ``local`` (:class:`rths.sites.lab.safety.SafetySupervisor`) from the
    test's ``[experimental]`` limits and ``[safety]`` section."""
    import math

    from rths.analysis.energy import EnergyIndicator
    from rths.sites.lab.safety import SafetySupervisor, device_watchdog_ms
    from rths.sites.loop.hybrid import TargetLimits

    ex, sf = defn.experimental, defn.safety
    limits = TargetLimits(displacement=ex.stroke_m, velocity=ex.velocity_mps,
                          acceleration=sf.max_acceleration_mps2 or math.inf, increment=sf.max_increment_m or math.inf,
                          force=sf.force_margin * ex.force_N)
    energy = None
    if sf.energy:
        energy = EnergyIndicator(defn.actuator_dt, threshold=sf.energy_threshold, window=sf.energy_window_s,
                                 min_energy=sf.energy_min_J, n_actuators=local.n_actuators)
    watchdog = device_watchdog_ms(defn.actuator_dt, defn.realtime, sf.device_watchdog_ms) if ex.setup == "can" else 0
    return SafetySupervisor(local, limits, energy, watchdog_ms=watchdog)


def serve_experimental(defn: TestDefinition, *, listen: list[str], connect: list[str], run_dir: Path | None = None,
                       lab: LabLimits | None = None, spawn_emulator: bool = False, start_timeout: float = 60.0,
                       idle_timeout: float = 3600.0, name: str | None = None) -> int:
    """``rths site experimental``: join the test, check the proposal, serve the numerical site.

    ``name`` is the lab of a test with several experimental sites (``[experimental.<name>]``):
    the site then runs that lab's definition (:func:`rths.config.multisite.lab_view`) as site
    ``experimental.<name>``, and stops when the numerical site or any other lab leaves.

    Returns the process exit status: 0 when the test completed, 1 otherwise.
    """
    from rths.config.multisite import lab_view, site_id, site_ids
    from rths.sites.distributed.actor import ActorSite
    from rths.sites.lab.can_setup import CanSetup
    from rths.sites.loop.hybrid import Periodic
    from rths.sites.loop.local import LocalSite
    from rths.sites.loop.multirate import MultiRate
    from rths.sites.loop.scheduling import LoopScheduling, scheduling_plan

    full, defn = defn, lab_view(defn, name)
    site = site_id(name)
    test_id = defn.test.name
    from rths.sites.distributed.secure import site_session

    session = site_session(full, site, listen, connect, timeout=start_timeout, peers=0)
    status = session.declare_publisher(key(test_id, site, "status"))
    commands = Inbox(session, key(test_id, "coordinator", "command"))
    watch = LivelinessWatch(session, test_id, poll=True, sites=("coordinator", "numerical", *site_ids(full)))
    decode = Decoder("coordinator")
    setup = actor = recorder = None
    code = 1
    # link probes are echoed from a callback while the site is idle (never into the real-time loop)
    probe_pub = session.declare_publisher(key(test_id, site, "probe"))
    probe_sub = session.declare_subscriber(key(test_id, "numerical", lab_stream("probe", site)),
                                           lambda sample: probe_pub.put(sample.payload.to_bytes()))
    # the token last: a coordinator that sees it must find the subscriptions declared already
    # (declarations reach a peer in order), or its proposal would be lost and the run hang
    token = session.liveliness().declare_token(key(test_id, site, "alive"))

    def say(body: dict) -> None:
        status.put(encode_control(STATUS, 0, 0, {"site": site, **body}))

    try:
        say({"state": "ready"})
        end = time.monotonic() + idle_timeout
        n_steps = None
        while time.monotonic() < end:
            data = commands.get(0.5)
            msg = decode(data) if data is not None else None
            if not isinstance(msg, Control) or msg.kind != COMMAND:
                watch.update()
                if "coordinator" in watch.gone:
                    log.warning("the coordinator left; the experimental site stops")
                    break
                continue
            cmd = msg.body.get("command")
            if cmd == "propose":
                reasons = check_experimental(defn, lab)
                if msg.body.get("digest") not in (None, digest(full)):
                    reasons.append(f"{site}: the proposed test differs from this site's test definition")
                if not reasons:
                    try:
                        setup = setup or build_setup(defn, spawn_emulator=spawn_emulator)
                        say({"state": "identifying" if defn.controller.model is None else "designing"})
                        controller, model_path, model = prepare_controller(
                            defn, setup, run_dir, progress=lambda k, n: say({"state": "identifying", "k": k, "n": n}),
                            model_name=model_file(name))
                    except (RthsError, ValueError, OSError, TimeoutError) as exc:
                        reasons.append(f"{site}: {exc}")
                if reasons:
                    say({"state": "refused", "reasons": reasons})
                    continue
                local = supervise(defn, LocalSite(controller, setup))
                if multi_rate(defn):   # the lab's loop makes the command between the numerical site's targets
                    link = defn.link
                    local = MultiRate(local, defn.ratio, defn.actuator_dt, extrapolate_s=link.extrapolate_ms * 1e-3,
                                      hold_s=link.hold_ms * 1e-3)
                if run_dir is not None:
                    from rths.sites.distributed.numerical import open_recorder

                    recorder = open_recorder(full, run_dir, site, lab=name)
                    recorder.log_event("info", "accepted the test: " + "; ".join(
                        f"{k} {v}" for k, v in (("controller", defn.controller.name),
                                                ("model", model_path)) if v), name="life-cycle")
                    if isinstance(setup, CanSetup):   # the raw CAN frames of the cyclic path, by step
                        dt_act = defn.actuator_dt    # (the CANopen cycle counter is the step + 1)
                        setup.master.frame_hook = (lambda d, cob, data, k:
                                                   recorder.log_can(k - 1, (k - 1) * dt_act, cob, data, d))  # noqa: B023 - called within this iteration
                actor = ActorSite(session, test_id, local, watch=watch, dt=defn.dt, realtime=defn.realtime,
                                  link_timeout=defn.sites.link_timeout_s, recorder=recorder, site=site,
                                  peers=("numerical",) + tuple(s for s in site_ids(full) if s != site))
                if isinstance(local, MultiRate):   # late-data transitions to the events stream
                    local.set_on_event(actor._late_event)
                info = {"state": "accepted", "controller": defn.controller.name,
                        "setup": defn.experimental.setup if defn.experimental.setup == "emulated" else defn.experimental.bus}
                if model is not None:
                    info["model"] = {"file": str(model_path) if model_path else None, "dc_gain": model.dc_gain(),
                                     "delay_ms": 1e3 * model.delay_estimate_s(), "data": model.to_dict()}
                say(info)
            elif cmd == "start" and actor is not None:
                from rths.sites.distributed.actor import Policy

                n_steps = int(msg.body["n_steps"])
                policy = Policy.from_dict(msg.body.get("policy") or {"name": "realtime" if defn.realtime else "lockstep"})
                probe_sub.undeclare()   # no callbacks into the real-time loop
                say({"state": "running"})
                scheduling = LoopScheduling("experimental", scheduling_plan(defn.scheduling, "experimental", defn.realtime),
                                            helper_tids=(recorder.thread_id,) if recorder is not None else ())
                with scheduling as grant:
                    spin = lab_spin_s(defn, grant.policy == "SCHED_FIFO")
                    clock = (Periodic(defn.actuator_dt, spin=min(defn.actuator_dt, spin),
                                      **_catch_up(policy, defn.actuator_dt)) if defn.realtime else None)
                    if isinstance(setup, CanSetup):   # a loop that does not spin blocks on the TPDOs too
                        setup.poll_tpdos = spin > 0
                    report = actor.serve(n_steps, clock, policy)
                report.realtime = grant.as_dict() | {"spin_us": spin * 1e6}
                code = _finish(defn, actor, report, say)
                _await_exit(commands, decode)
                break
            elif cmd in ("abort", "exit"):
                break
    finally:
        if setup is not None:
            try:
                setup.close()   # CAN nodes to HOLD (NMT pre-operational), then the bus closes
            except Exception as exc:  # noqa: BLE001 - the test's own outcome is the one to report
                log.warning("closing the setup: %s", exc)
        if recorder is not None:
            recorder.close()
        if actor is not None:
            actor.close()
        commands.close()
        watch.close()
        for decl in (probe_sub, probe_pub, status, token):
            try:
                decl.undeclare()
            except Exception:  # noqa: BLE001
                pass
        session.close()
    return code


def multi_rate(defn: TestDefinition) -> bool:
    """Whether the lab's loop runs behind :class:`~rths.sites.loop.multirate.MultiRate`: every
    real-time test of the ``realtime`` policy (whatever the ratio: its late targets are
    extrapolated, braked to rest and rejoined without a kink), and a lockstep test whose numerical
    step spans several actuator periods."""
    if defn.realtime:
        return defn.link.policy == "realtime"
    return defn.ratio > 1


def lab_spin_s(defn: TestDefinition, fifo: bool) -> float:
    """How long the lab's clock spins before each tick (s): ``realtime.spin_us`` when its loop is
    SCHED_FIFO (a FIFO thread that spins takes its core from everything at normal priority),
    ``experimental.spin_us`` at normal priority (a process that sleeps to its tick wakes late on a
    virtual machine: ``bench/vm_wakeup.py``)."""
    return (defn.scheduling.spin_us if fifo else defn.experimental.spin_us) * 1e-6


def run_timing_verdict(defn: TestDefinition, report):
    """:func:`rths.analysis.timing.timing_verdict` of a real-time run's report (None in lockstep):
    its missed cycles, the steps it ran on late targets, and its longest hold (the newest
    target's worst lateness beyond the extrapolation bound)."""
    from rths.analysis.timing import timing_verdict

    timing = report.timing
    if not defn.realtime or not timing or not report.steps:
        return None
    late = report.late_data or {}
    hold = max(0.0, float(late.get("worst_late_ms") or 0.0) - defn.link.extrapolate_ms)
    if report.policy == "continuous":   # its extrapolation is the normal run of the generator
        hold = float(late.get("worst_late_ms") or 0.0)
    return timing_verdict(timing["missed_percent"], 100.0 * report.predicted_steps / report.steps, hold)


def _catch_up(policy, period: float) -> dict:
    """The lab clock's overrun rule: ``predicted`` catches up, the others skip.

    Under ``predicted`` the lab's clock is tied to the numerical site's schedule, so a skipped
    tick skips a target.  An overrun is caught up, its steps run back to back: the emulated
    actuator steps on each SYNC, so the lab stays the system the Smith predictor's model
    describes (skipping, even with the controller stepped through the lost targets, left the
    actuator steps behind its targets: model errors of 17-24 %, and every run of the benchmark
    void).  An overrun beyond :data:`CATCH_UP_S` skips; the controller then steps through the
    skipped targets (:meth:`rths.sites.loop.local.LocalSite.bridge`): a target jump of several steps
    is what its feedforward would turn into a servo-valve spike.
    """
    if policy.name != "predicted":
        return {}
    return {"catch_up": True, "catch_up_limit": math.ceil(CATCH_UP_S / period)}


def _await_exit(commands: Inbox, decode: Decoder, timeout: float = 10.0) -> None:
    """After the final report: wait for the coordinator's ``exit`` (so the report is delivered
    before the session closes) or its departure."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        data = commands.get(0.2)
        msg = decode(data) if data is not None else None
        if isinstance(msg, Control) and msg.body.get("command") in ("exit", "abort"):
            return


def _finish(defn: TestDefinition, actor, report, say) -> int:
    """The final report: what happened, the loop's figures and ``J2_floor`` of the executed trials."""
    from rths.analysis.criteria import nrms
    from rths.sites.lab.can_setup import CanSetup
    from rths.sites.lab.safety import soft_stop

    local = actor.local
    if report.state != "completed":   # the others learn at once; the ramp to rest comes next
        say({"state": "stopping", "outcome": report.state, "reason": report.reason, "k": report.steps})
    floor = None
    if report.tracking:   # multi-rate: the tracking criteria at the actuator's rate, the floor with them
        floor = report.tracking.get("J2_floor")
    elif report.steps and report.state == "completed":
        xd = np.array(report.xd, dtype=float)
        err = local.setup.ideal_sensor_error(xd)
        if err is not None:
            floor = nrms(err, xd)
    actuators, ramp = soft_stop(local, velocity=defn.safety.rest_velocity_mps, dt=defn.actuator_dt)
    body = {**report.summary(), "state": "finished", "outcome": report.state, "reason": report.reason,
            "J2_floor": floor, "actuators": actuators, "rest": ramp.as_dict(),
            "interlock": local.trip_kind, "device_watchdog_ms": local.watchdog_ms if local.watchdog_armed else 0}
    if isinstance(local.setup, CanSetup):   # what the bus did that was not a fault: counted, never silent
        master = local.setup.master
        body["can"] = {"malformed_frames": master.malformed_frames, "emcy": len(master.emcy)}
    energy = local.energy
    if energy is not None:
        body["energy"] = {"fired": energy.fired, "fired_at": energy.fired_at, "created_J": energy.energy,
                          "loss_factor": energy.loss_factor}
    if actor.recorder is not None:   # a full queue is counted and reported, never silent
        body["recording"] = actor.recorder.stats()
    body["security"] = security_report(defn)
    verdict = run_timing_verdict(defn, report)
    if verdict is not None:
        body["timing_verdict"] = verdict.as_dict()
    say(body)
    rec = actor.recorder
    if rec is not None:   # what the next morning's analysis needs that the streams do not carry
        rec.write_metadata("rths.report", {"state": report.state, "reason": report.reason or "",
                                           "J2_floor": "" if floor is None else repr(floor), "actuators": actuators,
                                           "timing": "" if verdict is None else verdict.verdict,
                                           "timing_why": "" if verdict is None else verdict.why})
        rec.log_event("info" if report.state == "completed" else "error",
                      f"test {report.state}" + (f": {report.reason}" if report.reason else "") +
                      f"; actuators {actuators}", name="life-cycle")
    return 0 if report.state == "completed" else 1
