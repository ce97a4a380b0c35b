"""A statistical model of one direction of a network link: one-way delays, loss, stalls.

:class:`WanProfile` (pydantic) is one direction's statistics: a delay with normal jitter, a
mixture of modes (multimodal delay: route changes, queueing regimes), or an empirical sample of
measured delays; loss (datagram transport only); spikes (the link stalls for ``S`` ms every ``T``
s or at given times); a seed.  Loadable from TOML or JSON (:meth:`WanProfile.load`).
:class:`LinkChannel` turns the arrival time of a message into its delivery time (or None when
lost).  The emulated WAN relays (:mod:`rths.sites.distributed.wan`) apply it to real sockets; the
in-process link simulation (:mod:`rths.sites.loop.link_sim`) to the messages of a simulated clock.

On a byte stream (TCP) data cannot be lost and must stay in order: the delivery time of a chunk is
``max(previous delivery, arrival + drawn delay)`` (head-of-line blocking, as on a real TCP path).
"""

from __future__ import annotations

import bisect
import json
import math
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from rths.errors import UserError

__all__ = ["WanMode", "WanSpike", "WanProfile", "LinkChannel"]


class WanMode(BaseModel):
    """One mode of a multimodal delay: normal with mean ``delay_ms`` and std ``jitter_ms``."""

    model_config = ConfigDict(extra="forbid")
    delay_ms: float = Field(ge=0)
    jitter_ms: float = Field(default=0.0, ge=0)
    weight: float = Field(default=1.0, gt=0)


class WanSpike(BaseModel):
    """The link stalls for ``delay_ms``: messages arriving then wait until it resumes.

    Every ``every_s`` seconds (first at ``every_s``), and/or at the times ``at_s`` (seconds
    from the start of the link).
    """

    model_config = ConfigDict(extra="forbid")
    delay_ms: float = Field(gt=0)
    every_s: float | None = Field(default=None, gt=0)
    at_s: list[float] = Field(default_factory=list)

    @model_validator(mode="after")
    def _when(self):
        if self.every_s is None and not self.at_s:
            raise ValueError("a spike needs every_s (period, s) or at_s (times, s)")
        if any(t < 0 for t in self.at_s):
            raise ValueError("spike times at_s must be >= 0 seconds from the start")
        return self


class WanProfile(BaseModel):
    """Statistics of one direction of an emulated link (one-way delays, like netem's).

    Attributes
    ----------
    delay_ms, jitter_ms : float
        Mean one-way delay and its standard deviation (``distribution="normal"``).
    distribution : {"normal", "mixture", "empirical", "constant"}
        ``normal`` draws ``N(delay_ms, jitter_ms)``; ``mixture`` draws a mode of ``modes`` by
        weight, then its normal; ``empirical`` resamples ``samples_ms`` (measured delays);
        ``constant`` is ``delay_ms`` exactly.  Draws below zero are clipped to zero.
    modes : list of WanMode
        For ``mixture``.
    samples_ms : list of float
        For ``empirical``.
    loss : float
        Probability that a datagram is dropped (UDP only; a TCP relay rejects it).
    spikes : list of WanSpike
        Stalls of the link.
    seed : int
        Seed of the draws (each direction and connection gets its own stream from it).
    """

    model_config = ConfigDict(extra="forbid")
    delay_ms: float = Field(default=0.0, ge=0)
    jitter_ms: float = Field(default=0.0, ge=0)
    distribution: Literal["normal", "mixture", "empirical", "constant"] = "normal"
    modes: list[WanMode] = Field(default_factory=list)
    samples_ms: list[float] = Field(default_factory=list)
    loss: float = Field(default=0.0, ge=0, lt=1)
    spikes: list[WanSpike] = Field(default_factory=list)
    seed: int = 0

    @model_validator(mode="after")
    def _consistent(self):
        if self.distribution == "mixture" and not self.modes:
            raise ValueError("distribution 'mixture' needs modes = [{delay_ms, jitter_ms, weight}, ...]")
        if self.distribution == "empirical":
            if len(self.samples_ms) < 2:
                raise ValueError("distribution 'empirical' needs samples_ms, at least 2 measured delays (ms)")
            if any(not (math.isfinite(v) and v >= 0) for v in self.samples_ms):
                raise ValueError("samples_ms must be finite delays >= 0 ms")
        return self

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def load(cls, path) -> WanProfile:
        """Read a profile from a TOML (``.toml``) or JSON file; errors name the file and field."""
        import tomllib

        p = Path(path)
        try:
            text = p.read_text()
        except OSError as exc:
            raise UserError(f"--wan-profile {p}: cannot read ({exc.strerror})") from None
        try:
            data = tomllib.loads(text) if p.suffix.lower() == ".toml" else json.loads(text)
        except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
            raise UserError(f"--wan-profile {p}: not valid {'TOML' if p.suffix.lower() == '.toml' else 'JSON'} ({exc})") from None
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            err = exc.errors()[0]
            where = ".".join(str(v) for v in err["loc"]) or "profile"
            raise UserError(f"--wan-profile {p}: {where}: {err['msg']}") from None

    @classmethod
    def round_trip(cls, rtt_ms: float, rtt_jitter_ms: float = 0.0, **kw) -> WanProfile:
        """One direction of a link whose round trip is ``rtt_ms +/- rtt_jitter_ms``.

        Half the delay each way; jitter ``rtt_jitter_ms / sqrt(2)`` each way, so that the sum
        of two independent directions has the requested standard deviation.
        """
        return cls(delay_ms=rtt_ms / 2.0, jitter_ms=rtt_jitter_ms / math.sqrt(2.0), **kw)

    # -- the requested distribution (before clipping at zero) --------------------------------
    def _components(self) -> list[tuple[float, float, float]]:
        if self.distribution == "mixture":
            total = sum(m.weight for m in self.modes)
            return [(m.weight / total, m.delay_ms, m.jitter_ms) for m in self.modes]
        if self.distribution == "constant":
            return [(1.0, self.delay_ms, 0.0)]
        return [(1.0, self.delay_ms, self.jitter_ms)]

    def mean_ms(self) -> float:
        """Mean of the requested one-way delay (ms)."""
        if self.distribution == "empirical":
            return float(np.mean(self.samples_ms))
        return sum(w * mu for w, mu, _ in self._components())

    def quantile_ms(self, q: float) -> float:
        """Quantile ``q`` in (0, 1) of the requested one-way delay (ms)."""
        from scipy import optimize, stats

        if not 0 < q < 1:
            raise ValueError(f"q must be in (0, 1), got {q!r}")
        if self.distribution == "empirical":
            return float(np.quantile(self.samples_ms, q))
        comps = self._components()
        if all(sd == 0 for _, _, sd in comps) and len(comps) == 1:
            return comps[0][1]

        def cdf(x):
            return sum(w * (stats.norm.cdf(x, mu, sd) if sd > 0 else float(x >= mu)) for w, mu, sd in comps) - q

        lo = min(mu - 10 * sd for _, mu, sd in comps) - 1.0
        hi = max(mu + 10 * sd for _, mu, sd in comps) + 1.0
        return float(optimize.brentq(cdf, lo, hi, xtol=1e-9))


