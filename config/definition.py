"""Test definitions: one TOML file says what a hybrid test is, for every site.

A test definition names the structure and its integrator, the ground motion, the controller (and
its model, or how the experimental site identifies one), the experimental setup (emulated in
process, or CAN nodes behind a bus URL), the mode (lockstep or real time) and rate, and where the
sites listen.  Every site reads the same file (the coordinator sends its digest with the
proposal), checks it against its own limits, and answers before anything moves.  Unknown or wrong
fields are errors that name the field and the fix (pydantic).

Example (``examples/vrths_case1.toml``)::

    [test]
    name = "vrths-case1"
    mode = "realtime"          # or "lockstep"
    rate_hz = 1024

    [structure]
    kind = "vrths"
    case = 1
    integrator = "rk4"

    [record]
    name = "elcentro"          # or a PEER .AT2 / two-column .csv file
    scale = 0.4

    [controller]
    name = "model-based-fffb"  # designed from a model identified at the experimental site

    [experimental]
    setup = "can"              # or "emulated" (the plant in the experimental site's process)
    bus = "udp:"
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, field_validator, model_validator

from rths.config.loader import read_toml_file, validation_message
from rths.config.registry import BUILT_INTO_SITES, structure_kinds, structure_plugin
from rths.errors import UserError, did_you_mean

__all__ = ["TestDefinition", "load_test", "parse_test", "default_test", "dump_toml", "digest",
           "apply_overrides"]

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class TestSection(_Section):
    """``[test]``: name (the test id on the wire), mode, rate, duration."""

    name: str = "vrths-case1"
    mode: Literal["realtime", "lockstep"] = "realtime"
    # the seed's experiments run in one process unless they ask for the distributed sites
    # (rths.experiments); every other test runs through them
    sites: Literal["distributed"] = "distributed"
    rate_hz: float | None = Field(None, gt=0, description="the numerical site's rate (default: chosen for the "
                                     "structure and the lab's clock, rths.config.rates)")
    duration_s: float | None = Field(None, gt=0, description="keep the first S seconds of the record")

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not _ID.match(v):
            raise ValueError("use 1-64 letters, digits, '-', '_' or '.', starting with a letter or digit")
        return v

    @field_validator("rate_hz")
    @classmethod
    def _rate(cls, v: float | None) -> float | None:
        if v is not None and not (math.isfinite(v) and 64.0 <= v <= 65536.0):
            raise ValueError("give a loop rate between 64 and 65536 Hz (the benchmark runs at 4096)")
        return v


class StructureSection(_Section):
    """``[structure]``: the numerical substructure (a vRTHS benchmark case, an OpenSees model, or
    the three-storey building of the MR damper test, :mod:`rths.experiments.mr_damper`)."""

    kind: str = Field("vrths", description="vrths, opensees, or a plug-in's kind (rths.config.registry)")
    case: int = Field(1, ge=1, le=4, strict=True)
    damping: float | None = Field(None, gt=0, lt=1, description="a plug-in building's modal damping ratio (0.02)")
    integrator: str | dict | None = Field(None, description='default "rk4" (vrths); the script\'s own (opensees)')
    k_exp: float | Literal["auto"] = Field("auto", description="operator splitting: the stiffness (N/m) that carries "
                                           "the measured force across each numerical step; auto: the specimen "
                                           "stiffness the lab identified (0: the force is held)")
    # an OpenSees model (rths.structures.opensees): the script and the interface DOFs
    opensees: str | None = None
    interface: list[list[int]] | None = None
    record_dofs: list[list[int]] | None = Field(None, alias="record")
    ground_motion_dof: int | None = Field(None, ge=1, le=6)

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    @field_validator("kind")
    @classmethod
    def _known_kind(cls, v: str) -> str:
        kinds = (*BUILT_INTO_SITES, *structure_kinds())
        if v not in kinds:
            raise ValueError(f"unknown structure kind {v!r}{did_you_mean(v, kinds)}; choose from: {', '.join(kinds)}")
        return v

    @field_validator("k_exp")
    @classmethod
    def _k_exp(cls, v):
        if v != "auto" and not (math.isfinite(v) and v >= 0):
            raise ValueError('give a stiffness in N/m >= 0, or "auto" (the specimen stiffness the lab identifies)')
        return v

    @model_validator(mode="after")
    def _kind(self) -> StructureSection:
        if self.opensees is not None and self.kind == "vrths":
            self.kind = "opensees"
        if self.kind == "opensees" and not self.opensees:
            raise ValueError('kind = "opensees" needs opensees = "model.py" (the openseespy script)')
        if self.damping is not None and "structure.damping" not in _extras(self.kind):
            raise ValueError(f"damping is the modal damping of a plug-in building ({_kinds_taking('structure.damping')}), "
                             f"not of kind = {self.kind!r}; remove it")
        return self


def _extras(kind: str) -> frozenset[str]:
    """The fields only the plug-in of ``kind`` takes (none for a kind built into the sites)."""
    plugin = structure_plugin(kind)
    return frozenset() if plugin is None else plugin.extras


def _kinds_taking(name: str) -> str:
    """``kind = "a"`` (or several) of the plug-ins that take the field ``name``."""
    kinds = [k for k in structure_kinds() if name in _extras(k)]
    return " or ".join(f"kind = {k!r}" for k in kinds) or "no structure kind"


class RecordSection(_Section):
    """``[record]``: the ground motion."""

    name: str = "elcentro"
    scale: float = Field(0.4, gt=0)
    units: Literal["g", "m/s2"] | None = None

    @field_validator("scale")
    @classmethod
    def _scale(cls, v: float) -> float:
        if not (math.isfinite(v) and 0 < v <= 10):
            raise ValueError("give a positive scale factor up to 10 (the benchmark uses 0.4)")
        return v


def known_controller(name: str, also: str = "") -> str:
    """``name`` if it is a registered controller; else the error that lists them (and ``also``)."""
    from rths.controllers.base import available

    names = available()
    if name not in names:
        raise ValueError(f"unknown controller {name!r}{did_you_mean(name, names)}; choose one of: {', '.join(names)}{also}")
    return name


class ControllerSection(_Section):
    """``[controller]``: the outer-loop controller and its model."""

    name: str = "model-based-fffb"
    options: dict[str, Any] = Field(default_factory=dict)
    model: str | None = Field(None, description="an identified model file; default: identify at the experimental site")

    @field_validator("name")
    @classmethod
    def _known(cls, v: str) -> str:
        return known_controller(v)


class IdentificationSection(_Section):
    """``[identification]``: how the experimental site identifies its plant before the test."""

    duration_s: float = Field(40.0, gt=0, le=600)
    amplitude_m: float = Field(0.4e-3, gt=0, le=5e-3)
    band_hz: tuple[float, float] = (0.1, 100.0)
    orders: tuple[int, int] = (0, 5)
    fit_band_hz: tuple[float, float] = (0.25, 80.0)
    seed: int = Field(12345, ge=0)
    current_A: float | None = Field(None, ge=0, description="an MR damper specimen: the current it runs at "
                                       "(default 1 A)")

    @model_validator(mode="after")
    def _bands(self) -> IdentificationSection:
        for name in ("band_hz", "fit_band_hz"):
            lo, hi = getattr(self, name)
            if not 0 < lo < hi:
                raise ValueError(f"{name}: give [low, high] with 0 < low < high, got [{lo}, {hi}]")
        if not 0 <= self.orders[0] < self.orders[1] <= 12:
            raise ValueError(f"orders: give [numerator, denominator] with 0 <= num < den <= 12, got {list(self.orders)}")
        return self


class SpecimenSection(_Section):
    """``[experimental] specimen``: a physical specimen beyond the benchmark's (the MR damper)."""

    kind: Literal["mr_damper"] = "mr_damper"
    params: Literal["large-scale"] = "large-scale"


