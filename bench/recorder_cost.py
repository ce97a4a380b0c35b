"""Benchmark: what recording to MCAP costs the control loop, and which recorder design to use.

A periodic loop (sleep until 150 us before each tick, then spin: the loop of the real-time sites)
logs four messages per step (trial, command, daq, timing; one actuator) through each design:

``none``           no recording: the baseline, measured in the same run
``mcap-thread``    the python ``mcap`` Writer with ``json.dumps`` in a writer thread; the loop
                   only appends a tuple to a bounded deque
``foxglove-loop``  foxglove-sdk's Rust MCAP writer called from the loop itself (``Channel.log`` of
                   bytes the loop encodes; the loop also finishes a chunk every 100 ms)
``protobuf-loop``  the same with protobuf messages built and serialised in the loop
``recorder``       :class:`rths.sites.recording.recorder.Recorder`: a bounded deque, a writer thread that
                   encodes JSON and calls the Rust writer, yielding every 32 messages
``recorder-process`` :class:`rths.sites.recording.recorder.ProcessRecorder` (what the sites use): the same
                   deque; a thread pickles batches down a pipe to a child process that encodes and
                   writes (the child's CPU is not in the loop process's figure)

Designs run in interleaved segments (``--rounds`` x ``--segment`` s each) so that the machine's
load falls on all of them alike.  For each: the loop-side cost of the four calls per step
(p50/p99/p99.9/max), the tick lateness (p50/p99/max, ticks later than one period), drops and the
CPU the process used beyond the baseline.  Then ``--realtime`` seconds at 1024 Hz with both
recorders against ``none``, interleaved in 10 s blocks: drops and added lateness (with the p99 of
each block, to show how much of a difference is the machine's noise).

    nice -n 10 python bench/recorder_cost.py [--rate 4096] [--rounds 3] [--segment 4] [--realtime 60]

Prints the figures and writes ``bench/results/recorder_cost.json``.
"""

from __future__ import annotations

import argparse
import collections
import gc
import json
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from rths.sites.recording.recorder import SCHEMAS, ProcessRecorder, Recorder

LEAD = 150e-6   # sleep until this long before the tick, then spin


class _McapThread:
    """Design (a): python mcap Writer + json.dumps, fed by a bounded deque from the loop."""

    def __init__(self, path):
        from mcap.writer import CompressionType, Writer

        self.f = open(path, "wb")
        self.w = Writer(self.f, compression=CompressionType.ZSTD)
        self.w.start(profile="rths", library="bench")
        self.ids = []
        for s in ("trial", "command", "daq", "timing"):
            sid = self.w.register_schema(name=SCHEMAS[s]["title"], encoding="jsonschema",
                                         data=json.dumps(SCHEMAS[s]).encode())
            self.ids.append(self.w.register_channel(topic=f"/bench/{s}", message_encoding="json", schema_id=sid))
        self.q = collections.deque()
        self.dropped = 0
        self.stop = threading.Event()
        self.th = threading.Thread(target=self._run, daemon=True)
        self.th.start()

    def put(self, item):
        if len(self.q) >= 1 << 18:
            self.dropped += 1
        else:
            self.q.append(item)

    def _run(self):
        names = (("k", "t", "xd", "vd", "ad"), ("k", "t", "ctrl"), ("k", "t", "xm", "fm"),
                 ("k", "t", "lateness", "latency", "late", "predicted"))
        q, w = self.q, self.w
        while True:
            stopping = self.stop.is_set()
            n = 0
            while q:
                item = q.popleft()
                c = item[0]
                ns = int(item[2] * 1e9)
                w.add_message(self.ids[c], log_time=ns, publish_time=ns,
                              data=json.dumps(dict(zip(names[c], item[1:]))).encode())
                n += 1
                if n % 32 == 0:
                    time.sleep(0)
            if stopping and not q:
                return
            self.stop.wait(0.005)

    def close(self):
        self.stop.set()
        self.th.join()
        self.w.finish()
        self.f.close()


