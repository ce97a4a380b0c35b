"""The numerical site: the structure, its integrator and the ground motion, in its own process.

:func:`build_numerical` turns a test definition into the numerical substructure (and the
reference response the criteria compare with); :func:`serve_numerical` is the process
``rths site numerical`` runs: it joins the test's zenoh peers, answers the coordinator's proposal
(it checks the definition it can build), and on ``start`` runs the hybrid loop against a
:class:`~rths.sites.distributed.shadow.ShadowSite` standing in for the experimental site.  It is event-driven:
it blocks on the measurements the experimental site sends and never spins.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rths.bus.messages import COMMAND, STATUS, Control, Decoder, encode_control
from rths.bus.zenoh import Inbox, LivelinessWatch, key, lab_stream
from rths.config.definition import TestDefinition, digest
from rths.config.multisite import floors, interface_columns, lab_names, lab_view, site_id, site_ids, vrths_partition
from rths.config.registry import structure_plugin
from rths.errors import LinkSilentError, UserError
from rths.seams import NumericalSubstructure
from rths.sites.distributed.secure import security_report
from rths.sites.loop.hybrid import HybridResult, Lockstep, Periodic, run_hybrid
from rths.sites.loop.scheduling import LoopScheduling, scheduling_plan

__all__ = ["NumericalModel", "build_numerical", "load_ground_motion", "serve_numerical"]

log = logging.getLogger(__name__)


@dataclass
class NumericalModel:
    """The numerical side of a test: the substructure and what the criteria compare with."""

    substructure: NumericalSubstructure
    x_reference: np.ndarray | None     # (N, ndof) exact response of the whole structure
    description: str
    #: the structure's own figures of a run (the MR damper building: peak drifts), added to the criteria
    extra_criteria: Callable[[HybridResult], dict] | None = None

    @property
    def n_steps(self) -> int:
        return self.substructure.n_steps


def load_ground_motion(defn: TestDefinition) -> np.ndarray:
    """The test's ground acceleration at the loop rate (m/s^2), cut to ``test.duration_s``."""
    from rths.structures.ground_motion import load_record

    name = defn.record.name
    spec = name if name.lower() in {"elcentro", "el-centro", "elcentro1940"} else str(defn.path(name))
    record = load_record(spec, units=defn.record.units).scaled(defn.record.scale)
    ag = record.resampled(defn.rate_hz).accel
    if defn.test.duration_s is not None:
        ag = ag[: max(2, int(round(defn.test.duration_s * defn.rate_hz)))]
    return ag


def integrator_spec(defn: TestDefinition, M, C, K) -> tuple[str, dict]:
    """``(name, params)`` of ``structure.integrator`` (default rk4), checked for the structure
    ``M, C, K`` at the test's step (``UserError`` naming the field otherwise)."""
    from rths.structures.integrators import INTEGRATORS, check_stability

    spec = defn.structure.integrator or "rk4"
    name, params = (spec, {}) if isinstance(spec, str) else (
        spec.get("name"), {k: v for k, v in spec.items() if k != "name"})
    if name not in INTEGRATORS:
        raise UserError(f"structure.integrator: unknown {name!r}; choose one of: {', '.join(INTEGRATORS)}")
    try:
        check_stability(name, M, C, K, defn.dt, **params)
    except ValueError as exc:
        raise UserError(f"structure.integrator: {exc}") from None
    return name, params