class DriverSection(_Section):
    """``[experimental.driver]``: the MR damper's current driver (its own CAN node)."""

    node_id: int = Field(2, ge=1, le=127)
    time_constant: float = Field(0.025, gt=0, le=1, description="s, first-order current response")
    rated_current: float = Field(2.5, gt=0, le=20, description="A, the driver's current limit")
    setpoint_range: float = Field(5.0, gt=0, le=40, description="A, set-points beyond the rating over-drive")


class ExperimentalSection(_Section):
    """``[experimental]``: the setup, its noise seed, and the test's limits."""

    setup: Literal["can", "emulated"] = "can"
    bus: str = "udp:"
    emulator: bool = Field(True, description="rths run starts the emulator process (false: nodes are already on the bus)")
    emulator_config: str | None = None
    nodes: list[int] | None = None
    seed: int = Field(0, ge=0, le=2 ** 32 - 1)
    noise: bool = True
    perturbed_seed: int | None = Field(None, ge=0)
    actuator_rate_hz: float | None = Field(None, gt=0, description="the lab's loop rate, a multiple of test.rate_hz "
                                              "(default: test.rate_hz when the test sets it, else 1024)")
    stroke_m: float = Field(7e-3, gt=0)
    velocity_mps: float = Field(0.3, gt=0)
    force_N: float = Field(8900.0, gt=0)
    heartbeat_timeout_s: float = Field(0.5, gt=0)
    # On a machine with fewer idle cores than busy processes a clock that spins its whole period
    # starves the numerical site (2 cores: the lab's clock, the emulator and the numerical site).
    spin_us: float = Field(400.0, ge=0, le=1e6, description="the lab's clock sleeps until this long before each "
                           "tick, then spins (1e6: spin the whole period, for a machine with a core to spare)")
    emulator_spin_us: float = Field(400.0, ge=0, le=1e6, description="the emulator polls the bus this long "
                                    "either side of the SYNC it expects, and blocks otherwise")
    specimen: SpecimenSection | None = None
    driver: DriverSection | None = None

    @model_validator(mode="after")
    def _driver(self) -> ExperimentalSection:
        if self.driver is not None and self.specimen is None:
            raise ValueError('driver: a current driver drives an MR damper; give specimen = {kind = "mr_damper"}')
        return self

    @field_validator("bus")
    @classmethod
    def _bus(cls, v: str) -> str:
        from rths.bus.can import parse_bus_url

        parse_bus_url(v)
        return v


