"""The structure kinds a test definition names, resolved to the plug-ins that serve them to the sites.

A test definition's ``[structure] kind`` says what the numerical site integrates and, with it,
what specimen the lab holds.  ``vrths`` (the benchmark's cases) and ``opensees`` are built into
the sites; any other kind is a plug-in, a :class:`SitesPlugin` that an experiment
(:mod:`rths.experiments`) provides: the numerical model, the lab's emulated setup and its
emulator host behind CAN, the lab's limits, and the partition the link check judges.  The
distributed sites resolve a kind with :func:`structure_plugin` and never name an experiment.

As python-can lists its interfaces, the built-in plug-ins are listed here by where they live
(:data:`BUILTIN`, imported when a test first asks for the kind); another package adds its own
with :func:`register`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib import import_module
from typing import Any

__all__ = ["SitesPlugin", "BUILTIN", "BUILT_INTO_SITES", "register", "structure_plugin", "structure_kinds"]


@dataclass(frozen=True)
class SitesPlugin:
    """What a structure kind gives the distributed sites; each callable takes the resolved
    :class:`~rths.config.definition.TestDefinition`.

    Attributes
    ----------
    numerical : callable
        ``numerical(defn) -> rths.sites.distributed.numerical.NumericalModel``: the numerical
        substructure, its reference response (or None) and its extra criteria.
    lab_setup : callable
        ``lab_setup(defn) -> ExperimentalSetup``: the emulated lab in the experimental site's process.
    host_config : callable
        ``host_config(defn) -> dict``: the emulator host configuration of the lab behind CAN.
    partition : callable
        ``partition(defn) -> (structure, gamma)``: the numerical structure (``M, C, K``) and its
        actuator map, for the link check's critical delay.
    lab_limits : (float, float, float)
        The lab's stroke (m), velocity (m/s) and force (N).
    specimen : str, optional
        The ``[experimental] specimen`` kind the lab holds for this structure (a definition of
        the kind must name it, and a specimen needs such a kind); None: the benchmark's.
    check : callable, optional
        ``check(defn)``, when the definition is validated: fills in the kind's defaults and
        raises ``ValueError`` naming a field that does not fit the kind.
    extras : frozenset of str
        The definition's fields only this kind takes (``"structure.damping"``, ``"semiactive"``,
        ``"identification.current_A"``); any other kind refuses them.
    """

    numerical: Callable[[Any], Any]
    lab_setup: Callable[[Any], Any]
    host_config: Callable[[Any], dict]
    partition: Callable[[Any], tuple]
    lab_limits: tuple[float, float, float]
    specimen: str | None = None
    check: Callable[[Any], None] | None = None
    extras: frozenset[str] = frozenset()


#: the kinds the sites build themselves (no plug-in)
BUILT_INTO_SITES = ("vrths", "opensees")
#: the built-in plug-ins: structure kind -> "module:attribute" of its SitesPlugin
BUILTIN: dict[str, str] = {
    "mr-damper-building": "rths.experiments.mr_damper.lab:SITES",   # the MR damper test
}
_PLUGINS: dict[str, SitesPlugin] = {}


def register(kind: str, plugin: SitesPlugin) -> None:
    """Serve the structure ``kind`` with ``plugin`` (replaces a built-in of that name)."""
    if not isinstance(plugin, SitesPlugin):
        raise TypeError(f"the plug-in of {kind!r} must be a SitesPlugin, got {type(plugin).__name__}")
    _PLUGINS[kind] = plugin


def structure_kinds() -> list[str]:
    """Every plug-in structure kind (besides the built-in ``vrths`` and ``opensees``)."""
    return sorted(set(BUILTIN) | set(_PLUGINS))


def structure_plugin(kind: str) -> SitesPlugin | None:
    """The plug-in serving ``kind``, or None for a kind the sites build themselves."""
    if kind not in _PLUGINS and kind in BUILTIN:
        module, _, attr = BUILTIN[kind].partition(":")
        register(kind, getattr(import_module(module), attr))
    return _PLUGINS.get(kind)