def k_exp(defn: TestDefinition, model_data: dict | None) -> tuple[float, str]:
    """The stiffness that carries the measured force across a numerical step (operator splitting,
    ``structure.k_exp``), and why.

    ``auto``: the specimen stiffness the experimental site identified (its model's ``specimen``
    ``k``, sent with the start); without one the force is held over the step.  Held, the force
    acts half a step late on average, negative damping that grows with the step (the benchmark's
    case 1: J4 2.2 % at 1024 Hz, 9.4 % at 256 Hz); carried by the specimen's stiffness,
    ``r(t) ~ r_k + k_exp (x(t) - x_k)`` (Nakashima et al. 1990), 0.28 and 0.30 %.
    """
    st = defn.structure
    if st.kind != "vrths":
        return 0.0, f"structure.kind = {st.kind!r}: its own integration (the force held over the step)"
    if st.k_exp != "auto":
        return float(st.k_exp), f"structure.k_exp = {float(st.k_exp):g} N/m as the test sets it"
    k = ((model_data or {}).get("specimen") or {}).get("k")
    if k is None or not k > 0:
        return 0.0, "no identified specimen stiffness: the measured force is held over each step"
    return float(k), f"the identified specimen stiffness {float(k):.4g} N/m carries the force across each step"


def labs_k_exp(defn: TestDefinition, models: dict) -> tuple[float | list[float], str]:
    """:func:`k_exp` of every lab from ``{site id: its identified model's data}``: one lab's
    stiffness, or with several labs one per interface column (each lab's at its own columns)."""
    if not defn.labs:
        return k_exp(defn, models.get("experimental"))
    per_column: list[float] = []
    why = []
    for lab, cols in interface_columns(defn).items():
        k, reason = k_exp(lab_view(defn, lab), models.get(site_id(lab)))
        per_column += [k] * len(cols)
        why.append(f"{site_id(lab)}: {reason}")
    return per_column, "; ".join(why)


def build_numerical(defn: TestDefinition, k_exp: float | list[float] = 0.0) -> NumericalModel:
    """The numerical substructure a test definition describes (``UserError`` if it cannot be built).

    ``k_exp``: the experimental substructure's stiffness at the interface (N/m) for the
    integrator's operator splitting (:func:`k_exp`), or one per interface column with several
    labs (:func:`labs_k_exp`); 0 holds the measured force over each step.
    """
    from rths.structures.benchmark import reference_response, vrths_case
    from rths.structures.integrators import make_integrator
    from rths.structures.substructure import IntegratedSubstructure

    st = defn.structure
    plugin = structure_plugin(st.kind)
    if plugin is not None:   # a structure an experiment provides (the MR damper's building)
        return plugin.numerical(defn)
    ag = load_ground_motion(defn)
    dt = defn.dt
    # the specimen of each lab (one per interface, in order): a one-site test has one
    plants = [lab_view(defn, lab).plant() for lab in lab_names(defn)]
    labs = f", {len(plants)} labs" if defn.labs else ""
    if st.kind == "opensees":
        from rths.structures.opensees_spec import opensees_substructure

        spec = st.model_dump(by_alias=True, exclude_none=True)
        if defn.labs:   # the labs' interfaces, in order
            spec["interface"] = [dof for lab in defn.labs.values() for dof in lab.interface]
        me = plants[0].me if len(plants) == 1 else np.array([p.me for p in plants])
        sub = opensees_substructure(spec, Path(defn.base_dir or "."), ag, dt, interface_mass=me)
        # a model of a benchmark case is judged against that case's reference response
        x_ref = (reference_response(vrths_case(st.case), plants[0], ag, dt)
                 if "case" in st.model_fields_set and not defn.labs else None)
        return NumericalModel(sub, x_ref, f"OpenSees model {st.opensees}{labs}, {ag.size} steps")
    bc = vrths_partition(defn)
    part = bc.partition
    num = part.numerical
    name, params = integrator_spec(defn, num.M, num.C, num.K)
    k_col = np.broadcast_to(np.asarray(k_exp, dtype=float), (part.Gamma.shape[1],))
    if np.any(k_col):   # (one value: the same K_exp as k * Gamma Gamma^T, to the bit)
        params = {**params, "K_exp": part.Gamma @ (k_col[:, None] * part.Gamma.T)}
    integ = make_integrator(name, num.M, num.C, num.K, dt, **params)
    load = np.outer(ag, -part.reference.M @ bc.iota)
    x_ref = reference_response(bc, plants if defn.labs else plants[0], ag, dt)
    where = (", specimens at floors " + ", ".join(str(f + 1) for f in floors(defn))) if defn.labs else ""
    return NumericalModel(IntegratedSubstructure(integ, load, part.Gamma), x_ref,
                          f"vRTHS case {st.case}{where}, {name} at {defn.rate_hz:g} Hz, {ag.size} steps")