#: a lab's name in a multi-site test: one key-expression chunk and one DNS label (it names the
#: site's zenoh keys, its files and its certificate)
_LAB_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,31}$")


class LabSection(ExperimentalSection):
    """``[experimental.<name>]``: one lab of a test with several experimental sites.

    Every field of ``[experimental]`` (its setup and bus, its emulator, seed and limits), plus
    the numerical model's DOFs it drives and, optionally, its own ``controller`` and
    ``identification`` (default: the test's ``[controller]`` and ``[identification]``).
    ``interface`` lists the floors (1-based) of a ``vrths`` structure, or the ``[node, dof]``
    pairs of an OpenSees model, in the order of the lab's actuators.
    """

    interface: list[int | list[int]] = Field(..., min_length=1, description="the numerical model's DOFs "
                                             "this lab drives: floors (vrths) or [node, dof] (opensees)")
    controller: ControllerSection | None = None
    identification: IdentificationSection | None = None


def _move_named(data, fields, where: str):
    """``data`` with its ``experimental`` table moved to ``labs`` when it holds named labs."""
    if isinstance(data, dict) and _named_tables(data.get("experimental"), fields, where):
        data = {**data, "labs": data["experimental"]}
        del data["experimental"]
    return data


def _named_tables(table, fields, where: str) -> bool:
    """True when ``table`` holds named sub-tables (``[experimental.A]``) rather than one site's
    fields; a mix of both is an error that says which form to choose."""
    if not isinstance(table, dict) or not table:
        return False
    named = [k for k, v in table.items() if k not in fields and isinstance(v, dict)]
    if named and len(named) < len(table):
        own = ", ".join(sorted(k for k in table if k not in named))
        raise ValueError(f"{where}: give either one site's fields ({own}) or named sites ([{where}.{named[0]}] ...), "
                         "not both: "
                         "with several experimental sites every field goes into the site's own table")
    return bool(named)


