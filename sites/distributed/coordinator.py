"""The coordinator: the life of a test across its sites (propose -> validate -> execute).

As in NEES's NTCP (Pearlman et al. 2004) and UI-SimCor (Kwon, Elnashai & Spencer 2008), nothing
moves before every site has agreed to the same test: the coordinator *proposes* the test
definition (with its digest), each site checks it against its own limits (the experimental site
identifies its plant and designs its controller meanwhile) and answers *accepted* or *refused*
with reasons; only when every site accepted does it send *start*.  Readiness is seen through the
sites' liveliness tokens, and a site that disappears ends the test.  Every state change is kept
with its time, and the run ends in one final state: ``completed``, ``aborted`` or ``void``.

A test with several labs (``[experimental.<lab>]``) has the sites ``numerical`` and
``experimental.<lab>`` for each lab: the proposal, the start, a stop and the abort reach all of
them; a refusal at any lab stops all before anything moves; the pre-test check measures every
link and judges them with the coupled model of every interface
(:func:`rths.sites.distributed.link_check.coupled_lab_margins`); a stop at any site is relayed to
every other (the labs are not linked to each other), and the outcome names the first site that
stopped the test and why.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from rths.bus.messages import COMMAND, STATUS, Control, Decoder, encode_control
from rths.bus.zenoh import Inbox, LivelinessWatch, key
from rths.config.definition import TestDefinition, digest, dump_toml

__all__ = ["Coordinator", "RunOutcome"]

log = logging.getLogger(__name__)

SITES = ("numerical", "experimental")


@dataclass
class RunOutcome:
    """What the coordinator saw of a test."""

    state: str = "aborted"
    reason: str | None = None
    criteria: dict = field(default_factory=dict)
    loop: dict = field(default_factory=dict)
    reports: dict = field(default_factory=dict)      # each site's final status
    accepted: dict = field(default_factory=dict)     # each site's answer to the proposal
    link: dict = field(default_factory=dict)         # the pre-test check of a real-time test
    events: list = field(default_factory=list)       # (seconds since start, site, state, detail)
    realtime: dict = field(default_factory=dict)     # each site's loop scheduling (what it got)
    tracking: dict = field(default_factory=dict)     # multi-rate: J1-J3, J2_true at the actuator's rate
    timing: dict | None = None                       # real time: did it hold (rths.analysis.timing)
    k_exp: dict | None = None                        # the numerical site's operator splitting


class Coordinator:
    """Drive one test: propose, collect the answers, start, follow, collect the reports.

    Parameters
    ----------
    defn : TestDefinition
    session : zenoh.Session
        Connected to both sites.
    on_event : callable, optional
        ``on_event(site, state, body)`` for every status a site sends (progress display).
    """

    def __init__(self, defn: TestDefinition, session: zenoh.Session, *,
                 on_event: Callable[[str, str, dict], None] | None = None) -> None:
        from rths.config.multisite import site_ids

        self.defn = defn
        self.session = session
        tid = defn.test.name
        #: the test's sites: the numerical one and every lab (``experimental`` or ``experimental.<lab>``)
        self.sites = ("numerical", *site_ids(defn))
        self.labs = self.sites[1:]
        self._cmd = session.declare_publisher(key(tid, "coordinator", "command"))
        self._token = session.liveliness().declare_token(key(tid, "coordinator", "alive"))
        self._status = {site: Inbox(session, key(tid, site, "status")) for site in self.sites}
        self.watch = LivelinessWatch(session, tid, sites=self.sites)
        self._decode = Decoder("sites")
        self._on_event = on_event
        self._t0 = time.monotonic()
        self.outcome = RunOutcome()
        self._seq = 0
        self._departed: set[str] = set()

    def close(self) -> None:
        for inbox in self._status.values():
            inbox.close()
        self.watch.close()
        for decl in (self._cmd, self._token):
            try:
                decl.undeclare()
            except zenoh.ZError:
                pass

    # ------------------------------------------------------------------ messages
    def command(self, name: str, **body) -> None:
        """Send a command to every site (and keep it in the events)."""
        self._seq += 1
        self._cmd.put(encode_control(COMMAND, 0, self._seq, {"command": name, **body}))
        self._event("coordinator", name, body.get("reason"))

    def _event(self, site: str, state: str, detail=None, at: float | None = None) -> None:
        t = time.monotonic() - self._t0 if at is None else at
        self.outcome.events.append((round(t, 4), site, state, detail))

    def elapsed(self) -> float:
        """Seconds since the coordinator started (the clock of :attr:`RunOutcome.events`)."""
        return time.monotonic() - self._t0

    def note(self, site: str, state: str, detail=None, *, at: float | None = None) -> None:
        """Add an event of another actor (a fault injector) to the run's events."""
        self._event(site, state, detail, at)

    def _note_departures(self) -> None:
        """A site whose liveliness token went away is an event, at the time it went."""
        for site, t in list(self.watch.gone.items()):
            if site not in self._departed:
                self._departed.add(site)
                self._event(site, "gone", "its liveliness token is gone", at=t - self._t0)

    def _next_status(self, site: str, timeout: float) -> dict | None:
        data = self._status[site].get(timeout)
        if data is None:
            return None
        msg = self._decode(data)
        if not isinstance(msg, Control) or msg.kind != STATUS:
            return None
        body = msg.body
        state = body.get("state", "?")
        if state != "running" and not (state == "identifying" and "k" in body):   # not the progress reports
            self._event(site, state, body.get("reason") or body.get("reasons"))
        if self._on_event is not None:
            self._on_event(site, state, body)
        return body

    def _await(self, want: set[str], timeout: float, sites=None) -> dict[str, dict]:
        """The first status in ``want`` from each site; a site that leaves or times out is missing."""
        sites = self.sites if sites is None else sites
        got: dict[str, dict] = {}
        end = time.monotonic() + timeout
        # with several labs a stop at one site reaches the others through the coordinator: the
        # labs are not connected to each other (each only to the numerical site and to it)
        relay = bool(self.defn.labs) and "finished" in want
        while len(got) < len(sites) and time.monotonic() < end:
            for site in sites:
                if site in got:
                    continue
                body = self._next_status(site, 0.05)
                if body is not None and body.get("state") in want:
                    got[site] = body
                if relay and body is not None and _stopped(body):
                    self._relay_abort(site, body.get("reason") or body.get("outcome"))
            self.watch.update()
            self._note_departures()
            gone = [s for s in sites if s in self.watch.gone and s not in got]
            if gone:  # the others notice too and report: give them a moment
                if relay:
                    self._relay_abort(gone[0], "left (its liveliness token is gone)")
                end = min(end, self.watch.gone[gone[0]] + (10.0 if relay else 5.0))
                if all(s in got or s in self.watch.gone for s in sites):
                    break
        return got

    def _relay_abort(self, site: str, why) -> None:
        """Abort every site once, naming the site that stopped the test and why."""
        if not getattr(self, "_relayed", False):
            self._relayed = True
            self.command("abort", reason=f"{site}: {why}")

    # ------------------------------------------------------------------ the life of a test
    def run(self, *, ready_timeout: float = 60.0, accept_timeout: float = 900.0, run_timeout: float | None = None) -> RunOutcome:
        """The whole life cycle; the outcome's ``state`` is the run's final state."""
        out = self.outcome
        if not self.watch.wait_for(self.sites, ready_timeout):
            missing = sorted(set(self.sites) - self.watch.alive)
            out.state, out.reason = "aborted", f"sites not up within {ready_timeout:g} s: {', '.join(missing)}"
            return out
        self._event("coordinator", "sites up")
        self.command("propose", digest=digest(self.defn), test=dump_toml(self.defn))
        answers = self._await({"accepted", "refused"}, accept_timeout)
        out.accepted = answers
        refused = [f"{site}: " + "; ".join(b.get("reasons", [])) for site, b in answers.items() if b["state"] == "refused"]
        missing = [s for s in self.sites if s not in answers]
        if refused or missing:
            out.state = "aborted"
            out.reason = "refused: " + " | ".join(refused) if refused else \
                f"no answer to the proposal from {', '.join(missing)} (left or timed out)"
            self.command("abort", reason=out.reason)
            return out
        n_steps = int(answers["numerical"]["n_steps"])
        policy = {"name": "lockstep"}
        if self.defn.realtime:
            try:
                policy = self._pre_test_check(answers)
            except Exception as exc:  # noqa: BLE001 - a refused policy (or a check that failed): nothing moved yet
                out.state, out.reason = "aborted", str(exc)
                self.command("abort", reason=out.reason)
                return out
        models = {lab: (answers[lab].get("model") or {}).get("data") for lab in self.labs}
        extra = {"models": models} if self.defn.labs else {}
        self.command("start", n_steps=n_steps, mode=self.defn.test.mode, rate_hz=self.defn.rate_hz,
                     policy=policy, model=models.get("experimental"), **extra)
        if run_timeout is None:   # a lockstep run over CAN goes at about 5000 steps/s; leave room
            ratio = min(_views(self.defn).values(), key=lambda v: v.ratio).ratio
            slow = policy.get("pace", 1) / ratio if policy.get("name") == "continuous" else 1.0
            run_timeout = 120.0 + n_steps * (self.defn.dt * 3 * slow if self.defn.realtime else 2e-3)
        reports = self._await({"finished"}, run_timeout)
        out.reports = reports
        self._conclude(reports)
        self.command("exit")
        return out

    def _pre_test_check(self, answers: dict) -> dict:
        """Measure the link, compute the partition's critical delay, decide the policy.

        Refuses (``PolicyRefused``, one line naming the policies that would work) a real-time
        coupling predicted unstable, unless the test says ``force``.  Returns the policy the sites
        run, with its parameters from the measured link.
        """
        from rths.analysis.stability import check_policy, link_stats, recommend_policy
        from rths.sites.distributed.link_check import lab_margin, policy_parameters

        link = self.defn.link
        self.command("probe", count=link.probes)
        got = self._await({"probed"}, 60.0 * len(self.labs), sites=("numerical",))
        probed = got.get("numerical")
        if self.defn.labs:
            return self._pre_test_check_labs(answers, probed)
        if not probed or not probed.get("rtt_ms"):
            raise RuntimeError("the link could not be measured (no probe came back)")
        rtt = [v * 1e-3 for v in probed["rtt_ms"]]
        stats = link_stats(rtt, lost=int(probed.get("lost", 0)))
        margin = lab_margin(self.defn, answers["experimental"].get("model"))
        advice = recommend_policy(margin, stats, safety_s=link.safety_ms * 1e-3, step_s=self.defn.dt,
                                  extrapolation_limit=link.extrapolation_limit)
        self.outcome.link = {"round_trip": stats.as_dict(), "critical_round_trip_ms": margin.link_delay_s * 1e3,
                             "margin_ms": advice.margin_s * 1e3, "allowed": list(advice.allowed), "advice": advice.text,
                             "policy": link.policy, "forced": bool(link.force and link.policy not in advice.allowed)}
        self._event("coordinator", "link", advice.text)
        if self._on_event is not None:
            self._on_event("coordinator", "link", {"reason": advice.text})
        check_policy(link.policy, advice, force=link.force)
        policy = policy_parameters(self.defn, stats)
        if policy["name"] == "predicted":   # both clocks start at one agreed (wall-clock) time
            policy["t0"] = time.time() + 3.0
        return policy

    def _pre_test_check_labs(self, answers: dict, probed: dict | None) -> dict:
        """The pre-test check of several links: each measured, the critical delays from the
        coupled model of every interface and every lab's model, the policy from the worst link."""
        from rths.analysis.stability import check_policy, link_stats
        from rths.sites.distributed.link_check import coupled_lab_margins, multisite_advice, policy_parameters

        link = self.defn.link
        links = {}
        for site in self.labs:
            one = ((probed or {}).get("links") or {}).get(site) or {}
            if not one.get("rtt_ms"):
                raise RuntimeError(f"the link to {site} could not be measured (no probe came back)")
            links[site] = link_stats([v * 1e-3 for v in one["rtt_ms"]], lost=int(one.get("lost", 0)))
        margins = coupled_lab_margins(self.defn, {site: answers[site].get("model") for site in self.labs},
                                      {site: s.p99_s for site, s in links.items()})
        advice = multisite_advice(margins, links, safety_s=link.safety_ms * 1e-3, step_s=self.defn.dt,
                                  extrapolation_limit=link.extrapolation_limit)
        worst = max(links, key=lambda site: links[site].p99_s)
        self.outcome.link = {"round_trip": links[worst].as_dict(), "links": {s: v.as_dict() for s, v in links.items()},
                             "critical_round_trip_ms": margins.measured.link_delay_s * 1e3,
                             "critical": margins.as_dict(), "margin_ms": advice.margin_s * 1e3,
                             "allowed": list(advice.allowed), "advice": advice.text, "policy": link.policy,
                             "forced": bool(link.force and link.policy not in advice.allowed)}
        self._event("coordinator", "link", advice.text)
        if self._on_event is not None:
            self._on_event("coordinator", "link", {"reason": advice.text})
        check_policy(link.policy, advice, force=link.force)
        policy = policy_parameters(_views(self.defn)[worst], links[worst])
        if policy["name"] == "predicted":   # every clock starts at one agreed (wall-clock) time
            policy["t0"] = time.time() + 3.0
        return policy

    def _conclude(self, reports: dict[str, dict]) -> RunOutcome:
        if self.defn.labs:
            return self._conclude_labs(reports)
        out = self.outcome
        num, exp = reports.get("numerical") or {}, reports.get("experimental") or {}
        self.watch.update()
        out.loop = _loop_figures(num, exp)   # a site that left reports nothing: the other's figures stand
        if self._missing_report(reports):
            return out
        out.realtime = {site: body["realtime"] for site, body in reports.items() if body.get("realtime")}
        outcomes = {num["outcome"], exp["outcome"]}
        if "aborted" in outcomes:
            out.state = "aborted"
            out.reason = exp["reason"] if exp["outcome"] == "aborted" else num["reason"]
        elif "void" in outcomes:
            out.state = "void"
            out.reason = exp["reason"] if exp["outcome"] == "void" else num["reason"]
        else:
            out.state = "completed"
        out.criteria = dict(num.get("criteria") or {})
        if out.criteria.get("J2_floor") is None and exp.get("J2_floor") is not None:
            out.criteria["J2_floor"] = exp["J2_floor"]
        # multi-rate: the tracking criteria at the actuator's rate, from the lab's own record (the
        # numerical site sees the actuator only at its steps)
        out.tracking = dict(exp.get("tracking") or {})
        out.timing = exp.get("timing_verdict")
        out.k_exp = num.get("k_exp")
        return out

    def _missing_report(self, reports: dict[str, dict]) -> bool:
        """A site sent no final report: the run is aborted, naming it (gone first), and every
        site told; False when every site reported."""
        missing = [s for s in self.sites if s not in reports]
        if not missing:
            return False
        gone = [s for s in missing if s in self.watch.gone]
        site = (gone or missing)[0]
        why = "left (its liveliness token is gone)" if gone else "sent no final report"
        self.outcome.state, self.outcome.reason = "aborted", f"the {site} site {why}"
        self.command("abort", reason=self.outcome.reason)
        return True

    def _conclude_labs(self, reports: dict[str, dict]) -> RunOutcome:
        """The outcome of a test with several labs: the first site that stopped it and why, the
        criteria per interface and for the whole test, each lab's loop."""
        from rths.analysis.criteria import with_floors

        out = self.outcome
        self.watch.update()
        self._note_departures()
        first = self._first_stop()
        if not self._missing_report(reports):
            outcomes = {r["outcome"] for r in reports.values()}
            out.state = "aborted" if "aborted" in outcomes else "void" if "void" in outcomes else "completed"
            if out.state != "completed":
                site, reason = first or next((s, r.get("reason")) for s, r in reports.items()
                                             if r["outcome"] != "completed")
                out.reason = f"{site}: {reason}"
        num = reports.get("numerical") or {}
        out.criteria = dict(num.get("criteria") or {})
        if out.criteria.get("interfaces"):   # a lab behind a CAN wire computed its own floor
            from rths.config.multisite import lab_of

            with_floors(out.criteria, {lab_of(self.defn, s): (reports.get(s) or {}).get("J2_floor") for s in self.labs})
        labs = {s: _lab_loop(reports.get(s) or {}) for s in self.labs}
        out.loop = {
            "steps": int(num.get("steps", 0)),
            "late_targets": sum(v["late_targets"] for v in labs.values()),
            "predicted_steps": sum(v["predicted_steps"] for v in labs.values()),
            "missed_cycles": sum(v["missed_cycles"] for v in labs.values()),
            "latency_us": _worst(labs, "latency_us"),
            "tick_lateness_us": _worst(labs, "tick_lateness_us"),
            "wall_s": num.get("wall_s"),
            "policy": next((v["policy"] for v in labs.values() if v["policy"]), None),
            "held_steps": sum(v["held_steps"] for v in labs.values()),
            "slowdown": max((v["slowdown"] for v in labs.values() if v["slowdown"]), default=None),
            "smith_model_error": num.get("smith_model_error"),
            "sites": labs,
        }
        out.realtime = {site: body["realtime"] for site, body in reports.items() if body.get("realtime")}
        out.k_exp = num.get("k_exp")
        # multi-rate: each lab's tracking at its actuator's rate; real time: the worst lab's verdict
        out.tracking = {s: dict(t) for s in self.labs if (t := (reports.get(s) or {}).get("tracking"))}
        verdicts = {s: v for s in self.labs if (v := (reports.get(s) or {}).get("timing_verdict"))}
        if verdicts:
            rank = {"held": 0, "degraded": 1, "lost": 2}
            worst = max(verdicts, key=lambda s: rank.get(verdicts[s]["verdict"], 2))
            out.timing = {**verdicts[worst], "why": f"{worst}: {verdicts[worst]['why']}", "sites": verdicts}
        return out

    def _first_stop(self) -> tuple[str, str] | None:
        """The first site that stopped the test (gone, stopping, or finished other than completed)."""
        for _, site, state, detail in sorted(self.outcome.events, key=lambda e: e[0]):
            if site == "coordinator":
                continue
            if state == "gone":
                return site, "left (its liveliness token is gone)"
            if state in ("stopping", "finished") and detail:
                report = self.outcome.reports.get(site) or {}
                if report.get("outcome", "aborted") != "completed":
                    return site, detail
        return None

