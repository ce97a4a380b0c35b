"""``ShadowSite``: the numerical site's stand-in for an experimental site across a zenoh link.

OpenFresco's *shadow experimental site* (Schellenberg, Mahin & Fenves 2009): to the hybrid loop
it is an :class:`~rths.seams.ExperimentalSite` like any other; underneath, ``set_trial``
publishes a TRIAL message and ``get_daq`` waits for the DAQ message of that step from the
:class:`~rths.sites.distributed.actor.ActorSite` that serves the real one.  The numerical site blocks (it
never spins): it waits on a queue fed by a zenoh callback, in slices, watching the experimental
site's liveliness token and the coordinator's abort between them.
"""

from __future__ import annotations

import logging
import math
import threading
import time

import numpy as np
import zenoh

from rths.bus.messages import Daq, Decoder, encode_trial
from rths.bus.sequence import SequenceChecker
from rths.bus.zenoh import Inbox, LivelinessWatch, key, lab_stream
from rths.errors import LinkSilentError
from rths.seams import NO_DEADLINE

__all__ = ["ShadowSite", "Aborted"]

log = logging.getLogger(__name__)


class Aborted(RuntimeError):
    """The coordinator aborted the test (the reason is the message)."""


class ShadowSite:
    """An experimental site reached over zenoh (the numerical site's side of the link).

    Parameters
    ----------
    session : zenoh.Session
        Connected to the experimental site.
    test_id : str
        Key expressions ``rths/<test_id>/...``.
    n_actuators : int
    watch : LivelinessWatch
        Liveliness of the other sites (the experimental site leaving aborts the wait).
    link_timeout : float
        Seconds without the awaited measurement before the link counts as silent.
    abort : threading.Event, optional
        Set (with :attr:`abort_reason`) when the coordinator aborts.
    site : str
        The experimental site's id: ``experimental``, or ``experimental.<lab>`` in a test with
        several labs (its keys, and its name in every message about it).
    """

    def __init__(self, session: zenoh.Session, test_id: str, n_actuators: int, *, watch: LivelinessWatch,
                 link_timeout: float = 5.0, abort: threading.Event | None = None, site: str = "experimental") -> None:
        self.n_actuators = int(n_actuators)
        self.site = site
        self._pub = session.declare_publisher(key(test_id, "numerical", lab_stream("trial", site)),
                                              congestion_control=zenoh.CongestionControl.BLOCK,
                                              priority=zenoh.Priority.REAL_TIME, express=True)
        # the loop thread itself waits in the handler: zenoh's receiving thread wakes it directly
        self._daq = Inbox(session, key(test_id, site, "daq"), recv=True)
        self._watch = watch
        self.link_timeout = float(link_timeout)
        self.abort = abort or threading.Event()
        self.abort_reason = "aborted by the coordinator"
        self._decode = Decoder(site)
        self.sequence = SequenceChecker(bits=32)
        self.reset()

    # ------------------------------------------------------------------ ExperimentalSite
    def reset(self, period: float = 0.0) -> None:  # noqa: ARG002 - the experimental site holds the clock
        zero = 0.0 if self.n_actuators == 1 else np.zeros(self.n_actuators)
        self.void = False
        self.void_reason: str | None = None
        self.command = None
        self.late = False
        self.latency = math.nan
        self._truth = None
        self._seq = 0
        self._last_seq: int | None = None
        self._sent_ns: dict[int, int] = {}
        self._early: dict[int, Daq] = {}
        self.predicted_steps = 0
        self.late_steps = 0
        self._zero = zero

    def set_trial(self, k: int, xd, vd=None, ad=None, aux=None) -> None:
        self._seq += 1
        t = time.monotonic_ns()
        self._sent_ns[k] = t
        self._pub.put(encode_trial(k, self._seq, xd, vd, ad, aux))

    def get_daq(self, k: int, deadline: float = NO_DEADLINE):
        msg = self._early.pop(k, None) or self._wait(k, deadline)
        t_sent = self._sent_ns.pop(k, None)
        self.latency = (time.monotonic_ns() - t_sent) * 1e-9 if t_sent is not None else math.nan
        one = self.n_actuators == 1
        conv = (lambda v: v[0]) if one else np.array
        self.command = conv(msg.ctrl)
        self._truth = None if msg.true_x is None else (conv(msg.true_x), conv(msg.true_f))
        self.late = msg.late
        self.predicted_steps += msg.predicted
        self.late_steps += msg.late
        if msg.void:
            self.void = True
            self.void_reason = self.void_reason or f"the {self.site} site stopped the test at step {k}"
        return conv(msg.xm), conv(msg.fm)

    def truth(self):
        return self._truth

    def poll(self) -> list[Daq]:
        """The measurements that arrived, without waiting (sequence-checked, in arrival order)."""
        out = []
        while (data := self._daq.try_get()) is not None:
            msg = self._decode(data)
            if isinstance(msg, Daq) and self.sequence.accept(msg.seq, self._last_seq):
                self._last_seq = msg.seq
                out.append(msg)
        return out

    def check_link(self, k: int) -> None:
        """LinkSilentError if the experimental site left; Aborted if the coordinator aborted."""
        if self.abort.is_set():
            raise Aborted(self.abort_reason)
        self._watch.update()
        if self.site in self._watch.gone:
            raise LinkSilentError(f"the {self.site} site left (its liveliness token is gone) at step {k}")

    def close(self) -> None:
        self._daq.close()
        try:
            self._pub.undeclare()
        except zenoh.ZError:
            pass

    # ------------------------------------------------------------------ waiting
    def _wait(self, k: int, deadline: float) -> Daq:
        """Block until the DAQ of step ``k``; LinkSilentError when the link goes quiet."""
        silent = time.monotonic() + self.link_timeout
        end = min(silent, deadline)
        while True:
            data = self._daq.get(min(0.1, max(0.0, end - time.monotonic())))
            if data is not None:
                msg = self._decode(data)
                if not isinstance(msg, Daq):
                    continue
                if not self.sequence.accept(msg.seq, self._last_seq):
                    continue   # stale or duplicated: never replayed
                self._last_seq = msg.seq
                if msg.k == k:
                    return msg
                if msg.k > k:
                    self._early[msg.k] = msg
                continue
            if self.abort.is_set():
                raise Aborted(self.abort_reason)
            self._watch.update()
            if self.site in self._watch.gone:
                raise LinkSilentError(f"the {self.site} site left (its liveliness token is gone) at step {k}")
            now = time.monotonic()
            if now >= end:
                if now >= silent:
                    raise LinkSilentError(f"no measurement of step {k} from the {self.site} site for "
                                          f"{self.link_timeout:g} s: the link is silent")
                raise TimeoutError(f"the measurement of step {k} missed its deadline")