def check_numerical(defn: TestDefinition) -> tuple[NumericalModel | None, list[str]]:
    """Build the numerical side; the reasons to refuse the test if it cannot be built."""
    try:
        return build_numerical(defn), []
    except (UserError, ValueError, FileNotFoundError, ImportError) as exc:
        return None, [f"numerical: {exc}"]


def criteria(defn: TestDefinition, model: NumericalModel, run: HybridResult) -> dict:
    """The benchmark criteria of a run at the numerical site (``J2_floor`` comes from the lab).

    With several labs: each interface's, and the whole test's from them
    (:func:`rths.analysis.criteria.combine_interfaces`).
    """
    if defn.labs:
        from rths.analysis.criteria import combine_interfaces

        cols = interface_columns(defn)
        return combine_interfaces({name: criteria(lab_view(defn, name), model, column_run(run, cols[name][0]))
                                   for name in defn.labs})
    if model.x_reference is None:
        from rths.analysis.criteria import nrms, peak_error, tracking_delay

        e = run.xm - run.xd
        out = {"J1": 1e3 * tracking_delay(run.xd, run.xm, run.dt), "J2": nrms(e, run.xd),
               "J3": peak_error(e, run.xd), "void": run.void}
        if model.extra_criteria is not None:
            out.update(model.extra_criteria(run))
        return out
    return run.criteria(model.x_reference, run.sensor_error)


def column_run(run: HybridResult, i: int) -> HybridResult:
    """The record of one interface (actuator column ``i``) of a multi-interface run."""
    import dataclasses

    def col(a):
        return None if a is None else np.asarray(a)[:, i]

    return dataclasses.replace(run, xd=col(run.xd), xm=col(run.xm), fm=col(run.fm), u=col(run.u),
                               true_x=col(run.true_x), true_f=col(run.true_f))


class _Commands:
    """The coordinator's commands, taken by a zenoh callback (this process blocks, never spins)."""

    def __init__(self) -> None:
        self.queue: list[Control] = []
        self.cond = threading.Condition()
        self.abort = threading.Event()
        self.abort_reason = ""
        self._decode = Decoder("coordinator")

    def __call__(self, data: bytes) -> None:
        msg = self._decode(data)
        if not isinstance(msg, Control) or msg.kind != COMMAND:
            return
        if msg.body.get("command") == "abort":
            self.abort_reason = f"aborted by the coordinator: {msg.body.get('reason', '')}".rstrip(": ")
            self.abort.set()
        with self.cond:
            self.queue.append(msg)
            self.cond.notify_all()

    def next(self, timeout: float) -> Control | None:
        with self.cond:
            if not self.queue:
                self.cond.wait(timeout)
            return self.queue.pop(0) if self.queue else None


