"""Real-time scheduling of a loop thread: what it gets, what it leaves alone, what it refuses.

Real system calls, checked from the kernel's side (``/proc``, ``sched_getscheduler``); the
refusal runs in a child process without CAP_SYS_NICE and with RLIMIT_RTPRIO 0 (``setpriv``), as a
user's laptop is.  Where this machine itself refuses SCHED_FIFO the tests that need it skip.
"""

import json
import os
import shutil
import subprocess
import sys
import threading
import time

import pytest

from rths.sites.loop.scheduling import LoopScheduling, SchedulingPlan, cpu_plan, fifo_allowed, thread_policy

ALLOWED, WHY = fifo_allowed(80)
needs_fifo = pytest.mark.skipif(not ALLOWED, reason=f"SCHED_FIFO not allowed here: {WHY}")


@needs_fifo
def test_the_loop_thread_gets_fifo_and_threads_it_starts_do_not():
    """SCHED_FIFO | SCHED_RESET_ON_FORK on the calling thread only: a thread it starts inside
    begins at normal priority (a thread inherits its creator's policy otherwise), and on exit
    everything is as before."""
    before = (thread_policy(), os.sched_getaffinity(0))
    plan = SchedulingPlan(priority=41, cpus=(0,), window_s=5.0)
    with LoopScheduling("numerical", plan) as grant:
        assert thread_policy() == ("SCHED_FIFO", 41) and os.sched_getaffinity(0) == {0}
        assert os.sched_getscheduler(0) & os.SCHED_RESET_ON_FORK
        child = {}
        t = threading.Thread(target=lambda: child.update(p=thread_policy()))
        t.start()
        t.join()
        assert child["p"] == ("SCHED_OTHER", 0)
        with open(f"/proc/self/task/{grant.thread}/stat") as fh:   # the kernel's view: rt_priority, policy
            assert fh.read().rsplit(")", 1)[1].split()[37:39] == ["41", str(os.SCHED_FIFO)]
        assert grant.as_dict()["policy"] == "SCHED_FIFO" and grant.cpus == [0]
    assert (thread_policy(), os.sched_getaffinity(0)) == before


@needs_fifo
def test_a_loop_that_never_blocks_is_demoted_by_the_watchdog():
    """This kernel has no real-time throttling: a FIFO loop that spins owns its core.  The
    watchdog puts it back to normal priority once it ran more than its share of a window."""
    plan = SchedulingPlan(priority=41, window_s=0.4, busy_limit=0.8, mlock=False, dma_latency=False)
    with LoopScheduling("numerical", plan) as grant:
        end = time.monotonic() + 1.5
        while time.monotonic() < end and grant.demoted is None:
            pass
        assert grant.demoted and "ran" in grant.demoted
        assert thread_policy() == ("SCHED_OTHER", 0) and grant.as_dict()["policy"] == "SCHED_OTHER"


@needs_fifo
def test_a_loop_that_blocks_keeps_its_priority():
    plan = SchedulingPlan(priority=41, window_s=0.4, busy_limit=0.8, mlock=False, dma_latency=False)
    with LoopScheduling("numerical", plan) as grant:
        end = time.monotonic() + 1.2
        while time.monotonic() < end:
            time.sleep(0.001)
        assert grant.demoted is None and thread_policy() == ("SCHED_FIFO", 41)


_CHILD = """
import json, sys
from rths.sites.loop.scheduling import LoopScheduling, SchedulingPlan
out = {}
with LoopScheduling("experimental", SchedulingPlan(priority=80)) as g:
    out["auto"] = g.as_dict()
try:
    with LoopScheduling("experimental", SchedulingPlan(priority=80, mode="fifo")):
        pass
except Exception as exc:
    out["fifo"] = f"{type(exc).__name__}: {exc}"
print(json.dumps(out))
"""


@pytest.mark.skipif(shutil.which("setpriv") is None, reason="no setpriv to drop CAP_SYS_NICE")
def test_where_fifo_is_not_allowed_one_line_says_how_to_allow_it():
    """Without CAP_SYS_NICE and with RLIMIT_RTPRIO 0: ``auto`` runs at normal priority and says
    why and how to allow it (ulimit -r, limits.conf, setcap); ``fifo`` refuses with the same."""
    cmd = ["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice", "sh", "-c",
           f"ulimit -r 0 && exec {sys.executable} -c '{_CHILD}'"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    if out.returncode != 0 and "setpriv" in out.stderr:
        pytest.skip(f"setpriv cannot drop the capability here: {out.stderr.strip()}")
    got = json.loads(out.stdout.strip().splitlines()[-1])
    auto = got["auto"]
    assert auto["policy"] == "SCHED_OTHER" and auto["mlock"] is False
    for text in (auto["why"], got["fifo"]):
        assert "not allowed" in text and "ulimit -r 80" in text and "limits.conf" in text and "setcap cap_sys_nice+ep" in text
    assert got["fifo"].startswith("UserError")
    assert "normal priority" in auto["why"]


def test_off_leaves_the_thread_alone_and_the_plan_is_checked():
    before = thread_policy()
    with LoopScheduling("numerical", SchedulingPlan(mode="off", off_reason="lockstep")) as grant:
        assert thread_policy() == before and grant.why == "lockstep"
    with pytest.raises(ValueError, match="priority"):
        SchedulingPlan(priority=0)
    with pytest.raises(ValueError, match="helper_priority"):
        SchedulingPlan(priority=50, helper_priority=50)
    with pytest.raises(ValueError, match="mode"):
        SchedulingPlan(mode="rt")


def test_the_cpu_plan_keeps_the_lab_and_the_numerical_site_apart():
    assert cpu_plan("numerical", 1) is None
    two = {s: cpu_plan(s, 2) for s in ("numerical", "experimental", "emulator")}
    assert two["numerical"] != two["experimental"]
    four = {s: cpu_plan(s, 4) for s in ("numerical", "experimental", "emulator")}
    assert len({four[s] for s in four}) == 3 and (0,) not in four.values()   # CPU 0 for everything else