class LinkChannel:
    """One direction of a link as a model: arrival time in, delivery time out.

    Parameters
    ----------
    profile : WanProfile
    ordered : bool
        A byte stream (TCP): delivery no earlier than the previous delivery.
    lossy : bool
        Apply ``profile.loss`` (datagrams only).
    stream : int
        Which random stream of the profile's seed (directions and connections differ).
    t0 : float
        Start of the link (s, same clock as the arrival times): spikes are timed from it.
    """

    def __init__(self, profile: WanProfile, *, ordered: bool, lossy: bool = False, stream: int = 0,
                 t0: float = 0.0) -> None:
        if ordered and lossy and profile.loss > 0:
            raise ValueError("loss applies to datagrams only: a byte stream (TCP) cannot lose data without "
                             "corrupting it; use the UDP relay for loss")
        self.profile = profile
        self.ordered = bool(ordered)
        self.lossy = bool(lossy)
        self.t0 = float(t0)
        self.rng = np.random.default_rng(np.random.SeedSequence([int(profile.seed) & 0xFFFFFFFF, int(stream)]))
        comps = profile._components()
        self._w = np.array([c[0] for c in comps])
        self._cw = np.cumsum(self._w)[:-1].tolist()
        self._mu = np.array([c[1] for c in comps]) * 1e-3
        self._sd = np.array([c[2] for c in comps]) * 1e-3
        self._samples = np.array(profile.samples_ms) * 1e-3
        self._last = -math.inf
        self.delivered = 0
        self.lost = 0

    def draw(self) -> float:
        """One drawn one-way delay (s), before the stream-order and spike constraints."""
        p = self.profile
        if p.distribution == "empirical":
            return float(self._samples[self.rng.integers(self._samples.size)])
        i = 0 if self._w.size == 1 else bisect.bisect_right(self._cw, self.rng.random())
        d = self._mu[i] + (self._sd[i] * self.rng.standard_normal() if self._sd[i] > 0 else 0.0)
        return max(0.0, float(d))

    def stall_end(self, t: float) -> float:
        """The time the link resumes if a spike stalls it at ``t`` (``t`` itself otherwise)."""
        rel = t - self.t0
        end = t
        for sp in self.profile.spikes:
            s = sp.delay_ms * 1e-3
            starts = list(sp.at_s)
            if sp.every_s is not None and rel >= sp.every_s:
                starts.append(math.floor(rel / sp.every_s) * sp.every_s)
            for st in starts:
                if st <= rel < st + s:
                    end = max(end, self.t0 + st + s)
        return end

    def delivery(self, arrival: float) -> float | None:
        """Delivery time of a message arriving at ``arrival`` (s), or None if it is lost."""
        if self.lossy and self.profile.loss > 0 and self.rng.random() < self.profile.loss:
            self.lost += 1
            return None
        t = self.stall_end(arrival) + self.draw()
        if self.ordered:
            t = max(t, self._last)
            self._last = t
        self.delivered += 1
        return t