class LinkSection(_Section):
    """``[link]``: the time-scale policy of a real-time test and the link between the sites.

    ``policy``: ``realtime`` (the experimental site's clock, late targets extrapolated, then held,
    then the test aborts); ``continuous`` (distributed continuous testing, Mosqueda, Stojadinovic
    & Mahin 2007: the actuator moves in real time, simulation time advances as data arrives);
    ``predicted`` (a Smith predictor at the numerical site behind a jitter buffer at the lab).
    The coordinator measures the link first and refuses ``realtime`` where the partition's
    critical delay is below the link's round trip, unless ``force``.  ``wan_*`` put an emulated
    wide-area link between the sites (``rths run`` only; :mod:`rths.sites.distributed.wan`): the round trip
    (split equally between the two directions) and its jitter, in ms.
    """

    policy: Literal["realtime", "continuous", "predicted"] = "realtime"
    force: bool = False
    wan_delay_ms: float = Field(0.0, ge=0, le=5000, description="emulated round trip (ms)")
    wan_jitter_ms: float = Field(0.0, ge=0, le=5000)
    wan_loss: float = Field(0.0, ge=0, lt=1)
    wan_profile: str | None = None
    probes: int = Field(200, ge=10, le=100000)
    safety_ms: float = Field(0.0, ge=0)
    extrapolate_ms: float = Field(10.0, ge=0, description="a late target is extrapolated this long, then held")
    hold_ms: float = Field(100.0, ge=0, description="then held this long, then the test aborts")
    playout_margin_ms: float = Field(2.0, ge=0)
    extrapolation_limit: float = Field(0.6, gt=0, le=1)
    max_hold_s: float = Field(10.0, gt=0)
    pace: int | None = Field(None, ge=1, description="continuous: actuator periods per step (default: from the link)")


class SiteEndpoints(_Section):
    """Where one site listens and whom it connects to (zenoh endpoints)."""

    listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    connect: list[str] = Field(default_factory=list)

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, v: list[str]) -> list[str]:
        from rths.bus.zenoh import check_endpoint

        return [check_endpoint(ep) for ep in v]


class SitesSection(_Section):
    """``[sites]``: endpoints of the sites (defaults: loopback, ports chosen by ``rths run``); or
    ``router``: every site connects out to that zenoh router (no site listens)."""

    numerical: SiteEndpoints = Field(default_factory=SiteEndpoints)
    experimental: SiteEndpoints = Field(default_factory=SiteEndpoints)
    coordinator: SiteEndpoints = Field(default_factory=lambda: SiteEndpoints(listen=[]))
    #: ``[sites.experimental.<name>]``: each lab's endpoints in a multi-site test
    labs: dict[str, SiteEndpoints] = Field(default_factory=dict)
    router: list[str] | None = Field(None, description="every site connects out to this zenoh router (rths "
                                        "router, or a zenohd) instead of listening: labs behind firewalls")
    link_timeout_s: float = Field(5.0, gt=0, description="a peer silent this long aborts the test")

    @field_validator("router")
    @classmethod
    def _router(cls, v):
        from rths.bus.zenoh import check_endpoint

        if v is not None and not v:
            raise ValueError('give the router\'s endpoint, router = ["tcp/HOST:PORT"], or remove router')
        return None if v is None else [check_endpoint(ep) for ep in v]

    @model_validator(mode="before")
    @classmethod
    def _named(cls, data):
        return _move_named(data, SiteEndpoints.model_fields, "sites.experimental")