class _FoxgloveLoop:
    """Design (b): the Rust writer called from the loop with bytes the loop encodes."""

    def __init__(self, path, proto: bool = False):
        import foxglove
        from foxglove.mcap import MCAPWriteOptions

        self.ctx = foxglove.Context()
        self.w = foxglove.open_mcap(path, context=self.ctx, writer_options=MCAPWriteOptions(compression_threads=0))
        self.dropped = 0
        self.last_flush = time.perf_counter()
        if proto:
            self.msgs, schemas = _protobuf_types()
            self.ch = [foxglove.Channel(f"/bench/{s}", message_encoding="protobuf", schema=schemas[s],
                                        context=self.ctx).base for s in ("trial", "command", "daq", "timing")]
        else:
            self.ch = [foxglove.Channel(f"/bench/{s}", schema=SCHEMAS[s], context=self.ctx).base
                       for s in ("trial", "command", "daq", "timing")]

    def flush_if_due(self, now):
        if now - self.last_flush >= 0.1:
            self.w.flush()
            self.last_flush = now

    def close(self):
        self.w.close()


def _protobuf_types():
    """Protobuf message classes for the four streams, built at run time (no protoc needed)."""
    import foxglove
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fdp = descriptor_pb2.FileDescriptorProto(name="rths_bench.proto", package="rths", syntax="proto3")
    D = descriptor_pb2.FieldDescriptorProto
    spec = {"Trial": [("k", D.TYPE_INT64, 0), ("t", D.TYPE_DOUBLE, 0), ("xd", D.TYPE_DOUBLE, 1),
                      ("vd", D.TYPE_DOUBLE, 1), ("ad", D.TYPE_DOUBLE, 1)],
            "Command": [("k", D.TYPE_INT64, 0), ("t", D.TYPE_DOUBLE, 0), ("ctrl", D.TYPE_DOUBLE, 1)],
            "Daq": [("k", D.TYPE_INT64, 0), ("t", D.TYPE_DOUBLE, 0), ("xm", D.TYPE_DOUBLE, 1),
                    ("fm", D.TYPE_DOUBLE, 1)],
            "LoopTiming": [("k", D.TYPE_INT64, 0), ("t", D.TYPE_DOUBLE, 0), ("lateness", D.TYPE_DOUBLE, 0),
                           ("latency", D.TYPE_DOUBLE, 0), ("late", D.TYPE_BOOL, 0), ("predicted", D.TYPE_BOOL, 0)]}
    for name, fields in spec.items():
        m = fdp.message_type.add(name=name)
        for i, (fname, ftype, rep) in enumerate(fields, 1):
            m.field.add(name=fname, number=i, type=ftype,
                        label=D.LABEL_REPEATED if rep else D.LABEL_OPTIONAL)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fdp)
    fds = descriptor_pb2.FileDescriptorSet(file=[fdp]).SerializeToString()
    classes, schemas = [], {}
    for s, name in zip(("trial", "command", "daq", "timing"), spec):
        classes.append(message_factory.GetMessageClass(pool.FindMessageTypeByName(f"rths.{name}")))
        schemas[s] = foxglove.Schema(name=f"rths.{name}", encoding="protobuf", data=fds)
    return classes, schemas