def _loop_figures(num: dict, exp: dict) -> dict:
    """The loop's figures from the sites' final reports (either may be empty: a killed site sends
    none, and then the steps are the ones the surviving site ran)."""
    timing = exp.get("timing") or {}
    steps = num.get("steps") if num.get("steps") is not None else exp.get("steps", 0)
    return {
        "steps": int(steps or 0),
        "steps_by": "numerical" if num.get("steps") is not None else "experimental" if exp.get("steps") else None,
        "late_targets": int(exp.get("late_targets", 0)),
        "predicted_steps": int(exp.get("predicted_steps", 0)),
        "missed_cycles": int(timing.get("missed_cycles", 0)),
        "latency_us": exp.get("link_latency_us") or {"p50": None, "p99": None, "max": None},
        "latency_kind": exp.get("link_latency_kind", "round trip"),
        "tick_lateness_us": timing.get("lateness_us"),
        "can_latency_us": timing.get("latency_us"),
        "wall_s": num.get("wall_s"),
        "policy": exp.get("policy"),
        "held_steps": int(exp.get("held_steps") or 0),
        "slowdown": exp.get("slowdown"),
        "late_data": exp.get("late_data"),
        "smith_model_error": num.get("smith_model_error"),
    }


def _stopped(body: dict) -> bool:
    """A status that says its site stopped the test (a soft stop begun, or a final report other
    than completed)."""
    state = body.get("state")
    return state == "stopping" or (state == "finished" and body.get("outcome") not in (None, "completed"))


def _views(defn) -> dict:
    from rths.config.multisite import lab_views

    return lab_views(defn)


def _lab_loop(report: dict) -> dict:
    """One lab's loop figures from its final report."""
    timing = report.get("timing") or {}
    return {"steps": int(report.get("steps", 0)), "outcome": report.get("outcome"),
            "late_targets": int(report.get("late_targets", 0)), "predicted_steps": int(report.get("predicted_steps", 0)),
            "missed_cycles": int(timing.get("missed_cycles", 0)), "missed_percent": timing.get("missed_percent"),
            "latency_us": report.get("link_latency_us") or {"p50": None, "p99": None, "max": None},
            "tick_lateness_us": timing.get("lateness_us"), "can_latency_us": timing.get("latency_us"),
            "policy": report.get("policy"), "held_steps": int(report.get("held_steps") or 0),
            "slowdown": report.get("slowdown"), "late_data": report.get("late_data")}


def _worst(labs: dict, key: str) -> dict | None:
    """The worst lab's percentiles of ``key`` (largest p99)."""
    values = [v[key] for v in labs.values() if v.get(key) and v[key].get("p99") is not None]
    return max(values, key=lambda d: d["p99"]) if values else None