class SafetySection(_Section):
    """``[safety]``: the experimental site's interlocks (:mod:`rths.sites.lab.safety`).

    The targets are bounded by ``experimental.stroke_m`` and ``velocity_mps`` and by the
    acceleration and increment here; the measured force by ``force_margin`` times
    ``experimental.force_N`` (the site stops the test before the node's own force limit).  The
    energy stability indicator (Galmez & Fermandois 2020) fires when the interface's loss factor
    over ``energy_window_s`` exceeds ``energy_threshold`` with at least ``energy_min_J`` created;
    ``rest_velocity_mps`` bounds the ramp to rest after a soft abort; ``device_watchdog_ms`` is the
    CAN node's set-point watchdog (default: 20 periods, at least 50 ms, in real time; 1 s in lockstep).
    """

    energy: bool = Field(True, description="run the energy stability indicator every step")
    energy_threshold: float = Field(0.2, gt=0, le=10, description="loss factor that aborts the test")
    energy_window_s: float = Field(0.5, gt=0, le=60, description="at least one period of the first mode")
    energy_min_J: float = Field(0.05, ge=0)
    max_acceleration_mps2: float | None = Field(None, gt=0, description="largest |a_d| of a target")
    max_increment_m: float | None = Field(None, gt=0, description="largest change of x_d in one step")
    force_margin: float = Field(0.95, gt=0, le=1, description="the site stops at this share of force_N")
    rest_velocity_mps: float = Field(0.01, gt=0, le=0.3, description="ramp to rest after a soft abort")
    device_watchdog_ms: float | None = Field(None, ge=0, le=60000, description="0 leaves it off")


class SemiActiveSection(_Section):
    """``[semiactive]``: the MR damper's semi-active law, run in the numerical site; its current
    set-point travels with every trial (:mod:`rths.controllers.semiactive`)."""

    law: Literal["passive-off", "passive-on", "clipped-optimal"] = "clipped-optimal"
    command_shaping: bool = Field(False, description="over-driving and back-driving (Jiang & Christenson 2012)")
    q_drift: float = Field(1.0, gt=0, description="LQR weight on the storey drifts (10 mm) against the force (100 kN)")

    @model_validator(mode="after")
    def _shaping(self) -> SemiActiveSection:
        if self.command_shaping and self.law != "clipped-optimal":
            raise ValueError('command_shaping applies to law = "clipped-optimal" only')
        return self


class RealtimeSection(_Section):
    """``[realtime]``: the scheduling of each site's loop thread (:mod:`rths.sites.loop.scheduling`).

    ``mode``: ``auto`` (SCHED_FIFO where the system allows it, else normal priority and one line
    saying how to allow it), ``fifo`` (refuse the test where it is not allowed) or ``off``.
    ``priority``: SCHED_FIFO priority per site (the emulator's nodes and the lab's loop above the
    numerical site).  ``cpus``: ``"auto"`` (:func:`rths.sites.loop.scheduling.cpu_plan`),
    ``"none"``, or a CPU list per site.  The watchdog demotes a loop thread that ran more than
    ``busy_limit`` of a core over ``watchdog_s``.  ``spin_us``: how long the lab's clock and the
    emulator spin before each tick when their loop is SCHED_FIFO (``experimental.spin_us`` and
    ``emulator_spin_us`` apply at normal priority).  ``helper_priority``: SCHED_FIFO priority of
    the helper threads of the site processes (zenoh's runtime, the recorder's feeder) while the
    loop runs (0: normal).  ``zenoh_lowlatency``: zenoh's low-latency transport on every peer.
    ``zenoh_runtime``: the
    ``ZENOH_RUNTIME`` sizing of zenoh's runtimes (``"auto"``: one worker per runtime on a machine
    of up to 4 cores, zenoh's own default beyond).  ``switch_interval_us``: the sites' GIL switch
    interval (``sys.setswitchinterval``).
    """

    mode: Literal["auto", "fifo", "off"] = "auto"
    priority: dict[Literal["numerical", "experimental", "emulator"], int] = Field(
        default_factory=lambda: {"emulator": 82, "experimental": 80, "numerical": 70})
    cpus: Literal["auto", "none"] | dict[Literal["numerical", "experimental", "emulator"], list[int]] = "auto"
    mlock: bool = True
    dma_latency: bool = Field(True, description="hold /dev/cpu_dma_latency at 0 while the test runs")
    busy_limit: float = Field(0.9, gt=0, le=1)
    watchdog_s: float = Field(2.0, gt=0, le=60)
    spin_us: float = Field(0.0, ge=0, le=1e6, description="spin before each tick under SCHED_FIFO")
    helper_priority: int = Field(0, ge=0, le=89, description="SCHED_FIFO priority of each site's helper threads: "
                                 "zenoh's runtime and the recorder's feeder (0: normal)")
    zenoh_runtime: str = Field("auto", description='ZENOH_RUNTIME (RON), "auto" or "default"')
    zenoh_lowlatency: bool = Field(False, description="zenoh's low-latency unicast transport (QoS off) on every peer")
    switch_interval_us: float = Field(100.0, gt=0, le=1e5)

    @field_validator("priority")
    @classmethod
    def _priorities(cls, v: dict) -> dict:
        for site, p in v.items():
            if not 1 <= int(p) <= 89:
                raise ValueError(f"priority.{site} = {p}: give a SCHED_FIFO priority 1..89 (90 is the watchdog's)")
        return {"emulator": 82, "experimental": 80, "numerical": 70} | v