def serve_numerical(defn: TestDefinition, *, listen: list[str], connect: list[str], run_dir: Path | None = None,
                    start_timeout: float = 60.0, idle_timeout: float = 3600.0) -> int:
    """``rths site numerical``: join the test, answer the proposal, run the loop on ``start``.

    Returns the process exit status: 0 when the test completed, 1 otherwise.
    """
    test_id = defn.test.name
    from rths.sites.distributed.secure import site_session

    session = site_session(defn, "numerical", listen, connect, timeout=start_timeout)
    status = session.declare_publisher(key(test_id, "numerical", "status"))
    commands = _Commands()
    sub = session.declare_subscriber(key(test_id, "coordinator", "command"),
                                     lambda sample: commands(sample.payload.to_bytes()))
    # the token last: a coordinator that sees it must find the command subscription declared
    # already (declarations reach a peer in order), or its proposal would be lost and the run hang
    token = session.liveliness().declare_token(key(test_id, "numerical", "alive"))
    watch = LivelinessWatch(session, test_id, sites=("coordinator", *site_ids(defn)))
    model = None
    code = 1
    recorder = None

    def say(body: dict) -> None:
        status.put(encode_control(STATUS, 0, 0, {"site": "numerical", **body}))

    try:
        say({"state": "ready"})
        end = time.monotonic() + idle_timeout
        while time.monotonic() < end:
            msg = commands.next(0.5)
            if msg is None:
                if "coordinator" in watch.gone:
                    log.warning("the coordinator left; the numerical site stops")
                    break
                continue
            cmd = msg.body.get("command")
            if cmd == "propose":
                model, reasons = check_numerical(defn)
                if msg.body.get("digest") not in (None, digest(defn)):
                    reasons.append("numerical: the proposed test differs from this site's test definition "
                                   "(a different file, or edited since)")
                if reasons:
                    say({"state": "refused", "reasons": reasons})
                else:
                    if run_dir is not None and recorder is None:
                        # opened now, not at start: its writer process takes a second or two to come
                        # up on a loaded machine, and under ``predicted`` the clocks start at an agreed
                        # time a few seconds after the start command
                        recorder = open_recorder(defn, run_dir, "numerical", model)
                    say({"state": "accepted", "n_steps": model.n_steps, "dt": defn.dt,
                         "n_actuators": model.substructure.n_actuators, "structure": model.description})
            elif cmd == "probe":   # every link in turn (a test with several labs reports each)
                count = int(msg.body.get("count", 200))
                links = {site: probe_link(session, defn.test.name, count, site=site) for site in site_ids(defn)}
                say({"state": "probed", **(links["experimental"] if not defn.labs else {"links": links})})
            elif cmd == "start" and model is not None:
                code = _run(defn, model, session, watch, commands, say, recorder, msg.body)
                _await_exit(commands, watch)
                break
            elif cmd in ("abort", "exit"):
                break
    finally:
        if recorder is not None:
            recorder.close()
        for item in (watch,):
            item.close()
        for decl in (sub, status, token):
            try:
                decl.undeclare()
            except Exception:  # noqa: BLE001 - the session may already be gone
                pass
        session.close()
    return code