def run_segment(design: str, rate: float, seconds: float, folder: Path) -> dict:
    """One segment of the periodic loop with ``design``; per-step cost and tick lateness (s)."""
    dt = 1.0 / rate
    n = int(seconds * rate)
    path = folder / f"{design}-{time.monotonic_ns()}.mcap"
    rec = fox = mt = None
    if design in ("recorder", "recorder-process"):
        kind = Recorder if design == "recorder" else ProcessRecorder
        rec = kind(path, "bench", dt=dt, streams=("trial", "command", "daq", "timing"))
    elif design == "mcap-thread":
        mt = _McapThread(path)
    elif design in ("foxglove-loop", "protobuf-loop"):
        fox = _FoxgloveLoop(path, proto=design == "protobuf-loop")
    late = np.empty(n)
    cost = np.empty(n)
    pc = time.perf_counter
    cpu0 = time.process_time()
    gc.collect()
    gc.disable()
    t0 = pc() + 0.005
    xd = vd = ad = 0.0
    for k in range(n):
        tick = t0 + k * dt
        rest = tick - pc() - LEAD
        if rest > 0:
            time.sleep(rest)
        while pc() < tick:
            pass
        s = pc()
        lat = s - tick
        late[k] = lat
        t = k * dt
        xd = 1e-3 * (k % 977) / 977.0   # values that change every step
        u, xm, fm = xd * 1.01, xd * 0.99, 5000.0 * xd
        if rec is not None:
            rec.log_trial(k, t, xd, vd, ad)
            rec.log_command(k, t, u)
            rec.log_daq(k, t, xm, fm)
            rec.log_timing(k, t, lat)
        elif mt is not None:
            mt.put((0, k, t, xd, vd, ad))
            mt.put((1, k, t, u))
            mt.put((2, k, t, xm, fm))
            mt.put((3, k, t, lat, None, False, False))
        elif fox is not None:
            ns = int(t * 1e9)
            c = fox.ch
            if design == "foxglove-loop":
                c[0].log(b'{"k":%d,"t":%r,"xd":[%r],"vd":[%r],"ad":[%r]}' % (k, t, xd, vd, ad), ns)
                c[1].log(b'{"k":%d,"t":%r,"ctrl":[%r]}' % (k, t, u), ns)
                c[2].log(b'{"k":%d,"t":%r,"xm":[%r],"fm":[%r]}' % (k, t, xm, fm), ns)
                c[3].log(b'{"k":%d,"t":%r,"lateness":%r,"latency":null,"late":false,"predicted":false}'
                         % (k, t, lat), ns)
            else:
                T, C, Dq, L = fox.msgs
                c[0].log(T(k=k, t=t, xd=[xd], vd=[vd], ad=[ad]).SerializeToString(), ns)
                c[1].log(C(k=k, t=t, ctrl=[u]).SerializeToString(), ns)
                c[2].log(Dq(k=k, t=t, xm=[xm], fm=[fm]).SerializeToString(), ns)
                c[3].log(L(k=k, t=t, lateness=lat).SerializeToString(), ns)
            fox.flush_if_due(s)
        cost[k] = pc() - s
    loop_cpu = time.process_time() - cpu0
    gc.enable()
    t_close = pc()
    dropped = 0
    for w in (rec, mt, fox):
        if w is not None:
            w.close()
            dropped = w.stats()["dropped"] if hasattr(w, "stats") else getattr(w, "dropped", 0)
    close_s = pc() - t_close
    size = path.stat().st_size if path.exists() else 0
    path.unlink(missing_ok=True)
    return {"late": late, "cost": cost, "dropped": dropped, "cpu_s": loop_cpu, "wall_s": n * dt,
            "close_s": close_s, "bytes": size}


def _summary(parts: list[dict], dt: float) -> dict:
    late = np.concatenate([p["late"] for p in parts]) * 1e6
    cost = np.concatenate([p["cost"] for p in parts]) * 1e6
    wall = sum(p["wall_s"] for p in parts)
    pct = lambda a, q: float(np.percentile(a, q))  # noqa: E731
    return {
        "steps": int(late.size),
        "cost_per_step_us": {"p50": pct(cost, 50), "p99": pct(cost, 99), "p99.9": pct(cost, 99.9),
                             "max": float(cost.max())},
        "lateness_us": {"p50": pct(late, 50), "p99": pct(late, 99), "p99.9": pct(late, 99.9),
                        "max": float(late.max())},
        "ticks_late_over_one_period": int(np.sum(late > dt * 1e6)),
        "percent_ticks_late_over_one_period": float(100 * np.mean(late > dt * 1e6)),
        "steps_costing_over_budget": int(np.sum(cost > dt * 1e6)),
        "dropped": int(sum(p["dropped"] for p in parts)),
        "cpu_percent": float(100 * sum(p["cpu_s"] for p in parts) / wall),
        "mcap_bytes_per_s": float(sum(p["bytes"] for p in parts) / wall),
        "close_s_max": float(max(p["close_s"] for p in parts)),
        "block_lateness_p99_us": [pct(p["late"] * 1e6, 99) for p in parts],
    }