class SecuritySection(_Section):
    """``[security]``: mutual TLS and access control between the sites (:mod:`rths.bus.security`).

    ``certs``: the directory ``rths certs`` wrote (``<certs>/<site>/`` per site); every site then
    opens its zenoh session with its certificate, trusts only the test's CA and enforces the
    test's access rules, on ``tls/`` endpoints.  Unset: plain TCP on loopback.

    Every site logs and counts the peers it refuses (``summary.json`` ``"security"``);
    ``audit`` also counts the messages its access control drops, which zenoh reports only in a
    log line per message (allowed ones too): it costs the link latency (``bench/zenoh_log.py``),
    so keep it for lockstep tests and for probing a set-up.
    """

    certs: str | None = None
    audit: bool = Field(False, description="count the messages the access control denies (costs a log line per message)")


def _specimen_of(kind: str) -> str | None:
    plugin = structure_plugin(kind)
    return None if plugin is None else plugin.specimen


class TestDefinition(_Section):
    """A whole hybrid test (the sections above); :func:`load_test` reads one from TOML."""

    _plan: Any = PrivateAttr(default=None)

    test: TestSection = Field(default_factory=TestSection)
    structure: StructureSection = Field(default_factory=StructureSection)
    record: RecordSection = Field(default_factory=RecordSection)
    controller: ControllerSection = Field(default_factory=ControllerSection)
    identification: IdentificationSection = Field(default_factory=IdentificationSection)
    experimental: ExperimentalSection = Field(default_factory=ExperimentalSection)
    link: LinkSection = Field(default_factory=LinkSection)
    sites: SitesSection = Field(default_factory=SitesSection)
    safety: SafetySection = Field(default_factory=SafetySection)
    security: SecuritySection = Field(default_factory=SecuritySection)
    scheduling: RealtimeSection = Field(default_factory=RealtimeSection, alias="realtime")
    semiactive: SemiActiveSection | None = None
    #: ``[experimental.<name>]``: the labs of a test with several experimental sites (in this
    #: order their interfaces are the numerical model's actuator DOFs); empty: one site, ``[experimental]``
    labs: dict[str, LabSection] = Field(default_factory=dict)
    #: the folder relative paths in the file are resolved against (not written back)
    base_dir: str | None = Field(None, exclude=True)

    @model_validator(mode="before")
    @classmethod
    def _named_labs(cls, data):
        return _move_named(data, ExperimentalSection.model_fields, "experimental")

    @model_validator(mode="after")
    def _labs(self) -> TestDefinition:
        if not self.labs:
            if self.sites.labs:
                raise ValueError(f"sites.experimental.{next(iter(self.sites.labs))}: endpoints of a named lab, but the "
                                 "test has one experimental site ([experimental]); name its labs [experimental.<name>]")
            return self
        from rths.config.multisite import check_labs

        check_labs(self)
        return self

    @model_validator(mode="after")
    def _plugin(self) -> TestDefinition:
        """The structure kind's plug-in says which specimen and extra fields go with it, and checks
        (and completes) the rest (:class:`rths.config.registry.SitesPlugin`)."""
        kind = self.structure.kind
        plugin = structure_plugin(kind)
        wants = None if plugin is None else plugin.specimen
        spec = self.experimental.specimen
        if wants != (None if spec is None else spec.kind):
            specimen = wants or (spec.kind if spec is not None else "")
            owner = kind if wants else next((k for k in structure_kinds() if _specimen_of(k) == specimen), "?")
            raise ValueError(f'structure.kind = "{owner}" and experimental.specimen = {{kind = "{specimen}"}} go '
                             "together (the building's first storey is the specimen); give both or neither")
        extras = _extras(kind)
        for name, given in (("semiactive", self.semiactive is not None),
                            ("identification.current_A", self.identification.current_A is not None)):
            if given and name not in extras:
                raise ValueError(f"{name}: belongs to {_kinds_taking(name)}, not structure.kind = {kind!r}; remove it")
        if plugin is not None and plugin.check is not None:
            plugin.check(self)
        return self

    @model_validator(mode="after")
    def _rates(self) -> TestDefinition:
        from rths.config.rates import rate_plan

        plan = rate_plan(self)
        ratio = plan.actuator_hz / plan.numerical_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"experimental.actuator_rate_hz = {plan.actuator_hz:g} must be a whole multiple of "
                             f"test.rate_hz = {plan.numerical_hz:g}")
        if round(ratio) > 1 and self.test.mode == "realtime" and self.link.policy == "predicted":
            raise ValueError("experimental.actuator_rate_hz: the predicted policy runs the numerical step at the "
                             "lab's rate; drop actuator_rate_hz or use link.policy = \"realtime\"")
        self._plan = plan
        return self

    @model_validator(mode="after")
    def _consistent(self) -> TestDefinition:
        """Fields that would be ignored without a word are refused instead."""
        if self.test.mode == "lockstep" and self.link.policy != "realtime":
            raise ValueError(f'link.policy = "{self.link.policy}" is a time scale of a real-time test; set test.mode = '
                             '"realtime" or drop link.policy (a lockstep test waits for every measurement)')
        if self.experimental.setup == "emulated" and self.experimental.bus != "udp:":
            raise ValueError(f'experimental.bus = "{self.experimental.bus}": the emulated setup runs the plant inside the '
                             'experimental site, on no bus; set experimental.setup = "can" or drop bus')
        return self

    @property
    def rates(self):
        """The two rates and why (:func:`rths.config.rates.rate_plan`)."""
        return self._plan

    @property
    def rate_hz(self) -> float:
        """The numerical site's rate (Hz): ``test.rate_hz``, or the one chosen for the structure."""
        return self._plan.numerical_hz

    @property
    def dt(self) -> float:
        """The numerical step (s)."""
        return 1.0 / self._plan.numerical_hz

    @property
    def actuator_dt(self) -> float:
        """The lab's loop period (s): the numerical step unless the test is multi-rate."""
        return 1.0 / self._plan.actuator_hz

    @property
    def ratio(self) -> int:
        """Actuator periods per numerical step (1 unless multi-rate)."""
        return self._plan.ratio

    @property
    def realtime(self) -> bool:
        return self.test.mode == "realtime"

    def plant(self):
        """The emulated transfer system's parameters: the benchmark's nominal plant, or the
        perturbed one ``experimental.perturbed_seed`` draws (Silva et al. 2020)."""
        from rths.emulator import BENCHMARK_PARAMS, perturbed_set

        seed = self.experimental.perturbed_seed
        return BENCHMARK_PARAMS if seed is None else perturbed_set(BENCHMARK_PARAMS, 1, seed)[0]

    def path(self, value: str | None) -> Path | None:
        """A path of the definition, relative to its file's folder."""
        if value is None:
            return None
        p = Path(value).expanduser()
        return p if p.is_absolute() or self.base_dir is None else Path(self.base_dir) / p

    def with_absolute_paths(self) -> TestDefinition:
        """A copy whose file paths are absolute (what ``rths run`` writes into the run directory)."""
        changes = {}
        if self.structure.opensees:
            changes["structure.opensees"] = str(self.path(self.structure.opensees).resolve())
        if self.record.name.lower() not in {"elcentro", "el-centro", "elcentro1940"}:
            changes["record.name"] = str(self.path(self.record.name).resolve())
        if self.controller.model:
            changes["controller.model"] = str(self.path(self.controller.model).resolve())
        if self.security.certs:
            changes["security.certs"] = str(self.path(self.security.certs).resolve())
        if self.experimental.emulator_config:
            changes["experimental.emulator_config"] = str(self.path(self.experimental.emulator_config).resolve())
        return apply_overrides(self, **changes) if changes else self