def _await_exit(commands: _Commands, watch: LivelinessWatch, timeout: float = 10.0) -> None:
    """After the final report: wait for the coordinator's ``exit`` (so the report is delivered
    before the session closes) or its departure."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = commands.next(0.2)
        if msg is not None and msg.body.get("command") in ("exit", "abort"):
            return
        if "coordinator" in watch.gone:
            return


def open_recorder(defn, run_dir: Path, site: str, model=None, lab: str | None = None):
    """The site's recorder (``<site>.mcap``); a lab of a multi-site test says which in its
    ``rths.site`` metadata (``lab``, and the numerical model's actuator ``columns`` it drives)."""
    import os

    from rths.config.definition import dump_toml
    from rths.sites.recording.recorder import ProcessRecorder, Recorder

    # the encoding and writing run in a child process: none of it competes with the loop for the
    # interpreter (bench/recorder_cost.py); RTHS_RECORDER=thread keeps them in a thread of the site
    design = Recorder if os.environ.get("RTHS_RECORDER") == "thread" else ProcessRecorder
    meta = None
    if lab is not None:
        meta = {"lab": lab, "columns": ",".join(str(c) for c in interface_columns(defn)[lab])}
    rec = design(Path(run_dir) / f"{site}.mcap", site, dt=defn.dt,
                 n_actuators=model.substructure.n_actuators if model else 1, overwrite=True, metadata=meta)
    rec.write_metadata("rths.test", {"toml": dump_toml(defn), "digest": digest(defn)})
    return rec


def probe_link(session, test_id: str, count: int, spacing: float = 0.005, *, budget: float = 30.0,
               site: str = "experimental") -> dict:
    """Round trips to an experimental site (its echo of PROBE messages), before the test.

    First the echo path is confirmed (probes every 50 ms until one comes back: the subscriptions
    take a moment to reach the peers); then ``count`` probes, one in flight at a time, ``spacing``
    apart, each given up after a second, the whole within ``budget`` seconds.  Returns the samples
    (ms) and their statistics (:func:`rths.analysis.stability.link_stats`).
    """
    from rths.analysis.stability import link_stats
    from rths.bus.messages import Probe, encode_probe

    pub = session.declare_publisher(key(test_id, "numerical", lab_stream("probe", site)))
    echo = Inbox(session, key(test_id, site, "probe"))
    decode = Decoder(site)
    rtt, lost = [], 0

    def one(i: int, timeout: float) -> float | None:
        t0 = time.monotonic_ns()
        pub.put(encode_probe(i, i & 0xFFFFFFFF, t_ns=t0))
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            data = echo.get(left)
            msg = decode(data) if data is not None else None
            if isinstance(msg, Probe) and msg.k == i:
                return (time.monotonic_ns() - msg.t_ns) * 1e-9
        return None

    try:
        end = time.monotonic() + budget
        warm = 0
        while one(-1 - warm, 0.05) is None:   # the echo path is not up yet
            warm += 1
            if time.monotonic() > end:
                return {"link": None, "rtt_ms": [], "lost": count}
        for i in range(count):
            if time.monotonic() > end:
                break
            r = one(i, 1.0)
            if r is None:
                lost += 1
            else:
                rtt.append(r)
            time.sleep(spacing)
    finally:
        echo.close()
        pub.undeclare()
    if len(rtt) < 2:
        return {"link": None, "rtt_ms": [], "lost": lost}
    stats = link_stats(rtt, lost=lost)
    return {"link": stats.as_dict(), "rtt_ms": [1e3 * r for r in rtt], "lost": lost}


def _run(defn, model: NumericalModel, session, watch, commands: _Commands, say, recorder, start: dict) -> int:
    from rths.sites.distributed.shadow import Aborted, ShadowSite
    from rths.sites.loop.composite import CompositeSite

    splitting, why_split = labs_k_exp(defn, start.get("models") or {"experimental": start.get("model")})
    if np.any(splitting):   # the integrator built again with the labs' specimen stiffness
        model = build_numerical(defn, splitting)
    sub = model.substructure
    policy = start.get("policy", {}).get("name", "lockstep")
    columns = interface_columns(defn)
    # one shadow per lab; several labs are one composite site behind the loop's seam
    shadows = {lab: ShadowSite(session, defn.test.name, len(columns[lab]), watch=watch,
                               link_timeout=defn.sites.link_timeout_s + (1.0 if defn.realtime else 5.0),
                               abort=commands.abort, site=site_id(lab)) for lab in lab_names(defn)}
    shadow = shadows[None] if None in shadows else CompositeSite(shadows, columns)
    site, clock = shadow, Lockstep()
    if policy == "predicted":
        models = start.get("models") or {"experimental": start.get("model")}
        predicted = {lab: _predicted_site(lab_view(defn, lab), shadows[lab], models[site_id(lab)], sub.n_steps)
                     for lab in lab_names(defn)}
        site = predicted[None] if None in predicted else CompositeSite(predicted, columns)
        # paced by sleeping (a late wake-up is absorbed by the lab's playout delay): never spins; behind,
        # it catches up rather than drift behind the lab's clock
        clock = Periodic(defn.dt, spin=0.0, catch_up=True, start_at=start["policy"]["t0"])
    last = [time.monotonic()]

    def progress(k: int, total: int) -> None:
        now = time.monotonic()
        if now - last[0] > 0.25:
            last[0] = now
            say({"state": "running", "k": int(k), "n": int(total)})

    t0 = time.monotonic()
    missing = 0
    scheduling = LoopScheduling("numerical", scheduling_plan(defn.scheduling, "numerical", defn.realtime),
                                helper_tids=(recorder.thread_id,) if recorder is not None else ())
    try:
        with scheduling:   # the session and the recorder are open: their threads stay at normal priority
            run = run_hybrid(sub, site, clock, progress=progress, abort=commands.abort,
                             on_step=_recorder_hook(recorder, model, defn.dt, commands) if recorder else None)
        state = "void" if run.void else "completed"
        reason = run.void_reason
        if site is not shadow:   # the measurements came a round trip after their predictions
            missing = site.finish(run.steps, timeout=defn.sites.link_timeout_s)
            run = site.measured_record(run)
            if missing and state == "completed":
                state, reason = "aborted", f"{missing} measurements never came back over the link"
    except Aborted as exc:
        run, state, reason = None, "aborted", str(exc)
    except LinkSilentError as exc:
        run, state, reason = None, "aborted", str(exc)
    finally:
        shadow.close()
    wall = time.monotonic() - t0
    body: dict = {"state": "finished", "outcome": state, "reason": reason, "wall_s": wall,
                  "realtime": scheduling.grant.as_dict(), "k_exp": {"N_per_m": splitting, "why": why_split}}
    if run is not None:
        if run.void and run.void_reason and run.void_reason.startswith("aborted"):
            body["outcome"], body["reason"] = "aborted", commands.abort_reason or run.void_reason
        body["steps"] = run.steps
        body["criteria"] = criteria(defn, model, run) if body["outcome"] != "aborted" else {}
        body["predicted_steps"] = sum(sh.predicted_steps for sh in shadows.values())
        body["late_daq"] = sum(sh.late_steps for sh in shadows.values())
        if site is not shadow:
            errors = {site_id(lab): p.smith.model_error for lab, p in predicted.items()}
            known = [e for e in errors.values() if isinstance(e, float) and e == e]
            body["smith_model_error"] = errors["experimental"] if None in predicted else max(known, default=None)
            if defn.labs:
                body["smith_model_errors"] = errors
        if recorder is not None:
            recorder.write_metadata("rths.outcome", {"void": bool(run.void), "void_reason": run.void_reason or ""})
    if recorder is not None:   # a full queue is counted and reported, never silent
        body["recording"] = recorder.stats()
    body["security"] = security_report(defn)
    say(_json_ready(body))
    return 0 if body["outcome"] == "completed" else 1


def _predicted_site(defn, shadow, model_data: dict, n_steps: int):
    """The Smith predictor's site of one lab (``defn`` the definition the lab runs) under the
    ``predicted`` policy: its controller on the model it identified."""
    from rths.controllers.base import design_controller
    from rths.identification.siso import IdentifiedModel
    from rths.sites.distributed.predicted import PredictedSite
    from rths.sites.loop.timescale import ModelLab

    fields = {"num", "den", "delay_s", "specimen", "band_hz", "noise_rms", "dt", "meta"}
    lab_model = IdentifiedModel(**{k: v for k, v in model_data.items() if k in fields})
    c = defn.controller
    controller = design_controller(c.name, defn.dt, model=lab_model, options=dict(c.options))
    return PredictedSite(shadow, ModelLab(controller, lab_model, defn.dt), n_steps)


def _recorder_hook(recorder, model: NumericalModel, dt: float, commands=None):
    """Per step: the trial sent, the response, the measurement received (never waits on I/O)."""
    x_ref = model.x_reference

    from rths.sites.lab.safety import RecorderWatch

    watch = RecorderWatch(recorder)

    def on_step(k, trial, xm, fm, u, response, truth):  # noqa: ARG001 - the lab records the command
        if not (k & 255) and commands is not None and not commands.abort.is_set():   # never run unrecorded
            why = watch.check(k)
            if why is not None:
                commands.abort_reason = why
                commands.abort.set()
        t = k * dt
        recorder.log_trial(k, t, *trial)
        recorder.log_response(k, t, response, None if x_ref is None else x_ref[k])
        if truth is None:
            recorder.log_daq(k, t + dt, xm, fm)
        else:
            recorder.log_daq(k, t + dt, xm, fm, truth[0], truth[1])

    return on_step


def _json_ready(value):
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value