def compare(designs, rate, rounds, segment, folder) -> dict:
    parts = {d: [] for d in designs}
    for r in range(rounds):
        for d in designs:
            print(f"  round {r + 1}/{rounds}: {d} ({segment:.0f} s at {rate:.0f} Hz)", file=sys.stderr, flush=True)
            parts[d].append(run_segment(d, rate, segment, folder))
    res = {d: _summary(p, 1.0 / rate) for d, p in parts.items()}
    base = res["none"]["cost_per_step_us"]["p50"]
    for d, s in res.items():   # the loop's own work (perf_counter, the values) is in the baseline
        if d != "none":
            s["cost_per_message_us_p50_over_baseline"] = (s["cost_per_step_us"]["p50"] - base) / 4
    return res


def _print(title: str, res: dict, budget_us: float) -> None:
    print(f"\n{title} (budget {budget_us:.0f} us per step)")
    print(f"{'design':<16} {'cost/step p50':>13} {'p99':>7} {'p99.9':>7} {'max':>8}  "
          f"{'late p50':>8} {'p99':>7} {'p99.9':>7} {'max':>8} {'>1 period':>9} {'drops':>5} {'cpu%':>5} {'us/msg':>6}")
    for d, s in res.items():
        c, l_ = s["cost_per_step_us"], s["lateness_us"]
        print(f"{d:<16} {c['p50']:13.2f} {c['p99']:7.1f} {c['p99.9']:7.1f} {c['max']:8.0f}  "
              f"{l_['p50']:8.1f} {l_['p99']:7.0f} {l_['p99.9']:7.0f} {l_['max']:8.0f} "
              f"{s['ticks_late_over_one_period']:9d} {s['dropped']:5d} {s['cpu_percent']:5.1f} "
              f"{s.get('cost_per_message_us_p50_over_baseline', 0.0):6.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=4096.0, help="loop rate of the design comparison (Hz)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of the comparison")
    ap.add_argument("--segment", type=float, default=4.0, help="seconds per design per round")
    ap.add_argument("--realtime", type=float, default=60.0, help="seconds of the 1024 Hz run (0: skip)")
    ap.add_argument("--switch-interval", type=float, default=1e-4, help="sys.setswitchinterval (s)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "recorder_cost.json"))
    args = ap.parse_args(argv)
    # the sites run with a 100 us GIL switch interval (rths.cli.site): measure the recorder
    # as they use it (--switch-interval 0.005 gives Python's default)
    sys.setswitchinterval(args.switch_interval)
    designs = ["none", "mcap-thread", "foxglove-loop", "protobuf-loop", "recorder", "recorder-process"]
    try:   # protobuf is not an rths dependency: the design that needs it is measured where it is installed
        import google.protobuf  # noqa: F401
    except ImportError:
        designs.remove("protobuf-loop")
        print("protobuf is not installed: the protobuf-loop design is skipped (pip install protobuf)",
              file=sys.stderr, flush=True)
    out = {"machine": platform.node(), "cpus": os.cpu_count(), "load_avg_at_start": os.getloadavg(),
           "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "messages_per_step": 4, "rate_hz": args.rate, "switch_interval_s": args.switch_interval,
               "rounds": args.rounds, "segment_s": args.segment}
    with tempfile.TemporaryDirectory(prefix="rths-recorder-bench-") as tmp:
        print(f"design comparison at {args.rate:.0f} Hz ...", file=sys.stderr, flush=True)
        out["designs"] = compare(designs, args.rate, args.rounds, args.segment, Path(tmp))
        _print(f"designs at {args.rate:.0f} Hz, 4 messages per step", out["designs"], 1e6 / args.rate)
        if args.realtime > 0:
            blocks = max(1, int(round(args.realtime / 10.0)))
            print(f"real-time run: 1024 Hz, {blocks} x 10 s with and without the recorder ...",
                  file=sys.stderr, flush=True)
            out["realtime_1024hz"] = compare(["none", "recorder", "recorder-process"], 1024.0, blocks,
                                             args.realtime / blocks, Path(tmp))
            out["realtime_1024hz"]["seconds_each"] = args.realtime
            _print(f"real-time 1024 Hz, {args.realtime:.0f} s each", {k: v for k, v in out["realtime_1024hz"].items()
                                                                  if k != "seconds_each"}, 1e6 / 1024)
    out["load_avg_at_end"] = os.getloadavg()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