#: the internal fields of named labs, as the user's tables read ([experimental.A], [sites.experimental.A])
_LAB_LOCS = {"sites.labs.": "sites.experimental.", "labs.": "experimental."}


def parse_test(data: dict, source: str = "test definition", base_dir: str | Path | None = None) -> TestDefinition:
    """A :class:`TestDefinition` from a dict; :class:`UserError` names every wrong field."""
    try:
        defn = TestDefinition.model_validate(data)
    except ValidationError as exc:
        raise UserError(validation_message(exc, source, "examples/vrths_case1.toml", rename=_LAB_LOCS)) from None
    if base_dir is not None:
        defn.base_dir = str(base_dir)
    return defn


def load_test(path: str | Path) -> TestDefinition:
    """Read a test definition (TOML); one line names the file and the problem."""
    p = Path(path)
    data = read_toml_file(p, "test definition")
    if not data:   # an empty file would run the default test without a word
        raise UserError(f"{p}: an empty test definition; give at least its [test] section (see examples/vrths_case1.toml),"
                        " or run the default test without a file")
    return parse_test(data, str(p), base_dir=p.resolve().parent)


def default_test() -> TestDefinition:
    """The default test: benchmark case 1, El Centro x0.4, model-based-fffb, ``udp:`` CAN, real time."""
    return TestDefinition()


def apply_overrides(defn: TestDefinition, **changes) -> TestDefinition:
    """A copy with ``section.field`` overrides (``{"test.mode": "lockstep"}``), validated again."""
    data = defn.model_dump(by_alias=True)
    for dotted, value in changes.items():
        if value is None:
            continue
        *path, name = dotted.split(".")
        table = data
        for part in path:   # "labs.A.bus": a lab's field
            table = table.setdefault(part, {})
        table[name] = value
    return parse_test(data, "command line", base_dir=defn.base_dir)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if not isinstance(v, float) or math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dump_toml(defn: TestDefinition) -> str:
    """The resolved definition as TOML (every field, defaults included; None fields left out)."""
    data = defn.model_dump(by_alias=True, exclude_none=True)
    labs = data.pop("labs", {})
    if labs:   # several experimental sites: each its own table, as the user writes them
        data["experimental"] = labs
        data["sites"]["experimental"] = data["sites"].pop("labs")
    else:
        data["sites"].pop("labs", None)
    out = []
    for section, fields in data.items():
        if section == "experimental" and labs:
            for name, lab in fields.items():
                out.append(f"[experimental.{name}]")
                out += [f"{k} = {_toml_value(v)}" for k, v in lab.items()]
                out.append("")
            continue
        flat = {k: v for k, v in fields.items() if not (isinstance(v, dict)
                                                        and v and all(isinstance(x, dict) for x in v.values()))}
        nested = {k: v for k, v in fields.items() if k not in flat}
        out.append(f"[{section}]")
        out += [f"{k} = {_toml_value(v)}" for k, v in flat.items()]
        out.append("")
        for name, sub in nested.items():
            out.append(f"[{section}.{name}]")
            out += [f"{k} = {_toml_value(v)}" for k, v in sub.items()]
            out.append("")
    return "\n".join(out)


def digest(defn: TestDefinition) -> str:
    """SHA-256 of the resolved definition (what the sites compare before they accept)."""
    return hashlib.sha256(json.dumps(defn.model_dump(by_alias=True), sort_keys=True).encode()).hexdigest()
